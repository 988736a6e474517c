#include "mirrorcal/geometry/metrics.hpp"

#include <algorithm>
#include <cmath>

namespace mirrorcal::geometry {

double RotationAngle(const Mat3& R) {
  // Equal to acos(clamp((tr R - 1) / 2)), but atan2 of (sin, cos) keeps full precision for the
  // sub-millidegree errors the studies report (acos loses half the digits near 0).
  const double cos_a = std::clamp((R.trace() - 1.0) / 2.0, -1.0, 1.0);
  const Vec3 axis_sin(R(2, 1) - R(1, 2), R(0, 2) - R(2, 0), R(1, 0) - R(0, 1));
  const double sin_a = 0.5 * axis_sin.norm();
  return std::atan2(sin_a, cos_a);
}

MirrorError TransformError(const Mat4& H_est, const Mat4& H_true) {
  const Mat4 E = H_est.inverse() * H_true;
  MirrorError e;
  e.rotation_rad = RotationAngle(E.topLeftCorner<3, 3>());
  e.translation_m = E.topRightCorner<3, 1>().norm();
  return e;
}

MirrorError ComputeMirrorError(const Plane& est, const Plane& truth) {
  MirrorError e = TransformError(ReflectionMatrix(est), ReflectionMatrix(truth));
  // (n, d) and (-n, -d) are the same plane: align signs before comparing.
  const double sign = est.n.dot(truth.n) >= 0.0 ? 1.0 : -1.0;
  const double c = std::clamp(sign * est.n.dot(truth.n), -1.0, 1.0);
  e.normal_angle_rad = std::acos(c);
  e.offset_m = std::abs(sign * est.d - truth.d);
  return e;
}

}  // namespace mirrorcal::geometry
