#include "mirrorcal/solvers/kdtree.hpp"

#include <flann/flann.hpp>

#include "mirrorcal/geometry/error.hpp"

namespace mirrorcal::solvers {

struct KdTree::Impl {
  Points3 points;
  std::vector<float> data;       // finite points, row-major 3 floats each
  std::vector<int> original;     // index into `points` of each finite point
  std::unique_ptr<flann::Index<flann::L2_Simple<float>>> index;
};

KdTree::KdTree(const Points3& points, int leaf_size) : impl_(std::make_unique<Impl>()) {
  MIRRORCAL_CHECK(leaf_size > 0, "leaf_size must be positive");
  impl_->points = points;
  impl_->data.reserve(3 * points.cols());
  for (Eigen::Index i = 0; i < points.cols(); ++i) {
    if (!points.col(i).allFinite()) continue;
    for (int k = 0; k < 3; ++k) impl_->data.push_back(static_cast<float>(points(k, i)));
    impl_->original.push_back(static_cast<int>(i));
  }
  if (impl_->original.empty()) return;
  flann::Matrix<float> m(impl_->data.data(), impl_->original.size(), 3);
  impl_->index = std::make_unique<flann::Index<flann::L2_Simple<float>>>(
      m, flann::KDTreeSingleIndexParams(leaf_size));
  impl_->index->buildIndex();
}

KdTree::~KdTree() = default;
KdTree::KdTree(KdTree&&) noexcept = default;
KdTree& KdTree::operator=(KdTree&&) noexcept = default;

int KdTree::size() const { return static_cast<int>(impl_->original.size()); }
const Points3& KdTree::points() const { return impl_->points; }

namespace {
flann::SearchParams ExactParams() {
  flann::SearchParams p(flann::FLANN_CHECKS_UNLIMITED, 0.0f, true);
  p.cores = 1;
  return p;
}
}  // namespace

int KdTree::Nearest(const Vec3& query, double* squared_distance) const {
  if (!impl_->index) return -1;
  float q[3] = {static_cast<float>(query.x()), static_cast<float>(query.y()),
                static_cast<float>(query.z())};
  int idx = -1;
  float dist = 0.0f;
  flann::Matrix<float> qm(q, 1, 3);
  flann::Matrix<int> im(&idx, 1, 1);
  flann::Matrix<float> dm(&dist, 1, 1);
  impl_->index->knnSearch(qm, im, dm, 1, ExactParams());
  if (idx < 0) return -1;
  const int original = impl_->original[idx];
  if (squared_distance) *squared_distance = (impl_->points.col(original) - query).squaredNorm();
  return original;
}

int KdTree::NearestWithin(const Vec3& query, double max_distance,
                          double* squared_distance) const {
  if (!impl_->index || !(max_distance > 0.0)) return -1;
  float q[3] = {static_cast<float>(query.x()), static_cast<float>(query.y()),
                static_cast<float>(query.z())};
  std::size_t idx = static_cast<std::size_t>(-1);
  float dist = 0.0f;
  flann::Matrix<float> qm(q, 1, 3);
  flann::Matrix<std::size_t> im(&idx, 1, 1);
  flann::Matrix<float> dm(&dist, 1, 1);
  flann::SearchParams p = ExactParams();
  p.max_neighbors = 1;  // FLANN's KNNRadiusResultSet: the single nearest, pruned at the radius
  // FLANN compares squared float distances: search a hair wider, decide in double below.
  const double r = max_distance * (1.0 + 1e-6) + 1e-9;
  impl_->index->radiusSearch(qm, im, dm, static_cast<float>(r * r), p);
  if (idx == static_cast<std::size_t>(-1) || idx >= impl_->original.size()) return -1;
  const int original = impl_->original[idx];
  const double d2 = (impl_->points.col(original) - query).squaredNorm();
  if (d2 > max_distance * max_distance) return -1;
  if (squared_distance) *squared_distance = d2;
  return original;
}

void KdTree::KNearest(const Vec3& query, int k, std::vector<int>* indices,
                      std::vector<double>* squared_distances) const {
  indices->clear();
  if (squared_distances) squared_distances->clear();
  if (!impl_->index || k <= 0) return;
  k = std::min(k, size());
  float q[3] = {static_cast<float>(query.x()), static_cast<float>(query.y()),
                static_cast<float>(query.z())};
  std::vector<int> idx(k, -1);
  std::vector<float> dist(k, 0.0f);
  flann::Matrix<float> qm(q, 1, 3);
  flann::Matrix<int> im(idx.data(), 1, k);
  flann::Matrix<float> dm(dist.data(), 1, k);
  impl_->index->knnSearch(qm, im, dm, k, ExactParams());
  for (int j = 0; j < k; ++j) {
    if (idx[j] < 0) continue;
    const int original = impl_->original[idx[j]];
    indices->push_back(original);
    if (squared_distances)
      squared_distances->push_back((impl_->points.col(original) - query).squaredNorm());
  }
}

void KdTree::Radius(const Vec3& query, double radius, std::vector<int>* indices,
                    std::vector<double>* squared_distances) const {
  indices->clear();
  if (squared_distances) squared_distances->clear();
  if (!impl_->index || !(radius > 0.0)) return;
  float q[3] = {static_cast<float>(query.x()), static_cast<float>(query.y()),
                static_cast<float>(query.z())};
  std::vector<std::vector<int>> idx;
  std::vector<std::vector<float>> dist;
  flann::Matrix<float> qm(q, 1, 3);
  impl_->index->radiusSearch(qm, idx, dist, static_cast<float>(radius * radius), ExactParams());
  for (std::size_t j = 0; j < idx[0].size(); ++j) {
    const int original = impl_->original[idx[0][j]];
    indices->push_back(original);
    if (squared_distances)
      squared_distances->push_back((impl_->points.col(original) - query).squaredNorm());
  }
}

}  // namespace mirrorcal::solvers
