// Levenberg-Marquardt for small dense problems (a camera's 11 parameters
// over a few hundred residuals), with a forward-difference Jacobian or one
// the caller gives.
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

// The same with the Jacobian given: jacobian(x, r, J) sets J to the
// derivatives of the residuals at x, which are r (rows: residuals, columns:
// parameters). For many residuals, where forward differences would
// evaluate them all once per parameter.
using JacobianFn =
    std::function<void(const Eigen::VectorXd& x, const Eigen::VectorXd& r, Eigen::MatrixXd& J)>;
LmSummary levenberg_marquardt(const ResidualFn& residuals, const JacobianFn& jacobian,
                              Eigen::VectorXd& x, const LmOptions& options = {});

// Forward differences of fn at x, where fn(x) = fx, into J's rows from
// first_row on (J already sized): the whole Jacobian, or the few rows (a
// prior's) of a problem whose other rows are given analytically.
void forward_differences(const ResidualFn& fn, const Eigen::VectorXd& x, const Eigen::VectorXd& fx,
                         Eigen::MatrixXd& J, Eigen::Index first_row, double step_scale = 1e-6);

}  // namespace scanrig
