#include "mirrorcal/calib/sensing_backend.hpp"

#include <yaml-cpp/yaml.h>

#include <cmath>
#include <filesystem>
#include <limits>
#include <sstream>

#include "mirrorcal/datasets/capture_io.hpp"
#include "mirrorcal/datasets/file_io.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/datasets/simulated_calibration.hpp"
#include "mirrorcal/geometry/limits.hpp"

namespace mirrorcal::calib {
namespace {

constexpr const char* kIndexFormat = "mirrorcal-pose-index";
constexpr int kIndexVersion = 1;

std::string JointsDeg(const std::vector<double>& q) {
  std::ostringstream os;
  os.precision(4);
  os << "[";
  for (std::size_t k = 0; k < q.size(); ++k) os << (k ? ", " : "") << q[k] * kRadToDeg;
  os << "] deg";
  return os.str();
}

void CheckJoints(const std::vector<double>& q, const std::string& source) {
  if (q.size() != static_cast<std::size_t>(datasets::kRobotJoints))
    throw InputError(source, "joints_rad", "need 6 joint angles, got " + std::to_string(q.size()));
  for (double v : q)
    if (!std::isfinite(v)) throw InputError(source, "joints_rad", "must be finite");
}

}  // namespace

ScanPair SensingBackend::Sense(const std::vector<double>& joints_rad) {
  ScanPair pair = DoSense(joints_rad);
  ++captures_spent_;
  return pair;
}

// ---------------------------------------------------------------------------------------------
// SimulatorBackend

std::string SimulatorBackendOptions::Validate() const {
  if (decimation < 1) return "decimation: must be >= 1";
  if (num_threads < 0 || num_threads > kMaxThreads)
    return "num_threads: must be in [0, " + std::to_string(kMaxThreads) + "]";
  if (robot_index < 0) return "robot_index: must be >= 0";
  if (mirror_index < 0) return "mirror_index: must be >= 0";
  if (!std::isfinite(fixed_tilt_rad)) return "fixed_tilt_rad: must be finite";
  return "";
}

SimulatorBackend::SimulatorBackend(datasets::CellConfig cell, SimulatorBackendOptions options)
    : cell_(std::move(cell)), options_(options) {
  ThrowIfInvalid(options_.Validate());
  datasets::ValidateCell(cell_, "<cell>");
  if (options_.robot_index >= static_cast<int>(cell_.robots.size()))
    throw InputError("<options>", "robot_index",
                     "the cell has " + std::to_string(cell_.robots.size()) + " robot(s)");
  if (options_.mirror_index >= static_cast<int>(cell_.mirrors.size()))
    throw InputError("<options>", "mirror_index",
                     "the cell has " + std::to_string(cell_.mirrors.size()) + " mirror(s)");
  base_state_ = datasets::SceneState::FromCell(cell_);  // boxes placed once
}

std::string SimulatorBackend::name() const {
  return "simulator '" + cell_.name + "' (decimation " + std::to_string(options_.decimation) +
         ")";
}

ScanPair SimulatorBackend::DoSense(const std::vector<double>& joints_rad) {
  CheckJoints(joints_rad, "<joints>");
  datasets::SceneState state = base_state_;
  state.robots[options_.robot_index].joints_rad = joints_rad;
  double tilt = options_.fixed_tilt_rad;
  if (options_.tilt_policy == ReflectionTiltPolicy::kAuto)
    tilt = datasets::AutoReflectionTilts(cell_, state, 1, 0.0, options_.mirror_index).front();
  const datasets::Simulator sim(cell_, std::move(state));  // InputError outside the limits
  datasets::RenderOptions render;
  render.decimation = options_.decimation;
  render.noise = options_.noise;
  render.dropouts = options_.dropouts;
  render.num_threads = options_.num_threads;
  ScanPair pair;
  pair.joints_rad = joints_rad;
  pair.pixel_stride = options_.decimation;
  render.scan_index = 2 * scan_counter_;
  datasets::RenderedScan d = sim.Render(0.0, render);
  render.scan_index = 2 * scan_counter_ + 1;
  datasets::RenderedScan r = sim.Render(tilt, render);
  ++scan_counter_;
  pair.direct = std::move(d.scan);
  pair.reflection = std::move(r.scan);
  if (options_.keep_truth) {
    pair.direct_truth = std::move(d.truth);
    pair.reflection_truth = std::move(r.truth);
  }
  return pair;
}

// ---------------------------------------------------------------------------------------------
// RecordedBackend

RecordedBackend::RecordedBackend(const std::string& dir, const std::string& sensor_id,
                                 bool load_truth)
    : dir_(dir), sensor_id_(sensor_id), load_truth_(load_truth) {
  index_path_ = (std::filesystem::path(dir) / kPoseIndexName).string();
  const std::string text = datasets::ReadTextFile(index_path_, "pose index");
  datasets::CheckYamlKeys(text, index_path_);
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::Exception& e) {
    throw InputError(index_path_, "<yaml>", e.what());
  }
  try {
    if (!root.IsMap()) throw InputError(index_path_, "<root>", "must be a map");
    for (const auto& kv : root) {
      const std::string key = kv.first.as<std::string>();
      if (key != "format" && key != "version" && key != "tolerance_deg" && key != "poses")
        throw InputError(index_path_, key, "unknown key");
    }
    if (!root["format"] || root["format"].as<std::string>() != kIndexFormat)
      throw InputError(index_path_, "format", std::string("must be '") + kIndexFormat + "'");
    if (!root["version"] || root["version"].as<int>() != kIndexVersion)
      throw InputError(index_path_, "version", "must be " + std::to_string(kIndexVersion));
    if (root["tolerance_deg"]) {
      const double t = root["tolerance_deg"].as<double>();
      if (!std::isfinite(t) || t <= 0.0 || t > 10.0)
        throw InputError(index_path_, "tolerance_deg", "must be in (0, 10]");
      tolerance_rad_ = t * kDegToRad;
    }
    const YAML::Node poses = root["poses"];
    if (!poses || !poses.IsSequence() || poses.size() == 0)
      throw InputError(index_path_, "poses", "must be a non-empty list");
    for (std::size_t i = 0; i < poses.size(); ++i) {
      const std::string f = "poses[" + std::to_string(i) + "]";
      const YAML::Node p = poses[i];
      if (!p.IsMap()) throw InputError(index_path_, f, "must be a map");
      for (const auto& kv : p) {
        const std::string key = kv.first.as<std::string>();
        if (key != "joints_deg" && key != "capture")
          throw InputError(index_path_, f + "." + key, "unknown key");
      }
      if (!p["joints_deg"] || !p["joints_deg"].IsSequence() ||
          p["joints_deg"].size() != static_cast<std::size_t>(datasets::kRobotJoints))
        throw InputError(index_path_, f + ".joints_deg", "must be a list of 6 numbers");
      if (!p["capture"]) throw InputError(index_path_, f + ".capture", "missing");
      RecordedPose rp;
      for (std::size_t k = 0; k < p["joints_deg"].size(); ++k) {
        const double v = p["joints_deg"][k].as<double>();
        if (!std::isfinite(v))
          throw InputError(index_path_, f + ".joints_deg[" + std::to_string(k) + "]",
                           "must be finite");
        rp.joints_rad.push_back(v * kDegToRad);
      }
      rp.capture_dir = p["capture"].as<std::string>();
      if (rp.capture_dir.empty()) throw InputError(index_path_, f + ".capture", "empty");
      poses_.push_back(std::move(rp));
    }
  } catch (const YAML::Exception& e) {
    throw InputError(index_path_, "<yaml>", e.what());
  }
}

std::string RecordedBackend::name() const { return "recorded '" + dir_ + "'"; }

void RecordedBackend::WriteIndex(const std::string& dir, const std::vector<RecordedPose>& poses,
                                 double tolerance_rad) {
  const std::string path = (std::filesystem::path(dir) / kPoseIndexName).string();
  YAML::Emitter out;
  out << YAML::BeginMap << YAML::Key << "format" << YAML::Value << kIndexFormat << YAML::Key
      << "version" << YAML::Value << kIndexVersion << YAML::Key << "tolerance_deg"
      << YAML::Value << tolerance_rad * kRadToDeg << YAML::Key << "poses" << YAML::Value
      << YAML::BeginSeq;
  for (const RecordedPose& p : poses) {
    out << YAML::BeginMap << YAML::Key << "joints_deg" << YAML::Value << YAML::Flow
        << YAML::BeginSeq;
    for (double q : p.joints_rad) out << q * kRadToDeg;
    out << YAML::EndSeq << YAML::Key << "capture" << YAML::Value << p.capture_dir
        << YAML::EndMap;
  }
  out << YAML::EndSeq << YAML::EndMap;
  datasets::WriteFileAtomically(path, std::string(out.c_str()) + "\n");
}

ScanPair RecordedBackend::DoSense(const std::vector<double>& joints_rad) {
  CheckJoints(joints_rad, index_path_);
  int best = -1;
  double best_err = std::numeric_limits<double>::infinity();
  for (std::size_t i = 0; i < poses_.size(); ++i) {
    double err = 0.0;
    for (int k = 0; k < datasets::kRobotJoints; ++k)
      err = std::max(err, std::abs(poses_[i].joints_rad[k] - joints_rad[k]));
    if (err <= tolerance_rad_ && err < best_err) {
      best = static_cast<int>(i);
      best_err = err;
    }
  }
  if (best < 0)
    throw InputError(index_path_, "poses",
                     "no capture recorded for joints " + JointsDeg(joints_rad) + " (tolerance " +
                         std::to_string(tolerance_rad_ * kRadToDeg) + " deg)");
  const std::string cap_dir =
      (std::filesystem::path(dir_) / poses_[best].capture_dir).string();
  datasets::LoadOptions lo;
  lo.load_truth = load_truth_;
  const datasets::Capture cap = datasets::LoadCapture(cap_dir, lo);
  int i_direct = -1, i_reflect = -1;
  for (std::size_t i = 0; i < cap.scans.size(); ++i) {
    if (cap.scans[i].sensor_id != sensor_id_) continue;
    if (std::abs(cap.scans[i].tilt_rad) < 1e-12) {
      if (i_direct < 0) i_direct = static_cast<int>(i);
    } else if (i_reflect < 0) {
      i_reflect = static_cast<int>(i);
    }
  }
  const std::string manifest = (std::filesystem::path(cap_dir) / "capture.yaml").string();
  if (i_direct < 0)
    throw InputError(manifest, "scans", "no direct scan (tilt 0) of sensor '" + sensor_id_ + "'");
  if (i_reflect < 0)
    throw InputError(manifest, "scans",
                     "no reflection scan (tilt != 0) of sensor '" + sensor_id_ + "'");
  ScanPair pair;
  pair.joints_rad = poses_[best].joints_rad;
  pair.direct = cap.scans[i_direct];
  pair.reflection = cap.scans[i_reflect];
  if (!cap.truth.empty()) {
    pair.direct_truth = cap.truth[i_direct];
    pair.reflection_truth = cap.truth[i_reflect];
  }
  return pair;
}

}  // namespace mirrorcal::calib
