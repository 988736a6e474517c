// Stage 7's tangent planes (the first dense association's largest part): the one-pass fit
// (internal::ComputeTangentPlanes) against the separate loops it replaced
// (calib/src/dense_planes_reference.hpp), both on one thread, in the same run, on a 320 x 256
// patch of a scan shaped like the default cell's direct scan (60 x 50 deg pinhole at full
// resolution, a floor 2.1 m away, a box top 0.2 m above it, 1 mm range noise). Both give the
// same planes to the bit (DenseTangentPlanes.OnePassEqualsTheSeparateLoopsBitForBit); the ratio
// of the two timings is the speed-up.
#include <benchmark/benchmark.h>

#include <cmath>
#include <random>

#include "dense_planes_reference.hpp"
#include "dense_refinement.hpp"

namespace {

using mirrorcal::Points3;
using mirrorcal::Vec3;
namespace internal = mirrorcal::calib::internal;

Points3 DirectScanPatch() {
  const int w = 1280, h = 1024, pw = 320, ph = 256;
  const double fx = 0.5 * w / std::tan(30.0 * M_PI / 180.0), fy = 0.5 * h / std::tan(25.0 * M_PI / 180.0);
  std::mt19937_64 rng(3);
  std::normal_distribution<double> noise(0.0, 0.001);
  Points3 P(3, pw * ph);
  for (int v = 0; v < ph; ++v)
    for (int u = 0; u < pw; ++u) {
      const int uu = u + w / 2 - pw / 2, vv = v + h / 2 - ph / 2;
      const Vec3 dir((uu + 0.5 - 0.5 * w) / fx, (vv + 0.5 - 0.5 * h) / fy, 1.0);
      const double z = (u > pw / 2 && v > ph / 2 ? 1.9 : 2.1) + noise(rng);
      P.col(v * pw + u) = dir * z;
    }
  return P;
}

const Points3& Cloud() {
  static const Points3 P = DirectScanPatch();
  return P;
}

void BM_TangentPlanesSeparateLoops(benchmark::State& state) {
  const internal::DenseTarget target(Cloud(), 1);
  const mirrorcal::calib::DenseOptions o;
  for (auto _ : state) {
    int usable = 0;
    for (Eigen::Index j = 0; j < Cloud().cols(); ++j)
      usable += internal::reference::ReferencePlane(target, static_cast<int>(j), o).usable;
    benchmark::DoNotOptimize(usable);
  }
  state.SetItemsProcessed(state.iterations() * Cloud().cols());
}

void BM_TangentPlanesOnePass(benchmark::State& state) {
  internal::DenseTarget target(Cloud(), 1);
  const mirrorcal::calib::DenseOptions o;
  std::vector<int> points(static_cast<std::size_t>(Cloud().cols()));
  for (std::size_t j = 0; j < points.size(); ++j) points[j] = static_cast<int>(j);
  for (auto _ : state) {
    state.PauseTiming();
    for (std::size_t j = 0; j < points.size(); ++j) target.slot[j] = static_cast<int>(j);
    target.normal.clear(), target.jacobian_normal.clear(), target.spacing.clear();
    target.plane_offset.clear(), target.usable.clear();
    state.ResumeTiming();
    internal::ComputeTangentPlanes(target, points, o, 1);
    benchmark::DoNotOptimize(target.usable.data());
  }
  state.SetItemsProcessed(state.iterations() * Cloud().cols());
}

}  // namespace

BENCHMARK(BM_TangentPlanesSeparateLoops)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_TangentPlanesOnePass)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_MAIN();
