#include "mirrorcal/solvers/kdtree.hpp"

#include <flann/flann.hpp>

#include <limits>

#include "mirrorcal/geometry/error.hpp"

namespace mirrorcal::solvers {

namespace {

// FLANN's single kd-tree, held as its own type rather than through flann::Index: the queries call
// its findNeighbors with a result set directly. flann::Index::knnSearch and radiusSearch take
// batches: for one point they wrap it in flann::Matrix objects, allocate an index buffer (and a
// result set) per call and open an OpenMP region, which cost as much as the search itself for the
// short searches here (the associations' bounded nearest point). L2_3D is FLANN's L2 unrolled
// for three coordinates: the same float operations in the same order as L2_Simple's loop, so the
// same distances to the bit; the tree's build does not depend on the distance.
using Tree = flann::KDTreeSingleIndex<flann::L2_3D<float>>;

// Exact search: no approximation (eps 0); the single index ignores the checks.
const flann::SearchParams& ExactParams() {
  static const flann::SearchParams params = [] {
    flann::SearchParams p(flann::FLANN_CHECKS_UNLIMITED, 0.0f, true);
    p.cores = 1;
    return p;
  }();
  return params;
}

// The single nearest point strictly closer than a bound (a squared float distance), for
// FLANN's search to fill. It keeps what FLANN's KNNSimpleResultSet(1) (bound +max, the old
// Nearest) and KNNRadiusResultSet(radius, 1) (the old NearestWithin) keep: a point replaces the
// current one only when strictly closer, so of equally distant points the first visited wins.
// Those two hold their one entry in a std::vector allocated per query and keep it as a heap.
class NearestResultSet final : public flann::ResultSet<float> {
 public:
  explicit NearestResultSet(float bound) : worst_(bound) {}
  bool full() const override { return true; }
  void addPoint(float dist, size_t index) override {
    if (dist >= worst_) return;
    worst_ = dist;
    index_ = index;
  }
  float worstDist() const override { return worst_; }
  size_t index() const { return index_; }

 private:
  float worst_;
  size_t index_ = static_cast<size_t>(-1);
};

// Per thread: the k-nearest result set (FLANN's, as knnSearch uses it for k <= its heap
// threshold), reallocated only when k changes, and the buffers its answer is copied to.
struct KnnScratch {
  std::size_t capacity = 0;
  std::unique_ptr<flann::KNNSimpleResultSet<float>> simple;
  std::vector<size_t> indices;
  std::vector<float> dists;
};

}  // namespace

struct KdTree::Impl {
  Points3 points;
  std::vector<float> data;       // finite points, row-major 3 floats each
  std::vector<int> original;     // index into `points` of each finite point
  std::unique_ptr<Tree> index;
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
  impl_->index = std::make_unique<Tree>(m, flann::KDTreeSingleIndexParams(leaf_size));
  impl_->index->buildIndex();
}

KdTree::~KdTree() = default;
KdTree::KdTree(KdTree&&) noexcept = default;
KdTree& KdTree::operator=(KdTree&&) noexcept = default;

int KdTree::size() const { return static_cast<int>(impl_->original.size()); }
const Points3& KdTree::points() const { return impl_->points; }

int KdTree::Nearest(const Vec3& query, double* squared_distance) const {
  if (!impl_->index) return -1;
  const float q[3] = {static_cast<float>(query.x()), static_cast<float>(query.y()),
                      static_cast<float>(query.z())};
  NearestResultSet result(std::numeric_limits<float>::max());
  impl_->index->findNeighbors(result, q, ExactParams());
  if (result.index() >= impl_->original.size()) return -1;
  const int original = impl_->original[result.index()];
  if (squared_distance) *squared_distance = (impl_->points.col(original) - query).squaredNorm();
  return original;
}

int KdTree::NearestWithin(const Vec3& query, double max_distance,
                          double* squared_distance) const {
  if (!impl_->index || !(max_distance > 0.0)) return -1;
  const float q[3] = {static_cast<float>(query.x()), static_cast<float>(query.y()),
                      static_cast<float>(query.z())};
  // FLANN compares squared float distances: search a hair wider, decide in double below.
  const double r = max_distance * (1.0 + 1e-6) + 1e-9;
  NearestResultSet result(static_cast<float>(r * r));
  impl_->index->findNeighbors(result, q, ExactParams());
  if (result.index() >= impl_->original.size()) return -1;
  const int original = impl_->original[result.index()];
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
  const float q[3] = {static_cast<float>(query.x()), static_cast<float>(query.y()),
                      static_cast<float>(query.z())};
  const std::size_t knn = static_cast<std::size_t>(k);
  thread_local KnnScratch scratch;
  scratch.indices.resize(knn);
  scratch.dists.resize(knn);
  std::size_t n = 0;
  // The result set knnSearch picks (sorted by distance either way): a sorted array up to its
  // heap threshold, a heap above it.
  if (knn <= KNN_HEAP_THRESHOLD) {
    if (scratch.capacity != knn) {
      scratch.simple = std::make_unique<flann::KNNSimpleResultSet<float>>(knn);
      scratch.capacity = knn;
    }
    flann::KNNSimpleResultSet<float>& result = *scratch.simple;
    result.clear();
    impl_->index->findNeighbors(result, q, ExactParams());
    n = std::min(result.size(), knn);
    result.copy(scratch.indices.data(), scratch.dists.data(), n, true);
  } else {
    flann::KNNResultSet2<float> result(knn);
    impl_->index->findNeighbors(result, q, ExactParams());
    n = std::min(result.size(), knn);
    result.copy(scratch.indices.data(), scratch.dists.data(), n, true);
  }
  indices->reserve(n);
  if (squared_distances) squared_distances->reserve(n);
  for (std::size_t j = 0; j < n; ++j) {
    const int original = impl_->original[scratch.indices[j]];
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
  const float q[3] = {static_cast<float>(query.x()), static_cast<float>(query.y()),
                      static_cast<float>(query.z())};
  // FLANN's unbounded radius result set, as radiusSearch uses it, sorted by distance.
  flann::RadiusResultSet<float> result(static_cast<float>(radius * radius));
  impl_->index->findNeighbors(result, q, ExactParams());
  const std::size_t n = result.size();
  std::vector<size_t> idx(n);
  std::vector<float> dist(n);
  if (n > 0) result.copy(idx.data(), dist.data(), n, true);
  for (std::size_t j = 0; j < n; ++j) {
    const int original = impl_->original[idx[j]];
    indices->push_back(original);
    if (squared_distances)
      squared_distances->push_back((impl_->points.col(original) - query).squaredNorm());
  }
}

}  // namespace mirrorcal::solvers
