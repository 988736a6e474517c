#pragma once
/// @file cost.hpp
/// Ceres cost functors of the joint calibration, public so that tests can check their
/// automatic Jacobians against numeric ones. Including this header pulls in Ceres.
///
/// Virtual point v seen at tilt theta, matched to the direct-scan point q with normal n_q:
///   e = n_q . (H_m(n, d) H_S(theta, r) v - q),
/// with H_S v = (c v_x - s v_z - r s,  v_y,  s v_x + c v_z - r (1 - c))  (paper's H_S), and
/// H_m x = x - 2 (n.x + d) n (Householder reflection; n on SphereManifold<3>).
/// A point p seen directly at tilt theta: e = n_q . (H_S(theta, r) p - q); it constrains r
/// without the mirror.
///
/// Both are point-to-plane residuals against the direct surface's tangent plane at q
/// (LocalSurface). Curved links bias such residuals by ~s^2 / (2 R) for a sampling step s and a
/// radius R; the calibration keeps s small on the structure (it is not subsampled) instead of
/// fitting quadrics, which on noisy data added more noise than they removed bias.

#include <ceres/autodiff_cost_function.h>

#include <cmath>

#include "mirrorcal/geometry/types.hpp"

namespace mirrorcal::calib {

/// The direct-scan surface at one target point (frame B): the point and its unit normal.
struct LocalSurface {
  Vec3 q = Vec3::Zero();
  Vec3 n = Vec3::UnitZ();

  /// Signed distance of x from the tangent plane (any scalar type, for automatic derivatives).
  template <typename T>
  T Residual(const T x[3]) const {
    return n.x() * (x[0] - q.x()) + n.y() * (x[1] - q.y()) + n.z() * (x[2] - q.z());
  }
};

namespace cost_internal {
template <typename T>
void TiltApply(double c, double s, const T& r, const Vec3& v, T out[3]) {
  out[0] = T(c * v.x() - s * v.z()) - r * s;
  out[1] = T(v.y());
  out[2] = T(s * v.x() + c * v.z()) - r * (1.0 - c);
}
}  // namespace cost_internal

struct VirtualPointCost {
  VirtualPointCost(const Vec3& v, double theta, const LocalSurface& target)
      : v_(v), c_(std::cos(theta)), s_(std::sin(theta)), target_(target) {}

  template <typename T>
  bool operator()(const T* n, const T* d, const T* r, T* residual) const {
    T x[3];
    cost_internal::TiltApply(c_, s_, r[0], v_, x);
    const T sd = n[0] * x[0] + n[1] * x[1] + n[2] * x[2] + d[0];
    T real[3];
    for (int k = 0; k < 3; ++k) real[k] = x[k] - 2.0 * sd * n[k];
    residual[0] = target_.Residual(real);
    return true;
  }

  static ceres::CostFunction* Create(const Vec3& v, double theta, const LocalSurface& target) {
    return new ceres::AutoDiffCostFunction<VirtualPointCost, 1, 3, 1, 1>(
        new VirtualPointCost(v, theta, target));
  }

 private:
  Vec3 v_;
  double c_, s_;
  LocalSurface target_;
};

struct TiltedDirectPointCost {
  TiltedDirectPointCost(const Vec3& p, double theta, const LocalSurface& target)
      : p_(p), c_(std::cos(theta)), s_(std::sin(theta)), target_(target) {}

  template <typename T>
  bool operator()(const T* r, T* residual) const {
    T x[3];
    cost_internal::TiltApply(c_, s_, r[0], p_, x);
    residual[0] = target_.Residual(x);
    return true;
  }

  static ceres::CostFunction* Create(const Vec3& p, double theta, const LocalSurface& target) {
    return new ceres::AutoDiffCostFunction<TiltedDirectPointCost, 1, 1>(
        new TiltedDirectPointCost(p, theta, target));
  }

 private:
  Vec3 p_;
  double c_, s_;
  LocalSurface target_;
};

}  // namespace mirrorcal::calib
