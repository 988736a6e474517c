// Calibration on the simulated cell (the digital twin) against its ground truth, at half
// resolution to keep the suite fast. The full-resolution acceptance protocol is
// bench/bench_calibration (docs/accuracy.md).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "mirrorcal/geometry/frames.hpp"
#include "mirrorcal/geometry/mirror.hpp"
#include "mirrorcal/geometry/metrics.hpp"
#include "mirrorcal/datasets/scene_grid.hpp"
#include "mirrorcal/datasets/simulated_calibration.hpp"
#include "mirrorcal/calib/capture_problem.hpp"

namespace mirrorcal::calib {
namespace {


struct SimRun {
  datasets::SimulatedCalibration sim;
  calib::CalibrationProblem problem;
};

SimRun Simulate(double rot_h_deg, double rot_v_deg, double shift_m, std::uint64_t seed,
                int decimation = 2) {
  const datasets::CellConfig cell = datasets::DefaultCell();
  datasets::MirrorDisplacement d;
  d.rot_horizontal_rad = rot_h_deg * kDegToRad;
  d.rot_vertical_rad = rot_v_deg * kDegToRad;
  d.translation_m = shift_m * cell.mirrors[0].normal;
  datasets::RenderOptions ro;
  ro.decimation = decimation;
  SimRun run{datasets::SimulateCalibration(cell, d, {}, seed, ro), {}};
  run.problem = calib::MakeCalibrationProblem(cell, {run.sim.capture});
  return run;
}

TEST(CalibrationOnSimulator, ConstrainedRecoversDisplacedMirror) {
  for (const auto& [h, v, t] : {std::tuple{3.0, 0.0, 0.01}, std::tuple{-8.0, 4.0, -0.02}}) {
    const SimRun run = Simulate(h, v, t, 5);
    const calib::CalibrationSummary s = calib::Calibrate(run.problem);
    ASSERT_TRUE(s.success) << s.failure_reason;
    const geometry::MirrorError e = geometry::ComputeMirrorError(s.plane, run.sim.true_plane);
    EXPECT_LT(e.rotation_rad, 0.06 * kDegToRad) << h << " " << v;
    EXPECT_LT(e.translation_m, 0.0015) << h << " " << v;
    EXPECT_NEAR(s.tilt_radius_m, run.sim.true_radius_m, 0.0005);
    // The nominal model was far off: the calibration did the work.
    EXPECT_GT(geometry::ComputeMirrorError(run.problem.nominal_mirror.plane(), run.sim.true_plane)
                  .rotation_rad,
              4.0 * kDegToRad);
  }
}

TEST(CalibrationOnSimulator, ConvergesFromFifteenDegreesAndFiftyMillimetres) {
  // The required range of the initialisation (+-15 deg, +-50 mm), at half resolution.
  // - About the mirror's vertical axis: the floor and the box tops do not see the turn (a
  //   vertical mirror maps horizontal planes onto themselves), RANSAC, which counts mostly floor
  //   inliers, lands degrees off, and before the turn/shift scan these runs reported a wrong
  //   mirror (8-11 deg off) as a success.
  // - Tipped up about the horizontal axis: the mirror sends most rays above the cell (~6 % of
  //   the usual reflected points remain), RANSAC and both ICP starts fail, and only the tip scan
  //   on the floor finds the basin. Fewer points: a looser tolerance.
  struct Run {
    double h, v, t, rot_tol_deg, trans_tol_m;
  };
  for (const Run& c : {Run{0.0, 15.0, 0.0, 0.06, 0.0015}, Run{0.0, -15.0, -0.05, 0.06, 0.0015},
                       Run{-15.0, 0.0, 0.05, 0.06, 0.0015}, Run{10.0, 0.0, 0.05, 0.06, 0.0015},
                       Run{15.0, 0.0, 0.05, 0.1, 0.0025}}) {
    const SimRun run = Simulate(c.h, c.v, c.t, 8);
    const calib::CalibrationSummary s = calib::Calibrate(run.problem);
    ASSERT_TRUE(s.success) << s.failure_reason << " (" << c.h << ", " << c.v << ", " << c.t << ")";
    const geometry::MirrorError e = geometry::ComputeMirrorError(s.plane, run.sim.true_plane);
    EXPECT_LT(e.rotation_rad, c.rot_tol_deg * kDegToRad) << c.h << " " << c.v << " " << c.t;
    EXPECT_LT(e.translation_m, c.trans_tol_m) << c.h << " " << c.v << " " << c.t;
  }
}

TEST(CalibrationOnSimulator, NoiseFreeScenesCalibrateWithoutBias) {
  // Without range noise the only error left is the estimator's own bias. Three scenes of the
  // grid (no box, 2 boxes, 6 boxes; varied robot pose and mirror), full resolution. Before the
  // tangential gate (NlsOptions::tangential_gate_factor) these gave 0.003-0.012 deg and
  // 0.35-0.6 mm: pairs past the edge of the direct view's samples on the curved links.
  const datasets::CellConfig cell = datasets::DefaultCell();
  datasets::RenderOptions ro;
  ro.noise = false;
  for (const int index : {0, 4, 7}) {
    const datasets::SceneSample scene =
        datasets::DrawScenes(cell, datasets::SceneGridOptions{}, 1, index)[0];
    const datasets::SimulatedCalibration sim = datasets::SimulateScene(cell, scene, ro);
    const calib::CalibrationSummary s =
        calib::Calibrate(calib::MakeCalibrationProblem(sim.cell, {sim.capture}));
    ASSERT_TRUE(s.success) << s.failure_reason << " " << datasets::Describe(scene);
    const geometry::MirrorError e = geometry::ComputeMirrorError(s.plane, sim.true_plane);
    EXPECT_LT(e.rotation_rad, 0.002 * kDegToRad) << datasets::Describe(scene);
    EXPECT_LT(e.translation_m, 0.0001) << datasets::Describe(scene);
    EXPECT_LT(std::abs(s.tilt_radius_m - sim.true_radius_m), 0.00002) << datasets::Describe(scene);
    // The model check (on by default) does not call a clean noise-free capture a misfit: its
    // jackknife stds shrink with the noise and scene 0 reads a bow term at z ~10, but what it
    // would move the calibration by is below the minimum effect (MisfitOptions::min_*).
    ASSERT_TRUE(s.misfit.computed) << datasets::Describe(scene);
    EXPECT_FALSE(s.misfit.flagged) << s.misfit.flagged_term << " z " << s.misfit.flagged_z << " "
                                   << datasets::Describe(scene);
    for (const calib::MisfitTerm& t : s.misfit.terms)
      if (t.tested) {
        EXPECT_LT(t.shift_rotation_deg, calib::MisfitOptions().min_rotation_deg) << t.name;
        EXPECT_LT(t.shift_translation_mm, calib::MisfitOptions().min_translation_mm) << t.name;
      }
  }
}

TEST(CalibrationOnSimulator, StartSearchPrefersThePlaneThatExplainsItsStructure) {
  // Scene 15 of the grid (0 boxes, tip 3 deg, yaw +4.6 deg) with its second noise seed, as
  // bench_scene_grid --first 15 --seeds 2 draws it, full resolution: RANSAC's plane is 4.4 deg
  // off in yaw, its ICP lands 1.4 deg past the truth (6 of 139 structure points supporting),
  // and the nominal start's ICP loses the tip (33 of 7459 "structure" points: the whole floor,
  // lifted off the floor). Ranked by the support alone the search kept the latter and failed
  // the structure gate (0.71 %); ranked first by whether the plane explains its structure it
  // continues from the RANSAC start and reaches the truth.
  const datasets::CellConfig cell = datasets::DefaultCell();
  datasets::SceneSample scene = datasets::DrawScenes(cell, datasets::SceneGridOptions{}, 1, 15)[0];
  scene.noise_seed += 0x9E3779B97F4A7C15ULL;  // the bench's second seed
  const datasets::SimulatedCalibration sim = datasets::SimulateScene(cell, scene);
  const calib::CalibrationSummary s =
      calib::Calibrate(calib::MakeCalibrationProblem(sim.cell, {sim.capture}));
  ASSERT_TRUE(s.success) << s.failure_reason << " " << datasets::Describe(scene);
  const geometry::MirrorError e = geometry::ComputeMirrorError(s.plane, sim.true_plane);
  // Measured 0.0079 deg, 0.20 mm; the wrong minima are degrees and centimetres away.
  EXPECT_LT(e.rotation_rad, 0.03 * kDegToRad) << datasets::Describe(scene);
  EXPECT_LT(e.translation_m, 0.001) << datasets::Describe(scene);
  EXPECT_GT(s.structure_support, 0.2);
}

// Issue 10 point 4: under a departure the estimator does not absorb, the result says so. A 4 mm
// second-surface glass moves grid scene 0's estimate 13 mm, and the check flags it
// (mirror_glass); the same scene and scene 5 without glass are not flagged. (With glass, scene
// 5 ends 54 mm off and is NOT flagged: stage 7's minimum keeps only the pairs that agree with
// it; docs/accuracy.md, "Model misfit". Not asserted: it is the open case.)
TEST(CalibrationOnSimulator, ModelCheckFlagsSecondSurfaceGlassAndNotTheCleanScene) {
  datasets::CellConfig glass = datasets::DefaultCell();
  glass.simulation.mirror_glass.thickness_m = 0.004;
  struct Case {
    int index;
    bool with_glass;
  };
  for (const Case c : {Case{0, true}, Case{0, false}, Case{5, false}}) {
    const datasets::CellConfig cell = c.with_glass ? glass : datasets::DefaultCell();
    const datasets::SceneSample scene =
        datasets::DrawScenes(cell, datasets::SceneGridOptions{}, 1, c.index)[0];
    const datasets::SimulatedCalibration sim = datasets::SimulateScene(cell, scene, {});
    const calib::CalibrationSummary s =
        calib::Calibrate(calib::MakeCalibrationProblem(sim.cell, {sim.capture}));
    ASSERT_TRUE(s.success) << s.failure_reason << " " << datasets::Describe(scene);
    ASSERT_TRUE(s.misfit.computed) << datasets::Describe(scene);
    const geometry::MirrorError e = geometry::ComputeMirrorError(s.plane, sim.true_plane);
    if (c.with_glass) {
      EXPECT_GT(e.translation_m, 0.005) << datasets::Describe(scene);  // a wrong figure ...
      EXPECT_TRUE(s.misfit.flagged)                                     // ... that says so
          << "glass, " << e.translation_m * 1e3 << " mm off, max |z| " << s.misfit.max_abs_z
          << " (" << s.misfit.worst << ") " << datasets::Describe(scene);
    } else {
      EXPECT_LT(e.translation_m, 0.001) << datasets::Describe(scene);
      EXPECT_FALSE(s.misfit.flagged) << s.misfit.flagged_term << " z " << s.misfit.flagged_z
                                     << " " << datasets::Describe(scene);
    }
  }
}

// Issue 10 point 4, absorbed: with the mirror's datasheet glass in the cell (mirrors[0].glass =
// the simulator's 4 mm truth) the calibration corrects the returns through the glass and lands
// within the acceptance targets of the true front face; the same capture calibrated as a
// first-surface mirror is centimetres off (grid scene 5: 54 mm, and not flagged).
TEST(CalibrationOnSimulator, KnownGlassIsAbsorbedAndUnknownGlassIsNot) {
  datasets::CellConfig cell = datasets::DefaultCell();
  cell.simulation.mirror_glass.thickness_m = 0.004;
  cell.mirrors[0].glass = geometry::MirrorGlass{0.004, 1.5, 1.5, 0.0};  // measured: exact
  const datasets::SceneSample scene =
      datasets::DrawScenes(cell, datasets::SceneGridOptions{}, 1, 5)[0];
  const datasets::SimulatedCalibration sim = datasets::SimulateScene(cell, scene, {});
  calib::CalibrationProblem problem = calib::MakeCalibrationProblem(sim.cell, {sim.capture});
  ASSERT_NEAR(problem.mirror_glass.thickness_m, 0.004, 1e-15);
  const calib::CalibrationSummary known = calib::Calibrate(problem);
  ASSERT_TRUE(known.success) << known.failure_reason << " " << datasets::Describe(scene);
  EXPECT_NEAR(known.mirror_glass.thickness_m, 0.004, 1e-15);
  const geometry::MirrorError e = geometry::ComputeMirrorError(known.plane, sim.true_plane);
  EXPECT_LT(e.rotation_rad, 0.03 * kDegToRad) << datasets::Describe(scene);
  EXPECT_LT(e.translation_m, 0.001) << datasets::Describe(scene);
  EXPECT_NEAR(known.tilt_radius_m, sim.true_radius_m, 0.0005);
  ASSERT_TRUE(known.misfit.computed);
  EXPECT_FALSE(known.misfit.flagged) << known.misfit.flagged_term << " z " << known.misfit.flagged_z;

  problem.mirror_glass = geometry::MirrorGlass{};  // the same capture as a first-surface mirror
  const calib::CalibrationSummary unknown = calib::Calibrate(problem);
  ASSERT_TRUE(unknown.success) << unknown.failure_reason;
  EXPECT_FALSE(unknown.mirror_glass.enabled());
  EXPECT_GT(geometry::ComputeMirrorError(unknown.plane, sim.true_plane).translation_m, 0.005)
      << datasets::Describe(scene);
}

// Issue 10 point 4, never a confident wrong figure: grid scene 5 with a 4 mm glass the cell
// does not declare lands 54 mm off with every pair statistic quiet (the final pairs agree with
// the wrong plane; the structure that would contradict it was dropped). The dropped structure
// lies in space the direct scan saw empty: the model check's free_space_in_front flags it,
// alone. The same scene without the glass is within the targets and not flagged.
TEST(CalibrationOnSimulator, UnknownGlassIsFlaggedByTheFreeSpaceStatistic) {
  datasets::CellConfig glass = datasets::DefaultCell();
  glass.simulation.mirror_glass.thickness_m = 0.004;
  for (const bool with_glass : {true, false}) {
    const datasets::CellConfig cell = with_glass ? glass : datasets::DefaultCell();
    const datasets::SceneSample scene =
        datasets::DrawScenes(cell, datasets::SceneGridOptions{}, 1, 5)[0];
    const datasets::SimulatedCalibration sim = datasets::SimulateScene(cell, scene, {});
    const calib::CalibrationSummary s =
        calib::Calibrate(calib::MakeCalibrationProblem(sim.cell, {sim.capture}));
    ASSERT_TRUE(s.success) << s.failure_reason << " " << datasets::Describe(scene);
    ASSERT_TRUE(s.misfit.computed);
    const geometry::MirrorError e = geometry::ComputeMirrorError(s.plane, sim.true_plane);
    const calib::MisfitOptions mo;
    double free_space = -1.0;
    for (const calib::MisfitTerm& t : s.misfit.terms) {
      if (t.name == "free_space_in_front") {
        free_space = t.value;
        EXPECT_TRUE(t.tested);
      } else {
        EXPECT_FALSE(t.flagged(mo.z_limit)) << t.name << " z " << t.z();  // no pair statistic
      }
    }
    EXPECT_DOUBLE_EQ(s.misfit.max_free_space_in_front_percent,
                     mo.max_free_space_in_front_percent);
    if (with_glass) {
      EXPECT_GT(e.translation_m, 0.02) << datasets::Describe(scene);  // a wrong figure ...
      EXPECT_TRUE(s.misfit.flagged);                                   // ... that says so
      EXPECT_EQ(s.misfit.flagged_term, "free_space_in_front");
      EXPECT_GT(free_space, mo.max_free_space_in_front_percent);
    } else {
      EXPECT_LT(e.rotation_rad, 0.03 * kDegToRad) << datasets::Describe(scene);
      EXPECT_LT(e.translation_m, 0.001) << datasets::Describe(scene);
      EXPECT_FALSE(s.misfit.flagged) << s.misfit.flagged_term << " z " << s.misfit.flagged_z;
      EXPECT_GE(free_space, 0.0);
      EXPECT_LT(free_space, mo.max_free_space_in_front_percent);
    }
  }
}

// Issue 10 point 4, a datasheet within its tolerance but not the truth: 4.2 mm in the cell
// (EN 572-2: +-0.2 mm) over 4 mm glass. The data do not pin the thickness (the minimum slides
// along the floor), so the offset errs by millimetres (grid scene 4: 3.1 mm, over the 1 mm
// target); the calibration propagates the tolerance, and the reported std contains the error
// (measured: offset z 1.75; before the propagation 14.6, a confident wrong figure).
TEST(CalibrationOnSimulator, GlassThicknessToleranceIsInTheReportedStd) {
  datasets::CellConfig cell = datasets::DefaultCell();
  cell.simulation.mirror_glass.thickness_m = 0.004;
  cell.mirrors[0].glass = geometry::MirrorGlass{0.0042, 1.5, 1.5, std::nullopt};
  const datasets::SceneSample scene =
      datasets::DrawScenes(cell, datasets::SceneGridOptions{}, 1, 4)[0];
  const datasets::SimulatedCalibration sim = datasets::SimulateScene(cell, scene, {});
  const calib::CalibrationSummary s =
      calib::Calibrate(calib::MakeCalibrationProblem(sim.cell, {sim.capture}));
  ASSERT_TRUE(s.success) << s.failure_reason << " " << datasets::Describe(scene);
  EXPECT_NEAR(s.mirror_glass.thickness_m, 0.0042, 1e-15);  // the datasheet's, not re-estimated
  EXPECT_NEAR(s.glass_thickness_std_m, 0.2e-3 / std::sqrt(3.0), 1e-12);
  EXPECT_GT(std::abs(s.glass_thickness_sensitivity(3)), 1.0);  // d moves > 1 mm per mm
  const geometry::Plane truth = sim.true_plane.Canonical();
  const double offset_error = std::abs(s.plane.d - truth.d);
  EXPECT_GT(offset_error, 0.001) << datasets::Describe(scene);  // the tolerance matters here
  EXPECT_LT(offset_error / s.offset_std_m, 2.5)
      << offset_error * 1e3 << " mm against a std of " << s.offset_std_m * 1e3 << " mm";
  const geometry::MirrorError e = geometry::ComputeMirrorError(s.plane, truth);
  EXPECT_LT(e.rotation_rad / s.normal_std_rad, 3.0);
  EXPECT_LT(std::abs(s.tilt_radius_m - sim.true_radius_m) / s.radius_std_m, 3.0);
}

// A range scale s about the sensor is absorbed, in the sensor's own metric: the sensed world is
// the true one scaled by (1 + s) about B's origin, and the reflection about (n, (1 + s) d) maps
// the scaled virtual cloud onto the scaled direct one; no mirror calibration can see the
// sensor's scale without an external length. The estimate is within the accuracy targets of
// that effective plane (measured, scene 0: 0.0034 deg / 0.24 mm) while 2.7 mm (2 s d) from the
// true one, and the check does not call it a misfit.
TEST(CalibrationOnSimulator, RangeScaleIsAbsorbedIntoTheEffectivePlane) {
  datasets::CellConfig cell = datasets::DefaultCell();
  const double s_range = 0.001;
  cell.simulation.range_error.scale = s_range;
  const datasets::SceneSample scene =
      datasets::DrawScenes(cell, datasets::SceneGridOptions{}, 1, 0)[0];
  const datasets::SimulatedCalibration sim = datasets::SimulateScene(cell, scene, {});
  const calib::CalibrationSummary s =
      calib::Calibrate(calib::MakeCalibrationProblem(sim.cell, {sim.capture}));
  ASSERT_TRUE(s.success) << s.failure_reason;
  const geometry::Plane truth = sim.true_plane.Canonical();
  const geometry::Plane effective = geometry::MakePlane(truth.n, (1.0 + s_range) * truth.d);
  const geometry::MirrorError to_truth = geometry::ComputeMirrorError(s.plane, truth);
  const geometry::MirrorError to_effective = geometry::ComputeMirrorError(s.plane, effective);
  EXPECT_GT(to_truth.translation_m, 0.0015);
  EXPECT_LT(to_effective.translation_m, 0.001);
  EXPECT_LT(to_effective.rotation_rad, 0.03 * kDegToRad);
  ASSERT_TRUE(s.misfit.computed);
  EXPECT_FALSE(s.misfit.flagged) << s.misfit.flagged_term << " z " << s.misfit.flagged_z;
}

TEST(CalibrationOnSimulator, DenseRefinementUsesEveryPointAndRemovesMoreBias) {
  // Stage 7 pairs every virtual point with the full direct scan: > 10x the rounds' points, and
  // on noise-free scenes a fraction of their translational error (measured: scene 0 0.044 ->
  // 0.009 mm, scene 4 0.030 -> 0.003 mm). Threads 1 and 2 give the same bits.
  const datasets::CellConfig cell = datasets::DefaultCell();
  datasets::RenderOptions ro;
  ro.noise = false;
  for (const int index : {0, 4}) {
    const datasets::SceneSample scene =
        datasets::DrawScenes(cell, datasets::SceneGridOptions{}, 1, index)[0];
    const datasets::SimulatedCalibration sim = datasets::SimulateScene(cell, scene, ro);
    const calib::CalibrationProblem problem = calib::MakeCalibrationProblem(sim.cell, {sim.capture});
    calib::CalibrationOptions with, without, one_thread;
    without.dense.enabled = false;
    one_thread.threads = 1;
    const calib::CalibrationSummary a = calib::Calibrate(problem, with);
    const calib::CalibrationSummary b = calib::Calibrate(problem, without);
    const calib::CalibrationSummary c = calib::Calibrate(problem, one_thread);
    ASSERT_TRUE(a.success && b.success && c.success) << datasets::Describe(scene);
    EXPECT_GT(a.points.dense_virtual, 10 * a.points.virtual_selected) << datasets::Describe(scene);
    EXPECT_EQ(b.points.dense_virtual, 0);
    const geometry::MirrorError ea = geometry::ComputeMirrorError(a.plane, sim.true_plane);
    const geometry::MirrorError eb = geometry::ComputeMirrorError(b.plane, sim.true_plane);
    EXPECT_LT(ea.translation_m, 0.5 * eb.translation_m) << datasets::Describe(scene);
    EXPECT_LT(ea.translation_m, 0.00003) << datasets::Describe(scene);
    EXPECT_LT(ea.rotation_rad, 0.001 * kDegToRad) << datasets::Describe(scene);
    EXPECT_EQ(a.plane.n, c.plane.n);
    EXPECT_EQ(a.plane.d, c.plane.d);
    EXPECT_EQ(a.tilt_radius_m, c.tilt_radius_m);
  }
}

TEST(CalibrationOnSimulator, MirrorTippedOutOfViewFailsWithTheReason) {
  // Tipped 30 deg up about its horizontal axis, the mirror sends every ray that hits it above
  // the cell (a ray that meets it alpha below the horizontal leaves at alpha - 60 deg): nothing
  // of the cell is seen through it at the nominal tilts. The calibration must say so, not
  // return a plane.
  const SimRun run = Simulate(30.0, 0.0, 0.0, 8);
  const calib::CalibrationSummary s = calib::Calibrate(run.problem);
  EXPECT_FALSE(s.success);
  EXPECT_EQ(s.termination, geometry::Termination::kNoOverlap) << s.failure_reason;
  EXPECT_FALSE(s.failure_reason.empty());
}

TEST(CalibrationOnSimulator, RobotOnlyPointsStillCalibrate) {
  // Full resolution: above the cell's 0.30 m threshold the default pose shows little of the
  // arm (at half resolution ~135 virtual points overlap the direct view, fewer than the 150
  // the gates need).
  const SimRun run = Simulate(3.0, -1.0, 0.01, 6, 1);
  calib::CalibrationOptions o;
  o.selection = calib::PointSelection::kRobotOnly;
  const calib::CalibrationSummary s = calib::Calibrate(run.problem, o);
  ASSERT_TRUE(s.success) << s.failure_reason;
  const geometry::MirrorError e = geometry::ComputeMirrorError(s.plane, run.sim.true_plane);
  EXPECT_LT(e.rotation_rad, 0.1 * kDegToRad);
  EXPECT_LT(e.translation_m, 0.003);
}

TEST(CalibrationOnSimulator, RigidMethodIsRightOrSaysItFailed) {
  // The paper's method at full resolution, the robot in the pose the paper's Algorithm 1 picks
  // on the default cell (its arm is the only thing above the cell's 0.30 m threshold). A
  // success must be near the truth (its accuracy is ~0.1-0.3 deg, a few mm); a registration
  // that cannot find the robot must say so, never return a wrong mirror: a 5 deg tip lets
  // ~140k floor points into the pre-reflected "robot", and on these few robot voxels RANSAC
  // often locks onto a wrong alignment (planes 3-60 deg off here, every one of them turned into
  // a failure by the method's gates). How often it converges is measured by
  // bench/bench_paper_baseline (docs/accuracy.md); that it does converge, on the synthetic cell
  // by Rigid.RightOrReportedFailureOnTheSyntheticCell.
  datasets::CellConfig cell = datasets::DefaultCell();
  cell.robots[0].joints_rad = {0.0, -24.44 * kDegToRad, 85.78 * kDegToRad, 0.0, 60.0 * kDegToRad, 0.0};
  int successes = 0;
  int gated = 0;
  for (const auto& [h, v, t, seed] : {std::tuple{0.0, 0.0, 0.0, 1}, std::tuple{0.0, -5.0, 0.0, 1},
                                      std::tuple{0.0, 0.0, 0.02, 1}, std::tuple{-5.0, 0.0, 0.0, 2},
                                      std::tuple{1.0, 0.0, 0.0, 1}}) {
    datasets::MirrorDisplacement d;
    d.rot_horizontal_rad = h * kDegToRad;
    d.rot_vertical_rad = v * kDegToRad;
    d.translation_m = t * cell.mirrors[0].normal;
    const datasets::SimulatedCalibration sim =
        datasets::SimulateCalibration(cell, d, {}, static_cast<std::uint64_t>(seed));
    const calib::CalibrationProblem problem = calib::MakeCalibrationProblem(cell, {sim.capture});
    calib::CalibrationOptions o;
    o.method = calib::Method::kRigid;
    const calib::CalibrationSummary s = calib::Calibrate(problem, o);
    SCOPED_TRACE(::testing::Message() << h << " " << v << " " << t << " seed " << seed << ": "
                                      << s.failure_reason);
    EXPECT_EQ(s.selection, calib::PointSelection::kRobotOnly);
    EXPECT_FALSE(s.radius_estimated);
    const geometry::MirrorError e = geometry::ComputeMirrorError(s.plane, sim.true_plane);
    if (!s.success) {
      EXPECT_FALSE(s.failure_reason.empty());
      gated += s.failure_reason.find("not a mirror displacement") != std::string::npos &&
               e.rotation_rad > 1.0 * kDegToRad;
      continue;
    }
    ++successes;
    EXPECT_LT(e.rotation_rad, 1.0 * kDegToRad);
    EXPECT_LT(e.translation_m, 0.02);
  }
  // Wrong registrations happened and were reported as failures (most of these 5).
  EXPECT_GE(gated, 1) << successes << " successes";
}

TEST(CalibrationOnSimulator, SameResultWithOneOrTwoThreads) {
  const SimRun run = Simulate(2.0, 1.0, 0.0, 7);
  calib::CalibrationOptions o1, o2;
  o1.threads = 1;
  o2.threads = 2;
  const calib::CalibrationSummary a = calib::Calibrate(run.problem, o1);
  const calib::CalibrationSummary b = calib::Calibrate(run.problem, o2);
  ASSERT_TRUE(a.success && b.success);
  EXPECT_EQ(a.plane.n, b.plane.n);
  EXPECT_EQ(a.plane.d, b.plane.d);
  EXPECT_EQ(a.tilt_radius_m, b.tilt_radius_m);
  // The model check's sums are per tile in pair order whatever the threads: the same figures.
  ASSERT_TRUE(a.misfit.computed && b.misfit.computed);
  ASSERT_EQ(a.misfit.terms.size(), b.misfit.terms.size());
  for (std::size_t i = 0; i < a.misfit.terms.size(); ++i) {
    EXPECT_EQ(a.misfit.terms[i].name, b.misfit.terms[i].name);
    EXPECT_EQ(a.misfit.terms[i].value, b.misfit.terms[i].value) << a.misfit.terms[i].name;
    EXPECT_EQ(a.misfit.terms[i].std, b.misfit.terms[i].std) << a.misfit.terms[i].name;
  }
}

TEST(CalibrationOnSimulator, CoveredMirrorFailsWithReason) {
  SimRun run = Simulate(2.0, 0.0, 0.0, 8);
  // Cover the mirror: the reflection scans keep only what they see beside it.
  for (auto& scan : run.problem.reflection_scans) {
    const Mat4 T = geometry::TiltTransform(scan.tilt_rad, 0.06);
    const Vec3 C = T.topRightCorner<3, 1>();
    for (Eigen::Index i = 0; i < scan.points_tilted.cols(); ++i) {
      const Vec3 X = Apply(T, Vec3(scan.points_tilted.col(i)));
      if (!X.allFinite()) continue;
      const auto hit = run.problem.nominal_mirror.IntersectRay(C, (X - C).normalized(), 0.3);
      if (hit && *hit < (X - C).norm()) scan.points_tilted.col(i).setConstant(NAN);
    }
  }
  const calib::CalibrationSummary s = calib::Calibrate(run.problem);
  EXPECT_FALSE(s.success);
  EXPECT_EQ(s.termination, geometry::Termination::kNoOverlap);
}

}  // namespace
}  // namespace mirrorcal::calib

namespace mirrorcal::calib {
namespace {

TEST(CalibrationOnSimulator, EncoderOffsetFromTheFloor) {
  datasets::CellConfig cell = datasets::DefaultCell();
  cell.tilt.zero_offset_rad = 0.3 * kDegToRad;  // the truth; the nominal model says 0
  datasets::MirrorDisplacement d;
  d.rot_horizontal_rad = 2.0 * kDegToRad;
  datasets::RenderOptions ro;
  ro.decimation = 2;
  const datasets::SimulatedCalibration sim = datasets::SimulateCalibration(cell, d, {}, 9, ro);
  datasets::CellConfig nominal = cell;
  nominal.tilt.zero_offset_rad = 0.0;
  const calib::CalibrationProblem pb = calib::MakeCalibrationProblem(nominal, {sim.capture});

  const calib::EncoderOffsetEstimate enc = calib::EstimateEncoderOffset(pb);
  ASSERT_TRUE(enc.ok) << enc.message;
  EXPECT_NEAR(enc.offset_rad, 0.3 * kDegToRad, 0.01 * kDegToRad);
  EXPECT_GT(enc.std_rad, 0.0);
  EXPECT_LT(std::abs(enc.offset_rad - 0.3 * kDegToRad), 5.0 * enc.std_rad + 1e-5);

  calib::CalibrationOptions with;
  with.estimate_encoder_offset = true;
  const calib::CalibrationSummary a = calib::Calibrate(pb, with);
  ASSERT_TRUE(a.success) << a.failure_reason;
  EXPECT_TRUE(a.encoder_offset_estimated);
  EXPECT_NEAR(a.encoder_offset_rad, 0.3 * kDegToRad, 0.01 * kDegToRad);
  const double err_with = geometry::ComputeMirrorError(a.plane, sim.true_plane).rotation_rad;
  EXPECT_LT(err_with, 0.06 * kDegToRad);
  // Ignoring the offset leaves the mirror rotated with the whole reconstruction.
  const calib::CalibrationSummary b = calib::Calibrate(pb);
  ASSERT_TRUE(b.success) << b.failure_reason;
  EXPECT_GT(geometry::ComputeMirrorError(b.plane, sim.true_plane).rotation_rad, 0.2 * kDegToRad);
}

// The default cell's world (mirror vertical on the -x wall, robot at the origin) seen by a
// sensor whose mount is turned by roll_deg about x_B and pitch_deg about y_B from straight
// down (sensor.mounting): the mirror is re-expressed in the new B, so only the sensor moved.
datasets::CellConfig TiltedSensorCell(double roll_deg, double pitch_deg) {
  datasets::CellConfig cell = datasets::DefaultCell();
  const Mat4 T_default = cell.T_world_base();
  Mat4 T = T_default;
  T.topLeftCorner<3, 3>() = T_default.topLeftCorner<3, 3>() *
                            (Eigen::AngleAxisd(roll_deg * kDegToRad, Vec3::UnitX()) *
                             Eigen::AngleAxisd(pitch_deg * kDegToRad, Vec3::UnitY()))
                                .toRotationMatrix();
  cell.mounting_T_world_base = T;
  const Mat4 T_new_default = InverseOrthogonal(T) * T_default;  // old B into new B
  const Mat3 R = T_new_default.topLeftCorner<3, 3>();
  for (datasets::MirrorConfig& m : cell.mirrors) {
    m.center_m = Apply(T_new_default, m.center_m);
    m.normal = R * m.normal;
    m.width_axis = R * m.width_axis;
  }
  datasets::ValidateCell(cell, "tilted");
  return cell;
}

TEST(CalibrationOnSimulator, SensorMountedAtAnAngleCalibrates) {
  // Roll 12 deg (the floor's normal in B leaves the tilt plane) and pitch -10 deg (toward the
  // mirror); the usual tolerances of ConstrainedRecoversDisplacedMirror.
  for (const auto& [roll, pitch] : {std::pair{12.0, -10.0}, std::pair{-15.0, 0.0}}) {
    const datasets::CellConfig cell = TiltedSensorCell(roll, pitch);
    datasets::MirrorDisplacement d;
    d.rot_horizontal_rad = 3.0 * kDegToRad;
    d.translation_m = 0.01 * cell.mirrors[0].normal;
    datasets::RenderOptions ro;
    ro.decimation = 2;
    const datasets::SimulatedCalibration sim = datasets::SimulateCalibration(cell, d, {}, 5, ro);
    const calib::CalibrationProblem pb = calib::MakeCalibrationProblem(cell, {sim.capture});
    EXPECT_LT((pb.floor_normal_base - cell.FloorPlane().n).norm(), 1e-15);
    const calib::CalibrationSummary s = calib::Calibrate(pb);
    ASSERT_TRUE(s.success) << s.failure_reason << " roll " << roll << " pitch " << pitch;
    const geometry::MirrorError e = geometry::ComputeMirrorError(s.plane, sim.true_plane);
    std::printf("sensor roll %.0f pitch %.0f deg: H_m error %.4f deg, %.3f mm, r error %.3f mm\n",
                roll, pitch, e.rotation_rad * kRadToDeg, e.translation_m * 1e3,
                (s.tilt_radius_m - sim.true_radius_m) * 1e3);
    EXPECT_LT(e.rotation_rad, 0.06 * kDegToRad) << roll << " " << pitch;
    EXPECT_LT(e.translation_m, 0.0015) << roll << " " << pitch;
    EXPECT_NEAR(s.tilt_radius_m, sim.true_radius_m, 0.0005);
    // The problem's heights are z_W: the direct scan's floor returns lie at 0 (noise 1 mm).
    int floor_points = 0;
    for (Eigen::Index i = 0; i < pb.direct_points_base.cols(); ++i) {
      const Vec3 X = pb.direct_points_base.col(i);
      if (X.allFinite() && std::abs(pb.HeightAboveFloor(X)) < 0.01) ++floor_points;
    }
    EXPECT_GT(floor_points, pb.direct_points_base.cols() / 2);
  }
}

TEST(CalibrationOnSimulator, EncoderOffsetFromATiltedFloor) {
  // The floor's normal in B is the mount's, not (0, 0, -1): the offset is the turn about y_B
  // from it.
  datasets::CellConfig cell = TiltedSensorCell(8.0, -10.0);
  cell.tilt.zero_offset_rad = 0.3 * kDegToRad;
  datasets::MirrorDisplacement d;
  d.rot_horizontal_rad = 2.0 * kDegToRad;
  datasets::RenderOptions ro;
  ro.decimation = 2;
  const datasets::SimulatedCalibration sim = datasets::SimulateCalibration(cell, d, {}, 9, ro);
  datasets::CellConfig nominal = cell;
  nominal.tilt.zero_offset_rad = 0.0;
  const calib::CalibrationProblem pb = calib::MakeCalibrationProblem(nominal, {sim.capture});
  const calib::EncoderOffsetEstimate enc = calib::EstimateEncoderOffset(pb);
  ASSERT_TRUE(enc.ok) << enc.message;
  EXPECT_NEAR(enc.offset_rad, 0.3 * kDegToRad, 0.01 * kDegToRad);
  // Control: assuming the straight-down floor reads the mount's pitch as an encoder offset.
  calib::CalibrationProblem straight = pb;
  straight.floor_normal_base = Vec3(0.0, 0.0, -1.0);
  const calib::EncoderOffsetEstimate wrong = calib::EstimateEncoderOffset(straight);
  EXPECT_FALSE(wrong.ok && std::abs(wrong.offset_rad - 0.3 * kDegToRad) < 1.0 * kDegToRad);
}

TEST(CalibrationOnSimulator, EncoderOffsetNeedsAFloor) {
  calib::CalibrationProblem pb;
  pb.floor_z_base_m = 2.1;
  pb.direct_points_base = Points3::Constant(3, 50, 1.0);
  pb.reflection_scans.push_back({0.8, Points3::Constant(3, 10, 1.0)});
  const calib::EncoderOffsetEstimate enc = calib::EstimateEncoderOffset(pb);
  EXPECT_FALSE(enc.ok);
  EXPECT_NE(enc.message.find("floor"), std::string::npos);
}

}  // namespace
}  // namespace mirrorcal::calib
