#pragma once
/// @file metrics.hpp
/// The error metrics every study reports, in one place.
///
/// For an estimated and a true mirror transform, E = H_est^-1 H_true is a proper rigid motion
/// (the product of two reflections). Rotational error = geodesic angle of E,
/// acos((tr R_E - 1) / 2) clamped to [-1, 1]; translational error = |t_E| (metres, base frame).
/// Also: the angle between the normals and the offset difference (after aligning signs).

#include "mirrorcal/geometry/mirror.hpp"

namespace mirrorcal::geometry {

struct MirrorError {
  double rotation_rad = 0.0;
  double translation_m = 0.0;
  double normal_angle_rad = 0.0;
  double offset_m = 0.0;
};

/// Geodesic angle of a rotation matrix (radians, in [0, pi]).
double RotationAngle(const Mat3& R);

/// Rotational and translational error of E = H_est^-1 H_true for general 4x4 transforms
/// (normal_angle/offset are left 0; use the Plane overload for those).
MirrorError TransformError(const Mat4& H_est, const Mat4& H_true);

/// All four metrics for two mirror planes.
MirrorError ComputeMirrorError(const Plane& est, const Plane& truth);

}  // namespace mirrorcal::geometry
