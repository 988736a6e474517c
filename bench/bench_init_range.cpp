// Initialisation range benchmark: does the calibration converge from large mirror displacements,
// and when it cannot, does it say so instead of returning a wrong mirror?
//
// Issue 4 asks the initialisation to converge from displacements of at least +-15 deg and
// +-50 mm. On the default simulated cell (datasets::DefaultCell(), full resolution, default
// noise, robot in its default pose, one direct and two reflection scans at the auto tilts, which
// are aimed with the NOMINAL mirror, as a job that knows nothing else would aim them) the mirror
// is displaced at the corners of that range:
//   - about its horizontal axis {-15, -12.5, +10, +12.5, +15} deg, each with shift {-50, 0, +50} mm;
//   - about its vertical axis {-15, +15} deg, each with shift {-50, 0, +50} mm;
//   - shift alone {-50, +50} mm; and both rotations at once (-10, +-10 deg) with +-50 mm;
//   - the corners {-15, +15} deg tip x {-5, +5} deg yaw, each with shift {-50, 0, +50} mm.
// Each with N noise seeds; default options (constrained model, static surfaces).
// Every run is one of: "right" (success, rotational error <= 0.1 deg and translational error
// <= 2 mm), "failed" (success = false, with its reason: an explicit failure), or "WRONG"
// (success with a larger error: the silent failure that must not happen).
//
// When the first capture fails with no overlap, the tilts are re-aimed through a coarse estimate
// of the mirror from that capture and a second capture is calibrated (calib/reaim.hpp): what a
// job with a live backend does. --no-reaim reports the first capture's result alone.
//
// Usage: bench_init_range [--seeds N] [--corners] [--no-reaim] [--tip DEG] [--yaw DEG]
//        [--shift MM] [--seed K] [--log debug|info]   (default 3 seeds; --corners: only the
//        tip x yaw corners; --tip/--yaw/--shift: only the cases with that tip/yaw/shift; --seed:
//        only noise seed K of the N; --log: the library's messages from that level on stderr)
// Results go to stdout; the exit code is 0 whatever the outcome (it is a benchmark).

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <string>
#include <vector>

#include "mirrorcal/calib/calibrate.hpp"
#include "mirrorcal/datasets/cell.hpp"
#include "mirrorcal/datasets/simulator.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/metrics.hpp"
#include "mirrorcal/datasets/simulated_calibration.hpp"
#include "mirrorcal/calib/capture_problem.hpp"
#include "mirrorcal/calib/reaim.hpp"

namespace {

using namespace mirrorcal;

constexpr double kRightRotDeg = 0.1;
constexpr double kRightTransMm = 2.0;

struct Case {
  double h_deg, v_deg, shift_mm;
};

std::vector<Case> MakeCases() {
  std::vector<Case> c;
  for (double h : {-15.0, -12.5, 10.0, 12.5, 15.0})
    for (double s : {-50.0, 0.0, 50.0}) c.push_back({h, 0.0, s});
  for (double v : {-15.0, 15.0})
    for (double s : {-50.0, 0.0, 50.0}) c.push_back({0.0, v, s});
  for (double s : {-50.0, 50.0}) c.push_back({0.0, 0.0, s});
  c.push_back({-10.0, 10.0, 50.0});
  c.push_back({-10.0, -10.0, -50.0});
  // The basin's corners where an independent simulator found the one failure (-15 deg tip with
  // 5 deg of yaw): +-15 deg tip with +-5 deg yaw, each shift.
  for (double h : {-15.0, 15.0})
    for (double v : {-5.0, 5.0})
      for (double s : {-50.0, 0.0, 50.0}) c.push_back({h, v, s});
  return c;
}

std::string ReadLoad() {
  FILE* f = std::fopen("/proc/loadavg", "r");
  if (!f) return "unknown";
  char buf[128] = {0};
  const char* ok = std::fgets(buf, sizeof buf, f);
  std::fclose(f);
  std::string s = ok ? buf : "unknown";
  if (!s.empty() && s.back() == '\n') s.pop_back();
  return s;
}

}  // namespace

int main(int argc, char** argv) {
  int seeds = 3;
  bool corners_only = false;
  bool reaim = true;
  double only_tip = NAN;    // --tip DEG: only the cases with that tip
  double only_yaw = NAN;    // --yaw DEG: only the cases with that yaw
  double only_shift = NAN;  // --shift MM: only the cases with that shift
  int only_seed = 0;        // --seed K: only noise seed K
  LogLevel log_level = LogLevel::kError;  // --log debug|info: the library's log on stderr
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--corners") {
      corners_only = true;
    } else if (a == "--no-reaim") {
      reaim = false;
    } else if (a == "--tip" && i + 1 < argc) {
      only_tip = std::strtod(argv[++i], nullptr);
    } else if (a == "--yaw" && i + 1 < argc) {
      only_yaw = std::strtod(argv[++i], nullptr);
    } else if (a == "--shift" && i + 1 < argc) {
      only_shift = std::strtod(argv[++i], nullptr);
    } else if (a == "--seed" && i + 1 < argc) {
      only_seed = std::atoi(argv[++i]);
    } else if (a == "--log" && i + 1 < argc) {
      const std::string l = argv[++i];
      log_level = l == "debug" ? LogLevel::kDebug : l == "info" ? LogLevel::kInfo : LogLevel::kError;
    } else if (a == "--seeds" && i + 1 < argc) {
      char* end = nullptr;
      const long v = std::strtol(argv[++i], &end, 10);
      if (*end != '\0' || v < 1 || v > 100) {
        std::fprintf(stderr, "--seeds: expected an integer in [1, 100], got '%s'\n", argv[i]);
        return 0;
      }
      seeds = static_cast<int>(v);
    } else {
      std::printf("usage: %s [--seeds N] [--corners] [--no-reaim] [--tip DEG] [--yaw DEG] "
                  "[--shift MM] [--seed K] [--log debug|info]\n", argv[0]);
      return 0;
    }
  }
  SetLogSink([log_level](LogLevel level, const std::string& msg) {
    if (level >= log_level) std::fprintf(stderr, "[mirrorcal] %s\n", msg.c_str());
  });
  const datasets::CellConfig cell = datasets::DefaultCell();
  const Vec3 nominal_normal = datasets::NominalMirror(cell, 0).plane().Canonical().n;
  std::vector<Case> cases = MakeCases();
  if (corners_only)  // --corners: only the tip x yaw corners
    cases.erase(std::remove_if(cases.begin(), cases.end(),
                               [](const Case& c) { return std::abs(c.h_deg) != 15.0 || std::abs(c.v_deg) != 5.0; }),
                cases.end());
  if (std::isfinite(only_tip))
    cases.erase(std::remove_if(cases.begin(), cases.end(),
                               [&](const Case& c) { return c.h_deg != only_tip; }),
                cases.end());
  if (std::isfinite(only_yaw))
    cases.erase(std::remove_if(cases.begin(), cases.end(),
                               [&](const Case& c) { return c.v_deg != only_yaw; }),
                cases.end());
  if (std::isfinite(only_shift))
    cases.erase(std::remove_if(cases.begin(), cases.end(),
                               [&](const Case& c) { return c.shift_mm != only_shift; }),
                cases.end());
  const datasets::RenderOptions render;  // full resolution, noise and dropouts on
  const calib::CalibrationOptions options;

  std::printf("# bench_init_range: convergence from large mirror displacements\n\n");
  std::printf("configuration\n");
  std::printf("  load average   %s (at start), %ld logical CPUs\n", ReadLoad().c_str(),
              sysconf(_SC_NPROCESSORS_ONLN));
  std::printf("  cell           %s, %dx%d px (decimation %d), default noise, auto tilts (nominal mirror)\n",
              cell.name.c_str(), cell.sensor.width_px, cell.sensor.height_px, render.decimation);
  std::printf("  method         defaults (constrained, static surfaces, threads %d)\n", options.threads);
  std::printf("  re-aim         %s\n", reaim ? "on: a failure with no overlap re-aims the tilts through a coarse "
                                             "estimate and calibrates a second capture (re column)"
                                           : "off (--no-reaim)");
  std::printf("  cases          %zu displacements x %d seeds (noise seeds 1..%d)\n", cases.size(),
              seeds, seeds);
  std::printf("  classes        right: success, rot <= %.2f deg and trans <= %.1f mm; failed: "
              "explicit failure; WRONG: success beyond those\n\n",
              kRightRotDeg, kRightTransMm);
  std::printf("  h[deg]  v[deg] shift[mm] | seed | via-mirror pts | outcome | rot err[deg] "
              "trans err[mm] | struct supp | re | time[s] | reason\n");

  int right = 0, failed = 0, wrong = 0, reaimed = 0;
  std::map<std::string, int> reasons;
  double max_right_rot = 0.0, max_right_trans = 0.0, max_t = 0.0;
  const auto t0 = std::chrono::steady_clock::now();
  for (const Case& c : cases) {
    datasets::MirrorDisplacement d;
    d.rot_horizontal_rad = c.h_deg * kDegToRad;
    d.rot_vertical_rad = c.v_deg * kDegToRad;
    d.translation_m = (c.shift_mm * 1e-3) * nominal_normal;
    for (int k = 1; k <= seeds; ++k) {
      if (only_seed > 0 && k != only_seed) continue;
      datasets::SimulatedCalibration sim;
      double render_secs = 0.0;  // the renders are not the calibration's time
      auto capture = [&](const std::vector<double>& tilts) {
        const auto tr = std::chrono::steady_clock::now();
        sim = datasets::SimulateCalibration(cell, d, tilts, static_cast<std::uint64_t>(k), render);
        render_secs += std::chrono::duration<double>(std::chrono::steady_clock::now() - tr).count();
        return sim.capture;
      };
      calib::ReaimOptions reaim_options;
      reaim_options.enabled = reaim;
      const datasets::CellConfig displaced = [&] {
        datasets::CellConfig dc = cell;
        dc.mirrors[0].displacement = d;
        return dc;
      }();
      const datasets::SceneState state = datasets::SceneState::FromCell(displaced);
      const auto ts = std::chrono::steady_clock::now();
      const calib::ReaimedCalibration rc = calib::CalibrateWithReaim(
          displaced, state, datasets::AutoReflectionTilts(displaced, state), capture, options,
          reaim_options);
      // Calibration time: both calibrations and the coarse estimate, without the renders.
      const double secs =
          std::chrono::duration<double>(std::chrono::steady_clock::now() - ts).count() - render_secs;
      const calib::CalibrationSummary& s = rc.summary;
      std::size_t via = 0;
      for (std::size_t i = 1; i < sim.capture.scans.size(); ++i)
        for (std::size_t p = 0; p < sim.capture.truth[i].via_mirror.size(); ++p)
          via += sim.capture.truth[i].via_mirror[p] &&
                 std::isfinite(sim.capture.scans[i].points(0, static_cast<Eigen::Index>(p)));
      max_t = std::max(max_t, secs);
      reaimed += rc.reaimed;
      double rot = NAN, trans = NAN;
      const char* outcome = "failed";
      if (s.success) {
        const geometry::MirrorError e = geometry::ComputeMirrorError(s.plane, sim.true_plane);
        rot = e.rotation_rad * kRadToDeg;
        trans = e.translation_m * 1e3;
        if (rot <= kRightRotDeg && trans <= kRightTransMm) {
          outcome = "right";
          ++right;
          max_right_rot = std::max(max_right_rot, rot);
          max_right_trans = std::max(max_right_trans, trans);
        } else {
          outcome = "WRONG";
          ++wrong;
        }
      } else {
        ++failed;
        ++reasons[geometry::ToString(s.termination)];
      }
      std::string reason = s.success ? "" : std::string(geometry::ToString(s.termination)) + ": " + s.failure_reason;
      if (log_level < LogLevel::kError) {  // the full reason, the gate figures, the errors
        const geometry::MirrorError ef = geometry::ComputeMirrorError(s.plane, sim.true_plane);
        const geometry::Plane tp = sim.true_plane.Canonical();
        std::fprintf(stderr, "  -> true plane %.5f %.5f %.5f %.5f\n", tp.n.x(), tp.n.y(), tp.n.z(), tp.d);
        std::fprintf(stderr, "  -> estimate off by %.4f deg, %.2f mm, r off by %.2f mm", ef.rotation_rad * kRadToDeg,
                     ef.translation_m * 1e3, (s.tilt_radius_m - sim.true_radius_m) * 1e3);
        if (rc.coarse.ok) {
          const geometry::MirrorError ec = geometry::ComputeMirrorError(rc.coarse.plane, sim.true_plane);
          std::fprintf(stderr, "; coarse off by %.3f deg, %.1f mm", ec.rotation_rad * kRadToDeg,
                       ec.translation_m * 1e3);
        }
        // The model check's free-space share (the margin along both rays), when it ran.
        double misfit_free_space = NAN;
        for (const calib::MisfitTerm& t : s.misfit.terms)
          if (t.name == "free_space_in_front") misfit_free_space = t.value;
        std::fprintf(stderr, "\n  -> %s | inliers %d, inlier ratio %.4f, overlap %.4f, free-space contradiction %.4f of %d "
                     "(model check's free_space_in_front %.3f %%%s), normal std %.4f deg | coarse: %s\n", reason.c_str(),
                     s.inliers, s.inlier_ratio, s.overlap, s.free_space_contradiction, s.free_space_judged,
                     misfit_free_space, s.misfit.flagged ? ", MODEL MISFIT" : "", s.normal_std_rad * kRadToDeg,
                     rc.coarse.message.c_str());
      }
      if (reason.size() > 110) reason = reason.substr(0, 107) + "...";
      std::printf("  %+6.1f  %+6.1f  %+8.0f | %4d | %14zu | %-7s | %12.4f %13.3f | %11.2f | %2s | %7.2f | %s\n",
                  c.h_deg, c.v_deg, c.shift_mm, k, via, outcome, rot, trans, s.structure_support,
                  rc.reaimed ? "y" : "-", secs, reason.c_str());
      std::fflush(stdout);
    }
  }
  const int total = right + failed + wrong;
  std::printf("\nsummary\n");
  std::printf("  right   %d/%d (max rot err %.4f deg, max trans err %.3f mm)\n", right, total,
              max_right_rot, max_right_trans);
  std::printf("  failed  %d/%d (explicit, with the reason)", failed, total);
  for (const auto& [k, n] : reasons) std::printf("  %s: %d", k.c_str(), n);
  std::printf("\n  re-aimed %d/%d (a second capture at tilts aimed through the coarse estimate)", reaimed, total);
  std::printf("\n  WRONG   %d/%d (success with a wrong mirror; must be 0)\n", wrong, total);
  std::printf("  max time per calibration %.2f s; wall %.0f s; load average at end %s\n", max_t,
              std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(),
              ReadLoad().c_str());
  return 0;
}
