// Stage 7's index of the full direct scan (solvers::ProjectiveIndex): built with 1 thread (the
// serial passes it had before) and with 2, on a cloud the size and shape of the default cell's
// direct scan (1280 x 1024 rays of a 60 x 50 deg pinhole onto a floor 2.1 m away, with
// boxes). The index is the same for any thread count (ProjectiveIndex.TheSameForAnyThreadCount checks it); the
// ratio of the two timings is the speed-up.
#include <benchmark/benchmark.h>

#include <cmath>
#include <random>

#include "mirrorcal/solvers/projective_index.hpp"

namespace {

mirrorcal::Points3 DirectScanLikeCloud() {
  const int w = 1280, h = 1024;
  const double fx = 0.5 * w / std::tan(30.0 * M_PI / 180.0), fy = 0.5 * h / std::tan(25.0 * M_PI / 180.0);
  std::mt19937_64 rng(3);
  std::normal_distribution<double> noise(0.0, 0.001);
  mirrorcal::Points3 P(3, w * h);
  for (int v = 0; v < h; ++v)
    for (int u = 0; u < w; ++u) {
      const mirrorcal::Vec3 dir((u + 0.5 - 0.5 * w) / fx, (v + 0.5 - 0.5 * h) / fy, 1.0);
      // Floor at z = 2.1 m; a box top at z = 1.9 m over a quarter of the image.
      const double z = (u > w / 2 && v > h / 2 ? 1.9 : 2.1) + noise(rng);
      P.col(v * w + u) = dir * z;
    }
  return P;
}

void BM_ProjectiveIndexBuild(benchmark::State& state) {
  static const mirrorcal::Points3 P = DirectScanLikeCloud();
  const int threads = static_cast<int>(state.range(0));
  for (auto _ : state) {
    mirrorcal::solvers::ProjectiveIndex index(P, 0.0, threads);
    benchmark::DoNotOptimize(index.size());
  }
}

}  // namespace

BENCHMARK(BM_ProjectiveIndexBuild)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_MAIN();
