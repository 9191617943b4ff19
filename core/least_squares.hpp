// Levenberg-Marquardt for small dense problems (a camera's 11 parameters
// over a few hundred residuals), with a forward-difference Jacobian.
#pragma once

#include <Eigen/Dense>
#include <functional>
#include <string>

namespace scanrig {

struct LmOptions {
  int max_iterations = 100;
  double initial_lambda = 1e-3;
  double relative_tolerance = 1e-10;  // stop when the cost improves less than this
  double step_scale = 1e-6;           // relative finite-difference step
};

struct LmSummary {
  double initial_cost = 0;  // half the sum of squared residuals
  double final_cost = 0;
  int iterations = 0;
  bool converged = false;
  std::string message;
};

// Minimises 0.5 * |residuals(x)|^2 over x, in place.
using ResidualFn = std::function<Eigen::VectorXd(const Eigen::VectorXd&)>;
LmSummary levenberg_marquardt(const ResidualFn& residuals, Eigen::VectorXd& x,
                              const LmOptions& options = {});

}  // namespace scanrig
