// The re-aim (calib/reaim.hpp): a +15 deg tip with +5 deg of yaw sends the tilts aimed with the
// nominal mirror over the cell; the coarse estimate from that capture finds the tip, the tilts
// are re-aimed and a second capture is calibrated. Full resolution (the corner's numbers in
// docs/accuracy.md are full resolution), so heavy.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "mirrorcal/calib/capture_problem.hpp"
#include "mirrorcal/calib/reaim.hpp"
#include "mirrorcal/datasets/simulated_calibration.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/metrics.hpp"

namespace mirrorcal::calib {
namespace {

TEST(Reaim, TippedUpAndTurnedMirrorIsReaimedAndNeverWrong) {
  datasets::CellConfig cell = datasets::DefaultCell();
  datasets::MirrorDisplacement d;
  d.rot_horizontal_rad = 15.0 * kDegToRad;
  d.rot_vertical_rad = 5.0 * kDegToRad;
  cell.mirrors[0].displacement = d;
  const datasets::SceneState state = datasets::SceneState::FromCell(cell);
  const std::vector<double> nominal_tilts = datasets::AutoReflectionTilts(cell, state);
  datasets::SimulatedCalibration sim;
  int captures = 0;
  const CaptureAtTilts capture = [&](const std::vector<double>& tilts) {
    ++captures;
    sim = datasets::SimulateCalibration(cell, d, tilts, 1);
    return sim.capture;
  };
  const ReaimedCalibration rc = CalibrateWithReaim(cell, state, nominal_tilts, capture);
  // The first capture cannot be calibrated: an explicit failure, not a wrong mirror.
  EXPECT_FALSE(rc.first.success);
  EXPECT_EQ(rc.first.termination, geometry::Termination::kNoOverlap) << rc.first.failure_reason;
  ASSERT_TRUE(rc.coarse.ok) << rc.coarse.message;
  // The coarse mirror has the tip of the truth within a degree (its turn about the vertical
  // axis stays nominal: 5 deg off): close enough to aim with.
  const Vec3 u = datasets::NominalMirror(cell, 0).u.normalized();
  auto tip_of = [&](const Vec3& n) { return std::atan2(n.dot(Vec3::UnitZ().cross(u)), n.z()); };
  EXPECT_NEAR(tip_of(rc.coarse.plane.n), tip_of(sim.true_plane.n), 1.0 * kDegToRad)
      << rc.coarse.message;
  EXPECT_LT(std::acos(std::min(1.0, rc.coarse.plane.n.dot(sim.true_plane.n))), 6.0 * kDegToRad);
  ASSERT_TRUE(rc.reaimed);
  EXPECT_EQ(captures, 2);
  ASSERT_EQ(rc.reaimed_tilts_rad.size(), static_cast<std::size_t>(ReaimOptions{}.tilt_count));
  EXPECT_GT(std::abs(rc.reaimed_tilts_rad[0] - nominal_tilts[0]), 5.0 * kDegToRad);
  // With three tilts chosen by predicted overlap this corner (noise seed 1) calibrates right
  // (bench_init_range: 0.015 deg, 0.42 mm; docs/accuracy.md "The basin's corners"); 3 of the 24
  // corners still fail, explicitly.
  ASSERT_TRUE(rc.summary.success) << rc.summary.failure_reason;
  const geometry::MirrorError e = geometry::ComputeMirrorError(rc.summary.plane, sim.true_plane);
  EXPECT_LT(e.rotation_rad, 0.1 * kDegToRad);
  EXPECT_LT(e.translation_m, 0.002);
  EXPECT_NEAR(rc.summary.tilt_radius_m, sim.true_radius_m, 0.0005);
  EXPECT_LE(rc.summary.free_space_contradiction, GateOptions{}.max_free_space_contradiction);
}

TEST(Reaim, SuccessOnTheFirstCaptureTakesNoSecond) {
  const datasets::CellConfig cell = datasets::DefaultCell();
  datasets::MirrorDisplacement d;
  d.rot_horizontal_rad = 2.0 * kDegToRad;
  const datasets::SceneState state = datasets::SceneState::FromCell(cell);
  int captures = 0;
  datasets::RenderOptions render;
  render.decimation = 2;
  const ReaimedCalibration rc = CalibrateWithReaim(
      cell, state, datasets::AutoReflectionTilts(cell, state),
      [&](const std::vector<double>& tilts) {
        ++captures;
        return datasets::SimulateCalibration(cell, d, tilts, 2, render).capture;
      });
  EXPECT_TRUE(rc.summary.success) << rc.summary.failure_reason;
  EXPECT_FALSE(rc.reaimed);
  EXPECT_EQ(captures, 1);
}

TEST(ReaimOptions, ValidateNamesTheField) {
  ReaimOptions o;
  EXPECT_EQ(o.Validate(), "");
  o.coarse_min_points = 5;
  EXPECT_EQ(o.Validate().rfind("coarse_min_points:", 0), 0u);
  o = {};
  o.coarse_min_support = 1.5;
  EXPECT_EQ(o.Validate().rfind("coarse_min_support:", 0), 0u);
  o = {};
  o.tilt_count = 0;
  EXPECT_EQ(o.Validate().rfind("tilt_count:", 0), 0u);
}

// The one trigger of CalibrateWithReaim and the nightly job: no overlap, or the free-space
// gate's rejection (a no-convergence failure whose contradicted share is over the limit); never
// a success, another failure, a share at the limit, or with the re-aim disabled.
TEST(ShouldReaim, NoOverlapOrTheFreeSpaceGateAndNothingElse) {
  const CalibrationOptions o;
  const ReaimOptions on;
  ReaimOptions off;
  off.enabled = false;
  const double limit = o.gates.max_free_space_contradiction;
  CalibrationSummary s;
  s.success = false;
  s.termination = geometry::Termination::kNoOverlap;
  EXPECT_TRUE(ShouldReaim(s, o, on));
  EXPECT_FALSE(ShouldReaim(s, o, off));
  s.termination = geometry::Termination::kNoConvergence;
  s.free_space_contradiction = limit + 0.01;
  EXPECT_TRUE(ShouldReaim(s, o, on));
  EXPECT_FALSE(ShouldReaim(s, o, off));
  s.free_space_contradiction = limit;  // at the limit the gate passes: another reason failed it
  EXPECT_FALSE(ShouldReaim(s, o, on));
  s.free_space_contradiction = limit + 0.01;
  s.termination = geometry::Termination::kInitialisationFailed;
  EXPECT_FALSE(ShouldReaim(s, o, on));
  s.termination = geometry::Termination::kResidualTooHigh;
  EXPECT_FALSE(ShouldReaim(s, o, on));
  s.success = true;
  s.termination = geometry::Termination::kConverged;
  EXPECT_FALSE(ShouldReaim(s, o, on));
}

TEST(AutoReflectionTilts, ThroughTheNominalPlaneEqualsTheNominalTilts) {
  const datasets::CellConfig cell = datasets::DefaultCell();
  const datasets::SceneState state = datasets::SceneState::FromCell(cell);
  const geometry::Plane nominal = datasets::NominalMirror(cell, 0).plane();
  EXPECT_EQ(datasets::AutoReflectionTilts(cell, state, nominal, 2),
            datasets::AutoReflectionTilts(cell, state));
  EXPECT_THROW(datasets::AutoReflectionTilts(cell, state, geometry::Plane{Vec3(1, 1, 0), 0.5}, 2),
               InputError);
}

// The displacement that puts the mirror on a plane, against the displacement the plane came
// from, over the initialisation range and beyond.
TEST(DisplacementOntoPlane, RecoversTheDisplacementOfThePlane) {
  const datasets::CellConfig cell = datasets::DefaultCell();
  const Vec3 n0 = datasets::NominalMirror(cell, 0).normal;
  for (const double h : {-20.0, -15.0, 0.0, 7.5, 15.0})
    for (const double v : {-5.0, 0.0, 5.0})
      for (const double s : {-0.1, 0.0, 0.05}) {
        datasets::MirrorDisplacement d;
        d.rot_horizontal_rad = h * kDegToRad;
        d.rot_vertical_rad = v * kDegToRad;
        d.translation_m = s * n0;
        const geometry::Plane plane = datasets::DisplacedMirror(cell.mirrors[0], d).plane();
        const datasets::MirrorDisplacement e = DisplacementOntoPlane(cell, 0, plane);
        EXPECT_NEAR(e.rot_horizontal_rad, d.rot_horizontal_rad, 1e-9) << h << " " << v << " " << s;
        EXPECT_NEAR(e.rot_vertical_rad, d.rot_vertical_rad, 1e-9) << h << " " << v << " " << s;
        // The translation may differ by a glide along the plane; the plane may not.
        const geometry::Plane back = datasets::DisplacedMirror(cell.mirrors[0], e).plane();
        const geometry::Plane a = plane.Canonical(), b = back.Canonical();
        EXPECT_LT((a.n - b.n).norm(), 1e-9);
        EXPECT_NEAR(a.d, b.d, 1e-9);
      }
  EXPECT_THROW(DisplacementOntoPlane(cell, static_cast<int>(cell.mirrors.size()),
                                     datasets::NominalMirror(cell, 0).plane()),
               InputError);
  EXPECT_THROW(DisplacementOntoPlane(cell, 0, geometry::Plane{Vec3(NAN, 0, 0), 1.0}), InputError);
  EXPECT_THROW(DisplacementOntoPlane(cell, 0, geometry::Plane{Vec3(2, 0, 0), 1.0}), InputError);
}

}  // namespace
}  // namespace mirrorcal::calib
