#include "mirrorcal/calib/calibrate.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <iostream>
#include <sstream>

#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/metrics.hpp"
#include "calibrate_cases.hpp"

namespace mirrorcal::calib {
namespace {

using test_cases::Case;
using test_cases::Describe;
using test_cases::RunCase;


TEST(Calibrate, RecoversPlaneAndRadiusNoiseless) {
  test::SyntheticCell cell;
  const CalibrationSummary s = RunCase({3.0, -2.0, 0.02, 0.063, 0.0}, {}, &cell);
  ASSERT_TRUE(s.success) << Describe(s);
  const geometry::MirrorError e = geometry::ComputeMirrorError(s.plane, cell.true_mirror.plane());
  EXPECT_LT(e.rotation_rad, 0.01 * kDegToRad);
  EXPECT_LT(e.translation_m, 0.0005);
  EXPECT_TRUE(s.radius_estimated);
  EXPECT_NEAR(s.tilt_radius_m, 0.063, 0.0005);
}

TEST(Calibrate, RecoversPlaneAndRadiusWithNoise) {
  // Noise along every ray: 2 mm in the tilted views (ranges ~3.4 m), 1 mm in the direct view
  // (~2 m), as with the simulator's quadratic model. The synthetic cell is dominated by
  // horizontal surfaces, which leave the mirror's rotation about the vertical weakly
  // constrained, hence the looser bounds than on the simulated cell (docs/accuracy.md).
  test::SyntheticCell cell;
  const CalibrationSummary s = RunCase({-4.0, 2.5, -0.015, 0.058, 0.002, 0.001}, {}, &cell);
  ASSERT_TRUE(s.success) << Describe(s);
  const geometry::MirrorError e = geometry::ComputeMirrorError(s.plane, cell.true_mirror.plane());
  EXPECT_LT(e.rotation_rad, 0.1 * kDegToRad) << Describe(s);
  EXPECT_LT(e.translation_m, 0.002) << Describe(s);
  EXPECT_NEAR(s.tilt_radius_m, 0.058, 0.001) << Describe(s);
  EXPECT_GT(s.normal_std_rad, 0.0) << Describe(s);
  EXPECT_GT(s.radius_std_m, 0.0);
  EXPECT_GT(s.residual_rms_m, 0.0005);  // the noise shows in the residuals
  EXPECT_LT(s.residual_rms_m, 0.004);
}

TEST(Calibrate, ConvergesFromLargeDisplacementThroughRansac) {
  for (const Case& c : {Case{15.0, 0.0, 0.05, 0.06, 0.001}, Case{-15.0, 5.0, -0.05, 0.06, 0.001},
                        Case{5.0, -15.0, 0.03, 0.06, 0.001}}) {
    test::SyntheticCell cell;
    const CalibrationSummary s = RunCase(c, {}, &cell);
    ASSERT_TRUE(s.success) << Describe(s) << " (case " << c.horiz_deg << ", " << c.vert_deg << ")";
    const geometry::MirrorError e = geometry::ComputeMirrorError(s.plane, cell.true_mirror.plane());
    EXPECT_LT(e.rotation_rad, 0.05 * kDegToRad) << c.horiz_deg << " " << c.vert_deg;
    EXPECT_LT(e.translation_m, 0.002) << c.horiz_deg << " " << c.vert_deg;
  }
}

TEST(Calibrate, SingleTiltHoldsRadiusAtPriorWhenUnobservable) {
  CalibrationOptions o;
  o.use_direct_in_tilted = false;  // nothing but the mirror view: r trades off against d
  test::SyntheticCell cell;
  const CalibrationSummary s = RunCase({2.0, 1.0, 0.01, 0.06, 0.002}, o, &cell, 1);
  ASSERT_TRUE(s.success) << Describe(s);
  EXPECT_FALSE(s.radius_estimated) << Describe(s);
  EXPECT_FALSE(s.radius_observable);
  EXPECT_DOUBLE_EQ(s.tilt_radius_m, 0.06);
}

TEST(Calibrate, FailsWithReasonWhenMirrorIsCovered) {
  test::SyntheticCell cell = test::MakeSyntheticCell();
  CalibrationProblem pb = test::MakeProblem(cell, {45 * kDegToRad}, 0.0, 1);
  pb.nominal_mirror = cell.true_mirror;
  // Covering the mirror: drop every point seen through it.
  pb.reflection_scans[0].points_tilted.resize(3, 0);
  const CalibrationSummary s = Calibrate(pb);
  EXPECT_FALSE(s.success);
  EXPECT_EQ(s.termination, geometry::Termination::kNoOverlap);
  EXPECT_NE(s.failure_reason.find("mirror"), std::string::npos);
}

TEST(Calibrate, FailsOnEmptyDirectScanAndNoReflectionScan) {
  test::SyntheticCell cell = test::MakeSyntheticCell();
  CalibrationProblem pb = test::MakeProblem(cell, {45 * kDegToRad}, 0.0, 1);
  pb.nominal_mirror = cell.true_mirror;
  CalibrationProblem no_direct = pb;
  no_direct.direct_points_base = Points3::Constant(3, 10, std::nan(""));
  EXPECT_EQ(Calibrate(no_direct).termination, geometry::Termination::kNoData);
  CalibrationProblem no_refl = pb;
  no_refl.reflection_scans.clear();
  EXPECT_EQ(Calibrate(no_refl).termination, geometry::Termination::kNoData);
}

TEST(Calibrate, StructureGateFailsAPlaneThatLeavesTheStructureOff) {
  // The right plane brings ~44 % of this scene's structure within 1 cm of the direct surface
  // (occlusions and grazing angles keep the rest off); demanding 90 % must fail it, with the
  // counts in the reason, and without a plane.
  test::SyntheticCell cell = test::MakeSyntheticCell();
  CalibrationProblem pb = test::MakeProblem(cell, {40 * kDegToRad, 50 * kDegToRad}, 0.0005, 3);
  pb.nominal_mirror = test::Displace(cell.true_mirror, 2.0, -1.0, 0.01);
  CalibrationOptions o;
  const CalibrationSummary ok = Calibrate(pb, o);
  ASSERT_TRUE(ok.success) << ok.failure_reason;
  EXPECT_GT(ok.structure_support, 0.3);
  EXPECT_LT(ok.structure_support, 0.9);
  o.gates.min_structure_support = 0.9;
  const CalibrationSummary s = Calibrate(pb, o);
  EXPECT_FALSE(s.success);
  EXPECT_EQ(s.termination, geometry::Termination::kNoConvergence);
  EXPECT_NE(s.failure_reason.find("points above the floor"), std::string::npos) << s.failure_reason;
}

TEST(Calibrate, FailsWhenViewsDoNotOverlap) {
  test::SyntheticCell cell = test::MakeSyntheticCell();
  CalibrationProblem pb = test::MakeProblem(cell, {45 * kDegToRad}, 0.0, 1);
  pb.nominal_mirror = cell.true_mirror;
  // A direct scan of somewhere else entirely.
  pb.direct_points_base.colwise() += Vec3(5.0, 5.0, 0.0);
  const CalibrationSummary s = Calibrate(pb);
  EXPECT_FALSE(s.success);
  EXPECT_FALSE(s.failure_reason.empty());
}

TEST(CalibrationOptions, ValidateNamesTheField) {
  CalibrationOptions o;
  EXPECT_EQ(o.Validate(), "");
  o.nls.huber_m = -1;
  EXPECT_EQ(o.Validate().rfind("nls.huber_m", 0), 0u);
  for (double bad : {-0.1, 1.0, std::nan("")}) {
    CalibrationOptions g;
    g.gates.min_structure_support = bad;
    EXPECT_EQ(g.Validate().rfind("gates.min_structure_support", 0), 0u) << bad;
  }
  test::SyntheticCell cell = test::MakeSyntheticCell(0.05);
  CalibrationProblem pb = test::MakeProblem(cell, {45 * kDegToRad}, 0.0, 1);
  try {
    Calibrate(pb, o);
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_EQ(e.field(), "nls.huber_m");
  }
}

}  // namespace
}  // namespace mirrorcal::calib
