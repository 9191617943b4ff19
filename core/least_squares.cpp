#include "core/least_squares.hpp"

#include <cmath>

namespace scanrig {

LmSummary levenberg_marquardt(const ResidualFn& residuals, Eigen::VectorXd& x,
                              const LmOptions& opt) {
  auto numeric = [&](const Eigen::VectorXd& at, const Eigen::VectorXd& r, Eigen::MatrixXd& J) {
    J.resize(r.size(), at.size());
    forward_differences(residuals, at, r, J, 0, opt.step_scale);
  };
  return levenberg_marquardt(residuals, numeric, x, opt);
}

void forward_differences(const ResidualFn& fn, const Eigen::VectorXd& x, const Eigen::VectorXd& fx,
                         Eigen::MatrixXd& J, Eigen::Index first_row, double step_scale) {
  if (fx.size() == 0) return;
  for (Eigen::Index j = 0; j < x.size(); ++j) {
    const double h = step_scale * std::max(1.0, std::abs(x(j)));
    Eigen::VectorXd xp = x;
    xp(j) += h;
    J.block(first_row, j, fx.size(), 1) = (fn(xp) - fx) / h;
  }
}

LmSummary levenberg_marquardt(const ResidualFn& residuals, const JacobianFn& jacobian,
                              Eigen::VectorXd& x, const LmOptions& opt) {
  LmSummary s;
  Eigen::VectorXd r = residuals(x);
  Eigen::MatrixXd J;
  double cost = 0.5 * r.squaredNorm();
  s.initial_cost = cost;
  double lambda = opt.initial_lambda;
  for (s.iterations = 0; s.iterations < opt.max_iterations; ++s.iterations) {
    jacobian(x, r, J);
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
