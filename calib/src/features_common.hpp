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

/// Downsamples `points` (base frame) to fpfh_voxel_m, estimates normals oriented toward
/// `viewpoint`, then FPFH.
FeatureCloud MakeFeatureCloud(const Points3& points, const Vec3& viewpoint,
                              const CalibrationOptions& o);

/// Feature matches source -> target, mutual first, all nearest neighbours if too few survive.
solvers::Correspondences MatchClouds(const FeatureCloud& source, const FeatureCloud& target);

}  // namespace mirrorcal::calib::internal
