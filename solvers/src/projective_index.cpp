#include "mirrorcal/solvers/projective_index.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>

#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/parallel.hpp"

namespace mirrorcal::solvers {

namespace {

// floor(x) as an int, for x within int's range (static_cast<int>(std::floor(x)) to the bit),
// without the call to libm's floor (the build targets x86-64 without SSE4.1's round
// instruction) and inlined: a member defined in a shared library's .cpp is not inlined by its
// callers there (it may be interposed), and the queries call this per point.
inline int FloorToInt(double x) {
  const int i = static_cast<int>(x);  // truncates toward zero
  return static_cast<double>(i) > x ? i - 1 : i;
}

// BinOf's arithmetic, for the queries here to inline.
inline void Bin(double u, double v, double u0, double v0, double bin, int* a, int* b) {
  *a = FloorToInt((u - u0) / bin);
  *b = FloorToInt((v - v0) / bin);
}

}  // namespace

ProjectiveIndex::ProjectiveIndex(const Points3& points, double bin_size, int threads)
    : points_(&points) {
  MIRRORCAL_CHECK(std::isfinite(bin_size) && bin_size >= 0.0, "bin_size " << bin_size);
  MIRRORCAL_CHECK(threads >= 1, "threads " << threads);
  const Eigen::Index n = points.cols();
  cell_of_.assign(static_cast<std::size_t>(n), -1);
  std::vector<float> uv(2 * static_cast<std::size_t>(n));
  // Projection and extent in parallel chunks: min, max and counts are exact in any order, so
  // the index is the same for every thread count.
  struct Extent {
    double u_lo = INFINITY, u_hi = -INFINITY, v_lo = INFINITY, v_hi = -INFINITY;
    int count = 0;
  };
  std::vector<Extent> extents(static_cast<std::size_t>(threads));
  std::atomic<int> next_extent{0};
  ParallelFor(n, threads, [&](Eigen::Index begin, Eigen::Index end) {
    Extent e;
    for (Eigen::Index i = begin; i < end; ++i) {
      const double x = points(0, i), y = points(1, i), z = points(2, i);
      if (!(z > 0.0) || !std::isfinite(x) || !std::isfinite(y) || !std::isfinite(z)) continue;
      const double inv = 1.0 / z, u = x * inv, v = y * inv;
      uv[2 * i] = static_cast<float>(u);
      uv[2 * i + 1] = static_cast<float>(v);
      cell_of_[i] = 0;  // indexed; the cell follows
      e.u_lo = std::min(e.u_lo, u), e.u_hi = std::max(e.u_hi, u);
      e.v_lo = std::min(e.v_lo, v), e.v_hi = std::max(e.v_hi, v);
      ++e.count;
    }
    extents[static_cast<std::size_t>(next_extent++)] = e;
  });
  double u_lo = INFINITY, u_hi = -INFINITY, v_lo = INFINITY, v_hi = -INFINITY;
  for (const Extent& e : extents) {
    u_lo = std::min(u_lo, e.u_lo), u_hi = std::max(u_hi, e.u_hi);
    v_lo = std::min(v_lo, e.v_lo), v_hi = std::max(v_hi, e.v_hi);
    count_ += e.count;
  }
  if (count_ == 0) return;
  // One point per bin on average over the cloud's extent (a scan fills most of its extent).
  bin_ = bin_size > 0.0 ? bin_size
                        : std::max(std::sqrt((u_hi - u_lo) * (v_hi - v_lo) / count_), 1e-6);
  // A grid of more than ~64 M cells means a nonsensical bin for the extent: coarsen it.
  while ((u_hi - u_lo) / bin_ * (v_hi - v_lo) / bin_ > 6.4e7) bin_ *= 2.0;
  u0_ = u_lo, v0_ = v_lo;
  nu_ = static_cast<int>((u_hi - u_lo) / bin_) + 1;
  nv_ = static_cast<int>((v_hi - v_lo) / bin_) + 1;
  ParallelFor(n, threads, [&](Eigen::Index begin, Eigen::Index end) {
    for (Eigen::Index i = begin; i < end; ++i) {
      if (cell_of_[i] < 0) continue;
      int a = 0, b = 0;
      Bin(uv[2 * i], uv[2 * i + 1], u0_, v0_, bin_, &a, &b);
      a = std::clamp(a, 0, nu_ - 1), b = std::clamp(b, 0, nv_ - 1);  // float rounding at the rim
      cell_of_[i] = b * nu_ + a;
    }
  });
  // Counting sort by cell, stable in the column order.
  start_.assign(static_cast<std::size_t>(nu_) * nv_ + 1, 0);
  for (Eigen::Index i = 0; i < n; ++i)
    if (cell_of_[i] >= 0) ++start_[cell_of_[i] + 1];
  for (std::size_t c = 1; c < start_.size(); ++c) start_[c] += start_[c - 1];
  entries_.resize(count_);
  std::vector<int> fill(start_.begin(), start_.end() - 1);
  for (Eigen::Index i = 0; i < n; ++i)
    if (cell_of_[i] >= 0)
      entries_[fill[cell_of_[i]]++] = Entry{uv[2 * i], uv[2 * i + 1], static_cast<int>(i)};
}

void ProjectiveIndex::BinOf(double u, double v, int* a, int* b) const {
  Bin(u, v, u0_, v0_, bin_, a, b);
}

int ProjectiveIndex::Nearest(const Vec3& q, double max_distance, double* squared_distance) const {
  if (count_ == 0 || !q.allFinite() || !(q.z() > max_distance)) return -1;
  // The sphere of radius max_distance around q projects into a disc of angular radius
  // asin(max_distance / |q|) around its direction; on the plane z = 1 that is at most
  // max_distance / (z - max_distance) wide in u and v.
  const double reach = max_distance / (q.z() - max_distance);
  const int k = static_cast<int>(std::ceil(reach / bin_));
  int a0 = 0, b0 = 0;
  Bin(q.x() / q.z(), q.y() / q.z(), u0_, v0_, bin_, &a0, &b0);
  double best = max_distance * max_distance;
  int best_i = -1;
  for (int b = std::max(0, b0 - k); b <= std::min(nv_ - 1, b0 + k); ++b) {
    for (int a = std::max(0, a0 - k); a <= std::min(nu_ - 1, a0 + k); ++a) {
      const int c = b * nu_ + a;
      for (int t = start_[c]; t < start_[c + 1]; ++t) {
        const int i = entries_[t].index;
        const double d2 = (points_->col(i) - q).squaredNorm();
        // Ties go to the lower index, so the result does not depend on the bin order.
        if (d2 < best || (d2 == best && best_i >= 0 && i < best_i)) best = d2, best_i = i;
      }
    }
  }
  if (best_i >= 0 && squared_distance) *squared_distance = best;
  return best_i;
}

int ProjectiveIndex::NearestInDirection(const Vec3& q) const {
  if (count_ == 0 || !q.allFinite() || !(q.z() > 0.0)) return -1;
  const double u = q.x() / q.z(), v = q.y() / q.z();
  int a0 = 0, b0 = 0;
  Bin(u, v, u0_, v0_, bin_, &a0, &b0);
  double best = INFINITY;
  int best_i = -1;
  for (int b = std::max(0, b0 - 1); b <= std::min(nv_ - 1, b0 + 1); ++b) {
    for (int a = std::max(0, a0 - 1); a <= std::min(nu_ - 1, a0 + 1); ++a) {
      const int c = b * nu_ + a;
      for (int t = start_[c]; t < start_[c + 1]; ++t) {
        const Entry& e = entries_[t];
        const double du = e.u - u, dv = e.v - v;
        const double d2 = du * du + dv * dv;
        if (d2 < best || (d2 == best && e.index < best_i)) best = d2, best_i = e.index;
      }
    }
  }
  return best_i;
}

int ProjectiveIndex::Tile(int i, int tile_bins) const {
  MIRRORCAL_CHECK(i >= 0 && i < points_->cols() && tile_bins >= 1, "index " << i);
  const int c = cell_of_[static_cast<std::size_t>(i)];
  if (c < 0) return -1;
  const int tiles_u = (nu_ + tile_bins - 1) / tile_bins;
  return (c / nu_ / tile_bins) * tiles_u + (c % nu_) / tile_bins;
}

double ProjectiveIndex::Spacing(int i) const {
  MIRRORCAL_CHECK(i >= 0 && i < points_->cols(), "index " << i);
  const Vec3 p = points_->col(i);
  double best = std::numeric_limits<double>::infinity();
  ForEachInWindow(i, 1, [&](int j, int, int) {
    if (j != i) best = std::min(best, (points_->col(j) - p).squaredNorm());
  });
  return std::sqrt(best);
}

}  // namespace mirrorcal::solvers
