#include <gtest/gtest.h>

#include <cmath>

#include "core/least_squares.hpp"

namespace scanrig {
namespace {

// y = a exp(b t) + c sampled without noise: both Jacobians must find (a, b, c).
struct Curve {
  Eigen::VectorXd t, y;
  Curve() : t(40), y(40) {
    for (int i = 0; i < 40; ++i) {
      t(i) = 0.05 * i;
      y(i) = 2.5 * std::exp(-1.3 * t(i)) + 0.7;
    }
  }
  Eigen::VectorXd residuals(const Eigen::VectorXd& x) const {
    return (x(0) * (x(1) * t).array().exp() + x(2)).matrix() - y;
  }
};

TEST(LevenbergMarquardt, AGivenJacobianReachesTheSameMinimumAsDifferences) {
  const Curve curve;
  auto res = [&](const Eigen::VectorXd& x) { return curve.residuals(x); };
  int calls = 0;
  auto jac = [&](const Eigen::VectorXd& x, const Eigen::VectorXd& r, Eigen::MatrixXd& J) {
    ++calls;
    ASSERT_EQ(r.size(), curve.t.size());
    J.resize(r.size(), 3);
    const Eigen::ArrayXd e = (x(1) * curve.t).array().exp();
    J.col(0) = e.matrix();
    J.col(1) = (x(0) * curve.t.array() * e).matrix();
    J.col(2).setOnes();
  };
  Eigen::VectorXd a(3), b(3);
  a << 1, -0.5, 0;
  b = a;
  const LmSummary sa = levenberg_marquardt(res, jac, a);
  const LmSummary sb = levenberg_marquardt(res, b);
  EXPECT_GT(calls, 0);
  EXPECT_LT(sa.final_cost, 1e-16);
  EXPECT_LT(sb.final_cost, 1e-12);
  EXPECT_NEAR(a(0), 2.5, 1e-6);
  EXPECT_NEAR(a(1), -1.3, 1e-6);
  EXPECT_NEAR(a(2), 0.7, 1e-6);
  EXPECT_LT((a - b).norm(), 1e-4);
}

TEST(LevenbergMarquardt, AWrongJacobianDoesNotPassForARightOne) {
  const Curve curve;
  auto res = [&](const Eigen::VectorXd& x) { return curve.residuals(x); };
  // The sign of one column flipped: the steps go the wrong way along b and
  // the fit stalls far from the minimum (what a wrong analytic derivative
  // does to a refinement).
  auto wrong = [&](const Eigen::VectorXd& x, const Eigen::VectorXd& r, Eigen::MatrixXd& J) {
    J.resize(r.size(), 3);
    const Eigen::ArrayXd e = (x(1) * curve.t).array().exp();
    J.col(0) = e.matrix();
    J.col(1) = -(x(0) * curve.t.array() * e).matrix();
    J.col(2).setOnes();
  };
  Eigen::VectorXd x(3);
  x << 1, -0.5, 0;
  const LmSummary s = levenberg_marquardt(res, wrong, x);
  EXPECT_GT(s.final_cost, 1e-6);
}

TEST(LevenbergMarquardt, ForwardDifferencesFillOnlyTheRowsGiven) {
  const Curve curve;
  auto tail = [&](const Eigen::VectorXd& x) { return Eigen::VectorXd(curve.residuals(x).tail(5)); };
  Eigen::VectorXd x(3);
  x << 2, -1, 0.5;
  Eigen::MatrixXd J = Eigen::MatrixXd::Constant(12, 3, 42.0);
  forward_differences(tail, x, tail(x), J, 7);
  EXPECT_TRUE((J.topRows(7).array() == 42.0).all());
  for (int i = 0; i < 5; ++i) {
    const double t = curve.t(35 + i), e = std::exp(x(1) * t);
    EXPECT_NEAR(J(7 + i, 0), e, 1e-5);
    EXPECT_NEAR(J(7 + i, 1), x(0) * t * e, 1e-5);
    EXPECT_NEAR(J(7 + i, 2), 1, 1e-5);
  }
}

}  // namespace
}  // namespace scanrig
