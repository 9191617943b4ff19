#include "core/least_squares.hpp"

#include <cmath>

namespace scanrig {

LmSummary levenberg_marquardt(const ResidualFn& residuals, Eigen::VectorXd& x,
                              const LmOptions& opt) {
  LmSummary s;
  Eigen::VectorXd r = residuals(x);
  double cost = 0.5 * r.squaredNorm();
  s.initial_cost = cost;
  double lambda = opt.initial_lambda;
  const int n = static_cast<int>(x.size());
  Eigen::MatrixXd J(r.size(), n);
  for (s.iterations = 0; s.iterations < opt.max_iterations; ++s.iterations) {
    for (int j = 0; j < n; ++j) {
      const double h = opt.step_scale * std::max(1.0, std::abs(x(j)));
      Eigen::VectorXd xp = x;
      xp(j) += h;
      J.col(j) = (residuals(xp) - r) / h;
    }
    const Eigen::MatrixXd A = J.transpose() * J;
    const Eigen::VectorXd g = J.transpose() * r;
    bool improved = false;
    for (int attempt = 0; attempt < 12; ++attempt) {
      Eigen::MatrixXd Ad = A;
      Ad.diagonal() += lambda * (A.diagonal().array() + 1e-12).matrix();
      const Eigen::VectorXd step = Ad.ldlt().solve(-g);
      if (!step.allFinite()) {
        lambda *= 10;
        continue;
      }
      const Eigen::VectorXd xn = x + step;
      const Eigen::VectorXd rn = residuals(xn);
      const double cn = 0.5 * rn.squaredNorm();
      if (std::isfinite(cn) && cn < cost) {
        const double gain = (cost - cn) / std::max(cost, 1e-300);
        x = xn;
        r = rn;
        cost = cn;
        lambda = std::max(lambda / 3, 1e-12);
        improved = true;
        if (gain < opt.relative_tolerance) {
          s.converged = true;
          s.message = "cost no longer improves";
        }
        break;
      }
      lambda *= 10;
    }
    if (!improved) {
      s.converged = true;
      s.message = "no step reduces the cost";
      break;
    }
    if (s.converged) break;
  }
  if (s.message.empty()) s.message = "iteration limit reached";
  s.final_cost = cost;
  return s;
}

}  // namespace scanrig
