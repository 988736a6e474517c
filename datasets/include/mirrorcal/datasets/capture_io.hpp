#pragma once
/// @file capture_io.hpp
/// The recorded-capture format: how real (or simulated) sensor data enters mirrorcal.
///
/// A capture is a directory holding a `capture.yaml` manifest and one cloud file per scan
/// (PCD or PLY); simulator ground truth, when present, lives in separate truth files that are
/// read only on request. The format is specified in docs/formats.md. Every malformed input is
/// rejected with mirrorcal::InputError whose source() is the offending file and whose field()
/// is the manifest key ("scans[2].tilt_deg") or cloud-header field ("WIDTH", "DATA", "points").
///
/// Units and frames: the files hold metres and degrees (tilt, joints); the in-memory Capture
/// holds metres and radians. Points are in the tilted sensor optical frame S(theta) (x right,
/// y down, z along the optical axis) of the scan's commanded tilt theta.

#include <cstdint>
#include <string>

#include <Eigen/Core>

#include "mirrorcal/datasets/capture.hpp"
#include "mirrorcal/geometry/types.hpp"

namespace mirrorcal::datasets {

/// Name and version written to / required in `capture.yaml`.
inline constexpr const char* kCaptureFormatName = "mirrorcal-capture";
inline constexpr int kCaptureFormatVersion = 1;
/// File name of the manifest inside a capture directory.
inline constexpr const char* kCaptureManifestName = "capture.yaml";

/// Options of LoadCapture().
struct LoadOptions {
  /// Also read the per-scan simulator truth files (`truth:` keys). Off by default so that
  /// calibration code never sees ground truth by accident. When on, every scan must have one.
  bool load_truth = false;
  /// Sanity check against clouds written in millimetres (metres). A scan whose median range
  /// |p| over finite points exceeds this is rejected. <= 0 disables the check.
  double max_median_range_m = 50.0;
  /// Unorganised clouds (height 1) hold no "no return" pixels, but writers that do not filter
  /// (Open3D's write_point_cloud, some drivers) leave NaN points in them. When true, such points
  /// are removed on load (the scan's width becomes the number kept), counted in
  /// Scan::nan_points_dropped and logged; when false they are rejected as an error. Organised
  /// clouds always keep NaN as "no return". +-inf is always rejected.
  bool drop_unorganised_nan = true;
  /// "" or "<field>: <reason>" for the first field out of range (geometry/error.hpp);
  /// LoadCapture throws it as InputError("<options>", field).
  std::string Validate() const;
};

/// Storage precision of PCD coordinates.
enum class PcdPrecision { kFloat32, kFloat64 };

/// Options of SaveCapture().
struct SaveOptions {
  /// Replace an existing non-empty capture directory. Even then, a non-empty directory that
  /// holds no `capture.yaml` is never replaced (it is not a capture).
  bool overwrite = false;
  /// float32 is what depth sensors deliver and what viewers expect; float64 makes save/load
  /// round trips exact.
  PcdPrecision precision = PcdPrecision::kFloat32;
  /// Write Capture::truth (when non-empty) as `scan_NNN.truth.pcd` files.
  bool write_truth = true;
  /// Same check as LoadOptions::max_median_range_m (metres), so a saved capture always loads.
  double max_median_range_m = 50.0;
  /// "" or "<field>: <reason>" for the first field out of range (geometry/error.hpp);
  /// SaveCapture throws it as InputError("<options>", field).
  std::string Validate() const;
};

/// Loads the capture in directory `dir`: parses and validates `capture.yaml`, reads every
/// cloud, converts degrees to radians, and (only if options.load_truth) the truth files.
/// NaN points of unorganised clouds are removed (options.drop_unorganised_nan; counted in
/// Scan::nan_points_dropped, truth filtered alike).
/// @param dir capture directory (containing capture.yaml)
/// @param options see LoadOptions
/// @return the capture; Capture::truth is empty unless options.load_truth
/// @throws InputError naming the file and field of the first problem found
Capture LoadCapture(const std::string& dir, const LoadOptions& options = {});

/// Writes `capture` as directory `dir` (clouds `scan_NNN.pcd`, PCD binary). Writes into a
/// temporary directory beside `dir` and renames it into place, so that a failure never leaves
/// a half-written capture and never damages an existing one. The capture is validated with
/// the same rules LoadCapture applies before anything is written.
/// @param capture scans in frame S(tilt), metres, radians
/// @param dir target directory; its parent must exist
/// @param options see SaveOptions
/// @throws InputError if the capture is invalid (source "<capture>"), if `dir` exists and is
///         not replaceable, or on I/O failure
void SaveCapture(const Capture& capture, const std::string& dir, const SaveOptions& options = {});

/// Content hash of a capture: FNV-1a 64 over the manifest bytes and, in scan order, each cloud
/// file's relative path and bytes. Truth files are not hashed (they never influence
/// calibration). Calibration files record it to identify their inputs.
/// @return "fnv1a64:" followed by 16 lowercase hex digits
/// @throws InputError if the manifest is invalid or a cloud file is missing
std::string HashCapture(const std::string& dir);

/// Reads a PCD (ascii, binary or binary_compressed) or PLY (ascii, binary_little_endian or
/// binary_big_endian) cloud, chosen by the
/// file extension (.pcd / .ply, case-insensitive). Extra fields/properties are ignored.
/// Non-finite points are returned as they are (NaN or inf); callers decide (LoadCapture
/// rejects inf always and NaN in unorganised clouds).
/// @param path cloud file
/// @param width receives WIDTH (PCD) or the vertex count (PLY); may be nullptr
/// @param height receives HEIGHT (PCD) or 1 (PLY); may be nullptr
/// @return 3 x N points, N = width * height, row-major for organised clouds
/// @throws InputError(path, field) on malformed or truncated files
Points3 ReadCloud(const std::string& path, int* width = nullptr, int* height = nullptr);

/// Writes a PCD v0.7 binary file with fields x y z (NaN points kept). Written atomically
/// (temporary file + rename).
/// @param path output file
/// @param points 3 x N, N == width * height
/// @param width organised width, or N with height 1
/// @param height organised height, or 1
/// @param precision float32 (default) or float64 coordinates
void WritePcdBinary(const std::string& path, const Points3& points, int width, int height,
                    PcdPrecision precision = PcdPrecision::kFloat32);

/// Writes a binary little-endian PLY with float x y z and uchar red green blue, for viewing
/// fused clouds coloured by source in CloudCompare or MeshLab. Non-finite points are dropped
/// (viewers do not cope with NaN vertices). Written atomically.
/// @param path output file
/// @param points 3 x N
/// @param colours 3 x N, rows red green blue
/// @param comment optional single-line comment written into the header
void WritePlyColored(const std::string& path, const Points3& points,
                     const Eigen::Matrix<std::uint8_t, 3, Eigen::Dynamic>& colours,
                     const std::string& comment = "");

/// Reads a truth file (PCD with fields label int32, via_mirror uint8, mirror_index int16;
/// docs/formats.md).
/// @param path truth file
/// @param width receives WIDTH; may be nullptr
/// @param height receives HEIGHT; may be nullptr
/// @throws InputError(path, field) on malformed files or out-of-range values
ScanTruth ReadTruth(const std::string& path, int* width = nullptr, int* height = nullptr);

/// Writes a truth file (PCD binary, fields label via_mirror mirror_index), atomically.
/// @param path output file
/// @param truth index-aligned with the scan's points; all three vectors of size width*height
/// @param width the scan's width
/// @param height the scan's height
void WriteTruth(const std::string& path, const ScanTruth& truth, int width, int height);

}  // namespace mirrorcal::datasets
