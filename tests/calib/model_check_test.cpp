// The model check (ModelMisfit): its statistics are zero within their jackknife std on captures
// that fit the model, and flag a tilt axis off y (the bow and the glass are measured on the
// simulator's captures, bench_scene_grid --realism; the synthetic cell's mirror is seen over too
// small a part of its height for a bow to show).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <string>

#include "calibrate_cases.hpp"
#include "mirrorcal/calib/calibrate.hpp"
#include "mirrorcal/geometry/metrics.hpp"

namespace mirrorcal::calib {
namespace {

using test_cases::Describe;

struct Checked {
  CalibrationSummary summary;
  geometry::MirrorError error;  // against the synthetic cell's true mirror
};

Checked RunChecked(const test::ModelDeparture& departure, std::uint64_t seed,
                   double sigma_m = 0.002, double sigma_direct_m = 0.001,
                   const CalibrationOptions& o = {}) {
  test::SyntheticCell cell = test::MakeSyntheticCell();
  const geometry::MirrorRectangle nominal = cell.true_mirror;
  cell.true_mirror = test::Displace(nominal, 2.0, -1.5, 0.01);
  cell.true_r = 0.061;
  CalibrationProblem pb = test::MakeProblem(cell, {45 * kDegToRad, 56 * kDegToRad}, sigma_m, seed,
                                            sigma_direct_m, departure);
  pb.nominal_mirror = nominal;
  Checked c;
  c.summary = Calibrate(pb, o);  // the check is on by default
  c.error = geometry::ComputeMirrorError(c.summary.plane, cell.true_mirror.plane());
  return c;
}

const MisfitTerm* Find(const ModelMisfit& m, const std::string& name) {
  for (const MisfitTerm& t : m.terms)
    if (t.name == name) return &t;
  return nullptr;
}

TEST(ModelCheck, TestedStatisticsAreZeroWithinTheLimitOnCleanCaptures) {
  const MisfitOptions defaults;
  for (std::uint64_t seed : {3u, 11u, 29u}) {
    const CalibrationSummary s = RunChecked({}, seed).summary;
    ASSERT_TRUE(s.success) << Describe(s);
    ASSERT_TRUE(s.misfit.computed) << "seed " << seed;
    EXPECT_FALSE(s.misfit.flagged) << "seed " << seed << ": " << s.misfit.worst << " z "
                                   << s.misfit.max_abs_z;
    int tested = 0;
    for (const MisfitTerm& t : s.misfit.terms) {
      // Every statistic has its jackknife std but the free-space share (reported, no std).
      if (t.name != "free_space_in_front") {
        EXPECT_GT(t.std, 0.0) << t.name;
      }
      if (!t.tested) continue;
      ++tested;
      EXPECT_LT(std::abs(t.z()), defaults.z_limit) << "seed " << seed << ": " << t.name << " "
                                                   << t.value << " +- " << t.std << " " << t.unit;
    }
    EXPECT_GE(tested, 5);  // the tilts' refits and the one-effect terms
    EXPECT_NE(Find(s.misfit, "tilts_0_1_offset"), nullptr);
  }
}

TEST(ModelCheck, FlagsATiltAxisOffY) {
  test::ModelDeparture axis;
  axis.axis_about_x_rad = 0.3 * kDegToRad;
  const Checked c = RunChecked(axis, 3);
  const CalibrationSummary& s = c.summary;
  ASSERT_TRUE(s.success) << Describe(s);
  ASSERT_TRUE(s.misfit.computed);
  EXPECT_TRUE(s.misfit.flagged) << s.misfit.worst << " z " << s.misfit.max_abs_z;
  // Flagged because it matters: the estimate is off the truth beyond the rotational target
  // (0.03 deg), and the flagged statistic's shift is beyond the minimum effect.
  EXPECT_GT(c.error.rotation_rad * kRadToDeg, 0.03);
  const MisfitTerm* flagged = Find(s.misfit, s.misfit.flagged_term);
  ASSERT_NE(flagged, nullptr) << s.misfit.flagged_term;
  EXPECT_TRUE(flagged->matters);
  EXPECT_GT(std::abs(flagged->z()), MisfitOptions().z_limit);
  ASSERT_NE(Find(s.misfit, "tilt_axis_x"), nullptr);
  // The tilt-unit statistics say why: the axis terms or the tilts' own refits (which of them
  // crosses the limit depends on how far stage 7 absorbs the turn into the plane; after its
  // Jacobian fix the per-tilt refits carry it: tilt_axis_x alone read z 2.1 here).
  std::string all;
  double tilt_z = 0.0;
  for (const MisfitTerm& t : s.misfit.terms) {
    all += t.name + " z " + std::to_string(t.z()) + "; ";
    if (t.tested && (t.name.rfind("tilt_axis_", 0) == 0 || t.name.rfind("tilts_", 0) == 0))
      tilt_z = std::max(tilt_z, std::abs(t.z()));
  }
  EXPECT_GT(tilt_z, MisfitOptions().z_limit) << all;
}

// Noise-free, the jackknife stds shrink towards 0 while the estimator's own discretisation
// structure does not, so statistics can be significant on a capture that fits: the size test
// (the shift of the calibration each statistic implies, MisfitOptions::min_*) keeps them from
// being a misfit. The estimate is at the truth, and every statistic's shift is far below what
// matters to the accuracy targets.
TEST(ModelCheck, NoiseFreeCleanCaptureIsNotFlagged) {
  for (std::uint64_t seed : {3u, 11u}) {
    const Checked c = RunChecked({}, seed, 0.0, 0.0);
    const CalibrationSummary& s = c.summary;
    ASSERT_TRUE(s.success) << Describe(s);
    ASSERT_TRUE(s.misfit.computed);
    EXPECT_FALSE(s.misfit.flagged) << s.misfit.flagged_term << " z " << s.misfit.flagged_z;
    EXPECT_LT(c.error.rotation_rad * kRadToDeg, 0.002);
    EXPECT_LT(c.error.translation_m, 1e-4);
    for (const MisfitTerm& t : s.misfit.terms) {
      if (!t.tested) continue;
      EXPECT_FALSE(t.matters) << t.name << " shift " << t.shift_rotation_deg << " deg "
                              << t.shift_translation_mm << " mm, z " << t.z();
    }
  }
}

// Significance alone (the minimum effects at 0): the old verdict, which the size test only
// narrows; a tilt axis 0.3 deg off is flagged either way.
TEST(ModelCheck, SizeTestOnlyNarrowsTheSignificanceTest) {
  test::ModelDeparture axis;
  axis.axis_about_x_rad = 0.3 * kDegToRad;
  CalibrationOptions o;
  o.misfit.min_rotation_deg = 0.0;
  o.misfit.min_translation_mm = 0.0;
  o.misfit.min_radius_mm = 0.0;
  const CalibrationSummary a = RunChecked(axis, 3, 0.002, 0.001, o).summary;
  const CalibrationSummary b = RunChecked(axis, 3).summary;
  ASSERT_TRUE(a.success && b.success);
  EXPECT_EQ(a.misfit.flagged, a.misfit.significant);
  EXPECT_TRUE(a.misfit.flagged);
  EXPECT_TRUE(b.misfit.flagged);
  EXPECT_EQ(a.misfit.max_abs_z, b.misfit.max_abs_z);  // same statistics
  // Off: not computed, nothing flagged.
  o = CalibrationOptions();
  o.misfit.enabled = false;
  const CalibrationSummary off = RunChecked(axis, 3, 0.002, 0.001, o).summary;
  EXPECT_FALSE(off.misfit.computed);
  EXPECT_FALSE(off.misfit.flagged);
}

TEST(ModelCheck, OptionsValidateNamesTheField) {
  MisfitOptions o;
  o.tile_bins = 0;
  EXPECT_NE(o.Validate().find("tile_bins"), std::string::npos);
  o = MisfitOptions();
  o.min_groups = 1;
  EXPECT_NE(o.Validate().find("min_groups"), std::string::npos);
  o = MisfitOptions();
  EXPECT_EQ(o.Validate(), "");
  EXPECT_TRUE(o.enabled);
  o.min_rotation_deg = -0.01;
  EXPECT_NE(o.Validate().find("min_rotation_deg"), std::string::npos);
  o = MisfitOptions();
  o.min_translation_mm = NAN;
  EXPECT_NE(o.Validate().find("min_translation_mm"), std::string::npos);
  o = MisfitOptions();
  o.min_radius_mm = -1.0;
  EXPECT_NE(o.Validate().find("min_radius_mm"), std::string::npos);
  o = MisfitOptions();
  o.floor_band_m = 0.0;
  EXPECT_NE(o.Validate().find("floor_band_m"), std::string::npos);
  for (const double limit : {0.0, 101.0, double(NAN)}) {
    o = MisfitOptions();
    o.max_free_space_in_front_percent = limit;
    EXPECT_NE(o.Validate().find("max_free_space_in_front_percent"), std::string::npos) << limit;
  }
}

}  // namespace
}  // namespace mirrorcal::calib
