#pragma once
/// @file recalibrate.hpp
/// The unattended nightly recalibration job (`mirrorcal recalibrate`, docs/nightly.md) and its
/// state directory (`mirrorcal calibration history|show|diff|rollback`).
///
/// A night, in order (RunRecalibration):
///  1. lock the state directory (flock on DIR/lock, non-blocking: a second job returns kLocked);
///  2. load DIR/current.yaml and probe that DIR is writable, before anything is sensed;
///  3. drift check: a capture at the stored calibration pose (direct + one reflection scan),
///     the current calibration scored on it (score.hpp); within tolerance the night ends
///     kUnchanged;
///  4. otherwise a calibration capture at the stored pose (direct + two reflection tilts, so
///     that r is observable) and Calibrate with the current calibration as the prior start (its
///     plane and r replace the cell's nominal mirror and tilt radius); when that capture shows
///     too little of the robot through the mirror (RecalibrateOptions::min_mirror_robot_ratio,
///     counted with the new calibration as the mirror), a new pose from the pose search
///     (pose_search.hpp, RunModelSearch) on the cell model with that calibration as the
///     mirror, and the capture and Calibrate again there;
///  5. the gates, in order, each with its number (the exit code is 20 + N):
///       1 capture consistency: every scan of the night reports the same joint readbacks,
///       2 residual and inlier ratio, 3 covariance (std of n, d and, when estimated, r; and
///       the model check's verdict, without which the stds do not hold),
///       4 structure support, 5 plausibility of the change against the current calibration
///       (large changes need accept_large_change), 6 verification on an independent capture
///       (its own direct scan and a reflection scan at a third tilt): the new calibration must
///       explain it as well as the calibration capture;
///  6. unless the new calibration is within min_install_change_deg / _mm of the current one
///     (then the night ends kUnchanged and keeps the current calibration),
///     install: the new file into DIR/history/ and then over DIR/current.yaml, each with
///     datasets::WriteFileAtomically (temporary beside the target, fsync, rename, fsync of the
///     directory). DIR/current.yaml is therefore always a complete file: the old one or the new.
/// Every run, whatever its outcome, leaves one record in DIR/journal/ (also written atomically);
/// DIR/current.yaml and DIR/history/ change only on an install or a rollback.
///
/// State directory layout:
///   DIR/lock                          advisory lock (empty)
///   DIR/current.yaml                  the installed calibration (calibration_file.hpp format);
///                                     its inputs.robot_joints are the stored calibration pose
///   DIR/history/NNNNNN-<utc>-<reason>.yaml   every calibration ever installed, in install
///                                     order; reason initial | recalibrated | rollback-to-NNNNNN
///   DIR/journal/NNNNNN-<utc>-<outcome>.yaml  one record per run with its figures
/// Sequence numbers, not timestamps, order both folders (a clock that goes backwards cannot
/// reorder them).

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "mirrorcal/calib/calibrate.hpp"
#include "mirrorcal/calib/calibration_file.hpp"
#include "mirrorcal/calib/pose_search.hpp"
#include "mirrorcal/calib/reaim.hpp"
#include "mirrorcal/calib/score.hpp"
#include "mirrorcal/datasets/capture.hpp"
#include "mirrorcal/datasets/cell.hpp"

namespace mirrorcal::calib {

// ---------------------------------------------------------------------------------------------
// Comparing calibrations at the cell's working area

/// The points a calibration error matters at: a 5 x 5 x 3 grid over the cell's box region
/// (BoxesConfig::region_min_m..region_max_m, W) from the floor to 0.5 m above it, in B.
Points3 WorkingAreaPoints(const datasets::CellConfig& cell);

/// How two calibrations differ. A real point X seen through the mirror is reconstructed as
/// H_b v with v = H_a X its virtual image under a: the displacement |H_b H_a X - X| over the
/// working area is what a user of b instead of a would see.
struct CalibrationChange {
  double normal_angle_rad = 0.0;      ///< angle between the mirror normals
  double offset_m = 0.0;              ///< |d_b - d_a| (canonical planes)
  double radius_m = 0.0;              ///< r_b - r_a
  double working_area_max_m = 0.0;    ///< max |H_b H_a X - X| over WorkingAreaPoints
  double working_area_rms_m = 0.0;    ///< its rms
};
CalibrationChange CompareCalibrations(const geometry::Plane& a, double radius_a_m,
                                      const geometry::Plane& b, double radius_b_m,
                                      const Points3& working_area);

// ---------------------------------------------------------------------------------------------
// Where the night's scans come from

/// What a capture of the night is for (backends may record or simulate each differently).
enum class CapturePurpose { kDriftCheck, kCalibration, kVerification };
const char* ToString(CapturePurpose p);

/// Source of the night's captures. Capture() moves the robots to `robots` (the joints of each
/// robot of the cell, by robot_id; the stored calibration pose, or the pose search's choice)
/// and returns a direct scan (tilt 0) first, then one reflection scan per requested tilt (a
/// recorded backend returns what it recorded). Throws InputError when nothing can be captured
/// (also: no capture at the requested pose); the job turns that into kCaptureFailed.
class CaptureBackend {
 public:
  virtual ~CaptureBackend() = default;
  virtual datasets::Capture Capture(CapturePurpose purpose,
                                    const std::vector<datasets::RobotJoints>& robots,
                                    const std::vector<double>& tilts_rad) = 0;
  virtual std::string name() const = 0;
  /// The truth the simulated backend renders with (nullopt for real or recorded data): tests
  /// and the report compare the installed calibration with it.
  virtual std::optional<geometry::Plane> TruePlane() const { return std::nullopt; }
};

/// Faults the simulated backend can inject (the fault suite).
enum class SimulatedFault {
  kNone,
  kMirrorCovered,      ///< every return via the mirror is lost
  kRobotMoved,         ///< the robot moves after the direct scan of the calibration capture
                       ///< and stays there; the readbacks report it
  kRobotMovedSilent,   ///< the same, but the readbacks keep the commanded joints (the blind
                       ///< spot only the verification capture can catch)
  kEmptyScan,          ///< the reflection scans have no point at all
  kNanScan,            ///< every coordinate of every scan NaN or inf
  kDropout50,          ///< half of the points of every scan dropped at random
  kMillimetres,        ///< the sensor returns millimetres
  kRobotAbsent,        ///< the robot is not in the cell (removed for service); no readbacks
  kEncoderOffset,      ///< the tilt unit's encoder zero moved (re-homed): physical = commanded
                       ///< + encoder_offset_deg for every scan, the direct one included
  kMirrorViewBlocked,  ///< something stands between the mirror and the robot's stored pose:
                       ///< every return via the mirror from within blocked_margin_m of the
                       ///< links of robot 0 at the cell file's joints is lost (the direct view
                       ///< is not affected; a robot moved elsewhere is seen again)
};
const char* ToString(SimulatedFault f);
/// Parses "none", "mirror-covered", "robot-moved", "robot-moved-silent", "empty-scan",
/// "nan-scan", "dropout-50", "millimetres", "robot-absent", "encoder-offset",
/// "mirror-view-blocked"; InputError naming
/// `field` otherwise.
SimulatedFault ParseSimulatedFault(const std::string& s, const std::string& field = "fault");

struct SimulatedBackendOptions {
  /// Drift of the true mirror since the cell file's displacement: a rotation of drift_deg
  /// about a seeded random in-plane axis and a shift of drift_mm along a seeded random
  /// direction (degrees / millimetres: user-facing).
  double drift_deg = 0.0;
  double drift_mm = 0.0;
  std::uint64_t seed = 1;             ///< drift direction, sensor noise, dropout fault
  int decimation = 4;                 ///< render every n-th pixel (>= 1)
  SimulatedFault fault = SimulatedFault::kNone;
  /// Only the captures of this purpose get the fault (nullopt: every capture).
  std::optional<CapturePurpose> fault_purpose;
  double robot_moved_deg = 15.0;      ///< joint 1 turn of the robot-moved faults (degrees)
  double encoder_offset_deg = 0.3;    ///< the encoder-offset fault's zero shift (degrees)
  /// The mirror-view-blocked fault: the blocked volume is the capsules of robot 0's links at
  /// the cell file's joints, each inflated by this (m).
  double blocked_margin_m = 0.08;
  std::string Validate() const;
};

/// The cell's simulator (the digital twin) with the drift and the fault applied.
class SimulatedCaptureBackend final : public CaptureBackend {
 public:
  SimulatedCaptureBackend(datasets::CellConfig cell, SimulatedBackendOptions options);
  /// Renders the robots at `robots` (robots of the cell not named keep the cell file's joints;
  /// InputError for an unknown robot id or joints outside the limits).
  datasets::Capture Capture(CapturePurpose purpose, const std::vector<datasets::RobotJoints>& robots,
                            const std::vector<double>& tilts_rad) override;
  std::string name() const override;
  std::optional<geometry::Plane> TruePlane() const override;
  /// The cell as rendered (mirror 0 with the drifted displacement).
  const datasets::CellConfig& true_cell() const { return true_cell_; }

 private:
  datasets::CellConfig true_cell_;
  SimulatedBackendOptions options_;
  int captures_ = 0;
};

/// Recorded nights: a directory with one capture directory per purpose, `drift-check/`,
/// `calibration/` and `verification/` (capture_io.hpp format), and optionally more captures of
/// a purpose at other poses, `<purpose>-<anything>/` (e.g. `calibration-pose2/`). A capture
/// serves a request when the joint readbacks of its direct scan agree with the requested
/// joints within pose_tolerance_deg for every requested robot (a capture without readbacks
/// serves any pose: it says nothing about where the robot was). The first that serves, in the
/// order `<purpose>/` then the others by name, is returned; none: InputError naming the
/// directory and field "robots" ("no recorded capture at the requested pose"), the job's
/// kCaptureFailed. A missing `<purpose>/` with no alternative throws InputError too. The
/// requested tilts are ignored.
class RecordedCaptureBackend final : public CaptureBackend {
 public:
  explicit RecordedCaptureBackend(std::string dir, double pose_tolerance_deg = 0.1);
  datasets::Capture Capture(CapturePurpose purpose, const std::vector<datasets::RobotJoints>& robots,
                            const std::vector<double>& tilts_rad) override;
  std::string name() const override;

 private:
  std::string dir_;
  double pose_tolerance_deg_;
};

// ---------------------------------------------------------------------------------------------
// The state directory

/// Writes a whole file (the default: datasets::WriteFileAtomically). Tests inject failures here
/// (a full or read-only disk, a failure between two steps of an install).
using FileWriter = std::function<void(const std::string& path, const std::string& bytes)>;

/// One installed calibration in DIR/history/.
struct HistoryEntry {
  int seq = 0;
  std::string utc;          ///< from the file name (the clock's word, not used for ordering)
  std::string reason;       ///< initial | recalibrated | rollback-to-NNNNNN
  std::string path;
  bool current = false;     ///< byte-identical to DIR/current.yaml
};

/// One run in DIR/journal/.
struct JournalEntry {
  int seq = 0;
  std::string utc;
  std::string outcome;      ///< unchanged | installed | rejected | ... (Outcome names)
  std::string path;
  std::string text;         ///< the record (YAML)
};

/// The state directory of a nightly job. Every write goes through the FileWriter.
class StateDirectory {
 public:
  explicit StateDirectory(std::string dir, FileWriter writer = {});
  const std::string& dir() const { return dir_; }
  std::string current_path() const;
  std::string lock_path() const;
  std::string history_dir() const;
  std::string journal_dir() const;

  bool HasCurrent() const;
  /// LoadCalibrationFile(current.yaml) (InputError naming the file and field).
  LoadedCalibration LoadCurrent() const;
  /// The bytes of current.yaml ("" when absent).
  std::string CurrentBytes() const;
  std::vector<HistoryEntry> History() const;
  std::vector<JournalEntry> Journal() const;
  /// A history entry by "current", "previous" (the one installed before the current one) or its
  /// sequence number; InputError("<cli>", field, ...) when there is none.
  HistoryEntry Find(const std::string& id, const std::string& field = "id") const;

  /// Creates history/ and journal/ and writes a probe file (through the writer) that is then
  /// removed: a read-only or full directory fails here, before the night's work. Throws
  /// InputError naming the directory.
  void ProbeWritable() const;
  /// Installs `yaml` (a complete calibration file): history/NNNNNN-<utc>-<reason>.yaml first,
  /// then current.yaml. Returns the history path. A failure leaves current.yaml as it was.
  std::string Install(const std::string& yaml, const std::string& reason,
                      const std::string& utc) const;
  /// Writes a journal record; returns its path.
  std::string Record(const std::string& outcome, const std::string& utc,
                     const std::string& yaml) const;
  /// Removes temporaries a killed run left (".*.tmp-*" in DIR, history/, journal/); returns how
  /// many.
  int RemoveStrayTemporaries() const;

 private:
  std::string dir_;
  FileWriter writer_;
};

/// The advisory lock of a state directory: flock(LOCK_EX | LOCK_NB) on DIR/lock, released by the
/// destructor (and by the kernel if the process dies, so a crashed job never blocks the next).
class StateLock {
 public:
  /// Throws InputError naming DIR/lock when the file cannot be opened. locked() tells whether
  /// the lock was taken (false: another job holds it).
  explicit StateLock(const std::string& dir);
  ~StateLock();
  StateLock(const StateLock&) = delete;
  StateLock& operator=(const StateLock&) = delete;
  bool locked() const { return locked_; }

 private:
  int fd_ = -1;
  bool locked_ = false;
};

// ---------------------------------------------------------------------------------------------
// The job

struct RecalibrateOptions {
  /// First run: no current.yaml yet; calibrate from the cell's nominal model and install it
  /// (the plausibility gate is skipped: there is nothing to compare with). Without it an empty
  /// state directory is bad input, and with it an existing current.yaml is: a nightly job
  /// must not silently start over after its calibration was lost.
  bool init = false;
  /// Accept a change beyond the plausibility limits (gate 5).
  bool accept_large_change = false;

  // Drift check (the current calibration on the drift-check capture): unchanged when all hold.
  // On the default cell at decimation 4 right calibrations are 0.016-0.054 deg from the truth
  // and the drift check's pull reads ~0.01-0.05 deg / ~0.7 mm (the noise of one reflection
  // scan): the limits sit above that, or every night would recalibrate.
  double drift_max_normal_deg = 0.08;     ///< pull on the normal (deg)
  double drift_max_offset_mm = 1.5;       ///< pull on the offset (mm)
  double drift_max_residual_mm = 3.0;     ///< residual rms (mm)
  double drift_min_inlier_ratio = 0.5;
  double drift_min_structure_support = 0.2;

  // Gate 1: joint readbacks of all scans of the night agree within this (deg).
  double max_joint_disagreement_deg = 0.05;
  /// Gate 1 too: the tilt encoder's zero, seen by the floor in the direct scan
  /// (calib::EstimateEncoderOffset), must agree with the current calibration's
  /// tilt_unit.encoder_zero_offset_rad (0 unless it was estimated) within
  /// max(this, 5 x the estimate's std) degrees. A re-homed tilt unit turns every scan, the direct
  /// one included, so no residual sees it; the fused cloud would be tilted by the offset.
  /// <= 0 disables the check. With calibration.estimate_encoder_offset the calibrations
  /// carry the estimate and the check compares with it (then a sensor mount that is not level
  /// is absorbed at the first install).
  double max_encoder_offset_change_deg = 0.1;
  // Capture sanity (else kCaptureFailed): finite points per scan, and the direct scan's median
  // range within the sensor's range (a sensor returning millimetres).
  int min_valid_points = 500;
  /// Direct-scan points above the cell's robot height threshold needed (cells with robots): the
  /// robot must be seen, or only horizontal surfaces constrain the mirror (recalibrate.cpp).
  int min_robot_points = 100;
  // The pose (step 3 of the issue): the robot seen through the mirror in the calibration
  // capture, N_reflect / N_direct of pose_search.hpp's CountRobotPoints with the night's new
  // calibration as the mirror (a ratio, so that it does not depend on the resolution). Default cell,
  // decimation 4: 0.15 (37 / 247) at the cell file's pose, 0 with the mirror-view-blocked
  // fault, 0.097 (40 / 411) at the pose the search then picks (its lower links still partly
  // blocked).
  /// A stored pose below this no longer sees enough of the robot through the mirror and a new
  /// pose is searched (search_pose); the capture at the searched pose must reach it too (else
  /// kCaptureFailed): without the robot seen through the mirror only horizontal surfaces
  /// constrain the plane and the estimate can be confidently wrong. 0 disables both the search
  /// and the check.
  double min_mirror_robot_ratio = 0.05;
  bool search_pose = true;                ///< false: no search, the check alone
  /// The search: RunModelSearch on the cell model (its mirror the current calibration), from
  /// the stored pose. Fewer evaluations than `mirrorcal pose-search`'s default: ~3 s here.
  ModelSearchOptions pose_search = [] {
    ModelSearchOptions m;
    m.max_evaluations = 80;
    return m;
  }();
  int pose_search_decimation = 4;         ///< rendering of the model during the search (>= 1)
  // Gate 2.
  /// The residuals of virtual points (3-4 m of optical path) carry 2-4x the 1 mm noise the
  /// default sensor has at 2 m: rms ~2 mm on a good calibration of the default cell.
  double max_residual_mm = 4.0;
  double min_inlier_ratio = 0.5;
  // Gate 3.
  double max_normal_std_deg = 0.05;
  double max_offset_std_mm = 0.5;
  double max_radius_std_mm = 0.15;        ///< when r was estimated (else it was held)
  /// Gate 3 too: the stds hold only when the model fits. A calibration the model check flags
  /// (calibration.misfit, on by default; CalibrationSummary::misfit.flagged: a tilt axis off y,
  /// a bowed mirror, glass, a range bias large enough to move the plane beyond half the
  /// accuracy targets) is refused, whatever its stds: the nightly must not install a
  /// calibration the check says does not fit. false: the verdict is journalled, not gated.
  bool reject_model_misfit = true;
  // Gate 4.
  double min_structure_support = 0.2;
  // Gate 5: larger changes need accept_large_change. A turn of the mirror by theta moves a
  // point seen through it by about 2 L theta (L its distance from the mirror, ~2 m here): 1 deg
  // is ~70 mm at the working area of the default cell, so the two limits agree there.
  double max_change_deg = 1.0;
  double max_change_mm = 80.0;            ///< max displacement over the working area (mm)
  // Gate 6: the new calibration on the verification capture against the calibration capture.
  double verify_max_residual_ratio = 1.5; ///< rms_verif <= max(ratio x rms_calib, rms_calib + 0.5 mm)
  double verify_min_support_ratio = 0.6;  ///< support_verif >= ratio x support_calib
  /// The pull of the verification data on the new calibration (score.hpp), in deg and in mm
  /// over the working area. Default cell, decimation 4: right calibrations 0.03-0.04 deg /
  /// up to 4.5 mm (the noise of one reflection scan), the robot-moved blind spot 0.21 deg /
  /// 14 mm.
  double verify_max_step_deg = 0.1;
  double verify_max_step_mm = 8.0;

  // After the gates: a new calibration within both of these of the current one is not
  // installed (the night ends unchanged, the current calibration kept). Without this hysteresis
  // a drift check that fires on noise replaces a calibration by an equally good or slightly
  // worse one (the soak run's one false accept: 2.4 -> 3.6 mm from the truth).
  double min_install_change_deg = 0.08;
  double min_install_change_mm = 6.0;     ///< max displacement over the working area (mm)

  CalibrationOptions calibration;         ///< Calibrate's own options
  ScoreOptions score;
  /// When the calibration capture fails with no overlap (the mirror so far off that the tilts
  /// miss the cell), a second calibration capture at tilts re-aimed through a coarse estimate
  /// from the first (calib/reaim.hpp); its calibration replaces the first's.
  ReaimOptions reaim;

  std::string Validate() const;
};

/// What a night ended with. The CLI's exit code is ExitCode(outcome, gate).
enum class Outcome {
  kUnchanged,        ///< drift check within tolerance (exit 0)
  kInstalled,        ///< a new calibration is current (exit 10)
  kCalibrationFailed,///< Calibrate found no solution (exit 1)
  kBadInput,         ///< cell, state directory contents, options (exit 2)
  kCaptureFailed,    ///< the backend failed or the scans are unusable (exit 4)
  kLocked,           ///< another job holds the lock (exit 5)
  kWriteFailed,      ///< the state directory cannot be written (exit 6); current.yaml intact
  kRejected,         ///< a gate refused the new calibration (exit 20 + gate)
};
const char* ToString(Outcome o);
int ExitCode(Outcome o, int gate = 0);

/// Which pose the night's calibration capture used, and why.
struct PoseChoice {
  /// "stored" (current.yaml's inputs.robot_joints), "cell" (the cell file's joints: --init, or
  /// a calibration that recorded none) or "searched".
  std::string source;
  std::vector<datasets::RobotJoints> stored;   ///< the stored pose
  std::vector<datasets::RobotJoints> used;     ///< the calibration and verification captures'
  bool measured = false;                       ///< the mirror view at the stored pose was counted
  /// On the calibration capture at the stored pose, with the new calibration as the mirror.
  PointCount stored_points;
  double stored_ratio = 0.0;                   ///< stored_points.reflect / .direct
  bool searched = false;
  std::string search_termination;
  double search_objective = 0.0;               ///< N_points predicted at the chosen pose (model)
  int search_evaluations = 0;
  double search_seconds = 0.0;
  bool checked = false;                        ///< the mirror view of the calibration capture counted
  PointCount used_points;                      ///< the same at `used` (stored_points unless searched)
  double used_ratio = 0.0;
};

/// Wall time of one stage of the night (seconds).
struct StageTime {
  std::string stage;
  double seconds = 0.0;
};

struct RecalibrateResult {
  Outcome outcome = Outcome::kBadInput;
  int gate = 0;                       ///< kRejected: 1..6
  std::string reason;                 ///< one line: what happened and why
  std::string utc;                    ///< when the run started (the clock's word)
  PoseChoice pose;                    ///< the pose of the night's captures
  bool drift_checked = false;
  CalibrationScore drift;             ///< current calibration on the drift-check capture
  bool calibrated = false;
  /// The calibration capture was taken again at re-aimed tilts (RecalibrateOptions::reaim).
  bool reaimed = false;
  CalibrationSummary calibration;     ///< the new estimate
  CalibrationChange change;           ///< new against current (or nominal with init)
  bool verified = false;
  CalibrationScore verify_calibration;   ///< new calibration on the calibration capture
  CalibrationScore verify_independent;   ///< ... and on the verification capture
  CalibrationChange verify_step;      ///< the verification data's one-step pull, as a change
  std::string installed_path;         ///< history file of the installed calibration
  std::string journal_path;
  std::string current_hash_before, current_hash_after;  ///< fnv1a64 of current.yaml
  std::vector<StageTime> timings;
  /// Against the backend's truth (simulated backend): the calibration current after the run.
  bool truth_known = false;
  CalibrationChange current_vs_truth;
};

/// Runs one night (see the file comment). Never throws for what the outcome can say (bad input
/// in the state directory, capture failures, write failures); the result's reason names the
/// file and field. `cell_source` names the cell file in the calibration's provenance.
RecalibrateResult RunRecalibration(const datasets::CellConfig& cell, const std::string& cell_source,
                                   const std::string& state_dir, CaptureBackend& backend,
                                   const RecalibrateOptions& options = {},
                                   const FileWriter& writer = {});

/// Rolls back to history entry `id` ("previous" or a sequence number): installs a copy of it as
/// a new history entry (reason rollback-to-NNNNNN) and current.yaml, under the lock, and records
/// it in the journal. Returns the outcome (kInstalled, kLocked, kBadInput, kWriteFailed) and
/// fills `message`.
Outcome RollbackCalibration(const std::string& state_dir, const std::string& id,
                            std::string* message, const FileWriter& writer = {});

/// The night as YAML (the journal record) and as one JSON object (--json).
std::string RecalibrateResultToYaml(const RecalibrateResult& r);
std::string RecalibrateResultToJson(const RecalibrateResult& r);

/// fnv1a64:<16 hex digits> of a byte string.
std::string HashBytes(const std::string& bytes);

}  // namespace mirrorcal::calib
