#include "mirrorcal/solvers/kdtree.hpp"

#include <algorithm>
#include <array>
#include <cstddef>
#include <limits>

#include "mirrorcal/geometry/error.hpp"

namespace mirrorcal::solvers {

// The tree is FLANN's single kd-tree (flann::KDTreeSingleIndex<flann::L2_Simple<float>> with
// reorder on, FLANN 1.9, BSD licence), rebuilt here step for step: the same middle split, the
// same float arithmetic for every bound and distance, the same depth-first visit order and the
// same rules for keeping a neighbour (ties included). A query therefore returns exactly what
// FLANN returned for it (kdtree_test, KdTree.SameAnswersAsFlann, compares every answer), so the
// estimates built on it do not move. What changes is the cost around the search: FLANN reaches
// every candidate point through a virtual result-set call, loops over a run-time dimension and
// allocates five buffers per query (its result set, an index matrix, the bound vector, ours);
// here the result set is a template argument, the dimension is 3 and nothing is allocated.
struct KdTree::Impl {
  struct Interval {
    float low, high;
  };
  using Box = std::array<Interval, 3>;
  struct Node {
    int child1 = -1, child2 = -1;  // -1: a leaf
    int left = 0, right = 0;       // a leaf's range in `data` / `vind`
    int divfeat = 0;
    float divlow = 0.0f, divhigh = 0.0f;
  };

  Points3 points;
  std::vector<float> cloud;  // finite points, row-major 3 floats each (FLANN's dataset)
  std::vector<int> original;  // index into `points` of each finite point
  std::vector<int> vind;      // dataset row of each tree slot
  std::vector<float> data;    // the rows in tree order (FLANN's reorder)
  std::vector<Node> nodes;    // nodes[0] is the root
  Box root_box{};
  int leaf_size = 10;

  const float* Row(int i) const { return cloud.data() + 3 * static_cast<std::size_t>(i); }

  void Build() {
    const int n = static_cast<int>(original.size());
    vind.resize(static_cast<std::size_t>(n));
    for (int i = 0; i < n; ++i) vind[static_cast<std::size_t>(i)] = i;
    // computeBoundingBox
    for (int d = 0; d < 3; ++d) root_box[d].low = root_box[d].high = Row(0)[d];
    for (int k = 1; k < n; ++k)
      for (int d = 0; d < 3; ++d) {
        if (Row(k)[d] < root_box[d].low) root_box[d].low = Row(k)[d];
        if (Row(k)[d] > root_box[d].high) root_box[d].high = Row(k)[d];
      }
    nodes.reserve(static_cast<std::size_t>(2 * (n / std::max(1, leaf_size / 2) + 1)));
    DivideTree(0, n, root_box);
    data.resize(3 * static_cast<std::size_t>(n));
    for (int i = 0; i < n; ++i)
      std::copy(Row(vind[static_cast<std::size_t>(i)]), Row(vind[static_cast<std::size_t>(i)]) + 3,
                data.data() + 3 * static_cast<std::size_t>(i));
  }

  void MinMax(const int* ind, int count, int dim, float* lo, float* hi) const {
    *lo = *hi = Row(ind[0])[dim];
    for (int i = 1; i < count; ++i) {
      const float v = Row(ind[i])[dim];
      if (v < *lo) *lo = v;
      if (v > *hi) *hi = v;
    }
  }

  // dataset[ind[0..lim1-1]][cutfeat] < cutval, [lim1..lim2-1] == cutval, [lim2..] > cutval.
  void PlaneSplit(int* ind, int count, int cutfeat, float cutval, int* lim1, int* lim2) const {
    int left = 0, right = count - 1;
    for (;;) {
      while (left <= right && Row(ind[left])[cutfeat] < cutval) ++left;
      while (left <= right && Row(ind[right])[cutfeat] >= cutval) --right;
      if (left > right) break;
      std::swap(ind[left], ind[right]);
      ++left, --right;
    }
    *lim1 = left;
    right = count - 1;
    for (;;) {
      while (left <= right && Row(ind[left])[cutfeat] <= cutval) ++left;
      while (left <= right && Row(ind[right])[cutfeat] > cutval) --right;
      if (left > right) break;
      std::swap(ind[left], ind[right]);
      ++left, --right;
    }
    *lim2 = left;
  }

  // FLANN's middleSplit: the dimension of the largest extent, cut at the middle of its exact
  // range.
  void MiddleSplit(int* ind, int count, int* index, int* cutfeat, float* cutval,
                   const Box& box) const {
    float max_span = box[0].high - box[0].low;
    *cutfeat = 0;
    *cutval = (box[0].high + box[0].low) / 2;
    for (int i = 1; i < 3; ++i) {
      const float span = box[i].high - box[i].low;
      if (span > max_span) {
        max_span = span;
        *cutfeat = i;
        *cutval = (box[i].high + box[i].low) / 2;
      }
    }
    float lo = 0.0f, hi = 0.0f;
    MinMax(ind, count, *cutfeat, &lo, &hi);
    *cutval = (lo + hi) / 2;
    max_span = hi - lo;
    const int k = *cutfeat;
    for (int i = 0; i < 3; ++i) {
      if (i == k) continue;
      float span = box[i].high - box[i].low;
      if (span > max_span) {
        MinMax(ind, count, i, &lo, &hi);
        span = hi - lo;
        if (span > max_span) {
          max_span = span;
          *cutfeat = i;
          *cutval = (lo + hi) / 2;
        }
      }
    }
    int lim1 = 0, lim2 = 0;
    PlaneSplit(ind, count, *cutfeat, *cutval, &lim1, &lim2);
    if (lim1 > count / 2) *index = lim1;
    else if (lim2 < count / 2) *index = lim2;
    else *index = count / 2;
  }

  // FLANN's divideTree: `box` comes in as the approximate bounds and leaves as the exact ones.
  int DivideTree(int left, int right, Box& box) {
    const int id = static_cast<int>(nodes.size());
    nodes.emplace_back();
    if (right - left <= leaf_size) {
      nodes[id].left = left, nodes[id].right = right;
      for (int d = 0; d < 3; ++d) box[d].low = box[d].high = Row(vind[left])[d];
      for (int k = left + 1; k < right; ++k)
        for (int d = 0; d < 3; ++d) {
          const float v = Row(vind[k])[d];
          if (box[d].low > v) box[d].low = v;
          if (box[d].high < v) box[d].high = v;
        }
      return id;
    }
    int idx = 0, cutfeat = 0;
    float cutval = 0.0f;
    MiddleSplit(vind.data() + left, right - left, &idx, &cutfeat, &cutval, box);
    Box left_box = box;
    left_box[cutfeat].high = cutval;
    const int child1 = DivideTree(left, left + idx, left_box);
    Box right_box = box;
    right_box[cutfeat].low = cutval;
    const int child2 = DivideTree(left + idx, right, right_box);
    Node& node = nodes[id];
    node.divfeat = cutfeat;
    node.child1 = child1, node.child2 = child2;
    node.divlow = left_box[cutfeat].high;
    node.divhigh = right_box[cutfeat].low;
    for (int d = 0; d < 3; ++d) {
      box[d].low = std::min(left_box[d].low, right_box[d].low);
      box[d].high = std::max(left_box[d].high, right_box[d].high);
    }
    return id;
  }

  // FLANN's findNeighbors / searchLevel (exact search, eps 0). `Result` provides Worst() and
  // Add(dist, row); a candidate is offered when dist < Worst() at the time (FLANN tests against
  // the bound cached at the leaf's entry, and its result sets test again against the current
  // one, which is never larger: the same points get in).
  template <class Result>
  void Search(Result& result, const float* q) const {
    float dists[3] = {0.0f, 0.0f, 0.0f};
    float distsq = 0.0f;
    for (int d = 0; d < 3; ++d) {
      if (q[d] < root_box[d].low) {
        dists[d] = (q[d] - root_box[d].low) * (q[d] - root_box[d].low);
        distsq += dists[d];
      }
      if (q[d] > root_box[d].high) {
        dists[d] = (q[d] - root_box[d].high) * (q[d] - root_box[d].high);
        distsq += dists[d];
      }
    }
    SearchLevel(result, q, 0, distsq, dists);
  }

  template <class Result>
  void SearchLevel(Result& result, const float* q, int node_id, float mindistsq,
                   float* dists) const {
    const Node& node = nodes[static_cast<std::size_t>(node_id)];
    if (node.child1 < 0) {
      for (int i = node.left; i < node.right; ++i) {
        const float* p = data.data() + 3 * static_cast<std::size_t>(i);
        // L2_Simple: ((0 + d0^2) + d1^2) + d2^2 in float.
        float dist = 0.0f, diff = q[0] - p[0];
        dist += diff * diff;
        diff = q[1] - p[1];
        dist += diff * diff;
        diff = q[2] - p[2];
        dist += diff * diff;
        if (dist < result.Worst()) result.Add(dist, vind[static_cast<std::size_t>(i)]);
      }
      return;
    }
    const int idx = node.divfeat;
    const float val = q[idx];
    const float diff1 = val - node.divlow, diff2 = val - node.divhigh;
    int best, other;
    float cut_dist;
    if ((diff1 + diff2) < 0) {
      best = node.child1, other = node.child2;
      cut_dist = (val - node.divhigh) * (val - node.divhigh);
    } else {
      best = node.child2, other = node.child1;
      cut_dist = (val - node.divlow) * (val - node.divlow);
    }
    SearchLevel(result, q, best, mindistsq, dists);
    const float dst = dists[idx];
    mindistsq = mindistsq + cut_dist - dst;
    dists[idx] = cut_dist;
    if (mindistsq <= result.Worst()) SearchLevel(result, q, other, mindistsq, dists);
    dists[idx] = dst;
  }
};

namespace {

constexpr float kFloatMax = std::numeric_limits<float>::max();

// FLANN's KNNSimpleResultSet (k <= 250): sorted insertion, a tie goes after the points already
// kept at that distance, a point at the k-th distance is not taken.
struct KnnSimple {
  int capacity, count = 0;
  float worst = kFloatMax;
  float* dist;
  int* row;
  KnnSimple(int k, float* d, int* r) : capacity(k), dist(d), row(r) { dist[k - 1] = kFloatMax; }
  float Worst() const { return worst; }
  void Add(float d, int index) {
    if (d >= worst) return;
    if (count < capacity) ++count;
    int i = count - 1;
    for (; i > 0; --i) {
      if (dist[i - 1] > d) {
        dist[i] = dist[i - 1];
        row[i] = row[i - 1];
      } else {
        break;
      }
    }
    dist[i] = d;
    row[i] = index;
    worst = dist[capacity - 1];
  }
};

// FLANN's (distance, index) order, DistanceIndex::operator<.
struct DistIndex {
  float dist;
  std::size_t index;
  bool operator<(const DistIndex& o) const {
    return dist < o.dist || (dist == o.dist && index < o.index);
  }
};

// FLANN's KNNResultSet2 (k > 250): a max-heap of the k best, sorted at the end.
struct KnnHeap {
  std::size_t capacity;
  float worst = kFloatMax;
  bool full = false;
  std::vector<DistIndex> heap;
  explicit KnnHeap(int k) : capacity(static_cast<std::size_t>(k)) { heap.reserve(capacity); }
  float Worst() const { return worst; }
  void Add(float d, int index) {
    if (d >= worst) return;
    if (heap.size() == capacity) {
      std::pop_heap(heap.begin(), heap.end());
      heap.pop_back();
    }
    heap.push_back(DistIndex{d, static_cast<std::size_t>(index)});
    if (full) std::push_heap(heap.begin(), heap.end());
    if (heap.size() == capacity) {
      if (!full) {
        std::make_heap(heap.begin(), heap.end());
        full = true;
      }
      worst = heap[0].dist;
    }
  }
};

// FLANN's KNNRadiusResultSet with one slot (radiusSearch with max_neighbors 1): the first point
// at the smallest distance below the bound, or none.
struct NearestBelow {
  float worst;
  int row = -1;
  explicit NearestBelow(float bound) : worst(bound) {}
  float Worst() const { return worst; }
  void Add(float d, int index) {
    if (d >= worst) return;
    worst = d;
    row = index;
  }
};

// FLANN's RadiusResultSet: every point below the bound, sorted by (distance, index) at the end.
struct AllBelow {
  float bound;
  std::vector<DistIndex> found;
  float Worst() const { return bound; }
  void Add(float d, int index) {
    if (d < bound) found.push_back(DistIndex{d, static_cast<std::size_t>(index)});
  }
};

}  // namespace

KdTree::KdTree(const Points3& points, int leaf_size) : impl_(std::make_unique<Impl>()) {
  MIRRORCAL_CHECK(leaf_size > 0, "leaf_size must be positive");
  impl_->points = points;
  impl_->leaf_size = leaf_size;
  impl_->cloud.reserve(3 * points.cols());
  for (Eigen::Index i = 0; i < points.cols(); ++i) {
    if (!points.col(i).allFinite()) continue;
    for (int k = 0; k < 3; ++k) impl_->cloud.push_back(static_cast<float>(points(k, i)));
    impl_->original.push_back(static_cast<int>(i));
  }
  if (impl_->original.empty()) return;
  impl_->Build();
  impl_->cloud = std::vector<float>();  // the search reads the reordered copy
}

KdTree::~KdTree() = default;
KdTree::KdTree(KdTree&&) noexcept = default;
KdTree& KdTree::operator=(KdTree&&) noexcept = default;

int KdTree::size() const { return static_cast<int>(impl_->original.size()); }
const Points3& KdTree::points() const { return impl_->points; }

namespace {
void ToFloat(const Vec3& query, float* q) {
  q[0] = static_cast<float>(query.x());
  q[1] = static_cast<float>(query.y());
  q[2] = static_cast<float>(query.z());
}
}  // namespace

int KdTree::Nearest(const Vec3& query, double* squared_distance) const {
  if (impl_->nodes.empty()) return -1;
  float q[3];
  ToFloat(query, q);
  // FLANN's KNNSimpleResultSet with one slot keeps what NearestBelow keeps.
  NearestBelow result(kFloatMax);
  impl_->Search(result, q);
  if (result.row < 0) return -1;
  const int original = impl_->original[static_cast<std::size_t>(result.row)];
  if (squared_distance) *squared_distance = (impl_->points.col(original) - query).squaredNorm();
  return original;
}

int KdTree::NearestWithin(const Vec3& query, double max_distance,
                          double* squared_distance) const {
  if (impl_->nodes.empty() || !(max_distance > 0.0)) return -1;
  float q[3];
  ToFloat(query, q);
  // The tree compares squared float distances: search a hair wider, decide in double below.
  const double r = max_distance * (1.0 + 1e-6) + 1e-9;
  NearestBelow result(static_cast<float>(r * r));
  impl_->Search(result, q);
  if (result.row < 0) return -1;
  const int original = impl_->original[static_cast<std::size_t>(result.row)];
  const double d2 = (impl_->points.col(original) - query).squaredNorm();
  if (d2 > max_distance * max_distance) return -1;
  if (squared_distance) *squared_distance = d2;
  return original;
}

void KdTree::KNearest(const Vec3& query, int k, std::vector<int>* indices,
                      std::vector<double>* squared_distances) const {
  indices->clear();
  if (squared_distances) squared_distances->clear();
  if (impl_->nodes.empty() || k <= 0) return;
  k = std::min(k, size());
  float q[3];
  ToFloat(query, q);
  auto emit = [&](int row) {
    const int original = impl_->original[static_cast<std::size_t>(row)];
    indices->push_back(original);
    if (squared_distances)
      squared_distances->push_back((impl_->points.col(original) - query).squaredNorm());
  };
  // FLANN switches to its heap result set above 250 neighbours (KNN_HEAP_THRESHOLD).
  constexpr int kSimpleMax = 250;
  if (k <= kSimpleMax) {
    std::array<float, kSimpleMax> dist;
    std::array<int, kSimpleMax> row;
    KnnSimple result(k, dist.data(), row.data());
    impl_->Search(result, q);
    for (int j = 0; j < result.count; ++j) emit(row[static_cast<std::size_t>(j)]);
    return;
  }
  KnnHeap result(k);
  impl_->Search(result, q);
  std::sort(result.heap.begin(), result.heap.end());
  for (const DistIndex& e : result.heap) emit(static_cast<int>(e.index));
}

void KdTree::Radius(const Vec3& query, double radius, std::vector<int>* indices,
                    std::vector<double>* squared_distances) const {
  indices->clear();
  if (squared_distances) squared_distances->clear();
  if (impl_->nodes.empty() || !(radius > 0.0)) return;
  float q[3];
  ToFloat(query, q);
  AllBelow result{static_cast<float>(radius * radius), {}};
  impl_->Search(result, q);
  std::sort(result.found.begin(), result.found.end());
  for (const DistIndex& e : result.found) {
    const int original = impl_->original[e.index];
    indices->push_back(original);
    if (squared_distances)
      squared_distances->push_back((impl_->points.col(original) - query).squaredNorm());
  }
}

}  // namespace mirrorcal::solvers
