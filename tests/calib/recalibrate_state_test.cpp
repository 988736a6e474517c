// The pieces of the nightly job that need no simulation: comparing calibrations, the state
// directory (ordering by sequence, not by the clock; lock; missing calibration), options.
#include <gtest/gtest.h>

#include <cmath>

#include <filesystem>
#include <fstream>
#include <random>

#include "mirrorcal/calib/recalibrate.hpp"
#include "mirrorcal/datasets/cell.hpp"
#include "mirrorcal/geometry/error.hpp"

namespace mirrorcal::calib {
namespace {

namespace fs = std::filesystem;

fs::path FreshDir(const std::string& name) {
  const fs::path d = fs::path(MIRRORCAL_TEST_TMP_DIR) / "recalibrate_state_test" / name;
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

TEST(CompareCalibrations, IdenticalPlanesDoNotDiffer) {
  const geometry::Plane p = geometry::MakePlane(Vec3(1, 0.1, -0.2), 1.2);
  const Points3 area = WorkingAreaPoints(datasets::DefaultCell());
  const CalibrationChange c = CompareCalibrations(p, 0.06, p, 0.06, area);
  EXPECT_NEAR(c.normal_angle_rad, 0.0, 1e-7);
  EXPECT_NEAR(c.working_area_max_m, 0.0, 1e-12);
  // The same plane with (n, d) flipped is the same mirror.
  const CalibrationChange f = CompareCalibrations(p, 0.06, geometry::Plane{-p.n, -p.d}, 0.06, area);
  EXPECT_NEAR(f.working_area_max_m, 0.0, 1e-12);
}

// H_b H_a for parallel planes offset by delta is a translation by 2 delta along the normal:
// every point of the working area moves by exactly 2 delta.
TEST(CompareCalibrations, ParallelShiftMovesEveryPointByTwiceTheShift) {
  std::mt19937_64 rng(3);
  std::normal_distribution<double> g(0.0, 1.0);
  const Points3 area = WorkingAreaPoints(datasets::DefaultCell());
  for (int trial = 0; trial < 20; ++trial) {
    const Vec3 n = Vec3(g(rng), g(rng), g(rng)).normalized();
    const double d = 1.0 + 0.1 * g(rng), delta = 0.01 * g(rng);
    const CalibrationChange c =
        CompareCalibrations(geometry::Plane{n, d}, 0.06, geometry::Plane{n, d + delta}, 0.061, area);
    EXPECT_NEAR(c.working_area_max_m, 2.0 * std::abs(delta), 1e-9);
    EXPECT_NEAR(c.working_area_rms_m, 2.0 * std::abs(delta), 1e-9);
    EXPECT_NEAR(c.offset_m, std::abs(delta), 1e-12);
    EXPECT_NEAR(c.radius_m, 0.001, 1e-12);
  }
}

// A turn by theta about an axis in the mirror plane moves a point at distance L from the axis
// by 2 L sin(theta) at most: bounded by the farthest working-area point.
TEST(CompareCalibrations, TurnIsBoundedByTwiceTheLeverArm) {
  const datasets::CellConfig cell = datasets::DefaultCell();
  const Points3 area = WorkingAreaPoints(cell);
  const geometry::MirrorRectangle m = datasets::NominalMirror(cell, 0);
  const double theta = 0.5 * kDegToRad;
  const Vec3 n2 = Eigen::AngleAxisd(theta, m.v()) * m.normal;
  const geometry::Plane a = m.plane();
  const geometry::Plane b{n2, -n2.dot(m.center)};
  double lmax = 0.0;
  for (Eigen::Index i = 0; i < area.cols(); ++i) {
    const Vec3 q = area.col(i) - m.center;
    lmax = std::max(lmax, (q - q.dot(m.v()) * m.v()).norm());
  }
  const CalibrationChange c = CompareCalibrations(a, 0.06, b, 0.06, area);
  EXPECT_NEAR(c.normal_angle_rad, theta, 1e-9);
  EXPECT_LE(c.working_area_max_m, 2.0 * lmax * std::sin(theta) + 1e-9);
  EXPECT_GT(c.working_area_max_m, 0.5 * 2.0 * lmax * std::sin(theta));
}

TEST(StateDirectory, JournalIsOrderedBySequenceNotByTheClock) {
  const fs::path d = FreshDir("clock");
  StateDirectory s(d.string());
  s.ProbeWritable();
  s.Record("unchanged", "2030-01-01T00:00:00Z", "a: 1\n");
  s.Record("unchanged", "2020-01-01T00:00:00Z", "a: 2\n");  // the clock went backwards
  s.Record("rejected", "2025-06-01T00:00:00Z", "a: 3\n");
  const auto j = s.Journal();
  ASSERT_EQ(j.size(), 3u);
  EXPECT_EQ(j[0].text, "a: 1\n");
  EXPECT_EQ(j[1].text, "a: 2\n");
  EXPECT_EQ(j[2].text, "a: 3\n");
  EXPECT_EQ(j[2].outcome, "rejected");
  EXPECT_FALSE(fs::exists(d / ".write-probe"));
}

TEST(StateDirectory, InstallKeepsEveryVersionAndMarksTheCurrentOne) {
  const fs::path d = FreshDir("install");
  StateDirectory s(d.string());
  s.ProbeWritable();
  s.Install("one\n", "initial", "2026-01-01T00:00:00Z");
  s.Install("two\n", "recalibrated", "2025-01-01T00:00:00Z");
  const auto h = s.History();
  ASSERT_EQ(h.size(), 2u);
  EXPECT_EQ(h[0].seq, 1);
  EXPECT_FALSE(h[0].current);
  EXPECT_TRUE(h[1].current);
  EXPECT_EQ(s.CurrentBytes(), "two\n");
  EXPECT_EQ(s.Find("previous").seq, 1);
  EXPECT_EQ(s.Find("current").seq, 2);
  EXPECT_THROW(s.Find("3"), InputError);
  EXPECT_THROW(s.Find("1x"), InputError);
}

TEST(StateLock, SecondLockFailsAndReleasesWithTheFirst) {
  const fs::path d = FreshDir("lock");
  {
    StateLock a(d.string());
    ASSERT_TRUE(a.locked());
    StateLock b(d.string());  // another open file description: flock excludes it
    EXPECT_FALSE(b.locked());
  }
  StateLock c(d.string());
  EXPECT_TRUE(c.locked());
}

TEST(Recalibrate, MissingCalibrationWithoutInitIsBadInput) {
  const fs::path d = FreshDir("empty");
  SimulatedCaptureBackend backend(datasets::DefaultCell(), {});
  const RecalibrateResult r = RunRecalibration(datasets::DefaultCell(), "<default>", d.string(), backend);
  EXPECT_EQ(r.outcome, Outcome::kBadInput);
  EXPECT_NE(r.reason.find("--init"), std::string::npos) << r.reason;
  EXPECT_FALSE(fs::exists(d / "current.yaml"));
}

TEST(Recalibrate, MissingStateDirIsBadInput) {
  SimulatedCaptureBackend backend(datasets::DefaultCell(), {});
  const RecalibrateResult r = RunRecalibration(
      datasets::DefaultCell(), "<default>", (fs::path(MIRRORCAL_TEST_TMP_DIR) / "no-such-dir").string(), backend);
  EXPECT_EQ(r.outcome, Outcome::kBadInput);
}

TEST(Recalibrate, OptionsNameTheFieldOutOfRange) {
  RecalibrateOptions o;
  EXPECT_EQ(o.Validate(), "");
  o.max_change_deg = -1.0;
  EXPECT_EQ(o.Validate().rfind("max_change_deg:", 0), 0u);
  o = {};
  o.calibration.threads = 0;
  EXPECT_EQ(o.Validate().rfind("calibration.", 0), 0u);
  SimulatedBackendOptions s;
  s.decimation = 0;
  EXPECT_EQ(s.Validate().rfind("decimation:", 0), 0u);
  EXPECT_THROW(ParseSimulatedFault("bogus"), InputError);
  EXPECT_EQ(ParseSimulatedFault("robot-moved-silent"), SimulatedFault::kRobotMovedSilent);
}

TEST(Recalibrate, PoseOptionsNameTheFieldOutOfRange) {
  RecalibrateOptions o;
  for (double bad : {-0.1, std::nan(""), 1e9}) {
    o.min_mirror_robot_ratio = bad;
    EXPECT_EQ(o.Validate().rfind("min_mirror_robot_ratio:", 0), 0u) << bad;
  }
  o = {};
  o.min_mirror_robot_ratio = 0.0;  // disables the search and the check: valid
  EXPECT_EQ(o.Validate(), "");
  o.pose_search_decimation = 0;
  EXPECT_EQ(o.Validate().rfind("pose_search_decimation:", 0), 0u);
  o = {};
  o.pose_search.max_evaluations = 1;
  EXPECT_EQ(o.Validate().rfind("pose_search.max_evaluations", 0), 0u) << o.Validate();
  SimulatedBackendOptions s;
  s.blocked_margin_m = -1.0;
  EXPECT_EQ(s.Validate().rfind("blocked_margin_m:", 0), 0u);
  EXPECT_EQ(ParseSimulatedFault("mirror-view-blocked"), SimulatedFault::kMirrorViewBlocked);
  EXPECT_STREQ(ToString(SimulatedFault::kMirrorViewBlocked), "mirror-view-blocked");
}

TEST(Recalibrate, ExitCodesAreDistinct) {
  EXPECT_EQ(ExitCode(Outcome::kUnchanged), 0);
  EXPECT_EQ(ExitCode(Outcome::kInstalled), 10);
  EXPECT_EQ(ExitCode(Outcome::kCalibrationFailed), 1);
  EXPECT_EQ(ExitCode(Outcome::kBadInput), 2);
  EXPECT_EQ(ExitCode(Outcome::kCaptureFailed), 4);
  EXPECT_EQ(ExitCode(Outcome::kLocked), 5);
  EXPECT_EQ(ExitCode(Outcome::kWriteFailed), 6);
  for (int g = 1; g <= 6; ++g) EXPECT_EQ(ExitCode(Outcome::kRejected, g), 20 + g);
}

}  // namespace
}  // namespace mirrorcal::calib
