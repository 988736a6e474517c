#include "mirrorcal/geometry/aiming.hpp"

#include <algorithm>
#include <array>
#include <cmath>

namespace mirrorcal::geometry {

Vec3 VirtualTarget(const Plane& mirror, const Vec3& X_t) {
  // H_m is an involution, so H_m^-1 X_t = H_m X_t.
  return Reflect(mirror, X_t);
}

std::optional<double> AimTiltAngle(const TiltUnitModel& tilt, const Vec3& X) {
  // In S(phi): X_S = R(a, phi)^T (X - p) + p, and by Rodrigues with w = X - p,
  // R(a, -phi) w = a (a.w) + cos(phi) w_perp - sin(phi) (a x w). Hence
  // x_S(phi) = A + B cos(phi) + C sin(phi) with
  // A = e_x.(a (a.w)) + p_x, B = e_x.w_perp, C = -e_x.(a x w).
  const Vec3 a = tilt.axis_direction.normalized();
  const Vec3& p = tilt.axis_point;
  const Vec3 w = X - p;
  const Vec3 w_par = a * a.dot(w);
  const Vec3 w_perp = w - w_par;
  const Vec3 axw = a.cross(w);
  const double A = w_par.x() + p.x();
  const double B = w_perp.x();
  const double C = -axw.x();
  const double rho = std::hypot(B, C);
  if (!(rho > 1e-12) || std::abs(A) > rho) return std::nullopt;
  const double alpha = std::atan2(C, B);
  const double beta = std::acos(std::clamp(-A / rho, -1.0, 1.0));
  std::optional<double> best;
  for (const double phi : std::array<double, 2>{alpha + beta, alpha - beta}) {
    const double z_s = w_par.z() + p.z() + std::cos(phi) * w_perp.z() - std::sin(phi) * axw.z();
    if (!(z_s > 0.0)) continue;
    const double theta = std::remainder(phi - tilt.zero_offset_rad, 2.0 * M_PI);
    if (!best || std::abs(theta) < std::abs(*best)) best = theta;
  }
  return best;
}

std::optional<double> ReflectionTiltAngle(const TiltUnitModel& tilt, const Plane& mirror,
                                          const Vec3& X_t) {
  return AimTiltAngle(tilt, VirtualTarget(mirror, X_t));
}

double ReflectRangeFactor(double theta_rad) { return 1.0 / std::cos(theta_rad); }

MirrorRayCheck CheckReflectionRay(const TiltUnitModel& tilt, double theta_cmd_rad,
                                  const MirrorRectangle& mirror, const Vec3& X_tv,
                                  double margin_m) {
  MirrorRayCheck out;
  const Vec3 C = tilt.TBaseTilted(theta_cmd_rad).topRightCorner<3, 1>();
  const Vec3 ray = X_tv - C;
  out.path_length_m = ray.norm();
  if (!(out.path_length_m > 0.0)) return out;
  const Vec3 dir = ray / out.path_length_m;
  const Vec3 n = mirror.normal.normalized();
  const double denom = n.dot(dir);
  out.incidence_rad = std::acos(std::min(1.0, std::abs(denom)));
  if (std::abs(denom) < 1e-15) return out;
  const double s = n.dot(mirror.center - C) / denom;
  out.hit_point = C + s * dir;
  out.hits = s > 0.0 && s < out.path_length_m && mirror.ContainsProjection(out.hit_point, margin_m);
  return out;
}

}  // namespace mirrorcal::geometry
