// Soak run of the nightly job (docs/nightly.md): N consecutive simulated nights on the default
// cell with random drift of the true mirror (none 60 %, small 30 %: 0.1-0.4 deg and 0-3 mm,
// large 10 %: 3-6 deg) and a random fault one night in five. The world persists: drift
// accumulates in the true mirror, the job's state directory persists. After a night rejected by
// gate 5 an "operator" runs the next night with --accept-large-change (someone looked).
//
// Per night: the outcome, the error of the current calibration against the truth before and
// after (deg, mm at the working area). Totals: installs, rejections, false accepts (an install
// that left the calibration worse than before the night: must be 0), installs farther than
// 5 mm from the truth, false rejects (a fault-free night that needed a recalibration within the
// plausibility limits and did not install), missed drifts (unchanged although the current
// calibration was more than 8 mm off).
//
// Usage: soak_nightly [--nights 100] [--seed 1] [--decimation 4] [--state-dir DIR]
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <random>
#include <string>

#include <unistd.h>

#include "mirrorcal/calib/recalibrate.hpp"
#include "mirrorcal/datasets/cell.hpp"
#include "mirrorcal/geometry/error.hpp"

namespace fs = std::filesystem;
using namespace mirrorcal;

int main(int argc, char** argv) {
  int nights = 100, decimation = 4;
  std::uint64_t seed = 1;
  std::string state_dir;
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string a = argv[i];
    if (a == "--nights") nights = std::atoi(argv[i + 1]);
    else if (a == "--seed") seed = std::strtoull(argv[i + 1], nullptr, 10);
    else if (a == "--decimation") decimation = std::atoi(argv[i + 1]);
    else if (a == "--state-dir") state_dir = argv[i + 1];
    else {
      std::cerr << "unknown argument " << a << "\n";
      return 2;
    }
  }
  if (nights < 1 || decimation < 1) {
    std::cerr << "--nights and --decimation must be >= 1\n";
    return 2;
  }
  if (state_dir.empty())
    state_dir = (fs::temp_directory_path() / ("mirrorcal_soak_" + std::to_string(::getpid()))).string();
  fs::remove_all(state_dir);
  fs::create_directories(state_dir);
  SetLogSink([](LogLevel, const std::string&) {});

  const datasets::CellConfig nominal = datasets::DefaultCell();
  const Points3 area = calib::WorkingAreaPoints(nominal);
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> uni(0.0, 1.0);
  const calib::SimulatedFault faults[] = {
      calib::SimulatedFault::kMirrorCovered, calib::SimulatedFault::kRobotMoved,
      calib::SimulatedFault::kRobotMovedSilent, calib::SimulatedFault::kEmptyScan,
      calib::SimulatedFault::kNanScan, calib::SimulatedFault::kDropout50,
      calib::SimulatedFault::kMillimetres, calib::SimulatedFault::kRobotAbsent,
      calib::SimulatedFault::kEncoderOffset, calib::SimulatedFault::kMirrorViewBlocked};
  constexpr int kFaults = static_cast<int>(sizeof(faults) / sizeof(faults[0]));
  datasets::CellConfig world = nominal;  // the true cell, drifting
  int installs = 0, rejections = 0, unchanged = 0, other = 0, false_accepts = 0, far_installs = 0,
      false_rejects = 0, missed = 0;
  double max_installed_mm = 0.0, max_after_mm = 0.0, total_s = 0.0;
  int by_gate[7] = {0, 0, 0, 0, 0, 0, 0};
  int capture_failed = 0, calibration_failed = 0, searched = 0, searched_installed = 0;
  bool accept_next = false;
  std::printf("night drift          fault               outcome             exit  before_deg before_mm  after_deg  after_mm   s\n");
  for (int night = 0; night < nights; ++night) {
    std::string drift = "none";
    double step_deg = 0.0, step_mm = 0.0;
    if (night > 0) {
      const double u = uni(rng);
      if (u >= 0.9) drift = "large", step_deg = 3.0 + 3.0 * uni(rng);
      else if (u >= 0.6) drift = "small", step_deg = 0.1 + 0.3 * uni(rng), step_mm = 3.0 * uni(rng);
    }
    calib::SimulatedFault fault = calib::SimulatedFault::kNone;
    if (night > 0 && uni(rng) < 0.2) fault = faults[static_cast<int>(uni(rng) * kFaults) % kFaults];
    // Drift the world: the backend applies (step_deg, step_mm) in a seeded random direction on
    // top of the world's displacement; keep what it rendered as the new world.
    calib::SimulatedBackendOptions so;
    so.drift_deg = step_deg;
    so.drift_mm = step_mm;
    so.seed = seed * 1000 + night;
    so.decimation = decimation;
    so.fault = fault;
    calib::SimulatedCaptureBackend backend(world, so);
    world = backend.true_cell();
    const geometry::Plane truth = *backend.TruePlane();

    calib::StateDirectory state(state_dir);
    double before_deg = NAN, before_mm = NAN;
    if (state.HasCurrent()) {
      const calib::LoadedCalibration c = state.LoadCurrent();
      const calib::CalibrationChange e = calib::CompareCalibrations(truth, c.tilt_radius_m, c.plane, c.tilt_radius_m, area);
      before_deg = e.normal_angle_rad * kRadToDeg;
      before_mm = e.working_area_max_m * 1e3;
    }
    calib::RecalibrateOptions o;
    o.init = night == 0;
    o.accept_large_change = accept_next;
    const auto t0 = std::chrono::steady_clock::now();
    const calib::RecalibrateResult r = calib::RunRecalibration(nominal, "<default>", state_dir, backend, o);
    const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    accept_next = r.outcome == calib::Outcome::kRejected && r.gate == 5;
    const double after_deg = r.current_vs_truth.normal_angle_rad * kRadToDeg;
    const double after_mm = r.current_vs_truth.working_area_max_m * 1e3;
    max_after_mm = std::max(max_after_mm, after_mm);
    switch (r.outcome) {
      case calib::Outcome::kInstalled:
        ++installs;
        max_installed_mm = std::max(max_installed_mm, after_mm);
        if (night > 0 && after_mm > before_mm + 0.5) ++false_accepts;
        if (after_mm > 5.0) ++far_installs;
        break;
      case calib::Outcome::kUnchanged:
        ++unchanged;
        if (before_mm > 8.0) ++missed;
        break;
      case calib::Outcome::kRejected:
        ++rejections;
        if (r.gate >= 1 && r.gate <= 6) ++by_gate[r.gate];
        break;
      case calib::Outcome::kCaptureFailed:
        ++other;
        ++capture_failed;
        break;
      case calib::Outcome::kCalibrationFailed:
        ++other;
        ++calibration_failed;
        break;
      default:
        ++other;
    }
    total_s += secs;
    if (r.pose.searched) {
      ++searched;
      searched_installed += r.outcome == calib::Outcome::kInstalled;
    }
    const bool needed = night > 0 && fault == calib::SimulatedFault::kNone && before_mm > 8.0 &&
                        (before_deg < 1.0 || o.accept_large_change);
    if (needed && r.outcome != calib::Outcome::kInstalled) ++false_rejects;
    char d[32];
    std::snprintf(d, sizeof d, "%s %.2f/%.1f", drift.c_str(), step_deg, step_mm);
    std::printf("%5d %-14s %-19s %-19s %4d %10.4f %9.2f %10.4f %9.2f %5.1f%s\n", night, d,
                calib::ToString(fault), calib::ToString(r.outcome), calib::ExitCode(r.outcome, r.gate),
                before_deg, before_mm, after_deg, after_mm, secs, r.pose.searched ? " (pose searched)" : "");
    std::fflush(stdout);
  }
  std::printf("\n%d nights (seed %llu, decimation %d): %d installed, %d unchanged, %d rejected, %d other "
              "(capture/calibration failures)\n",
              nights, static_cast<unsigned long long>(seed), decimation, installs, unchanged, rejections, other);
  std::printf("rejected by gate 1..6: %d %d %d %d %d %d; capture failed %d, calibration failed %d\n",
              by_gate[1], by_gate[2], by_gate[3], by_gate[4], by_gate[5], by_gate[6], capture_failed,
              calibration_failed);
  std::printf("pose searches: %d (%d installed)\n", searched, searched_installed);
  std::printf("time: %.1f s, %.2f s per night\n", total_s, total_s / nights);
  std::printf("false accepts (install left the calibration worse by > 0.5 mm): %d\n", false_accepts);
  std::printf("installs farther than 5 mm from the truth: %d (worst installed %.2f mm)\n", far_installs, max_installed_mm);
  std::printf("false rejects (fault-free night needing a recalibration, not installed): %d\n", false_rejects);
  std::printf("missed drifts (unchanged while > 8 mm off): %d; worst error after any night %.2f mm\n", missed, max_after_mm);
  std::printf("state directory: %s\n", state_dir.c_str());
  return false_accepts == 0 ? 0 : 1;
}
