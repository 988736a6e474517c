#include "mirrorcal/geometry/aiming.hpp"

#include <gtest/gtest.h>

#include "test_util.hpp"

namespace mirrorcal::geometry {
namespace {

Vec3 InTilted(const TiltUnitModel& tilt, double theta, const Vec3& X_B) {
  return Apply(InverseOrthogonal(tilt.TBaseTilted(theta)), X_B);
}

TEST(AimTiltAngle, PutsVirtualTargetOnOpticalAxisPaperModel) {
  const Plane mirror{Vec3::UnitX(), 1.2};
  const TiltUnitModel tilt = TiltUnitModel::Paper(0.06);
  std::mt19937_64 rng(31);
  std::uniform_real_distribution<double> ux(-0.6, 0.6), uz(1.4, 2.1);
  for (int i = 0; i < 200; ++i) {
    const Vec3 X_t(ux(rng), ux(rng), uz(rng));
    const Vec3 X_tv = VirtualTarget(mirror, X_t);
    EXPECT_LT((Reflect(mirror, X_tv) - X_t).norm(), 1e-12);
    const auto theta = ReflectionTiltAngle(tilt, mirror, X_t);
    ASSERT_TRUE(theta.has_value());
    const Vec3 X_S = InTilted(tilt, *theta, X_tv);
    EXPECT_NEAR(X_S.x(), 0.0, 1e-9);
    EXPECT_GT(X_S.z(), 0.0);
    EXPECT_NEAR(X_S.y(), X_t.y(), 1e-9);  // the axis-parallel component cannot be aimed
    // Closed form for the paper's unit: theta = atan2(-x, z + r) (exact for the axis offset).
    EXPECT_NEAR(*theta, std::atan2(-X_tv.x(), X_tv.z() + 0.06), 1e-12);
  }
}

TEST(AimTiltAngle, ExactForGeneralModelWithOffsetAndTiltedAxis) {
  TiltUnitModel tilt;
  tilt.axis_direction = Vec3(0.02, -1.0, 0.01).normalized();
  tilt.axis_point = Vec3(0.005, 0.0, -0.07);
  tilt.zero_offset_rad = 0.004;
  std::mt19937_64 rng(32);
  std::uniform_real_distribution<double> ux(-2.5, 1.0), uz(1.0, 2.5);
  for (int i = 0; i < 200; ++i) {
    const Vec3 X(ux(rng), 0.1 * ux(rng), uz(rng));
    const auto theta = AimTiltAngle(tilt, X);
    ASSERT_TRUE(theta.has_value());
    const Vec3 X_S = InTilted(tilt, *theta, X);
    EXPECT_NEAR(X_S.x(), 0.0, 1e-9);
    EXPECT_GT(X_S.z(), 0.0);
  }
}

TEST(AimTiltAngle, DirectTargetStraightBelowNeedsNoTilt) {
  const auto theta = AimTiltAngle(TiltUnitModel::Paper(0.06), Vec3(0.0, 0.3, 2.1));
  ASSERT_TRUE(theta.has_value());
  EXPECT_NEAR(*theta, 0.0, 1e-15);
}

TEST(AimTiltAngle, SmallOffsetApproximationIsNotUsed) {
  // For a target near the sensor the r term matters: atan(-x/z) would be off by degrees.
  const TiltUnitModel tilt = TiltUnitModel::Paper(0.06);
  const Vec3 X(-0.5, 0.0, 0.3);
  const double exact = *AimTiltAngle(tilt, X);
  EXPECT_GT(std::abs(exact - std::atan2(0.5, 0.3)), 0.05);
  EXPECT_NEAR(InTilted(tilt, exact, X).x(), 0.0, 1e-12);
}

TEST(ReflectRangeFactor, IsSecant) {
  EXPECT_DOUBLE_EQ(ReflectRangeFactor(0.0), 1.0);
  EXPECT_NEAR(ReflectRangeFactor(M_PI / 3), 2.0, 1e-12);
}

TEST(CheckReflectionRay, HitsTheDefaultMirrorAndMissesWhenAimedAway) {
  MirrorRectangle m;
  m.center = Vec3(-1.2, 0.0, 1.1);
  m.normal = Vec3::UnitX();
  m.u = Vec3::UnitY();
  const TiltUnitModel tilt = TiltUnitModel::Paper(0.06);
  const Vec3 X_t(0.0, 0.0, 2.1);
  const Vec3 X_tv = VirtualTarget(m.plane(), X_t);
  const double theta = *AimTiltAngle(tilt, X_tv);
  const MirrorRayCheck ok = CheckReflectionRay(tilt, theta, m, X_tv);
  EXPECT_TRUE(ok.hits);
  EXPECT_NEAR(ok.hit_point.x(), -1.2, 1e-12);
  // The optical path via the mirror equals the distance to the virtual point.
  const Vec3 C = tilt.TBaseTilted(theta).topRightCorner<3, 1>();
  EXPECT_NEAR(ok.path_length_m, (ok.hit_point - C).norm() + (X_t - ok.hit_point).norm(), 1e-12);
  // A target far outside the mirror's reach: the ray passes below the rectangle.
  const Vec3 far_tv = VirtualTarget(m.plane(), Vec3(1.0, 0.0, 0.2));
  const double theta_far = *AimTiltAngle(tilt, far_tv);
  EXPECT_FALSE(CheckReflectionRay(tilt, theta_far, m, far_tv).hits);
}

}  // namespace
}  // namespace mirrorcal::geometry
