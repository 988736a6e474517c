#pragma once
/// @file calibration_file.hpp
/// The calibration file written by `mirrorcal calibrate` (YAML, documented in docs/formats.md)
/// and its JSON twin for `--json`, one document printed two ways. Write it with
/// datasets::WriteFileAtomically. SI units in the numeric fields unless the key names the unit
/// (`*_mm`, `*_deg`).

#include <string>
#include <vector>

#include "mirrorcal/calib/calibrate.hpp"
#include "mirrorcal/datasets/capture.hpp"
#include "mirrorcal/datasets/document.hpp"

namespace mirrorcal::calib {

inline constexpr const char* kCalibrationSchema = "mirrorcal-calibration";
inline constexpr int kCalibrationSchemaVersion = 1;

/// Where a calibration came from.
struct CalibrationProvenance {
  std::string mirrorcal_version;
  std::string created_utc;                 ///< ISO-8601, e.g. 2026-12-12T10:22:00Z
  std::string cell;                        ///< path of the cell file (or "<built-in default>")
  std::vector<std::string> captures;       ///< capture directories
  std::vector<std::string> capture_hashes; ///< datasets::HashCapture of each, same order
  int mirror_index = 0;
  std::string sensor_id = "main";
  /// The robot joints of the calibration capture (inputs.robot_joints; empty: not recorded).
  /// The nightly job writes them: they are its stored calibration pose (docs/nightly.md).
  std::vector<datasets::RobotJoints> robot_joints;
};

/// The current UTC time as ISO-8601 with a Z suffix.
std::string UtcNow();

/// The calibration document (docs/formats.md, "Calibration file"): one tree printed as the YAML
/// file and as `--json`, so both carry the same keys. `success`, `termination` and
/// `failure_reason` sit at the top level; a failed calibration has no `mirror`, `tilt_unit` and
/// `uncertainty` blocks (there is no estimate), and is never written as a file.
datasets::Document CalibrationToDocument(const calib::CalibrationSummary& summary,
                                         const CalibrationProvenance& provenance);

/// CalibrationToDocument(...).Yaml(): the file `mirrorcal calibrate` writes.
std::string CalibrationToYaml(const calib::CalibrationSummary& summary,
                              const CalibrationProvenance& provenance);

/// CalibrationToDocument(...).Json(): what `mirrorcal calibrate --json` prints.
std::string CalibrationToJson(const calib::CalibrationSummary& summary,
                              const CalibrationProvenance& provenance);

/// A calibration read back from its file (what downstream users need).
struct LoadedCalibration {
  std::string method;
  geometry::Plane plane;
  Mat4 H_real_virtual = Mat4::Identity();
  double tilt_radius_m = 0.0;
  double encoder_zero_offset_rad = 0.0;
  /// mirror.glass: the nominal glass the calibration corrected for (thickness 0 when the file
  /// has none: a first-surface mirror).
  geometry::MirrorGlass mirror_glass;
  std::string created_utc;
  /// inputs.mirror_index: the cell mirror it calibrates (0 when the file has no inputs block).
  int mirror_index = 0;
  /// inputs.sensor_id: the sensor it was computed for ("" when absent).
  std::string sensor_id;
  /// inputs.cell: the cell file given to `calibrate`, as it was given (relative paths are
  /// relative to where calibrate ran; "<built-in default>" for the default cell; "" when absent).
  std::string cell;
  /// inputs.robot_joints: the calibration pose, per robot (empty when the file has none).
  std::vector<datasets::RobotJoints> robot_joints;
};

/// Reads and validates a calibration file: schema and version, finite values, a unit normal,
/// H_real_virtual consistent with (n, d) within 1e-6, and the last key written (solver.seconds)
/// present, so that a file truncated at a line boundary is refused. Throws InputError naming the file and the
/// field.
LoadedCalibration LoadCalibrationFile(const std::string& path);

}  // namespace mirrorcal::calib
