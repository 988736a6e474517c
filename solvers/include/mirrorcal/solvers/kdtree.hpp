#pragma once
/// @file kdtree.hpp
/// Nearest-neighbour search over a 3-D point set (FLANN's single kd-tree behind a pimpl, so no
/// FLANN header reaches users). Exact search (no approximation), deterministic, and safe to query
/// from several threads at once.

#include <memory>
#include <vector>

#include "mirrorcal/geometry/types.hpp"

namespace mirrorcal::solvers {

class KdTree {
 public:
  /// Builds the tree over the columns of `points` (copied). Non-finite columns are skipped but
  /// keep their indices (they are never returned). `leaf_size`: the most points a leaf holds
  /// (FLANN's leaf_max_size). The search is exact for any size; 24 instead of FLANN's 10 took
  /// 0.95x the CPU time of the normals' 24 nearest neighbours and 0.88x of the associations'
  /// bounded nearest point (bench_select, BM_KdTree*).
  explicit KdTree(const Points3& points, int leaf_size = 24);
  ~KdTree();
  KdTree(KdTree&&) noexcept;
  KdTree& operator=(KdTree&&) noexcept;
  KdTree(const KdTree&) = delete;
  KdTree& operator=(const KdTree&) = delete;

  /// Number of indexed (finite) points.
  int size() const;
  const Points3& points() const;

  /// Nearest point: returns its column index and writes the squared distance (m^2); -1 when
  /// the tree is empty.
  int Nearest(const Vec3& query, double* squared_distance) const;

  /// Nearest point within `max_distance` (metres), or -1 when there is none; writes the squared
  /// distance when `squared_distance` is not null. The search prunes
  /// every branch beyond max_distance, so a query far from all points costs about as much as
  /// one near them (an unbounded search from a query 0.5 m off a dense surface visits many
  /// leaves: ICP from a far start spent ~40 ms per iteration there).
  int NearestWithin(const Vec3& query, double max_distance, double* squared_distance) const;

  /// Up to k nearest neighbours, sorted by distance. Indices are columns of points().
  void KNearest(const Vec3& query, int k, std::vector<int>* indices,
                std::vector<double>* squared_distances) const;

  /// All neighbours within `radius` (metres), sorted by distance.
  void Radius(const Vec3& query, double radius, std::vector<int>* indices,
              std::vector<double>* squared_distances) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace mirrorcal::solvers
