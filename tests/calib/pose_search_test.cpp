// Tests of the calibration pose search: N_points counting, the information prediction, the
// paper's Algorithm 1 and the NLopt model search, the sensing backends.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <random>

#include "mirrorcal/datasets/capture_io.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/manifold.hpp"
#include "mirrorcal/geometry/tilt.hpp"
#include "mirrorcal/calib/pose_search.hpp"
#include "mirrorcal/calib/sensing_backend.hpp"

namespace mirrorcal::calib {
namespace {


std::vector<double> DefaultJoints(const datasets::CellConfig& cell) {
  return {cell.robots[0].joints_rad.begin(), cell.robots[0].joints_rad.end()};
}

// A fake cell whose robot-point counts are a known function of joints 2 and 3: the direct scan
// holds `direct` points 0.5 m above the floor plus floor points (which must not count), the
// reflection scan `reflect` virtual points of a point 0.5 m above the floor seen through the
// nominal mirror, plus virtual floor points and points seen directly (which must not count).
class ToyBackend final : public SensingBackend {
 public:
  ToyBackend(datasets::CellConfig cell, double q2_opt, double q3_opt)
      : cell_(std::move(cell)), q2_opt_(q2_opt), q3_opt_(q3_opt) {}
  std::string name() const override { return "toy"; }

  // Separable, maximal at (q2_opt, q3_opt): every coordinate-wise search finds it.
  static int Bump(double peak, double dq) {
    return static_cast<int>(std::lround(peak * std::exp(-dq * dq / (2.0 * 0.5 * 0.5))));
  }
  int DirectCount(const std::vector<double>& q) const {
    return Bump(3000.0, q[1] - q2_opt_) + Bump(3000.0, q[2] - q3_opt_);
  }
  int ReflectCount(const std::vector<double>& q) const {
    return Bump(1000.0, q[1] - q2_opt_) + Bump(1000.0, q[2] - q3_opt_);
  }

 protected:
  ScanPair DoSense(const std::vector<double>& q) override {
    const double floor_z = cell_.sensor.height_m;
    const int nd = DirectCount(q), nr = ReflectCount(q);
    ScanPair pair;
    pair.joints_rad = q;
    const int floor_pts = 50;
    pair.direct.points.resize(3, nd + floor_pts);
    for (int i = 0; i < nd; ++i)
      pair.direct.points.col(i) = Vec3(0.001 * (i % 100), 0.001 * (i / 100), floor_z - 0.5);
    for (int i = 0; i < floor_pts; ++i)
      pair.direct.points.col(nd + i) = Vec3(0.01 * i, 0.2, floor_z - 0.001);
    pair.direct.width = static_cast<int>(pair.direct.points.cols());
    pair.direct.height = 1;

    const double theta = 48.0 * kDegToRad;
    const geometry::TiltUnitModel tilt = cell_.tilt.Nominal();
    const Mat4 T_tilted_base = InverseOrthogonal(tilt.TBaseTilted(theta));
    const geometry::Plane plane = datasets::NominalMirror(cell_, 0).plane();
    auto virtual_of = [&](const Vec3& X_real) {
      return Apply(T_tilted_base, geometry::Reflect(plane, X_real));
    };
    pair.reflection.tilt_rad = theta;
    const int extra = 40;
    pair.reflection.points.resize(3, nr + 2 * extra);
    for (int i = 0; i < nr; ++i)
      pair.reflection.points.col(i) = virtual_of(Vec3(0.001 * (i % 100), 0.0, floor_z - 0.5));
    for (int i = 0; i < extra; ++i) {
      // Virtual floor point: through the mirror but below the threshold.
      pair.reflection.points.col(nr + i) = virtual_of(Vec3(0.2 + 0.005 * i, 0.0, floor_z - 0.01));
      // High point seen directly (not through the mirror).
      pair.reflection.points.col(nr + extra + i) =
          Apply(T_tilted_base, Vec3(0.3 + 0.005 * i, 0.0, floor_z - 0.5));
    }
    pair.reflection.width = static_cast<int>(pair.reflection.points.cols());
    pair.reflection.height = 1;
    return pair;
  }

 private:
  datasets::CellConfig cell_;
  double q2_opt_, q3_opt_;
};

double GridAngle(int joint, int i, int n) {
  const datasets::JointSpec& s = datasets::CobottaJoints()[joint - 1];
  return s.min_rad + i * (s.max_rad - s.min_rad) / (n - 1);
}

TEST(PointCount, ToyScanCountsOnlyHighPointsThroughTheMirror) {
  const datasets::CellConfig cell = datasets::DefaultCell();
  ToyBackend toy(cell, 30.0 * kDegToRad, 60.0 * kDegToRad);
  const std::vector<double> q = DefaultJoints(cell);
  const ScanPair pair = toy.Sense(q);
  const PointCount c = CountRobotPoints(pair, cell);
  EXPECT_EQ(c.direct, toy.DirectCount(q));
  EXPECT_EQ(c.reflect, toy.ReflectCount(q));
  EXPECT_DOUBLE_EQ(c.n_points, c.direct + 2.0 * c.reflect);
  EXPECT_EQ(toy.captures_spent(), 1);
}

TEST(Algorithm1, ToyFindsTheGridOptimumAndSpendsJointsTimesNCaptures) {
  const datasets::CellConfig cell = datasets::DefaultCell();
  const int n = 10;
  const double q2_opt = GridAngle(2, 6, n), q3_opt = GridAngle(3, 3, n);
  ToyBackend toy(cell, q2_opt, q3_opt);
  Algorithm1Options o;
  o.samples_per_joint = n;
  o.skip_floor_collisions = false;  // the toy has no floor: every grid pose is sensed
  o.predict_information = false;
  const PoseSearchResult r = RunAlgorithm1(toy, cell, DefaultJoints(cell), o);
  ASSERT_TRUE(r.success) << r.termination;
  EXPECT_NEAR(r.joints_rad[1], q2_opt, 1e-12);
  EXPECT_NEAR(r.joints_rad[2], q3_opt, 1e-12);
  EXPECT_EQ(r.captures_spent, 2 * n);
  EXPECT_EQ(toy.captures_spent(), 2 * n);
  EXPECT_EQ(r.model_evaluations, 0);
  EXPECT_EQ(static_cast<int>(r.trials.size()), 2 * n);
  EXPECT_DOUBLE_EQ(r.points.n_points, toy.DirectCount(r.joints_rad) +
                                          2.0 * toy.ReflectCount(r.joints_rad));
  // The other joints are untouched.
  const std::vector<double> q0 = DefaultJoints(cell);
  for (int k : {0, 3, 4, 5}) EXPECT_EQ(r.joints_rad[k], q0[k]);
}

TEST(Algorithm1, SkippedCollidingPosesSpendNoCapture) {
  const datasets::CellConfig cell = datasets::DefaultCell();
  ToyBackend toy(cell, 30.0 * kDegToRad, 60.0 * kDegToRad);
  Algorithm1Options o;
  o.predict_information = false;
  const PoseSearchResult r = RunAlgorithm1(toy, cell, DefaultJoints(cell), o);
  int sensed = 0;
  for (const PoseTrial& t : r.trials) {
    sensed += t.sensed;
    if (!t.sensed) {
      EXPECT_LT(FloorClearance(cell, 0, t.joints_rad), o.floor_margin_m);
    }
  }
  EXPECT_EQ(r.captures_spent, sensed);
  EXPECT_EQ(toy.captures_spent(), sensed);
  EXPECT_GE(r.floor_clearance_m, o.floor_margin_m);
}

void ExpectWithinLimits(const std::vector<double>& q) {
  EXPECT_EQ(datasets::JointsWithinLimits(q), "");
}

TEST(ModelSearch, ToyReachesTheContinuousOptimumWithinLimits) {
  const datasets::CellConfig cell = datasets::DefaultCell();
  const double q2_opt = 27.0 * kDegToRad, q3_opt = 63.0 * kDegToRad;  // between grid points
  ASSERT_GT(FloorClearance(cell, 0, {0, q2_opt, q3_opt, 0, 60 * kDegToRad, 0}), 0.05);
  ToyBackend toy(cell, q2_opt, q3_opt);
  ModelSearchOptions o;
  o.max_evaluations = 120;
  const PoseSearchResult r = RunModelSearch(toy, cell, DefaultJoints(cell), o);
  ASSERT_TRUE(r.success) << r.termination;
  ExpectWithinLimits(r.joints_rad);
  EXPECT_NEAR(r.joints_rad[1], q2_opt, 2.0 * kDegToRad);
  EXPECT_NEAR(r.joints_rad[2], q3_opt, 2.0 * kDegToRad);
  EXPECT_EQ(r.captures_spent, 0);
  EXPECT_EQ(r.model_evaluations, toy.captures_spent());
  EXPECT_LE(r.objective_evaluations, o.max_evaluations);
  EXPECT_GE(r.floor_clearance_m, o.floor_margin_m);
}

TEST(ModelSearch, InfeasibleOptimumGivesAFeasiblePose) {
  // The toy's optimum puts the arm into the floor (shoulder at its 100 deg limit, leaning
  // over): the search must return a pose with floor clearance, never the colliding optimum.
  const datasets::CellConfig cell = datasets::DefaultCell();
  const double q2_opt = 100.0 * kDegToRad, q3_opt = 60.0 * kDegToRad;
  ASSERT_LT(FloorClearance(cell, 0, {0, q2_opt, q3_opt, 0, 60 * kDegToRad, 0}), 0.0);
  ToyBackend toy(cell, q2_opt, q3_opt);
  ModelSearchOptions o;
  o.max_evaluations = 80;
  const PoseSearchResult r = RunModelSearch(toy, cell, DefaultJoints(cell), o);
  ASSERT_TRUE(r.success) << r.termination;
  ExpectWithinLimits(r.joints_rad);
  EXPECT_GE(FloorClearance(cell, 0, r.joints_rad), o.floor_margin_m);
  int rejected = 0;
  for (const PoseTrial& t : r.trials) rejected += !t.sensed;
  EXPECT_GT(rejected, 0);  // the constraint was active
  EXPECT_EQ(r.model_evaluations + rejected, r.objective_evaluations);
}

TEST(ModelSearch, SimulatorSearchRespectsLimitsFloorAndVisibility) {
  const datasets::CellConfig cell = datasets::DefaultCell();
  SimulatorBackendOptions so;
  so.decimation = 16;
  SimulatorBackend sim(cell, so);
  ModelSearchOptions o;
  o.criterion = SearchCriterion::kLogDetInformation;
  o.max_evaluations = 24;
  const PoseSearchResult r = RunModelSearch(sim, cell, DefaultJoints(cell), o);
  ASSERT_TRUE(r.success) << r.termination;
  ExpectWithinLimits(r.joints_rad);
  EXPECT_GE(FloorClearance(cell, 0, r.joints_rad), o.floor_margin_m);
  EXPECT_GT(r.points.reflect, 0);
  EXPECT_GT(r.information.overlap_points, 0);
  EXPECT_EQ(r.captures_spent, 0);
  EXPECT_EQ(r.model_evaluations, sim.captures_spent());
}

TEST(ModelSearch, DeterministicForTheSeed) {
  const datasets::CellConfig cell = datasets::DefaultCell();
  SimulatorBackendOptions so;
  so.decimation = 16;
  ModelSearchOptions o;
  o.max_evaluations = 16;
  o.global_algorithm = "GN_CRS2_LM";
  o.seed = 5;
  SimulatorBackend a(cell, so), b(cell, so);
  const PoseSearchResult ra = RunModelSearch(a, cell, DefaultJoints(cell), o);
  const PoseSearchResult rb = RunModelSearch(b, cell, DefaultJoints(cell), o);
  EXPECT_EQ(ra.joints_rad, rb.joints_rad);
  EXPECT_EQ(ra.objective, rb.objective);
}

// Counts robot-labelled points above the threshold using the truth (labels, the true mirror
// and the true tilt unit), and the points the counting flagged that are not robot points.
struct TruthCounts {
  int direct = 0, reflect = 0, false_direct = 0, false_reflect = 0;
};
TruthCounts CountWithTruth(const ScanPair& pair, const datasets::CellConfig& cell,
                           const PointCountOptions& co) {
  const PointMasks m = RobotPointMasks(pair, cell, co);
  const double floor_z = cell.sensor.height_m;
  auto is_robot = [](std::int32_t label) { return label >= 1 && label <= 7; };
  TruthCounts t;
  for (Eigen::Index i = 0; i < pair.direct.points.cols(); ++i) {
    const bool robot = is_robot(pair.direct_truth->label[i]);
    t.direct += robot && floor_z - pair.direct.points(2, i) > EffectiveHeightThreshold(cell, co);
    t.false_direct += m.direct[i] && !robot;
  }
  const Mat4 H_T_true = geometry::ReflectionMatrix(datasets::TrueMirror(cell, 0).plane()) *
                        cell.tilt.True().TBaseTilted(pair.reflection.tilt_rad);
  for (Eigen::Index i = 0; i < pair.reflection.points.cols(); ++i) {
    const bool robot =
        pair.reflection_truth->via_mirror[i] && is_robot(pair.reflection_truth->label[i]);
    t.false_reflect += m.reflect[i] && !robot;
    if (!robot) continue;
    const Vec3 X = Apply(H_T_true, Vec3(pair.reflection.points.col(i)));
    t.reflect += floor_z - X.z() > EffectiveHeightThreshold(cell, co);
  }
  return t;
}

TEST(PointCount, ConsistentWithTruthLabelsOnASimulatedPair) {
  datasets::CellConfig cell = datasets::DefaultCell();
  // No boxes: the cell's threshold is the base box's 0.10 m + 5 cm (CellThresholdCounts...
  // below covers the boxes).
  cell.boxes.count = 0;
  SimulatorBackendOptions so;
  so.decimation = 4;
  const PointCountOptions co;
  ASSERT_DOUBLE_EQ(EffectiveHeightThreshold(cell, co), 0.15);
  {
    // True mirror = nominal mirror: the counts are the truth's exactly.
    SimulatorBackend sim(cell, so);
    const ScanPair pair = sim.Sense(DefaultJoints(cell));
    ASSERT_TRUE(pair.direct_truth && pair.reflection_truth);
    const PointCount c = CountRobotPoints(pair, cell, co);
    const TruthCounts t = CountWithTruth(pair, cell, co);
    ASSERT_GT(t.direct, 250);
    ASSERT_GT(t.reflect, 100);
    EXPECT_EQ(c.direct, t.direct);
    EXPECT_EQ(c.reflect, t.reflect);
    EXPECT_EQ(t.false_direct, 0);
    EXPECT_EQ(t.false_reflect, 0);
  }
  {
    // Displaced mirror: pre-reflecting with the nominal mirror moves heights by ~1 cm, so
    // points near the threshold (on the lowest links) may fall out; never more than a few
    // percent, and nothing that is not the robot comes in.
    cell.mirrors[0].displacement.rot_horizontal_rad = 0.4 * kDegToRad;
    SimulatorBackend sim(cell, so);
    const ScanPair pair = sim.Sense(DefaultJoints(cell));
    const PointCount c = CountRobotPoints(pair, cell, co);
    const TruthCounts t = CountWithTruth(pair, cell, co);
    EXPECT_EQ(c.direct, t.direct);
    EXPECT_NEAR(c.reflect, t.reflect, 0.10 * t.reflect);
    EXPECT_EQ(t.false_direct, 0);
    EXPECT_EQ(t.false_reflect, 0);
  }
}

// N_points with the cell's height threshold (0.30 m on the default cell: the tallest box is
// 0.25 m) counts no box and no floor point, in either view; the old fixed 5 cm counted boxes.
TEST(PointCount, CellThresholdCountsNoBoxPointOnTheDefaultCell) {
  const datasets::CellConfig cell = datasets::DefaultCell();
  ASSERT_GT(cell.boxes.count, 0);
  SimulatorBackendOptions so;
  so.decimation = 4;
  SimulatorBackend sim(cell, so);
  // A pose that lifts the arm above the boxes (elbow up), and the cell's default pose.
  for (const std::vector<double>& q :
       {DefaultJoints(cell), std::vector<double>{0.0, 0.0, 60.0 * kDegToRad, 0.0, 30.0 * kDegToRad, 0.0}}) {
    const ScanPair pair = sim.Sense(q);
    ASSERT_TRUE(pair.direct_truth && pair.reflection_truth);
    const datasets::ScanTruth& td = *pair.direct_truth;
    const datasets::ScanTruth& tr = *pair.reflection_truth;
    const int robots = static_cast<int>(cell.robots.size());
    auto is_box = [&](std::int32_t label) { return label >= datasets::BoxLabel(robots, 0); };
    auto count = [&](const PointCountOptions& co, int* robot, int* box, int* floor) {
      const PointMasks m = RobotPointMasks(pair, cell, co);
      *robot = *box = *floor = 0;
      for (std::size_t i = 0; i < m.direct.size(); ++i) {
        if (!m.direct[i]) continue;
        const std::int32_t l = td.label[i];
        ++(l == 0 ? *floor : is_box(l) ? *box : *robot);
      }
      for (std::size_t i = 0; i < m.reflect.size(); ++i) {
        if (!m.reflect[i]) continue;
        const std::int32_t l = tr.label[i];
        ++(l == 0 ? *floor : is_box(l) ? *box : *robot);
      }
    };
    int robot = 0, box = 0, floor = 0;
    count(PointCountOptions{}, &robot, &box, &floor);
    EXPECT_EQ(EffectiveHeightThreshold(cell, PointCountOptions{}), 0.30);
    EXPECT_GT(robot, 50);
    EXPECT_EQ(box, 0);
    EXPECT_EQ(floor, 0);
    // The objective itself: N_points is made of those robot points only.
    const PointCount c = CountRobotPoints(pair, cell);
    EXPECT_EQ(c.direct + c.reflect, robot);
    // The test can fail: with the former fixed 5 cm (now an explicit override) boxes count.
    PointCountOptions low;
    low.height_threshold_override_m = 0.05;
    count(low, &robot, &box, &floor);
    EXPECT_GT(box, 100);
  }
}

TEST(Information, JacobianMatchesFiniteDifferences) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int trial = 0; trial < 20; ++trial) {
    const geometry::Plane plane =
        geometry::MakePlane(Vec3(1.0, 0.2 * u(rng), 0.2 * u(rng)), 1.2 + 0.1 * u(rng));
    const double theta = trial == 0 ? 0.0 : 0.8 * u(rng), r = 0.06;
    const Vec3 v(0.5 * u(rng), 0.5 * u(rng), 2.5 + 0.3 * u(rng));
    const Vec3 m = Vec3(u(rng), u(rng), u(rng)).normalized();
    const Eigen::Matrix<double, 1, 4> J = PointToPlaneJacobian(plane, theta, r, v, m);
    auto residual = [&](const Eigen::Vector4d& delta) {
      const geometry::Plane p = geometry::PlanePlus(plane, delta.head<3>());
      const Vec3 X =
          Apply(geometry::ReflectionMatrix(p) * geometry::TiltTransform(theta, r + delta(3)), v);
      return m.dot(X);
    };
    const double h = 1e-6;
    for (int k = 0; k < 4; ++k) {
      Eigen::Vector4d e = Eigen::Vector4d::Zero();
      e(k) = h;
      const double fd = (residual(e) - residual(-e)) / (2.0 * h);
      EXPECT_NEAR(J(k), fd, 1e-6) << "trial " << trial << " parameter " << k;
    }
  }
}

TEST(Information, MoreOverlapPointsGiveSmallerPredictedStd) {
  datasets::CellConfig cell = datasets::DefaultCell();
  cell.boxes.count = 0;
  SimulatorBackendOptions so;
  so.decimation = 8;
  SimulatorBackend sim(cell, so);
  // Arm stretched up and leaning toward the mirror (large in both views) against the arm
  // folded low (little above the threshold).
  const std::vector<double> big = {0, 30 * kDegToRad, 30 * kDegToRad, 0, 60 * kDegToRad, 0};
  const std::vector<double> small = {0, -40 * kDegToRad, 140 * kDegToRad, 0, 0, 0};
  // The folded arm must keep some points for its information to be invertible: an explicit
  // 5 cm threshold (the cell's 15 cm leaves it almost nothing).
  InformationOptions io;
  io.counting.height_threshold_override_m = 0.05;
  const InformationPrediction a = PredictInformation(sim.Sense(big), cell, io);
  const InformationPrediction b = PredictInformation(sim.Sense(small), cell, io);
  ASSERT_TRUE(a.invertible);
  ASSERT_TRUE(b.invertible);
  EXPECT_GT(a.overlap_points, b.overlap_points);
  EXPECT_LT(a.normal_std_rad, b.normal_std_rad);
  EXPECT_LT(a.offset_std_m, b.offset_std_m);
  EXPECT_GT(a.log_det, b.log_det);
  // The covariance is the inverse of the information.
  EXPECT_LT((a.covariance * a.information - Eigen::Matrix4d::Identity()).norm(), 1e-6);
}

template <typename Fn>
void ExpectFieldError(Fn fn, const std::string& field) {
  try {
    fn();
    ADD_FAILURE() << "no InputError for " << field;
  } catch (const InputError& e) {
    EXPECT_EQ(e.field(), field) << e.what();
    EXPECT_EQ(e.source(), "<options>");
  }
}

TEST(Options, ValidationNamesTheField) {
  const datasets::CellConfig cell = datasets::DefaultCell();
  ToyBackend toy(cell, 0.0, 1.0);
  const std::vector<double> q = DefaultJoints(cell);
  {
    Algorithm1Options o;
    o.samples_per_joint = 0;
    EXPECT_NE(o.Validate().find("samples_per_joint"), std::string::npos);
    ExpectFieldError([&] { RunAlgorithm1(toy, cell, q, o); }, "samples_per_joint");
  }
  {
    Algorithm1Options o;
    o.joints = {2, 7};
    ExpectFieldError([&] { RunAlgorithm1(toy, cell, q, o); }, "joints");
  }
  {
    Algorithm1Options o;
    o.counting.alpha = -1.0;
    ExpectFieldError([&] { RunAlgorithm1(toy, cell, q, o); }, "counting.alpha");
  }
  {
    ModelSearchOptions o;
    o.global_algorithm = "LN_BOBYQA";
    ExpectFieldError([&] { RunModelSearch(toy, cell, q, o); }, "global_algorithm");
  }
  {
    ModelSearchOptions o;
    o.max_evaluations = 1;
    ExpectFieldError([&] { RunModelSearch(toy, cell, q, o); }, "max_evaluations");
  }
  {
    PointCountOptions o;
    o.height_threshold_override_m = -0.1;
    ExpectFieldError([&] { CountRobotPoints(toy.Sense(q), cell, o); }, "height_threshold_override_m");
  }
  {
    SimulatorBackendOptions o;
    o.decimation = 0;
    ExpectFieldError([&] { SimulatorBackend(cell, o); }, "decimation");
  }
  {
    std::vector<double> bad = q;
    bad[2] = 170 * kDegToRad;
    ExpectFieldError([&] { RunAlgorithm1(toy, cell, bad, Algorithm1Options{}); },
                     "initial_joints");
  }
  EXPECT_EQ(toy.captures_spent(), 1);  // only the CountRobotPoints case sensed
}

TEST(Options, NestedOptionsPrefixTheirMemberName) {
  // geometry/error.hpp: "" when valid, "<field path>: <reason>" otherwise, nested structs
  // prefixed with their member name (NestedError).
  EXPECT_EQ(PointCountOptions{}.Validate(), "");
  EXPECT_EQ(InformationOptions{}.Validate(), "");
  EXPECT_EQ(Algorithm1Options{}.Validate(), "");
  EXPECT_EQ(ModelSearchOptions{}.Validate(), "");
  EXPECT_EQ(SimulatorBackendOptions{}.Validate(), "");
  const datasets::CellConfig cell = datasets::DefaultCell();
  ToyBackend toy(cell, 0.0, 1.0);
  const std::vector<double> q = DefaultJoints(cell);

  InformationOptions info;
  info.counting.mirror_index = -1;
  EXPECT_EQ(info.Validate().rfind("counting.mirror_index: ", 0), 0u) << info.Validate();
  Algorithm1Options a;
  a.information.counting.alpha = -1.0;
  EXPECT_EQ(a.Validate().rfind("information.counting.alpha: ", 0), 0u) << a.Validate();
  ExpectFieldError([&] { RunAlgorithm1(toy, cell, q, a); }, "information.counting.alpha");
  ModelSearchOptions m;
  m.information.max_planarity = 2.0;
  EXPECT_EQ(m.Validate().rfind("information.max_planarity: ", 0), 0u) << m.Validate();
  ExpectFieldError([&] { RunModelSearch(toy, cell, q, m); }, "information.max_planarity");
  m = ModelSearchOptions{};
  m.counting.mirror_margin_m = std::nan("");
  EXPECT_EQ(m.Validate().rfind("counting.mirror_margin_m: ", 0), 0u) << m.Validate();
  SimulatorBackendOptions so;
  so.fixed_tilt_rad = std::nan("");
  EXPECT_EQ(so.Validate().rfind("fixed_tilt_rad: ", 0), 0u) << so.Validate();
  ExpectFieldError([&] { SimulatorBackend(cell, so); }, "fixed_tilt_rad");

  // The InputError states the reason once (it used to repeat the field: "x': x: ...").
  Algorithm1Options b;
  b.samples_per_joint = 0;
  try {
    RunAlgorithm1(toy, cell, q, b);
    ADD_FAILURE() << "no InputError";
  } catch (const InputError& e) {
    EXPECT_EQ(std::string(e.what()), "<options>: field 'samples_per_joint': must be >= 1");
  }
}

TEST(RecordedBackend, ReturnsTheMatchingCaptureAndNamesTheIndexOtherwise) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::path(MIRRORCAL_TEST_TMP_DIR) / "recorded_poses";
  fs::remove_all(dir);
  fs::create_directories(dir);
  const datasets::CellConfig cell = datasets::DefaultCell();
  SimulatorBackendOptions so;
  so.decimation = 32;
  SimulatorBackend sim(cell, so);
  const std::vector<double> q0 = DefaultJoints(cell);
  std::vector<double> q1 = q0;
  q1[1] = 40 * kDegToRad;
  std::vector<RecordedPose> index;
  for (const auto& [q, name] : {std::pair{q0, "pose_000"}, std::pair{q1, "pose_001"}}) {
    const ScanPair p = sim.Sense(q);
    datasets::Capture cap;
    cap.cell_name = cell.name;
    cap.scans = {p.direct, p.reflection};
    datasets::SaveCapture(cap, (dir / name).string());
    index.push_back({q, name});
  }
  RecordedBackend::WriteIndex(dir.string(), index);

  RecordedBackend rec(dir.string());
  ASSERT_EQ(rec.poses().size(), 2u);
  std::vector<double> q = q1;
  q[1] += 0.2 * kDegToRad;  // within the 0.5 deg tolerance
  const ScanPair p = rec.Sense(q);
  EXPECT_NEAR(p.joints_rad[1], q1[1], 1e-9);
  EXPECT_EQ(p.direct.tilt_rad, 0.0);
  EXPECT_NE(p.reflection.tilt_rad, 0.0);
  // The reflection scan of that pose, seen through the mirror (a 5 cm threshold: a
  // decimation-32 scan keeps few points above the cell's 0.30 m).
  PointCountOptions low;
  low.height_threshold_override_m = 0.05;
  EXPECT_GT(CountRobotPoints(p, cell, low).reflect, 0);
  EXPECT_EQ(rec.captures_spent(), 1);

  q[1] = 60 * kDegToRad;
  try {
    rec.Sense(q);
    ADD_FAILURE() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_EQ(e.source(), (dir / kPoseIndexName).string());
    EXPECT_EQ(e.field(), "poses");
  }
  EXPECT_EQ(rec.captures_spent(), 1);  // a failed Sense() spends nothing
}

}  // namespace
}  // namespace mirrorcal::calib
