// The selection stages' kernels against the paths they replaced, in the same run:
//  - The rounds' Ceres problem (stage 5-6: ~15 k point-to-plane residuals): built and torn down
//    with the problem owning its cost functions (the old path: Ceres counts each in a std::map)
//    against cost functions owned outside and the safety checks off.
//  - EstimateNormals and MatchFeatures (RANSAC's feature clouds), 1 thread (the old path) and
//    2 (real time; the ratio means something only on an idle machine with 2 free cores), on
//    the feature cloud (3 cm voxels) of 250 k points shaped like a scan (a floor 2.1 m away
//    with a box on it, 1 mm noise).
//  - solvers::KdTree's queries as the calibration makes them, one thread, 20 k queries per
//    iteration: the build over the selection's normal reference (the scan at 25 / 3 mm voxels),
//    the normals' 24 nearest neighbours of scan points in it, and the associations' bounded
//    nearest point (query 0-30 mm off the surface, gate 60 and 8 mm). Compare builds by running
//    the same binary against the old and new libmirrorcal_solvers (LD_LIBRARY_PATH).
#include <benchmark/benchmark.h>
#include <ceres/ceres.h>

#include <algorithm>
#include <cmath>
#include <memory>
#include <random>

#include "cost.hpp"
#include "mirrorcal/solvers/cloud.hpp"
#include "mirrorcal/solvers/features.hpp"
#include "mirrorcal/solvers/kdtree.hpp"

namespace {

using mirrorcal::Points3;
using mirrorcal::Vec3;
namespace solvers = mirrorcal::solvers;

Points3 ScanLikeCloud(Eigen::Index n) {
  std::mt19937_64 rng(7);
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

const Points3& Cloud() {
  static const Points3 P = ScanLikeCloud(250000);
  return P;
}

// The rounds' problem: 15 k virtual-point residuals against tangent planes.
constexpr int kResiduals = 15000;

template <bool kOwned>
void BM_CeresProblem(benchmark::State& state) {
  std::mt19937_64 rng(1);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<Vec3> v(kResiduals);
  std::vector<mirrorcal::calib::LocalSurface> s(kResiduals);
  for (int i = 0; i < kResiduals; ++i) {
    v[i] = Vec3(-1.0 + 0.3 * u(rng), u(rng), -2.0 + 0.1 * u(rng));
    s[i].q = Vec3(1.0 + 0.3 * u(rng), u(rng), -2.0);
  }
  double n[3] = {1.0, 0.0, 0.0}, d[1] = {1.2}, r[1] = {0.06};
  for (auto _ : state) {
    std::vector<std::unique_ptr<ceres::CostFunction>> costs;
    ceres::Problem::Options po;
    if (!kOwned) {
      po.cost_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
      po.disable_all_safety_checks = true;
      costs.reserve(kResiduals);
    }
    ceres::Problem problem(po);
    ceres::LossFunction* loss = new ceres::HuberLoss(0.005);
    for (int i = 0; i < kResiduals; ++i) {
      ceres::CostFunction* c = mirrorcal::calib::VirtualPointCost::Create(v[i], 0.7, s[i]);
      if (!kOwned) costs.emplace_back(c);
      problem.AddResidualBlock(c, loss, n, d, r);
    }
    problem.SetManifold(n, new ceres::SphereManifold<3>());
    benchmark::DoNotOptimize(problem.NumResidualBlocks());
  }
  state.SetItemsProcessed(state.iterations() * kResiduals);
}

void BM_CeresProblem_Owned(benchmark::State& state) { BM_CeresProblem<true>(state); }
void BM_CeresProblem_Borrowed(benchmark::State& state) { BM_CeresProblem<false>(state); }

// RANSAC's feature clouds are ~3-6 k points at 3 cm voxels.
const Points3& FeatureCloudPoints() {
  static const Points3 P = solvers::VoxelDownsample(Cloud(), 0.03);
  return P;
}

void BM_EstimateNormals(benchmark::State& state) {
  const solvers::KdTree tree(FeatureCloudPoints());
  for (auto _ : state)
    benchmark::DoNotOptimize(solvers::EstimateNormals(FeatureCloudPoints(), tree, 12, Vec3::Zero(),
                                                      nullptr, static_cast<int>(state.range(0))));
}

void BM_MatchFeatures(benchmark::State& state) {
  const solvers::KdTree tree(FeatureCloudPoints());
  const Points3 N = solvers::EstimateNormals(FeatureCloudPoints(), tree, 12, Vec3::Zero());
  solvers::FpfhOptions fo;
  const solvers::Features f = solvers::ComputeFpfh(FeatureCloudPoints(), N, fo);
  Points3 shifted = FeatureCloudPoints();
  shifted.row(0).array() += 0.01;
  const solvers::Features g = solvers::ComputeFpfh(shifted, N, fo);
  for (auto _ : state)
    benchmark::DoNotOptimize(solvers::MatchFeatures(f, g, true, static_cast<int>(state.range(0))));
}

// The selection's normal reference: the scan at normal_radius_m / 3 voxels.
const Points3& ReferenceCloud() {
  static const Points3 P = solvers::VoxelDownsample(Cloud(), 0.025 / 3.0);
  return P;
}

constexpr int kQueries = 20000;

void BM_KdTreeBuild(benchmark::State& state) {
  for (auto _ : state) {
    const solvers::KdTree tree(ReferenceCloud());
    benchmark::DoNotOptimize(tree.size());
  }
  state.SetItemsProcessed(state.iterations() * ReferenceCloud().cols());
}

void BM_KdTreeKNearest24(benchmark::State& state) {
  const solvers::KdTree tree(ReferenceCloud());
  std::vector<int> idx;
  std::vector<double> d2;
  const Eigen::Index stride = Cloud().cols() / kQueries;
  for (auto _ : state) {
    std::size_t found = 0;
    for (int q = 0; q < kQueries; ++q) {
      tree.KNearest(Cloud().col(q * stride), 24, &idx, &d2);
      found += idx.size();
    }
    benchmark::DoNotOptimize(found);
  }
  state.SetItemsProcessed(state.iterations() * kQueries);
}

void BM_KdTreeNearestWithin(benchmark::State& state) {
  const double gate_m = 1e-3 * static_cast<double>(state.range(0));
  const solvers::KdTree tree(ReferenceCloud());
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> off(0.0, 0.03);
  const Eigen::Index stride = Cloud().cols() / kQueries;
  Points3 Q(3, kQueries);
  for (int q = 0; q < kQueries; ++q) Q.col(q) = Cloud().col(q * stride) + Vec3(0.0, 0.0, off(rng));
  for (auto _ : state) {
    int found = 0;
    for (int q = 0; q < kQueries; ++q) found += tree.NearestWithin(Q.col(q), gate_m, nullptr) >= 0;
    benchmark::DoNotOptimize(found);
  }
  state.SetItemsProcessed(state.iterations() * kQueries);
}

}  // namespace

BENCHMARK(BM_KdTreeBuild)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_KdTreeKNearest24)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_KdTreeNearestWithin)->Arg(60)->Arg(8)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_CeresProblem_Owned)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_CeresProblem_Borrowed)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_EstimateNormals)->Arg(1)->Arg(2)->UseRealTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_MatchFeatures)->Arg(1)->Arg(2)->UseRealTime()->Unit(benchmark::kMillisecond);
BENCHMARK_MAIN();
