#pragma once
// Shared by the RANSAC initialisers of both methods: a feature cloud (coarse voxels, normals,
// FPFH) of a point set in the base frame.
#include "mirrorcal/calib/calibrate.hpp"
#include "mirrorcal/solvers/features.hpp"
#include "mirrorcal/solvers/ransac.hpp"

namespace mirrorcal::calib::internal {

struct FeatureCloud {
  Points3 points;
  Points3 normals;
  solvers::Features features;
};

/// How a feature cloud is made: voxel size and FPFH radius (m), k of the PCA normals, threads.
struct FeatureCloudOptions {
  double voxel_m = 0.03;
  double fpfh_radius_m = 0.15;
  int normal_neighbours = 12;
  int threads = 1;
};

/// Downsamples `points` (base frame) to voxel_m, estimates normals oriented toward
/// `viewpoint`, then FPFH.
FeatureCloud MakeFeatureCloud(const Points3& points, const Vec3& viewpoint,
                              const FeatureCloudOptions& o);

/// Feature matches source -> target, mutual first; every source point's nearest feature when
/// fewer than `min_mutual` mutual matches survive. The same for any number of `threads`.
solvers::Correspondences MatchClouds(const FeatureCloud& source, const FeatureCloud& target,
                                     int min_mutual, int threads = 1);

}  // namespace mirrorcal::calib::internal
