#include "mirrorcal/calib/calibrate.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <iostream>
#include <sstream>

#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/metrics.hpp"
#include "synthetic_scene.hpp"

namespace mirrorcal::calib {
namespace {


// Everything a failing assertion should show about a run.
std::string Describe(const CalibrationSummary& s) {
  std::ostringstream os;
  os << "[" << s.termination << "] " << s.failure_reason << " | points: virtual "
     << s.points.virtual_raw << " -> " << s.points.virtual_selected << ", tilted-direct "
     << s.points.tilted_direct_raw << " -> " << s.points.tilted_direct_selected << ", target "
     << s.points.target << ", ambiguous " << s.points.ambiguous << " | ransac inliers "
     << s.ransac_inliers << ", icp it " << s.icp_iterations << ", outer " << s.outer_iterations
     << ", inliers " << s.inliers << " (" << s.inlier_ratio << "), rms " << s.residual_rms_m * 1e3
     << " mm, r " << s.tilt_radius_m * 1e3 << " mm, std: normal " << s.normal_std_rad * kRadToDeg
     << " deg, d " << s.offset_std_m * 1e3 << " mm, r " << s.radius_std_m * 1e3 << " mm, corr(d,r) "
     << s.covariance_tangent(2, 3) / std::sqrt(s.covariance_tangent(2, 2) * s.covariance_tangent(3, 3));
  return os.str();
}

struct Case {
  double horiz_deg, vert_deg, shift_m, true_r, sigma_m;
  double sigma_direct_m = -1.0;  ///< noise of the direct scan; -1: same as sigma_m
};

CalibrationSummary RunCase(const Case& c, CalibrationOptions o, test::SyntheticCell* cell_out = nullptr,
                       int n_tilts = 2, std::uint64_t noise_seed = 7) {
  test::SyntheticCell cell = test::MakeSyntheticCell();
  const geometry::MirrorRectangle nominal = cell.true_mirror;
  cell.true_mirror = test::Displace(nominal, c.horiz_deg, c.vert_deg, c.shift_m);
  cell.true_r = c.true_r;
  std::vector<double> tilts = {45 * kDegToRad, 56 * kDegToRad};
  tilts.resize(n_tilts);
  CalibrationProblem pb = test::MakeProblem(cell, tilts, c.sigma_m, noise_seed, c.sigma_direct_m);
  pb.nominal_mirror = nominal;
  if (cell_out) *cell_out = cell;
  return Calibrate(pb, o);
}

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

TEST(Calibrate, ReportedStdMatchesTheSpreadOverNoiseSeeds) {
  // The uncertainty is honest when the reported std agrees with the spread of the estimate over
  // independent noise draws. Same mirror, 8 noise seeds. The normal's figure is the RMS angle to
  // the mean normal (what normal_std_rad reports: Ceres' sphere tangent is twice the angle, a
  // factor of 2 this test once caught); d and r use the sample std. With 8 seeds the observed
  // std is itself uncertain by ~25 %, hence the factor-2 band of the acceptance protocol.
  constexpr int kSeeds = 8;
  std::vector<Vec3> normals;
  std::vector<double> d, r, rep_n, rep_d, rep_r;
  for (int seed = 1; seed <= kSeeds; ++seed) {
    const CalibrationSummary s =
        RunCase({-4.0, 2.5, -0.015, 0.058, 0.002, 0.001}, {}, nullptr, 2, seed);
    ASSERT_TRUE(s.success) << Describe(s);
    ASSERT_TRUE(s.radius_estimated) << Describe(s);
    normals.push_back(s.plane.n);
    d.push_back(s.plane.d);
    r.push_back(s.tilt_radius_m);
    rep_n.push_back(s.normal_std_rad);
    rep_d.push_back(s.offset_std_m);
    rep_r.push_back(s.radius_std_m);
  }
  auto mean = [](const std::vector<double>& v) {
    double m = 0.0;
    for (double x : v) m += x;
    return m / v.size();
  };
  auto sample_std = [&](const std::vector<double>& v) {
    const double m = mean(v);
    double ss = 0.0;
    for (double x : v) ss += (x - m) * (x - m);
    return std::sqrt(ss / (v.size() - 1));
  };
  Vec3 n_mean = Vec3::Zero();
  for (const Vec3& n : normals) n_mean += n;
  n_mean.normalize();
  double ss = 0.0;
  for (const Vec3& n : normals) ss += std::pow(std::acos(std::min(1.0, n.dot(n_mean))), 2);
  const double obs_n = std::sqrt(ss / (kSeeds - 1));
  const double ratio_n = mean(rep_n) / obs_n;
  const double ratio_d = mean(rep_d) / sample_std(d);
  const double ratio_r = mean(rep_r) / sample_std(r);
  const std::string msg = "ratios reported/observed: normal " + std::to_string(ratio_n) +
                          ", offset " + std::to_string(ratio_d) + ", radius " +
                          std::to_string(ratio_r);
  EXPECT_GT(ratio_n, 0.5) << msg;
  EXPECT_LT(ratio_n, 2.0) << msg;
  EXPECT_GT(ratio_d, 0.5) << msg;
  EXPECT_LT(ratio_d, 2.0) << msg;
  EXPECT_GT(ratio_r, 0.5) << msg;
  EXPECT_LT(ratio_r, 2.0) << msg;
  std::cout << msg << "\n";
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
