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

/// Like VoxelDownsample, but keeps per voxel the input point nearest to the voxel's centroid:
/// an actual surface sample. Centroids of a curved surface lie inside it (by ~s^2 / (8 R) for
/// voxel s and radius R: 0.6 mm for a 15 mm voxel on a 50 mm link), which biases point-to-plane
/// fits; representatives do not.
Points3 VoxelRepresentatives(const Points3& points, double voxel_m);

/// Surface normals by PCA over the k nearest neighbours (the eigenvector of the smallest
/// eigenvalue of the neighbourhood covariance), oriented toward `viewpoint`. `planarity` (if
/// given) receives lambda_min / (lambda_0 + lambda_1 + lambda_2), the surface variation of Pauly
/// et al. 2002: ~0 on planes, 1/3 for isotropic clutter. Columns with fewer than 3 neighbours
/// get a NaN normal.
/// `projected` (if given) receives each point projected onto its fitted local plane (the
/// neighbourhood centroid plus the point's in-plane offset): a denoised surface sample whose
/// error along the normal is ~sigma / sqrt(k) instead of sigma.
Points3 EstimateNormals(const Points3& points, const KdTree& tree, int k, const Vec3& viewpoint,
                        std::vector<double>* planarity = nullptr, Points3* projected = nullptr);

/// Robust statistics of a set of non-negative values (e.g. absolute residuals).
struct RobustStats {
  double rms = 0.0;
  double median = 0.0;
  double p95 = 0.0;
  int count = 0;
};
RobustStats ComputeStats(std::vector<double> values);

}  // namespace mirrorcal::solvers
