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

namespace mirrorcal::calib {
namespace {

using test_cases::Describe;

CalibrationSummary RunChecked(const test::ModelDeparture& departure, std::uint64_t seed) {
  test::SyntheticCell cell = test::MakeSyntheticCell();
  const geometry::MirrorRectangle nominal = cell.true_mirror;
  cell.true_mirror = test::Displace(nominal, 2.0, -1.5, 0.01);
  cell.true_r = 0.061;
  CalibrationProblem pb = test::MakeProblem(cell, {45 * kDegToRad, 56 * kDegToRad}, 0.002, seed,
                                            0.001, departure);
  pb.nominal_mirror = nominal;
  CalibrationOptions o;
  o.misfit.enabled = true;
  return Calibrate(pb, o);
}

const MisfitTerm* Find(const ModelMisfit& m, const std::string& name) {
  for (const MisfitTerm& t : m.terms)
    if (t.name == name) return &t;
  return nullptr;
}

TEST(ModelCheck, TestedStatisticsAreZeroWithinTheLimitOnCleanCaptures) {
  const MisfitOptions defaults;
  for (std::uint64_t seed : {3u, 11u, 29u}) {
    const CalibrationSummary s = RunChecked({}, seed);
    ASSERT_TRUE(s.success) << Describe(s);
    ASSERT_TRUE(s.misfit.computed) << "seed " << seed;
    EXPECT_FALSE(s.misfit.flagged) << "seed " << seed << ": " << s.misfit.worst << " z "
                                   << s.misfit.max_abs_z;
    int tested = 0;
    for (const MisfitTerm& t : s.misfit.terms) {
      EXPECT_GT(t.std, 0.0) << t.name;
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
  const CalibrationSummary s = RunChecked(axis, 3);
  ASSERT_TRUE(s.success) << Describe(s);
  ASSERT_TRUE(s.misfit.computed);
  EXPECT_TRUE(s.misfit.flagged) << s.misfit.worst << " z " << s.misfit.max_abs_z;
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

TEST(ModelCheck, OptionsValidateNamesTheField) {
  MisfitOptions o;
  o.tile_bins = 0;
  EXPECT_NE(o.Validate().find("tile_bins"), std::string::npos);
  o = MisfitOptions();
  o.min_groups = 1;
  EXPECT_NE(o.Validate().find("min_groups"), std::string::npos);
}

}  // namespace
}  // namespace mirrorcal::calib
