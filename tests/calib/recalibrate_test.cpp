// The nightly job end to end on the simulated default cell (decimation 4): each night asserts
// its outcome against the simulator's truth and, where nothing may change, that current.yaml
// and history/ are byte-identical afterwards (hashed). Every test starts from a copy of one
// state directory initialised once per suite (SetUpTestSuite). HEAVY: ~3-5 s per night.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>

#include "mirrorcal/calib/recalibrate.hpp"
#include "mirrorcal/datasets/capture_io.hpp"
#include "mirrorcal/datasets/cell.hpp"
#include "mirrorcal/datasets/file_io.hpp"
#include "mirrorcal/datasets/simulated_calibration.hpp"
#include "mirrorcal/geometry/error.hpp"

namespace mirrorcal::calib {
namespace {

namespace fs = std::filesystem;

std::string Read(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream os;
  os << in.rdbuf();
  return os.str();
}

// Hash of what must not change on a night that installs nothing: current.yaml and every file
// of history/ (names and bytes).
std::string StateHash(const fs::path& dir) {
  std::string all = "current:" + Read(dir / "current.yaml");
  std::vector<fs::path> files;
  if (fs::is_directory(dir / "history"))
    for (const auto& e : fs::directory_iterator(dir / "history")) files.push_back(e.path());
  std::sort(files.begin(), files.end());
  for (const auto& f : files) all += "|" + f.filename().string() + ":" + Read(f);
  return HashBytes(all);
}

int JournalCount(const fs::path& dir) {
  int n = 0;
  if (fs::is_directory(dir / "journal"))
    for (const auto& e : fs::directory_iterator(dir / "journal")) n += e.is_regular_file();
  return n;
}

class Nightly : public ::testing::Test {
 protected:
  // One directory per process: CTest runs the tests of this binary as parallel processes.
  static fs::path Root() {
    return fs::path(MIRRORCAL_TEST_TMP_DIR) / ("recalibrate_test_" + std::to_string(::getpid()));
  }
  static void TearDownTestSuite() { fs::remove_all(Root()); }
  static fs::path Base() { return Root() / "base"; }

  static void SetUpTestSuite() {
    fs::remove_all(Root());
    fs::create_directories(Base());
    SimulatedCaptureBackend backend(datasets::DefaultCell(), Simulated());
    RecalibrateOptions o;
    o.init = true;
    const RecalibrateResult r = RunRecalibration(datasets::DefaultCell(), "<default>", Base().string(), backend, o);
    ASSERT_EQ(r.outcome, Outcome::kInstalled) << r.reason;
    init_error_ = r.current_vs_truth;
  }

  static SimulatedBackendOptions Simulated(double deg = 0.0, double mm = 0.0,
                                           SimulatedFault fault = SimulatedFault::kNone) {
    SimulatedBackendOptions s;
    s.drift_deg = deg;
    s.drift_mm = mm;
    s.fault = fault;
    s.decimation = 4;
    s.seed = 1;
    return s;
  }

  void SetUp() override {
    dir_ = Root() / ::testing::UnitTest::GetInstance()->current_test_info()->name();
    fs::remove_all(dir_);
    fs::copy(Base(), dir_, fs::copy_options::recursive);
    before_ = StateHash(dir_);
    journal_before_ = JournalCount(dir_);
  }

  RecalibrateResult Night(const SimulatedBackendOptions& sim, RecalibrateOptions o = {},
                          const FileWriter& writer = {}) {
    SimulatedCaptureBackend backend(datasets::DefaultCell(), sim);
    return RunRecalibration(datasets::DefaultCell(), "<default>", dir_.string(), backend, o, writer);
  }

  void ExpectStateUnchanged() {
    EXPECT_EQ(StateHash(dir_), before_) << "current.yaml or history/ changed";
  }

  fs::path dir_;
  std::string before_;
  int journal_before_ = 0;
  static inline CalibrationChange init_error_;
};

// From the nominal model at decimation 4 (measured: 0.054 deg, 3.9 mm at the working area;
// recalibrations from the prior start land closer, below).
TEST_F(Nightly, InitialCalibrationIsCloseToTruth) {
  std::cout << "initial calibration vs truth: " << init_error_.normal_angle_rad * kRadToDeg
            << " deg, " << init_error_.working_area_max_m * 1e3 << " mm at the working area\n";
  EXPECT_LT(init_error_.normal_angle_rad * kRadToDeg, 0.08);
  EXPECT_LT(init_error_.working_area_max_m, 0.006);
  StateDirectory state(Base().string());
  ASSERT_EQ(state.History().size(), 1u);
  EXPECT_TRUE(state.History()[0].current);
  EXPECT_EQ(state.History()[0].reason, "initial");
}

TEST_F(Nightly, UnchangedNightRecordsTheCheckOnly) {
  const RecalibrateResult r = Night(Simulated());
  EXPECT_EQ(r.outcome, Outcome::kUnchanged) << r.reason;
  EXPECT_EQ(ExitCode(r.outcome), 0);
  EXPECT_TRUE(r.drift_checked);
  EXPECT_FALSE(r.calibrated);
  ExpectStateUnchanged();
  EXPECT_EQ(JournalCount(dir_), journal_before_ + 1);
}

TEST_F(Nightly, SmallDriftIsInstalledAndCloseToTruth) {
  const std::string old_current = Read(dir_ / "current.yaml");
  const RecalibrateResult r = Night(Simulated(0.3, 2.0));
  ASSERT_EQ(r.outcome, Outcome::kInstalled) << r.reason;
  EXPECT_EQ(ExitCode(r.outcome), 10);
  ASSERT_TRUE(r.truth_known);
  std::cout << "0.3 deg / 2 mm drift installed: " << r.current_vs_truth.normal_angle_rad * kRadToDeg
            << " deg, " << r.current_vs_truth.working_area_max_m * 1e3 << " mm from truth; robot via the mirror "
            << r.pose.stored_points.reflect << " / " << r.pose.stored_points.direct << " direct (ratio "
            << r.pose.stored_ratio << ")\n";
  EXPECT_EQ(r.pose.source, "stored");
  EXPECT_FALSE(r.pose.searched);
  EXPECT_GE(r.pose.stored_ratio, RecalibrateOptions{}.min_mirror_robot_ratio);
  // Before the night the current calibration was ~0.3 deg / ~25 mm off the drifted truth.
  EXPECT_LT(r.current_vs_truth.normal_angle_rad * kRadToDeg, 0.05);
  EXPECT_LT(r.current_vs_truth.working_area_max_m, 0.005);
  StateDirectory state(dir_.string());
  const auto h = state.History();
  ASSERT_EQ(h.size(), 2u);
  EXPECT_EQ(Read(h[0].path), old_current);  // the previous calibration is kept
  EXPECT_TRUE(h[1].current);
  EXPECT_EQ(h[1].reason, "recalibrated");
  EXPECT_NO_THROW(LoadCalibrationFile(state.current_path()));
  EXPECT_NE(r.current_hash_before, r.current_hash_after);
}

TEST_F(Nightly, LargeChangeIsRejectedWithoutTheFlag) {
  const RecalibrateResult r = Night(Simulated(5.0, 0.0));
  EXPECT_EQ(r.outcome, Outcome::kRejected) << r.reason;
  EXPECT_EQ(r.gate, 5);
  EXPECT_EQ(ExitCode(r.outcome, r.gate), 25);
  // It was found, and right: the estimate it refused is the truth.
  EXPECT_GT(r.change.normal_angle_rad * kRadToDeg, 4.5);
  ExpectStateUnchanged();
}

TEST_F(Nightly, LargeChangeIsInstalledWithTheFlag) {
  RecalibrateOptions o;
  o.accept_large_change = true;
  const RecalibrateResult r = Night(Simulated(5.0, 0.0), o);
  ASSERT_EQ(r.outcome, Outcome::kInstalled) << r.reason;
  std::cout << "5 deg drift accepted: " << r.current_vs_truth.normal_angle_rad * kRadToDeg
            << " deg, " << r.current_vs_truth.working_area_max_m * 1e3 << " mm from truth\n";
  EXPECT_LT(r.current_vs_truth.normal_angle_rad * kRadToDeg, 0.05);
  EXPECT_LT(r.current_vs_truth.working_area_max_m, 0.005);
}

TEST_F(Nightly, RobotMovedWithReadbacksIsRefusedByGate1) {
  const RecalibrateResult r = Night(Simulated(0.3, 0.0, SimulatedFault::kRobotMoved));
  EXPECT_EQ(r.outcome, Outcome::kRejected) << r.reason;
  EXPECT_EQ(r.gate, 1);
  ExpectStateUnchanged();
}

// The known blind spot: with the robot moved after the direct scan and readbacks that do not
// say so, the calibration itself is confident (its residual, inlier and structure figures are
// those of a right answer) and wrong; only the verification capture shows it.
TEST_F(Nightly, RobotMovedSilentlyIsRefusedByVerification) {
  const RecalibrateResult r = Night(Simulated(0.3, 0.0, SimulatedFault::kRobotMovedSilent));
  EXPECT_EQ(r.outcome, Outcome::kRejected) << r.reason;
  EXPECT_EQ(r.gate, 6);
  ASSERT_TRUE(r.calibrated);
  EXPECT_TRUE(r.calibration.success);  // Calibrate's own gates passed it
  ExpectStateUnchanged();
}

// Issue 12, step 3: the stored pose no longer sees the robot through the mirror (something
// stands in the mirror's view of it) on a night the mirror drifted. The job measures the view
// at the stored pose, searches a new pose on the cell model with the current calibration as the
// mirror, calibrates there and installs; the new joints are the stored pose from then on (the
// next night checks there and finds nothing to do).
TEST_F(Nightly, BlockedMirrorViewSearchesANewPoseAndInstalls) {
  const SimulatedBackendOptions sim = Simulated(0.3, 2.0, SimulatedFault::kMirrorViewBlocked);
  const RecalibrateResult r = Night(sim);
  ASSERT_EQ(r.outcome, Outcome::kInstalled) << r.reason;
  ASSERT_TRUE(r.pose.measured);
  std::cout << "stored pose through the mirror: " << r.pose.stored_points.reflect << " / "
            << r.pose.stored_points.direct << " (ratio " << r.pose.stored_ratio << "); searched pose: "
            << r.pose.used_points.reflect << " / " << r.pose.used_points.direct << " (ratio "
            << r.pose.used_ratio << "), search " << r.pose.search_seconds << " s\n";
  EXPECT_LT(r.pose.stored_ratio, RecalibrateOptions{}.min_mirror_robot_ratio);
  EXPECT_TRUE(r.pose.searched);
  EXPECT_EQ(r.pose.source, "searched");
  ASSERT_TRUE(r.pose.checked);
  EXPECT_GE(r.pose.used_ratio, RecalibrateOptions{}.min_mirror_robot_ratio);
  ASSERT_EQ(r.pose.used.size(), 1u);
  const std::vector<double>& q_new = r.pose.used[0].joints_rad;
  const auto& q_cell = datasets::DefaultCell().robots[0].joints_rad;
  double moved = 0.0;
  for (int k = 0; k < 6; ++k) moved = std::max(moved, std::abs(q_new[k] - q_cell[k]));
  EXPECT_GT(moved * kRadToDeg, 5.0) << "the search returned the stored pose";
  // Against the simulator's truth (before the night ~0.3 deg / ~25 mm off).
  ASSERT_TRUE(r.truth_known);
  std::cout << "installed from the searched pose: " << r.current_vs_truth.normal_angle_rad * kRadToDeg
            << " deg, " << r.current_vs_truth.working_area_max_m * 1e3 << " mm from truth\n";
  EXPECT_LT(r.current_vs_truth.normal_angle_rad * kRadToDeg, 0.05);
  EXPECT_LT(r.current_vs_truth.working_area_max_m, 0.005);
  // The new joints are recorded: in the installed calibration (the stored pose) and the journal.
  StateDirectory state(dir_.string());
  const LoadedCalibration now = state.LoadCurrent();
  ASSERT_EQ(now.robot_joints.size(), 1u);
  ASSERT_EQ(now.robot_joints[0].joints_rad.size(), 6u);
  for (int k = 0; k < 6; ++k) EXPECT_NEAR(now.robot_joints[0].joints_rad[k], q_new[k], 1e-9);
  const std::string journal = Read(r.journal_path);
  EXPECT_NE(journal.find("source: searched"), std::string::npos) << journal;
  EXPECT_NE(journal.find("stored_pose_mirror_view"), std::string::npos) << journal;
  // The next night (same world, the obstacle still there) checks at the stored, new pose.
  const RecalibrateResult next = Night(sim);
  EXPECT_EQ(next.outcome, Outcome::kUnchanged) << next.reason;
  EXPECT_EQ(next.pose.source, "stored");
  ASSERT_EQ(next.pose.stored.size(), 1u);
  for (int k = 0; k < 6; ++k) EXPECT_NEAR(next.pose.stored[0].joints_rad[k], q_new[k], 1e-9);
}

// The search off: the same night calibrates at the stored pose, whose capture shows the robot
// through the mirror too little: a capture failure, nothing installed. (With the check off as
// well, min_mirror_robot_ratio 0, this night installed a calibration 0.45 deg / 34 mm off the
// truth through every gate: the blind spot the check closes.)
TEST_F(Nightly, BlockedMirrorViewWithoutTheSearchIsACaptureFailure) {
  RecalibrateOptions o;
  o.search_pose = false;
  const RecalibrateResult r = Night(Simulated(0.3, 2.0, SimulatedFault::kMirrorViewBlocked), o);
  EXPECT_EQ(r.outcome, Outcome::kCaptureFailed) << r.reason;
  EXPECT_EQ(ExitCode(r.outcome), 4);
  EXPECT_FALSE(r.pose.searched);
  EXPECT_NE(r.reason.find("through the mirror too little"), std::string::npos) << r.reason;
  ExpectStateUnchanged();
}

TEST_F(Nightly, MirrorCoveredIsACaptureFailure) {
  const RecalibrateResult r = Night(Simulated(0.0, 0.0, SimulatedFault::kMirrorCovered));
  EXPECT_EQ(r.outcome, Outcome::kCaptureFailed) << r.reason;
  EXPECT_EQ(ExitCode(r.outcome), 4);
  EXPECT_NE(r.reason.find("mirror"), std::string::npos) << r.reason;
  ExpectStateUnchanged();
}

TEST_F(Nightly, EmptyScanIsACaptureFailure) {
  const RecalibrateResult r = Night(Simulated(0.0, 0.0, SimulatedFault::kEmptyScan));
  EXPECT_EQ(r.outcome, Outcome::kCaptureFailed) << r.reason;
  ExpectStateUnchanged();
}

TEST_F(Nightly, NanScanIsACaptureFailure) {
  const RecalibrateResult r = Night(Simulated(0.0, 0.0, SimulatedFault::kNanScan));
  EXPECT_EQ(r.outcome, Outcome::kCaptureFailed) << r.reason;
  ExpectStateUnchanged();
}

TEST_F(Nightly, MillimetresAreACaptureFailure) {
  const RecalibrateResult r = Night(Simulated(0.0, 0.0, SimulatedFault::kMillimetres));
  EXPECT_EQ(r.outcome, Outcome::kCaptureFailed) << r.reason;
  EXPECT_NE(r.reason.find("range"), std::string::npos) << r.reason;
  ExpectStateUnchanged();
}

TEST_F(Nightly, HalfTheReturnsDroppedStillChecks) {
  const RecalibrateResult r = Night(Simulated(0.0, 0.0, SimulatedFault::kDropout50));
  EXPECT_EQ(r.outcome, Outcome::kUnchanged) << r.reason;
  ExpectStateUnchanged();
}

// Without the robot only the floor and the box tops remain: horizontal planes that leave a turn
// of the mirror about the vertical in place. Before the robot check such a night installed a
// calibration 0.3 deg / 20 mm off the truth through every gate; now the capture is refused.
TEST_F(Nightly, RobotAbsentIsACaptureFailure) {
  const RecalibrateResult r = Night(Simulated(0.3, 0.0, SimulatedFault::kRobotAbsent));
  EXPECT_EQ(r.outcome, Outcome::kCaptureFailed) << r.reason;
  EXPECT_NE(r.reason.find("robot"), std::string::npos) << r.reason;
  ExpectStateUnchanged();
}

// A re-homed tilt unit (encoder zero 0.3 deg off): every scan turns, the direct one included,
// so no residual sees it; the floor in the direct scan does (gate 1).
TEST_F(Nightly, TiltEncoderOffsetIsRefusedByGate1) {
  const RecalibrateResult r = Night(Simulated(0.0, 0.0, SimulatedFault::kEncoderOffset));
  EXPECT_EQ(r.outcome, Outcome::kRejected) << r.reason;
  EXPECT_EQ(r.gate, 1) << r.reason;
  EXPECT_NE(r.reason.find("tilt unit's zero is off by 0.3"), std::string::npos) << r.reason;
  ExpectStateUnchanged();
}

// The default cell with its true tilt axis off y (0.3 deg about x, 0.2 deg about z).
datasets::CellConfig TiltAxisOffY() {
  datasets::CellConfig truth = datasets::DefaultCell();
  truth.tilt.true_axis_about_x_rad = 0.3 * kDegToRad;
  truth.tilt.true_axis_about_z_rad = 0.2 * kDegToRad;
  return truth;
}

// A tilt unit whose axis is off y (0.3 deg about x, 0.2 deg about z; the simulator's tilt:
// true-unit keys): the estimate the model allows is off by ~1 deg with small stds, which gate 3
// alone would pass. The model check (on by default) says the model does not fit, and gate 3
// refuses it: nothing is installed.
TEST_F(Nightly, TiltAxisOffYIsRefusedByTheModelCheck) {
  SimulatedCaptureBackend backend(TiltAxisOffY(), Simulated(0.3, 2.0));
  const RecalibrateResult r =
      RunRecalibration(datasets::DefaultCell(), "<default>", dir_.string(), backend, {});
  std::cout << "tilt axis off y: " << ToString(r.outcome) << " (" << r.reason << "); the refused "
            << "estimate " << (r.calibrated && r.calibration.success ? "was computed" : "failed")
            << "\n";
  EXPECT_EQ(r.outcome, Outcome::kRejected) << r.reason;
  EXPECT_EQ(r.gate, 3) << r.reason;
  EXPECT_EQ(ExitCode(r.outcome, r.gate), 23);
  EXPECT_NE(r.reason.find("model check"), std::string::npos) << r.reason;
  ASSERT_TRUE(r.calibration.misfit.computed);
  EXPECT_TRUE(r.calibration.misfit.flagged);
  ExpectStateUnchanged();
}

// The same night with the gate's model check off (RecalibrateOptions::reject_model_misfit):
// the verdict is still computed, and gate 3 no longer refuses on it.
TEST_F(Nightly, TiltAxisOffYPassesGate3WithoutTheModelCheckGate) {
  SimulatedCaptureBackend backend(TiltAxisOffY(), Simulated(0.3, 2.0));
  RecalibrateOptions o;
  o.reject_model_misfit = false;
  const RecalibrateResult r =
      RunRecalibration(datasets::DefaultCell(), "<default>", dir_.string(), backend, o);
  std::cout << "tilt axis off y, no misfit gate: " << ToString(r.outcome) << " (" << r.reason
            << ")\n";
  EXPECT_FALSE(r.outcome == Outcome::kRejected && r.gate == 3) << r.reason;
}

// Beyond the start search's range (+-20 deg): no install without the flag.
TEST_F(Nightly, MirrorDisplaced30DegIsNotInstalled) {
  const RecalibrateResult r = Night(Simulated(30.0, 0.0));
  std::cout << "mirror displaced 30 deg: " << ToString(r.outcome) << " (" << r.reason << ")\n";
  EXPECT_NE(r.outcome, Outcome::kInstalled);
  EXPECT_NE(r.outcome, Outcome::kUnchanged);
  ExpectStateUnchanged();
}

TEST_F(Nightly, TruncatedCurrentYamlIsBadInputAndLeftAlone) {
  const std::string full = Read(dir_ / "current.yaml");
  {
    std::ofstream out(dir_ / "current.yaml", std::ios::binary | std::ios::trunc);
    out << full.substr(0, full.size() / 3);
  }
  before_ = StateHash(dir_);
  const RecalibrateResult r = Night(Simulated());
  EXPECT_EQ(r.outcome, Outcome::kBadInput) << r.reason;
  EXPECT_EQ(ExitCode(r.outcome), 2);
  EXPECT_NE(r.reason.find("current.yaml"), std::string::npos) << r.reason;
  ExpectStateUnchanged();
}

TEST_F(Nightly, SecondJobIsLockedOut) {
  StateLock first(dir_.string());
  ASSERT_TRUE(first.locked());
  const RecalibrateResult r = Night(Simulated(0.3, 2.0));
  EXPECT_EQ(r.outcome, Outcome::kLocked) << r.reason;
  EXPECT_EQ(ExitCode(r.outcome), 5);
  ExpectStateUnchanged();
  EXPECT_EQ(JournalCount(dir_), journal_before_);  // the first job's directory is not touched
}

TEST_F(Nightly, ReadOnlyStateDirFailsBeforeSensing) {
  const FileWriter read_only = [](const std::string& path, const std::string&) {
    throw InputError(path, "<file>", "cannot create a temporary file: Read-only file system");
  };
  const RecalibrateResult r = Night(Simulated(0.3, 2.0), {}, read_only);
  EXPECT_EQ(r.outcome, Outcome::kWriteFailed) << r.reason;
  EXPECT_EQ(ExitCode(r.outcome), 6);
  EXPECT_FALSE(r.drift_checked);
  ExpectStateUnchanged();
}

// A disk that fills up during the install: the history entry is written, current.yaml is not.
TEST_F(Nightly, InstallFailingMidWayKeepsTheCurrentCalibration) {
  int writes = 0;
  const FileWriter full_at_current = [&writes](const std::string& path, const std::string& bytes) {
    ++writes;
    if (fs::path(path).filename() == "current.yaml")
      throw InputError(path, "<file>", "cannot write the temporary file: No space left on device");
    datasets::WriteFileAtomically(path, bytes);
  };
  const RecalibrateResult r = Night(Simulated(0.3, 2.0), {}, full_at_current);
  EXPECT_EQ(r.outcome, Outcome::kWriteFailed) << r.reason;
  EXPECT_GE(writes, 3);  // probe, history entry, current.yaml
  ExpectStateUnchanged();
  // The next night (disk freed) installs.
  const RecalibrateResult next = Night(Simulated(0.3, 2.0));
  EXPECT_EQ(next.outcome, Outcome::kInstalled) << next.reason;
}

TEST_F(Nightly, StrayTemporariesOfAKilledRunAreRemoved) {
  { std::ofstream(dir_ / ".current.yaml.tmp-999-0") << "half"; }
  { std::ofstream(dir_ / "history" / ".000002-x-recalibrated.yaml.tmp-999-1") << "half"; }
  const RecalibrateResult r = Night(Simulated());
  EXPECT_EQ(r.outcome, Outcome::kUnchanged) << r.reason;
  EXPECT_FALSE(fs::exists(dir_ / ".current.yaml.tmp-999-0"));
  EXPECT_FALSE(fs::exists(dir_ / "history" / ".000002-x-recalibrated.yaml.tmp-999-1"));
  ExpectStateUnchanged();
}

TEST_F(Nightly, RollbackRoundTrip) {
  const std::string initial = Read(dir_ / "current.yaml");
  const RecalibrateResult r = Night(Simulated(0.3, 2.0));
  ASSERT_EQ(r.outcome, Outcome::kInstalled) << r.reason;
  const std::string recalibrated = Read(dir_ / "current.yaml");
  ASSERT_NE(initial, recalibrated);
  std::string msg;
  ASSERT_EQ(RollbackCalibration(dir_.string(), "previous", &msg), Outcome::kInstalled) << msg;
  EXPECT_EQ(Read(dir_ / "current.yaml"), initial);
  ASSERT_EQ(RollbackCalibration(dir_.string(), "2", &msg), Outcome::kInstalled) << msg;
  EXPECT_EQ(Read(dir_ / "current.yaml"), recalibrated);
  StateDirectory state(dir_.string());
  const auto h = state.History();
  ASSERT_EQ(h.size(), 4u);
  EXPECT_EQ(h[2].reason, "rollback-to-000001");
  EXPECT_EQ(h[3].reason, "rollback-to-000002");
  EXPECT_TRUE(h[3].current);
  // An unknown id changes nothing.
  const std::string hash = StateHash(dir_);
  EXPECT_EQ(RollbackCalibration(dir_.string(), "77", &msg), Outcome::kBadInput);
  EXPECT_EQ(StateHash(dir_), hash);
  // Rollbacks are in the journal.
  int rollbacks = 0;
  for (const auto& j : state.Journal()) rollbacks += j.outcome == "rollback";
  EXPECT_EQ(rollbacks, 2);
}

// A drift check that fires on noise (its limits forced far below the noise) recalibrates, and
// the new estimate, within the install limits of the current one, is not installed.
TEST_F(Nightly, NoiseDrivenRecalibrationKeepsTheCurrentCalibration) {
  RecalibrateOptions o;
  o.drift_max_normal_deg = 1e-4;
  o.drift_max_offset_mm = 1e-3;
  const RecalibrateResult r = Night(Simulated(), o);
  EXPECT_EQ(r.outcome, Outcome::kUnchanged) << r.reason;
  EXPECT_TRUE(r.calibrated);
  EXPECT_TRUE(r.verified);
  EXPECT_NE(r.reason.find("kept the current"), std::string::npos) << r.reason;
  ExpectStateUnchanged();
}

// The recorded backend: the night's three captures written to disk (capture_io) and read back.
// A drifted mirror is recalibrated from them; a truncated cloud file is a capture failure.
class RecordedNight : public Nightly {
 protected:
  void Record(SimulatedCaptureBackend& sim, const fs::path& rec) {
    const datasets::CellConfig cell = datasets::DefaultCell();
    const std::vector<double> t =
        datasets::AutoReflectionTilts(cell, datasets::SceneState::FromCell(cell), 3);
    fs::create_directories(rec);
    datasets::SaveOptions save;
    save.precision = datasets::PcdPrecision::kFloat64;
    const auto robots = datasets::SceneState::FromCell(cell).robots;
    datasets::SaveCapture(sim.Capture(CapturePurpose::kDriftCheck, robots, {t[0]}), (rec / "drift-check").string(), save);
    datasets::SaveCapture(sim.Capture(CapturePurpose::kCalibration, robots, {t[0], t[1]}), (rec / "calibration").string(), save);
    datasets::SaveCapture(sim.Capture(CapturePurpose::kVerification, robots, {t[2]}), (rec / "verification").string(), save);
  }
  // A fresh recording of `sim`'s captures beside the state directory; its path.
  fs::path RecordBeside(SimulatedCaptureBackend& sim) {
    const fs::path rec = dir_.string() + "_recorded";
    fs::remove_all(rec);
    Record(sim, rec);
    return rec;
  }
};

TEST_F(RecordedNight, DriftIsRecalibratedFromRecordedCaptures) {
  SimulatedCaptureBackend sim(datasets::DefaultCell(), Simulated(0.3, 2.0));
  RecordedCaptureBackend backend(RecordBeside(sim).string());
  const RecalibrateResult r =
      RunRecalibration(datasets::DefaultCell(), "<default>", dir_.string(), backend);
  ASSERT_EQ(r.outcome, Outcome::kInstalled) << r.reason;
  const LoadedCalibration now = StateDirectory(dir_.string()).LoadCurrent();
  const CalibrationChange e = CompareCalibrations(*sim.TruePlane(), now.tilt_radius_m, now.plane,
                                                  now.tilt_radius_m, WorkingAreaPoints(datasets::DefaultCell()));
  EXPECT_LT(e.normal_angle_rad * kRadToDeg, 0.05);
  EXPECT_LT(e.working_area_max_m, 0.005);
}

TEST_F(RecordedNight, TruncatedCloudIsACaptureFailure) {
  SimulatedCaptureBackend sim(datasets::DefaultCell(), Simulated(0.3, 2.0));
  const fs::path rec = RecordBeside(sim);
  for (const auto& e : fs::directory_iterator(rec / "drift-check"))
    if (e.path().extension() == ".pcd" && e.path().string().find("truth") == std::string::npos)
      fs::resize_file(e.path(), fs::file_size(e.path()) / 2);
  RecordedCaptureBackend backend(rec.string());
  const RecalibrateResult r =
      RunRecalibration(datasets::DefaultCell(), "<default>", dir_.string(), backend);
  EXPECT_EQ(r.outcome, Outcome::kCaptureFailed) << r.reason;
  EXPECT_NE(r.reason.find(".pcd"), std::string::npos) << r.reason;
  ExpectStateUnchanged();
}

// A manifest that is not YAML, and a cloud that is not a PLY file: capture failures naming the
// file, state byte-identical.
TEST_F(RecordedNight, CorruptManifestIsACaptureFailure) {
  SimulatedCaptureBackend sim(datasets::DefaultCell(), Simulated(0.3, 2.0));
  const fs::path rec = RecordBeside(sim);
  std::string manifest = Read(rec / "calibration" / "capture.yaml");
  manifest = manifest.substr(0, manifest.size() / 3) + "\n  - cloud: [unclosed\n\t: :\n";
  datasets::WriteFileAtomically((rec / "calibration" / "capture.yaml").string(), manifest);
  RecordedCaptureBackend backend(rec.string());
  const RecalibrateResult r =
      RunRecalibration(datasets::DefaultCell(), "<default>", dir_.string(), backend);
  EXPECT_EQ(r.outcome, Outcome::kCaptureFailed) << r.reason;
  EXPECT_NE(r.reason.find("capture.yaml"), std::string::npos) << r.reason;
  ExpectStateUnchanged();
}

TEST_F(RecordedNight, CorruptPlyIsACaptureFailure) {
  SimulatedCaptureBackend sim(datasets::DefaultCell(), Simulated(0.3, 2.0));
  const fs::path rec = RecordBeside(sim);
  const fs::path dc = rec / "drift-check";
  std::string manifest = Read(dc / "capture.yaml");
  const std::size_t at = manifest.find("scan_000.pcd");
  ASSERT_NE(at, std::string::npos) << manifest;
  manifest.replace(at, 12, "scan_000.ply");
  datasets::WriteFileAtomically((dc / "capture.yaml").string(), manifest);
  // A PLY header that claims 10^9 vertices over a 100-byte body, then garbage.
  datasets::WriteFileAtomically((dc / "scan_000.ply").string(),
                                "ply\nformat binary_little_endian 1.0\nelement vertex 1000000000\n"
                                "property float x\nproperty float y\nproperty float z\nend_header\n" +
                                    std::string(100, '\x7f'));
  RecordedCaptureBackend backend(rec.string());
  const RecalibrateResult r =
      RunRecalibration(datasets::DefaultCell(), "<default>", dir_.string(), backend);
  EXPECT_EQ(r.outcome, Outcome::kCaptureFailed) << r.reason;
  EXPECT_NE(r.reason.find("scan_000.ply"), std::string::npos) << r.reason;
  ExpectStateUnchanged();
}

// The recorded backend can only serve the poses it has on disk: a night whose stored pose is
// blocked asks for a capture at the searched pose, and the recording has none. A capture failure
// (exit 4) saying so, state byte-identical.
TEST_F(RecordedNight, SearchedPoseWithoutARecordingIsACaptureFailure) {
  SimulatedCaptureBackend sim(datasets::DefaultCell(),
                              Simulated(0.3, 2.0, SimulatedFault::kMirrorViewBlocked));
  RecordedCaptureBackend backend(RecordBeside(sim).string());
  const RecalibrateResult r =
      RunRecalibration(datasets::DefaultCell(), "<default>", dir_.string(), backend);
  EXPECT_EQ(r.outcome, Outcome::kCaptureFailed) << r.reason;
  EXPECT_EQ(ExitCode(r.outcome), 4);
  EXPECT_TRUE(r.pose.searched);
  EXPECT_NE(r.reason.find("no recorded capture at the requested pose"), std::string::npos) << r.reason;
  EXPECT_NE(r.reason.find("calibration"), std::string::npos) << r.reason;
  ExpectStateUnchanged();
}

// The backend itself: the recorded pose is served, another pose is refused naming the field,
// and a recording at that pose (`<purpose>-<name>/`) is found.
TEST_F(RecordedNight, RecordedBackendServesOnlyRecordedPoses) {
  const datasets::CellConfig cell = datasets::DefaultCell();
  SimulatedCaptureBackend sim(cell, Simulated());
  const fs::path rec = RecordBeside(sim);
  auto robots = datasets::SceneState::FromCell(cell).robots;
  const std::vector<double> t = {datasets::AutoReflectionTilts(cell, datasets::SceneState::FromCell(cell), 1)[0]};
  RecordedCaptureBackend backend(rec.string());
  EXPECT_NO_THROW(backend.Capture(CapturePurpose::kCalibration, robots, t));
  auto other = robots;
  other[0].joints_rad[1] += 10.0 * kDegToRad;
  try {
    backend.Capture(CapturePurpose::kCalibration, other, t);
    ADD_FAILURE() << "a pose that was never recorded was served";
  } catch (const InputError& e) {
    EXPECT_EQ(e.field(), "robots");
    EXPECT_NE(std::string(e.what()).find("no recorded capture at the requested pose"), std::string::npos) << e.what();
  }
  datasets::SaveCapture(sim.Capture(CapturePurpose::kCalibration, other, t), (rec / "calibration-pose2").string());
  const datasets::Capture c = backend.Capture(CapturePurpose::kCalibration, other, t);
  ASSERT_FALSE(c.scans.empty());
  ASSERT_FALSE(c.scans[0].robots.empty());
  EXPECT_NEAR(c.scans[0].robots[0].joints_rad[1], other[0].joints_rad[1], 1e-6);
}

TEST_F(Nightly, InitRefusesAnExistingCalibration) {
  RecalibrateOptions o;
  o.init = true;
  const RecalibrateResult r = Night(Simulated(), o);
  EXPECT_EQ(r.outcome, Outcome::kBadInput) << r.reason;
  ExpectStateUnchanged();
}

}  // namespace
}  // namespace mirrorcal::calib
