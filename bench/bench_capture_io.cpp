// Loading a recorded capture at disk speed: three full-resolution (1280 x 1024) scans of the
// simulated default cell (direct and two tilts through the mirror), no-return pixels dropped
// (unorganised clouds, height 1), saved once as float32 binary PCD in a temporary directory.
// The baseline, measured in the same run, is a plain fread of the same files into memory (the
// page cache after the first pass): LoadCapture (decode + validation), HashCapture and both
// together are compared with it, and the ratio load+hash / fread is printed at the end.

#include <benchmark/benchmark.h>

#include <cstdio>
#include <filesystem>
#include <map>
#include <memory>
#include <string>
#include <system_error>
#include <vector>

#include <unistd.h>

#include "mirrorcal/datasets/capture_io.hpp"
#include "mirrorcal/datasets/simulator.hpp"
#include "mirrorcal/geometry/aiming.hpp"

namespace {

namespace fs = std::filesystem;
namespace ds = mirrorcal::datasets;

// The capture on disk, written on first use and removed at exit.
struct BenchCapture {
  fs::path dir;
  std::vector<std::string> files;  // manifest and clouds
  std::vector<std::size_t> sizes;  // bytes of each
  std::size_t total_bytes = 0;
  std::size_t points = 0;

  BenchCapture() {
    const ds::Simulator sim(ds::DefaultCell());
    const double mirror_tilt = mirrorcal::geometry::ReflectionTiltAngle(
                                   sim.true_tilt(), sim.true_mirrors()[0].plane(),
                                   mirrorcal::Vec3(0.0, 0.0, sim.cell().sensor.height_m))
                                   .value_or(0.8);
    ds::Capture c = sim.RenderCapture({0.0, mirror_tilt, mirror_tilt - 0.05});
    c.truth.clear();
    for (ds::Scan& s : c.scans) {
      mirrorcal::Points3 finite(3, static_cast<Eigen::Index>(s.CountValid()));
      Eigen::Index m = 0;
      for (Eigen::Index i = 0; i < s.points.cols(); ++i)
        if (s.points.col(i).allFinite()) finite.col(m++) = s.points.col(i);
      s.points = std::move(finite);
      s.width = static_cast<int>(m);
      s.height = 1;
      points += static_cast<std::size_t>(m);
    }
    dir = fs::temp_directory_path() /
          ("mirrorcal_bench_capture_io-" + std::to_string(static_cast<long>(::getpid())));
    ds::SaveCapture(c, dir.string());
    files.push_back((dir / ds::kCaptureManifestName).string());
    for (std::size_t i = 0; i < c.scans.size(); ++i) {
      char name[32];
      std::snprintf(name, sizeof(name), "scan_%03zu.pcd", i);
      files.push_back((dir / name).string());
    }
    for (const std::string& f : files) {
      sizes.push_back(static_cast<std::size_t>(fs::file_size(f)));
      total_bytes += sizes.back();
    }
  }
  ~BenchCapture() {
    std::error_code ec;
    fs::remove_all(dir, ec);
  }
};

const BenchCapture& Data() {
  static const BenchCapture data;
  return data;
}

void BM_Fread(benchmark::State& state) {
  const BenchCapture& d = Data();
  for (auto _ : state) {
    for (std::size_t i = 0; i < d.files.size(); ++i) {
      std::unique_ptr<char[]> buf(new char[d.sizes[i]]);
      std::FILE* f = std::fopen(d.files[i].c_str(), "rb");
      if (f == nullptr) {
        state.SkipWithError("cannot open a capture file");
        return;
      }
      const std::size_t got = std::fread(buf.get(), 1, d.sizes[i], f);
      std::fclose(f);
      if (got != d.sizes[i]) {
        state.SkipWithError("short read");
        return;
      }
      benchmark::DoNotOptimize(buf.get());
      benchmark::ClobberMemory();
    }
  }
  state.SetBytesProcessed(static_cast<std::int64_t>(state.iterations() * d.total_bytes));
}

void BM_LoadCapture(benchmark::State& state) {
  const BenchCapture& d = Data();
  for (auto _ : state) {
    const ds::Capture c = ds::LoadCapture(d.dir.string());
    benchmark::DoNotOptimize(c.scans.back().points.data());
  }
  state.SetBytesProcessed(static_cast<std::int64_t>(state.iterations() * d.total_bytes));
  state.counters["points"] = static_cast<double>(d.points);
}

void BM_HashCapture(benchmark::State& state) {
  const BenchCapture& d = Data();
  for (auto _ : state) {
    const std::string h = ds::HashCapture(d.dir.string());
    benchmark::DoNotOptimize(h.data());
  }
  state.SetBytesProcessed(static_cast<std::int64_t>(state.iterations() * d.total_bytes));
}

void BM_LoadAndHash(benchmark::State& state) {
  const BenchCapture& d = Data();
  for (auto _ : state) {
    const ds::Capture c = ds::LoadCapture(d.dir.string());
    const std::string h = ds::HashCapture(d.dir.string());
    benchmark::DoNotOptimize(c.scans.back().points.data());
    benchmark::DoNotOptimize(h.data());
  }
  state.SetBytesProcessed(static_cast<std::int64_t>(state.iterations() * d.total_bytes));
}

BENCHMARK(BM_Fread)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_LoadCapture)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_HashCapture)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_LoadAndHash)->Unit(benchmark::kMillisecond)->UseRealTime();

// Console output as usual, keeping each benchmark's real and CPU time per iteration
// (milliseconds, the unit set above) for the ratios printed after the run: the median when
// repetitions are aggregated, else the measured run.
class RatioReporter : public benchmark::ConsoleReporter {
 public:
  struct Times {
    double real_ms = -1.0, cpu_ms = -1.0;
  };
  void ReportRuns(const std::vector<Run>& runs) override {
    for (const Run& r : runs) {
      if (r.error_occurred) continue;
      const bool median = r.run_type == Run::RT_Aggregate && r.aggregate_name == "median";
      if (r.run_type == Run::RT_Iteration || median)
        ms_[r.run_name.function_name] = {r.GetAdjustedRealTime(), r.GetAdjustedCPUTime()};
    }
    ConsoleReporter::ReportRuns(runs);
  }
  Times Ms(const std::string& name) const {
    const auto it = ms_.find(name);
    return it == ms_.end() ? Times{} : it->second;
  }

 private:
  std::map<std::string, Times> ms_;
};

}  // namespace

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  const BenchCapture& d = Data();
  std::printf(
      "capture: %zu scans, %zu points (1280 x 1024 pixels each, no-returns dropped), %.1f MB\n",
      d.files.size() - 1, d.points, static_cast<double>(d.total_bytes) / 1e6);
  RatioReporter reporter;
  benchmark::RunSpecifiedBenchmarks(&reporter);
  const RatioReporter::Times base = reporter.Ms("BM_Fread");
  const RatioReporter::Times both = reporter.Ms("BM_LoadAndHash");
  if (base.real_ms > 0.0 && both.real_ms > 0.0) {
    std::printf("load+hash / fread: real %.1f / %.1f ms = %.1f, cpu %.1f / %.1f ms = %.1f\n",
                both.real_ms, base.real_ms, both.real_ms / base.real_ms, both.cpu_ms, base.cpu_ms,
                both.cpu_ms / base.cpu_ms);
  }
  benchmark::Shutdown();
  return 0;
}
