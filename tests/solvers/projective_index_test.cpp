// The projective index against brute force: direction lookups, nearest points near a surface,
// spacing on a regular scan, windows, and the points it must skip.
#include "mirrorcal/solvers/projective_index.hpp"

#include <gtest/gtest.h>

#include <limits>
#include <vector>

#include <algorithm>
#include <cmath>
#include <random>
#include <type_traits>

#include "mirrorcal/solvers/kdtree.hpp"

namespace mirrorcal::solvers {
namespace {

// A depth scan of a tilted plane and a sphere in front of it, seen from the origin: W x H rays
// of pitch `pitch` on the image plane, ranges with noise along the rays.
Points3 Scan(int W, int H, double pitch, double noise_m, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> n(0.0, noise_m);
  Points3 P(3, W * H);
  const Vec3 c(0.05, -0.02, 1.6);
  const double R = 0.12;
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u) {
      const Vec3 d = Vec3((u - 0.5 * W + 0.5) * pitch, (v - 0.5 * H + 0.5) * pitch, 1.0).normalized();
      // Plane z = 2 + 0.3 x.
      double t = 2.0 / (d.z() - 0.3 * d.x());
      const double b = d.dot(c), disc = b * b - (c.squaredNorm() - R * R);
      if (disc > 0.0 && b - std::sqrt(disc) > 0.0) t = b - std::sqrt(disc);
      P.col(v * W + u) = (t + n(rng)) * d;
    }
  return P;
}

TEST(ProjectiveIndex, TheSameForAnyThreadCount) {
  // 240 x 200 = 48 k points: several chunks of the parallel passes.
  Points3 P = Scan(240, 200, 0.002, 0.001, 5);
  P.col(17).setConstant(std::numeric_limits<double>::quiet_NaN());  // skipped, keeps its index
  const ProjectiveIndex serial(P, 0.0, 1), parallel(P, 0.0, 2), wide(P, 0.0, 7);
  for (const ProjectiveIndex* other : {&parallel, &wide}) {
    ASSERT_EQ(other->size(), serial.size());
    EXPECT_EQ(other->bin_size(), serial.bin_size());
    for (int i = 0; i < P.cols(); i += 13) {
      EXPECT_EQ(other->Tile(i, 8), serial.Tile(i, 8));
      EXPECT_EQ(other->NearestInDirection(P.col(i) * 1.001), serial.NearestInDirection(P.col(i) * 1.001));
      std::vector<int> a, b;
      serial.ForEachInWindow(i, 1, [&](int k, int, int) { a.push_back(k); });
      other->ForEachInWindow(i, 1, [&](int k, int, int) { b.push_back(k); });
      EXPECT_EQ(a, b);
    }
  }
}

TEST(ProjectiveIndex, NearestInDirectionIsTheBruteForceChoice) {
  const Points3 P = Scan(120, 90, 0.004, 0.001, 1);
  const ProjectiveIndex index(P);
  std::mt19937_64 rng(2);
  // Directions within the scan's field of view (+-0.24 x +-0.18 on the image plane): outside
  // it no point is seen in the query's direction and the index says so (-1).
  std::uniform_real_distribution<double> uv(-0.17, 0.17), range(0.5, 3.0);
  for (int trial = 0; trial < 500; ++trial) {
    const Vec3 q = range(rng) * Vec3(uv(rng), uv(rng), 1.0);
    const int got = index.NearestInDirection(q);
    int want = -1;
    double best = INFINITY;
    for (int i = 0; i < P.cols(); ++i) {
      const double du = P(0, i) / P(2, i) - q.x() / q.z(), dv = P(1, i) / P(2, i) - q.y() / q.z();
      if (du * du + dv * dv < best) best = du * du + dv * dv, want = i;
    }
    ASSERT_EQ(got, want) << "trial " << trial;
  }
  EXPECT_EQ(index.NearestInDirection(Vec3(0.0, 0.5, 1.0)), -1);  // outside the field of view
}

TEST(ProjectiveIndex, NearestAgreesWithTheKdTreeNearTheSurface) {
  const Points3 P = Scan(160, 120, 0.003, 0.001, 3);
  const ProjectiveIndex index(P);
  const KdTree tree(P);
  std::mt19937_64 rng(4);
  std::uniform_int_distribution<int> pick(0, static_cast<int>(P.cols()) - 1);
  std::normal_distribution<double> off(0.0, 0.003);
  for (int trial = 0; trial < 500; ++trial) {
    const Vec3 q = Vec3(P.col(pick(rng))) + Vec3(off(rng), off(rng), off(rng));
    const double gate = 0.01;
    double d_index = 0.0, d_tree = 0.0;
    const int a = index.Nearest(q, gate, &d_index);
    const int b = tree.NearestWithin(q, gate, &d_tree);
    ASSERT_EQ(a >= 0, b >= 0) << "trial " << trial;
    if (a >= 0) {
      EXPECT_DOUBLE_EQ(d_index, d_tree) << "trial " << trial;
    }
  }
}

TEST(ProjectiveIndex, SpacingOfARegularScanIsItsPitch) {
  // A fronto-parallel plane at 2 m, pitch 1 mrad: neighbours 2 mm apart.
  const int W = 60, H = 40;
  Points3 P(3, W * H);
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u) P.col(v * W + u) = Vec3((u - 30) * 0.002, (v - 20) * 0.002, 2.0);
  // Bins a little wider than the pitch (1.1 mrad), so that no point sits on a bin edge.
  const ProjectiveIndex index(P, 0.0011);
  for (int i : {0, 61, 1234, W * H - 1}) EXPECT_NEAR(index.Spacing(i), 0.002, 1e-12) << i;
  // The window of +-1 bins around an interior point holds it and its 8 neighbours, and nothing
  // farther than two pitches.
  const int centre = 21 + W * 15;
  std::vector<int> seen;
  index.ForEachInWindow(centre, 1, [&](int j, int da, int db) {
    EXPECT_LE(std::abs(da), 1);
    EXPECT_LE(std::abs(db), 1);
    EXPECT_LE((P.col(j) - P.col(centre)).lpNorm<Eigen::Infinity>(), 0.004 + 1e-12);
    seen.push_back(j);
  });
  for (int dv = -1; dv <= 1; ++dv)
    for (int du = -1; du <= 1; ++du)
      EXPECT_NE(std::find(seen.begin(), seen.end(), centre + dv * W + du), seen.end())
          << du << " " << dv;
  EXPECT_NE(index.Tile(0, 16), index.Tile(W - 1, 16));
  EXPECT_EQ(index.Tile(0, 16), index.Tile(1, 16));
}

TEST(ProjectiveIndex, SkipsPointsItCannotProjectAndHandlesEmptyClouds) {
  Points3 P(3, 4);
  P.col(0) = Vec3(0.0, 0.0, 2.0);
  P.col(1) = Vec3::Constant(NAN);
  P.col(2) = Vec3(0.0, 0.0, -1.0);  // behind the viewpoint
  P.col(3) = Vec3(0.01, 0.0, 2.0);
  const ProjectiveIndex index(P);
  EXPECT_EQ(index.size(), 2);
  EXPECT_EQ(index.NearestInDirection(Vec3(0.0, 0.0, 1.0)), 0);
  EXPECT_EQ(index.NearestInDirection(Vec3(0.0, 0.0, -1.0)), -1);
  EXPECT_EQ(index.Nearest(Vec3(0.0, 0.0, -1.0), 0.1), -1);
  EXPECT_EQ(index.Tile(1, 16), -1);
  const Points3 none(3, 0);
  const ProjectiveIndex empty(none);
  EXPECT_EQ(empty.size(), 0);
  EXPECT_EQ(empty.NearestInDirection(Vec3(0.0, 0.0, 1.0)), -1);
  EXPECT_EQ(empty.Nearest(Vec3(0.0, 0.0, 1.0), 0.1), -1);
}

// The index points into its cloud: it takes a named cloud, never a temporary one (which would
// dangle after the statement that built it).
static_assert(std::is_constructible_v<ProjectiveIndex, const Points3&>);
static_assert(!std::is_constructible_v<ProjectiveIndex, Points3&&>);
static_assert(!std::is_constructible_v<ProjectiveIndex, Points3>);

}  // namespace
}  // namespace mirrorcal::solvers
