// Per-stage error of the calibration on noise-free captures of varied scenes (diagnostic).
//
// For each scene of the grid (datasets/scene_grid.hpp), rendered WITHOUT range noise:
//   calibrate   the full pipeline (defaults): error after RANSAC and at the end;
//   at truth    the selection and association made with the TRUE plane and radius, then one
//               joint solve from the truth with those pairs fixed. With noise-free data and an
//               exact cost this stays at the truth: whatever it moves is the cost model's bias
//               (tangent planes, normals, sampling), not the association or the search;
//   rounds      the joint refinement's association rounds started from the truth.
// Residuals at the truth are summarised per source kind (floor / structure of the virtual and
// tilted-direct clouds): their mean is the bias each group pulls with.
//
// --stage7 K: per scene, on its first K noise seeds as bench_scene_grid --seeds draws them, stage 7
// (RefineDense) alone from two starts, the rounds' estimate and the truth, with 2, 8 and 30
// rounds: where the two starts meet is stage 7's fixed point, how fast they get there its
// convergence (docs/accuracy.md, "Stage 7 converged: the fixed point, not the search").
// With --noise-where direct|reflection|all each draw is first calibrated with the SAME draw's
// noise on the direct scan only, on the reflection scans only, or (all) both and each alone: which
// scans' noise a bad draw's error comes from (docs/accuracy.md, "Stage 7 weighted");
// --seed-index K takes only the K-th seed, --calibrate-only skips the runs of stage 7 alone.
// --dense-weights P sets dense.weight_range_exponent (0: unweighted), --direct-share S
// dense.weight_direct_share.
//
// Usage: bench_bias [--scenes N] [--first K] [--seed S] [--noise] [--stage7 K] ...
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "internal.hpp"
#include "realism.hpp"
#include "dense_refinement.hpp"
#include "joint_refinement.hpp"
#include "start_search.hpp"
#include "mirrorcal/calib/calibrate.hpp"
#include "mirrorcal/calib/capture_problem.hpp"
#include "mirrorcal/datasets/scene_grid.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/metrics.hpp"

namespace {
using namespace mirrorcal;

struct Group {
  double sum = 0, sum2 = 0;
  int n = 0;
  void Add(double e) { sum += e, sum2 += e * e, ++n; }
  double Mean() const { return n ? sum / n : NAN; }
  double Rms() const { return n ? std::sqrt(sum2 / n) : NAN; }
};

void Print(const char* what, const geometry::Plane& est, const geometry::Plane& truth, double r,
           double r_true) {
  const geometry::MirrorError e = geometry::ComputeMirrorError(est, truth);
  std::printf("  %-22s rot %.5f deg  trans %.4f mm  normal %.5f deg  offset %+.4f mm  r %+.4f mm\n",
              what, e.rotation_rad * kRadToDeg, e.translation_m * 1e3,
              e.normal_angle_rad * kRadToDeg, (est.Canonical().d - truth.Canonical().d) * 1e3,
              (r - r_true) * 1e3);
}

// `sim` re-rendered with the noise of one side only: the direct scan (direct) or the reflection
// scans. The per-pixel noise hash depends on the scan, not on the other scans, so the noise kept
// is the full draw's.
void KeepNoiseOf(datasets::SimulatedCalibration& sim, const datasets::RenderOptions& render,
                 bool direct) {
  const datasets::Simulator simulator(sim.cell);
  for (std::size_t sc = 0; sc < sim.capture.scans.size(); ++sc) {
    datasets::RenderOptions ro = render;
    ro.noise = (sc == 0) == direct;
    ro.scan_index = sc;
    datasets::RenderedScan r = simulator.Render(sim.capture.scans[sc].tilt_rad, ro);
    sim.capture.scans[sc] = std::move(r.scan);
    sim.capture.truth[sc] = std::move(r.truth);
  }
}

}  // namespace

int main(int argc, char** argv) {
  int scenes = 6, first = 0;
  std::uint64_t seed = 1;
  bool noise = false;
  int spread = 0;
  int stage7 = 0;
  int only_seed = -1;           // --seed-index K: with --stage7, only that noise seed
  bool calibrate_only = false;  // --calibrate-only: with --stage7, no runs of stage 7 alone
  bool verbose = false;
  bool support_profile = false;
  std::string realism = "none";
  // With --spread: which scans get range noise (direct, reflection, both); with --stage7 the
  // calibration of each draw with its noise on those scans (or "all": the three in turn).
  std::string noise_where = "both";
  calib::CalibrationOptions o;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--scenes" && i + 1 < argc) scenes = std::atoi(argv[++i]);
    else if (a == "--first" && i + 1 < argc) first = std::atoi(argv[++i]);
    else if (a == "--seed" && i + 1 < argc) seed = std::strtoull(argv[++i], nullptr, 10);
    else if (a == "--noise") noise = true;
    else if (a == "--dense-rounds" && i + 1 < argc) o.dense.rounds = std::atoi(argv[++i]);
    else if (a == "--dense-iterations" && i + 1 < argc) o.dense.iterations = std::atoi(argv[++i]);
    else if (a == "--dense-tangential" && i + 1 < argc) o.dense.tangential_gate_factor = std::atof(argv[++i]);
    else if (a == "--verbose") verbose = true;
    else if (a == "--misfit") o.misfit.enabled = true;
    else if (a == "--support-profile") support_profile = true;
    else if (a == "--realism" && i + 1 < argc) realism = argv[++i];
    else if (a == "--threads" && i + 1 < argc) o.threads = std::atoi(argv[++i]);
    else if (a == "--tile" && i + 1 < argc) o.dense.cluster_tile_bins = std::atoi(argv[++i]);
    else if (a == "--normal-bins" && i + 1 < argc) o.dense.normal_half_bins = std::atoi(argv[++i]);
    else if (a == "--noise-where" && i + 1 < argc) noise_where = argv[++i];
    else if (a == "--jacobian-bins" && i + 1 < argc) o.dense.jacobian_half_bins = std::atoi(argv[++i]);
    else if (a == "--surface-fit" && i + 1 < argc)
      o.dense.surface_fit = std::string(argv[++i]) == "pca" ? calib::SurfaceFit::kPca
                                                            : calib::SurfaceFit::kInverseDepth;
    else if (a == "--spread" && i + 1 < argc) spread = std::atoi(argv[++i]);
    else if (a == "--huber-mm" && i + 1 < argc) o.nls.huber_m = 1e-3 * std::atof(argv[++i]);
    else if (a == "--stage7" && i + 1 < argc) stage7 = std::atoi(argv[++i]);
    else if (a == "--seed-index" && i + 1 < argc) only_seed = std::atoi(argv[++i]);
    else if (a == "--calibrate-only") calibrate_only = true;
    else if (a == "--dense-weights" && i + 1 < argc) o.dense.weight_range_exponent = std::atof(argv[++i]);
    else if (a == "--direct-share" && i + 1 < argc) o.dense.weight_direct_share = std::atof(argv[++i]);
    else if (a == "--max-structure" && i + 1 < argc) o.select.max_structure_points = std::atoi(argv[++i]);
    else if (a == "--max-target" && i + 1 < argc) o.select.max_target_points = std::atoi(argv[++i]);
    else if (a == "--normal-radius-mm" && i + 1 < argc) o.select.normal_radius_m = 1e-3 * std::atof(argv[++i]);
    else if (a == "--max-spread-mm" && i + 1 < argc) o.select.max_normal_spread_m = 1e-3 * std::atof(argv[++i]);
    else {
      std::fprintf(stderr, "usage: %s [--scenes N] [--first K] [--seed S] [--noise] [--stage7 K] ...\n", argv[0]);
      return 2;
    }
  }
  SetLogSink([verbose](LogLevel level, const std::string& msg) {
    if (verbose || level >= LogLevel::kWarning) std::fprintf(stderr, "[mirrorcal] %s\n", msg.c_str());
  });
  datasets::CellConfig cell = datasets::DefaultCell();
  if (!bench::ApplyRealism(realism, &cell)) {
    std::fprintf(stderr, "--realism: unknown preset '%s' (one of: %s)\n", realism.c_str(),
                 bench::kRealismPresets);
    return 2;
  }
  datasets::SceneGridOptions grid;
  grid.seed = seed;
  datasets::RenderOptions render;
  render.noise = noise;
  std::printf("# bench_bias: %d scenes from %d, grid seed %llu, noise %s\n", scenes, first,
              static_cast<unsigned long long>(seed), noise ? "on" : "off");
  for (datasets::SceneSample s : datasets::DrawScenes(cell, grid, scenes, first)) {
    if (stage7 > 0) {
      // Stage 7 from two starts (the rounds' estimate and the truth) with more and more rounds,
      // on the scene's noise seeds as bench_scene_grid --seeds draws them.
      std::printf("%s\n", datasets::Describe(s).c_str());
      const std::uint64_t base_seed = s.noise_seed;
      for (int k = 0; k < stage7; ++k) {
        s.noise_seed = base_seed + 0x9E3779B97F4A7C15ULL * static_cast<std::uint64_t>(k);
        if (only_seed >= 0 && k != only_seed) continue;
        datasets::RenderOptions ro = render;
        ro.noise = true;
        datasets::SimulatedCalibration sim = datasets::SimulateScene(cell, s, ro);
        std::printf(" seed index %d\n", k);
        for (const char* where_c : {"both", "direct", "reflection"}) {
          const std::string where = where_c;
          if (noise_where != "all" && where != noise_where) continue;
          // The same draw with the noise of some scans only.
          datasets::SimulatedCalibration part = sim;
          if (where != "both") KeepNoiseOf(part, ro, where == "direct");
          const calib::CalibrationSummary c =
              calib::Calibrate(calib::MakeCalibrationProblem(part.cell, {part.capture}), o);
          Print(("calibrate, noise " + where).c_str(), c.plane, sim.true_plane, c.tilt_radius_m,
                sim.true_radius_m);
        }
        if (calibrate_only) continue;
        const calib::CalibrationProblem problem = calib::MakeCalibrationProblem(sim.cell, {sim.capture});
        const calib::CalibrationSummary full = calib::Calibrate(problem, o);
        Print("calibrate", full.plane, sim.true_plane, full.tilt_radius_m, sim.true_radius_m);
        calib::CalibrationOptions no_dense = o;
        no_dense.dense.enabled = false;
        const calib::CalibrationSummary rounds = calib::Calibrate(problem, no_dense);
        Print("rounds", rounds.plane, sim.true_plane, rounds.tilt_radius_m, sim.true_radius_m);
        calib::internal::Scene scene = calib::internal::SplitScans(problem, o);
        calib::internal::DenseTarget target(calib::internal::DirectIndex(scene, problem, o.threads));
        const calib::internal::State starts[2] = {{rounds.plane, rounds.tilt_radius_m},
                                                  {sim.true_plane, sim.true_radius_m}};
        const char* names[2] = {"from rounds", "from truth"};
        for (int st = 0; st < 2; ++st)
          for (const int R : {2, 8, 30}) {
            calib::CalibrationOptions oo = o;
            oo.dense.rounds = R;
            oo.misfit.enabled = false;
                // The gate: stage 7's floor, 4 x 1.4826 x a 1.5 mm median of the rounds' residuals.
            const calib::internal::DenseResult d = calib::internal::RefineDense(
                scene, target, problem, starts[st], 0.009, true, oo);
            char label[64];
            std::snprintf(label, sizeof(label), "%s, %d rounds", names[st], R);
            Print(label, d.state.plane, sim.true_plane, d.state.r, sim.true_radius_m);
          }
        std::fflush(stdout);
      }
      continue;
    }
    if (spread > 0) {
      // The spread over noise seeds of one scene against the reported std.
      std::printf("%s\n", datasets::Describe(s).c_str());
      std::vector<double> en[3], eo, er, sn, so, sr;
      for (int k = 0; k < spread; ++k) {
        s.noise_seed = 1000 + k;
        datasets::SimulatedCalibration sim = datasets::SimulateScene(cell, s, render);
        if (noise_where != "both") KeepNoiseOf(sim, render, noise_where == "direct");
        const calib::CalibrationSummary sum =
            calib::Calibrate(calib::MakeCalibrationProblem(sim.cell, {sim.capture}), o);
        if (!sum.success) continue;
        {
          calib::CalibrationOptions sparse = o;
          sparse.dense.enabled = false;
          const calib::CalibrationSummary s2 =
              calib::Calibrate(calib::MakeCalibrationProblem(sim.cell, {sim.capture}), sparse);
          const geometry::MirrorError e1 = geometry::ComputeMirrorError(sum.plane, sim.true_plane);
          const geometry::MirrorError e2 = geometry::ComputeMirrorError(s2.plane, sim.true_plane);
          std::printf("    seed %d: with dense offset %+.4f mm normal %.5f deg | sparse offset %+.4f mm normal %.5f deg | dense pairs %d\n",
                      k, (sum.plane.Canonical().d - sim.true_plane.d) * 1e3, e1.normal_angle_rad * kRadToDeg,
                      (s2.plane.Canonical().d - sim.true_plane.d) * 1e3, e2.normal_angle_rad * kRadToDeg,
                      sum.points.dense_virtual);
          std::printf("      dense tilted-direct pairs %d, sparse pairs %d\n", sum.points.dense_tilted_direct, s2.inliers);
        }
        Vec3 n = sum.plane.Canonical().n - sim.true_plane.Canonical().n;
        for (int a = 0; a < 3; ++a) en[a].push_back(n[a]);
        eo.push_back(sum.plane.Canonical().d - sim.true_plane.Canonical().d);
        er.push_back(sum.tilt_radius_m - sim.true_radius_m);
        sn.push_back(sum.normal_std_rad);
        so.push_back(sum.offset_std_m);
        sr.push_back(sum.radius_std_m);
      }
      auto mean = [](const std::vector<double>& v) {
        double m = 0; for (double x : v) m += x; return v.empty() ? NAN : m / v.size(); };
      auto sd = [&](const std::vector<double>& v) {
        const double m = mean(v); double q = 0; for (double x : v) q += (x - m) * (x - m);
        return v.size() < 2 ? NAN : std::sqrt(q / (v.size() - 1)); };
      const double nspread = std::sqrt(sd(en[0]) * sd(en[0]) + sd(en[1]) * sd(en[1]) + sd(en[2]) * sd(en[2]));
      const double nbias = std::sqrt(mean(en[0]) * mean(en[0]) + mean(en[1]) * mean(en[1]) + mean(en[2]) * mean(en[2]));
      std::printf("  %zu runs: normal bias %.5f deg spread %.5f deg reported %.5f deg | offset bias %+.4f mm spread %.4f mm reported %.4f mm | r bias %+.4f spread %.4f reported %.4f mm\n",
                  eo.size(), nbias * kRadToDeg, nspread * kRadToDeg, mean(sn) * kRadToDeg,
                  mean(eo) * 1e3, sd(eo) * 1e3, mean(so) * 1e3, mean(er) * 1e3, sd(er) * 1e3,
                  mean(sr) * 1e3);
      std::fflush(stdout);
      continue;
    }
    const datasets::SimulatedCalibration sim = datasets::SimulateScene(cell, s, render);
    const calib::CalibrationProblem problem = calib::MakeCalibrationProblem(sim.cell, {sim.capture});
    std::printf("%s\n", datasets::Describe(s).c_str());
    const calib::CalibrationSummary sum = calib::Calibrate(problem, o);
    if (!sum.success) std::printf("  FAILED: %s\n", sum.failure_reason.c_str());
    Print("after RANSAC", sum.initial_plane, sim.true_plane, sim.true_radius_m, sim.true_radius_m);
    Print("calibrate", sum.plane, sim.true_plane, sum.tilt_radius_m, sim.true_radius_m);
    {
      calib::CalibrationOptions rounds_only = o;
      rounds_only.dense.enabled = false;
      const calib::CalibrationSummary s2 = calib::Calibrate(problem, rounds_only);
      Print("rounds (no stage 7)", s2.plane, sim.true_plane, s2.tilt_radius_m, sim.true_radius_m);
    }
    const bench::EffectivePlane eff = bench::GlassEffectivePlane(sim);
    if (eff.ok) {
      std::printf("  glass: effective plane moved back by %.3f mm (delta over the returns %.3f mm "
                  "range, mean incidence %.1f deg, %d returns)\n",
                  eff.mean_shift_m * 1e3, eff.shift_range_m * 1e3,
                  eff.mean_incidence_rad * kRadToDeg, eff.returns);
      Print("effective vs front", eff.plane, sim.true_plane, sim.true_radius_m, sim.true_radius_m);
      Print("calibrate vs effective", sum.plane, eff.plane, sum.tilt_radius_m, sim.true_radius_m);
    }
    std::printf("  %-22s normal std %.5f deg  offset std %.4f mm  r std %.4f mm  inliers %d\n", "",
                sum.normal_std_rad * kRadToDeg, sum.offset_std_m * 1e3, sum.radius_std_m * 1e3,
                sum.inliers);

    if (support_profile) {
      // The start search's structure support along the true normal (stage 4's coarse samples).
      calib::CalibrationOptions coarse = o;
      coarse.selection = calib::PointSelection::kStaticSurfaces;
      coarse.select.max_target_points /= o.select.coarse_budget_divisor;
      coarse.select.max_source_points /= o.select.coarse_budget_divisor;
      coarse.select.max_structure_points /= o.select.coarse_budget_divisor;
      calib::internal::Scene sc = calib::internal::SplitScans(problem, coarse);
      const calib::internal::Prepared cp = calib::internal::Prepare(sc, problem, coarse);
      Points3 N;
      const Points3 P = calib::internal::StackVirtual(cp, problem.nominal_tilt.radius(),
                                                      Mat4::Identity(), &N);
      for (double sh = -0.07; sh <= 0.0201; sh += 0.005) {
        const geometry::Plane pl{sim.true_plane.n, sim.true_plane.d + sh};
        std::printf("  support at offset %+5.1f mm: 1 cm %4d  2 cm %4d  3 cm %4d  (all 1 cm %5d)\n",
                    sh * 1e3,
                    calib::internal::StructureSupport(cp, problem, coarse, P, N, pl, 0.01, 2),
                    calib::internal::StructureSupport(cp, problem, coarse, P, N, pl, 0.02, 2),
                    calib::internal::StructureSupport(cp, problem, coarse, P, N, pl, 0.03, 2),
                    calib::internal::StructureSupport(cp, problem, coarse, P, N, pl, 0.01, 2, false));
      }
    }
    // The same selection made with the truth.
    // Prepared with a tangential gate, so that the targets carry their spacing for the gated
    // solves below (selection and samples do not depend on it).
    calib::CalibrationOptions with_spacing = o;
    if (with_spacing.nls.tangential_gate_factor <= 0.0) with_spacing.nls.tangential_gate_factor = 1.0;
    calib::internal::Scene scene = calib::internal::SplitScans(problem, with_spacing);
    const calib::internal::State truth{sim.true_plane, sim.true_radius_m};
    const calib::internal::Prepared prep =
        calib::internal::Prepare(scene, problem, with_spacing, &truth);
    int matched = 0, total = 0;
    const std::vector<calib::internal::Pair> pairs = calib::internal::AssociateAll(
        prep, truth, 0.01, o.nls.max_normal_angle_rad, &matched, &total);
    Group g[2][2];  // [via_mirror][structure]
    const double edges[] = {0.0, 1e-3, 2e-3, 4e-3, 8e-3, 1.0};
    Group tang[5];
    for (const auto& p : pairs) {
      const auto& src = prep.sources[p.source];
      const Vec3 x = Apply(calib::internal::SourceToReal(src, truth), p.p);
      const bool structure = problem.floor_z_base_m - x.z() > o.select.floor_band_m;
      const double e = calib::internal::Residual(prep, p, truth);
      g[src.via_mirror][structure].Add(e);
      if (src.via_mirror && structure) {
        const auto& surf = prep.surface(p.target);
        const Vec3 w = x - surf.q;
        const double t = (w - w.dot(surf.n) * surf.n).norm();
        for (int b = 0; b < 5; ++b)
          if (t >= edges[b] && t < edges[b + 1]) tang[b].Add(e);
      }
    }
    for (int b = 0; b < 5; ++b)
      std::printf("  virtual structure, tangential %4.0f-%4.0f mm: n %6d mean %+.4f rms %.4f mm\n",
                  edges[b] * 1e3, edges[b + 1] * 1e3, tang[b].n, tang[b].Mean() * 1e3,
                  tang[b].Rms() * 1e3);
    const char* names[2][2] = {{"tilted-direct floor", "tilted-direct struct"},
                               {"virtual floor", "virtual structure"}};
    for (int a = 1; a >= 0; --a)
      for (int b = 0; b < 2; ++b)
        std::printf("  residual at truth %-20s n %6d  mean %+.4f mm  rms %.4f mm\n", names[a][b],
                    g[a][b].n, g[a][b].Mean() * 1e3, g[a][b].Rms() * 1e3);
    std::printf("  target %d points, sources:", prep.counts.target);
    for (const auto& src : prep.sources) std::printf(" %ld%s", static_cast<long>(src.points.cols()), src.via_mirror ? "v" : "d");
    std::printf("\n");
    const calib::internal::NlsResult fixed =
        calib::internal::SolveJoint(prep, pairs, truth, true, o.nls, o.threads);
    Print("fixed, no tangential", fixed.state.plane, sim.true_plane, fixed.state.r,
          sim.true_radius_m);
    // The same at truth with the tangential gate (NlsOptions::tangential_gate_factor).
    for (const double factor : {0.75, 1.0, 1.5, 2.0}) {
      const std::vector<calib::internal::Pair> kept = calib::internal::AssociateAll(
          prep, truth, 0.01, o.nls.max_normal_angle_rad, nullptr, nullptr, factor);
      const calib::internal::NlsResult f2 =
          calib::internal::SolveJoint(prep, kept, truth, true, o.nls, o.threads);
      char label[64];
      std::snprintf(label, sizeof(label), "fixed, tangential %.2f", factor);
      Print(label, f2.state.plane, sim.true_plane, f2.state.r, sim.true_radius_m);
    }
    calib::CalibrationSummary rounds;
    calib::internal::RefineJoint(scene, problem, sim.true_plane, o, &rounds);
    Print("rounds from truth", rounds.plane, sim.true_plane, rounds.tilt_radius_m,
          sim.true_radius_m);
    std::fflush(stdout);
  }
  return 0;
}
