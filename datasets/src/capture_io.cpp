// The capture as a whole: LoadCapture reads and checks the manifest, every cloud and (on
// request) the truth files; SaveCapture validates with the same rules and writes a capture
// directory atomically. The file formats live in capture_io/ (manifest, PCD, PLY, hash).
#include "mirrorcal/datasets/capture_io.hpp"

#include <cmath>
#include <filesystem>
#include <set>
#include <string>
#include <system_error>
#include <utility>
#include <vector>

#include "capture_io/common.hpp"
#include "file_io_internal.hpp"
#include "mirrorcal/datasets/file_io.hpp"
#include "capture_io/manifest.hpp"
#include "mirrorcal/geometry/error.hpp"

namespace mirrorcal::datasets {

namespace fs = std::filesystem;

using internal::Fail;
using internal::Indexed;
using internal::IsPly;
using internal::kMaxTiltDeg;
using internal::kPi;
using internal::Manifest;
using internal::ManifestPath;
using internal::ManifestRobot;
using internal::ManifestScan;
using internal::ScanFileName;
using internal::UniqueSuffix;
using internal::ValidatePoints;

namespace {

void ValidateTruthValues(const std::string& source, const std::string& field, const ScanTruth& t) {
  for (std::size_t i = 0; i < t.label.size(); ++i) {
    if (t.label[i] < -1)
      Fail(source, field.empty() ? "label" : field + ".label",
           "value " + std::to_string(t.label[i]) + " < -1 at index " + std::to_string(i));
  }
  for (std::size_t i = 0; i < t.via_mirror.size(); ++i) {
    if (t.via_mirror[i] > 1)
      Fail(source, field.empty() ? "via_mirror" : field + ".via_mirror",
           "value " + std::to_string(t.via_mirror[i]) + " is not 0 or 1 at index " +
               std::to_string(i));
  }
  for (std::size_t i = 0; i < t.mirror_index.size(); ++i) {
    if (t.mirror_index[i] < -1)
      Fail(source, field.empty() ? "mirror_index" : field + ".mirror_index",
           "value " + std::to_string(t.mirror_index[i]) + " < -1 at index " + std::to_string(i));
  }
}

void ValidateForSave(const Capture& c, const SaveOptions& o) {
  const std::string src = "<capture>";
  if (c.scans.empty()) Fail(src, "scans", "capture has no scans");
  const bool with_truth = o.write_truth && !c.truth.empty();
  if (with_truth && c.truth.size() != c.scans.size()) {
    Fail(src, "truth",
         "has " + std::to_string(c.truth.size()) + " entries for " +
             std::to_string(c.scans.size()) + " scans");
  }
  for (std::size_t i = 0; i < c.scans.size(); ++i) {
    const Scan& s = c.scans[i];
    const std::string f = Indexed("scans", i);
    if (s.sensor_id.empty()) Fail(src, f + ".sensor_id", "must not be empty");
    if (!std::isfinite(s.tilt_rad) || std::abs(s.tilt_rad * 180.0 / kPi) > kMaxTiltDeg) {
      Fail(src, f + ".tilt_rad", "must be finite and within [-pi/2, pi/2]");
    }
    if (!std::isfinite(s.timestamp_s)) Fail(src, f + ".timestamp_s", "must be finite");
    if (s.width < 1 || s.height < 1) Fail(src, f + ".width", "width and height must be >= 1");
    if (s.points.cols() != static_cast<Eigen::Index>(s.width) * s.height) {
      Fail(src, f + ".points",
           "has " + std::to_string(s.points.cols()) + " points, width * height = " +
               std::to_string(static_cast<long>(s.width) * s.height));
    }
    std::set<std::string> ids;
    for (std::size_t r = 0; r < s.robots.size(); ++r) {
      const std::string fr = f + Indexed(".robots", r);
      if (s.robots[r].robot_id.empty()) Fail(src, fr + ".robot_id", "must not be empty");
      if (!ids.insert(s.robots[r].robot_id).second)
        Fail(src, fr + ".robot_id", "duplicate robot id");
      for (std::size_t k = 0; k < s.robots[r].joints_rad.size(); ++k) {
        if (!std::isfinite(s.robots[r].joints_rad[k])) {
          Fail(src, fr + Indexed(".joints_rad", k), "must be finite");
        }
      }
    }
    ValidatePoints(src, f + ".points", s.points, s.height, o.max_median_range_m);
    if (with_truth) {
      const ScanTruth& t = c.truth[i];
      const auto n = static_cast<std::size_t>(s.points.cols());
      if (t.label.size() != n || t.via_mirror.size() != n || t.mirror_index.size() != n) {
        Fail(src, Indexed("truth", i),
             "label/via_mirror/mirror_index must each have one entry per point");
      }
      ValidateTruthValues(src, Indexed("truth", i), t);
    }
  }
}

}  // namespace

std::string LoadOptions::Validate() const {
  if (std::isnan(max_median_range_m)) return "max_median_range_m: must not be NaN";
  return "";
}

std::string SaveOptions::Validate() const {
  if (std::isnan(max_median_range_m)) return "max_median_range_m: must not be NaN";
  return "";
}

Points3 ReadCloud(const std::string& path, int* width, int* height) {
  if (const std::string why = NotRegularFileReason(path); !why.empty())
    Fail(path, "<file>", "cloud file " + why);
  const std::string ext = internal::Lower(fs::path(path).extension().string());
  if (ext == ".pcd") return internal::ReadPcd(path, width, height);
  if (ext == ".ply") return internal::ReadPly(path, width, height);
  Fail(path, "<file>", "unknown cloud file extension '" + ext + "' (expected .pcd or .ply)");
}

Capture LoadCapture(const std::string& dir, const LoadOptions& options) {
  ThrowIfInvalid(options.Validate());
  const Manifest m = internal::ParseManifest(dir);
  const std::string src = ManifestPath(dir);
  Capture c;
  c.cell_name = m.cell;
  for (std::size_t i = 0; i < m.scans.size(); ++i) {
    const ManifestScan& ms = m.scans[i];
    const std::string f = Indexed("scans", i);
    const std::string cloud_path = (fs::path(dir) / ms.cloud).string();
    if (const std::string why = NotRegularFileReason(cloud_path); !why.empty())
      Fail(src, f + ".cloud", "cloud file '" + cloud_path + "' " + why);
    Scan s;
    s.sensor_id = ms.sensor_id;
    s.tilt_rad = ms.tilt_deg * kPi / 180.0;
    s.timestamp_s = ms.timestamp_s;
    for (const ManifestRobot& r : ms.robots) {
      RobotJoints j;
      j.robot_id = r.id;
      for (double d : r.joints_deg) j.joints_rad.push_back(d * kPi / 180.0);
      s.robots.push_back(std::move(j));
    }
    int w = 0, h = 0;
    s.points = ReadCloud(cloud_path, &w, &h);
    const long declared = static_cast<long>(ms.width) * ms.height;
    if (IsPly(cloud_path)) {
      // PLY has no image dimensions: the manifest supplies them (row-major vertex order).
      if (s.points.cols() != declared) {
        Fail(src, f + ".width",
             "width * height = " + std::to_string(declared) + " but '" + cloud_path + "' has " +
                 std::to_string(s.points.cols()) + " vertices");
      }
    } else if (w != ms.width || h != ms.height) {
      Fail(src, w != ms.width ? f + ".width" : f + ".height",
           "manifest says " + std::to_string(ms.width) + " x " + std::to_string(ms.height) +
               " but '" + cloud_path + "' has WIDTH " + std::to_string(w) + " HEIGHT " +
               std::to_string(h));
    }
    s.width = ms.width;
    s.height = ms.height;
    // Unorganised clouds with NaN points (writers that do not filter them): dropped, counted.
    std::vector<std::size_t> kept;
    if (s.height == 1 && options.drop_unorganised_nan) {
      s.nan_points_dropped = internal::DropNanPoints(&s.points, &kept);
      s.width = static_cast<int>(s.points.cols());
      if (s.nan_points_dropped > 0) {
        Log(LogLevel::kInfo, "LoadCapture: " + cloud_path + ": dropped " +
                                 std::to_string(s.nan_points_dropped) + " NaN points of " +
                                 std::to_string(declared) + " (unorganised cloud)");
      }
    }
    ValidatePoints(cloud_path, "points", s.points, s.height, options.max_median_range_m);
    if (options.load_truth) {
      if (ms.truth.empty()) {
        Fail(src, f + ".truth",
             "missing; LoadOptions::load_truth needs a truth file for every scan");
      }
      const std::string truth_path = (fs::path(dir) / ms.truth).string();
      if (const std::string why = NotRegularFileReason(truth_path); !why.empty())
        Fail(src, f + ".truth", "truth file '" + truth_path + "' " + why);
      int tw = 0, th = 0;
      ScanTruth t = ReadTruth(truth_path, &tw, &th);
      if (static_cast<long>(tw) * th != declared || (!IsPly(cloud_path) && (tw != w || th != h))) {
        Fail(src, f + ".truth",
             "'" + truth_path + "' is " + std::to_string(tw) + " x " + std::to_string(th) +
                 ", the scan " + std::to_string(ms.width) + " x " + std::to_string(ms.height));
      }
      if (s.nan_points_dropped > 0) {  // keep the truth index-aligned with the points kept
        ScanTruth k;
        for (std::size_t j : kept) {
          k.label.push_back(t.label[j]);
          k.via_mirror.push_back(t.via_mirror[j]);
          k.mirror_index.push_back(t.mirror_index[j]);
        }
        t = std::move(k);
      }
      c.truth.push_back(std::move(t));
    }
    c.scans.push_back(std::move(s));
  }
  return c;
}

void SaveCapture(const Capture& capture, const std::string& dir, const SaveOptions& options) {
  ThrowIfInvalid(options.Validate());
  ValidateForSave(capture, options);
  fs::path target = fs::path(dir).lexically_normal();
  if (target.filename().empty()) target = target.parent_path();  // trailing slash
  if (target.empty()) Fail(dir, "<dir>", "empty target directory");
  const fs::path parent = target.has_parent_path() ? target.parent_path() : fs::path(".");
  const std::string name = target.filename().string();
  std::error_code ec;
  if (!fs::is_directory(parent, ec))
    Fail(dir, "<dir>", "parent directory '" + parent.string() + "' does not exist");
  const bool exists = fs::exists(target, ec);
  if (exists) {
    if (!fs::is_directory(target, ec)) Fail(dir, "<dir>", "exists and is not a directory");
    if (!fs::is_empty(target, ec)) {
      if (!options.overwrite) {
        Fail(dir, "<dir>", "exists and is not empty; set SaveOptions::overwrite to replace it");
      }
      if (!fs::is_regular_file(target / kCaptureManifestName, ec)) {
        Fail(dir, "<dir>", "is not empty and holds no capture.yaml; refusing to replace it");
      }
    }
  }

  const bool with_truth = options.write_truth && !capture.truth.empty();
  // Temporary directories of savers killed before their rename (never ".old-": after a kill
  // between the two renames that is the only copy of the previous capture).
  internal::RemoveStaleTemporaries(parent.string(), "." + name + ".tmp-");
  const fs::path tmp = parent / ("." + name + ".tmp-" + UniqueSuffix());
  if (!fs::create_directory(tmp, ec) || ec) {
    Fail(dir, "<dir>", "cannot create temporary directory '" + tmp.string() + "': " + ec.message());
  }
  try {
    for (std::size_t i = 0; i < capture.scans.size(); ++i) {
      const Scan& s = capture.scans[i];
      WritePcdBinary((tmp / ScanFileName(i, ".pcd")).string(), s.points, s.width, s.height,
                     options.precision);
      if (with_truth) {
        WriteTruth((tmp / ScanFileName(i, ".truth.pcd")).string(), capture.truth[i], s.width,
                   s.height);
      }
    }
    WriteFileAtomically((tmp / kCaptureManifestName).string(),
                              internal::ManifestText(capture, with_truth));
  } catch (...) {
    fs::remove_all(tmp, ec);
    throw;
  }

  // Commit. POSIX rename cannot replace a non-empty directory, so an existing capture is first
  // moved aside and restored if the second rename fails; it is deleted only after success.
  fs::path old;
  if (exists) {
    old = parent / ("." + name + ".old-" + UniqueSuffix());
    fs::rename(target, old, ec);
    if (ec) {
      std::error_code ec2;
      fs::remove_all(tmp, ec2);
      Fail(dir, "<dir>", "cannot move existing directory aside: " + ec.message());
    }
  }
  fs::rename(tmp, target, ec);
  if (ec) {
    std::error_code ec2;
    if (!old.empty()) fs::rename(old, target, ec2);
    fs::remove_all(tmp, ec2);
    Fail(dir, "<dir>", "cannot rename temporary capture into place: " + ec.message());
  }
  if (!old.empty()) fs::remove_all(old, ec);
}

}  // namespace mirrorcal::datasets
