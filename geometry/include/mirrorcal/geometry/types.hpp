#pragma once
/// @file types.hpp
/// Eigen aliases used across mirrorcal. Homogeneous 4x4 matrices are used for transforms that
/// may be improper (mirror reflections, det = -1), which Eigen::Isometry3d cannot represent.
/// Naming: `T_a_b` maps points from frame b into frame a; `H_real_virtual` maps virtual
/// (mirror-image) points to real ones. Units: metres and radians everywhere inside.

#include <cmath>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <vector>

namespace mirrorcal {

/// Unit conversions for the user-facing edge (files, flags, reports): radians per degree and
/// degrees per radian. Multiply by them: `angle_deg * kDegToRad`, `angle_rad * kRadToDeg`.
inline constexpr double kDegToRad = M_PI / 180.0;
inline constexpr double kRadToDeg = 180.0 / M_PI;

using Vec2 = Eigen::Vector2d;
using Vec3 = Eigen::Vector3d;
using Vec4 = Eigen::Vector4d;
using Mat3 = Eigen::Matrix3d;
using Mat4 = Eigen::Matrix4d;
/// A point set as columns (3 x N), the layout every kernel in mirrorcal consumes.
using Points3 = Eigen::Matrix<double, 3, Eigen::Dynamic>;

/// Applies a homogeneous 4x4 transform to a 3D point.
inline Vec3 Apply(const Mat4& T, const Vec3& p) {
  return T.topLeftCorner<3, 3>() * p + T.topRightCorner<3, 1>();
}

/// Applies a homogeneous 4x4 transform to every column of a 3 x N point set.
inline Points3 Apply(const Mat4& T, const Points3& P) {
  return (T.topLeftCorner<3, 3>() * P).colwise() + T.topRightCorner<3, 1>();
}

/// Builds [R t; 0 1].
inline Mat4 MakeTransform(const Mat3& R, const Vec3& t) {
  Mat4 T = Mat4::Identity();
  T.topLeftCorner<3, 3>() = R;
  T.topRightCorner<3, 1>() = t;
  return T;
}

/// Inverse of a transform whose linear part is orthogonal (proper or improper).
inline Mat4 InverseOrthogonal(const Mat4& T) {
  const Mat3 Rt = T.topLeftCorner<3, 3>().transpose();
  return MakeTransform(Rt, -Rt * T.topRightCorner<3, 1>());
}

}  // namespace mirrorcal
