#pragma once
/// @file manifold.hpp
/// Local parameterisations used by the optimisers, in plain Eigen (for RANSAC/ICP steps and for
/// tests; the joint solve uses Ceres' SphereManifold<3> directly). Ceres' class uses the same
/// Householder construction but moves x by HALF the tangent step's norm (its Plus is
/// H [sin(|delta|/2) delta / |delta| ; cos(|delta|/2)], quaternion-style), so its tangent
/// coordinates are twice the rotation angle of SpherePlus below: calib/src/nls.cpp halves them
/// for the covariance it reports.
///
/// Unit sphere S^2 with a 2-D tangent update. Let s = sign(x_z) (+1 at 0) and
/// H = I - 2 w w^T / w^T w with w = x + s e_z, so H x = -s e_z and H is an involution.
/// Plus(x, delta) = H [sin|delta| / |delta| * delta ; -s cos|delta|] moves x along the great
/// circle by the angle |delta| (Hertzberg et al. 2013, "Integrating generic sensor fusion
/// algorithms with sound state representations through encapsulation of manifolds", sec. 3.6).

#include "mirrorcal/geometry/mirror.hpp"
#include "mirrorcal/geometry/types.hpp"

namespace mirrorcal::geometry {

/// x [+] delta on S^2. x must be unit; delta in radians (tangent coordinates).
Vec3 SpherePlus(const Vec3& x, const Vec2& delta);
/// y [-] x on S^2: the tangent vector at x that Plus maps to y. Inverse of SpherePlus for
/// |delta| < pi.
Vec2 SphereMinus(const Vec3& y, const Vec3& x);
/// The 3x2 Jacobian of SpherePlus with respect to delta at delta = 0 (a tangent basis).
Eigen::Matrix<double, 3, 2> SpherePlusJacobian(const Vec3& x);

/// Plane (n, d) on S^2 x R with the 3-vector update (delta_n (2, rad), delta_d (m)).
Plane PlanePlus(const Plane& plane, const Vec3& delta);
/// Inverse of PlanePlus: PlanePlus(x, PlaneMinus(y, x)) = y (for y.n not antipodal to x.n).
Vec3 PlaneMinus(const Plane& y, const Plane& x);

}  // namespace mirrorcal::geometry
