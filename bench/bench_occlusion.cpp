// Occlusion detection at full resolution (1280 x 1024, the simulated default cell's direct scan,
// organised with its NaN no-returns) against its memory-bound floor, measured in the same run:
// one plain pass over the same cloud that maps every finite point to W and sums z_W
// (BM_PlainPass). The goal of issue 11 is detection <= 3x that pass. The ratio is
// printed after the run (medians when --benchmark_repetitions is given) and as the counter
// `x_plain_pass` of BM_DetectOcclusions (against a plain pass timed inside the same benchmark).

#include <benchmark/benchmark.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <map>
#include <string>
#include <vector>

#include "mirrorcal/datasets/simulator.hpp"
#include "mirrorcal/pipeline/occlusion.hpp"

namespace {

namespace ds = mirrorcal::datasets;
using mirrorcal::Mat4;
using mirrorcal::Vec3;

struct BenchScan {
  ds::CellConfig cell = ds::DefaultCell();
  ds::Scan scan;
  BenchScan() { scan = ds::Simulator(cell).Render(0.0).scan; }
};

const BenchScan& Data() {
  static const BenchScan data;
  return data;
}

// The baseline: X_W = T_world_base p for every finite point, z_W summed.
double PlainPass(const ds::CellConfig& cell, const ds::Scan& scan) {
  const Mat4 T = cell.T_world_base();
  const Eigen::Matrix3d R = T.topLeftCorner<3, 3>();
  const Vec3 t = T.topRightCorner<3, 1>();
  double sum = 0.0;
  for (Eigen::Index i = 0; i < scan.points.cols(); ++i) {
    const Vec3 p = scan.points.col(i);
    if (!p.allFinite()) continue;
    sum += (R * p + t).z();
  }
  return sum;
}

double PlainPassMs(const BenchScan& d) {
  std::vector<double> ms;
  for (int k = 0; k < 21; ++k) {
    const auto t0 = std::chrono::steady_clock::now();
    benchmark::DoNotOptimize(PlainPass(d.cell, d.scan));
    ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
  }
  std::nth_element(ms.begin(), ms.begin() + 10, ms.end());
  return ms[10];
}

void BM_PlainPass(benchmark::State& state) {
  const BenchScan& d = Data();
  for (auto _ : state) benchmark::DoNotOptimize(PlainPass(d.cell, d.scan));
  state.counters["points"] = static_cast<double>(d.scan.points.cols());
}

void BM_DetectOcclusions(benchmark::State& state) {
  const BenchScan& d = Data();
  const double base_ms = PlainPassMs(d);
  std::size_t regions = 0, occluders = 0;
  double shadow = 0.0;
  const auto t0 = std::chrono::steady_clock::now();
  for (auto _ : state) {
    const mirrorcal::pipeline::OcclusionDetection det = mirrorcal::pipeline::DetectOcclusions(d.cell, d.scan);
    regions = det.regions.size();
    occluders = det.occluder_points;
    shadow = regions ? det.regions[0].shadow_area_m2 : 0.0;
    benchmark::DoNotOptimize(det.regions.data());
  }
  const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count() /
                    static_cast<double>(std::max<benchmark::IterationCount>(1, state.iterations()));
  state.counters["regions"] = static_cast<double>(regions);
  state.counters["occluders"] = static_cast<double>(occluders);
  state.counters["shadow_m2"] = shadow;
  state.counters["x_plain_pass"] = base_ms > 0.0 ? ms / base_ms : 0.0;
}

BENCHMARK(BM_PlainPass)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_DetectOcclusions)->Unit(benchmark::kMillisecond)->UseRealTime();

// Console output as usual, keeping each benchmark's real time per iteration (ms) for the ratio:
// the median when repetitions are aggregated, else the measured run.
class RatioReporter : public benchmark::ConsoleReporter {
 public:
  void ReportRuns(const std::vector<Run>& runs) override {
    for (const Run& r : runs) {
      if (r.error_occurred) continue;
      const bool median = r.run_type == Run::RT_Aggregate && r.aggregate_name == "median";
      if (r.run_type == Run::RT_Iteration || median) ms_[r.run_name.function_name] = r.GetAdjustedRealTime();
    }
    ConsoleReporter::ReportRuns(runs);
  }
  double Ms(const std::string& name) const {
    const auto it = ms_.find(name);
    return it == ms_.end() ? -1.0 : it->second;
  }

 private:
  std::map<std::string, double> ms_;
};

}  // namespace

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  const BenchScan& d = Data();
  std::printf("direct scan of the default cell: %d x %d pixels, %zu finite points, height "
              "threshold %.2f m\n",
              d.scan.width, d.scan.height, d.scan.CountValid(), d.cell.HeightThreshold());
  RatioReporter reporter;
  benchmark::RunSpecifiedBenchmarks(&reporter);
  const double base = reporter.Ms("BM_PlainPass"), det = reporter.Ms("BM_DetectOcclusions");
  if (base > 0.0 && det > 0.0)
    std::printf("detection / plain pass: %.2f / %.2f ms = %.2fx (goal <= 3x)\n", det, base, det / base);
  benchmark::Shutdown();
  return 0;
}
