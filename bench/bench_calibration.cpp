// Calibration accuracy benchmark: the acceptance protocol of docs/accuracy.md.
//
// On the default simulated cell (datasets::DefaultCell(), full resolution, default noise, robot
// in its default pose) one direct and two reflection scans are rendered (auto tilts,
// datasets::SimulateCalibration) with mirror 0 displaced
//   - about its horizontal in-plane axis: -10..+10 deg, step 2.5;
//   - about its vertical in-plane axis:    -5..+5 deg, step 2.5;
//   - along its nominal normal (+x in B):  -20 mm and +20 mm;
// each with N noise seeds (seed -> sensor noise seed). On the SAME simulated data three
// configurations are calibrated, so each change is measured against the others in one run:
//   (1) constrained model, static surfaces  (the default; the targets apply to it),
//   (2) the paper's method                   (Method::kRigid; the baseline),
//   (3) constrained model, robot-only points (PointSelection::kRobotOnly).
// Errors are taken against the simulator's truth with geometry::ComputeMirrorError
// (docs/conventions.md, "Error metrics"); timing is the wall time of Calibrate alone.
//
// Usage: bench_calibration [--quick] [--seeds N] [--csv FILE]
//   --quick    horizontal {-10, 0, +10} deg, vertical {-5, +5} deg, shift {-20, +20} mm and
//              3 seeds (unless --seeds is given): a smoke run of a few minutes.
//   --seeds N  noise seeds 1..N per sweep value (default 10).
//   --csv FILE one row per (sweep value, seed, method) with every parameter and result.
// Results go to stdout; progress goes to stderr only when stderr is a terminal. The exit code
// is 0 whatever the outcome (it is a benchmark; the PASS/FAIL lines are its verdict).

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <iostream>
#include <limits>
#include <string>
#include <vector>

#include "mirrorcal/calib/calibrate.hpp"
#include "mirrorcal/datasets/cell.hpp"
#include "mirrorcal/datasets/simulator.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/metrics.hpp"
#include "mirrorcal/datasets/simulated_calibration.hpp"
#include "mirrorcal/calib/capture_problem.hpp"
#include "bench_util.hpp"

namespace {

using namespace mirrorcal;
using bench::Hostname;
using bench::Max;
using bench::Mean;
using bench::Median;
using bench::PassFail;
using bench::ReadFirstLine;
using bench::Std;


// Targets of the acceptance protocol (user-facing units, named as such).
constexpr double kTargetMedianRotDeg = 0.03;
constexpr double kTargetWorstRotDeg = 0.1;
constexpr double kTargetMedianTransMm = 1.0;
constexpr double kTargetMaxRadiusErrMm = 0.5;
constexpr double kTargetRigidRatio = 5.0;
constexpr double kTargetStdFactor = 2.0;
constexpr double kTargetSeconds = 2.0;

struct Flags {
  bool quick = false;
  int seeds = -1;  // -1: 10, or 3 with --quick
  std::string csv;
};

void Usage(const char* argv0) {
  std::printf("usage: %s [--quick] [--seeds N] [--csv FILE]\n", argv0);
}

bool ParseFlags(int argc, char** argv, Flags& f) {
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--quick") {
      f.quick = true;
    } else if (a == "--seeds" && i + 1 < argc) {
      char* end = nullptr;
      const long v = std::strtol(argv[++i], &end, 10);
      if (*end != '\0' || v < 2 || v > 1000) {
        std::fprintf(stderr, "--seeds: expected an integer in [2, 1000], got '%s'\n", argv[i]);
        return false;
      }
      f.seeds = static_cast<int>(v);
    } else if (a == "--csv" && i + 1 < argc) {
      f.csv = argv[++i];
    } else if (a == "-h" || a == "--help") {
      Usage(argv[0]);
      std::exit(0);
    } else {
      std::fprintf(stderr, "unknown or incomplete argument '%s'\n", a.c_str());
      return false;
    }
  }
  if (f.seeds < 0) f.seeds = f.quick ? 3 : 10;
  return true;
}

// One sweep value: a mirror displacement.
struct Case {
  std::string sweep;  // "horizontal", "vertical", "shift"
  double value = 0.0;  // deg for rotations, mm for the shift
  datasets::MirrorDisplacement displacement;
};

std::vector<Case> MakeCases(bool quick, const Vec3& nominal_normal) {
  std::vector<Case> cases;
  auto add_rot = [&](const char* sweep, double deg, bool horizontal) {
    Case c;
    c.sweep = sweep;
    c.value = deg;
    (horizontal ? c.displacement.rot_horizontal_rad : c.displacement.rot_vertical_rad) =
        deg * kDegToRad;
    cases.push_back(c);
  };
  const std::vector<double> h = quick ? std::vector<double>{-10.0, 0.0, 10.0}
                                      : std::vector<double>{-10.0, -7.5, -5.0, -2.5, 0.0,
                                                            2.5, 5.0, 7.5, 10.0};
  const std::vector<double> v = quick ? std::vector<double>{-5.0, 5.0}
                                      : std::vector<double>{-5.0, -2.5, 0.0, 2.5, 5.0};
  for (double deg : h) add_rot("horizontal", deg, true);
  for (double deg : v) add_rot("vertical", deg, false);
  for (double mm : {-20.0, 20.0}) {
    Case c;
    c.sweep = "shift";
    c.value = mm;
    c.displacement.translation_m = (mm * 1e-3) * nominal_normal;
    cases.push_back(c);
  }
  return cases;
}

struct MethodSpec {
  std::string name;
  calib::CalibrationOptions options;
};

std::vector<MethodSpec> MakeMethods() {
  std::vector<MethodSpec> m(3);
  m[0].name = "constrained/static";  // defaults
  m[1].name = "rigid(paper)";
  m[1].options.method = calib::Method::kRigid;
  m[2].name = "constrained/robot";
  m[2].options.selection = calib::PointSelection::kRobotOnly;
  return m;
}

struct Run {
  int case_index = 0;
  int method = 0;
  std::uint64_t seed = 0;
  calib::CalibrationSummary summary;
  geometry::MirrorError error;
  double radius_error_m = 0.0;
  double seconds = 0.0;  // wall time of Calibrate
};

// Spread of unit normals: sqrt(trace of their sample covariance). For small spreads this is
// the RMS angle to the mean normal, the same quantity as normal_std_rad (sqrt of the trace of
// the tangent 2x2 block of the reported covariance).
double NormalSpread(const std::vector<Vec3>& n) {
  if (n.size() < 2) return std::numeric_limits<double>::quiet_NaN();
  Vec3 m = Vec3::Zero();
  for (const Vec3& x : n) m += x;
  m /= static_cast<double>(n.size());
  double s = 0.0;
  for (const Vec3& x : n) s += (x - m).squaredNorm();
  return std::sqrt(s / static_cast<double>(n.size() - 1));
}

bool SameBits(double a, double b) { return std::memcmp(&a, &b, sizeof(double)) == 0; }
bool SameResult(const calib::CalibrationSummary& a, const calib::CalibrationSummary& b) {
  return SameBits(a.plane.n.x(), b.plane.n.x()) && SameBits(a.plane.n.y(), b.plane.n.y()) &&
         SameBits(a.plane.n.z(), b.plane.n.z()) && SameBits(a.plane.d, b.plane.d) &&
         SameBits(a.tilt_radius_m, b.tilt_radius_m);
}

// Observation-based summaries of a set of runs (converged runs only for the error stats).
struct Stats {
  int total = 0;
  int converged = 0;
  int radius_estimated = 0;  // converged runs that estimated r (else held at its prior = truth)
  double rot_median_deg = NAN, rot_worst_deg = NAN;
  double trans_median_mm = NAN, trans_worst_mm = NAN;
  double r_median_abs_mm = NAN, r_max_abs_mm = NAN;
  double t_median_s = NAN, t_max_s = NAN;
};

Stats Summarise(const std::vector<const Run*>& runs) {
  Stats s;
  std::vector<double> rot, trans, rerr, t;
  for (const Run* r : runs) {
    ++s.total;
    t.push_back(r->seconds);
    if (!r->summary.success) continue;
    ++s.converged;
    if (r->summary.radius_estimated) ++s.radius_estimated;
    rot.push_back(r->error.rotation_rad * kRadToDeg);
    trans.push_back(r->error.translation_m * 1e3);
    rerr.push_back(std::abs(r->radius_error_m) * 1e3);
  }
  s.rot_median_deg = Median(rot);
  s.rot_worst_deg = Max(rot);
  s.trans_median_mm = Median(trans);
  s.trans_worst_mm = Max(trans);
  s.r_median_abs_mm = Median(rerr);
  s.r_max_abs_mm = Max(rerr);
  s.t_median_s = Median(t);
  s.t_max_s = Max(t);
  return s;
}

void WriteCsvHeader(std::ostream& os) {
  os << "sweep,value,rot_horizontal_deg,rot_vertical_deg,shift_mm,seed,method,selection,"
        "tilts_deg,success,termination,failure_reason,rot_err_deg,trans_err_mm,"
        "normal_angle_deg,offset_err_mm,r_err_mm,est_nx,est_ny,est_nz,est_d_m,est_r_m,"
        "true_nx,true_ny,true_nz,true_d_m,true_r_m,radius_estimated,radius_observable,"
        "normal_std_rad,offset_std_m,radius_std_m,residual_rms_m,inliers,inlier_ratio,"
        "ransac_inliers,icp_iterations,outer_iterations,ceres_iterations,threads,seconds\n";
}

std::string CsvField(std::string s) {
  for (char& c : s)
    if (c == ',' || c == '\n' || c == '"') c = ';';
  return s;
}

void WriteCsvRow(std::ostream& os, const Case& c, const Run& r, const MethodSpec& m,
                 const std::string& tilts, const geometry::Plane& truth, double true_r) {
  const auto& s = r.summary;
  char buf[2048];
  std::snprintf(
      buf, sizeof(buf),
      "%s,%.3f,%.3f,%.3f,%.3f,%llu,%s,%s,%s,%d,%s,%s,%.9g,%.9g,%.9g,%.9g,%.9g,%.17g,%.17g,"
      "%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%d,%d,%.9g,%.9g,%.9g,%.9g,%d,%.6g,%d,%d,"
      "%d,%d,%d,%.6f\n",
      c.sweep.c_str(), c.value, c.displacement.rot_horizontal_rad * kRadToDeg,
      c.displacement.rot_vertical_rad * kRadToDeg,
      c.displacement.translation_m.dot(Vec3::UnitX()) * 1e3,
      static_cast<unsigned long long>(r.seed), m.name.c_str(),
      calib::ToString(m.options.selection), tilts.c_str(), s.success ? 1 : 0,
      CsvField(geometry::ToString(s.termination)).c_str(), CsvField(s.failure_reason).c_str(),
      r.error.rotation_rad * kRadToDeg, r.error.translation_m * 1e3,
      r.error.normal_angle_rad * kRadToDeg, r.error.offset_m * 1e3, r.radius_error_m * 1e3,
      s.plane.n.x(), s.plane.n.y(), s.plane.n.z(), s.plane.d, s.tilt_radius_m, truth.n.x(),
      truth.n.y(), truth.n.z(), truth.d, true_r, s.radius_estimated ? 1 : 0,
      s.radius_observable ? 1 : 0, s.normal_std_rad, s.offset_std_m, s.radius_std_m,
      s.residual_rms_m, s.inliers, s.inlier_ratio, s.ransac_inliers, s.icp_iterations,
      s.outer_iterations, s.ceres_iterations, m.options.threads, r.seconds);
  os << buf;
  os.flush();
}

}  // namespace

int main(int argc, char** argv) {
  Flags flags;
  if (!ParseFlags(argc, argv, flags)) {
    Usage(argv[0]);
    return 0;  // a benchmark: report, never fail the caller
  }
  const bool progress = isatty(STDERR_FILENO) != 0;
  // Library warnings and errors go to stderr (results stay on stdout).
  SetLogSink([](LogLevel level, const std::string& msg) {
    if (level >= LogLevel::kWarning) std::fprintf(stderr, "[mirrorcal] %s\n", msg.c_str());
  });

  const datasets::CellConfig cell = datasets::DefaultCell();
  const Vec3 nominal_normal = datasets::NominalMirror(cell, 0).plane().Canonical().n;
  const std::vector<Case> cases = MakeCases(flags.quick, nominal_normal);
  const std::vector<MethodSpec> methods = MakeMethods();
  const datasets::RenderOptions render;  // full resolution, noise and dropouts on
  const calib::CalibrationOptions defaults;

  std::ofstream csv;
  if (!flags.csv.empty()) {
    if (!bench::OpenCsv(flags.csv, &csv)) return 0;
    WriteCsvHeader(csv);
  }

  // ---- configuration ----
  std::printf("# bench_calibration: mirror calibration acceptance protocol\n\n");
  std::printf("configuration\n");
  std::printf("  host              %s, %s, %ld logical CPUs\n", Hostname().c_str(),
              ReadFirstLine("/proc/cpuinfo", "model name").c_str(), sysconf(_SC_NPROCESSORS_ONLN));
  std::printf("  load average      %s (at start)\n", ReadFirstLine("/proc/loadavg").c_str());
#ifdef NDEBUG
  std::printf("  build             optimised (NDEBUG), compiler %s\n", __VERSION__);
#else
  std::printf("  build             NOT optimised (assertions on), compiler %s\n", __VERSION__);
#endif
  std::printf("  mode              %s, %d seeds per sweep value (sensor noise seeds 1..%d)\n",
              flags.quick ? "--quick" : "full", flags.seeds, flags.seeds);
  std::printf("  cell              %s: %dx%d px (decimation %d), sigma_2m %.2f mm (%s), "
              "r %.1f mm, mirror n (%.0f, %.0f, %.0f) d %.3f m, %zu robot(s), %d box(es)\n",
              cell.name.c_str(), cell.sensor.width_px, cell.sensor.height_px, render.decimation,
              cell.sensor.sigma_2m_m * 1e3,
              cell.sensor.noise_model == datasets::NoiseModel::kQuadratic ? "quadratic" : "linear",
              cell.tilt.r_m * 1e3, nominal_normal.x(), nominal_normal.y(), nominal_normal.z(),
              datasets::NominalMirror(cell, 0).plane().Canonical().d, cell.robots.size(),
              cell.boxes.count);
  {
    const auto tilts = datasets::AutoReflectionTilts(cell, datasets::SceneState::FromCell(cell));
    std::printf("  scans             1 direct (tilt 0) + %zu reflection, auto tilts:", tilts.size());
    for (double t : tilts) std::printf(" %.4f", t * kRadToDeg);
    std::printf(" deg\n");
  }
  std::printf("  sweeps            ");
  for (std::size_t i = 0; i < cases.size(); ++i)
    std::printf("%s%s %+g%s", i ? ", " : "", cases[i].sweep.c_str(), cases[i].value,
                cases[i].sweep == "shift" ? " mm" : " deg");
  std::printf("\n");
  std::printf("  methods           (1) %s [default]  (2) %s [baseline]  (3) %s, "
              "all on the same data\n",
              methods[0].name.c_str(), methods[1].name.c_str(), methods[2].name.c_str());
  std::printf("  calib options     defaults (threads %d, seed %llu, huber %.1f mm, "
              "max_outer_iterations %d); timing = wall time of Calibrate only\n",
              defaults.threads, static_cast<unsigned long long>(defaults.seed),
              defaults.nls.huber_m * 1e3, defaults.nls.max_outer_iterations);
  std::printf("  total             %zu sweep values x %d seeds x %zu methods = %zu calibrations\n\n",
              cases.size(), flags.seeds, methods.size(),
              cases.size() * flags.seeds * methods.size());
  std::fflush(stdout);

  // ---- runs ----
  std::vector<Run> runs;
  std::vector<geometry::Plane> truths(cases.size());
  double sim_seconds = 0.0;
  std::string tilts_str;
  const auto t_start = std::chrono::steady_clock::now();
  const std::size_t total_sims = cases.size() * flags.seeds;
  std::size_t done_sims = 0;
  for (std::size_t ci = 0; ci < cases.size(); ++ci) {
    // Sweep values with the same displacement (the 0 deg of both rotation sweeps) share one
    // set of runs: identical data and, calibration being deterministic, identical results.
    std::size_t same = ci;
    for (std::size_t cj = 0; cj < ci; ++cj) {
      const auto& a = cases[cj].displacement;
      const auto& b = cases[ci].displacement;
      if (a.rot_horizontal_rad == b.rot_horizontal_rad && a.rot_vertical_rad == b.rot_vertical_rad &&
          a.translation_m == b.translation_m) {
        same = cj;
        break;
      }
    }
    if (same != ci) {
      truths[ci] = truths[same];
      const std::size_t n_before = runs.size();
      for (std::size_t i = 0; i < n_before; ++i) {
        if (runs[i].case_index != static_cast<int>(same)) continue;
        Run r = runs[i];
        r.case_index = static_cast<int>(ci);
        if (csv) WriteCsvRow(csv, cases[ci], r, methods[r.method], tilts_str, truths[ci], cell.tilt.r_m);
        runs.push_back(std::move(r));
      }
      done_sims += flags.seeds;
      continue;
    }
    for (int k = 1; k <= flags.seeds; ++k) {
      const std::uint64_t seed = static_cast<std::uint64_t>(k);
      const auto ts = std::chrono::steady_clock::now();
      const datasets::SimulatedCalibration sim =
          datasets::SimulateCalibration(cell, cases[ci].displacement, {}, seed, render);
      const calib::CalibrationProblem problem = calib::MakeCalibrationProblem(sim.cell, {sim.capture});
      sim_seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - ts).count();
      truths[ci] = sim.true_plane;
      tilts_str.clear();
      for (const auto& scan : problem.reflection_scans) {
        char b[32];
        std::snprintf(b, sizeof(b), "%s%.4f", tilts_str.empty() ? "" : ";", scan.tilt_rad * kRadToDeg);
        tilts_str += b;
      }
      for (std::size_t mi = 0; mi < methods.size(); ++mi) {
        Run r;
        r.case_index = static_cast<int>(ci);
        r.method = static_cast<int>(mi);
        r.seed = seed;
        const auto t0 = std::chrono::steady_clock::now();
        r.summary = calib::Calibrate(problem, methods[mi].options);
        r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        r.error = geometry::ComputeMirrorError(r.summary.plane.Canonical(), sim.true_plane);
        r.radius_error_m = r.summary.tilt_radius_m - sim.true_radius_m;
        if (csv) WriteCsvRow(csv, cases[ci], r, methods[mi], tilts_str, sim.true_plane, sim.true_radius_m);
        runs.push_back(std::move(r));
      }
      ++done_sims;
      if (progress) {
        const double el = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
        std::fprintf(stderr, "\r[%zu/%zu] %s %+g seed %d  %.0f s elapsed, ~%.0f s left   ",
                     done_sims, total_sims, cases[ci].sweep.c_str(), cases[ci].value, k, el,
                     el / done_sims * (total_sims - done_sims));
      }
    }
  }
  if (progress) std::fprintf(stderr, "\n");
  const double total_seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();

  auto select = [&](int method, int case_index) {
    std::vector<const Run*> out;
    for (const Run& r : runs)
      if (r.method == method && (case_index < 0 || r.case_index == case_index)) out.push_back(&r);
    return out;
  };

  // ---- per sweep value ----
  std::printf("per sweep value (error stats over converged runs; conv = converged/runs; r est = "
              "converged runs that estimated r, the others hold it at its prior, which equals "
              "the simulated truth)\n");
  for (std::size_t mi = 0; mi < methods.size(); ++mi) {
    std::printf("\n  method (%zu) %s\n", mi + 1, methods[mi].name.c_str());
    std::printf("  %-10s %8s | %5s | %12s %12s | %13s | %13s %12s %5s\n", "sweep", "value", "conv",
                "rot med[deg]", "rot max[deg]", "trans med[mm]", "|r err|med[mm]", "max[mm]",
                "r est");
    for (std::size_t ci = 0; ci < cases.size(); ++ci) {
      const Stats s = Summarise(select(static_cast<int>(mi), static_cast<int>(ci)));
      char val[32];
      std::snprintf(val, sizeof(val), "%+g%s", cases[ci].value, cases[ci].sweep == "shift" ? "mm" : "deg");
      char conv[16];
      std::snprintf(conv, sizeof(conv), "%d/%d", s.converged, s.total);
      std::printf("  %-10s %8s | %5s | %12.4f %12.4f | %13.3f | %13.3f %12.3f %5d\n",
                  cases[ci].sweep.c_str(), val, conv, s.rot_median_deg, s.rot_worst_deg,
                  s.trans_median_mm, s.r_median_abs_mm, s.r_max_abs_mm, s.radius_estimated);
    }
  }

  // ---- overall ----
  std::vector<Stats> overall;
  for (std::size_t mi = 0; mi < methods.size(); ++mi) overall.push_back(Summarise(select(static_cast<int>(mi), -1)));
  std::printf("\noverall (all sweep values and seeds; error stats over converged runs)\n");
  std::printf("  %-26s", "");
  for (const auto& m : methods) std::printf(" %20s", m.name.c_str());
  std::printf("\n");
  auto row = [&](const char* label, auto getter, const char* fmt) {
    std::printf("  %-26s", label);
    for (const Stats& s : overall) {
      char b[64];
      std::snprintf(b, sizeof(b), fmt, getter(s));
      std::printf(" %20s", b);
    }
    std::printf("\n");
  };
  std::printf("  %-26s", "converged");
  for (const Stats& s : overall) {
    char b[64];
    std::snprintf(b, sizeof(b), "%d/%d (%.1f%%)", s.converged, s.total, 100.0 * s.converged / std::max(1, s.total));
    std::printf(" %20s", b);
  }
  std::printf("\n");
  row("median rot err [deg]", [](const Stats& s) { return s.rot_median_deg; }, "%.4f");
  row("worst rot err [deg]", [](const Stats& s) { return s.rot_worst_deg; }, "%.4f");
  row("median trans err [mm]", [](const Stats& s) { return s.trans_median_mm; }, "%.3f");
  row("worst trans err [mm]", [](const Stats& s) { return s.trans_worst_mm; }, "%.3f");
  row("median |r err| [mm]", [](const Stats& s) { return s.r_median_abs_mm; }, "%.3f");
  row("max |r err| [mm]", [](const Stats& s) { return s.r_max_abs_mm; }, "%.3f");
  row("runs that estimated r", [](const Stats& s) { return s.radius_estimated; }, "%d");
  row("median time [s]", [](const Stats& s) { return s.t_median_s; }, "%.3f");
  row("max time [s]", [](const Stats& s) { return s.t_max_s; }, "%.3f");
  std::printf("  %-26s", "ratio med rot / default");
  for (const Stats& s : overall) std::printf(" %19.2fx", s.rot_median_deg / overall[0].rot_median_deg);
  std::printf("\n");

  // Failures, named, so a convergence miss can be diagnosed.
  bool any_fail = false;
  for (const Run& r : runs) {
    if (r.summary.success) continue;
    if (!any_fail) std::printf("\nfailed runs\n");
    any_fail = true;
    std::printf("  (%d) %-20s %s %+g seed %llu: %s %s\n", r.method + 1, methods[r.method].name.c_str(),
                cases[r.case_index].sweep.c_str(), cases[r.case_index].value,
                static_cast<unsigned long long>(r.seed), geometry::ToString(r.summary.termination),
                r.summary.failure_reason.c_str());
  }

  // ---- uncertainty honesty ----
  // Reported: mean over seeds of the std from the summary's covariance. Observed: sample std
  // across seeds of the estimate (normal: RMS angle to the mean normal, see NormalSpread).
  // Ratio = reported / observed; 1 is honest, > 1 pessimistic, < 1 overconfident. The spread
  // measures noise only; "rms/truth" is the RMS error against the truth (noise + bias) over the
  // reported std, for the normal.
  std::printf("\nuncertainty honesty (ratio = mean reported std / observed std across seeds; target in [%.1f, %.1f])\n",
              1.0 / kTargetStdFactor, kTargetStdFactor);
  std::vector<double> worst_ratio(3, 1.0);  // normal, offset, r: farthest from 1 (log scale), default method
  std::vector<int> in_band(3, 0), counted(3, 0), unassessable(3, 0);
  for (std::size_t mi = 0; mi < methods.size(); ++mi) {
    std::printf("\n  method (%zu) %s\n", mi + 1, methods[mi].name.c_str());
    std::printf("  %-10s %8s | %8s %8s %6s %9s | %8s %8s %6s | %8s %8s %6s\n", "sweep", "value",
                "n rep", "n obs", "ratio", "rms/truth", "d rep", "d obs", "ratio", "r rep", "r obs",
                "ratio");
    std::printf("  %-10s %8s | %8s %8s %6s %9s | %8s %8s %6s | %8s %8s %6s\n", "", "",
                "[mdeg]", "[mdeg]", "", "", "[mm]", "[mm]", "", "[mm]", "[mm]", "");
    for (std::size_t ci = 0; ci < cases.size(); ++ci) {
      std::vector<double> nrep, drep, rrep, d, r, nerr2;
      std::vector<Vec3> n;
      for (const Run* run : select(static_cast<int>(mi), static_cast<int>(ci))) {
        if (!run->summary.success) continue;
        const auto& s = run->summary;
        const geometry::Plane p = s.plane.Canonical();
        nrep.push_back(s.normal_std_rad);
        drep.push_back(s.offset_std_m);
        if (s.radius_estimated) rrep.push_back(s.radius_std_m);
        n.push_back(p.n);
        d.push_back(p.d);
        r.push_back(s.tilt_radius_m);
        nerr2.push_back(run->error.normal_angle_rad * run->error.normal_angle_rad);
      }
      const double n_obs = NormalSpread(n), d_obs = Std(d), r_obs = Std(r);
      // A zero reported std means the method reports no covariance (the rigid method).
      const double n_rep = Mean(nrep) > 0.0 ? Mean(nrep) : NAN;
      const double d_rep = Mean(drep) > 0.0 ? Mean(drep) : NAN;
      const double r_rep = rrep.size() == r.size() ? Mean(rrep) : NAN;
      const double ratios[3] = {n_rep / n_obs, d_rep / d_obs, r_rep / r_obs};
      char val[32];
      std::snprintf(val, sizeof(val), "%+g%s", cases[ci].value, cases[ci].sweep == "shift" ? "mm" : "deg");
      std::printf("  %-10s %8s | %8.3f %8.3f %6.2f %9.2f | %8.4f %8.4f %6.2f | %8.4f %8.4f %6.2f\n",
                  cases[ci].sweep.c_str(), val, n_rep * kRadToDeg * 1e3, n_obs * kRadToDeg * 1e3,
                  ratios[0], std::sqrt(Mean(nerr2)) / n_rep, d_rep * 1e3, d_obs * 1e3, ratios[1],
                  r_rep * 1e3, r_obs * 1e3, ratios[2]);
      if (mi != 0) continue;
      for (int q = 0; q < 3; ++q) {
        ++counted[q];
        if (!std::isfinite(ratios[q]) || ratios[q] <= 0.0) {
          ++unassessable[q];  // no reported std (e.g. r held at its prior in some seeds)
          continue;
        }
        if (ratios[q] >= 1.0 / kTargetStdFactor && ratios[q] <= kTargetStdFactor) ++in_band[q];
        if (std::isfinite(worst_ratio[q]) &&
            std::abs(std::log(ratios[q])) > std::abs(std::log(worst_ratio[q])))
          worst_ratio[q] = ratios[q];
      }
    }
  }

  // ---- determinism ----
  // One case rerun with threads = 1 and threads = 2 for every method; plane and r must be
  // bitwise identical to each other and to the sweep's run of the same data.
  std::printf("\ndeterminism (bitwise plane n, d and r; threads 1 vs 2, and vs the sweep run)\n");
  bool det_default_ok = true;
  {
    std::size_t ci = 0;
    for (std::size_t i = 0; i < cases.size(); ++i)
      if (cases[i].sweep == "horizontal" && cases[i].value == 5.0) ci = i;
    if (cases[ci].sweep != "horizontal" || cases[ci].value != 5.0)
      for (std::size_t i = 0; i < cases.size(); ++i)
        if (cases[i].sweep == "horizontal" && cases[i].value == 10.0) ci = i;
    const std::uint64_t seed = 1;
    const datasets::SimulatedCalibration sim =
        datasets::SimulateCalibration(cell, cases[ci].displacement, {}, seed, render);
    const calib::CalibrationProblem problem = calib::MakeCalibrationProblem(sim.cell, {sim.capture});
    for (std::size_t mi = 0; mi < methods.size(); ++mi) {
      calib::CalibrationOptions o1 = methods[mi].options, o2 = methods[mi].options;
      o1.threads = 1;
      o2.threads = 2;
      const calib::CalibrationSummary s1 = calib::Calibrate(problem, o1);
      const calib::CalibrationSummary s2 = calib::Calibrate(problem, o2);
      const Run* sweep_run = nullptr;
      for (const Run& r : runs)
        if (r.method == static_cast<int>(mi) && r.case_index == static_cast<int>(ci) && r.seed == seed)
          sweep_run = &r;
      const bool t12 = SameResult(s1, s2);
      const bool rep = sweep_run && SameResult(s1, sweep_run->summary);
      if (mi == 0) det_default_ok = t12 && rep;
      std::printf("  (%zu) %-20s %s %+g deg seed %llu: threads 1 vs 2 %s, repeat %s "
                  "(n = %.17g %.17g %.17g, d = %.17g, r = %.17g)\n",
                  mi + 1, methods[mi].name.c_str(), cases[ci].sweep.c_str(), cases[ci].value,
                  static_cast<unsigned long long>(seed), PassFail(t12), PassFail(rep),
                  s1.plane.n.x(), s1.plane.n.y(), s1.plane.n.z(), s1.plane.d, s1.tilt_radius_m);
    }
  }

  // ---- targets (default method) ----
  const Stats& def = overall[0];
  const Stats& rig = overall[1];
  const double ratio = rig.rot_median_deg / def.rot_median_deg;
  std::printf("\ntargets (method (1) %s unless stated)\n", methods[0].name.c_str());
  std::printf("  %s  convergence rate               %.1f%% (%d/%d), required 100%%\n",
              PassFail(def.converged == def.total), 100.0 * def.converged / std::max(1, def.total),
              def.converged, def.total);
  std::printf("  %s  median rotational error        %.4f deg, target <= %.2f deg\n",
              PassFail(def.rot_median_deg <= kTargetMedianRotDeg), def.rot_median_deg, kTargetMedianRotDeg);
  std::printf("  %s  worst rotational error         %.4f deg, target <= %.2f deg\n",
              PassFail(def.rot_worst_deg <= kTargetWorstRotDeg), def.rot_worst_deg, kTargetWorstRotDeg);
  std::printf("  %s  median translational error     %.3f mm, target <= %.1f mm\n",
              PassFail(def.trans_median_mm <= kTargetMedianTransMm), def.trans_median_mm, kTargetMedianTransMm);
  std::printf("  %s  max |r error|                  %.3f mm, target <= %.1f mm\n",
              PassFail(def.r_max_abs_mm <= kTargetMaxRadiusErrMm), def.r_max_abs_mm, kTargetMaxRadiusErrMm);
  std::printf("  %s  median rot error rigid/default %.2fx, target >= %.0fx\n",
              PassFail(ratio >= kTargetRigidRatio), ratio, kTargetRigidRatio);
  const char* names[3] = {"normal", "offset", "radius"};
  for (int q = 0; q < 3; ++q)
    std::printf("  %s  uncertainty honesty (%s)  %d/%d sweep values within %.0fx, farthest ratio %.2f, "
                "%d not assessable\n",
                PassFail(in_band[q] == counted[q] && counted[q] > 0), names[q], in_band[q], counted[q],
                kTargetStdFactor, worst_ratio[q], unassessable[q]);
  std::printf("  %s  time per calibration           median %.3f s, max %.3f s, target <= %.1f s\n",
              PassFail(def.t_max_s <= kTargetSeconds), def.t_median_s, def.t_max_s, kTargetSeconds);
  for (std::size_t mi = 1; mi < methods.size(); ++mi)
    std::printf("  %s  time per calibration (%zu) %-8s median %.3f s, max %.3f s, target <= %.1f s\n",
                PassFail(overall[mi].t_max_s <= kTargetSeconds), mi + 1,
                mi == 1 ? "rigid" : "robot", overall[mi].t_median_s, overall[mi].t_max_s, kTargetSeconds);
  std::printf("  %s  determinism (threads 1 vs 2, repeat)\n", PassFail(det_default_ok));
  std::printf("\nwall time: %.0f s total, %.0f s simulating; load average at end %s\n", total_seconds,
              sim_seconds, ReadFirstLine("/proc/loadavg").c_str());
  return 0;
}
