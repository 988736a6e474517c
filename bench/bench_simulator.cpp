// Ray-casting throughput of the simulated cell: full-resolution (1280 x 1024) scans of the
// default cell, direct (tilt 0) and through the mirror, with the default thread count and, as
// the baseline measured in the same run, a single thread. Counter "rays/s" is pixels per second.

#include <benchmark/benchmark.h>

#include <cmath>

#include "mirrorcal/datasets/simulator.hpp"
#include "mirrorcal/geometry/aiming.hpp"

namespace {

using mirrorcal::datasets::DefaultCell;
using mirrorcal::datasets::RenderOptions;
using mirrorcal::datasets::Simulator;

const Simulator& Sim() {
  static const Simulator sim(DefaultCell());
  return sim;
}

double MirrorTilt() {
  const Simulator& sim = Sim();
  return mirrorcal::geometry::ReflectionTiltAngle(
             sim.true_tilt(), sim.true_mirrors()[0].plane(),
             mirrorcal::Vec3(0.0, 0.0, sim.cell().sensor.height_m))
      .value_or(0.8);
}

void Run(benchmark::State& state, double theta) {
  RenderOptions o;
  o.num_threads = static_cast<int>(state.range(0));
  const Simulator& sim = Sim();
  for (auto _ : state) {
    auto r = sim.Render(theta, o);
    benchmark::DoNotOptimize(r.scan.points.data());
  }
  const std::size_t valid = sim.Render(theta, o).scan.CountValid();
  const double rays = double(sim.cell().sensor.width_px) * sim.cell().sensor.height_px;
  state.counters["rays/s"] =
      benchmark::Counter(rays * state.iterations(), benchmark::Counter::kIsRate);
  state.counters["valid"] = double(valid);
}

void BM_DirectScan(benchmark::State& state) { Run(state, 0.0); }
void BM_ReflectionScan(benchmark::State& state) { Run(state, MirrorTilt()); }

BENCHMARK(BM_DirectScan)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_ReflectionScan)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
