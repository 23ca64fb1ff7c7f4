// Geometry matchers with named tolerances (STYLE.md 11).
#pragma once

#include <gtest/gtest.h>

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace oanbv::test {

inline constexpr double kExactTol = 1e-12;     // pure arithmetic, no accumulation
inline constexpr double kRoundTripTol = 1e-9;  // a few chained double operations, m or px
inline constexpr double kFloatTol = 1e-5;      // values that pass through float storage, m

template <typename A, typename B>
::testing::AssertionResult NearVec(const A& a, const B& b, double tol) {
  const double err = (a - b).cwiseAbs().maxCoeff();
  if (err <= tol) return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure()
         << "max abs difference " << err << " > tolerance " << tol << "\n  a = " << a.transpose()
         << "\n  b = " << b.transpose();
}

inline ::testing::AssertionResult NearRigid(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b,
                                            double tol) {
  const double err = (a.matrix() - b.matrix()).cwiseAbs().maxCoeff();
  if (err <= tol) return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure() << "transform entries differ by " << err << " > " << tol;
}

}  // namespace oanbv::test
