#include "mirrorcal/datasets/simulator.hpp"

#include <gtest/gtest.h>

#include <cmath>

#include "mirrorcal/geometry/error.hpp"
#include "simulator_fixtures.hpp"

namespace mirrorcal::datasets {
namespace {

using namespace test;  // NOLINT(google-build-using-namespace): the shared fixtures

// A cell whose true models differ from the nominal ones (mirror displaced, encoder offset).
CellConfig PerturbedCell() {
  CellConfig c = DefaultCell();
  c.tilt.zero_offset_rad = 0.4 * kDegToRad;
  c.mirrors[0].displacement = {1.5 * kDegToRad, -1.0 * kDegToRad, Vec3(0.005, -0.003, 0.004)};
  return c;
}

// Distance of a point (B) to the surface of a floor box placement.
double BoxSurfaceDistance(const CellConfig& cell, const BoxPlacement& b, const Vec3& X_B) {
  const Vec3 X_W = Apply(cell.T_world_base(), X_B);
  const Mat3 R = Eigen::AngleAxisd(b.yaw_rad, Vec3::UnitZ()).toRotationMatrix();
  const Vec3 c(b.center_xy_m.x(), b.center_xy_m.y(), 0.5 * b.size_m.z());
  const Vec3 q = (R.transpose() * (X_W - c)).cwiseAbs() - 0.5 * b.size_m;
  const double outside = q.cwiseMax(0.0).norm();
  return outside > 0.0 ? outside : -q.maxCoeff();
}

// Residuals normalised by their sigma are Gaussian: about 0.27 % beyond 3 sigma, none far out.
// (A per-point 3-sigma bound would fail by design on thousands of points.)
class NoiseCheck {
 public:
  void Add(double error, double sigma) {
    const double z = std::abs(error) / sigma;
    ++n_;
    beyond3_ += z > 3.0;
    max_ = std::max(max_, z);
  }
  void Expect(int min_points) const {
    EXPECT_GE(n_, min_points);
    EXPECT_LT(beyond3_, 0.006 * n_ + 1) << beyond3_ << " of " << n_ << " beyond 3 sigma";
    EXPECT_LT(max_, 6.0);
  }

 private:
  int n_ = 0, beyond3_ = 0;
  double max_ = 0.0;
};

TEST(SimulatorTest, OrganisedOutputAndDecimation) {
  const Simulator sim(DefaultCell());
  const RenderedScan r = sim.Render(0.0, LowRes(8));
  EXPECT_EQ(r.scan.width, 160);
  EXPECT_EQ(r.scan.height, 128);
  EXPECT_EQ(r.scan.points.cols(), 160 * 128);
  EXPECT_EQ(r.truth.label.size(), 160u * 128u);
  EXPECT_EQ(r.scan.sensor_id, "main");
  ASSERT_EQ(r.scan.robots.size(), 1u);
  EXPECT_EQ(r.scan.robots[0].robot_id, "robot0");
  EXPECT_GT(r.scan.CountValid(), 160u * 128u * 9 / 10);
  for (Eigen::Index i = 0; i < r.scan.points.cols(); ++i)
    EXPECT_EQ(r.scan.points.col(i).allFinite(), r.truth.label[i] >= 0);
}

TEST(SimulatorTest, LabelTableCoversRobotsAndBoxes) {
  const CellConfig c = DefaultCell();
  const auto labels = CellTruthLabels(c, 4);
  ASSERT_EQ(labels.size(), 1u + 7u + 4u);
  EXPECT_EQ(labels[0].name, "floor");
  EXPECT_EQ(labels[1].label, RobotLabel(0, 0));
  EXPECT_EQ(labels[1].name, "robot0/base");
  EXPECT_EQ(labels[8].label, BoxLabel(1, 0));
  EXPECT_EQ(labels[8].name, "box0");
}

TEST(SimulatorTest, DirectFloorPointsAreAtTheFloorWithinNoise) {
  const Simulator sim(PerturbedCell());
  for (double theta : {0.0, 10.0 * kDegToRad, -15.0 * kDegToRad}) {
    const RenderedScan r = sim.Render(theta, LowRes());
    const Points3 X = PointsToBase(r.scan, r.truth, sim.true_tilt(), Planes(sim.true_mirrors()));
    NoiseCheck check;
    for (Eigen::Index i = 0; i < X.cols(); ++i) {
      if (r.truth.label[i] != 0 || r.truth.via_mirror[i]) continue;
      // Noise is along the ray, so the height error is at most the range error.
      check.Add(X(2, i) - 2.1, sim.cell().sensor.Sigma(r.scan.points.col(i).norm()));
    }
    check.Expect(5000);
  }
}

TEST(SimulatorTest, VirtualPointsMapOntoTheTrueSurfaces) {
  const Simulator sim(PerturbedCell());
  const double theta = MirrorTilt(sim);
  EXPECT_GT(theta, 30.0 * kDegToRad);  // positive tilt turns toward -x, where the mirror is
  const RenderedScan r = sim.Render(theta, LowRes());
  const Points3 X = PointsToBase(r.scan, r.truth, sim.true_tilt(), Planes(sim.true_mirrors()));
  const CellConfig& cell = sim.cell();
  NoiseCheck floor, boxes;
  for (Eigen::Index i = 0; i < X.cols(); ++i) {
    if (!r.truth.via_mirror[i]) continue;
    EXPECT_EQ(r.truth.mirror_index[i], 0);
    const double sigma = cell.sensor.Sigma(r.scan.points.col(i).norm());
    const int label = r.truth.label[i];
    if (label == 0) {
      floor.Add(X(2, i) - 2.1, sigma);
    } else if (label >= BoxLabel(1, 0)) {
      const BoxPlacement& b = sim.state().boxes[label - BoxLabel(1, 0)];
      boxes.Add(BoxSurfaceDistance(cell, b, X.col(i)), sigma);
    }
  }
  floor.Expect(1000);
  boxes.Expect(50);

  // The same points mapped with the nominal mirror miss the floor: the test can fail.
  const Points3 Xn =
      PointsToBase(r.scan, r.truth, sim.true_tilt(), {NominalMirror(cell, 0).plane()});
  double worst = 0.0;
  for (Eigen::Index i = 0; i < Xn.cols(); ++i)
    if (r.truth.via_mirror[i] && r.truth.label[i] == 0)
      worst = std::max(worst, std::abs(Xn(2, i) - 2.1));
  EXPECT_GT(worst, 0.02);
}

TEST(SimulatorTest, VirtualPointsLieBehindTheMirror) {
  const Simulator sim(FlatCell());
  const RenderedScan r = sim.Render(MirrorTilt(sim), LowRes(8));
  const Mat4 T = sim.true_tilt().TBaseTilted(r.scan.tilt_rad);
  const geometry::Plane p = sim.true_mirrors()[0].plane();
  int n = 0;
  for (Eigen::Index i = 0; i < r.scan.points.cols(); ++i) {
    if (!r.truth.via_mirror[i]) continue;
    EXPECT_LT(p.SignedDistance(Apply(T, Vec3(r.scan.points.col(i)))), 0.0);
    ++n;
  }
  EXPECT_GT(n, 100);
}

// Range residuals along the ray on a flat floor, normalised by the model's sigma.
double NormalisedNoiseStd(const CellConfig& cell) {
  const Simulator sim(cell);
  RenderOptions o = LowRes(2);
  o.dropouts = false;
  const RenderedScan r = sim.Render(0.0, o);
  double s2 = 0.0;
  int n = 0;
  for (Eigen::Index i = 0; i < r.scan.points.cols(); ++i) {
    if (r.truth.label[i] != 0 || r.truth.via_mirror[i]) continue;
    const Vec3 p = r.scan.points.col(i);
    const double range = p.norm();
    const double L = cell.sensor.height_m / (p.z() / range);  // true range at tilt 0
    const double e = (range - L) / cell.sensor.Sigma(L);
    s2 += e * e;
    ++n;
  }
  EXPECT_GT(n, 100000);
  return std::sqrt(s2 / n);
}

TEST(SimulatorTest, NoiseAlongTheRayMatchesTheModel) {
  CellConfig c = FlatCell();
  c.sensor.sigma_2m_m = 0.002;
  EXPECT_NEAR(NormalisedNoiseStd(c), 1.0, 0.1);
  c.sensor.noise_model = NoiseModel::kLinear;
  EXPECT_NEAR(NormalisedNoiseStd(c), 1.0, 0.1);
  // Quadratic growth: at 4 m the std is four times that at 2 m.
  EXPECT_NEAR(FlatCell().sensor.Sigma(4.0), 0.004, 1e-12);
}

TEST(SimulatorTest, NoiselessScanIsExact) {
  const Simulator sim(FlatCell());
  RenderOptions o = LowRes(8);
  o.noise = false;
  const RenderedScan r = sim.Render(0.0, o);
  for (Eigen::Index i = 0; i < r.scan.points.cols(); ++i)
    if (r.truth.label[i] == 0 && !r.truth.via_mirror[i]) {
      EXPECT_NEAR(r.scan.points(2, i), 2.1, 1e-9);
    }
}

TEST(SimulatorTest, MirrorDropoutRateIsOneMinusReflectanceSquared) {
  CellConfig c = FlatCell();
  c.mirrors[0].reflectance = 0.8;
  c.sensor.min_grazing_rad = 0.0;
  c.sensor.max_range_m = 50.0;
  const Simulator sim(c);
  const double theta = MirrorTilt(sim);
  RenderOptions o = LowRes(2);
  o.noise = false;
  o.dropouts = false;
  const RenderedScan all = sim.Render(theta, o);
  o.dropouts = true;
  const RenderedScan kept = sim.Render(theta, o);
  int n_all = 0, n_kept = 0, direct_lost = 0;
  for (std::size_t i = 0; i < all.truth.label.size(); ++i) {
    n_all += all.truth.via_mirror[i];
    n_kept += kept.truth.via_mirror[i];
    if (all.truth.label[i] >= 0 && !all.truth.via_mirror[i] && kept.truth.label[i] < 0)
      ++direct_lost;
  }
  ASSERT_GT(n_all, 20000);
  EXPECT_NEAR(1.0 - double(n_kept) / n_all, 1.0 - 0.8 * 0.8, 0.02);
  EXPECT_EQ(direct_lost, 0);
}

TEST(SimulatorTest, GrazingAndRangeDropouts) {
  CellConfig c = FlatCell();
  c.mirrors.clear();
  MirrorConfig far = MirrorConfig{};
  far.center_m = Vec3(-50.0, 0.0, 1.1);  // out of view; the cell needs one mirror
  c.mirrors.push_back(far);
  c.sensor.max_range_m = 2.3;
  c.tilt.max_angle_rad = 80.0 * kDegToRad;
  const Simulator sim(c);
  RenderOptions o = LowRes(8);
  o.noise = false;
  const RenderedScan r = sim.Render(0.0, o);
  for (Eigen::Index i = 0; i < r.scan.points.cols(); ++i) {
    if (r.truth.label[i] < 0) continue;
    EXPECT_LE(r.scan.points.col(i).norm(), 2.3 + 1e-9);
  }
  EXPECT_LT(r.scan.CountValid(), static_cast<std::size_t>(r.scan.points.cols()));
  // Tilted far over, the floor is seen at a grazing angle below 30 degrees: no return there.
  c.sensor.max_range_m = 50.0;
  const Simulator sim2(c);
  const RenderedScan g = sim2.Render(75.0 * kDegToRad, o);
  const Mat4 Tg = sim2.true_tilt().TBaseTilted(g.scan.tilt_rad);
  int kept = 0;
  for (Eigen::Index i = 0; i < g.scan.points.cols(); ++i) {
    if (g.truth.label[i] < 0) continue;
    const Vec3 d = Tg.topLeftCorner<3, 3>() * Vec3(g.scan.points.col(i)).normalized();
    EXPECT_GE(std::asin(std::abs(d.z())), 30.0 * kDegToRad - 1e-9);
    ++kept;
  }
  EXPECT_GT(kept, 0);
  EXPECT_LT(kept, g.scan.points.cols() / 2);
}

TEST(SimulatorTest, SameSeedSameScanAndThreadCountDoesNotMatter) {
  const Simulator sim(DefaultCell());
  const double theta = MirrorTilt(sim);
  RenderOptions o = LowRes(4);
  o.num_threads = 1;
  const RenderedScan a = sim.Render(theta, o);
  o.num_threads = 2;
  const RenderedScan b = sim.Render(theta, o);
  o.num_threads = 3;
  const RenderedScan c = sim.Render(theta, o);
  EXPECT_TRUE(BitwiseEqual(a.scan.points, b.scan.points));
  EXPECT_TRUE(BitwiseEqual(a.scan.points, c.scan.points));
  EXPECT_EQ(a.truth.label, b.truth.label);
  EXPECT_EQ(a.truth.via_mirror, c.truth.via_mirror);
  const RenderedScan again = Simulator(DefaultCell()).Render(theta, o);
  EXPECT_TRUE(BitwiseEqual(a.scan.points, again.scan.points));

  o.scan_index = 1;
  EXPECT_FALSE(BitwiseEqual(a.scan.points, sim.Render(theta, o).scan.points));
  CellConfig other = DefaultCell();
  other.sensor.seed = 99;
  o.scan_index = 0;
  EXPECT_FALSE(BitwiseEqual(a.scan.points, Simulator(other).Render(theta, o).scan.points));
}

TEST(SimulatorTest, RobotOccludesTheFloorBelowIt) {
  const Simulator with(DefaultCell());
  const Simulator without(FlatCell());
  const RenderOptions o = LowRes(4);
  auto floor_near_base = [](const Simulator& sim, const RenderedScan& r, int* robot_pts) {
    const Points3 X = PointsToBase(r.scan, r.truth, sim.true_tilt(), Planes(sim.true_mirrors()));
    int n = 0;
    *robot_pts = 0;
    for (Eigen::Index i = 0; i < X.cols(); ++i) {
      if (r.truth.via_mirror[i]) continue;
      if (r.truth.label[i] >= RobotLabel(0, 0) && r.truth.label[i] <= RobotLabel(0, 6))
        ++*robot_pts;
      if (r.truth.label[i] == 0 && X.col(i).head<2>().norm() < 0.06) ++n;
    }
    return n;
  };
  int robot_pts = 0;
  EXPECT_EQ(floor_near_base(with, with.Render(0.0, o), &robot_pts), 0);
  EXPECT_GT(robot_pts, 100);
  EXPECT_GT(floor_near_base(without, without.Render(0.0, o), &robot_pts), 10);
  EXPECT_EQ(robot_pts, 0);
  // The centre ray at zero tilt looks straight down on the robot: never the floor (it may be
  // a grazing-angle dropout on the side of a link).
  const RenderedScan r = with.Render(0.0, o);
  const int centre = (r.scan.height / 2) * r.scan.width + r.scan.width / 2;
  EXPECT_NE(r.truth.label[centre], 0);
}

TEST(SimulatorTest, RobotPointsLieOnTheLinkCapsules) {
  CellConfig c = DefaultCell();
  c.sensor.sigma_2m_m = 0.0;
  const Simulator sim(c);
  const RenderedScan r = sim.Render(0.0, LowRes(2));
  const Points3 X = PointsToBase(r.scan, r.truth, sim.true_tilt(), Planes(sim.true_mirrors()));
  const RobotFrames& f = sim.robot_frames()[0];
  int n = 0;
  for (Eigen::Index i = 0; i < X.cols(); ++i) {
    const int part = r.truth.label[i] - RobotLabel(0, 0);
    if (part < 1 || part > 6) continue;
    const Vec3 a = f.T_base_link[part].topRightCorner<3, 1>();
    const Vec3 b = f.T_base_link[part + 1].topRightCorner<3, 1>();
    const double s = std::clamp((X.col(i) - a).dot(b - a) / (b - a).squaredNorm(), 0.0, 1.0);
    EXPECT_NEAR((X.col(i) - (a + s * (b - a))).norm(), c.robots[0].link_radii_m[part - 1], 1e-6);
    ++n;
  }
  EXPECT_GT(n, 50);
}

TEST(SimulatorTest, SecondSensorSeesTheFloorInItsOwnFrame) {
  CellConfig c = FlatCell();
  SecondSensorConfig s;
  s.sensor.id = "aux";
  s.sensor.sigma_2m_m = 0.0;
  s.T_base_sensor = MakeTransform(Eigen::AngleAxisd(-20.0 * kDegToRad, Vec3::UnitY()).toRotationMatrix(),
                                  Vec3(0.8, 0.0, 0.5));
  c.second_sensor = s;
  const Simulator sim(c);
  const RenderedScan r = sim.RenderSecondSensor(LowRes(8));
  EXPECT_EQ(r.scan.sensor_id, "aux");
  int n = 0;
  for (Eigen::Index i = 0; i < r.scan.points.cols(); ++i) {
    if (r.truth.label[i] != 0) continue;
    EXPECT_NEAR(Apply(s.T_base_sensor, Vec3(r.scan.points.col(i))).z(), 2.1, 1e-9);
    ++n;
  }
  EXPECT_GT(n, 1000);
  EXPECT_THROW(Simulator(FlatCell()).RenderSecondSensor(), InputError);
}

TEST(SimulatorTest, TiltIsQuantisedAndCheckedAgainstLimits) {
  const Simulator sim(DefaultCell());
  const double res = sim.cell().tilt.resolution_rad;
  const RenderedScan r = sim.Render(10.3 * res + 1e-7, LowRes(16));
  EXPECT_NEAR(r.scan.tilt_rad, 10.0 * res, 1e-12);
  EXPECT_THROW(sim.Render(70.0 * kDegToRad, LowRes(16)), InputError);
  RenderOptions bad;
  bad.decimation = 0;
  EXPECT_THROW(sim.Render(0.0, bad), InputError);
}

TEST(SimulatorTest, RejectsInconsistentSceneState) {
  const CellConfig c = DefaultCell();
  SceneState s = SceneState::FromCell(c);
  s.robots[0].joints_rad[2] = 0.0;  // joint 3 limit is 18..140 degrees
  EXPECT_THROW(Simulator(c, s), InputError);
  s = SceneState::FromCell(c);
  s.mirror_displacements.clear();
  EXPECT_THROW(Simulator(c, s), InputError);
}

TEST(SimulatorTest, RenderOptionsValidateNamesTheField) {
  EXPECT_EQ(RenderOptions{}.Validate(), "");
  RenderOptions o = LowRes(16);
  o.decimation = 0;
  EXPECT_EQ(o.Validate().rfind("decimation: ", 0), 0u) << o.Validate();
  const Simulator sim(DefaultCell());
  try {
    sim.Render(0.0, o);
    FAIL() << "no throw";
  } catch (const InputError& e) {
    EXPECT_EQ(e.source(), "<options>");
    EXPECT_EQ(e.field(), "decimation");
    EXPECT_EQ(std::string(e.what()), "<options>: field 'decimation': must be in [1, 256]");
  }
  o = LowRes(16);
  o.num_threads = -1;
  EXPECT_EQ(o.Validate().rfind("num_threads: ", 0), 0u) << o.Validate();
}

TEST(SimulatorTest, CaptureHasOneTruthPerScan) {
  const Simulator sim(DefaultCell());
  const Capture cap = sim.RenderCapture({0.0, 20.0 * kDegToRad}, LowRes(16));
  ASSERT_EQ(cap.scans.size(), 2u);
  ASSERT_EQ(cap.truth.size(), 2u);
  EXPECT_EQ(cap.cell_name, "default");
  EXPECT_NEAR(cap.scans[1].tilt_rad, 20.0 * kDegToRad, sim.cell().tilt.resolution_rad);
}

TEST(SimulatorTest, SecondRobotIsRenderedWithItsOwnLabels) {
  CellConfig c = DefaultCell();
  RobotConfig r2 = c.robots[0];
  r2.id = "robot1";
  r2.base_position_m = Vec3(0.45, 0.3, 0.0);
  r2.base_yaw_rad = 90.0 * kDegToRad;
  c.robots.push_back(r2);
  const Simulator sim(c);
  const RenderedScan r = sim.Render(0.0, LowRes(4));
  int n0 = 0, n1 = 0;
  for (int l : r.truth.label) {
    n0 += (l >= RobotLabel(0, 0) && l <= RobotLabel(0, 6));
    n1 += (l >= RobotLabel(1, 0) && l <= RobotLabel(1, 6));
  }
  EXPECT_GT(n0, 50);
  EXPECT_GT(n1, 50);
}

}  // namespace
}  // namespace mirrorcal::datasets
