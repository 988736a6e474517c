#include "mirrorcal/geometry/tilt.hpp"

#include <cmath>

namespace mirrorcal::geometry {

Mat4 TiltTransform(double theta, double r) {
  const double c = std::cos(theta), s = std::sin(theta);
  Mat4 H;
  H << c, 0, -s, -r * s,  //
      0, 1, 0, 0,         //
      s, 0, c, -r * (1.0 - c),  //
      0, 0, 0, 1;
  return H;
}

Mat4 TiltTransformDerivativeTheta(double theta, double r) {
  const double c = std::cos(theta), s = std::sin(theta);
  Mat4 D;
  D << -s, 0, -c, -r * c,  //
      0, 0, 0, 0,          //
      c, 0, -s, -r * s,    //
      0, 0, 0, 0;
  return D;
}

TiltUnitModel TiltUnitModel::Paper(double r_m) {
  TiltUnitModel m;
  m.axis_direction = -Vec3::UnitY();
  m.axis_point = Vec3(0.0, 0.0, -r_m);
  return m;
}

double TiltUnitModel::Quantize(double theta_cmd) const {
  if (resolution_rad <= 0.0) return theta_cmd;
  return std::round(theta_cmd / resolution_rad) * resolution_rad;
}

Mat4 TiltUnitModel::TBaseTilted(double theta_cmd) const {
  const double phi = Quantize(theta_cmd) + zero_offset_rad;
  const Mat3 R = Eigen::AngleAxisd(phi, axis_direction.normalized()).toRotationMatrix();
  return MakeTransform(R, axis_point - R * axis_point);
}

std::string TiltUnitModel::Validate() const {
  if (!axis_direction.allFinite() || std::abs(axis_direction.norm() - 1.0) > 1e-9)
    return "axis_direction: must be a finite unit vector";
  if (!axis_point.allFinite()) return "axis_point: must be finite";
  if (!std::isfinite(zero_offset_rad) || std::abs(zero_offset_rad) > 0.5)
    return "zero_offset_rad: must be finite and within +-0.5 rad";
  if (!std::isfinite(resolution_rad) || resolution_rad < 0.0 || resolution_rad > 0.1)
    return "resolution_rad: must be in [0, 0.1] rad";
  if (!(min_angle_rad >= -M_PI)) return "min_angle_rad: must be >= -pi";
  if (!(max_angle_rad <= M_PI)) return "max_angle_rad: must be <= pi";
  if (!(min_angle_rad < max_angle_rad)) return "min_angle_rad: must be < max_angle_rad";
  return "";
}

}  // namespace mirrorcal::geometry
