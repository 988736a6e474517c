// The report's numbers (calib/report.hpp): the first-order displacement of a point seen through
// the mirror against a Monte Carlo over the covariance, the uncertainty map's figures against
// the same Monte Carlo, and the loader of the optional blocks; and what ScoreCalibration and the
// report's residuals judge (score.hpp): the known glass corrected, the free-space figures.
#include "mirrorcal/calib/report.hpp"

#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>
#include <iomanip>
#include <tuple>

#include "mirrorcal/calib/capture_problem.hpp"
#include "mirrorcal/calib/score.hpp"
#include "mirrorcal/datasets/simulated_calibration.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/tilt.hpp"

namespace mirrorcal::calib {
namespace {

using Cov5 = Eigen::Matrix<double, 5, 5>;

// A covariance over (n, d, r) as the solver reports it: a tangent-space covariance of
// (dn1, dn2, d, r) pushed forward with an orthonormal tangent basis of n (so no part along n).
Cov5 AmbientCovariance(const Vec3& n, double normal_std_rad, double offset_std_m,
                       double radius_std_m, double correlation, std::mt19937_64& rng) {
  Vec3 t1 = n.unitOrthogonal(), t2 = n.cross(t1);
  Eigen::Matrix4d L = Eigen::Matrix4d::Zero();
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j <= i; ++j) L(i, j) = i == j ? 1.0 : correlation * u(rng);
  Eigen::Matrix4d C = L * L.transpose();
  const Eigen::Vector4d s(normal_std_rad, normal_std_rad, offset_std_m, radius_std_m);
  const Eigen::Vector4d dc = C.diagonal().cwiseSqrt();
  C = (s.cwiseQuotient(dc)).asDiagonal() * C * (s.cwiseQuotient(dc)).asDiagonal();
  Eigen::Matrix<double, 5, 4> P = Eigen::Matrix<double, 5, 4>::Zero();
  P.block<3, 1>(0, 0) = t1;
  P.block<3, 1>(0, 1) = t2;
  P(3, 2) = 1.0;
  P(4, 3) = 1.0;
  return P * C * P.transpose();
}

// The rms of |X' - X| over draws of (n, d, r) from N(estimate, cov): X' = H_m' H_S(theta, r') v
// with v = H_S(theta, r)^-1 H_m X the virtual point measured under the estimate. Exact
// (nonlinear) reconstruction; the normal renormalised after each draw.
double MonteCarloRms(const geometry::Plane& plane, double r, const Cov5& cov, double theta,
                     const Vec3& X, int draws, std::mt19937_64& rng) {
  const Eigen::SelfAdjointEigenSolver<Cov5> eig(cov);
  const Cov5 S = eig.eigenvectors() * eig.eigenvalues().cwiseMax(0.0).cwiseSqrt().asDiagonal();
  const Vec3 v = Apply(Mat4(geometry::TiltTransform(theta, r).inverse()), geometry::Reflect(plane, X));
  std::normal_distribution<double> g;
  double sum2 = 0.0;
  for (int k = 0; k < draws; ++k) {
    Eigen::Matrix<double, 5, 1> z;
    for (int i = 0; i < 5; ++i) z(i) = g(rng);
    const Eigen::Matrix<double, 5, 1> dp = S * z;
    const geometry::Plane p2{(plane.n + dp.head<3>()).normalized(), plane.d + dp(3)};
    const Vec3 X2 = geometry::Reflect(p2, Apply(geometry::TiltTransform(theta, r + dp(4)), v));
    sum2 += (X2 - X).squaredNorm();
  }
  return std::sqrt(sum2 / draws);
}

TEST(ReportUncertainty, FirstOrderDisplacementMatchesMonteCarlo) {
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int trial = 0; trial < 20; ++trial) {
    // Mirrors like the cell's: vertical-ish, 1-1.5 m from the sensor; points on the floor.
    const Vec3 n = Vec3(1.0, 0.3 * u(rng), 0.3 * u(rng)).normalized();
    const geometry::Plane plane{n, 1.0 + 0.5 * std::abs(u(rng))};
    const double r = 0.06 + 0.02 * u(rng), theta = 0.6 + 0.3 * u(rng);
    const Cov5 cov = AmbientCovariance(n, (0.005 + 0.05 * std::abs(u(rng))) * kDegToRad,
                                       (0.05 + 0.5 * std::abs(u(rng))) * 1e-3,
                                       (0.1 + 0.5 * std::abs(u(rng))) * 1e-3, 0.8, rng);
    const Vec3 X(0.6 * u(rng), 0.6 * u(rng), 2.1);
    const double first_order =
        std::sqrt(ReconstructedPointCovariance(plane, r, cov, theta, X).trace());
    const double mc = MonteCarloRms(plane, r, cov, theta, X, 20000, rng);
    EXPECT_NEAR(first_order, mc, 0.10 * mc) << "trial " << trial;
    EXPECT_GT(first_order, 0.0);
  }
}

TEST(ReportUncertainty, ZeroCovarianceAndPureOffset) {
  const geometry::Plane plane{Vec3::UnitX(), 1.2};
  EXPECT_NEAR(ReconstructedPointCovariance(plane, 0.06, Cov5::Zero(), 0.7, Vec3(0, 0, 2.1)).norm(),
              0.0, 1e-15);
  // Only d uncertain: dX = -2 n dd, so the point moves 2 sigma_d along n, wherever it is.
  Cov5 c = Cov5::Zero();
  c(3, 3) = 1e-6;  // sigma_d = 1 mm
  const Eigen::Matrix3d C = ReconstructedPointCovariance(plane, 0.06, c, 0.7, Vec3(0.3, -0.2, 2.1));
  EXPECT_NEAR(std::sqrt(C.trace()), 2e-3, 1e-12);
  EXPECT_NEAR(std::sqrt(C(0, 0)), 2e-3, 1e-12);
}

TEST(ReportUncertainty, MapFiguresMatchMonteCarlo) {
  const datasets::CellConfig cell = datasets::DefaultCell();
  const geometry::MirrorRectangle rect = datasets::NominalMirror(cell, 0);
  const geometry::Plane plane =
      geometry::MakePlane(rect.normal, -rect.normal.dot(rect.center)).Canonical();
  std::mt19937_64 rng(5);
  const Cov5 cov = AmbientCovariance(plane.n, 0.01 * kDegToRad, 0.15e-3, 0.3e-3, 0.7, rng);
  const std::vector<double> tilts = {40.0 * kDegToRad, 50.0 * kDegToRad};
  ReportOptions o;
  o.grid_step_m = 0.1;
  const FloorUncertainty m = ComputeFloorUncertainty(cell, 0, plane, 0.06, cov, tilts, o);
  ASSERT_GT(m.seen, 20) << "the default cell's working area is seen through its mirror";
  ASSERT_GT(m.max_m, 0.0);
  // Monte Carlo at every seen point, with the tilt the map chose.
  std::vector<double> mc;
  double mc_max = 0.0;
  for (int row = 0; row < m.rows; ++row)
    for (int col = 0; col < m.cols; ++col) {
      const std::size_t k = static_cast<std::size_t>(row) * m.cols + col;
      if (m.tilt_index[k] < 0) {
        EXPECT_TRUE(std::isnan(m.sigma_m[k]));
        continue;
      }
      const double s = MonteCarloRms(plane, 0.06, cov, tilts[m.tilt_index[k]],
                                     FloorPointBase(cell, m, row, col), 3000, rng);
      EXPECT_NEAR(m.sigma_m[k], s, 0.10 * s) << "grid " << row << "," << col;
      mc.push_back(s);
      mc_max = std::max(mc_max, s);
    }
  std::nth_element(mc.begin(), mc.begin() + mc.size() / 2, mc.end());
  EXPECT_NEAR(m.max_m, mc_max, 0.10 * mc_max);
  EXPECT_NEAR(m.median_m, mc[mc.size() / 2], 0.10 * mc[mc.size() / 2]);
  // Scaling the covariance by 4 doubles every figure.
  const FloorUncertainty m4 = ComputeFloorUncertainty(cell, 0, plane, 0.06, 4.0 * cov, tilts, o);
  EXPECT_NEAR(m4.max_m, 2.0 * m.max_m, 1e-9);
  EXPECT_EQ(m4.seen, m.seen);
}

TEST(ReportUncertainty, NoTiltSeesTheFloorOrBadInput) {
  const datasets::CellConfig cell = datasets::DefaultCell();
  const geometry::MirrorRectangle rect = datasets::NominalMirror(cell, 0);
  const geometry::Plane plane =
      geometry::MakePlane(rect.normal, -rect.normal.dot(rect.center)).Canonical();
  Cov5 cov = Cov5::Identity() * 1e-8;
  // Tilted away from the mirror: nothing through it.
  const FloorUncertainty m = ComputeFloorUncertainty(cell, 0, plane, 0.06, cov, {-0.6});
  EXPECT_EQ(m.seen, 0);
  EXPECT_EQ(m.max_m, 0.0);
  EXPECT_THROW(ComputeFloorUncertainty(cell, 1, plane, 0.06, cov, {0.7}), InputError);
  cov(0, 0) = std::nan("");
  EXPECT_THROW(ComputeFloorUncertainty(cell, 0, plane, 0.06, cov, {0.7}), InputError);
  ReportOptions o;
  o.grid_step_m = 0.0;
  EXPECT_NE(o.Validate().find("grid_step_m"), std::string::npos);
  o = ReportOptions{};
  o.gate_m = -1.0;
  EXPECT_NE(o.Validate().find("gate_m"), std::string::npos);
  EXPECT_EQ(ReportOptions{}.Validate(), "");
}

// A minimal calibration file in the format CalibrationToYaml writes.
std::string CalibrationYaml(const std::string& uncertainty_block) {
  const geometry::Plane p{Vec3::UnitX(), 1.2};
  const Mat4 H = geometry::ReflectionMatrix(p);
  std::ostringstream os;
  os << std::setprecision(17)
     << "schema: mirrorcal-calibration\nschema_version: 1\nmethod: constrained\n"
     << "created_utc: 2026-12-17T00:00:00Z\nmirror:\n  frame: base\n  normal: [1, 0, 0]\n"
     << "  offset_m: 1.2\n  H_real_virtual:\n";
  for (int r = 0; r < 4; ++r)
    os << "    - [" << H(r, 0) << ", " << H(r, 1) << ", " << H(r, 2) << ", " << H(r, 3) << "]\n";
  os << "tilt_unit:\n  radius_m: 0.06\n  radius_estimated: true\n  encoder_zero_offset_rad: 0\n"
     << uncertainty_block
     << "quality:\n  residual_rms_mm: 0.8\n  residual_median_mm: 0.5\n  residual_p95_mm: 1.6\n"
     << "  inliers: 5000\n  inlier_ratio: 0.9\n"
     << "solver:\n  termination: converged\n  seconds: 1.5\n";
  return os.str();
}

std::string WriteTemp(const std::string& name, const std::string& text) {
  const std::filesystem::path dir = std::filesystem::path(MIRRORCAL_TEST_TMP_DIR) / "report_test";
  std::filesystem::create_directories(dir);
  const std::string path = (dir / name).string();
  std::ofstream(path) << text;
  return path;
}

TEST(ReportCalibrationFile, ReadsTheOptionalBlocks) {
  const std::string unc =
      "uncertainty:\n  normal_std_deg: 0.01\n  offset_std_mm: 0.2\n  radius_std_mm: 0.3\n"
      "  covariance:\n"
      "    - [0, 0, 0, 0, 0]\n    - [0, 3e-8, 0, 0, 0]\n    - [0, 0, 3e-8, 0, 0]\n"
      "    - [0, 0, 0, 4e-8, 1e-9]\n    - [0, 0, 0, 1e-9, 9e-8]\n";
  const ReportCalibration c = LoadReportCalibration(WriteTemp("good.yaml", CalibrationYaml(unc)));
  EXPECT_TRUE(c.has_covariance);
  EXPECT_TRUE(c.has_quality);
  EXPECT_TRUE(c.radius_estimated);
  EXPECT_EQ(c.termination, "converged");
  EXPECT_NEAR(c.covariance(3, 4), 1e-9, 1e-20);
  EXPECT_NEAR(c.offset_std_m, 0.2e-3, 1e-12);
  EXPECT_NEAR(c.residual_rms_m, 0.8e-3, 1e-12);
  EXPECT_EQ(c.inliers, 5000);

  const ReportCalibration bare = LoadReportCalibration(WriteTemp("bare.yaml", CalibrationYaml("")));
  EXPECT_FALSE(bare.has_covariance);
  EXPECT_NEAR(bare.estimate.plane.d, 1.2, 1e-12);
}

TEST(ReportCalibrationFile, MalformedCovarianceIsNamed) {
  const std::string head =
      "uncertainty:\n  normal_std_deg: 0.01\n  offset_std_mm: 0.2\n  radius_std_mm: 0.3\n"
      "  covariance:\n";
  const std::string rows4 = "    - [1, 0, 0, 0]\n    - [0, 1, 0, 0]\n    - [0, 0, 1, 0]\n    - [0, 0, 0, 1]\n";
  const std::string asym =
      "    - [1, 0.5, 0, 0, 0]\n    - [0, 1, 0, 0, 0]\n    - [0, 0, 1, 0, 0]\n"
      "    - [0, 0, 0, 1, 0]\n    - [0, 0, 0, 0, 1]\n";
  const std::string negative =
      "    - [-1, 0, 0, 0, 0]\n    - [0, 1, 0, 0, 0]\n    - [0, 0, 1, 0, 0]\n"
      "    - [0, 0, 0, 1, 0]\n    - [0, 0, 0, 0, 1]\n";
  for (const auto& [name, body, what] :
       {std::tuple{"rows4.yaml", rows4, "5x5"}, {"asym.yaml", asym, "symmetric"},
        {"negative.yaml", negative, "semi-definite"}}) {
    const std::string path = WriteTemp(name, CalibrationYaml(head + body));
    try {
      LoadReportCalibration(path);
      ADD_FAILURE() << name << " was accepted";
    } catch (const InputError& e) {
      const std::string msg = e.what();
      EXPECT_NE(msg.find(path), std::string::npos) << msg;
      EXPECT_NE(msg.find("uncertainty.covariance"), std::string::npos) << msg;
      EXPECT_NE(msg.find(what), std::string::npos) << msg;
    }
  }
  EXPECT_THROW(LoadReportCalibration(WriteTemp("missing_dir/none.yaml", "")), InputError);
}

// A second-surface mirror (4 mm glass, noise-free), scored and reported at the true plane and
// radius: with the cell's glass equal to the truth, the returns through the glass are corrected
// before they are paired (internal::ProblemUnderCalibration), so the residuals are those of the
// direct surface's discretisation (median ~0 on the flat floor, mean 3 um); with the glass
// unknown to the cell they carry the glass's millimetres (2 t n_g cos_i / cos_t, median 4.2 mm
// scored, 5.2 mm reported). The structure support barely moves (0.638 / 0.631: its 1 cm radius
// holds the glass's shift), so it is not what this checks.
TEST(ScoreAndReportGlass, KnownGlassIsCorrectedBeforePairing) {
  datasets::CellConfig cell = datasets::DefaultCell();
  cell.sensor.sigma_2m_m = 0.0;
  cell.simulation.mirror_glass = {0.004, 1.5, 1.5, std::nullopt};
  cell.mirrors[0].glass = geometry::MirrorGlass{0.004, 1.5, 1.5, 0.0};  // measured
  datasets::RenderOptions render;
  render.decimation = 4;
  const datasets::SimulatedCalibration sim =
      datasets::SimulateCalibration(cell, datasets::MirrorDisplacement{}, {}, 3, render);
  const CalibrationProblem known = MakeCalibrationProblem(sim.cell, {sim.capture});
  ASSERT_TRUE(known.mirror_glass.enabled());
  CalibrationProblem unknown = known;
  unknown.mirror_glass = geometry::MirrorGlass{};

  ScoreOptions so;
  so.estimate_step = false;
  const CalibrationScore with = ScoreCalibration(known, sim.true_plane, sim.true_radius_m, {}, so);
  const CalibrationScore without =
      ScoreCalibration(unknown, sim.true_plane, sim.true_radius_m, {}, so);
  ASSERT_TRUE(with.ok) << with.message;
  ASSERT_TRUE(without.ok) << without.message;
  EXPECT_LT(with.residual_median_m, 1e-4) << with.residual_median_m;
  EXPECT_GT(without.residual_median_m, 2e-3) << without.residual_median_m;

  const ResidualReport rw = CalibrationResiduals(known, sim.true_plane, sim.true_radius_m);
  const ResidualReport ru = CalibrationResiduals(unknown, sim.true_plane, sim.true_radius_m);
  ASSERT_TRUE(rw.ok) << rw.message;
  ASSERT_TRUE(ru.ok) << ru.message;
  EXPECT_LT(rw.median_abs_m, 1e-4) << rw.median_abs_m;
  EXPECT_GT(ru.median_abs_m, 2e-3) << ru.median_abs_m;
  EXPECT_LT(std::abs(rw.mean_m), 2e-5) << rw.mean_m;
}

// The free-space figures of ScoreCalibration on a +15 deg tip with -5 deg of yaw (the basin's
// corner whose right plane the free-space gate once rejected at 35.1 %), decimation 2: at the
// true plane the virtual points on the links' and boxes' sides next to the direct scan's holes
// (faces it sees at grazing incidence and drops) are not judged, so the right plane reads 1.1 %
// (25.7 % without the hole test); planes tipped or turned by 2-5 deg, or shifted 5 cm away
// from the sensor, put the floor and the robot in space the direct scan saw empty (53-96 %,
// unchanged by the hole test within 3 points). Shifted 5 cm toward it the plane pushes most
// points behind the surfaces (18 %, 21 % without the hole test): below the gate's 35 %, left
// to the structure-support and inlier gates, as before.
TEST(ScoreFreeSpace, RightPlaneIsConsistentWrongPlanesAreNot) {
  datasets::CellConfig cell = datasets::DefaultCell();
  datasets::MirrorDisplacement d;
  d.rot_horizontal_rad = 15.0 * kDegToRad;
  d.rot_vertical_rad = -5.0 * kDegToRad;
  datasets::RenderOptions render;
  render.decimation = 2;
  const datasets::SimulatedCalibration sim = datasets::SimulateCalibration(cell, d, {}, 1, render);
  const CalibrationProblem problem = MakeCalibrationProblem(sim.cell, {sim.capture});
  ScoreOptions so;
  so.estimate_step = false;
  auto score = [&](const geometry::Plane& p) {
    return ScoreCalibration(problem, p, sim.true_radius_m, {}, so);
  };
  const double limit = GateOptions{}.max_free_space_contradiction;
  const CalibrationScore right = score(sim.true_plane);
  ASSERT_TRUE(right.ok) << right.message;
  EXPECT_GT(right.free_space_judged, 1000);
  EXPECT_GT(right.free_space_at_hole, 300);
  EXPECT_LT(right.free_space_contradiction, 0.05) << right.free_space_at_hole << " at a hole";
  const geometry::MirrorRectangle m = RectangleOnPlane(problem.nominal_mirror, sim.true_plane);
  auto turned = [&](const Vec3& axis, double deg, double shift) {
    const Vec3 n = Eigen::AngleAxisd(deg * kDegToRad, axis) * sim.true_plane.n;
    return geometry::Plane{n, -n.dot(m.center) + shift}.Canonical();
  };
  for (const auto& [name, p] :
       {std::pair{"tip +2", turned(m.u, 2.0, 0.0)}, {"tip -2", turned(m.u, -2.0, 0.0)},
        {"tip +5", turned(m.u, 5.0, 0.0)}, {"tip -5", turned(m.u, -5.0, 0.0)},
        {"yaw +5", turned(Vec3::UnitZ(), 5.0, 0.0)}, {"yaw -5", turned(Vec3::UnitZ(), -5.0, 0.0)},
        {"shift away 5 cm", turned(m.u, 0.0, 0.05)}}) {
    const CalibrationScore s = score(p);
    EXPECT_GT(s.free_space_contradiction, limit) << name << ": " << s.free_space_judged << " judged";
  }
  const CalibrationScore toward = score(turned(m.u, 0.0, -0.05));
  EXPECT_GT(toward.free_space_contradiction, 5.0 * right.free_space_contradiction);
}

}  // namespace
}  // namespace mirrorcal::calib
