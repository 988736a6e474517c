// The paper's method, reproduced and checked against an independent implementation.
//
// Renders the captures of the acceptance protocol (docs/accuracy.md: the default cell at full
// resolution, mirror 0 tipped about its horizontal axis -10..+10 deg, turned about its vertical
// axis -5..+5 deg, shifted -20 / +20 mm along its normal, N noise seeds each;
// datasets::SimulateCalibration), writes each one to disk in the capture format
// (docs/formats.md) with a small JSON of the nominal inputs beside it, and calibrates the SAME
// files with
//   (1) ours, constrained   Method::kConstrained, static surfaces (the default);
//   (2) ours, rigid         Method::kRigid, the paper's method (calib/src/rigid.cpp);
//   (3) Open3D peer         bench/peers/open3d_paper_baseline.py, the same pipeline in Open3D
//                           0.16 (run when a python3 that imports open3d is found).
// One table compares them against the simulator's truth (geometry::ComputeMirrorError):
// converged runs (failures counted), median and worst errors over the converged runs, and the
// successes that are wrong (> 1 deg or > 20 mm): the outcome a calibration must never have;
// and, for the paper's method, the wrong planes its acceptance gates turned into failures (what
// it would have reported as successes without them).
//
// Usage: bench_paper_baseline [--quick] [--seeds N] [--pose default|alg1] [--keep DIR]
//                             [--python EXE] [--peer SCRIPT] [--no-peer]
//   --quick   tips {-10, -5, 0, +5, +10} deg, turns {-5, +5} deg, shifts {-20, +20} mm,
//             2 seeds (unless --seeds): a few minutes.
//   --seeds N noise seeds 1..N per displacement (default 5).
//   --pose    the robot pose of every capture: the cell's default pose (the acceptance
//             protocol, default), or the one the paper's Algorithm 1 chooses (joints 2 and 3,
//             10 angles each, N_points with the cell's height threshold, nominal mirror).
//   --keep    write the captures to DIR (kept) instead of a temporary directory (removed).
// The exit code is 0 whatever the outcome (a benchmark; the table is its result).

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "mirrorcal/calib/calibrate.hpp"
#include "mirrorcal/calib/capture_problem.hpp"
#include "mirrorcal/calib/pose_search.hpp"
#include "mirrorcal/calib/sensing_backend.hpp"
#include "mirrorcal/datasets/capture_io.hpp"
#include "mirrorcal/datasets/file_io.hpp"
#include "mirrorcal/datasets/simulated_calibration.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/metrics.hpp"

#ifndef MIRRORCAL_PEER_SCRIPT
#define MIRRORCAL_PEER_SCRIPT ""
#endif

namespace {

using namespace mirrorcal;
namespace fs = std::filesystem;

// A success this far from the truth is a wrong answer reported as a result.
constexpr double kWrongRotDeg = 1.0;
constexpr double kWrongTransMm = 20.0;

// The failure reasons of the paper's method's own gates (rigid.cpp and the peer say the same),
// given after a plane was estimated.
bool RigidGateFailure(const std::string& reason) {
  return reason.rfind("the rigid correction is not a mirror displacement", 0) == 0 ||
         reason.rfind("under the reported plane only", 0) == 0;
}

struct Args {
  bool quick = false;
  int seeds = 0;  // 0: 5, or 2 with --quick
  std::string pose = "default";
  std::string keep;
  std::string python;
  std::string peer = MIRRORCAL_PEER_SCRIPT;
  bool no_peer = false;
};

bool Parse(int argc, char** argv, Args* a) {
  for (int i = 1; i < argc; ++i) {
    const std::string f = argv[i];
    auto value = [&](std::string* out) {
      if (i + 1 >= argc) return false;
      *out = argv[++i];
      return true;
    };
    std::string v;
    if (f == "--quick") {
      a->quick = true;
    } else if (f == "--no-peer") {
      a->no_peer = true;
    } else if (f == "--seeds" && value(&v)) {
      a->seeds = std::atoi(v.c_str());
      if (a->seeds < 1 || a->seeds > 100) return false;
    } else if (f == "--pose" && value(&a->pose)) {
      if (a->pose != "default" && a->pose != "alg1") return false;
    } else if (!((f == "--keep" && value(&a->keep)) || (f == "--python" && value(&a->python)) ||
                 (f == "--peer" && value(&a->peer)))) {
      return false;
    }
  }
  if (a->seeds == 0) a->seeds = a->quick ? 2 : 5;
  return true;
}

struct Displacement {
  std::string label;  // "tip +5 deg"
  datasets::MirrorDisplacement d;
};

std::vector<Displacement> Protocol(bool quick, const Vec3& normal) {
  std::vector<Displacement> out;
  const std::vector<double> tips = quick ? std::vector<double>{-10, -5, 0, 5, 10}
                                         : std::vector<double>{-10, -7.5, -5, -2.5, 0, 2.5, 5, 7.5, 10};
  const std::vector<double> turns = quick ? std::vector<double>{-5, 5}
                                          : std::vector<double>{-5, -2.5, 2.5, 5};
  char buf[64];
  for (double deg : tips) {
    std::snprintf(buf, sizeof(buf), "tip %+g deg", deg);
    Displacement x{buf, {}};
    x.d.rot_horizontal_rad = deg * kDegToRad;
    out.push_back(x);
  }
  for (double deg : turns) {  // turn 0 is tip 0: rendered once
    std::snprintf(buf, sizeof(buf), "turn %+g deg", deg);
    Displacement x{buf, {}};
    x.d.rot_vertical_rad = deg * kDegToRad;
    out.push_back(x);
  }
  for (double mm : {-20.0, 20.0}) {
    std::snprintf(buf, sizeof(buf), "shift %+g mm", mm);
    Displacement x{buf, {}};
    x.d.translation_m = mm * 1e-3 * normal;
    out.push_back(x);
  }
  return out;
}

// The nominal inputs of one capture for the peer (the cell's nominal mirror, tilt radius, floor,
// height threshold, the split margin and range) and the method's parameters, so that both
// implementations run with the same numbers. No truth.
std::string InputsJson(const datasets::CellConfig& cell, const calib::CalibrationOptions& o) {
  const geometry::MirrorRectangle m = datasets::NominalMirror(cell, 0);
  const geometry::Plane p = m.plane().Canonical();
  const calib::RigidOptions& r = o.rigid;
  std::ostringstream os;
  os.precision(17);
  auto vec = [&](const Vec3& v) {
    std::ostringstream s;
    s.precision(17);
    s << "[" << v.x() << ", " << v.y() << ", " << v.z() << "]";
    return s.str();
  };
  os << "{\n"
     << "  \"format\": \"mirrorcal-paper-baseline-inputs\",\n"
     << "  \"sensor_id\": " << datasets::JsonString(cell.sensor.id) << ",\n"
     << "  \"nominal_plane\": {\"n\": " << vec(p.n) << ", \"d\": " << p.d << "},\n"
     << "  \"nominal_mirror\": {\"center_m\": " << vec(m.center) << ", \"normal\": "
     << vec(m.normal) << ", \"u\": " << vec(m.u) << ", \"half_width_m\": " << m.half_width
     << ", \"half_height_m\": " << m.half_height << "},\n"
     << "  \"tilt_radius_m\": " << cell.tilt.r_m << ",\n"
     << "  \"floor_z_base_m\": " << cell.sensor.height_m << ",\n"
     << "  \"height_threshold_m\": " << cell.HeightThreshold() << ",\n"
     << "  \"split_margin_m\": " << o.select.split_margin_m << ",\n"
     << "  \"max_range_m\": " << o.select.max_range_m << ",\n"
     << "  \"rigid\": {\"voxel_m\": " << r.voxel_m << ", \"normal_radius_m\": " << r.normal_radius_m
     << ", \"normal_max_neighbours\": " << r.normal_max_neighbours
     << ", \"fpfh_radius_m\": " << r.fpfh_radius_m
     << ", \"ransac_iterations\": " << r.ransac_iterations
     << ", \"ransac_confidence\": " << r.ransac_confidence
     << ", \"ransac_inlier_m\": " << r.ransac_inlier_m
     << ", \"ransac_edge_similarity\": " << r.ransac_edge_similarity
     << ", \"icp_max_correspondence_m\": " << r.icp_max_correspondence_m
     << ", \"icp_max_iterations\": " << r.icp_max_iterations
     << ", \"max_projection_rotation_deg\": " << r.max_projection_rotation_rad * kRadToDeg
     << ", \"max_projection_translation_m\": " << r.max_projection_translation_m
     << ", \"evaluation_distance_m\": " << r.evaluation_distance_m
     << ", \"min_fitness\": " << r.min_fitness << ", \"min_points\": " << o.gates.min_overlap_points
     << ", \"max_residual_rms_m\": " << o.gates.max_residual_rms_m << ", \"seed\": " << o.seed
     << "}\n}\n";
  return os.str();
}

struct Outcome {
  bool ran = false;
  bool success = false;
  double rot_deg = NAN, trans_mm = NAN;
  std::string reason;
};

struct Capture {
  std::string dir;
  int displacement = 0;
  std::uint64_t seed = 0;
  geometry::Plane truth;
  Outcome out[3];
};

double Median(std::vector<double> v) {
  if (v.empty()) return NAN;
  std::sort(v.begin(), v.end());
  return v.size() % 2 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]);
}

Outcome Judge(bool success, const geometry::Plane& est, const geometry::Plane& truth,
              const std::string& reason) {
  Outcome o;
  o.ran = true;
  o.success = success;
  o.reason = reason;
  const geometry::MirrorError e = geometry::ComputeMirrorError(est.Canonical(), truth);
  o.rot_deg = e.rotation_rad * kRadToDeg;
  o.trans_mm = e.translation_m * 1e3;
  return o;
}

// A python3 that imports open3d: the one given, else the system's, else the one on PATH.
std::string FindPython(const std::string& given) {
  std::vector<std::string> candidates;
  if (!given.empty()) candidates.push_back(given);
  candidates.push_back("/usr/bin/python3");
  candidates.push_back("python3");
  for (const std::string& py : candidates) {
    const std::string cmd = py + " -c 'import open3d' > /dev/null 2>&1";
    if (std::system(cmd.c_str()) == 0) return py;
  }
  return "";
}

// The peer's output: one line per capture, "<dir>\t<success 0/1>\t<a b c d>\t<reason>".
std::map<std::string, std::pair<bool, std::pair<geometry::Plane, std::string>>> ReadPeer(
    const std::string& path) {
  std::map<std::string, std::pair<bool, std::pair<geometry::Plane, std::string>>> out;
  std::ifstream in(path);
  std::string line;
  while (std::getline(in, line)) {
    std::istringstream is(line);
    std::string dir, ok, abcd, reason;
    if (!std::getline(is, dir, '\t') || !std::getline(is, ok, '\t') || !std::getline(is, abcd, '\t'))
      continue;
    std::getline(is, reason);
    std::istringstream ps(abcd);
    geometry::Plane p;
    ps >> p.n.x() >> p.n.y() >> p.n.z() >> p.d;
    out[dir] = {ok == "1", {p, reason}};
  }
  return out;
}

}  // namespace

int main(int argc, char** argv) {
  Args args;
  if (!Parse(argc, argv, &args)) {
    std::printf("usage: %s [--quick] [--seeds N] [--pose default|alg1] [--keep DIR] "
                "[--python EXE] [--peer SCRIPT] [--no-peer]\n", argv[0]);
    return 0;
  }
  SetLogSink([](LogLevel level, const std::string& msg) {
    if (level >= LogLevel::kWarning) std::fprintf(stderr, "[mirrorcal] %s\n", msg.c_str());
  });
  const auto t_start = std::chrono::steady_clock::now();
  datasets::CellConfig cell = datasets::DefaultCell();
  const Vec3 normal = datasets::NominalMirror(cell, 0).plane().Canonical().n;

  // The robot pose.
  std::string pose_note = "the cell's default pose";
  if (args.pose == "alg1") {
    calib::SimulatorBackendOptions so;
    so.decimation = 4;
    calib::SimulatorBackend twin(cell, so);
    const std::vector<double> q0(cell.robots[0].joints_rad.begin(), cell.robots[0].joints_rad.end());
    const calib::PoseSearchResult res = calib::RunAlgorithm1(twin, cell, q0);
    if (res.success)
      for (int k = 0; k < datasets::kRobotJoints; ++k) cell.robots[0].joints_rad[k] = res.joints_rad[k];
    pose_note = "Algorithm 1 (" + std::to_string(res.captures_spent) + " captures at decimation 4)";
  }

  const std::vector<Displacement> protocol = Protocol(args.quick, normal);
  const char* names[3] = {"ours, constrained", "ours, rigid (paper)", "Open3D peer (paper)"};
  calib::CalibrationOptions opts[2];
  opts[1].method = calib::Method::kRigid;

  std::string root = args.keep;
  const bool temporary = root.empty();
  if (temporary) {
    root = (fs::temp_directory_path() /
            ("mirrorcal_paper_baseline_" + std::to_string(::getpid())))
               .string();
  }
  fs::create_directories(root);

  std::printf("# bench_paper_baseline: the paper's method, ours and Open3D's, on the same captures\n\n");
  std::printf("configuration\n");
#ifdef NDEBUG
  std::printf("  build             optimised (NDEBUG)\n");
#else
  std::printf("  build             NOT optimised (assertions on)\n");
#endif
  std::printf("  mode              %s, %d noise seeds per displacement\n",
              args.quick ? "--quick" : "full", args.seeds);
  std::printf("  cell              default, 1280x1024 px, sigma_2m %.1f mm, height threshold %.3f m "
              "(the cell's: tallest box %.2f m + %.2f m)\n",
              cell.sensor.sigma_2m_m * 1e3, cell.HeightThreshold(), cell.boxes.size_max_m.z(),
              datasets::kHeightThresholdMarginM);
  std::printf("  robot pose        %s: joints [", pose_note.c_str());
  for (int k = 0; k < datasets::kRobotJoints; ++k)
    std::printf("%s%.2f", k ? ", " : "", cell.robots[0].joints_rad[k] * kRadToDeg);
  std::printf("] deg\n");
  std::printf("  displacements     ");
  for (std::size_t i = 0; i < protocol.size(); ++i)
    std::printf("%s%s", i ? ", " : "", protocol[i].label.c_str());
  std::printf("\n");
  const calib::RigidOptions& r = opts[1].rigid;
  std::printf("  paper's method    voxel %.1f mm, normals r %.1f mm (<= %d), FPFH r %.1f mm, RANSAC "
              "%d draws / %.3f conf. / %.1f mm, ICP %.1f mm x %d it. (full clouds); gates: "
              "fitness within %.1f mm >= %.2f, projection <= %.1f deg / %.0f mm\n",
              r.voxel_m * 1e3, r.normal_radius_m * 1e3, r.normal_max_neighbours,
              r.fpfh_radius_m * 1e3, r.ransac_iterations, r.ransac_confidence,
              r.ransac_inlier_m * 1e3, r.icp_max_correspondence_m * 1e3, r.icp_max_iterations,
              r.evaluation_distance_m * 1e3, r.min_fitness, r.max_projection_rotation_rad * kRadToDeg,
              r.max_projection_translation_m * 1e3);
  std::printf("  captures          %s%s\n", root.c_str(), temporary ? " (temporary, removed)" : "");

  // Render, write, calibrate ours on what was written.
  std::vector<Capture> caps;
  double seconds[3] = {0, 0, 0};
  for (std::size_t di = 0; di < protocol.size(); ++di) {
    for (int k = 1; k <= args.seeds; ++k) {
      Capture c;
      c.displacement = static_cast<int>(di);
      c.seed = static_cast<std::uint64_t>(k);
      char name[64];
      std::snprintf(name, sizeof(name), "case%02zu_seed%02d", di, k);
      c.dir = (fs::path(root) / name).string();
      {
        const datasets::SimulatedCalibration sim =
            datasets::SimulateCalibration(cell, protocol[di].d, {}, c.seed);
        c.truth = sim.true_plane;
        datasets::SaveOptions so;
        so.overwrite = true;
        so.write_truth = false;
        datasets::SaveCapture(sim.capture, c.dir, so);
      }
      datasets::WriteFileAtomically((fs::path(c.dir) / "paper_baseline.json").string(),
                                    InputsJson(cell, opts[1]));
      const datasets::Capture loaded = datasets::LoadCapture(c.dir);
      const calib::CalibrationProblem pb = calib::MakeCalibrationProblem(cell, {loaded});
      for (int m = 0; m < 2; ++m) {
        const auto t0 = std::chrono::steady_clock::now();
        const calib::CalibrationSummary s = calib::Calibrate(pb, opts[m]);
        seconds[m] += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        c.out[m] = Judge(s.success, s.plane, c.truth, s.failure_reason);
      }
      if (isatty(STDERR_FILENO))
        std::fprintf(stderr, "\r%s seed %d   ", protocol[di].label.c_str(), k);
      caps.push_back(std::move(c));
    }
  }
  if (isatty(STDERR_FILENO)) std::fprintf(stderr, "\n");

  // The peer, on the same directories.
  std::string peer_note = "not run (--no-peer)";
  if (!args.no_peer) {
    const std::string py = FindPython(args.python);
    if (py.empty()) {
      peer_note = "skipped: no python3 that imports open3d (apt-get install python3-open3d)";
    } else if (args.peer.empty() || !fs::exists(args.peer)) {
      peer_note = "skipped: peer script not found (--peer)";
    } else {
      const std::string results = (fs::path(root) / "open3d_results.tsv").string();
      std::string cmd = py + " " + args.peer + " --tsv " + results;
      for (const Capture& c : caps) cmd += " " + c.dir;
      cmd += " > " + (fs::path(root) / "open3d_log.txt").string() + " 2>&1";
      const auto t0 = std::chrono::steady_clock::now();
      const int rc = std::system(cmd.c_str());
      seconds[2] = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      const auto peer = ReadPeer(results);
      int found = 0;
      for (Capture& c : caps) {
        const auto it = peer.find(c.dir);
        if (it == peer.end()) continue;
        ++found;
        c.out[2] = Judge(it->second.first, it->second.second.first, c.truth, it->second.second.second);
      }
      peer_note = py + " " + args.peer + " (exit " + std::to_string(rc) + ", " +
                  std::to_string(found) + "/" + std::to_string(caps.size()) + " captures)";
    }
  }
  std::printf("  Open3D peer       %s\n\n", peer_note.c_str());

  // Per displacement: converged / runs for each method.
  std::printf("per displacement (converged/runs; wrong = successes beyond %.0f deg or %.0f mm)\n",
              kWrongRotDeg, kWrongTransMm);
  std::printf("  %-14s", "");
  for (const char* n : names) std::printf(" | %24s", n);
  std::printf("\n");
  for (std::size_t di = 0; di < protocol.size(); ++di) {
    std::printf("  %-14s", protocol[di].label.c_str());
    for (int m = 0; m < 3; ++m) {
      int ran = 0, ok = 0, wrong = 0;
      std::vector<double> rot;
      for (const Capture& c : caps) {
        if (c.displacement != static_cast<int>(di) || !c.out[m].ran) continue;
        ++ran;
        if (!c.out[m].success) continue;
        ++ok;
        rot.push_back(c.out[m].rot_deg);
        wrong += c.out[m].rot_deg > kWrongRotDeg || c.out[m].trans_mm > kWrongTransMm;
      }
      char b[64];
      if (ran == 0)
        std::snprintf(b, sizeof(b), "-");
      else
        std::snprintf(b, sizeof(b), "%d/%d, med %.3f deg%s", ok, ran, Median(rot),
                      wrong ? ", WRONG" : "");
      std::printf(" | %24s", b);
    }
    std::printf("\n");
  }

  // The side-by-side table.
  std::printf("\nside by side (all %zu captures; errors of H_m against the truth, "
              "geometry::ComputeMirrorError)\n", caps.size());
  std::printf("  %-22s | %9s | %12s %12s | %12s %12s | %13s | %12s | %8s\n", "method",
              "converged", "rot med[deg]", "rot max[deg]", "trans med[mm]", "trans max[mm]",
              "wrong success", "wrong, gated", "time [s]");
  struct Row {
    int ran = 0, ok = 0, wrong = 0, gated = 0;
    double rot_med = NAN, trans_med = NAN, rot_all_med = NAN;
  } rows[3];
  for (int m = 0; m < 3; ++m) {
    Row& row = rows[m];
    std::vector<double> rot, trans, rot_all;
    for (const Capture& c : caps) {
      if (!c.out[m].ran) continue;
      ++row.ran;
      rot_all.push_back(c.out[m].success ? c.out[m].rot_deg : INFINITY);
      const bool wrong = c.out[m].rot_deg > kWrongRotDeg || c.out[m].trans_mm > kWrongTransMm;
      if (!c.out[m].success) {
        row.gated += wrong && RigidGateFailure(c.out[m].reason);
        continue;
      }
      ++row.ok;
      rot.push_back(c.out[m].rot_deg);
      trans.push_back(c.out[m].trans_mm);
      row.wrong += wrong;
    }
    row.rot_med = Median(rot);
    row.trans_med = Median(trans);
    row.rot_all_med = Median(rot_all);
    if (row.ran == 0) {
      std::printf("  %-22s | %9s |\n", names[m], "not run");
      continue;
    }
    char conv[32];
    std::snprintf(conv, sizeof(conv), "%d/%d", row.ok, row.ran);
    std::printf("  %-22s | %9s | %12.4f %12.4f | %12.3f %12.3f | %13d | %12d | %8.2f\n", names[m],
                conv, row.rot_med, rot.empty() ? NAN : *std::max_element(rot.begin(), rot.end()),
                row.trans_med, trans.empty() ? NAN : *std::max_element(trans.begin(), trans.end()),
                row.wrong, row.gated, row.ran ? seconds[m] / row.ran : NAN);
  }

  // Ratios measured in this run: over all runs (a failure counts as an infinite error, so a
  // method that fails in more than half of the runs has no finite median), and on the runs
  // where both converged.
  std::printf("\nratios (same run)\n");
  for (int m = 1; m < 3; ++m) {
    if (rows[m].ran == 0) continue;
    std::vector<double> pr;
    int both = 0;
    for (const Capture& c : caps) {
      if (!(c.out[0].success && c.out[m].success)) continue;
      ++both;
      pr.push_back(c.out[m].rot_deg / std::max(c.out[0].rot_deg, 1e-9));
    }
    std::printf("  %-20s vs ours: converged %d vs %d of %d; median rot error over all runs "
                "(failures = inf) %.4f vs %.4f deg (%sx); on the %d runs both converged, median "
                "per-run ratio %.1fx\n",
                names[m], rows[m].ok, rows[0].ok, rows[m].ran, rows[m].rot_all_med,
                rows[0].rot_all_med,
                std::isfinite(rows[m].rot_all_med)
                    ? std::to_string(rows[m].rot_all_med / rows[0].rot_all_med).substr(0, 5).c_str()
                    : "inf",
                both, Median(pr));
  }
  if (rows[2].ran > 0) {
    int agree = 0, n = 0;
    for (const Capture& c : caps) {
      if (!c.out[1].ran || !c.out[2].ran) continue;
      ++n;
      agree += c.out[1].success == c.out[2].success;
    }
    std::printf("  ours-rigid vs Open3D peer: same outcome (success/failure) in %d of %d captures\n",
                agree, n);
  }

  // Failures, by reason (first words), per method.
  std::printf("\nfailure reasons\n");
  for (int m = 0; m < 3; ++m) {
    std::map<std::string, int> reasons;
    for (const Capture& c : caps)
      if (c.out[m].ran && !c.out[m].success) ++reasons[c.out[m].reason.substr(0, 60)];
    for (const auto& [reason, count] : reasons)
      std::printf("  (%d) %3d x %s\n", m + 1, count, reason.c_str());
  }
  std::printf("\nwall time %.0f s\n",
              std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count());
  if (temporary) {
    std::error_code ec;
    fs::remove_all(root, ec);
  }
  return 0;
}
