#pragma once
/// @file sensing_backend.hpp
/// "Set these joints, give me a direct and a reflection scan": the one operation the calibration
/// pose search needs from a cell. The search is written against SensingBackend only, so a
/// hardware backend (robot controller + tilt unit + sensor driver) can be added without touching
/// it. Two backends ship here: the simulator (the digital twin) and recorded captures.
///
/// Each Sense() counts as one capture: on a real cell that is a robot motion, a tilt motion and
/// two sensor exposures, which is what the paper's Algorithm 1 spends per trial.

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "mirrorcal/datasets/capture.hpp"
#include "mirrorcal/datasets/cell.hpp"
#include "mirrorcal/datasets/simulator.hpp"

namespace mirrorcal::calib {

/// A direct scan (commanded tilt 0) and a reflection scan (tilt chosen by the backend) of one
/// robot pose. Points are in the tilted frames S(tilt) (docs/conventions.md).
struct ScanPair {
  std::vector<double> joints_rad;  ///< the sensed robot's six joint angles (radians)
  datasets::Scan direct;           ///< tilt_rad == 0
  datasets::Scan reflection;       ///< tilt_rad = the reflection tilt used (commanded, radians)
  /// Every point stands for pixel_stride^2 pixels of a full-resolution scan (the simulator's
  /// decimation); predictions of the information scale by it.
  int pixel_stride = 1;
  /// Simulator truth (tests and studies only; never used by the search).
  std::optional<datasets::ScanTruth> direct_truth;
  std::optional<datasets::ScanTruth> reflection_truth;
};

/// Source of scan pairs for the pose search.
class SensingBackend {
 public:
  virtual ~SensingBackend() = default;

  /// Moves the robot to `joints_rad` (six angles, radians), takes the direct and the reflection
  /// scan and counts one capture. Throws InputError when the pose cannot be sensed (out of the
  /// joint limits, not recorded, ...).
  ScanPair Sense(const std::vector<double>& joints_rad);

  /// Number of Sense() calls that returned a scan pair.
  int captures_spent() const { return captures_spent_; }
  /// Short description for reports ("simulator (decimation 4)", "recorded <dir>").
  virtual std::string name() const = 0;

 protected:
  /// The backend's sensing; Sense() wraps it and does the counting, so that no backend can
  /// forget to count.
  virtual ScanPair DoSense(const std::vector<double>& joints_rad) = 0;

 private:
  int captures_spent_ = 0;
};

/// How a backend picks the reflection tilt of a pose.
enum class ReflectionTiltPolicy {
  kAuto,   ///< AutoReflectionTilts(cell, pose)[0]: aim at the floor under the arm via the mirror
  kFixed,  ///< always the same commanded tilt
};

struct SimulatorBackendOptions {
  int decimation = 4;                  ///< render every n-th pixel in both directions (>= 1)
  bool noise = true;                   ///< range noise (datasets::RenderOptions::noise)
  bool dropouts = true;                ///< grazing / range / mirror dropouts
  int num_threads = 2;                 ///< renderer threads; results do not depend on it
  int robot_index = 0;                 ///< which robot of the cell Sense() moves
  int mirror_index = 0;                ///< mirror used to choose the automatic tilt
  ReflectionTiltPolicy tilt_policy = ReflectionTiltPolicy::kAuto;
  double fixed_tilt_rad = 48.0 * M_PI / 180.0;  ///< commanded tilt for kFixed (radians)
  bool keep_truth = true;              ///< copy the simulator truth into the ScanPair

  /// "" or "<field>: <reason>" for the first field out of range (geometry/error.hpp); the
  /// SimulatorBackend constructor throws it as InputError("<options>", field).
  std::string Validate() const;
};

/// The digital twin: datasets::Simulator of the cell (with its mirror displacement and boxes),
/// robot `robot_index` moved to the requested joints, the other robots at their cell joints.
class SimulatorBackend final : public SensingBackend {
 public:
  /// Throws InputError when the cell or the options are invalid.
  SimulatorBackend(datasets::CellConfig cell, SimulatorBackendOptions options = {});
  std::string name() const override;
  const datasets::CellConfig& cell() const { return cell_; }
  const SimulatorBackendOptions& options() const { return options_; }

 protected:
  ScanPair DoSense(const std::vector<double>& joints_rad) override;

 private:
  datasets::CellConfig cell_;
  SimulatorBackendOptions options_;
  datasets::SceneState base_state_;
  std::uint64_t scan_counter_ = 0;  // distinct noise per pair, deterministic in call order
};

/// One entry of a recorded pose index.
struct RecordedPose {
  std::vector<double> joints_rad;  ///< six angles (radians)
  std::string capture_dir;         ///< capture directory, relative to the index file's folder
};

/// Name of the index file inside a recorded-poses directory.
inline constexpr const char* kPoseIndexName = "poses.yaml";

/// Recorded captures indexed by joint angles: a directory holding `poses.yaml`
///
///     format: mirrorcal-pose-index
///     version: 1
///     tolerance_deg: 0.5          # optional, default 0.5
///     poses:
///       - joints_deg: [0, 20, 100, 0, 60, 0]
///         capture: pose_000       # a capture directory (datasets/capture_io.hpp)
///
/// Sense() returns the capture whose joints all match within the tolerance (the closest one
/// when several do); its direct scan is the first scan of `sensor_id` at tilt 0, its reflection
/// scan the first one at another tilt. A pose that was not recorded throws InputError naming
/// the index file.
class RecordedBackend final : public SensingBackend {
 public:
  /// Reads and validates the index (InputError naming the file and field).
  explicit RecordedBackend(const std::string& dir, const std::string& sensor_id = "main",
                           bool load_truth = false);
  std::string name() const override;
  const std::vector<RecordedPose>& poses() const { return poses_; }
  double tolerance_rad() const { return tolerance_rad_; }

  /// Writes `poses.yaml` into `dir` (which must exist). InputError on I/O failure.
  static void WriteIndex(const std::string& dir, const std::vector<RecordedPose>& poses,
                         double tolerance_rad = 0.5 * M_PI / 180.0);

 protected:
  ScanPair DoSense(const std::vector<double>& joints_rad) override;

 private:
  std::string dir_;
  std::string index_path_;
  std::string sensor_id_;
  bool load_truth_ = false;
  double tolerance_rad_ = 0.5 * M_PI / 180.0;
  std::vector<RecordedPose> poses_;
};

}  // namespace mirrorcal::calib
