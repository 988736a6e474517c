// KdTree rebuilds FLANN's single kd-tree (solvers/src/kdtree.cpp): every answer must be FLANN's,
// index for index and in the same order, ties included, so that nothing built on it moves. The
// reference is the FLANN search KdTree made before, on the same float copy of the points.
#include <gtest/gtest.h>

#include <flann/flann.hpp>

#include <cmath>
#include <random>
#include <vector>

#include "mirrorcal/solvers/kdtree.hpp"

namespace mirrorcal::solvers {
namespace {

// The former KdTree: FLANN's KDTreeSingleIndex over the finite columns, exact search.
class FlannReference {
 public:
  FlannReference(const Points3& points, int leaf_size) : points_(points) {
    for (Eigen::Index i = 0; i < points.cols(); ++i) {
      if (!points.col(i).allFinite()) continue;
      for (int k = 0; k < 3; ++k) data_.push_back(static_cast<float>(points(k, i)));
      original_.push_back(static_cast<int>(i));
    }
    flann::Matrix<float> m(data_.data(), original_.size(), 3);
    index_ = std::make_unique<flann::Index<flann::L2_Simple<float>>>(
        m, flann::KDTreeSingleIndexParams(leaf_size));
    index_->buildIndex();
  }

  static flann::SearchParams Exact() {
    flann::SearchParams p(flann::FLANN_CHECKS_UNLIMITED, 0.0f, true);
    p.cores = 1;
    return p;
  }

  std::vector<int> KNearest(const Vec3& query, int k) const {
    k = std::min<int>(k, static_cast<int>(original_.size()));
    float q[3] = {float(query.x()), float(query.y()), float(query.z())};
    std::vector<int> idx(k, -1);
    std::vector<float> dist(k, 0.0f);
    flann::Matrix<float> qm(q, 1, 3);
    flann::Matrix<int> im(idx.data(), 1, k);
    flann::Matrix<float> dm(dist.data(), 1, k);
    index_->knnSearch(qm, im, dm, k, Exact());
    std::vector<int> out;
    for (int j : idx)
      if (j >= 0) out.push_back(original_[j]);
    return out;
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
    index_->radiusSearch(qm, im, dm, static_cast<float>(r * r), p);
    if (idx == static_cast<std::size_t>(-1) || idx >= original_.size()) return -1;
    const int original = original_[idx];
    return (points_.col(original) - query).squaredNorm() > max_distance * max_distance ? -1
                                                                                       : original;
  }

  std::vector<int> Radius(const Vec3& query, double radius) const {
    float q[3] = {float(query.x()), float(query.y()), float(query.z())};
    std::vector<std::vector<int>> idx;
    std::vector<std::vector<float>> dist;
    flann::Matrix<float> qm(q, 1, 3);
    index_->radiusSearch(qm, idx, dist, static_cast<float>(radius * radius), Exact());
    std::vector<int> out;
    for (int j : idx[0]) out.push_back(original_[j]);
    return out;
  }

 private:
  const Points3& points_;
  std::vector<float> data_;
  std::vector<int> original_;
  std::unique_ptr<flann::Index<flann::L2_Simple<float>>> index_;
};

// Clouds where ties are common (a lattice with duplicated points, exact float distances) and
// where they are not (uniform, a noisy scan-like floor with a box), with NaN columns.
Points3 Lattice() {
  Points3 P(3, 0);
  std::vector<Vec3> v;
  for (int x = 0; x < 12; ++x)
    for (int y = 0; y < 12; ++y)
      for (int z = 0; z < 4; ++z) {
        v.emplace_back(0.01 * x, 0.01 * y, 0.01 * z);
        if ((x + y + z) % 5 == 0) v.emplace_back(0.01 * x, 0.01 * y, 0.01 * z);  // duplicate
      }
  P.resize(3, static_cast<Eigen::Index>(v.size()));
  for (std::size_t i = 0; i < v.size(); ++i) P.col(static_cast<Eigen::Index>(i)) = v[i];
  P.col(7).setConstant(NAN);
  return P;
}

Points3 Uniform(int n, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Points3 P(3, n);
  for (int i = 0; i < n; ++i) P.col(i) = Vec3(u(rng), u(rng), u(rng));
  P.col(3).setConstant(NAN);
  return P;
}

Points3 ScanLike(int n, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::normal_distribution<double> noise(0.0, 0.001);
  Points3 P(3, n);
  for (int i = 0; i < n; ++i) {
    const double x = 1.5 * u(rng), y = 1.2 * u(rng);
    const bool box = std::abs(x - 0.3) < 0.25 && std::abs(y + 0.2) < 0.2;
    P.col(i) = Vec3(x, y, (box ? -1.8 : -2.1) + noise(rng));
  }
  return P;
}

void ExpectSameAnswers(const Points3& P, int leaf_size, double scale) {
  const KdTree tree(P, leaf_size);
  const FlannReference flann(P, leaf_size);
  std::mt19937_64 rng(11);
  std::uniform_int_distribution<Eigen::Index> pick(0, P.cols() - 1);
  std::normal_distribution<double> jitter(0.0, scale);
  std::vector<int> idx;
  std::vector<double> d2;
  for (int t = 0; t < 400; ++t) {
    // Queries on points (ties at distance 0 with duplicates), near them, and far off.
    Vec3 q = P.col(pick(rng));
    if (!q.allFinite()) continue;
    if (t % 3 == 1) q += Vec3(jitter(rng), jitter(rng), jitter(rng));
    if (t % 50 == 2) q += Vec3(3.0, -2.0, 5.0);
    for (const int k : {1, 2, 5, 12, 24, 300}) {
      tree.KNearest(q, k, &idx, &d2);
      EXPECT_EQ(idx, flann.KNearest(q, k)) << "query " << t << ", k " << k;
    }
    double d = 0.0;
    EXPECT_EQ(tree.Nearest(q, &d), flann.KNearest(q, 1).front()) << "query " << t;
    for (const double r : {0.3 * scale, scale, 3.0 * scale, 30.0 * scale}) {
      EXPECT_EQ(tree.NearestWithin(q, r, nullptr), flann.NearestWithin(q, r))
          << "query " << t << ", radius " << r;
      tree.Radius(q, r, &idx, &d2);
      EXPECT_EQ(idx, flann.Radius(q, r)) << "query " << t << ", radius " << r;
    }
  }
}

TEST(KdTree, SameAnswersAsFlannOnALatticeWithTies) {
  for (const int leaf : {1, 3, 10}) ExpectSameAnswers(Lattice(), leaf, 0.01);
}

TEST(KdTree, SameAnswersAsFlannOnUniformPoints) {
  for (const int leaf : {1, 10, 15}) ExpectSameAnswers(Uniform(4000, 5), leaf, 0.05);
}

TEST(KdTree, SameAnswersAsFlannOnAScanLikeCloud) {
  ExpectSameAnswers(ScanLike(20000, 9), 10, 0.005);
}

}  // namespace
}  // namespace mirrorcal::solvers
