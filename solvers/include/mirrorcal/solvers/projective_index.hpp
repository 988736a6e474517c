#pragma once
/// @file projective_index.hpp
/// Neighbour lookup in a cloud seen from one viewpoint (a depth scan, organised or not).
///
/// The points are binned by direction on the image plane z = 1 of the viewpoint's frame
/// (u = x / z, v = y / z), with bins about as wide as the scan's angular pitch, so that a bin
/// holds about one point. A query is projected the same way and only the bins around its
/// projection are searched: O(1) per query, and the index is built in two passes (no tree).
/// This is the projective association of depth-image registration (Newcombe et al. 2011,
/// KinectFusion), made exact within the searched window by comparing 3-D distances.
///
/// The index refers to the cloud it was built on (as nanoflann's adaptors do): the cloud must
/// outlive it and stay unchanged. Points with z <= 0 or non-finite coordinates are skipped but
/// keep their indices.

#include <vector>

#include "mirrorcal/geometry/types.hpp"

namespace mirrorcal::solvers {

class ProjectiveIndex {
 public:
  /// @param points cloud in the viewpoint's frame (the sensor at the origin, looking along +z)
  /// @param bin_size bin width on the image plane (1 / focal length in pixels is one pixel);
  ///        0 = estimated from the cloud (the bin that holds one point on average)
  /// @param threads threads of the projection passes (>= 1); the index does not depend on it
  explicit ProjectiveIndex(const Points3& points, double bin_size = 0.0, int threads = 1);
  /// The index keeps a pointer to `points` (points()), so they must outlive it: a temporary
  /// cloud would dangle at the end of the statement.
  ProjectiveIndex(Points3&& points, double bin_size = 0.0, int threads = 1) = delete;

  /// Nearest indexed point within max_distance (metres) of `query` among the bins the query's
  /// distance sphere can reach, or -1; writes the squared distance when asked.
  int Nearest(const Vec3& query, double max_distance, double* squared_distance = nullptr) const;

  /// The point seen in the direction closest to the query's, among the query's bin and its
  /// eight neighbours (compared on the image plane), or -1. Unlike Nearest, the choice does not
  /// depend on the points' ranges: for a scan whose noise lies along its rays (a depth sensor's)
  /// the chosen point's noise is independent of the query's, so residuals against it keep their
  /// full variance (the 3-D nearest point of a noisy cloud is picked partly by its noise).
  int NearestInDirection(const Vec3& query) const;

  /// Calls f(index, da, db) for every point in the bins within +-half_bins of point i's bin
  /// (i included), (da, db) the bin offset, in bin order.
  template <typename F>
  void ForEachInWindow(int i, int half_bins, F&& f) const;

  /// The tile of point i when the grid is cut into tiles of tile_bins x tile_bins bins: an
  /// integer key, -1 for a point that is not indexed.
  int Tile(int i, int tile_bins) const;

  /// Distance from point i to its nearest other indexed point in the neighbouring bins (metres;
  /// +inf when it has none there): the local sample spacing.
  double Spacing(int i) const;

  int size() const { return count_; }
  double bin_size() const { return bin_; }
  const Points3& points() const { return *points_; }

 private:
  struct Entry {
    float u, v;  // image-plane coordinates
    int index;   // column of the cloud
  };
  void BinOf(double u, double v, int* a, int* b) const;
  const Points3* points_;
  double bin_ = 0.0, u0_ = 0.0, v0_ = 0.0;
  int nu_ = 0, nv_ = 0, count_ = 0;
  std::vector<int> start_;      // CSR: entries of cell c are entries_[start_[c] .. start_[c + 1])
  std::vector<Entry> entries_;  // in bin order
  std::vector<int> cell_of_;    // per column: its cell, -1 when not indexed
};

template <typename F>
void ProjectiveIndex::ForEachInWindow(int i, int half_bins, F&& f) const {
  const int c0 = cell_of_[static_cast<std::size_t>(i)];
  if (c0 < 0) return;
  const int a0 = c0 % nu_, b0 = c0 / nu_;
  for (int b = std::max(0, b0 - half_bins); b <= std::min(nv_ - 1, b0 + half_bins); ++b)
    for (int a = std::max(0, a0 - half_bins); a <= std::min(nu_ - 1, a0 + half_bins); ++a) {
      const int c = b * nu_ + a;
      for (int t = start_[c]; t < start_[c + 1]; ++t) f(entries_[t].index, a - a0, b - b0);
    }
}

}  // namespace mirrorcal::solvers
