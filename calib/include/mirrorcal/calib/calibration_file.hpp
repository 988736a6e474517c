#pragma once
/// @file calibration_file.hpp
/// The calibration file written by `mirrorcal calibrate` (YAML, documented in docs/formats.md)
/// and its JSON twin for `--json`. Write it with datasets::WriteFileAtomically. SI units inside the file's numeric fields unless the key
/// names the unit (`*_mm`, `*_deg`).

#include <string>
#include <vector>

#include "mirrorcal/calib/calibrate.hpp"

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
};

/// The current UTC time as ISO-8601 with a Z suffix.
std::string UtcNow();

/// The YAML document of a successful calibration.
std::string CalibrationToYaml(const calib::CalibrationSummary& summary,
                              const CalibrationProvenance& provenance);

/// The same document as JSON (one object): every key of CalibrationToYaml at the same path,
/// plus "success", "termination" and "failure_reason" at the top level, and
/// tilt_unit.encoder_zero_offset_std_rad (a copy of the uncertainty's, where earlier JSON
/// readers found it). Also for failed calibrations: then "success" is false and the mirror,
/// tilt_unit and uncertainty blocks (no estimate) are left out.
std::string CalibrationToJson(const calib::CalibrationSummary& summary,
                              const CalibrationProvenance& provenance);

/// A calibration read back from its file (what downstream users need).
struct LoadedCalibration {
  std::string method;
  geometry::Plane plane;
  Mat4 H_real_virtual = Mat4::Identity();
  double tilt_radius_m = 0.0;
  double encoder_zero_offset_rad = 0.0;
  std::string created_utc;
  /// inputs.mirror_index: the cell mirror it calibrates (0 when the file has no inputs block).
  int mirror_index = 0;
  /// inputs.sensor_id: the sensor it was computed for ("" when absent).
  std::string sensor_id;
  /// inputs.cell: the cell file given to `calibrate`, as it was given (relative paths are
  /// relative to where calibrate ran; "<built-in default>" for the default cell; "" when absent).
  std::string cell;
};

/// Reads and validates a calibration file: schema and version, finite values, a unit normal,
/// H_real_virtual consistent with (n, d) within 1e-6, and the last key written (solver.seconds)
/// present, so that a file truncated at a line boundary is refused. Throws InputError naming the file and the
/// field.
LoadedCalibration LoadCalibrationFile(const std::string& path);

}  // namespace mirrorcal::calib
