#include "mirrorcal/geometry/mirror.hpp"

#include <Eigen/Eigenvalues>
#include <cmath>

#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/metrics.hpp"

namespace mirrorcal::geometry {

Plane Plane::Canonical() const {
  if (d < 0.0) return Plane{-n, -d};
  return *this;
}

Plane MakePlane(const Vec3& normal, double d) {
  const double norm = normal.norm();
  MIRRORCAL_CHECK(std::isfinite(norm) && norm > 1e-12 && std::isfinite(d),
                  "plane normal must be finite and non-zero, got |n| = " << norm);
  return Plane{normal / norm, d / norm};
}

std::optional<Plane> PlaneThroughPoints(const Vec3& p0, const Vec3& p1, const Vec3& p2) {
  const Vec3 e1 = p1 - p0;
  const Vec3 e2 = p2 - p0;
  const Vec3 c = e1.cross(e2);
  if (!(c.norm() > 1e-12 * e1.norm() * e2.norm()) || c.norm() == 0.0) return std::nullopt;
  const Vec3 n = c.normalized();
  return Plane{n, -n.dot(p0)};
}

Mat4 ReflectionMatrix(const Plane& plane) {
  // H_m = [[I - 2 n n^T, -2 d n], [0, 1]] (paper's Sec. III-C, with the row 1 col 3 typo fixed).
  const Vec3& n = plane.n;
  return MakeTransform(Mat3::Identity() - 2.0 * n * n.transpose(), -2.0 * plane.d * n);
}

Vec3 Reflect(const Plane& plane, const Vec3& p) {
  return p - 2.0 * plane.SignedDistance(p) * plane.n;
}

std::optional<Plane> PlaneFromCorrespondence(const Vec3& v, const Vec3& p) {
  const Vec3 diff = v - p;
  const double len = diff.norm();
  if (!(len >= 1e-12)) return std::nullopt;
  const Vec3 n = diff / len;
  return Plane{n, -0.5 * n.dot(v + p)}.Canonical();
}

std::optional<ReflectionProjection> NearestReflection(const Mat4& T) {
  const Mat3 R = T.topLeftCorner<3, 3>();
  const Vec3 t = T.topRightCorner<3, 1>();
  if (!R.allFinite() || !t.allFinite() || !(R.determinant() < 0.0)) return std::nullopt;
  // R = (I - 2 n n^T) Q for a small rotation Q; the symmetric part of a pure reflection has the
  // eigenvalue -1 with eigenvector n and +1 (twice) on the plane. Eigen sorts ascending, so
  // the first eigenvector belongs to the eigenvalue closest to -1.
  const Mat3 S = 0.5 * (R + R.transpose());
  Eigen::SelfAdjointEigenSolver<Mat3> eig(S);
  const Vec3 n = eig.eigenvectors().col(0).normalized();
  ReflectionProjection out;
  out.plane = Plane{n, -0.5 * n.dot(t)}.Canonical();
  const Mat4 H = ReflectionMatrix(out.plane);
  const Mat3 Rm = H.topLeftCorner<3, 3>();
  out.rotation_residual = (R - Rm).norm();
  out.translation_residual = (t - H.topRightCorner<3, 1>()).norm();
  out.rotation_residual_rad = RotationAngle(Rm.transpose() * R);
  return out;
}

Plane MirrorRectangle::plane() const {
  const Vec3 n = normal.normalized();
  return Plane{n, -n.dot(center)};
}

bool MirrorRectangle::ContainsProjection(const Vec3& p, double margin) const {
  const Vec3 q = p - center;
  return std::abs(q.dot(u)) <= half_width + margin && std::abs(q.dot(v())) <= half_height + margin;
}

std::optional<double> MirrorRectangle::IntersectRay(const Vec3& origin, const Vec3& dir,
                                                    double margin) const {
  const double denom = normal.dot(dir);
  if (std::abs(denom) < 1e-15) return std::nullopt;
  const double s = normal.dot(center - origin) / denom;
  if (!(s > 0.0)) return std::nullopt;
  if (!ContainsProjection(origin + s * dir, margin)) return std::nullopt;
  return s;
}

RayClassifier::RayClassifier(const MirrorRectangle& mirror, const Vec3& origin, double margin)
    : origin_(origin),
      center_(mirror.center),
      normal_(mirror.normal),
      u_(mirror.u),
      v_(mirror.v()),
      n_dot_center_(mirror.normal.dot(mirror.center - origin)),
      outer_w_(mirror.half_width + margin),
      outer_h_(mirror.half_height + margin),
      inner_w_(mirror.half_width + -margin),
      inner_h_(mirror.half_height + -margin) {
  MIRRORCAL_CHECK(margin >= 0.0, "RayClassifier: margin must be >= 0 (got " << margin << ")");
}

RayPath RayClassifier::operator()(const Vec3& point) const {
  const Vec3 ray = point - origin_;
  const double len = ray.norm();
  const Vec3 dir = ray / len;
  // The plane crossing s along the unit direction; none when the ray runs parallel to the plane
  // or the plane lies behind the origin.
  const double denom = normal_.dot(dir);
  if (std::abs(denom) < 1e-15) return RayPath::kDirect;
  const double s = n_dot_center_ / denom;
  if (!(s > 0.0)) return RayPath::kDirect;
  const Vec3 q = Vec3(origin_ + s * dir) - center_;
  const double along_u = std::abs(q.dot(u_));
  const double along_v = std::abs(q.dot(v_));
  if (!(along_u <= outer_w_ && along_v <= outer_h_) || s >= len) return RayPath::kDirect;
  if (!(along_u <= inner_w_ && along_v <= inner_h_)) return RayPath::kAmbiguous;
  return RayPath::kViaMirror;
}

RayPath ClassifyRay(const MirrorRectangle& mirror, const Vec3& origin, const Vec3& point,
                    double margin) {
  return RayClassifier(mirror, origin, margin)(point);
}

}  // namespace mirrorcal::geometry
