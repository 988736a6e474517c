#pragma once
/// @file occlusion_figure.hpp
/// The bird's-eye-view picture of the occlusion job (PNG): the height image of a fused cloud
/// below the height threshold as grey levels (the robots removed, as the paper's BEV input),
/// with the detected occlusion shadows and the targets drawn over it. Box detections (issue 11,
/// step 4) are not drawn yet.

#include <string>

#include "mirrorcal/geometry/types.hpp"
#include "mirrorcal/pipeline/occlusion.hpp"
#include "mirrorcal/pipeline/tilt_planning.hpp"

namespace mirrorcal::pipeline {

/// Options of WriteOcclusionBevPng.
struct BevFigureOptions {
  int scale = 3;  ///< output pixels per grid cell (OcclusionDetection::grid), in [1, 16]
  /// "" or "<field>: <reason>" for the first field out of range (geometry/error.hpp).
  std::string Validate() const;
};

/// Writes the picture: the grey height image of `cloud_W` (W) on the detection's grid, below its
/// threshold (per cell 40 + 215 * highest z_W / threshold; black = no data), each region's shadow
/// tinted in its colour with its outline, each target as a cross labelled T<k> and, when `plan`
/// is given, "mirror m, tilt t deg" beside it; a legend line. RGB PNG, written atomically.
/// @throws InputError(path, "<file>") if the PNG cannot be written, or on invalid options
void WriteOcclusionBevPng(const std::string& path, const Points3& cloud_W,
                          const OcclusionDetection& detection, const TiltPlan* plan,
                          const BevFigureOptions& options = {});

}  // namespace mirrorcal::pipeline
