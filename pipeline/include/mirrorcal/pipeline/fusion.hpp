#pragma once
/// @file fusion.hpp
/// Fusing a capture into one world-frame cloud: the direct view, and what the sensor sees
/// through the mirror mapped back to where it really is, coloured by source for viewing
/// (CloudCompare, MeshLab). Used to compare a nominal and a calibrated mirror side by side.
///
/// Frames (docs/conventions.md): scans are in S(theta); a direct point maps to W by
/// T_world_base * H_S(theta, r); a virtual point seen through the mirror by
/// T_world_base * H_m(plane) * H_S(theta, r). Only the paper's tilt model is used here (axis
/// parallel to y at z_B = -r, no encoder offset): `tilt_radius_m` is the (calibrated or
/// nominal) radius.

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "mirrorcal/datasets/capture.hpp"
#include "mirrorcal/datasets/cell.hpp"
#include "mirrorcal/geometry/mirror.hpp"

namespace mirrorcal::pipeline {

/// Where a fused point came from.
enum class PointSource : std::uint8_t {
  kDirect = 0,          ///< a scan at commanded tilt 0 (the direct view)
  kViaMirror = 1,       ///< a tilted scan, ray through the nominal mirror rectangle (unreflected)
  kDirectInTilted = 2,  ///< a tilted scan, ray beside the mirror (seen directly)
  kSecondSensor = 3,    ///< the cell's fixed second sensor (T_world_base * T_base_sensor)
};

/// Short name of a source: "direct", "via_mirror", "direct_in_tilted", "second_sensor".
const char* PointSourceName(PointSource source);

/// A fused cloud in W with per-point provenance (index-aligned vectors).
struct FusedCloud {
  Points3 points;                   ///< 3 x N, world frame W, metres; finite points only
  std::vector<PointSource> source;  ///< per point
  std::vector<int> scan_index;      ///< per point: the scan in Capture::scans
  std::vector<int> point_index;     ///< per point: the column in that scan's points
  /// Points per source, indexed by static_cast<int>(PointSource).
  std::array<std::size_t, 4> counts{};
  /// Scans left out: of a sensor the cell does not know.
  int skipped_scans = 0;
};

/// Fuses every scan of `capture` into W.
///  - Main-sensor scans (sensor_id == cell.sensor.id) at commanded tilt 0: kDirect,
///    X_W = T_world_base * H_S(0, r) * p.
///  - Main-sensor scans at another tilt: a point is kViaMirror when the ray from the optical
///    centre of S(theta) to it crosses the *nominal* rectangle of mirror 0 before reaching it
///    (the classifier a real system has: it never knows the true mirror), and is then mapped
///    X_W = T_world_base * H_m(mirror) * H_S(theta, r) * p; otherwise kDirectInTilted with
///    X_W = T_world_base * H_S(theta, r) * p.
///  - Second-sensor scans (sensor_id == cell.second_sensor->sensor.id):
///    X_W = T_world_base * T_base_sensor * p.
/// Non-finite points are dropped; other sensors' scans are skipped and counted.
/// @param cell the cell (T_world_base, nominal mirror rectangle, second sensor)
/// @param capture scans in S(theta), metres
/// @param mirror the mirror plane in B used to unreflect (nominal or calibrated)
/// @param tilt_radius_m tilt radius r of H_S (metres)
/// @throws InputError if the cell has no mirror or the radius is not finite and >= 0
FusedCloud FuseToWorld(const datasets::CellConfig& cell, const datasets::Capture& capture,
                       const geometry::Plane& mirror, double tilt_radius_m);

/// Writes the fused cloud as a binary PLY coloured per source (datasets::WritePlyColored):
/// direct steel blue (70, 130, 180), via mirror orange (230, 110, 20), direct in a tilted scan
/// green (60, 180, 75), second sensor magenta (200, 60, 200). The header comment lists the
/// counts.
void WriteFusedPly(const std::string& path, const FusedCloud& cloud);

}  // namespace mirrorcal::pipeline
