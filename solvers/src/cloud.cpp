#include "mirrorcal/solvers/cloud.hpp"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <cstdint>

#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/parallel.hpp"

namespace mirrorcal::solvers {

Points3 FiniteColumns(const Points3& points, std::vector<int>* kept_indices) {
  std::vector<int> keep;
  keep.reserve(points.cols());
  for (Eigen::Index i = 0; i < points.cols(); ++i)
    if (points.col(i).allFinite()) keep.push_back(static_cast<int>(i));
  Points3 out(3, keep.size());
  for (std::size_t j = 0; j < keep.size(); ++j) out.col(j) = points.col(keep[j]);
  if (kept_indices) *kept_indices = std::move(keep);
  return out;
}

namespace {

// 21 bits per axis (+-1M voxels) packed into one 64-bit key.
std::uint64_t VoxelKey(const Vec3& p, double voxel_m) {
  const auto q = [voxel_m](double v) {
    return static_cast<std::uint64_t>(static_cast<std::int64_t>(std::floor(v / voxel_m)) +
                                      (1 << 20)) &
           0x1FFFFFu;
  };
  return (q(p.x()) << 42) | (q(p.y()) << 21) | q(p.z());
}

}  // namespace

Points3 VoxelDownsample(const Points3& points, double voxel_m) {
  MIRRORCAL_CHECK(voxel_m > 0.0, "voxel_m must be positive, got " << voxel_m);
  // Sort (key, index) pairs rather than hashing: one sort of n pairs is several times faster
  // than n hash-map updates, and the output comes out ordered by key (deterministic). Ties keep
  // the input order, so each voxel's sum is accumulated in input order.
  std::vector<std::pair<std::uint64_t, Eigen::Index>> keyed;
  keyed.reserve(points.cols());
  for (Eigen::Index i = 0; i < points.cols(); ++i)
    if (points.col(i).allFinite()) keyed.emplace_back(VoxelKey(points.col(i), voxel_m), i);
  std::sort(keyed.begin(), keyed.end());
  Eigen::Index cells = 0;
  for (std::size_t j = 0; j < keyed.size(); ++j)
    cells += j == 0 || keyed[j].first != keyed[j - 1].first;
  Points3 out(3, cells);
  Eigen::Index at = -1;
  int count = 0;
  Vec3 sum = Vec3::Zero();
  for (std::size_t j = 0; j < keyed.size(); ++j) {
    if (j == 0 || keyed[j].first != keyed[j - 1].first) {
      if (at >= 0) out.col(at) = sum / count;
      ++at;
      sum.setZero();
      count = 0;
    }
    sum += points.col(keyed[j].second);
    ++count;
  }
  if (at >= 0) out.col(at) = sum / count;
  return out;
}

Points3 StrideSubsample(const Points3& points, Eigen::Index max_points) {
  MIRRORCAL_CHECK(max_points > 0, "max_points must be positive");
  // Two passes over the input (count, then pick) instead of a copy of all finite columns:
  // the inputs are full-resolution scans of a million points.
  Eigen::Index finite = 0;
  for (Eigen::Index i = 0; i < points.cols(); ++i) finite += points.col(i).allFinite();
  const Eigen::Index stride = std::max<Eigen::Index>(1, (finite + max_points - 1) / max_points);
  Points3 out(3, (finite + stride - 1) / stride);
  Eigen::Index seen = 0, j = 0;
  for (Eigen::Index i = 0; i < points.cols() && j < out.cols(); ++i) {
    if (!points.col(i).allFinite()) continue;
    if (seen++ % stride == 0) out.col(j++) = points.col(i);
  }
  return out;
}

namespace {

// fn(i, p, idx, d2) for every finite column p of `points`, on `threads`; each worker owns the
// neighbour buffers it passes (the normals' searches), so nothing depends on the thread count.
template <class Fn>
void ForEachFinite(const Points3& points, int threads, Fn fn) {
  ParallelFor(points.cols(), threads, [&](Eigen::Index begin, Eigen::Index end) {
    std::vector<int> idx;
    std::vector<double> d2;
    for (Eigen::Index i = begin; i < end; ++i) {
      const Vec3 p = points.col(i);
      if (p.allFinite()) fn(i, p, idx, d2);
    }
  });
}

// PCA of the first `m` neighbours of a point: the normal (eigenvector of the smallest
// eigenvalue, oriented toward the viewpoint) and the eigenvalues, ascending.
void FitNeighbourhood(const KdTree& tree, const std::vector<int>& idx, std::size_t m,
                      const Vec3& p, const Vec3& viewpoint, Vec3* normal, Vec3* eigenvalues) {
  Vec3 mean = Vec3::Zero();
  for (std::size_t j = 0; j < m; ++j) mean += tree.points().col(idx[j]);
  mean /= static_cast<double>(m);
  Mat3 C = Mat3::Zero();
  for (std::size_t j = 0; j < m; ++j) {
    const Vec3 q = tree.points().col(idx[j]) - mean;
    C += q * q.transpose();
  }
  Eigen::SelfAdjointEigenSolver<Mat3> eig(C);
  *normal = eig.eigenvectors().col(0);
  if (normal->dot(viewpoint - p) < 0.0) *normal = -*normal;
  *eigenvalues = eig.eigenvalues();
}

}  // namespace

Points3 EstimateNormals(const Points3& points, const KdTree& tree, int k, const Vec3& viewpoint,
                        std::vector<double>* planarity, int threads) {
  MIRRORCAL_CHECK(k >= 3, "k must be >= 3");
  Points3 normals =
      Points3::Constant(3, points.cols(), std::numeric_limits<double>::quiet_NaN());
  if (planarity) planarity->assign(points.cols(), 1.0);
  ForEachFinite(points, threads, [&](Eigen::Index i, const Vec3& p, std::vector<int>& idx,
                                      std::vector<double>& d2) {
    tree.KNearest(p, k, &idx, &d2);
    if (idx.size() < 3) return;
    Vec3 n, ev;
    FitNeighbourhood(tree, idx, idx.size(), p, viewpoint, &n, &ev);
    normals.col(i) = n;
    if (planarity) (*planarity)[i] = ev.sum() > 0.0 ? ev(0) / ev.sum() : 1.0;
  });
  return normals;
}

Points3 EstimateNormalsRadius(const Points3& points, const KdTree& tree, double radius_m,
                              int max_neighbours, const Vec3& viewpoint,
                              std::vector<double>* normal_std, int threads) {
  MIRRORCAL_CHECK(radius_m > 0.0 && max_neighbours >= 5, "radius_m > 0 and max_neighbours >= 5");
  Points3 normals =
      Points3::Constant(3, points.cols(), std::numeric_limits<double>::quiet_NaN());
  normal_std->assign(points.cols(), std::numeric_limits<double>::infinity());
  ForEachFinite(points, threads, [&](Eigen::Index i, const Vec3& p, std::vector<int>& idx,
                                      std::vector<double>& d2) {
    tree.KNearest(p, max_neighbours, &idx, &d2);
    std::size_t m = 0;
    while (m < idx.size() && d2[m] <= radius_m * radius_m) ++m;
    if (m < 5) return;
    Vec3 n, ev;
    FitNeighbourhood(tree, idx, m, p, viewpoint, &n, &ev);
    normals.col(i) = n;
    (*normal_std)[i] = std::sqrt(std::max(0.0, ev(0)) / static_cast<double>(m));
  });
  return normals;
}

RobustStats ComputeStats(std::vector<double> values) {
  RobustStats s;
  s.count = static_cast<int>(values.size());
  if (values.empty()) return s;
  double sq = 0.0;
  for (double v : values) sq += v * v;
  s.rms = std::sqrt(sq / values.size());
  auto at = [&values](double q) {
    const std::size_t k = std::min(values.size() - 1, static_cast<std::size_t>(q * values.size()));
    std::nth_element(values.begin(), values.begin() + k, values.end());
    return values[k];
  };
  s.median = at(0.5);
  s.p95 = at(0.95);
  return s;
}

}  // namespace mirrorcal::solvers
