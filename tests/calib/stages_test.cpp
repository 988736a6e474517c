// The calibration's stages one by one on the synthetic cell (calib/src internals): the start
// search, the joint refinement and the gates; and the defects found while splitting them.
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <map>
#include <random>

#include "gates.hpp"
#include "internal.hpp"
#include "joint_refinement.hpp"
#include "mirrorcal/calib/calibrate.hpp"
#include "mirrorcal/calib/capture_problem.hpp"
#include "mirrorcal/datasets/simulated_calibration.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/metrics.hpp"
#include "start_search.hpp"
#include "synthetic_scene.hpp"

namespace mirrorcal::calib {
namespace {

using geometry::Termination;

// A two-tilt problem on the synthetic cell whose nominal mirror is the true one displaced by
// (horiz_deg, vert_deg, shift_m).
struct Scenario {
  test::SyntheticCell cell;
  CalibrationProblem problem;
  geometry::Plane truth;
};

Scenario MakeScenario(double horiz_deg, double vert_deg, double shift_m, double true_r = 0.06,
                      double step_m = 0.01) {
  const double sigma_m = 0.001;
  Scenario s;
  s.cell = test::MakeSyntheticCell(step_m);
  s.cell.true_r = true_r;
  s.problem = test::MakeProblem(s.cell, {45 * kDegToRad, 56 * kDegToRad}, sigma_m, 5);
  s.problem.nominal_mirror = test::Displace(s.cell.true_mirror, horiz_deg, vert_deg, shift_m);
  s.truth = s.cell.true_mirror.plane().Canonical();
  return s;
}

// The coarse samples the start search runs on, as Calibrate makes them.
struct Coarse {
  internal::Scene scene;
  internal::Prepared prep;
};
Coarse MakeCoarse(const CalibrationProblem& pb, const CalibrationOptions& o) {
  Coarse c;
  CalibrationOptions coarse = o;
  coarse.select.max_target_points /= o.select.coarse_budget_divisor;
  coarse.select.max_source_points /= o.select.coarse_budget_divisor;
  coarse.select.max_structure_points /= o.select.coarse_budget_divisor;
  c.scene = internal::SplitScans(pb, o);
  c.prep = internal::Prepare(c.scene, pb, coarse);
  return c;
}

// --- Start search -------------------------------------------------------------------------

TEST(StartSearch, ReachesTheTruePlaneFromRansac) {
  const Scenario s = MakeScenario(3.0, -2.0, 0.02);
  const CalibrationOptions o;
  const Coarse c = MakeCoarse(s.problem, o);
  const internal::InitResult init = internal::RansacInitialise(c.prep, s.problem, o);
  ASSERT_TRUE(init.ok) << init.message;
  const internal::StartSearchResult r = internal::SearchStart(c.prep, s.problem, init.plane, o);
  ASSERT_TRUE(r.ok) << r.message;
  EXPECT_TRUE(r.termination == Termination::kConverged ||
              r.termination == Termination::kMaxIterations);
  const geometry::MirrorError e = geometry::ComputeMirrorError(r.plane, s.truth);
  EXPECT_LT(e.rotation_rad, 0.2 * kDegToRad);
  EXPECT_LT(e.translation_m, 0.003);
  EXPECT_GT(r.icp_iterations, 0);
  ASSERT_GT(r.structure, 0);
  EXPECT_GT(double(r.support) / r.structure, 0.3);
}

TEST(StartSearch, ProbesLeaveTheFloorsNeighbouringMinimum) {
  // A start 5 cm off along the normal, and only that start: the floor alone cannot tell the
  // shift (it leaves the reflected floor in place), the structure's support can.
  const Scenario s = MakeScenario(0.0, 0.0, 0.0);
  CalibrationOptions o;
  o.start.nominal_start = false;
  const Coarse c = MakeCoarse(s.problem, o);
  const geometry::Plane off{s.truth.n, s.truth.d + 0.05};
  const internal::StartSearchResult r = internal::SearchStart(c.prep, s.problem, off, o);
  ASSERT_TRUE(r.ok) << r.message;
  const geometry::MirrorError e = geometry::ComputeMirrorError(r.plane, s.truth);
  EXPECT_LT(e.translation_m, 0.003);
  // The support of the result beats that of the start plane.
  Points3 N;
  const Points3 P = internal::StackVirtual(c.prep, s.problem.nominal_tilt.radius(),
                                           Mat4::Identity(), &N);
  EXPECT_GT(r.support, internal::StructureSupport(c.prep, s.problem, o, P, N, off,
                                                  o.start.support_radius_m, 1));
}

TEST(StartSearch, ReportsNoOverlapWhenNoStartReachesTheSurface) {
  Scenario s = MakeScenario(0.0, 0.0, 0.0);
  s.problem.direct_points_base.colwise() += Vec3(5.0, 5.0, 0.0);  // somewhere else entirely
  CalibrationOptions o;
  o.start.tip_scan_samples = 50;  // the tip scan runs (and finds nothing): keep it small
  const Coarse c = MakeCoarse(s.problem, o);
  const internal::StartSearchResult r = internal::SearchStart(c.prep, s.problem, s.truth, o);
  EXPECT_FALSE(r.ok);
  EXPECT_EQ(r.termination, Termination::kNoOverlap);
  EXPECT_FALSE(r.message.empty());
}

// --- Joint refinement ---------------------------------------------------------------------

// Refines from the true plane of a displaced cell; r = 63 mm against a 60 mm prior.
CalibrationSummary Refine(const CalibrationOptions& o, Scenario* scenario_out = nullptr) {
  Scenario s = MakeScenario(2.0, 1.0, 0.01, 0.063);
  internal::Scene scene = internal::SplitScans(s.problem, o);
  CalibrationSummary out;
  internal::RefineJoint(scene, s.problem, s.truth, o, &out);
  if (scenario_out) *scenario_out = s;
  return out;
}

TEST(JointRefinement, ConvergesToPlaneAndRadius) {
  Scenario s;
  const CalibrationSummary r = Refine({}, &s);
  ASSERT_TRUE(r.success) << r.failure_reason;
  EXPECT_EQ(r.termination, Termination::kConverged);
  EXPECT_LT(r.outer_iterations, CalibrationOptions{}.nls.max_outer_iterations);
  const geometry::MirrorError e = geometry::ComputeMirrorError(r.plane, s.truth);
  EXPECT_LT(e.rotation_rad, 0.05 * kDegToRad);
  EXPECT_LT(e.translation_m, 0.001);
  EXPECT_TRUE(r.radius_estimated);
  EXPECT_TRUE(r.radius_observable);
  EXPECT_NEAR(r.tilt_radius_m, 0.063, 0.0005);
  EXPECT_GT(r.radius_std_m, 0.0);
  EXPECT_GT(r.covariance_tangent(3, 3), 0.0);
}

// Defect: the rounds stopping at max_outer_iterations (or Ceres at its iteration limit) were
// reported as "converged".
TEST(JointRefinement, IterationLimitIsNotConvergence) {
  CalibrationOptions one_round;
  one_round.nls.max_outer_iterations = 1;  // a single round can never show convergence
  const CalibrationSummary a = Refine(one_round);
  ASSERT_TRUE(a.success) << a.failure_reason;  // usable, and documented so
  EXPECT_EQ(a.outer_iterations, 1);
  EXPECT_EQ(a.termination, Termination::kMaxIterations);
}

// A Ceres solve stopped by its iteration limit is usable but not converged (what the
// refinement's kMaxIterations rests on).
TEST(JointRefinement, CeresIterationLimitIsNotConvergence) {
  const Scenario s = MakeScenario(2.0, 1.0, 0.01, 0.063);
  CalibrationOptions o;
  internal::Scene scene = internal::SplitScans(s.problem, o);
  // 1 degree and 1 cm off, r at its prior: several Gauss-Newton steps from the optimum.
  const Vec3 n = Eigen::AngleAxisd(1.0 * kDegToRad, Vec3::UnitZ()) * s.truth.n;
  const internal::State start{geometry::Plane{n, s.truth.d + 0.01}, 0.06};
  const internal::Prepared prep = internal::Prepare(scene, s.problem, o, &start);
  int matched = 0, total = 0;
  const std::vector<internal::Pair> pairs =
      internal::AssociateAll(prep, start, 0.05, o.nls.max_normal_angle_rad, &matched, &total);
  ASSERT_GT(matched, 1000);
  o.nls.ceres_max_iterations = 1;
  const internal::NlsResult limited = internal::SolveJoint(prep, pairs, start, true, o.nls, 1);
  EXPECT_TRUE(limited.usable) << limited.message;
  EXPECT_FALSE(limited.converged) << limited.message;
  o.nls.ceres_max_iterations = 100;
  const internal::NlsResult full = internal::SolveJoint(prep, pairs, start, true, o.nls, 1);
  EXPECT_TRUE(full.usable);
  EXPECT_TRUE(full.converged) << full.message;
}

// Defect: with r not estimated its covariance row is zero, and radius_observable came out true.
TEST(JointRefinement, RadiusNotEstimatedIsNotObservable) {
  CalibrationOptions o;
  o.estimate_radius = false;
  const CalibrationSummary r = Refine(o);
  ASSERT_TRUE(r.success) << r.failure_reason;
  EXPECT_FALSE(r.radius_estimated);
  EXPECT_FALSE(r.radius_observable);
  EXPECT_DOUBLE_EQ(r.tilt_radius_m, 0.06);
  EXPECT_EQ(r.radius_std_m, 0.0);
}

TEST(JointRefinement, LostOverlapFails) {
  CalibrationOptions o;
  o.gates.min_overlap_points = 1000000;
  const CalibrationSummary r = Refine(o);
  EXPECT_FALSE(r.success);
  EXPECT_EQ(r.termination, Termination::kNoOverlap);
  EXPECT_NE(r.failure_reason.find("overlap"), std::string::npos) << r.failure_reason;
}

// --- Gates --------------------------------------------------------------------------------

CalibrationSummary Passing() {
  CalibrationSummary s;
  s.success = true;
  s.termination = Termination::kConverged;
  s.inliers = 5000;
  s.residual_rms_m = 0.001;
  s.inlier_ratio = 0.8;
  return s;
}

// --- Selection ----------------------------------------------------------------------------

// The robot-only selection with the cell's height threshold (0.30 m on the default cell) keeps
// no box and no floor point, in the direct target, the virtual sources and the tilted-direct
// sources; judged by the simulator's truth labels (datasets::CellTruthLabels).
TEST(Selection, RobotOnlyWithTheCellThresholdKeepsNoBoxOrFloorPoint) {
  const datasets::CellConfig cell = datasets::DefaultCell();
  ASSERT_GT(cell.boxes.count, 0);
  datasets::RenderOptions ro;
  ro.decimation = 2;
  const datasets::SimulatedCalibration sim =
      datasets::SimulateCalibration(cell, datasets::MirrorDisplacement{}, {}, 3, ro);
  const CalibrationProblem pb = MakeCalibrationProblem(sim.cell, {sim.capture});
  EXPECT_DOUBLE_EQ(pb.height_threshold_m, 0.30);

  // Every scan point by its exact coordinates (the selection copies points, never moves them;
  // the direct scan's T_base_tilted(0) is the identity), frame S(theta) per tilt.
  using Key = std::array<double, 4>;
  std::map<Key, std::int32_t> label_of;
  for (std::size_t k = 0; k < sim.capture.scans.size(); ++k) {
    const datasets::Scan& scan = sim.capture.scans[k];
    for (Eigen::Index i = 0; i < scan.points.cols(); ++i)
      if (scan.points.col(i).allFinite())
        label_of[{scan.tilt_rad, scan.points(0, i), scan.points(1, i), scan.points(2, i)}] =
            sim.capture.truth[k].label[i];
  }
  const int robots = static_cast<int>(cell.robots.size());
  struct Tally {
    int robot = 0, box = 0, floor = 0, unknown = 0;
  };
  auto tally = [&](double tilt, const Points3& P, Tally* t) {
    for (Eigen::Index i = 0; i < P.cols(); ++i) {
      const auto it = label_of.find({tilt, P(0, i), P(1, i), P(2, i)});
      if (it == label_of.end()) {
        ++t->unknown;
      } else if (it->second == 0) {
        ++t->floor;
      } else if (it->second >= datasets::BoxLabel(robots, 0)) {
        ++t->box;
      } else {
        ++t->robot;
      }
    }
  };
  {
    // The constrained model on robot-only points: its samples of both views.
    CalibrationOptions o;
    o.selection = PointSelection::kRobotOnly;
    internal::Scene scene = internal::SplitScans(pb, o);
    const internal::Prepared prep = internal::Prepare(scene, pb, o);
    Tally target, virt, direct;
    tally(0.0, prep.target(), &target);
    for (const internal::Source& src : prep.sources)
      tally(src.tilt_rad, src.points, src.via_mirror ? &virt : &direct);
    EXPECT_GT(target.robot, 300);
    EXPECT_GT(virt.robot, 300);
    for (const Tally* t : {&target, &virt, &direct}) {
      EXPECT_EQ(t->box, 0);
      EXPECT_EQ(t->floor, 0);
      EXPECT_EQ(t->unknown, 0);
    }
  }
  {
    // The paper's method: every robot point of both views (virtual ones pre-reflected with the
    // nominal mirror, looked up by the same transform of the scan's points).
    CalibrationOptions o;
    o.method = Method::kRigid;
    const internal::Scene scene = internal::SplitScans(pb, o);
    const internal::RobotPoints rp = internal::SelectRobotPoints(scene, pb, o);
    const Mat4 H = geometry::ReflectionMatrix(pb.nominal_mirror.plane().Canonical());
    std::map<Key, std::int32_t> pre_label;
    for (std::size_t k = 1; k < sim.capture.scans.size(); ++k) {
      const datasets::Scan& scan = sim.capture.scans[k];
      const Mat4 T = H * geometry::TiltTransform(scan.tilt_rad, pb.nominal_tilt.radius());
      for (Eigen::Index i = 0; i < scan.points.cols(); ++i) {
        if (!scan.points.col(i).allFinite()) continue;
        const Vec3 X = Apply(T, Vec3(scan.points.col(i)));
        pre_label[{0.0, X.x(), X.y(), X.z()}] = sim.capture.truth[k].label[i];
      }
    }
    std::swap(label_of, pre_label);
    Tally virt;
    tally(0.0, rp.virtual_pre, &virt);
    std::swap(label_of, pre_label);
    Tally direct;
    tally(0.0, rp.direct, &direct);
    EXPECT_GT(direct.robot, 500);
    EXPECT_GT(virt.robot, 150);
    for (const Tally* t : {&direct, &virt}) {
      EXPECT_EQ(t->box, 0);
      EXPECT_EQ(t->floor, 0);
      EXPECT_EQ(t->unknown, 0);
    }
  }
  // And the test can fail: a 5 cm threshold keeps boxes in the target.
  CalibrationProblem low = pb;
  low.height_threshold_m = 0.05;
  CalibrationOptions o;
  o.selection = PointSelection::kRobotOnly;
  internal::Scene scene = internal::SplitScans(low, o);
  Tally target;
  tally(0.0, internal::Prepare(scene, low, o).target(), &target);
  EXPECT_GT(target.box, 100);
}

// A robot-only calibration needs the cell's threshold: no silent default.
TEST(Selection, RobotOnlyNeedsTheHeightThreshold) {
  Scenario s = MakeScenario(0.0, 0.0, 0.0);
  s.problem.height_threshold_m = CalibrationProblem{}.height_threshold_m;
  for (const bool rigid : {false, true}) {
    CalibrationOptions o;
    o.method = rigid ? Method::kRigid : Method::kConstrained;
    o.selection = PointSelection::kRobotOnly;
    try {
      Calibrate(s.problem, o);
      FAIL() << "expected InputError";
    } catch (const InputError& e) {
      EXPECT_EQ(e.field(), "height_threshold_m");
      EXPECT_EQ(e.source(), "<input>");
    }
  }
  // The default selection does not use it.
  EXPECT_NO_THROW(Calibrate(s.problem));
  s.problem.height_threshold_m = -0.1;
  EXPECT_THROW(Calibrate(s.problem), InputError);
}

TEST(Gates, PassingResultIsUnchanged) {
  const CalibrationSummary s = internal::ApplyResultGates(Passing(), GateOptions{});
  EXPECT_TRUE(s.success);
  EXPECT_EQ(s.termination, Termination::kConverged);
  EXPECT_TRUE(s.failure_reason.empty());
}

TEST(Gates, EachGateFailsWithItsTermination) {
  const GateOptions g;
  CalibrationSummary few = Passing();
  few.inliers = g.min_overlap_points - 1;
  EXPECT_EQ(internal::ApplyResultGates(few, g).termination, Termination::kNoOverlap);
  CalibrationSummary rough = Passing();
  rough.residual_rms_m = 2 * g.max_residual_rms_m;
  const CalibrationSummary r = internal::ApplyResultGates(rough, g);
  EXPECT_FALSE(r.success);
  EXPECT_EQ(r.termination, Termination::kResidualTooHigh);
  EXPECT_NE(r.failure_reason.find("residual RMS"), std::string::npos);
  CalibrationSummary sparse = Passing();
  sparse.inlier_ratio = 0.5 * g.min_inlier_ratio;
  EXPECT_EQ(internal::ApplyResultGates(sparse, g).termination, Termination::kNoOverlap);
  // The first failing gate names the result; a failed summary passes through.
  CalibrationSummary failed = rough;
  failed.success = false;
  failed.termination = Termination::kNoConvergence;
  failed.failure_reason = "x";
  const CalibrationSummary f = internal::ApplyResultGates(failed, g);
  EXPECT_EQ(f.termination, Termination::kNoConvergence);
  EXPECT_EQ(f.failure_reason, "x");
}

// The free-space gate against ground truth. The direct sensor at the origin looks along +z at a
// floor 2 m away with a box whose top is at 1.5 m (|x/z|, |y/z| < 0.1). Through a vertical
// mirror at x = 1.5 m the reflection scans see a little of the floor the direct view sees (400
// points), much of the box's underside region hidden below its top (3000 points at z = 1.8 m,
// occluded from the zenith), and floor beyond the direct image (3000 points). The virtual
// points are those real points reflected in the true mirror; an estimate maps them back with
// its own plane.
TEST(Gates, FreeSpaceAcceptsARightPlaneWithLittleOverlapAndRejectsWrongOnes) {
  Points3 direct(3, 201 * 201);
  for (int j = 0; j <= 200; ++j)
    for (int i = 0; i <= 200; ++i) {
      const double a = -0.5 + 0.005 * i, b = -0.5 + 0.005 * j;  // image-plane coordinates
      const double z = std::abs(a) < 0.1 && std::abs(b) < 0.1 ? 1.5 : 2.0;
      direct.col(j * 201 + i) = Vec3(a * z, b * z, z);
    }
  const solvers::ProjectiveIndex index(direct);
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  std::normal_distribution<double> noise(0.0, 0.001);
  std::vector<Vec3> real;
  for (int k = 0; k < 400; ++k)  // floor the direct view sees
    real.emplace_back(2.0 * (0.25 + 0.2 * U(rng)), 2.0 * (-0.4 + 0.8 * U(rng)), 2.0 + noise(rng));
  for (int k = 0; k < 3000; ++k)  // hidden below the box top
    real.emplace_back(1.8 * (-0.09 + 0.18 * U(rng)), 1.8 * (-0.09 + 0.18 * U(rng)), 1.8);
  for (int k = 0; k < 3000; ++k)  // floor beyond the direct image
    real.emplace_back(1.1 + 0.3 * U(rng), 2.0 * (-0.4 + 0.8 * U(rng)), 2.0);
  const geometry::Plane truth{Vec3(-1.0, 0.0, 0.0), 1.5};
  const Mat4 H_true = geometry::ReflectionMatrix(truth);
  auto mapped = [&](const geometry::Plane& estimate) {
    const Mat4 T = geometry::ReflectionMatrix(estimate) * H_true;
    Points3 X(3, static_cast<Eigen::Index>(real.size()));
    for (std::size_t k = 0; k < real.size(); ++k)
      X.col(static_cast<Eigen::Index>(k)) = Apply(T, real[k]);  // H_estimate (H_true real)
    return X;
  };
  const GateOptions g;
  const internal::FreeSpaceCounts right =
      internal::CountFreeSpace(index, mapped(truth), g.free_space_gate_m);
  // Only 400 of 6400 points (6 %) match the direct view: the inlier share would reject it.
  EXPECT_NEAR(right.consistent, 400, 5);
  EXPECT_LT(double(right.consistent) / real.size(), g.min_inlier_ratio);
  EXPECT_EQ(right.in_front, 0);
  EXPECT_GT(right.behind, 2900);
  EXPECT_FALSE(internal::CheckFreeSpace(right, g)) << right.contradiction();
  // Wrong planes: tipped by 2-5 deg about the horizontal, turned about the vertical, or shifted
  // along the normal (which keeps the floor on the floor: only the hidden points judge it).
  auto turned = [&](const Vec3& axis, double deg, double shift) {
    const Vec3 n = Eigen::AngleAxisd(deg * kDegToRad, axis) * truth.n;
    return geometry::Plane{n, -n.dot(Vec3(1.5, 0.0, 1.8)) + shift};
  };
  // A plane that pushes every point behind the surfaces leaves nothing to judge: the overlap
  // count (min_overlap_points consistent points) rejects it, as it does now.
  for (const geometry::Plane& wrong : {turned(Vec3::UnitY(), 2.0, 0.0)}) {
    const internal::FreeSpaceCounts c =
        internal::CountFreeSpace(index, mapped(wrong), g.free_space_gate_m);
    EXPECT_LT(c.consistent, g.min_overlap_points) << c.in_front << " in front";
  }
  // The others put points where the direct scan saw empty space.
  for (const geometry::Plane& wrong :
       {turned(Vec3::UnitY(), -2.0, 0.0), turned(Vec3::UnitY(), -5.0, 0.0),
        turned(Vec3::UnitZ(), 5.0, 0.0), turned(Vec3::UnitZ(), -2.0, 0.0),
        turned(Vec3::UnitY(), 0.0, 0.2), turned(Vec3::UnitY(), 0.0, -0.2)}) {
    const internal::FreeSpaceCounts c =
        internal::CountFreeSpace(index, mapped(wrong), g.free_space_gate_m);
    const auto gate = internal::CheckFreeSpace(c, g);
    const bool too_few = c.consistent < g.min_overlap_points;
    ASSERT_TRUE(gate.has_value() || too_few)
        << wrong.n.transpose() << " " << wrong.d << ": " << c.consistent << " consistent, "
        << c.in_front << " in front, " << c.behind << " behind";
    if (gate) {
      EXPECT_EQ(gate->termination, Termination::kNoConvergence);
      EXPECT_NE(gate->reason.find("saw empty"), std::string::npos);
    }
  }
  // Too few judged points: not checked.
  EXPECT_FALSE(internal::CheckFreeSpace(internal::FreeSpaceCounts{10, 100, 0}, g));
}

// A synthetic direct scan from the origin along +z: 201 x 201 rays over the image plane
// [-0.5, 0.5]^2 (step 0.005), each returning at depth z = depth(a, b) (metres), or nothing where
// depth is NaN (a dropped return).
template <typename Depth>
Points3 SyntheticDirectScan(Depth depth) {
  std::vector<Vec3> cols;
  for (int j = 0; j <= 200; ++j)
    for (int i = 0; i <= 200; ++i) {
      const double a = -0.5 + 0.005 * i, b = -0.5 + 0.005 * j;
      const double z = depth(a, b);
      if (std::isfinite(z)) cols.emplace_back(a * z, b * z, z);
    }
  Points3 direct(3, static_cast<Eigen::Index>(cols.size()));
  for (std::size_t k = 0; k < cols.size(); ++k) direct.col(static_cast<Eigen::Index>(k)) = cols[k];
  return direct;
}

// A hole of the direct scan is not free space. The direct sensor at the origin looks along +z at
// a floor 2 m away over which a slab is held 30 cm up (a robot link: 1.6 < z < 1.7, image-plane
// 0.3 < a < 0.4, |b| < 0.1). Its face toward the sensor's foot (x = 0.48 m, 1.6 < z < 1.7) is
// seen at 16-17 deg of grazing from the zenith: the rays toward it (0.282 < a < 0.3) are
// dropped, as a depth sensor drops grazing returns. A mirror sees that face head-on. With the
// true plane its points are where a surface is, but next to the hole the nearest direct rays
// returned the floor 30 cm behind them: without the hole test they counted against the right
// plane (in front of the floor); now they are at_hole. Points 10 cm above the open floor, with
// no hole about them, still count as in front.
TEST(Gates, FreeSpaceDoesNotJudgeAtAHoleOfTheDirectScan) {
  const double a_face = 0.48 / 1.7;
  const Points3 direct = SyntheticDirectScan([&](double a, double b) {
    const bool slab_rows = std::abs(b) < 0.1;
    if (slab_rows && a > a_face && a <= 0.3) return std::nan("");  // the dropped face
    return slab_rows && a > 0.3 && a < 0.4 ? 1.6 : 2.0;
  });
  const solvers::ProjectiveIndex index(direct);
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  Points3 face(3, 4000);
  for (int k = 0; k < 4000; ++k)
    face.col(k) = Vec3(0.48, 1.65 * (-0.095 + 0.19 * U(rng)), 1.6 + 0.1 * U(rng));
  const GateOptions g;
  const internal::FreeSpaceCounts c = internal::CountFreeSpace(index, face, g.free_space_gate_m);
  EXPECT_EQ(c.in_front, 0) << c.consistent << " consistent, " << c.at_hole << " at a hole";
  EXPECT_GT(c.at_hole, 500) << c.consistent << " consistent, " << c.behind << " behind";
  // Points 10 cm above the open floor (no hole about them) are in front.
  Points3 floating(3, 500);
  for (int k = 0; k < 500; ++k) {
    const double a = -0.4 + 0.6 * U(rng), b = -0.4 + 0.8 * U(rng);
    floating.col(k) = Vec3(a * 1.9, b * 1.9, 1.9);
  }
  const internal::FreeSpaceCounts f = internal::CountFreeSpace(index, floating, g.free_space_gate_m);
  EXPECT_GT(f.in_front, 480) << f.at_hole << " at a hole, " << f.consistent << " consistent";
}
// A virtual point's range error moves it along its own ray. The direct sensor at the origin
// looks along +z at a floor 2 m away with a box on it (top 10 cm up, z = 1.9, image-plane
// 0.05 < a < 0.15, |b| < 0.1: 0.095 < x < 0.285). The box's face away from the sensor's foot
// (x = 0.285) is hidden from the direct view behind the top; a mirror on the +x side sees it
// head-on, its rays travelling along -x, so its range noise moves the face's points along x,
// across the box's silhouette in the direct image. Measured 2 cm outward (as a noisy return
// is, a few sigma of a long reflected path; the +15 deg tip corners: 1.5-3 pixels beyond the
// silhouette), the nearest direct rays return the floor 4-9 cm behind them: in front for the
// gate, and at_edge (not in the model check's share) with the ray, since 3 cm back along it
// they lie behind the box's top. Points 10 cm above the open floor stay in front along it.
TEST(Gates, FreeSpaceMovesAVirtualPointAlongItsOwnRay) {
  const Points3 direct = SyntheticDirectScan([](double a, double b) {
    return std::abs(b) < 0.1 && a > 0.05 && a < 0.15 ? 1.9 : 2.0;
  });
  const solvers::ProjectiveIndex index(direct);
  std::mt19937 rng(13);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  const int n = 2000;
  Points3 face(3, n), along(3, n);
  for (int k = 0; k < n; ++k) {
    face.col(k) = Vec3(0.285 + 0.02, 1.9 * (-0.09 + 0.18 * U(rng)), 1.905 + 0.05 * U(rng));
    along.col(k) = -Vec3::UnitX();  // the reflected leg, from the mirror at +x
  }
  const GateOptions g;
  const internal::FreeSpaceCounts without =
      internal::CountFreeSpace(index, face, g.free_space_gate_m);
  EXPECT_GT(without.in_front, 0.9 * n) << without.consistent << " consistent, " << without.behind
                                       << " behind, " << without.at_hole << " at a hole";
  const internal::FreeSpaceCounts with =
      internal::CountFreeSpace(index, face, g.free_space_gate_m, &along);
  EXPECT_EQ(with.in_front, without.in_front);  // the gate's count is unchanged
  EXPECT_EQ(with.at_edge, with.in_front);      // none in front along the ray
  EXPECT_EQ(with.contradiction_along_rays(), 0.0);
  EXPECT_GT(with.contradiction(), 0.9);
  Points3 floating(3, 500), floating_along(3, 500);
  for (int k = 0; k < 500; ++k) {
    const double a = -0.45 + 0.4 * U(rng), b = -0.4 + 0.8 * U(rng);
    floating.col(k) = Vec3(a * 1.9, b * 1.9, 1.9);
    floating_along.col(k) = -Vec3::UnitX();
  }
  const internal::FreeSpaceCounts f =
      internal::CountFreeSpace(index, floating, g.free_space_gate_m, &floating_along);
  EXPECT_GT(f.in_front - f.at_edge, 480) << f.at_edge << " at an edge, " << f.consistent
                                          << " consistent";
}

TEST(Gates, StructureSupport) {
  const GateOptions g;  // 150 points, 2 %
  EXPECT_FALSE(internal::CheckStructureSupport(1, 100, g));     // too few to judge
  EXPECT_FALSE(internal::CheckStructureSupport(20, 1000, g));   // 2 %: enough
  const auto f = internal::CheckStructureSupport(10, 1000, g);  // 1 %
  ASSERT_TRUE(f);
  EXPECT_EQ(f->termination, Termination::kNoConvergence);
  EXPECT_NE(f->reason.find("10 of the 1000"), std::string::npos) << f->reason;
}

// The paper's method: T H_nominal must be a reflection. A mirror displacement composed with a
// turn about the mirror normal (the registration rotated the robot's image in the mirror
// plane) or a glide along the plane is what a wrong registration leaves.
TEST(Gates, RigidProjectionRejectsWhatNoMirrorExplains) {
  const RigidOptions rig;  // 2 deg, 50 mm
  const geometry::Plane plane{Vec3(0.998, 0.05, -0.03).normalized(), 1.21};
  const Mat4 H = geometry::ReflectionMatrix(plane);
  const Vec3 foot = -plane.d * plane.n;  // a point of the plane
  auto turned = [&](double deg, const Vec3& glide) {
    const Mat3 R = Eigen::AngleAxisd(deg * kDegToRad, plane.n).toRotationMatrix();
    // A rotation about the normal through `foot`, then a glide within the plane.
    return Mat4(MakeTransform(R, foot - R * foot + glide) * H);
  };
  const Vec3 in_plane = plane.n.unitOrthogonal();
  {
    const auto p = geometry::NearestReflection(turned(0.0, Vec3::Zero()));
    ASSERT_TRUE(p);
    EXPECT_FALSE(internal::CheckRigidProjection(*p, rig));
    EXPECT_LT(std::abs(p->plane.Canonical().d - plane.d), 1e-12);
  }
  {
    const auto p = geometry::NearestReflection(turned(1.5, 0.04 * in_plane));  // within both
    ASSERT_TRUE(p);
    EXPECT_NEAR(p->rotation_residual_rad * kRadToDeg, 1.5, 1e-6);
    EXPECT_FALSE(internal::CheckRigidProjection(*p, rig));
    // The projection keeps the plane: a turn about the normal and a glide are not a mirror's.
    EXPECT_LT(std::acos(std::min(1.0, std::abs(p->plane.n.dot(plane.n)))), 1e-9);
  }
  for (const auto& [deg, glide_m] : {std::pair{3.0, 0.0}, std::pair{0.0, 0.06}}) {
    const auto p = geometry::NearestReflection(turned(deg, glide_m * in_plane));
    ASSERT_TRUE(p);
    const auto f = internal::CheckRigidProjection(*p, rig);
    ASSERT_TRUE(f) << deg << " " << glide_m;
    EXPECT_EQ(f->termination, Termination::kNoConvergence);
    EXPECT_NE(f->reason.find("not a mirror displacement"), std::string::npos) << f->reason;
  }
}

// The paper's method on the synthetic cell, whose robot column and arm stand far above the
// 0.30 m threshold: a success is right (1 deg, 20 mm), a failure names its reason, and the
// registrations that lock onto a wrong alignment (here from the true plane, 4.8 deg off, and
// from a 4 deg tip, 23.6 deg off) are turned into failures by the method's gates.
TEST(Rigid, RightOrReportedFailureOnTheSyntheticCell) {
  int successes = 0, gated_wrong = 0;
  for (const auto& [h, v, t] : {std::tuple{0.0, 0.0, 0.0}, std::tuple{1.0, 0.0, 0.0},
                                std::tuple{-4.0, 0.0, 0.0}, std::tuple{0.0, 0.0, -0.02}}) {
    // Sampled every 4 mm: the method's 5 mm voxels and 1 cm normals need the density.
    const Scenario s = MakeScenario(h, v, t, 0.06, 0.004);
    CalibrationOptions o;
    o.method = Method::kRigid;
    const CalibrationSummary r = Calibrate(s.problem, o);
    SCOPED_TRACE(::testing::Message() << h << " " << v << " " << t << ": " << r.failure_reason);
    EXPECT_EQ(r.selection, PointSelection::kRobotOnly);
    EXPECT_FALSE(r.radius_estimated);
    const geometry::MirrorError e = geometry::ComputeMirrorError(r.plane, s.truth);
    if (!r.success) {
      EXPECT_FALSE(r.failure_reason.empty());
      // The plane a gate rejected stays in the summary: was it wrong?
      const bool gate = r.failure_reason.find("not a mirror displacement") != std::string::npos ||
                        r.failure_reason.find("under the reported plane") != std::string::npos;
      gated_wrong += gate && e.rotation_rad > 1.0 * kDegToRad;
      continue;
    }
    ++successes;
    EXPECT_LT(e.rotation_rad, 1.0 * kDegToRad);
    EXPECT_LT(e.translation_m, 0.02);
    EXPECT_GE(r.inlier_ratio, o.rigid.min_fitness);
  }
  EXPECT_GE(successes, 2);
  EXPECT_GE(gated_wrong, 1);
}

// --- Defects of Calibrate -----------------------------------------------------------------

// Defect: the encoder-offset failure path reported the default method and seconds = 0.
TEST(Calibrate, EncoderOffsetFailureReportsMethodAndTime) {
  Scenario s = MakeScenario(0.0, 0.0, 0.0);
  // No floor where the problem says it is: the offset cannot be estimated.
  s.problem.floor_z_base_m = 10.0;
  CalibrationOptions o;
  o.method = Method::kRigid;
  o.estimate_encoder_offset = true;
  const CalibrationSummary r = Calibrate(s.problem, o);
  EXPECT_FALSE(r.success);
  EXPECT_EQ(r.termination, Termination::kNoData);
  EXPECT_NE(r.failure_reason.find("encoder offset"), std::string::npos);
  EXPECT_EQ(r.method, Method::kRigid);
  EXPECT_EQ(r.selection, PointSelection::kRobotOnly);
  EXPECT_GT(r.seconds, 0.0);
  EXPECT_TRUE(r.H_real_virtual.isApprox(geometry::ReflectionMatrix(r.plane)));
}

// Defect: floor_z_base_m defaulted to the default cell's 2.1 m.
TEST(Calibrate, FloorHeightIsRequired) {
  Scenario s = MakeScenario(0.0, 0.0, 0.0);
  s.problem.floor_z_base_m = CalibrationProblem{}.floor_z_base_m;
  EXPECT_FALSE(std::isfinite(s.problem.floor_z_base_m));
  for (const bool offset : {false, true}) {
    CalibrationOptions o;
    o.estimate_encoder_offset = offset;
    try {
      Calibrate(s.problem, o);
      FAIL() << "expected InputError";
    } catch (const InputError& e) {
      EXPECT_EQ(e.field(), "floor_z_base_m");
    }
  }
  EXPECT_THROW(EstimateEncoderOffset(s.problem), InputError);
}

// Defect (through the public API): estimate_radius = false reported radius_observable = true.
TEST(Calibrate, RadiusHeldByOptionIsNotObservable) {
  const Scenario s = MakeScenario(1.0, -1.0, 0.005);
  CalibrationOptions o;
  o.estimate_radius = false;
  const CalibrationSummary r = Calibrate(s.problem, o);
  ASSERT_TRUE(r.success) << r.failure_reason;
  EXPECT_FALSE(r.radius_estimated);
  EXPECT_FALSE(r.radius_observable);
}

// --- Options ------------------------------------------------------------------------------

TEST(CalibrationOptions, NestedValidateNamesThePath) {
  CalibrationOptions o;
  EXPECT_EQ(o.Validate(), "");
  o.ransac.inlier_m = 0.0;
  EXPECT_EQ(o.Validate().rfind("ransac.inlier_m: must be > 0", 0), 0u) << o.Validate();
  CalibrationOptions g;
  g.start.fine_grid.radius_m = -1.0;
  EXPECT_EQ(g.Validate().rfind("start.fine_grid.radius_m: ", 0), 0u) << g.Validate();
  CalibrationOptions n;
  n.nls.min_gate_m = 1.0;  // above the first gate
  EXPECT_EQ(n.Validate().rfind("nls.min_gate_m: ", 0), 0u) << n.Validate();
  CalibrationOptions r;
  r.rigid.ransac_iterations = 0;
  EXPECT_EQ(r.Validate().rfind("rigid.ransac_iterations: ", 0), 0u) << r.Validate();
  // The rigid method's RANSAC budget is its own default, not a floor applied behind the user.
  EXPECT_EQ(CalibrationOptions{}.rigid.ransac_iterations, 100000);
  EXPECT_EQ(CalibrationOptions{}.ransac.iterations, 3000);
}

TEST(Termination, OneSpellingEachWayRoundTrips) {
  for (const Termination t :
       {Termination::kNotRun, Termination::kConverged, Termination::kMaxIterations,
        Termination::kNoData, Termination::kNoOverlap, Termination::kInitialisationFailed,
        Termination::kNoConvergence, Termination::kResidualTooHigh,
        Termination::kDegenerateGeometry, Termination::kTooFewCorrespondences,
        Termination::kNumericalFailure, Termination::kInvalidInput, Termination::kNoCapture})
    EXPECT_EQ(geometry::ParseTermination(geometry::ToString(t)), t);
  // The spellings files and studies' CSVs carry.
  EXPECT_STREQ(geometry::ToString(Termination::kConverged), "converged");
  EXPECT_STREQ(geometry::ToString(Termination::kNoOverlap), "no_overlap");
  EXPECT_STREQ(geometry::ToString(Termination::kResidualTooHigh), "residual_too_high");
  EXPECT_STREQ(geometry::ToString(Termination::kInitialisationFailed), "initialisation_failed");
  EXPECT_THROW(geometry::ParseTermination("done"), InputError);
}

}  // namespace
}  // namespace mirrorcal::calib
