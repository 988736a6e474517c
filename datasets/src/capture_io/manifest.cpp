// capture.yaml: parsed and validated (every bad key is an InputError naming it), and written.
#include "manifest.hpp"

#include <yaml-cpp/yaml.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <map>
#include <set>
#include <sstream>
#include <string>

#include "common.hpp"
#include "mirrorcal/datasets/capture_io.hpp"
#include "mirrorcal/datasets/file_io.hpp"

namespace mirrorcal::datasets::internal {

namespace fs = std::filesystem;

namespace {

// Keys starting with "x_" are free for writers' own metadata; any other unknown key is an error
// (a typo such as "tilt" for "tilt_deg" must not be ignored silently).
void CheckKeys(const YAML::Node& map, const std::set<std::string>& known, const std::string& src,
               const std::string& prefix) {
  for (const auto& kv : map) {
    std::string key;
    try {
      key = kv.first.as<std::string>();
    } catch (const YAML::Exception&) {
      Fail(src, prefix.empty() ? "<key>" : prefix, "non-scalar key");
    }
    if (known.count(key) == 0 && key.rfind("x_", 0) != 0) {
      std::string list;
      for (const auto& k : known) list += (list.empty() ? "" : ", ") + k;
      Fail(src, prefix.empty() ? key : prefix + "." + key,
           "unknown key (known: " + list + "; use an 'x_' prefix for custom metadata)");
    }
  }
}

YAML::Node Require(const YAML::Node& map, const std::string& key, const std::string& src,
                   const std::string& field) {
  const YAML::Node n = map[key];
  if (!n.IsDefined() || n.IsNull()) Fail(src, field, "required field is missing");
  return n;
}

std::string AsString(const YAML::Node& n, const std::string& src, const std::string& field) {
  if (!n.IsScalar()) Fail(src, field, "expected a string");
  return n.as<std::string>();
}

double AsFiniteDouble(const YAML::Node& n, const std::string& src, const std::string& field) {
  if (!n.IsScalar()) Fail(src, field, "expected a number");
  double v = 0.0;
  try {
    v = n.as<double>();
  } catch (const YAML::Exception&) {
    Fail(src, field, "expected a number, got '" + n.Scalar() + "'");
  }
  if (!std::isfinite(v)) Fail(src, field, "must be finite, got '" + n.Scalar() + "'");
  return v;
}

int AsInt(const YAML::Node& n, const std::string& src, const std::string& field) {
  if (!n.IsScalar()) Fail(src, field, "expected an integer");
  try {
    return n.as<int>();
  } catch (const YAML::Exception&) {
    Fail(src, field, "expected an integer, got '" + n.Scalar() + "'");
  }
}

// Relative path inside the capture directory: neither absolute nor escaping via "..".
std::string CheckRelativePath(const std::string& p, const std::string& src,
                              const std::string& field) {
  if (p.empty()) Fail(src, field, "empty path");
  const fs::path fp(p);
  if (fp.is_absolute()) Fail(src, field, "'" + p + "' must be relative to the capture directory");
  for (const auto& part : fp.lexically_normal()) {
    if (part == "..") Fail(src, field, "'" + p + "' must not leave the capture directory");
  }
  return fp.lexically_normal().generic_string();
}

// The relative path `rel` (already free of ".." and absolute parts) must also stay inside the
// capture after symbolic links are followed: a link in the capture must not make mirrorcal read
// (and quote in its messages) a file elsewhere. Paths that do not exist are left to the
// callers' "does not exist".
void CheckInsideCapture(const std::string& dir, const std::string& rel, const std::string& src,
                        const std::string& field) {
  std::error_code ec;
  const fs::path root = fs::canonical(dir, ec);
  if (ec) return;
  const fs::path target = fs::weakly_canonical(root / rel, ec);
  if (ec) return;
  const fs::path inside = target.lexically_relative(root);
  if (inside.empty() || *inside.begin() == "..")
    Fail(src, field,
         "'" + rel + "' leads out of the capture directory through a symbolic link; clouds must "
         "be inside the capture");
}

std::string Quote(const std::string& s) {
  std::string out = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\') {
      out += '\\';
      out += c;
    } else if (static_cast<unsigned char>(c) < 0x20) {
      char buf[8];
      std::snprintf(buf, sizeof(buf), "\\x%02x", static_cast<unsigned char>(c));
      out += buf;
    } else {
      out += c;
    }
  }
  return out + "\"";
}

}  // namespace

std::string ManifestPath(const std::string& dir) {
  return (fs::path(dir) / kCaptureManifestName).string();
}

Manifest ParseManifest(const std::string& dir) {
  const std::string src = ManifestPath(dir);
  if (const std::string why = NotRegularFileReason(src); why == "does not exist") {
    Fail(src, "<file>", "capture manifest not found (is '" + dir + "' a capture directory?)");
  }
  const std::string text = ReadTextFile(src, "capture manifest");
  CheckYamlKeys(text, src);  // duplicate and non-scalar keys
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::Exception& e) {
    Fail(src, "<yaml>", std::string("YAML syntax error: ") + e.what());
  }
  if (!root.IsMap()) Fail(src, "<root>", "manifest must be a YAML mapping");
  CheckKeys(root, {"format", "version", "cell", "units", "frame", "scans"}, src, "");

  const std::string format = AsString(Require(root, "format", src, "format"), src, "format");
  if (format != kCaptureFormatName) {
    Fail(src, "format", "unknown format '" + format + "' (expected '" + kCaptureFormatName + "')");
  }
  const int version = AsInt(Require(root, "version", src, "version"), src, "version");
  if (version != kCaptureFormatVersion) {
    Fail(src, "version",
         "unsupported version " + std::to_string(version) + " (this build reads " +
             std::to_string(kCaptureFormatVersion) + ")");
  }
  const std::string units = AsString(Require(root, "units", src, "units"), src, "units");
  if (units != "m") {
    Fail(src, "units",
         "units '" + units +
             "' are not supported: clouds must be in metres "
             "('units: m'); convert millimetres by dividing by 1000");
  }
  const std::string frame = AsString(Require(root, "frame", src, "frame"), src, "frame");
  if (frame != "tilted_sensor") {
    Fail(src, "frame",
         "frame '" + frame +
             "' is not supported: points must be in the tilted "
             "sensor frame S(theta) ('frame: tilted_sensor')");
  }
  Manifest m;
  m.cell = AsString(Require(root, "cell", src, "cell"), src, "cell");

  const YAML::Node scans = Require(root, "scans", src, "scans");
  if (!scans.IsSequence()) Fail(src, "scans", "expected a list of scans");
  if (scans.size() == 0) Fail(src, "scans", "capture has no scans");
  std::map<std::string, std::string> used_paths;  // normalised path -> field that used it
  auto claim = [&](const std::string& path, const std::string& field) {
    const auto [it, fresh] = used_paths.emplace(path, field);
    if (!fresh) Fail(src, field, "'" + path + "' is already used by " + it->second);
  };
  for (std::size_t i = 0; i < scans.size(); ++i) {
    const std::string f = Indexed("scans", i);
    const YAML::Node s = scans[i];
    if (!s.IsMap()) Fail(src, f, "expected a mapping");
    CheckKeys(s,
              {"cloud", "truth", "tilt_deg", "timestamp", "sensor_id", "robots", "width", "height"},
              src, f);
    ManifestScan ms;
    ms.cloud = CheckRelativePath(
        AsString(Require(s, "cloud", src, f + ".cloud"), src, f + ".cloud"), src, f + ".cloud");
    CheckInsideCapture(dir, ms.cloud, src, f + ".cloud");
    claim(ms.cloud, f + ".cloud");
    if (s["truth"].IsDefined() && !s["truth"].IsNull()) {
      ms.truth = CheckRelativePath(AsString(s["truth"], src, f + ".truth"), src, f + ".truth");
      CheckInsideCapture(dir, ms.truth, src, f + ".truth");
      claim(ms.truth, f + ".truth");
    }
    ms.tilt_deg =
        AsFiniteDouble(Require(s, "tilt_deg", src, f + ".tilt_deg"), src, f + ".tilt_deg");
    if (std::abs(ms.tilt_deg) > kMaxTiltDeg) {
      Fail(src, f + ".tilt_deg",
           "tilt " + FormatDouble(ms.tilt_deg) +
               " deg is outside [-90, 90] "
               "(degrees expected, not radians or encoder counts?)");
    }
    ms.timestamp_s =
        AsFiniteDouble(Require(s, "timestamp", src, f + ".timestamp"), src, f + ".timestamp");
    if (s["sensor_id"].IsDefined()) {
      ms.sensor_id = AsString(s["sensor_id"], src, f + ".sensor_id");
      if (ms.sensor_id.empty()) Fail(src, f + ".sensor_id", "must not be empty");
    }
    ms.width = AsInt(Require(s, "width", src, f + ".width"), src, f + ".width");
    ms.height = AsInt(Require(s, "height", src, f + ".height"), src, f + ".height");
    if (ms.width < 1) Fail(src, f + ".width", "must be >= 1");
    if (ms.height < 1) Fail(src, f + ".height", "must be >= 1");
    if (ms.width > std::numeric_limits<int>::max() / ms.height)
      Fail(src, f + ".width", "width * height too large");
    const YAML::Node robots = s["robots"];
    if (robots.IsDefined() && !robots.IsNull()) {
      if (!robots.IsSequence()) Fail(src, f + ".robots", "expected a list of {id, joints_deg}");
      std::set<std::string> ids;
      for (std::size_t r = 0; r < robots.size(); ++r) {
        const std::string fr = f + Indexed(".robots", r);
        const YAML::Node rn = robots[r];
        if (!rn.IsMap()) Fail(src, fr, "expected a mapping {id, joints_deg}");
        CheckKeys(rn, {"id", "joints_deg"}, src, fr);
        ManifestRobot mr;
        mr.id = AsString(Require(rn, "id", src, fr + ".id"), src, fr + ".id");
        if (mr.id.empty()) Fail(src, fr + ".id", "must not be empty");
        if (!ids.insert(mr.id).second) Fail(src, fr + ".id", "duplicate robot id '" + mr.id + "'");
        const YAML::Node j = Require(rn, "joints_deg", src, fr + ".joints_deg");
        if (!j.IsSequence()) Fail(src, fr + ".joints_deg", "expected a list of numbers (degrees)");
        for (std::size_t k = 0; k < j.size(); ++k) {
          mr.joints_deg.push_back(AsFiniteDouble(j[k], src, fr + Indexed(".joints_deg", k)));
        }
        ms.robots.push_back(std::move(mr));
      }
    }
    m.scans.push_back(std::move(ms));
  }
  return m;
}

std::string ManifestText(const Capture& c, bool with_truth) {
  std::ostringstream m;
  m << "# mirrorcal capture manifest (docs/formats.md). Points: frame S(theta), metres.\n"
    << "format: " << kCaptureFormatName << "\n"
    << "version: " << kCaptureFormatVersion << "\n"
    << "cell: " << Quote(c.cell_name) << "\n"
    << "units: m\n"
    << "frame: tilted_sensor\n"
    << "scans:\n";
  for (std::size_t i = 0; i < c.scans.size(); ++i) {
    const Scan& s = c.scans[i];
    m << "  - cloud: " << ScanFileName(i, ".pcd") << "\n";
    if (with_truth) m << "    truth: " << ScanFileName(i, ".truth.pcd") << "\n";
    m << "    tilt_deg: " << FormatDouble(s.tilt_rad * 180.0 / kPi) << "\n"
      << "    timestamp: " << FormatDouble(s.timestamp_s) << "\n"
      << "    sensor_id: " << Quote(s.sensor_id) << "\n"
      << "    width: " << s.width << "\n"
      << "    height: " << s.height << "\n";
    if (s.robots.empty()) {
      m << "    robots: []\n";
      continue;
    }
    m << "    robots:\n";
    for (const RobotJoints& r : s.robots) {
      m << "      - id: " << Quote(r.robot_id) << "\n        joints_deg: [";
      for (std::size_t k = 0; k < r.joints_rad.size(); ++k) {
        m << (k ? ", " : "") << FormatDouble(r.joints_rad[k] * 180.0 / kPi);
      }
      m << "]\n";
    }
  }
  return m.str();
}

std::string ScanFileName(std::size_t i, const char* suffix) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), "scan_%03zu%s", i, suffix);
  return buf;
}

}  // namespace mirrorcal::datasets::internal
