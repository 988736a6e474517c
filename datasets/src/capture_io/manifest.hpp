#pragma once
// The capture manifest `capture.yaml` (docs/formats.md), internal: parsed and validated as read,
// and written from a Capture. Angles are in degrees here, as in the file.

#include <cstddef>
#include <string>
#include <vector>

#include "mirrorcal/datasets/capture.hpp"

namespace mirrorcal::datasets::internal {

inline constexpr double kMaxTiltDeg = 90.0;

struct ManifestRobot {
  std::string id;
  std::vector<double> joints_deg;
};

struct ManifestScan {
  std::string cloud;  // relative to the capture directory, normalised
  std::string truth;  // empty if absent
  double tilt_deg = 0.0;
  double timestamp_s = 0.0;
  std::string sensor_id = "main";
  std::vector<ManifestRobot> robots;
  int width = 0;
  int height = 0;
};

struct Manifest {
  std::string cell;
  std::vector<ManifestScan> scans;
};

// "<dir>/capture.yaml".
std::string ManifestPath(const std::string& dir);

// Parses and validates the manifest of capture directory `dir` (not the clouds). Throws
// InputError(<dir>/capture.yaml, key) naming the first bad key.
Manifest ParseManifest(const std::string& dir);

// The manifest SaveCapture writes for `c` (clouds named ScanFileName(i, ".pcd"), truth files
// ScanFileName(i, ".truth.pcd") when with_truth).
std::string ManifestText(const Capture& c, bool with_truth);

// "scan_NNN<suffix>".
std::string ScanFileName(std::size_t i, const char* suffix);

}  // namespace mirrorcal::datasets::internal
