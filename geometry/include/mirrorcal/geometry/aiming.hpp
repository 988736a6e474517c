#pragma once
/// @file aiming.hpp
/// Aiming the tilt unit at a target directly or through the mirror (the paper's Sec. III-B).

#include <optional>

#include "mirrorcal/geometry/mirror.hpp"
#include "mirrorcal/geometry/tilt.hpp"

namespace mirrorcal::geometry {

/// The virtual target X_tv = H_m^-1 X_t: where a real target appears behind the mirror.
Vec3 VirtualTarget(const Plane& mirror, const Vec3& X_t);

/// The commanded tilt that puts the point X (base frame) on the optical axis of S(theta),
/// i.e. x_S = 0 (the tilt only turns in the plane normal to its axis, so the component along
/// the axis stays). Exact for the general model: with w = X - p and the axis a,
/// x_S(phi) = A + B cos phi + C sin phi is solved in closed form, not by the paper's
/// small-offset approximation tan(theta) ~ -x / z. For the paper's unit this is
/// theta = atan2(-x, z + r). Of the solutions, the one with X in front of the sensor
/// (z_S > 0) and the smallest |theta| is returned. The result is not quantised; std::nullopt if
/// no solution exists (X on the axis).
std::optional<double> AimTiltAngle(const TiltUnitModel& tilt, const Vec3& X);

/// Tilt to sense a target through the mirror: AimTiltAngle of the virtual target.
std::optional<double> ReflectionTiltAngle(const TiltUnitModel& tilt, const Plane& mirror,
                                          const Vec3& X_t);

/// The paper's range factor D_reflect = 1 / cos(theta): the optical path to a target seen
/// through a mirror grows by this factor relative to straight-down sensing of the same depth.
double ReflectRangeFactor(double theta_rad);

/// Where the ray from the tilted optical centre to a virtual point crosses a mirror.
struct MirrorRayCheck {
  bool hits = false;           ///< crosses the rectangle between the sensor and the virtual point
  Vec3 hit_point = Vec3::Zero();  ///< on the mirror plane (base frame), valid if the plane is crossed
  double path_length_m = 0.0;  ///< optical path sensor -> mirror -> real point (= |X_tv - C|)
  double incidence_rad = 0.0;  ///< angle between the ray and the mirror normal
};

/// Checks that the reflection ray toward the virtual point X_tv, from the optical centre of
/// S(theta_cmd), passes through the mirror rectangle (grown by margin_m).
MirrorRayCheck CheckReflectionRay(const TiltUnitModel& tilt, double theta_cmd_rad,
                                  const MirrorRectangle& mirror, const Vec3& X_tv,
                                  double margin_m = 0.0);

}  // namespace mirrorcal::geometry
