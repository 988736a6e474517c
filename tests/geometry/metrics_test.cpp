#include "mirrorcal/geometry/metrics.hpp"

#include <gtest/gtest.h>

#include "test_util.hpp"

namespace mirrorcal::geometry {
namespace {

TEST(MirrorError, ZeroForEqualPlanesIncludingFlippedSign) {
  std::mt19937_64 rng(41);
  for (int i = 0; i < 100; ++i) {
    const Plane p = test::RandomPlane(rng);
    for (const Plane& q : {p, Plane{-p.n, -p.d}}) {
      const MirrorError e = ComputeMirrorError(q, p);
      EXPECT_LT(e.rotation_rad, 1e-7);
      EXPECT_LT(e.translation_m, 1e-12);
      EXPECT_LT(e.normal_angle_rad, 1e-7);
      EXPECT_LT(e.offset_m, 1e-12);
    }
  }
}

TEST(MirrorError, EqualsInjectedRotation) {
  // Tilting the mirror by alpha about an axis in its plane through the origin's foot point
  // rotates the reflected world by 2 alpha: E = H_est^-1 H_true is that rotation.
  std::mt19937_64 rng(42);
  std::uniform_real_distribution<double> ua(1e-5, 0.3);
  for (int i = 0; i < 100; ++i) {
    const Plane truth = test::RandomPlane(rng);
    const double alpha = ua(rng);
    Vec3 axis = truth.n.cross(test::RandomUnit(rng)).normalized();  // lies in the plane
    const Vec3 foot = truth.Project(Vec3::Zero());
    const Vec3 n_est = Eigen::AngleAxisd(alpha, axis) * truth.n;
    const Plane est{n_est, -n_est.dot(foot)};
    const MirrorError e = ComputeMirrorError(est, truth);
    EXPECT_NEAR(e.normal_angle_rad, alpha, 1e-9);
    EXPECT_NEAR(e.rotation_rad, 2 * alpha, 1e-9);
  }
}

TEST(MirrorError, PureShiftGivesTwiceTheOffset) {
  // Moving the plane by delta along its normal translates reflected points by 2 delta.
  const Plane truth{Vec3::UnitX(), 1.2};
  const Plane est{Vec3::UnitX(), 1.2 + 0.005};
  const MirrorError e = ComputeMirrorError(est, truth);
  EXPECT_NEAR(e.rotation_rad, 0.0, 1e-12);
  EXPECT_NEAR(e.translation_m, 0.010, 1e-12);
  EXPECT_NEAR(e.offset_m, 0.005, 1e-12);
}

TEST(RotationAngle, MatchesAngleAxisAndClamps) {
  std::mt19937_64 rng(43);
  std::uniform_real_distribution<double> ua(0.0, M_PI);
  for (int i = 0; i < 200; ++i) {
    const double a = ua(rng);
    EXPECT_NEAR(RotationAngle(Eigen::AngleAxisd(a, test::RandomUnit(rng)).toRotationMatrix()), a,
                1e-9);
  }
  EXPECT_DOUBLE_EQ(RotationAngle(Mat3::Identity()), 0.0);
  EXPECT_NEAR(RotationAngle(Mat3::Identity() * (1.0 + 1e-12)), 0.0, 1e-9);  // clamped, no NaN
}

}  // namespace
}  // namespace mirrorcal::geometry
