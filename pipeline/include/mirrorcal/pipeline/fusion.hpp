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

/// The frame a fused cloud is expressed in (docs/conventions.md).
enum class FusionFrame : std::uint8_t {
  kBase = 0,   ///< B: the main sensor's optical frame at zero tilt
  kWorld = 1,  ///< W: the cell's world frame, X_W = T_world_base * X_B
};

/// "base" or "world".
const char* FusionFrameName(FusionFrame frame);
/// Parses "base" / "world"; throws InputError("<cli>", field) otherwise.
FusionFrame ParseFusionFrame(const std::string& text, const std::string& field);

/// A fused cloud with per-point provenance (index-aligned vectors).
struct FusedCloud {
  Points3 points;                   ///< 3 x N, metres, in `frame`; finite points only
  FusionFrame frame = FusionFrame::kWorld;
  /// The cell mirror whose calibrated plane unreflected the kViaMirror points.
  int mirror_index = 0;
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

/// Options of FuseCapture().
struct FusionOptions {
  /// Output frame: B or W.
  FusionFrame frame = FusionFrame::kWorld;
  /// The cell mirror the plane belongs to: its nominal rectangle decides which rays of a
  /// tilted scan went via the mirror (index into CellConfig::mirrors).
  int mirror_index = 0;
  /// Tilt encoder zero offset (radians): a scan commanded to theta was taken at the physical
  /// angle theta + offset (the calibration file's tilt_unit.encoder_zero_offset_rad).
  double encoder_zero_offset_rad = 0.0;
  /// "" or "<field>: <reason>" for the first field out of range (geometry/error.hpp).
  std::string Validate() const;
};

/// Applies a calibration to a capture: FuseToWorld generalised to any mirror of the cell, an
/// encoder offset and the choice of frame. With phi = theta + encoder_zero_offset_rad and
/// T_out_base = T_world_base (kWorld) or I (kBase):
///  - main-sensor scans at commanded tilt 0: kDirect, X = T_out_base H_S(phi, r) p;
///  - other main-sensor scans, ray via the nominal rectangle of mirror `mirror_index`:
///    kViaMirror, X = T_out_base H_m H_S(phi, r) p (the virtual point unreflected, Eq. (1) of
///    the paper); otherwise kDirectInTilted, X = T_out_base H_S(phi, r) p;
///  - second-sensor scans: kSecondSensor, X = T_out_base T_base_sensor p.
/// Non-finite points are dropped; scans of other sensors are skipped and counted.
/// @throws InputError if options are invalid, the cell lacks the mirror, or the plane/radius
///         are not finite
FusedCloud FuseCapture(const datasets::CellConfig& cell, const datasets::Capture& capture,
                       const geometry::Plane& mirror, double tilt_radius_m,
                       const FusionOptions& options);

/// Writes a fused cloud with its provenance as per-point fields, PLY (binary little-endian) or
/// PCD (binary) by the extension of `path` (.ply / .pcd, case-insensitive), atomically:
/// float32 x y z; colour (PLY uchar red green blue, PCD packed `rgb` as PCL writes it, SIZE 4
/// TYPE F), coloured as WriteFusedPly; uint8 `source` (PointSource: 0 direct, 1 via mirror,
/// 2 direct in a tilted scan, 3 second sensor); int16 `mirror` (the mirror index for source 1,
/// else -1); int32 `scan` (index in Capture::scans). Both files read back with
/// datasets::ReadCloud (the extra fields are skipped). docs/formats.md, "Applied clouds".
/// @throws InputError(path, "<file>") for another extension or on I/O failure
void WriteFusedCloud(const std::string& path, const FusedCloud& cloud);

/// Writes the fused cloud as a binary PLY coloured per source (datasets::WritePlyColored):
/// direct steel blue (70, 130, 180), via mirror orange (230, 110, 20), direct in a tilted scan
/// green (60, 180, 75), second sensor magenta (200, 60, 200). The header comment lists the
/// counts.
void WriteFusedPly(const std::string& path, const FusedCloud& cloud);

}  // namespace mirrorcal::pipeline
