// Tilt planning against the geometry: the optical axis at the planned tilt, reflected by the
// mirror, passes through the target (within the tilt step), the tilt is a multiple of the step
// and within the limits, unreachable targets are reported, the mirror with the better view is
// chosen, and one scan serves several targets when it can.
#include "mirrorcal/pipeline/tilt_planning.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "mirrorcal/geometry/error.hpp"
#include "occlusion_scene.hpp"

namespace mirrorcal::pipeline {
namespace {

using testing::Plate;
using testing::PlateScan;
using testing::SmallSensorCell;

// Distance from X (B) to the ray C -> M reflected at M by the plane (M on the plane).
double ReflectedRayMiss(const Vec3& C, const Vec3& M, const geometry::Plane& plane, const Vec3& X) {
  const Vec3 d = (M - C).normalized();
  const Vec3 d2 = d - 2.0 * plane.n.dot(d) * plane.n;  // reflected direction
  const Vec3 w = X - M;
  if (w.dot(d2) <= 0.0) return w.norm();  // behind the mirror hit: not on the reflected ray
  return (w - w.dot(d2) * d2).norm();
}

// x in S(theta) of the virtual point: AimTiltAngle puts it at 0 (the image centre column; the
// tilt turns about an axis parallel to y, so y_S stays what it is).
double CentreColumnOffset(const geometry::TiltUnitModel& tilt, double theta, const Vec3& X_tv) {
  return Apply(InverseOrthogonal(tilt.TBaseTilted(theta)), X_tv).x();
}

TEST(TiltPlanning, PlannedRayHitsTheTargetThroughTheMirror) {
  const datasets::CellConfig cell = datasets::DefaultCell();
  // A slightly displaced calibrated plane, a radius and an encoder offset that are not nominal.
  const geometry::MirrorRectangle nominal = datasets::NominalMirror(cell, 0);
  geometry::Plane plane = geometry::MakePlane(Vec3(1.0, 0.01, -0.02), 1.19);
  const PlanningMirror mirror = MakePlanningMirror(cell, 0, plane);
  EXPECT_NEAR(mirror.rectangle.plane().SignedDistance(nominal.center), 0.0, 0.05);
  const geometry::TiltUnitModel tilt = PlanningTiltUnit(cell, 0.065, 0.3 * kDegToRad);
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> ux(-0.6, 0.6), uy(-0.3, 0.3);
  int reachable = 0;
  for (int trial = 0; trial < 200; ++trial) {
    const Vec3 X_t(ux(rng), uy(rng), cell.sensor.height_m);  // floor point in B
    const MirrorAim a = AimThroughMirror(cell, tilt, mirror, X_t);
    if (!a.reachable) continue;
    ++reachable;
    // Quantised to the step, within the limits.
    const double steps = a.tilt_cmd_rad / tilt.resolution_rad;
    EXPECT_NEAR(steps, std::round(steps), 1e-6);
    EXPECT_GE(a.tilt_cmd_rad, tilt.min_angle_rad);
    EXPECT_LE(a.tilt_cmd_rad, tilt.max_angle_rad);
    EXPECT_LE(std::abs(a.tilt_cmd_rad - a.tilt_exact_rad), 0.5 * tilt.resolution_rad + 1e-12);
    // The exact tilt puts the virtual target on the centre column; the quantised one within
    // the step's lateral error (path length x half a step).
    geometry::TiltUnitModel continuous = tilt;  // TBaseTilted quantises
    continuous.resolution_rad = 0.0;
    EXPECT_LT(std::abs(CentreColumnOffset(continuous, a.tilt_exact_rad, a.virtual_target_B)), 1e-9);
    EXPECT_LT(std::abs(CentreColumnOffset(tilt, a.tilt_cmd_rad, a.virtual_target_B)),
              a.ray.path_length_m * 0.5 * tilt.resolution_rad + 1e-9);
    // The planned ray, from the tilted optical centre through the mirror hit, reflected by the
    // calibrated plane, passes through the real target.
    const Vec3 C = tilt.TBaseTilted(a.tilt_cmd_rad).topRightCorner<3, 1>();
    EXPECT_NEAR(plane.SignedDistance(a.ray.hit_point), 0.0, 1e-9);
    EXPECT_LT(ReflectedRayMiss(C, a.ray.hit_point, plane, X_t), 1e-9);
    // Through the rectangle, and the target at the image centre column.
    EXPECT_TRUE(a.ray.hits);
    EXPECT_TRUE(mirror.rectangle.ContainsProjection(a.ray.hit_point));
    EXPECT_NEAR(a.target_pixel.x(), 0.5 * cell.sensor.width_px, 2.0);
    EXPECT_FALSE(a.clamped);
  }
  EXPECT_GT(reachable, 150);
}

TEST(TiltPlanning, LimitsClampAndUnreachableTargetsAreReported) {
  datasets::CellConfig cell = datasets::DefaultCell();
  const geometry::Plane plane = datasets::NominalMirror(cell, 0).plane();
  const Vec3 X_t(0.0, 0.0, cell.sensor.height_m);
  {
    const MirrorAim a = AimThroughMirror(cell, cell.tilt.Nominal(), MakePlanningMirror(cell, 0, plane), X_t);
    ASSERT_TRUE(a.reachable) << a.reason;
    EXPECT_NEAR(a.tilt_exact_rad * kRadToDeg, 48.0, 1.0);  // docs/cell.md: about 48 deg
  }
  // Limit at 10 deg: clamped to the largest step below it, and too far off-axis to see.
  cell.tilt.max_angle_rad = 10.0 * kDegToRad;
  const MirrorAim a = AimThroughMirror(cell, cell.tilt.Nominal(), MakePlanningMirror(cell, 0, plane), X_t);
  EXPECT_TRUE(a.clamped);
  EXPECT_FALSE(a.reachable);
  EXPECT_LE(a.tilt_cmd_rad, cell.tilt.max_angle_rad);
  EXPECT_GT(a.tilt_cmd_rad, cell.tilt.max_angle_rad - cell.tilt.resolution_rad);
  EXPECT_NE(a.reason.find("limits"), std::string::npos) << a.reason;
  // Limit at 25 deg: clamped but the target is still in the image, through the mirror.
  cell.tilt.max_angle_rad = 25.0 * kDegToRad;
  const MirrorAim b = AimThroughMirror(cell, cell.tilt.Nominal(), MakePlanningMirror(cell, 0, plane), X_t);
  EXPECT_TRUE(b.clamped);
  if (b.reachable) {
    EXPECT_GT(b.target_pixel.x(), 0.0);
    EXPECT_LT(b.target_pixel.x(), cell.sensor.width_px);
  }
  // A floor point far along y: the reflected ray passes beside the 0.9 m wide mirror.
  cell = datasets::DefaultCell();
  const MirrorAim c = AimThroughMirror(cell, cell.tilt.Nominal(), MakePlanningMirror(cell, 0, plane),
                                       Vec3(0.0, 1.0, cell.sensor.height_m));
  EXPECT_FALSE(c.reachable);
  EXPECT_FALSE(c.reason.empty());
}

TEST(TiltPlanning, PlanChoosesTheMirrorThatSeesMoreAndReportsUnreachable) {
  datasets::CellConfig cell = SmallSensorCell();
  // Mirror 1: a small mirror on the +x side (seen at negative tilts).
  datasets::MirrorConfig m1;
  m1.id = "mirror1";
  m1.center_m = Vec3(1.2, 0.0, 1.1);
  m1.normal = -Vec3::UnitX();
  m1.width_axis = Vec3::UnitY();
  m1.width_m = 0.12;
  m1.height_m = 0.12;
  cell.mirrors.push_back(m1);
  datasets::ValidateCell(cell);
  const Plate plate{Vec2(0.1, 0.0), 0.25, 0.7};
  OcclusionOptions oo;
  const OcclusionDetection det = DetectOcclusions(cell, PlateScan(cell, {plate}), oo);
  ASSERT_EQ(det.regions.size(), 1u);
  const geometry::TiltUnitModel tilt = cell.tilt.Nominal();
  const std::vector<PlanningMirror> mirrors = {
      MakePlanningMirror(cell, 0, datasets::NominalMirror(cell, 0).plane()),
      MakePlanningMirror(cell, 1, datasets::NominalMirror(cell, 1).plane())};
  const TiltPlan plan = PlanTilts(cell, tilt, mirrors, det);
  ASSERT_EQ(plan.targets.size(), 1u);
  const TargetPlan& t = plan.targets[0];
  ASSERT_TRUE(t.reachable) << t.reason;
  ASSERT_EQ(t.per_mirror.size(), 2u);
  std::printf("coverage: mirror 0 %.3f (tilt %.3f deg), mirror 1 %.3f (tilt %.3f deg, %s)\n",
              t.per_mirror[0].predicted_coverage, t.per_mirror[0].tilt_cmd_rad * kRadToDeg,
              t.per_mirror[1].predicted_coverage, t.per_mirror[1].tilt_cmd_rad * kRadToDeg,
              t.per_mirror[1].reachable ? "reachable" : t.per_mirror[1].reason.c_str());
  EXPECT_EQ(t.chosen, 0);
  EXPECT_GT(t.per_mirror[0].predicted_coverage, 0.8);
  EXPECT_GT(t.per_mirror[0].predicted_coverage, t.per_mirror[1].predicted_coverage);
  ASSERT_EQ(plan.scans.size(), 1u);
  EXPECT_EQ(plan.scans[0].mirror_index, 0);
  EXPECT_EQ(plan.unreachable, 0);
  EXPECT_LT(t.per_mirror[1].tilt_cmd_rad, 0.0);  // the +x mirror is seen at negative tilts

  // Only the small mirror: it is chosen, and sees less.
  const TiltPlan small = PlanTilts(cell, tilt, {mirrors[1]}, det);
  if (small.targets[0].reachable) {
    EXPECT_EQ(small.scans.at(0).mirror_index, 1);
    EXPECT_LT(small.targets[0].per_mirror[0].predicted_coverage, 0.8);
  } else {
    EXPECT_EQ(small.unreachable, 1);
  }

  // A target beside the mirror's reach (far along y): unreachable, with the reasons.
  OcclusionOptions far;
  far.max_regions = 1;
  datasets::CellConfig wide = cell;
  wide.mirrors.resize(1);
  const OcclusionDetection det_far =
      DetectOcclusions(wide, PlateScan(wide, {{Vec2(0.0, 0.8), 0.15, 0.4}}), far);
  ASSERT_EQ(det_far.regions.size(), 1u);
  const TiltPlan p_far = PlanTilts(wide, tilt, {mirrors[0]}, det_far);
  EXPECT_EQ(p_far.unreachable, 1);
  EXPECT_FALSE(p_far.targets[0].reachable);
  EXPECT_NE(p_far.targets[0].reason.find("mirror 0"), std::string::npos);
  EXPECT_TRUE(p_far.scans.empty());
}

TEST(TiltPlanning, OneScanServesTargetsOneTiltSees) {
  const datasets::CellConfig cell = SmallSensorCell();
  // Two plates side by side along y: the tilt axis is parallel to y, so one tilt aims at both.
  const std::vector<Plate> plates = {{Vec2(0.0, -0.3), 0.2, 0.7}, {Vec2(0.0, 0.3), 0.2, 0.7}};
  OcclusionOptions oo;
  oo.max_regions = 2;
  const OcclusionDetection det = DetectOcclusions(cell, PlateScan(cell, plates), oo);
  ASSERT_EQ(det.regions.size(), 2u);
  const geometry::TiltUnitModel tilt = cell.tilt.Nominal();
  const std::vector<PlanningMirror> mirrors = {
      MakePlanningMirror(cell, 0, datasets::NominalMirror(cell, 0).plane())};
  TiltPlanningOptions po;
  const TiltPlan merged = PlanTilts(cell, tilt, mirrors, det, po);
  po.merge_targets = false;
  const TiltPlan separate = PlanTilts(cell, tilt, mirrors, det, po);
  ASSERT_EQ(separate.scans.size(), 2u);
  ASSERT_EQ(merged.scans.size(), 1u);
  EXPECT_EQ(merged.scans[0].targets.size(), 2u);
  for (std::size_t k = 0; k < 2; ++k) {
    EXPECT_EQ(merged.targets[k].scan, 0);
    const MirrorAim at = CheckAimAtTilt(cell, tilt, mirrors[0], merged.targets[k].target_B,
                                        merged.scans[0].tilt_cmd_rad);
    EXPECT_TRUE(at.reachable) << at.reason;
    EXPECT_GE(merged.scans[0].predicted_coverage[k],
              0.9 * merged.targets[k].per_mirror[0].predicted_coverage);
  }
  // Two plates 1 m apart along x: one tilt between them still has both in the 60 deg field of
  // view; when targets must lie within 40 px (8 deg) of the image centre (image_margin_px = 120)
  // they need two scans.
  const std::vector<Plate> apart = {{Vec2(-0.4, 0.0), 0.2, 0.7}, {Vec2(0.6, 0.0), 0.2, 0.7}};
  const OcclusionDetection det2 = DetectOcclusions(cell, PlateScan(cell, apart), oo);
  ASSERT_EQ(det2.regions.size(), 2u);
  for (const double margin_px : {20.0, 120.0}) {
    TiltPlanningOptions o2;
    o2.image_margin_px = margin_px;
    const TiltPlan p2 = PlanTilts(cell, tilt, mirrors, det2, o2);
    EXPECT_EQ(p2.unreachable, 0) << p2.targets[0].reason << " | " << p2.targets[1].reason;
    std::printf("image margin %.0f px: %zu scan(s)\n", margin_px, p2.scans.size());
    if (margin_px > 100.0) {
      EXPECT_EQ(p2.scans.size(), 2u);
    }
    for (const PlannedScan& scan : p2.scans)
      for (std::size_t k = 0; k < scan.targets.size(); ++k) {
        const TargetPlan& t = p2.targets[scan.targets[k]];
        const MirrorAim at = CheckAimAtTilt(cell, tilt, mirrors[0], t.target_B, scan.tilt_cmd_rad, o2);
        EXPECT_TRUE(at.reachable) << at.reason;
        EXPECT_GE(scan.predicted_coverage[k], 0.9 * t.per_mirror[0].predicted_coverage);
      }
  }
}

TEST(TiltPlanning, BadInputIsRefused) {
  const datasets::CellConfig cell = datasets::DefaultCell();
  EXPECT_THROW(MakePlanningMirror(cell, 1, geometry::Plane{}), InputError);
  geometry::Plane bad;
  bad.n = Vec3(1.0, 1.0, 0.0);
  EXPECT_THROW(MakePlanningMirror(cell, 0, bad), InputError);
  EXPECT_THROW(PlanningTiltUnit(cell, -0.1), InputError);
  TiltPlanningOptions o;
  o.coverage_samples = 0;
  EXPECT_EQ(o.Validate().rfind("coverage_samples", 0), 0u);
  OcclusionDetection empty;
  EXPECT_THROW(PlanTilts(cell, cell.tilt.Nominal(), {}, empty), InputError);
  EXPECT_EQ(TiltPlanningOptions{}.Validate(), "");
}

}  // namespace
}  // namespace mirrorcal::pipeline
