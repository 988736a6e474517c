#pragma once
// Helpers shared by the study's plan, run and I/O files (not installed).
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <optional>
#include <sstream>
#include <thread>

#include "mirrorcal/datasets/simulator.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/parallel.hpp"
#include "mirrorcal/geometry/metrics.hpp"
#include "mirrorcal/datasets/simulated_calibration.hpp"
#include "mirrorcal/calib/capture_problem.hpp"
#include "mirrorcal/datasets/eval_set.hpp"
#include "mirrorcal/calib/sensing_backend.hpp"
#include "mirrorcal/datasets/random.hpp"
#include "mirrorcal/studies/study.hpp"

namespace mirrorcal::studies::internal {


constexpr const char* kOpt = "<options>";

// Counter-based hashing (SplitMix64 finaliser, Steele, Lea, Flood 2014) over FNV-1a of names:
// a run's seeds are pure functions of the study seed and the run's parameters.
using datasets::Mix64;
inline std::uint64_t Key(std::uint64_t a, std::uint64_t b) { return datasets::HashCombine(a, b); }
inline std::uint64_t Fnv1a(const std::string& s) {
  datasets::Fnv1a64 h;
  h.Update(s);
  return h.h;
}
// Joints and angles enter the hash quantised (micro-radians, milli-degrees), so a pose read
// back from its printed form hashes the same.
inline std::uint64_t Quantised(double v, double scale) {
  return static_cast<std::uint64_t>(static_cast<std::int64_t>(std::llround(v * scale)));
}

inline std::string Fmt(double v, int decimals) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", decimals, v);
  return buf;
}
inline std::string Exact(double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}
// Rounds to what Fmt(v, decimals) prints, so that records survive a write/read unchanged.
inline double Round(double v, int decimals) {
  if (!std::isfinite(v)) return v;
  return std::strtod(Fmt(v, decimals).c_str(), nullptr);
}

inline std::string Join(const std::vector<std::string>& v, char sep) {
  std::string s;
  for (std::size_t i = 0; i < v.size(); ++i) s += (i ? std::string(1, sep) : "") + v[i];
  return s;
}
inline std::vector<std::string> Split(const std::string& s, char sep) {
  std::vector<std::string> out;
  if (s.empty()) return out;
  std::string cur;
  for (char c : s) {
    if (c == sep) {
      out.push_back(cur);
      cur.clear();
    } else {
      cur += c;
    }
  }
  out.push_back(cur);
  return out;
}
inline std::string JointsDeg(const std::vector<double>& q) {
  std::vector<std::string> parts;
  for (double v : q) parts.push_back(Fmt(v * kRadToDeg, 4));
  return Join(parts, ';');
}
inline std::string AngleTag(double deg) { return (deg >= 0 ? "+" : "") + Fmt(deg, 3); }
// Termination strings go into CSV cells unquoted.
inline std::string Clean(std::string s) {
  for (char& c : s)
    if (c == ',' || c == '\n' || c == '"' || c == '\r' || c == '\\') c = ';';
  return s;
}

inline std::vector<double> StudyAngles(const StudyOptions& o) {
  if (o.kind == StudyKind::kPoses) return {o.displacement_deg};
  return o.angles_deg;
}

// ---------------------------------------------------------------------------------------------
// Poses

// N_points and the predicted information of a pose in the cell, from a fresh backend (so the
// value does not depend on what was sensed before).
inline void MeasurePose(const datasets::CellConfig& cell, const StudyOptions& o, StudyPose& pose) {
  calib::SimulatorBackendOptions so;
  so.decimation = o.search_decimation;
  so.num_threads = o.render_threads;
  calib::SimulatorBackend backend(cell, so);
  const calib::ScanPair pair = backend.Sense(pose.joints_rad);
  pose.points = calib::CountRobotPoints(pair, cell, o.counting);
  calib::InformationOptions io;
  io.counting = o.counting;
  pose.information = calib::PredictInformation(pair, cell, io);
  pose.floor_clearance_m = calib::FloorClearance(cell, 0, pose.joints_rad);
}

inline datasets::CellConfig DisplacedCell(const datasets::CellConfig& cell, double angle_deg) {
  datasets::CellConfig c = cell;
  c.mirrors.at(0).displacement = datasets::MirrorDisplacement{};
  c.mirrors.at(0).displacement.rot_horizontal_rad = angle_deg * kDegToRad;
  return c;
}

inline double Median(std::vector<double> v) {
  if (v.empty()) return std::nan("");
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}


}  // namespace mirrorcal::studies::internal
