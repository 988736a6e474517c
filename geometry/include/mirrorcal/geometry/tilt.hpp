#pragma once
/// @file tilt.hpp
/// The tilt unit: the paper's H_S(theta, r) and a general model that reduces to it.

#include <string>

#include "mirrorcal/geometry/types.hpp"

namespace mirrorcal::geometry {

/// The paper's tilt transform H_S(theta, r) = T_base_tilted: maps points from the tilted sensor
/// frame S(theta) to the base frame B. The tilt axis is parallel to y and passes through
/// (0, 0, -r) in B (behind the optical centre):
///   H_S = [[cos t, 0, -sin t, -r sin t],
///          [0,     1,  0,      0       ],
///          [sin t, 0,  cos t, -r(1 - cos t)],
///          [0, 0, 0, 1]].
/// Positive theta turns the optical axis toward -x (the optical axis of S(theta) in B is
/// (-sin t, 0, cos t)). H_S(0, r) = I and H_S(t1) H_S(t2) = H_S(t1 + t2).
Mat4 TiltTransform(double theta_rad, double r_m);

/// d H_S / d theta, for analytic Jacobians.
Mat4 TiltTransformDerivativeTheta(double theta_rad, double r_m);

/// A general single-axis tilt unit. The sensor turns by the physical angle
/// phi = theta_cmd_quantised + zero_offset about the axis through `axis_point` (base frame)
/// along `axis_direction` (unit, right-hand rule). Then
///   T_base_tilted = [R(a, phi) | p - R(a, phi) p].
/// The paper's unit is axis_direction = (0, -1, 0), axis_point = (0, 0, -r), zero offset 0,
/// for which T_base_tilted is exactly H_S(theta, r) (see Paper()).
struct TiltUnitModel {
  Vec3 axis_direction = -Vec3::UnitY();   ///< unit vector, base frame
  Vec3 axis_point = Vec3(0.0, 0.0, -0.06);  ///< metres, base frame
  double zero_offset_rad = 0.0;   ///< encoder zero offset: physical = commanded + offset
  double resolution_rad = 0.0;    ///< commanded-angle step; 0 = continuous
  double min_angle_rad = -1.2;    ///< commanded-angle limits (radians)
  double max_angle_rad = 1.2;

  /// The paper's unit with radius r (metres) and no offset, continuous angles.
  static TiltUnitModel Paper(double r_m);

  /// The tilt radius r when the axis is the paper's (parallel to y, through the z axis):
  /// r = -axis_point.z().
  double radius() const { return -axis_point.z(); }

  /// Rounds a commanded angle to the unit's resolution (identity when resolution is 0).
  double Quantize(double theta_cmd_rad) const;

  /// T_base_tilted for a commanded angle (quantised first).
  Mat4 TBaseTilted(double theta_cmd_rad) const;

  /// "" or "<field>: <reason>" for the first field out of range (error.hpp).
  std::string Validate() const;
};

}  // namespace mirrorcal::geometry
