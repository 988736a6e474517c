#include "mirrorcal/geometry/glass.hpp"

#include <algorithm>
#include <cmath>

namespace mirrorcal::geometry {

std::string MirrorGlass::Validate() const {
  if (!(std::isfinite(thickness_m) && thickness_m >= 0.0 && thickness_m <= 0.05))
    return "thickness_mm: must be in [0, 50] mm";
  if (!(std::isfinite(refractive_index) && refractive_index >= 1.0 && refractive_index <= 3.0))
    return "refractive_index: must be in [1, 3]";
  if (!(std::isfinite(group_index) && group_index >= 1.0 && group_index <= 3.0))
    return "group_index: must be in [1, 3]";
  if (thickness_tolerance_m &&
      !(std::isfinite(*thickness_tolerance_m) && *thickness_tolerance_m >= 0.0 &&
        *thickness_tolerance_m <= 0.01))
    return "thickness_tolerance_mm: must be in [0, 10] mm";
  return "";
}

double MirrorGlass::ThicknessTolerance() const {
  if (!enabled()) return 0.0;
  if (thickness_tolerance_m) return *thickness_tolerance_m;
  // EN 572-2:2012, Table 1 (float glass): nominal 2, 3, 4, 5, 6 mm +-0.2; 8, 10, 12 mm +-0.3;
  // 15 mm +-0.5; 19, 25 mm +-1.0. A nominal thickness between two classes takes the thicker
  // class's tolerance; below 2 mm (not in the standard) the thinnest class's.
  const double t_mm = thickness_m * 1e3;
  if (t_mm <= 6.0) return 0.2e-3;
  if (t_mm <= 12.0) return 0.3e-3;
  if (t_mm <= 15.0) return 0.5e-3;
  return 1.0e-3;
}

double MirrorGlass::ThicknessStd() const { return ThicknessTolerance() / std::sqrt(3.0); }

// Derivation. A ray leaves the optical centre o along the unit direction u and meets the front
// face (unit normal n toward the sensor, cos_i = -n.u > 0) at p_f = o + s u. Refraction
// (Snell, sin_t = sin_i / n_p) turns it to eta u + (eta cos_i - cos_t) n, eta = 1 / n_p
// (Pharr et al., "Physically Based Rendering", Sec. 8.2); its part along the face is
// eta (u + cos_i n), so each crossing of the slab, t / cos_t long, carries it
// (t / cos_t) eta (u + cos_i n) sideways. After the reflection at the back layer and the second
// crossing it leaves the front face at p_f + D, D = 2 (t / cos_t) eta (u + cos_i n), along the
// first-surface reflection u' = u + 2 cos_i n, and reaches the real surface at
// X = p_f + D + s' u'. The time of flight counts the glass n_g times: the sensor reports the
// range L = s + 2 n_g t / cos_t + s' and places the point at o + L u = p_f + s' u + 2 n_g
// (t / cos_t) u. The front face's reflection H fixes p_f and D (both on or along the face) and
// maps u' to u, so H(X) = p_f + D + s' u. Hence
//   H(X) = measured + D - 2 n_g (t / cos_t) u = measured + Delta,
//   Delta = 2 (t / cos_t) [ eta (u + cos_i n) - n_g u ],
// and X = H(measured + Delta) exactly. u + cos_i n = u - (n.u) n is the tangential part of u,
// the same for either sign of n, so the sign convention of the plane does not matter.
Vec3 SecondSurfaceOffset(const Vec3& ray_dir, const Vec3& normal, const MirrorGlass& glass) {
  if (!glass.enabled()) return Vec3::Zero();
  const double n_dot_u = normal.dot(ray_dir);
  const double cos_i = std::abs(n_dot_u);
  const double eta = 1.0 / glass.refractive_index;
  const double sin2_i = std::max(0.0, 1.0 - cos_i * cos_i);
  const double cos_t = std::sqrt(1.0 - eta * eta * sin2_i);
  const double crossing = glass.thickness_m / cos_t;
  const Vec3 tangential = ray_dir - n_dot_u * normal;
  return 2.0 * crossing * (eta * tangential - glass.group_index * ray_dir);
}

Vec3 CorrectSecondSurface(const Vec3& origin, const Vec3& measured_virtual, const Vec3& normal,
                          const MirrorGlass& glass) {
  const Vec3 ray = measured_virtual - origin;
  const double range = ray.norm();
  if (!(range > 0.0) || !glass.enabled()) return measured_virtual;
  return measured_virtual + SecondSurfaceOffset(ray / range, normal, glass);
}

}  // namespace mirrorcal::geometry
