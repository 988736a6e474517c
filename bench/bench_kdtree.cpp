// KdTree (FLANN's single kd-tree rebuilt, solvers/src/kdtree.cpp) against FLANN's own search of
// the same tree, in the same run: the calibration's two query shapes, 24 nearest neighbours
// for the metric-scale normals (queries from the full cloud, tree over its 8 mm voxels) and the
// bounded nearest point of the associations (queries 0-5 mm off the surface, 1 cm gate), and
// the tree's build. Both answer every query alike (tests/solvers/kdtree_flann_test.cpp).
#include <benchmark/benchmark.h>

#include <flann/flann.hpp>

#include <cmath>
#include <random>

#include "mirrorcal/solvers/cloud.hpp"
#include "mirrorcal/solvers/kdtree.hpp"

namespace {

using mirrorcal::Points3;
using mirrorcal::Vec3;
namespace solvers = mirrorcal::solvers;

// A floor 2.1 m away with a box on it, 1 mm noise (bench_select's cloud).
Points3 ScanLikeCloud(Eigen::Index n, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::normal_distribution<double> noise(0.0, 0.001);
  Points3 P(3, n);
  for (Eigen::Index i = 0; i < n; ++i) {
    const double x = 1.5 * u(rng), y = 1.2 * u(rng);
    const bool box = std::abs(x - 0.3) < 0.25 && std::abs(y + 0.2) < 0.2;
    P.col(i) = Vec3(x, y, (box ? -1.8 : -2.1) + noise(rng));
  }
  return P;
}

const Points3& Reference() {
  static const Points3 P = solvers::VoxelDownsample(ScanLikeCloud(250000, 7), 0.008);
  return P;
}
const Points3& Queries() {
  static const Points3 Q = [] {
    Points3 q = ScanLikeCloud(20000, 8);
    std::mt19937_64 rng(9);
    std::uniform_real_distribution<double> off(0.0, 0.005);
    for (Eigen::Index i = 0; i < q.cols(); ++i) q(2, i) += off(rng);
    return q;
  }();
  return Q;
}

// The former KdTree's FLANN calls.
struct Flann {
  std::vector<float> data;
  std::unique_ptr<flann::Index<flann::L2_Simple<float>>> index;
  explicit Flann(const Points3& P) {
    for (Eigen::Index i = 0; i < P.cols(); ++i)
      for (int k = 0; k < 3; ++k) data.push_back(static_cast<float>(P(k, i)));
    flann::Matrix<float> m(data.data(), static_cast<std::size_t>(P.cols()), 3);
    index = std::make_unique<flann::Index<flann::L2_Simple<float>>>(
        m, flann::KDTreeSingleIndexParams(10));
    index->buildIndex();
  }
  static flann::SearchParams Exact() {
    flann::SearchParams p(flann::FLANN_CHECKS_UNLIMITED, 0.0f, true);
    p.cores = 1;
    return p;
  }
  int KNearest(const Vec3& query, int k) const {
    float q[3] = {float(query.x()), float(query.y()), float(query.z())};
    std::vector<int> idx(k, -1);
    std::vector<float> dist(k, 0.0f);
    flann::Matrix<float> qm(q, 1, 3);
    flann::Matrix<int> im(idx.data(), 1, k);
    flann::Matrix<float> dm(dist.data(), 1, k);
    index->knnSearch(qm, im, dm, k, Exact());
    return idx[0];
  }
  int NearestWithin(const Vec3& query, double max_distance) const {
    float q[3] = {float(query.x()), float(query.y()), float(query.z())};
    std::size_t idx = static_cast<std::size_t>(-1);
    float dist = 0.0f;
    flann::Matrix<float> qm(q, 1, 3);
    flann::Matrix<std::size_t> im(&idx, 1, 1);
    flann::Matrix<float> dm(&dist, 1, 1);
    flann::SearchParams p = Exact();
    p.max_neighbors = 1;
    const double r = max_distance * (1.0 + 1e-6) + 1e-9;
    index->radiusSearch(qm, im, dm, static_cast<float>(r * r), p);
    return static_cast<int>(idx);
  }
};

void BM_Build_Flann(benchmark::State& state) {
  for (auto _ : state) benchmark::DoNotOptimize(Flann(Reference()).index.get());
}
void BM_Build_KdTree(benchmark::State& state) {
  for (auto _ : state) benchmark::DoNotOptimize(solvers::KdTree(Reference()).size());
}

void BM_KNearest24_Flann(benchmark::State& state) {
  const Flann tree(Reference());
  for (auto _ : state)
    for (Eigen::Index i = 0; i < Queries().cols(); ++i)
      benchmark::DoNotOptimize(tree.KNearest(Queries().col(i), 24));
  state.SetItemsProcessed(state.iterations() * Queries().cols());
}
void BM_KNearest24_KdTree(benchmark::State& state) {
  const solvers::KdTree tree(Reference());
  std::vector<int> idx;
  std::vector<double> d2;
  for (auto _ : state)
    for (Eigen::Index i = 0; i < Queries().cols(); ++i) {
      tree.KNearest(Queries().col(i), 24, &idx, &d2);
      benchmark::DoNotOptimize(idx.data());
    }
  state.SetItemsProcessed(state.iterations() * Queries().cols());
}

void BM_NearestWithin_Flann(benchmark::State& state) {
  const Flann tree(Reference());
  for (auto _ : state)
    for (Eigen::Index i = 0; i < Queries().cols(); ++i)
      benchmark::DoNotOptimize(tree.NearestWithin(Queries().col(i), 0.01));
  state.SetItemsProcessed(state.iterations() * Queries().cols());
}
void BM_NearestWithin_KdTree(benchmark::State& state) {
  const solvers::KdTree tree(Reference());
  for (auto _ : state)
    for (Eigen::Index i = 0; i < Queries().cols(); ++i)
      benchmark::DoNotOptimize(tree.NearestWithin(Queries().col(i), 0.01, nullptr));
  state.SetItemsProcessed(state.iterations() * Queries().cols());
}

}  // namespace

BENCHMARK(BM_Build_Flann)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_Build_KdTree)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_KNearest24_Flann)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_KNearest24_KdTree)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_NearestWithin_Flann)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_NearestWithin_KdTree)->Unit(benchmark::kMillisecond);
BENCHMARK_MAIN();
