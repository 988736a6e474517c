#pragma once
/// @file cloud.hpp
/// Point-cloud utilities the calibration builds on: finite-point extraction, voxel-grid
/// downsampling and PCA normals. Deterministic; results do not depend on thread count.

#include <vector>

#include "mirrorcal/geometry/types.hpp"
#include "mirrorcal/solvers/kdtree.hpp"

namespace mirrorcal::solvers {

/// Columns of `points` that are finite, in order.
Points3 FiniteColumns(const Points3& points, std::vector<int>* kept_indices = nullptr);

/// Voxel-grid downsampling: one point per occupied voxel of edge `voxel_m` (metres), the
/// centroid of the points that fell into it. Output order is deterministic (sorted by voxel key).
/// Non-finite columns are ignored. `voxel_m` must be > 0.
Points3 VoxelDownsample(const Points3& points, double voxel_m);

/// Every k-th finite column, with k chosen so that at most `max_points` remain (all of them if
/// there are fewer). Unlike voxel grids this selection does not depend on the noisy positions,
/// so it leaves the noise zero-mean: a voxel grid cutting a noisy plane keeps one sample from
/// each thin tail slab as well as from the bulk, a bias along the normal of up to ~0.1 sigma.
Points3 StrideSubsample(const Points3& points, Eigen::Index max_points);

/// Surface normals by PCA over the k nearest neighbours (the eigenvector of the smallest
/// eigenvalue of the neighbourhood covariance), oriented toward `viewpoint`. `planarity` (if
/// given) receives lambda_min / (lambda_0 + lambda_1 + lambda_2), the surface variation of Pauly
/// et al. 2002: ~0 on planes, 1/3 for isotropic clutter. Columns with fewer than 3 neighbours
/// get a NaN normal. `threads` share the columns (the result does not depend on it).
Points3 EstimateNormals(const Points3& points, const KdTree& tree, int k, const Vec3& viewpoint,
                        std::vector<double>* planarity = nullptr, int threads = 1);

/// Normals by PCA over the neighbours within `radius_m` (metres) — a fixed metric scale, so
/// that the result does not depend on the sampling density (k nearest neighbours at full
/// resolution span only a few millimetres, where the noise dominates). At most
/// `max_neighbours` of them are used (the nearest). `normal_std` receives
/// sqrt(lambda_min / count): the spread along the normal (metres), ~sigma on a noisy plane and
/// ~radius / 4 across an edge. Columns with fewer than 5 neighbours get a NaN normal and an
/// infinite spread. `threads` splits the points (the result does not depend on it).
Points3 EstimateNormalsRadius(const Points3& points, const KdTree& tree, double radius_m,
                              int max_neighbours, const Vec3& viewpoint,
                              std::vector<double>* normal_std, int threads = 1);

/// Robust statistics of a set of non-negative values (e.g. absolute residuals).
struct RobustStats {
  double rms = 0.0;
  double median = 0.0;
  double p95 = 0.0;
  int count = 0;
};
RobustStats ComputeStats(std::vector<double> values);

}  // namespace mirrorcal::solvers
