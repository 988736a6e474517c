// Geometry kernels: mapping a virtual cloud to real space with the fused H_m H_S transform
// versus the baseline of applying the two transforms one after the other.
#include <benchmark/benchmark.h>

#include <random>

#include "mirrorcal/geometry/mirror.hpp"
#include "mirrorcal/geometry/tilt.hpp"

namespace {

mirrorcal::Points3 RandomCloud(int n) {
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u(-1.0, 3.0);
  mirrorcal::Points3 P(3, n);
  for (int i = 0; i < n; ++i) P.col(i) = mirrorcal::Vec3(u(rng), u(rng), u(rng));
  return P;
}

void BM_VirtualToReal_TwoSteps(benchmark::State& state) {
  const auto P = RandomCloud(static_cast<int>(state.range(0)));
  const auto H_S = mirrorcal::geometry::TiltTransform(0.8, 0.06);
  const auto H_m = mirrorcal::geometry::ReflectionMatrix({mirrorcal::Vec3::UnitX(), 1.2});
  for (auto _ : state) {
    mirrorcal::Points3 Q = mirrorcal::Apply(H_m, mirrorcal::Apply(H_S, P));
    benchmark::DoNotOptimize(Q.data());
  }
  state.SetItemsProcessed(state.iterations() * state.range(0));
}

void BM_VirtualToReal_Fused(benchmark::State& state) {
  const auto P = RandomCloud(static_cast<int>(state.range(0)));
  const auto H = mirrorcal::geometry::ReflectionMatrix({mirrorcal::Vec3::UnitX(), 1.2}) *
                 mirrorcal::geometry::TiltTransform(0.8, 0.06);
  for (auto _ : state) {
    mirrorcal::Points3 Q = mirrorcal::Apply(H, P);
    benchmark::DoNotOptimize(Q.data());
  }
  state.SetItemsProcessed(state.iterations() * state.range(0));
}

BENCHMARK(BM_VirtualToReal_TwoSteps)->Arg(1 << 20);
BENCHMARK(BM_VirtualToReal_Fused)->Arg(1 << 20);

}  // namespace

BENCHMARK_MAIN();
