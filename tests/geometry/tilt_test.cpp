#include "mirrorcal/geometry/tilt.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "mirrorcal/geometry/error.hpp"

namespace mirrorcal::geometry {
namespace {

TEST(TiltTransform, ZeroTiltIsIdentity) {
  for (double r : {0.0, 0.06, 0.5}) EXPECT_LT((TiltTransform(0.0, r) - Mat4::Identity()).norm(), 1e-15);
}

TEST(TiltTransform, ComposesAdditivelyAboutTheSameAxis) {
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int i = 0; i < 200; ++i) {
    const double t1 = u(rng), t2 = u(rng), r = 0.1 * (u(rng) + 1.0);
    EXPECT_LT((TiltTransform(t1, r) * TiltTransform(t2, r) - TiltTransform(t1 + t2, r)).norm(),
              1e-12);
  }
}

TEST(TiltTransform, IsProperRigidAndFixesTheAxis) {
  const Mat4 H = TiltTransform(0.4, 0.06);
  EXPECT_NEAR((H.topLeftCorner<3, 3>().determinant()), 1.0, 1e-12);
  // Points of the axis (parallel to y through z = -r) do not move.
  EXPECT_LT((Apply(H, Vec3(0.0, 0.7, -0.06)) - Vec3(0.0, 0.7, -0.06)).norm(), 1e-15);
  // Positive theta turns the optical axis toward -x.
  const Vec3 axis = H.topLeftCorner<3, 3>() * Vec3::UnitZ();
  EXPECT_LT((axis - Vec3(-std::sin(0.4), 0.0, std::cos(0.4))).norm(), 1e-15);
}

TEST(TiltTransform, DerivativeMatchesCentralDifference) {
  const double h = 1e-6;
  for (double t : {-0.9, 0.0, 0.3, 1.1}) {
    const Mat4 num = (TiltTransform(t + h, 0.06) - TiltTransform(t - h, 0.06)) / (2 * h);
    EXPECT_LT((TiltTransformDerivativeTheta(t, 0.06) - num).norm(), 1e-8);
  }
}

TEST(TiltUnitModel, PaperModelEqualsHS) {
  std::mt19937_64 rng(12);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int i = 0; i < 200; ++i) {
    const double t = u(rng), r = 0.1 * (u(rng) + 1.0);
    EXPECT_LT((TiltUnitModel::Paper(r).TBaseTilted(t) - TiltTransform(t, r)).norm(), 1e-12);
  }
  EXPECT_DOUBLE_EQ(TiltUnitModel::Paper(0.06).radius(), 0.06);
}

TEST(TiltUnitModel, EncoderOffsetAddsToCommandedAngle) {
  TiltUnitModel m = TiltUnitModel::Paper(0.06);
  m.zero_offset_rad = 0.01;
  EXPECT_LT((m.TBaseTilted(0.3) - TiltTransform(0.31, 0.06)).norm(), 1e-12);
}

TEST(TiltUnitModel, QuantisesToResolution) {
  TiltUnitModel m = TiltUnitModel::Paper(0.06);
  m.resolution_rad = 0.01286 * M_PI / 180.0;  // FLIR PTU-E46 step
  const double q = m.Quantize(0.5);
  EXPECT_LE(std::abs(q - 0.5), 0.5 * m.resolution_rad + 1e-15);
  EXPECT_NEAR(std::remainder(q, m.resolution_rad), 0.0, 1e-12);
  EXPECT_LT((m.TBaseTilted(0.5) - TiltTransform(q, 0.06)).norm(), 1e-12);
  EXPECT_DOUBLE_EQ(m.Quantize(m.Quantize(0.5)), m.Quantize(0.5));
}

TEST(TiltUnitModel, ValidateNamesTheField) {
  TiltUnitModel m;
  EXPECT_EQ(m.Validate(), "");
  // "<field>: <reason>", the field a path that ThrowIfInvalid can name (error.hpp).
  auto field_of = [](const TiltUnitModel& t) {
    const std::string e = t.Validate();
    return e.substr(0, e.find(": "));
  };
  m.axis_direction = Vec3(0, 2, 0);
  EXPECT_EQ(field_of(m), "axis_direction");
  m = TiltUnitModel();
  m.resolution_rad = -1;
  EXPECT_EQ(field_of(m), "resolution_rad");
  m = TiltUnitModel();
  m.min_angle_rad = 1.0;
  m.max_angle_rad = 0.0;
  EXPECT_EQ(field_of(m), "min_angle_rad");
  m = TiltUnitModel();
  m.max_angle_rad = 4.0;
  EXPECT_EQ(field_of(m), "max_angle_rad");
  m = TiltUnitModel();
  m.min_angle_rad = std::nan("");
  EXPECT_EQ(field_of(m), "min_angle_rad");
  try {
    ThrowIfInvalid(m.Validate(), "cell.yaml");
    ADD_FAILURE() << "no throw";
  } catch (const InputError& e) {
    EXPECT_EQ(e.source(), "cell.yaml");
    EXPECT_EQ(e.field(), "min_angle_rad");
  }
}

}  // namespace
}  // namespace mirrorcal::geometry
