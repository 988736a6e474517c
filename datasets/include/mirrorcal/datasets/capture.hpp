#pragma once
/// @file capture.hpp
/// In-memory form of a capture: the scans a depth sensor on a tilt unit took of one static
/// scene. On disk a capture is a directory with a YAML manifest and one cloud file per scan
/// (docs/formats.md; see capture_io.hpp). Points are in the tilted sensor frame S(theta), metres.

#include <cstdint>
#include <string>
#include <vector>

#include "mirrorcal/geometry/types.hpp"

namespace mirrorcal::datasets {

/// Joint angles of one robot at the time of a scan.
struct RobotJoints {
  std::string robot_id;             ///< as named in the cell file
  std::vector<double> joints_rad;   ///< radians, joint 1 first
};

/// One exposure of one sensor at one commanded tilt angle.
struct Scan {
  std::string sensor_id = "main";   ///< sensor name in the cell file
  double tilt_rad = 0.0;            ///< commanded tilt angle (radians); 0 = direct sensing
  double timestamp_s = 0.0;         ///< seconds since the Unix epoch, UTC
  std::vector<RobotJoints> robots;  ///< robot joint angles at exposure time
  /// Organised clouds: width x height, row-major, with NaN columns where the sensor returned
  /// nothing. Unorganised clouds: height == 1 and width == number of points.
  int width = 0;
  int height = 0;
  Points3 points;                   ///< 3 x (width*height), frame S(tilt), metres
  /// NaN points that LoadCapture removed from this unorganised cloud (the file held
  /// width + nan_points_dropped points; LoadOptions::drop_unorganised_nan). 0 otherwise.
  std::size_t nan_points_dropped = 0;

  bool organised() const { return height > 1; }
  /// Number of finite points.
  std::size_t CountValid() const;
};

/// Per-point ground truth of a simulated scan, kept in its own file so that calibration code
/// cannot use it by accident. Index-aligned with Scan::points.
struct ScanTruth {
  /// Label of the surface hit: -1 no return, 0 floor, 1.. see the cell's label table
  /// (CellTruthLabels in simulator.hpp).
  std::vector<std::int32_t> label;
  /// 1 where the ray bounced off a mirror (the point is virtual), else 0.
  std::vector<std::uint8_t> via_mirror;
  /// Index of the mirror bounced off (-1 for none).
  std::vector<std::int16_t> mirror_index;
};

/// A set of scans of one static scene.
struct Capture {
  std::string cell_name;            ///< name of the cell file it was taken in (informational)
  std::vector<Scan> scans;
  /// Optional simulator truth, one per scan (empty for real captures).
  std::vector<ScanTruth> truth;
};

}  // namespace mirrorcal::datasets
