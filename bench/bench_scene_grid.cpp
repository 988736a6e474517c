// Calibration accuracy and uncertainty over varied scenes (docs/accuracy.md, "Over varied
// scenes"): the acceptance targets, the honesty of the reported standard deviations, the
// noise-free bias, and the error over the full-data Cramér-Rao bound.
//
// Each scene is drawn from the scene grid (datasets/scene_grid.hpp: mirror tip, yaw and shift,
// robot pose, box count and placement, noise seed), rendered at full resolution on the default
// cell (one direct and two auto-tilt reflection scans) and calibrated with the default options.
// Errors are against the simulator's truth (geometry::ComputeMirrorError).
//
// Honesty: z = |error| / reported std, per quantity (normal: angle between the normals over
// normal_std_rad; offset: |d error| / offset_std_m; r: |r error| / radius_std_m where r was
// estimated). For an honest Gaussian report the percentiles are those printed as "expected"
// (|N(0, 1)| for d and r; the angle of a 2-D isotropic normal over sqrt(trace) for n) and the
// RMS of z is 1. The target: RMS z within [0.5, 2].
//
// Bound: the rotational error of H_m over the Cramér-Rao bound computed from all the capture's
// overlapping points, the surface a nuisance measured by the direct scan (information_bound.hpp;
// a noise-free rendering gives the true normals).
//
// Usage: bench_scene_grid [--scenes N] [--first K] [--grid-seed S] [--noise-free] [--quick]
//                         [--tip-max-deg X] [--yaw-max-deg Y] [--no-bound] [--csv FILE]
//                         [--realism PRESET] [--rounds-only] [--no-tangential-gate]
//                         [--anchor point|mean|quadric] [--misfit-terms] [--seeds K]
//   --seeds K     K noise seeds per scene (the first is the grid's own, the bound computed once
//                 per scene): the error over the bound per scene as the RMS over its seeds, the
//                 estimator's efficiency scene by scene (one draw's ratio is mostly the draw)
//   --anchor A    stage 7's tangent-plane anchor (calib::SurfaceAnchor; default quadric)
//   --surface-fit pca|inverse-depth  stage 7's tangent-plane fit (calib::SurfaceFit)
//   --jacobian-bins H  dense.jacobian_half_bins (0: the residual's own normal, as before)
//   --dense-rounds N   dense.rounds (stage 7's associations, each followed by one step)
//   --oracle N    the bound's check instead of the grid run (RunOracle): N noise seeds per scene
//                 (3 scenes unless --scenes), noise on the direct scan only / the reflection
//                 scans only / both, the oracle estimator against its predicted std;
//                 --oracle-calibrate runs the calibration on the same captures, --oracle-pca H
//                 adds the oracle with the normals of the noisy (2H+1)^2 window;
//                 --oracle-noise direct|reflection|both runs only that split;
//                 --oracle-grid-seeds draws the N seeds as --seeds N does (the grid's own, then
//                 the others), so the oracle runs on exactly the draws of the efficiency run
//   --misfit-terms  print every statistic of the model check (calib::ModelMisfit, on by default)
//                 per scene, with its shift of the calibration and the check's time
//   --rounds-only, --no-tangential-gate  the estimator without stage 7 / without the tangential
//                 gate of the rounds (both: the estimator before the bias was found)
//   --quick       20 scenes (unless --scenes is given)
//   --noise-free  render without range noise: the targets become the bias bound (every scene
//                 <= 0.002 deg and <= 0.1 mm); honesty and bound are skipped
//   --realism P   one departure from the estimator's model (ApplyRealism below); errors are
//                 against the simulator's truth: the front glass face, the true tilt radius
// Results go to stdout, a progress line to stderr when it is a terminal. Exit code 0 whatever
// the outcome (a benchmark: the PASS/FAIL lines are its verdict).
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <random>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <string>
#include <vector>

#include "bench_util.hpp"
#include "information_bound.hpp"
#include "realism.hpp"
#include "mirrorcal/calib/calibrate.hpp"
#include "mirrorcal/calib/capture_problem.hpp"
#include "mirrorcal/datasets/scene_grid.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/metrics.hpp"

namespace {

using namespace mirrorcal;
using bench::Max;
using bench::Median;
using bench::PassFail;
using bench::Quantile;
using bench::Rms;

struct Flags {
  int scenes = -1;
  int first = 0;
  std::uint64_t grid_seed = 1;
  bool noise_free = false;
  bool quick = false;
  bool bound = true;
  double tip_max_deg = NAN, yaw_max_deg = NAN;
  std::string realism = "none";
  std::string csv;
  bool rounds_only = false;  // --rounds-only: no stage 7 (dense.enabled = false)
  std::string anchor;  // --anchor point|mean|quadric: dense.anchor
  bool misfit_terms = false;  // --misfit-terms: run the model check, print every term
  bool no_tangential = false;  // --no-tangential-gate: nls.tangential_gate_factor = 0
  double tangential_factor = NAN;  // --tangential-gate F: nls.tangential_gate_factor = F
  int oracle_seeds = 0;  // --oracle N: the bound's check over N noise seeds per scene
  bool oracle_calibrate = false;  // --oracle-calibrate: the calibration on the same captures too
  int jacobian_bins = -1;  // --jacobian-bins H: dense.jacobian_half_bins
  int dense_rounds = -1;   // --dense-rounds N: dense.rounds
  std::string surface_fit;  // --surface-fit pca|inverse-depth: dense.surface_fit
  int oracle_pca = 0;  // --oracle-pca H: also the oracle with stage 7's estimated normals
  int oracle_noise = -1;  // --oracle-noise direct|reflection|both: only that split (-1: all)
  bool oracle_grid_seeds = false;  // --oracle-grid-seeds: the seeds of --seeds, not others
  int seeds = 1;  // --seeds K: K noise seeds per scene (the first is the grid's own)
};

using bench::ApplyRealism;
using bench::kRealismPresets;

bool ParseFlags(int argc, char** argv, Flags& f) {
  auto number = [&](int& i, double lo, double hi, double* out) {
    if (i + 1 >= argc) return false;
    char* end = nullptr;
    const double v = std::strtod(argv[++i], &end);
    if (*end != '\0' || !(v >= lo && v <= hi)) {
      std::fprintf(stderr, "%s: expected a number in [%g, %g], got '%s'\n", argv[i - 1], lo, hi,
                   argv[i]);
      return false;
    }
    *out = v;
    return true;
  };
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    double v = 0.0;
    if (a == "--scenes") {
      if (!number(i, 1, 100000, &v)) return false;
      f.scenes = static_cast<int>(v);
    } else if (a == "--first") {
      if (!number(i, 0, 1e9, &v)) return false;
      f.first = static_cast<int>(v);
    } else if (a == "--grid-seed") {
      if (!number(i, 0, 1e15, &v)) return false;
      f.grid_seed = static_cast<std::uint64_t>(v);
    } else if (a == "--tip-max-deg") {
      if (!number(i, 0, 30, &f.tip_max_deg)) return false;
    } else if (a == "--yaw-max-deg") {
      if (!number(i, 0, 30, &f.yaw_max_deg)) return false;
    } else if (a == "--misfit-terms") {
      f.misfit_terms = true;
    } else if (a == "--anchor" && i + 1 < argc) {
      f.anchor = argv[++i];
      if (f.anchor != "point" && f.anchor != "mean" && f.anchor != "quadric") {
        std::fprintf(stderr, "--anchor: expected point, mean or quadric, got '%s'\n", f.anchor.c_str());
        return false;
      }
    } else if (a == "--oracle" && i + 1 < argc) {
      f.oracle_seeds = std::atoi(argv[++i]);
      if (f.oracle_seeds < 1) return false;
    } else if (a == "--dense-rounds" && i + 1 < argc) {
      if (!number(i, 1, 1000, &v)) return false;
      f.dense_rounds = static_cast<int>(v);
    } else if (a == "--jacobian-bins" && i + 1 < argc) {
      f.jacobian_bins = std::atoi(argv[++i]);
    } else if (a == "--surface-fit" && i + 1 < argc) {
      f.surface_fit = argv[++i];
      if (f.surface_fit != "pca" && f.surface_fit != "inverse-depth") return false;
    } else if (a == "--oracle-noise" && i + 1 < argc) {
      const std::string w = argv[++i];
      f.oracle_noise = w == "direct" ? 0 : w == "reflection" ? 1 : w == "both" ? 2 : -2;
      if (f.oracle_noise == -2) {
        std::fprintf(stderr, "--oracle-noise: expected direct, reflection or both\n");
        return false;
      }
    } else if (a == "--oracle-pca" && i + 1 < argc) {
      f.oracle_pca = std::atoi(argv[++i]);
    } else if (a == "--seeds") {
      if (!number(i, 1, 1000, &v)) return false;
      f.seeds = static_cast<int>(v);
    } else if (a == "--oracle-calibrate") {
      f.oracle_calibrate = true;
    } else if (a == "--oracle-grid-seeds") {
      f.oracle_grid_seeds = true;
    } else if (a == "--noise-free") {
      f.noise_free = true;
    } else if (a == "--quick") {
      f.quick = true;
    } else if (a == "--no-bound") {
      f.bound = false;
    } else if (a == "--rounds-only") {
      f.rounds_only = true;
    } else if (a == "--no-tangential-gate") {
      f.no_tangential = true;
    } else if (a == "--tangential-gate") {
      if (!number(i, 0, 100, &f.tangential_factor)) return false;
    } else if (a == "--realism" && i + 1 < argc) {
      f.realism = argv[++i];
      datasets::CellConfig probe = datasets::DefaultCell();
      if (!ApplyRealism(f.realism, &probe)) {
        std::fprintf(stderr, "--realism: unknown preset '%s' (one of: %s)\n", f.realism.c_str(),
                     kRealismPresets);
        return false;
      }
    } else if (a == "--csv" && i + 1 < argc) {
      f.csv = argv[++i];
    } else {
      std::fprintf(stderr, "unknown or incomplete argument '%s'\n", a.c_str());
      return false;
    }
  }
  if (f.scenes < 0) f.scenes = f.quick ? 20 : 100;
  if (f.noise_free) f.bound = false;
  if (f.noise_free && f.seeds > 1) {
    std::fprintf(stderr, "--seeds: noise seeds mean nothing with --noise-free\n");
    return false;
  }
  return true;
}

struct Result {
  datasets::SceneSample scene;
  int seed_index = 0;  // --seeds: which of the scene's noise seeds (0: the grid's own)
  calib::CalibrationSummary summary;
  geometry::MirrorError error;
  double offset_error_m = 0.0, radius_error_m = 0.0;
  double seconds = 0.0;
  bench::InformationBound bound;
  bench::EffectivePlane effective;  // the glass's, or the range error's (from `fusion`)
  bench::FusionCheck fusion;        // range error only
  geometry::MirrorError eff_error;
};

void PrintPercentiles(const char* name, const std::vector<double>& z, const char* expected) {
  std::printf("  %-8s n %4zu | p50 %6.2f  p90 %6.2f  p95 %6.2f  max %6.2f | RMS %5.2f %s | "
              "expected %s\n",
              name, z.size(), Quantile(z, 0.5), Quantile(z, 0.9), Quantile(z, 0.95), Max(z),
              Rms(z), PassFail(Rms(z) >= 0.5 && Rms(z) <= 2.0), expected);
}

// --seeds K: the estimator's efficiency scene by scene. For each scene, the RMS over its K noise
// seeds of the rotational error of H_m over the scene's bound. An efficient, unbiased estimator
// has per-draw error^2 / bound^2 ~ chi2_2 / 2 (the error of a 2-D normal, isotropic in the
// bound's metric), so the per-scene RMS over K draws is distributed as sqrt(chi2_2K / 2K); its
// quantiles are printed beside the observed ones (Monte Carlo, 200 000 draws). A scene whose RMS
// is far above that distribution is one where the estimator leaves information unused or is
// biased; a single draw's ratio mostly measures the draw.
void PrintPerSceneEfficiency(const std::vector<Result>& results, int seeds) {
  std::vector<double> per_scene;
  std::printf("\nerror over the bound per scene, RMS over its %d noise seeds (converged runs; a "
              "scene with a failed seed is left out)\n  scene:ratio", seeds);
  for (std::size_t i = 0; i + static_cast<std::size_t>(seeds) <= results.size();
       i += static_cast<std::size_t>(seeds)) {
    double sum = 0.0;
    bool ok = true;
    for (int k = 0; k < seeds; ++k) {
      const Result& r = results[i + static_cast<std::size_t>(k)];
      if (!r.summary.success || !r.bound.ok) {
        ok = false;
        break;
      }
      const double e = r.error.rotation_rad / r.bound.rotation_std_rad;
      sum += e * e;
    }
    if (!ok) continue;
    per_scene.push_back(std::sqrt(sum / seeds));
    std::printf(" %d:%.2f", results[i].scene.index, per_scene.back());
  }
  std::printf("\n");
  std::mt19937_64 rng(12345);
  std::normal_distribution<double> g(0.0, 1.0);
  std::vector<double> expected(200000);
  for (double& x : expected) {
    double c = 0.0;
    for (int k = 0; k < 2 * seeds; ++k) {
      const double z = g(rng);
      c += z * z;
    }
    x = std::sqrt(c / (2.0 * seeds));
  }
  const double p_above_2 =
      static_cast<double>(std::count_if(expected.begin(), expected.end(),
                                        [](double x) { return x > 2.0; })) /
      static_cast<double>(expected.size());
  std::printf("  %s  median %.2f (goal <= 1.25)   p90 %.2f   %s  worst %.2f (goal <= 2)   n %zu\n",
              PassFail(Median(per_scene) <= 1.25), Median(per_scene), Quantile(per_scene, 0.9),
              PassFail(Max(per_scene) <= 2.0), Max(per_scene), per_scene.size());
  std::printf("  (efficient: sqrt(chi2_%d / %d): median %.2f, p90 %.2f, P(> 2) = %.2g)\n",
              2 * seeds, 2 * seeds, Quantile(expected, 0.5), Quantile(expected, 0.9), p_above_2);
}

// --oracle N: a check of the bound. Per scene, N noise seeds; each rendering is split into three
// captures: noise on the direct scan only, on the reflection scans only, on both (the other scans
// from the noise-free rendering: same pixels, the dropouts do not depend on the noise). For each,
// the oracle estimator (information_bound.hpp: stage 7's Gauss-Newton with the association, the
// normals and the surface at the truth) and, with --oracle-calibrate, the calibration. Over the
// seeds, RMS of the rotational error over the predicted std: 1 where the prediction is right.
void RunOracle(const datasets::CellConfig& cell, const std::vector<datasets::SceneSample>& scenes,
               const datasets::RenderOptions& clean, const calib::CalibrationOptions& options,
               const Flags& flags) {
  const char* const kNames[3] = {"direct only", "reflection only", "both"};
  // Per configuration, over all (scene, seed): squared error over squared predicted std.
  std::vector<double> oracle_z2[3], calib_z2[3], calib_over_bound, calib_over_independent,
      oracle_over_bound, oracle_over_independent, pca_z2;
  std::printf("oracle check: %d noise seeds per scene; rot errors in mdeg; predicted = the\n"
              "oracle's covariance with the shared direct noise counted\n\n",
              flags.oracle_seeds);
  for (const datasets::SceneSample& base : scenes) {
    const datasets::SimulatedCalibration sim0 = datasets::SimulateScene(cell, base, clean);
    const bench::InformationBound bound = bench::ComputeInformationBound(sim0);
    if (!bound.ok) continue;
    const bench::BoundStd* pred[3] = {&bound.oracle_predicted_direct,
                                      &bound.oracle_predicted_reflection, &bound.oracle_predicted};
    std::printf("scene %d: %d virtual + %d tilted-direct residuals in %d direct pixels "
                "(residuals per pixel, residual-weighted mean %.2f)\n",
                base.index, bound.virtual_points, bound.tilted_direct_points, bound.direct_pixels,
                bound.mean_points_per_pixel);
    std::printf("  rot std [mdeg]: bound (surface unknown) %.3f, independent-residual bound %.3f, "
                "known surface %.3f; oracle predicted: direct %.3f, reflection %.3f, both %.3f\n",
                bound.rotation_std_rad * kRadToDeg * 1e3,
                bound.independent.rotation_std_rad * kRadToDeg * 1e3,
                bound.known_surface.rotation_std_rad * kRadToDeg * 1e3,
                pred[0]->rotation_std_rad * kRadToDeg * 1e3,
                pred[1]->rotation_std_rad * kRadToDeg * 1e3,
                pred[2]->rotation_std_rad * kRadToDeg * 1e3);
    for (int s = 0; s < flags.oracle_seeds; ++s) {
      datasets::SceneSample scene = base;
      // The grid run's draws (--seeds) or seeds of their own.
      scene.noise_seed =
          flags.oracle_grid_seeds
              ? base.noise_seed + 0x9E3779B97F4A7C15ULL * static_cast<std::uint64_t>(s)
              : base.noise_seed + 7919ull * static_cast<std::uint64_t>(s + 1);
      datasets::RenderOptions noisy_render = clean;
      noisy_render.noise = true;
      const datasets::SimulatedCalibration noisy = datasets::SimulateScene(cell, scene, noisy_render);
      std::printf("  seed %d:", s);
      for (int c = 0; c < 3; ++c) {
        if (flags.oracle_noise >= 0 && c != flags.oracle_noise) continue;
        const bool direct = c != 1, reflection = c != 0;
        const bench::OracleError oe = bench::ComputeOracleError(sim0, noisy, direct, reflection);
        const double p = pred[c]->rotation_std_rad;
        if (oe.ok) oracle_z2[c].push_back(std::pow(oe.rotation_error_rad / p, 2));
        if (c == 2 && oe.ok) {
          oracle_over_bound.push_back(oe.rotation_error_rad / bound.rotation_std_rad);
          oracle_over_independent.push_back(oe.rotation_error_rad /
                                            bound.independent.rotation_std_rad);
        }
        std::printf("  %s: oracle %.3f", kNames[c], oe.rotation_error_rad * kRadToDeg * 1e3);
        if (flags.oracle_calibrate) {
          datasets::SimulatedCalibration mixed = noisy;
          for (std::size_t k = 0; k < mixed.capture.scans.size(); ++k)
            if ((k == 0 && !direct) || (k > 0 && !reflection))
              mixed.capture.scans[k].points = sim0.capture.scans[k].points;
          const calib::CalibrationProblem problem =
              calib::MakeCalibrationProblem(mixed.cell, {mixed.capture});
          const calib::CalibrationSummary sum = calib::Calibrate(problem, options);
          const double err = sum.success ? geometry::ComputeMirrorError(sum.plane.Canonical(),
                                                                        mixed.true_plane)
                                               .rotation_rad
                                         : NAN;
          if (std::isfinite(err)) calib_z2[c].push_back(std::pow(err / p, 2));
          if (c == 2 && std::isfinite(err)) {
            calib_over_bound.push_back(err / bound.rotation_std_rad);
            calib_over_independent.push_back(err / bound.independent.rotation_std_rad);
          }
          std::printf(", calibration %.3f", err * kRadToDeg * 1e3);
        }
        std::printf(";");
      }
      if (flags.oracle_pca > 0) {
        const bench::OracleError oe = bench::ComputeOracleError(sim0, noisy, true, false, flags.oracle_pca);
        if (oe.ok) pca_z2.push_back(std::pow(oe.rotation_error_rad / pred[0]->rotation_std_rad, 2));
        std::printf("  direct only, PCA normals: oracle %.3f (%+.3f %+.3f mdeg);",
                    oe.rotation_error_rad * kRadToDeg * 1e3, oe.delta(0) * kRadToDeg * 1e3,
                    oe.delta(1) * kRadToDeg * 1e3);
      }
      std::printf("\n");
      std::fflush(stdout);
    }
  }
  auto rms = [](const std::vector<double>& z2) {
    double s = 0;
    for (double v : z2) s += v;
    return z2.empty() ? NAN : std::sqrt(s / z2.size());
  };
  std::printf("\nsummary: RMS over scenes and seeds of rot. error / the oracle's predicted std "
              "(1 = the prediction holds)\n");
  for (int c = 0; c < 3; ++c)
    std::printf("  %-16s oracle %.2f (n %zu)   calibration %.2f (n %zu)\n", kNames[c],
                rms(oracle_z2[c]), oracle_z2[c].size(), rms(calib_z2[c]), calib_z2[c].size());
  if (flags.oracle_pca > 0)
    std::printf("  direct only, PCA normals (%dx%d): oracle %.2f (n %zu)\n", 2 * flags.oracle_pca + 1,
                2 * flags.oracle_pca + 1, rms(pca_z2), pca_z2.size());
  std::printf("error over the bound, both noises (median / worst; efficient: 0.83 / -):\n");
  std::printf("  oracle       surface-unknown bound %.2f / %.2f   independent-residual bound %.2f / %.2f\n",
              Median(oracle_over_bound), Max(oracle_over_bound), Median(oracle_over_independent),
              Max(oracle_over_independent));
  if (flags.oracle_calibrate)
    std::printf("  calibration  surface-unknown bound %.2f / %.2f   independent-residual bound %.2f / %.2f\n",
                Median(calib_over_bound), Max(calib_over_bound), Median(calib_over_independent),
                Max(calib_over_independent));
}

}  // namespace

int main(int argc, char** argv) {
  Flags flags;
  if (!ParseFlags(argc, argv, flags)) {
    std::fprintf(stderr,
                 "usage: %s [--scenes N] [--first K] [--grid-seed S] [--noise-free] [--quick] "
                 "[--tip-max-deg X] [--yaw-max-deg Y] [--no-bound] [--csv FILE] "
                 "[--realism PRESET] [--rounds-only] [--no-tangential-gate] [--anchor point|mean|quadric] [--misfit-terms] [--seeds K]\n",
                 argv[0]);
    return 0;
  }
  const bool progress = isatty(STDERR_FILENO) != 0;
  // Warnings and errors to stderr; MIRRORCAL_LOG=debug (as for the CLI) prints every message,
  // the per-stage laps of each calibration included.
  const char* log_env = std::getenv("MIRRORCAL_LOG");
  const bool log_all = log_env != nullptr && std::string(log_env) == "debug";
  SetLogSink([log_all](LogLevel level, const std::string& msg) {
    if (log_all || level >= LogLevel::kWarning) std::fprintf(stderr, "[mirrorcal] %s\n", msg.c_str());
  });
  datasets::CellConfig cell = datasets::DefaultCell();
  const datasets::CellConfig ideal_cell = cell;
  ApplyRealism(flags.realism, &cell);
  const bool range_error = cell.simulation.range_error.scale != 0.0 ||
                           cell.simulation.range_error.bias_m != 0.0;
  if (flags.realism != "none") flags.bound = false;  // the bound assumes the ideal model
  datasets::SceneGridOptions grid;
  grid.seed = flags.grid_seed;
  if (std::isfinite(flags.tip_max_deg)) grid.tip_max_rad = flags.tip_max_deg * kDegToRad;
  if (std::isfinite(flags.yaw_max_deg)) grid.yaw_max_rad = flags.yaw_max_deg * kDegToRad;
  datasets::RenderOptions render;
  render.noise = !flags.noise_free;
  datasets::RenderOptions clean = render;
  clean.noise = false;
  calib::CalibrationOptions options;
  if (flags.rounds_only) options.dense.enabled = false;
  if (flags.misfit_terms) options.misfit.enabled = true;
  if (flags.anchor == "point") options.dense.anchor = calib::SurfaceAnchor::kPoint;
  if (flags.anchor == "mean") options.dense.anchor = calib::SurfaceAnchor::kMean;
  if (flags.anchor == "quadric") options.dense.anchor = calib::SurfaceAnchor::kQuadric;
  if (flags.jacobian_bins >= 0) options.dense.jacobian_half_bins = flags.jacobian_bins;
  if (flags.dense_rounds >= 0) options.dense.rounds = flags.dense_rounds;
  if (flags.surface_fit == "pca") options.dense.surface_fit = calib::SurfaceFit::kPca;
  if (flags.surface_fit == "inverse-depth")
    options.dense.surface_fit = calib::SurfaceFit::kInverseDepth;
  if (flags.no_tangential) options.nls.tangential_gate_factor = 0.0;
  if (std::isfinite(flags.tangential_factor))
    options.nls.tangential_gate_factor = flags.tangential_factor;

  if (flags.oracle_seeds > 0) {
    if (flags.scenes < 0) flags.scenes = 3;
    RunOracle(cell, datasets::DrawScenes(cell, grid, flags.scenes, flags.first), clean, options,
              flags);
    return 0;
  }
  std::printf("# bench_scene_grid: calibration over varied scenes\n\nconfiguration\n");
  std::printf("  host              %s, %s, %ld logical CPUs, load %s\n", bench::Hostname().c_str(),
              bench::ReadFirstLine("/proc/cpuinfo", "model name").c_str(),
              sysconf(_SC_NPROCESSORS_ONLN), bench::ReadFirstLine("/proc/loadavg").c_str());
  std::printf("  cell              %s, %dx%d px, sigma_2m %.2f mm%s, r %.1f mm\n",
              cell.name.c_str(), cell.sensor.width_px, cell.sensor.height_px,
              cell.sensor.sigma_2m_m * 1e3, flags.noise_free ? " (rendered WITHOUT noise)" : "",
              cell.tilt.r_m * 1e3);
  std::printf("  scenes            %d from index %d, grid seed %llu: tip +-%.1f deg, yaw +-%.1f "
              "deg, shift +-%.0f mm (+-%.0f mm in plane), %d-%d boxes, robot pose spread "
              "(%.0f, %.0f, %.0f, %.0f, %.0f, %.0f) deg\n",
              flags.scenes, flags.first, static_cast<unsigned long long>(flags.grid_seed),
              grid.tip_max_rad * kRadToDeg, grid.yaw_max_rad * kRadToDeg, grid.shift_max_m * 1e3,
              grid.in_plane_shift_max_m * 1e3, grid.min_boxes, grid.max_boxes,
              grid.joint_spread_rad[0] * kRadToDeg, grid.joint_spread_rad[1] * kRadToDeg,
              grid.joint_spread_rad[2] * kRadToDeg, grid.joint_spread_rad[3] * kRadToDeg,
              grid.joint_spread_rad[4] * kRadToDeg, grid.joint_spread_rad[5] * kRadToDeg);
  std::printf("  noise seeds       %d per scene%s\n", flags.seeds,
              flags.seeds > 1 ? " (the grid's own, then others; the bound once per scene)" : "");
  std::printf("  realism           %s (--realism: %s)\n", flags.realism.c_str(), kRealismPresets);
  std::printf("  calibration       defaults (threads %d)%s%s; time = wall time of Calibrate\n",
              options.threads, flags.rounds_only ? ", stage 7 off (--rounds-only)" : "",
              flags.no_tangential ? ", no tangential gate (--no-tangential-gate)" : "");
  std::printf("  bound             %s\n\n",
              flags.bound ? "full-data Cramér-Rao bound per scene (noise-free re-rendering)"
                          : "not computed");
  std::fflush(stdout);

  std::ofstream csv;
  if (!flags.csv.empty()) {
    if (!bench::OpenCsv(flags.csv, &csv)) return 0;
    csv << "scene,tip_deg,yaw_deg,shift_mm,boxes,success,termination,rot_err_deg,trans_err_mm,"
           "normal_err_deg,offset_err_mm,r_err_mm,normal_std_deg,offset_std_mm,r_std_mm,"
           "radius_estimated,inliers,seconds,bound_rot_deg,bound_offset_mm,bound_r_mm,"
           "bound_points,misfit_max_z,misfit_worst,misfit_flagged,eff_rot_err_deg,eff_trans_err_mm,"
           "eff_offset_err_mm,seed_index,noise_seed\n";
  }

  std::printf("%6s %7s %7s %7s %5s | %4s %9s %8s | %6s %6s %6s | %8s %6s | %s\n", "scene",
              "tip", "yaw", "shift", "boxes", "ok", "rot[deg]", "trans[mm]", "z_n", "z_d", "z_r",
              "err/bnd", "t[s]", "misfit max|z| (term)");
  std::vector<Result> results;
  const auto t_start = std::chrono::steady_clock::now();
  const std::vector<datasets::SceneSample> scenes =
      datasets::DrawScenes(cell, grid, flags.scenes, flags.first);
  // --seeds K: each scene K times, with the grid's noise seed and K - 1 others.
  std::vector<datasets::SceneSample> draws;
  for (const datasets::SceneSample& scene : scenes)
    for (int k = 0; k < flags.seeds; ++k) {
      datasets::SceneSample d = scene;
      d.noise_seed = scene.noise_seed + 0x9E3779B97F4A7C15ULL * static_cast<std::uint64_t>(k);
      draws.push_back(d);
    }
  bench::InformationBound scene_bound;  // computed with a scene's first seed, kept for the rest
  for (std::size_t draw = 0; draw < draws.size(); ++draw) {
    const datasets::SceneSample& scene = draws[draw];
    const int seed_index = static_cast<int>(draw % static_cast<std::size_t>(flags.seeds));
    Result res;
    res.scene = scene;
    res.seed_index = seed_index;
    const datasets::SimulatedCalibration sim = datasets::SimulateScene(cell, scene, render);
    const calib::CalibrationProblem problem = calib::MakeCalibrationProblem(sim.cell, {sim.capture});
    const auto t0 = std::chrono::steady_clock::now();
    res.summary = calib::Calibrate(problem, options);
    res.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    res.error = geometry::ComputeMirrorError(res.summary.plane.Canonical(), sim.true_plane);
    res.offset_error_m = res.summary.plane.Canonical().d - sim.true_plane.d;
    res.radius_error_m = res.summary.tilt_radius_m - sim.true_radius_m;
    res.effective = bench::GlassEffectivePlane(sim);
    if (res.effective.ok)
      res.eff_error = geometry::ComputeMirrorError(res.summary.plane.Canonical(), res.effective.plane);
    // A range error: the plane the sensed data are consistent with (bench::ComputeFusionCheck,
    // from noise-free renderings of the ideal and the ranged cell), the estimate against it.
    if (range_error) {
      const datasets::SimulatedCalibration truth = datasets::SimulateScene(ideal_cell, scene, clean);
      const datasets::SimulatedCalibration sensed = datasets::SimulateScene(cell, scene, clean);
      res.fusion = bench::ComputeFusionCheck(truth, sensed, res.summary.plane, res.summary.tilt_radius_m);
      if (res.fusion.ok) {
        res.effective.ok = true;
        res.effective.plane = res.fusion.effective_plane;
        res.effective.mean_shift_m = res.fusion.effective_plane.d - sim.true_plane.d;
        res.eff_error = geometry::ComputeMirrorError(res.summary.plane.Canonical(), res.effective.plane);
      }
    }
    // The bound depends on the scene, not on the noise draw: once per scene.
    if (flags.bound && seed_index == 0)
      scene_bound = bench::ComputeInformationBound(
          flags.noise_free ? sim : datasets::SimulateScene(cell, scene, clean));
    if (flags.bound) res.bound = scene_bound;
    const auto& s = res.summary;
    const double tip = scene.displacement.rot_horizontal_rad * kRadToDeg;
    const double yaw = scene.displacement.rot_vertical_rad * kRadToDeg;
    const double shift =
        scene.displacement.translation_m.dot(datasets::NominalMirror(cell, 0).normal) * 1e3;
    const double z_n = s.normal_std_rad > 0 ? res.error.normal_angle_rad / s.normal_std_rad : NAN;
    const double z_d = s.offset_std_m > 0 ? std::abs(res.offset_error_m) / s.offset_std_m : NAN;
    const double z_r = s.radius_estimated && s.radius_std_m > 0
                           ? std::abs(res.radius_error_m) / s.radius_std_m
                           : NAN;
    const double err_bound = res.bound.ok ? res.error.rotation_rad / res.bound.rotation_std_rad : NAN;
    std::printf(
        "%6s %+7.2f %+7.2f %+7.1f %5d | %4s %9.5f %8.4f | %6.2f %6.2f %6.2f | %8.2f %6.2f | %6.1f %s%s\n",
        (std::to_string(scene.index) +
         (flags.seeds > 1 ? "." + std::to_string(seed_index) : std::string()))
            .c_str(),
        tip, yaw, shift, scene.box_count, s.success ? "yes" : "NO",
        res.error.rotation_rad * kRadToDeg, res.error.translation_m * 1e3, z_n, z_d, z_r, err_bound,
        res.seconds, s.misfit.computed ? s.misfit.max_abs_z : NAN,
        s.misfit.computed ? s.misfit.worst.c_str() : "(off)",
        s.misfit.flagged ? (" FLAGGED by " + s.misfit.flagged_term).c_str()
                         : (s.misfit.significant ? " (significant, below the minimum effect)" : ""));
    if (!s.success) std::printf("       failed: %s\n", s.failure_reason.c_str());
    if (res.fusion.ok) {
      const double scale = cell.simulation.range_error.scale;
      std::printf("       range error: effective plane d %+.3f mm from the true one (scale alone, "
                  "analytic: s d = %+.3f mm), r %+.3f mm; estimate against it: rot %.5f deg, "
                  "trans %.4f mm, d %+.3f mm\n",
                  (res.fusion.effective_plane.d - sim.true_plane.d) * 1e3,
                  scale * sim.true_plane.d * 1e3,
                  (res.fusion.effective_radius_m - sim.true_radius_m) * 1e3,
                  res.eff_error.rotation_rad * kRadToDeg, res.eff_error.translation_m * 1e3,
                  (res.summary.plane.Canonical().d - res.fusion.effective_plane.d) * 1e3);
      std::printf("       fused cloud, RMS m.(X - q) over %d virtual points [mm]: vs the sensed "
                  "direct surface: true plane %.3f, estimate %.3f, effective %.3f; vs the true "
                  "world: true plane %.3f, estimate %.3f, effective %.3f\n",
                  res.fusion.virtual_points, res.fusion.rms_vs_direct_true_m * 1e3,
                  res.fusion.rms_vs_direct_estimate_m * 1e3,
                  res.fusion.rms_vs_direct_effective_m * 1e3, res.fusion.rms_vs_world_true_m * 1e3,
                  res.fusion.rms_vs_world_estimate_m * 1e3,
                  res.fusion.rms_vs_world_effective_m * 1e3);
    } else if (res.effective.ok)
      std::printf("       against the glass's effective plane (moved back %.2f mm): rot %.5f deg, "
                  "trans %.4f mm\n",
                  res.effective.mean_shift_m * 1e3, res.eff_error.rotation_rad * kRadToDeg,
                  res.eff_error.translation_m * 1e3);
    if (flags.misfit_terms && s.misfit.computed) {
      std::printf("       misfit:");
      for (const calib::MisfitTerm& term : s.misfit.terms)
        std::printf(" %s %.4g+-%.2g %s (z %.1f; shift %.2g deg %.2g mm r %.2g mm%s);",
                    term.name.c_str(), term.value, term.std, term.unit.c_str(), term.z(),
                    term.shift_rotation_deg, term.shift_translation_mm, term.shift_radius_mm,
                    term.matters ? ", matters" : "");
      std::printf(" (%d groups; free-space contradiction %.4f of %d judged, structure support %.3f;"
                  " check %.0f ms = %.1f%% of the calibration)\n", s.misfit.groups,
                  s.free_space_contradiction, s.free_space_judged, s.structure_support,
                  s.misfit.seconds * 1e3, 100.0 * s.misfit.seconds / res.seconds);
    }
    if (csv) {
      char buf[1024];
      std::snprintf(buf, sizeof(buf),
                    "%d,%.4f,%.4f,%.3f,%d,%d,%s,%.9g,%.9g,%.9g,%.9g,%.9g,%.9g,%.9g,%.9g,%d,%d,"
                    "%.4f,%.9g,%.9g,%.9g,%d,%.4g,%s,%d,%.9g,%.9g,%.9g,%d,%llu\n",
                    scene.index, tip, yaw, shift, scene.box_count, s.success ? 1 : 0,
                    geometry::ToString(s.termination), res.error.rotation_rad * kRadToDeg,
                    res.error.translation_m * 1e3, res.error.normal_angle_rad * kRadToDeg,
                    res.offset_error_m * 1e3, res.radius_error_m * 1e3,
                    s.normal_std_rad * kRadToDeg, s.offset_std_m * 1e3, s.radius_std_m * 1e3,
                    s.radius_estimated ? 1 : 0, s.inliers, res.seconds,
                    res.bound.rotation_std_rad * kRadToDeg, res.bound.offset_std_m * 1e3,
                    res.bound.radius_std_m * 1e3, res.bound.virtual_points, s.misfit.max_abs_z,
                    s.misfit.worst.c_str(), s.misfit.flagged ? 1 : 0,
                    res.effective.ok ? res.eff_error.rotation_rad * kRadToDeg : NAN,
                    res.effective.ok ? res.eff_error.translation_m * 1e3 : NAN,
                    res.effective.ok ? (res.summary.plane.Canonical().d - res.effective.plane.d) * 1e3 : NAN,
                    seed_index, static_cast<unsigned long long>(scene.noise_seed));
      csv << buf;
      csv.flush();
    }
    std::fflush(stdout);
    results.push_back(std::move(res));
    if (progress) {
      const double el =
          std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
      std::fprintf(stderr, "\r[%zu/%zu] %.0f s elapsed   ", results.size(), draws.size(), el);
    }
  }
  if (progress) std::fprintf(stderr, "\n");

  std::vector<double> rot, trans, rerr, t, zn, zd, zr, eb, std_over_bound, bound_points, misfit_z,
      misfit_ms, misfit_share;
  int converged = 0, flagged = 0, significant = 0;
  for (const Result& r : results) {
    t.push_back(r.seconds);
    if (!r.summary.success) continue;
    ++converged;
    if (r.summary.misfit.computed) misfit_z.push_back(r.summary.misfit.max_abs_z);
    if (r.summary.misfit.flagged) ++flagged;
    if (r.summary.misfit.significant) ++significant;
    if (r.summary.misfit.computed) {
      misfit_ms.push_back(r.summary.misfit.seconds * 1e3);
      misfit_share.push_back(100.0 * r.summary.misfit.seconds / r.seconds);
    }
    rot.push_back(r.error.rotation_rad * kRadToDeg);
    trans.push_back(r.error.translation_m * 1e3);
    rerr.push_back(std::abs(r.radius_error_m) * 1e3);
    const auto& s = r.summary;
    if (s.normal_std_rad > 0) zn.push_back(r.error.normal_angle_rad / s.normal_std_rad);
    if (s.offset_std_m > 0) zd.push_back(std::abs(r.offset_error_m) / s.offset_std_m);
    if (s.radius_estimated && s.radius_std_m > 0)
      zr.push_back(std::abs(r.radius_error_m) / s.radius_std_m);
    if (r.bound.ok) {
      eb.push_back(r.error.rotation_rad / r.bound.rotation_std_rad);
      std_over_bound.push_back(s.normal_std_rad / r.bound.normal_std_rad);
      bound_points.push_back(r.bound.virtual_points);
    }
  }
  const int n = static_cast<int>(results.size());
  std::printf("\nsummary over %d runs (%d scenes x %d noise seeds; error statistics over "
              "converged runs)\n",
              n, flags.scenes, flags.seeds);
  std::printf("  converged                 %d/%d\n", converged, n);
  std::printf("  rotational error [deg]    median %.5f  worst %.5f\n", Median(rot), Max(rot));
  std::printf("  translational error [mm]  median %.4f  worst %.4f\n", Median(trans), Max(trans));
  std::printf("  |r error| [mm]            median %.4f  max %.4f\n", Median(rerr), Max(rerr));
  std::printf("  time [s]                  median %.3f  max %.3f\n", Median(t), Max(t));
  if (options.misfit.enabled)
  {
    std::printf("  model misfit max |z|      median %.1f  max %.1f; significant %d/%d (|z| > %.1f), "
                "flagged %d/%d (significant and a shift > %.3g deg / %.3g mm / r %.3g mm)\n",
                Median(misfit_z), Max(misfit_z), significant, converged, options.misfit.z_limit,
                flagged, converged, options.misfit.min_rotation_deg,
                options.misfit.min_translation_mm, options.misfit.min_radius_mm);
    std::printf("  model check time [ms]     median %.0f  max %.0f; share of the calibration's "
                "time median %.1f%%  max %.1f%%\n",
                Median(misfit_ms), Max(misfit_ms), Median(misfit_share), Max(misfit_share));
  }
  std::printf("\ntargets\n");
  std::printf("  %s  convergence 100%%             %d/%d\n", PassFail(converged == n), converged, n);
  if (flags.noise_free) {
    std::printf("  %s  noise-free bias: every scene <= 0.002 deg   worst %.5f deg\n",
                PassFail(Max(rot) <= 0.002), Max(rot));
    std::printf("  %s  noise-free bias: every scene <= 0.1 mm      worst %.4f mm\n",
                PassFail(Max(trans) <= 0.1), Max(trans));
  } else {
    std::printf("  %s  median rotational error <= 0.03 deg    %.5f\n", PassFail(Median(rot) <= 0.03), Median(rot));
    std::printf("  %s  worst rotational error <= 0.1 deg      %.5f\n", PassFail(Max(rot) <= 0.1), Max(rot));
    std::printf("  %s  median translation <= 1 mm            %.4f\n", PassFail(Median(trans) <= 1.0), Median(trans));
    std::printf("  %s  max |r error| <= 0.5 mm               %.4f\n", PassFail(Max(rerr) <= 0.5), Max(rerr));
    std::printf("  %s  max time <= 2 s                       %.3f\n", PassFail(Max(t) <= 2.0), Max(t));
    std::printf("\nhonesty (z = |error| / reported std; target RMS z in [0.5, 2])\n");
    PrintPercentiles("normal", zn, "p50 0.83 p90 1.52 p95 1.73 RMS 1");
    PrintPercentiles("offset", zd, "p50 0.67 p90 1.64 p95 1.96 RMS 1");
    PrintPercentiles("radius", zr, "p50 0.67 p90 1.64 p95 1.96 RMS 1");
  }
  if (!eb.empty()) {
    std::printf("\nerror over the full-data bound (rotational error of H_m / its Cramér-Rao std)\n");
    std::printf("  %s  median %.2f (goal <= 1.25)   p90 %.2f   %s  worst %.2f (goal <= 2)\n",
                PassFail(Median(eb) <= 1.25), Median(eb), Quantile(eb, 0.9),
                PassFail(Max(eb) <= 2.0), Max(eb));
    std::printf("  reported normal std / bound: median %.2f; overlapping virtual points in the "
                "bound: median %.0f\n",
                Median(std_over_bound), Median(bound_points));
    std::printf("  (an efficient estimator has err/bound distributed as sqrt(chi2_2 / 2): "
                "median 0.83, p90 1.52, P(> 2) = 1.8 %%)\n");
  }
  if (flags.seeds > 1 && !eb.empty()) PrintPerSceneEfficiency(results, flags.seeds);
  return 0;
}
