#include "mirrorcal/geometry/manifold.hpp"

#include <cmath>

namespace mirrorcal::geometry {
namespace {

// Householder reflection with H x = -s e_z, s = sign(x_z); w = x + s e_z never cancels.
struct Householder {
  Mat3 H;
  double s;
};

Householder MakeHouseholder(const Vec3& x) {
  const double s = x.z() >= 0.0 ? 1.0 : -1.0;
  Vec3 w = x;
  w.z() += s;
  return {Mat3::Identity() - 2.0 * w * w.transpose() / w.squaredNorm(), s};
}

}  // namespace

Vec3 SpherePlus(const Vec3& x, const Vec2& delta) {
  const Householder h = MakeHouseholder(x);
  const double a = delta.norm();
  // sin(a)/a -> 1 - a^2/6 for tiny a, to stay smooth at 0.
  const double sinc = a < 1e-8 ? 1.0 - a * a / 6.0 : std::sin(a) / a;
  const Vec3 z(sinc * delta.x(), sinc * delta.y(), -h.s * std::cos(a));
  return (h.H * z).normalized();
}

Vec2 SphereMinus(const Vec3& y, const Vec3& x) {
  const Householder h = MakeHouseholder(x);
  const Vec3 z = h.H * y.normalized();
  const Vec2 zxy = z.head<2>();
  const double sin_a = zxy.norm();
  const double a = std::atan2(sin_a, -h.s * z.z());
  if (sin_a < 1e-12) return zxy;  // a ~ sin a at the base point
  return (a / sin_a) * zxy;
}

Eigen::Matrix<double, 3, 2> SpherePlusJacobian(const Vec3& x) {
  return MakeHouseholder(x).H.leftCols<2>();
}

Plane PlanePlus(const Plane& plane, const Vec3& delta) {
  return Plane{SpherePlus(plane.n, delta.head<2>()), plane.d + delta.z()};
}

Vec3 PlaneMinus(const Plane& y, const Plane& x) {
  Vec3 out;
  out.head<2>() = SphereMinus(y.n, x.n);
  out.z() = y.d - x.d;
  return out;
}

}  // namespace mirrorcal::geometry
