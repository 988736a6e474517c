// Nearest-neighbour search against brute force, and the point-cloud utilities the calibration
// relies on (stride subsampling, metric-scale normals and their spread).
#include "mirrorcal/solvers/cloud.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <map>
#include <set>
#include <random>

#include "mirrorcal/solvers/kdtree.hpp"

namespace mirrorcal::solvers {
namespace {

Points3 RandomCloud(int n, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Points3 P(3, n);
  for (int i = 0; i < n; ++i) P.col(i) = Vec3(u(rng), u(rng), u(rng));
  return P;
}

// The integer voxel coordinates of p, and the brute-force grouping the VoxelDownsample tests
// compare with: per voxel the sum of its finite members in input order and their count.
using VoxelKey = std::array<long, 3>;
VoxelKey KeyOf(const Vec3& p, double voxel) {
  return {static_cast<long>(std::floor(p.x() / voxel)),
          static_cast<long>(std::floor(p.y() / voxel)),
          static_cast<long>(std::floor(p.z() / voxel))};
}
std::map<VoxelKey, std::pair<Vec3, int>> BruteForceVoxels(const Points3& P, double voxel) {
  std::map<VoxelKey, std::pair<Vec3, int>> cells;
  for (Eigen::Index i = 0; i < P.cols(); ++i) {
    if (!P.col(i).allFinite()) continue;
    // Vec3::Zero() explicitly: Eigen does not zero a default-constructed vector.
    auto& c = cells.try_emplace(KeyOf(P.col(i), voxel), Vec3::Zero(), 0).first->second;
    c.first += P.col(i);
    ++c.second;
  }
  return cells;
}

TEST(KdTree, MatchesBruteForce) {
  Points3 P = RandomCloud(2000, 1);
  P.col(17).setConstant(NAN);  // skipped, never returned
  const KdTree tree(P);
  EXPECT_EQ(tree.size(), 1999);
  const Points3 Q = RandomCloud(200, 2);
  std::vector<int> idx;
  std::vector<double> d2;
  for (Eigen::Index q = 0; q < Q.cols(); ++q) {
    std::vector<std::pair<double, int>> all;
    for (Eigen::Index i = 0; i < P.cols(); ++i)
      if (P.col(i).allFinite()) all.emplace_back((P.col(i) - Q.col(q)).squaredNorm(), int(i));
    std::sort(all.begin(), all.end());
    double best = 0.0;
    EXPECT_EQ(tree.Nearest(Q.col(q), &best), all[0].second);
    EXPECT_NEAR(best, all[0].first, 1e-12);
    tree.KNearest(Q.col(q), 5, &idx, &d2);
    ASSERT_EQ(idx.size(), 5u);
    for (int k = 0; k < 5; ++k) EXPECT_NEAR(d2[k], all[k].first, 1e-9);
    tree.Radius(Q.col(q), 0.2, &idx, &d2);
    const auto within = std::count_if(all.begin(), all.end(),
                                      [](const auto& a) { return a.first <= 0.04; });
    EXPECT_NEAR(static_cast<double>(idx.size()), static_cast<double>(within), 1.0);
    // Bounded nearest: the nearest when it lies within the radius, none otherwise (radii on
    // both sides of the nearest distance, and one far beyond).
    const double nearest = std::sqrt(all[0].first);
    for (double radius : {0.5 * nearest, 0.999 * nearest, 1.001 * nearest, 2.0 * nearest, 10.0}) {
      double dw = -1.0;
      const int j = tree.NearestWithin(Q.col(q), radius, &dw);
      if (nearest <= radius) {
        EXPECT_EQ(j, all[0].second) << radius;
        EXPECT_NEAR(dw, all[0].first, 1e-12);
      } else {
        EXPECT_EQ(j, -1) << radius;
      }
    }
  }
  // Far from every point: nothing within a small radius, the nearest within a large one.
  double dfar = 0.0;
  EXPECT_EQ(tree.NearestWithin(Vec3(10.0, 0.0, 0.0), 0.5, &dfar), -1);
  EXPECT_GE(tree.NearestWithin(Vec3(10.0, 0.0, 0.0), 20.0, &dfar), 0);
  const KdTree empty(Points3(3, 0));
  double d = 0.0;
  EXPECT_EQ(empty.Nearest(Vec3::Zero(), &d), -1);
  EXPECT_EQ(empty.NearestWithin(Vec3::Zero(), 1.0, &d), -1);
  EXPECT_EQ(tree.NearestWithin(Vec3::Zero(), 0.0, &d), -1);
}

TEST(VoxelDownsample, CentroidPerOccupiedVoxelSortedByKeyAgainstBruteForce) {
  Points3 P = RandomCloud(5000, 5);
  P.col(3).setConstant(NAN);
  const double voxel = 0.25;
  std::map<VoxelKey, std::pair<Vec3, int>> cells = BruteForceVoxels(P, voxel);
  const Points3 V = VoxelDownsample(P, voxel);
  ASSERT_EQ(V.cols(), static_cast<Eigen::Index>(cells.size()));
  // Every output is the centroid of exactly one voxel (the order is by packed key).
  std::set<VoxelKey> seen;
  for (Eigen::Index j = 0; j < V.cols(); ++j) {
    const VoxelKey key = KeyOf(V.col(j), voxel);
    ASSERT_TRUE(cells.count(key)) << j;
    EXPECT_TRUE(seen.insert(key).second) << "voxel emitted twice";
    const auto& c = cells[key];
    EXPECT_LT((V.col(j) - c.first / c.second).norm(), 1e-12);
  }
  // Deterministic, and independent of the input order of voxels' members up to rounding.
  EXPECT_EQ(VoxelDownsample(P, voxel), V);
  EXPECT_EQ(VoxelDownsample(Points3(3, 0), voxel).cols(), 0);
}

TEST(VoxelDownsample, BitForBitTheOrderedCentroidsOfAStableSort) {
  // The voxels come out in the order of their packed key, which for voxel coordinates within
  // +-2^20 is the lexicographic order of (floor(x / voxel), floor(y / voxel), floor(z / voxel)),
  // and each centroid sums its members in input order: so a std::map in that order, summing
  // in input order, gives every output column to the bit. Spans of 1 to ~4000 voxels per axis
  // and negative coordinates exercise every radix pass (and the skipped ones).
  for (const double voxel : {0.001, 0.008, 0.3}) {
    Points3 P = 2.0 * RandomCloud(20000, 11);
    P.row(2) *= 0.01;  // a thin slab: few z voxels
    P.rightCols(5000) = P.leftCols(5000);  // repeated points share voxels
    P.col(7).setConstant(NAN);
    const std::map<VoxelKey, std::pair<Vec3, int>> cells = BruteForceVoxels(P, voxel);
    const Points3 V = VoxelDownsample(P, voxel);
    ASSERT_EQ(V.cols(), static_cast<Eigen::Index>(cells.size())) << voxel;
    Eigen::Index j = 0;
    for (const auto& [key, c] : cells) {
      const Vec3 centroid = c.first / c.second;
      EXPECT_EQ(V.col(j), centroid) << "voxel " << voxel << ", column " << j;
      ++j;
    }
  }
}

TEST(StrideSubsample, KeepsBudgetAndOrderAndSkipsNonFinite) {
  Points3 P = RandomCloud(1000, 3);
  P.col(0).setConstant(NAN);
  const Points3 S = StrideSubsample(P, 100);
  EXPECT_LE(S.cols(), 100);
  EXPECT_GE(S.cols(), 90);
  EXPECT_TRUE(S.allFinite());
  EXPECT_EQ(StrideSubsample(P, 5000).cols(), 999);
  EXPECT_EQ(S.col(0), P.col(1));
}

TEST(EstimateNormals, TheSameNormalsOnAnyNumberOfThreads) {
  Points3 P = RandomCloud(6000, 9);
  P.row(2) *= 0.05;  // a noisy slab: normals near +-z
  P.col(10).setConstant(NAN);
  const KdTree tree(P);
  std::vector<double> flat1, flat2;
  const Points3 N1 = EstimateNormals(P, tree, 12, Vec3(0, 0, 5), &flat1, 1);
  const Points3 N2 = EstimateNormals(P, tree, 12, Vec3(0, 0, 5), &flat2, 2);
  EXPECT_TRUE(N1.col(10).hasNaN());
  // Bit for bit (NaN columns compared by their NaN-ness).
  for (Eigen::Index i = 0; i < P.cols(); ++i) {
    if (i == 10) continue;
    ASSERT_EQ(N1.col(i), N2.col(i)) << i;
    ASSERT_EQ(flat1[i], flat2[i]) << i;
  }
  EXPECT_TRUE(N2.col(10).hasNaN());
}

TEST(EstimateNormalsRadius, PlaneNormalAndSpreadMatchTheNoise) {
  std::mt19937_64 rng(4);
  std::normal_distribution<double> noise(0.0, 0.001);
  Points3 P(3, 0);
  std::vector<Vec3> pts;
  for (int i = 0; i < 100; ++i)
    for (int j = 0; j < 100; ++j) pts.emplace_back(0.004 * i, 0.004 * j, 2.0 + noise(rng));
  P.resize(3, pts.size());
  for (std::size_t i = 0; i < pts.size(); ++i) P.col(i) = pts[i];
  const KdTree tree(P);
  std::vector<double> spread;
  const Points3 N = EstimateNormalsRadius(P, tree, 0.025, 64, Vec3(0.2, 0.2, 0.0), &spread);
  const Eigen::Index c = 50 * 100 + 50;
  EXPECT_GT(N.col(c).dot(Vec3(0, 0, -1)), 0.999);  // faces the viewpoint
  EXPECT_NEAR(spread[c], 0.001, 0.0003);
}

TEST(EstimateNormalsRadius, EdgesSpreadFarMoreThanPlanes) {
  // Two faces of a box meeting at x = 0, sampled every 8 mm like the voxel-decimated
  // reference the calibration computes normals against: a point on the edge mixes both.
  std::vector<Vec3> pts;
  for (int i = 0; i < 20; ++i)
    for (int j = 0; j < 20; ++j) {
      pts.emplace_back(-0.008 * i, 0.008 * j, 0.0);  // top face
      pts.emplace_back(0.0, 0.008 * j, 0.008 * i);   // side face
    }
  Points3 P(3, pts.size());
  for (std::size_t i = 0; i < pts.size(); ++i) P.col(i) = pts[i];
  const KdTree tree(P);
  std::vector<double> spread;
  EstimateNormalsRadius(P, tree, 0.025, 64, Vec3(-1, 0, -1), &spread);
  EXPECT_GT(spread[(0 * 20 + 10) * 2], 0.004);   // on the edge (i = 0, j = 10)
  EXPECT_LT(spread[(15 * 20 + 10) * 2], 1e-9);   // 12 cm inside the top face
}

}  // namespace
}  // namespace mirrorcal::solvers
