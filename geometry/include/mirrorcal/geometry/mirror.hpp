#pragma once
/// @file mirror.hpp
/// Mirror planes and their Householder transforms.
///
/// A plane is n.x + d = 0 with |n| = 1. Its reflection (the paper's H_m) is
///   H_m = [[I - 2 n n^T, -2 d n], [0, 1]],
/// which maps a virtual point (behind the mirror) to the real point, and vice versa: H_m is an
/// involution (H_m^-1 = H_m) with det = -1. Written out for n = (a, b, c):
///   [[1-2a^2, -2ab,   -2ac,   -2ad],
///    [-2ab,   1-2b^2, -2bc,   -2bd],
///    [-2ac,   -2bc,   1-2c^2, -2cd]].
/// The paper prints row 1, column 3 as "-2ac - 2ad": that is a typo; the entry is -2ac and the
/// -2ad term belongs to column 4 only.

#include <cstdint>
#include <optional>

#include "mirrorcal/geometry/types.hpp"

namespace mirrorcal::geometry {

/// The plane n.x + d = 0, |n| = 1. The sign convention used by mirrorcal's canonical form:
/// the base-frame origin (the sensor) lies on the positive side, i.e. d >= 0.
struct Plane {
  Vec3 n = Vec3::UnitX();
  double d = 0.0;

  double SignedDistance(const Vec3& p) const { return n.dot(p) + d; }
  /// Orthogonal projection of p onto the plane.
  Vec3 Project(const Vec3& p) const { return p - SignedDistance(p) * n; }
  /// Returns the same plane with (n, d) flipped if needed so that d >= 0.
  Plane Canonical() const;
};

/// Plane from a (not necessarily unit) normal and an offset; normalises both. Throws
/// LogicError when |normal| is not finite or below 1e-12.
Plane MakePlane(const Vec3& normal, double d);

/// Plane through three points. Returns std::nullopt when the points are (numerically)
/// collinear: |(p1-p0) x (p2-p0)| <= 1e-12 * |p1-p0| * |p2-p0|.
std::optional<Plane> PlaneThroughPoints(const Vec3& p0, const Vec3& p1, const Vec3& p2);

/// The Householder reflection H_m of a plane (see the file comment). It is H_real_virtual and,
/// being an involution, also H_virtual_real.
Mat4 ReflectionMatrix(const Plane& plane);

/// Mirror image of a point.
Vec3 Reflect(const Plane& plane, const Vec3& p);

/// The mirror that maps v onto p: the perpendicular bisector plane of the segment, with
/// n = (v - p) / |v - p| and d = -n.(v + p) / 2, in canonical form. A single correspondence fixes
/// a pure reflection, which is what makes 1-point RANSAC hypotheses possible. std::nullopt when
/// |v - p| < 1e-12.
std::optional<Plane> PlaneFromCorrespondence(const Vec3& v, const Vec3& p);

/// Result of projecting an improper isometry onto the set of pure reflections.
struct ReflectionProjection {
  Plane plane;
  /// Frobenius norm |R - (I - 2 n n^T)|, 0 for a pure reflection.
  double rotation_residual = 0.0;
  /// |t - (-2 d n)|: the part of the translation a pure reflection cannot explain (metres).
  double translation_residual = 0.0;
  /// Geodesic angle (rad) between R and the projected reflection's linear part.
  double rotation_residual_rad = 0.0;
};

/// Nearest pure reflection to T = [R | t] with det R = -1 (a rigid correction composed with a
/// reflection, as produced when a rigid registration corrects a pre-reflected cloud).
/// n is the eigenvector of the eigenvalue closest to -1 of the symmetric part (R + R^T)/2, and
/// d = -n.t / 2 (from t = -2 d n). Returns std::nullopt when det R > 0 (a proper motion is not
/// a reflection) or R is not finite.
std::optional<ReflectionProjection> NearestReflection(const Mat4& T);

/// A rectangular mirror in the base frame: centre, unit normal (facing the cell), and the
/// in-plane axes `u` (width direction) and `v = n x u` (height direction), with half sizes.
struct MirrorRectangle {
  Vec3 center = Vec3::Zero();
  Vec3 normal = Vec3::UnitX();
  Vec3 u = Vec3::UnitY();
  double half_width = 0.45;   ///< metres, along u
  double half_height = 0.6;   ///< metres, along v

  Vec3 v() const { return normal.cross(u); }
  Plane plane() const;
  /// True when p, projected to the plane, lies within the rectangle grown by `margin` (metres).
  bool ContainsProjection(const Vec3& p, double margin = 0.0) const;
  /// Intersection of the ray origin + s * dir (s > 0) with the rectangle (grown by margin);
  /// returns the ray parameter s, or std::nullopt if it misses.
  std::optional<double> IntersectRay(const Vec3& origin, const Vec3& dir,
                                     double margin = 0.0) const;
};

/// How the ray from a sensor's optical centre reached a sensed point.
enum class RayPath : std::uint8_t {
  kDirect,     ///< misses the rectangle grown by the margin (or meets it beyond the point)
  kViaMirror,  ///< crosses the rectangle shrunk by the margin before the point: a virtual point
  kAmbiguous,  ///< crosses the band of half-width `margin` around the rectangle's edges
};

/// The one "is this ray seen through the mirror rectangle" test of mirrorcal (reflection-scan
/// split, pose-search point counts, fusion). A depth sensor returns the range along the ray it
/// sent; when that ray met the mirror first, the returned point lies behind the mirror (virtual).
/// So the point went via the mirror when the segment origin -> point crosses the rectangle
/// before its end. With a mirror known only nominally, rays within `margin` (metres, >= 0) of
/// its edges cannot be told apart and are kAmbiguous (never with margin 0). Both points in the
/// same frame as the rectangle; a point at the origin is kDirect.
///
/// The rectangle's terms are computed once per (mirror, origin, margin), for the many rays of a
/// scan; the grown and the shrunk rectangle share the ray's plane crossing. The arithmetic is
/// that of MirrorRectangle::IntersectRay and ContainsProjection, in the same order.
class RayClassifier {
 public:
  RayClassifier(const MirrorRectangle& mirror, const Vec3& origin, double margin = 0.0);
  RayPath operator()(const Vec3& point) const;

 private:
  Vec3 origin_, center_, normal_, u_, v_;
  double n_dot_center_ = 0.0;       // n.(c - origin): the crossing is at s = this / n.dir
  double outer_w_ = 0.0, outer_h_ = 0.0, inner_w_ = 0.0, inner_h_ = 0.0;  // half sizes +- margin
};

/// One ray: RayClassifier(mirror, origin, margin)(point).
RayPath ClassifyRay(const MirrorRectangle& mirror, const Vec3& origin, const Vec3& point,
                    double margin = 0.0);

}  // namespace mirrorcal::geometry
