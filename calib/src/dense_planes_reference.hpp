#pragma once
// Stage 7's tangent planes (SurfaceFit::kInverseDepth) as separate loops over the windows, the
// way dense_refinement.cpp computed them before its one-pass fit: the step test with the PCA
// sums, the fit over +-normal_half_bins, the Jacobian's over +-jacobian_half_bins. Kept as the
// reference that tests/calib/dense_planes_test.cpp (bit for bit) and bench/bench_dense_planes.cpp
// (the time) compare ComputeTangentPlanes against; not used by the calibration.
#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>

#include "dense_refinement.hpp"

namespace mirrorcal::calib::internal::reference {

struct Plane {
  bool usable = false;
  Eigen::Vector3f normal, jacobian_normal;
  float spacing = 0.0f;
  double offset = 0.0;
};

inline Plane ReferencePlane(const DenseTarget& t, int j, const DenseOptions& o) {
  Plane out;
  const Points3& P = t.index.points();
  const Vec3 q = P.col(j);
  const double range = q.norm();
  const double lo = std::max(0.0, range - o.step_jump_m), hi = range + o.step_jump_m;
  const double lo2 = lo * lo, hi2 = hi * hi;
  const int inner = o.normal_half_bins, outer = std::max(o.step_half_bins, inner);
  bool step = false;
  int count = 0;
  Vec3 sum = Vec3::Zero();
  t.index.ForEachInWindow(j, outer, [&](int k, int da, int db) {
    const Vec3 p = P.col(k);
    const double r2 = p.squaredNorm();
    if (std::abs(da) <= o.step_half_bins && std::abs(db) <= o.step_half_bins &&
        (r2 < lo2 || r2 > hi2))
      step = true;
    if (std::abs(da) <= inner && std::abs(db) <= inner) {
      sum += p - q;
      ++count;
    }
  });
  if (step || count < o.min_normal_points) return out;
  const Vec3 mean = sum / count;
  constexpr double kScale = 1e3;
  const Vec3 d = q / range;
  const Vec3 t1 = d.unitOrthogonal(), t2 = d.cross(t1);
  const bool curved = count >= 9;
  const int n_terms = curved ? 6 : 3;
  Eigen::Matrix<double, 6, 6> A = Eigen::Matrix<double, 6, 6>::Zero();
  Eigen::Matrix<double, 6, 1> rhs = Eigen::Matrix<double, 6, 1>::Zero();
  t.index.ForEachInWindow(j, inner, [&](int k, int, int) {
    const Vec3 p = P.col(k);
    const double z = p.dot(d);
    if (!(z > 0.0)) return;
    const double a = kScale * p.dot(t1) / z, b = kScale * p.dot(t2) / z;
    Eigen::Matrix<double, 6, 1> row;
    row << 1.0, a, b, a * a, a * b, b * b;
    A.noalias() += row * row.transpose();
    rhs.noalias() += row / z;
  });
  const Eigen::LDLT<Eigen::MatrixXd> ldlt(A.topLeftCorner(n_terms, n_terms));
  const Eigen::VectorXd c = ldlt.solve(rhs.head(n_terms));
  const Vec3 w = c(0) * d + kScale * (c(1) * t1 + c(2) * t2);
  if (ldlt.info() != Eigen::Success || !ldlt.isPositive() || !c.allFinite() ||
      !(c(0) > 0.0) || !(w.norm() > 0.0))
    return out;
  const Vec3 n = -w.normalized();
  out.normal = n.cast<float>();
  out.jacobian_normal = JacobianNormal(t, j, o, n).cast<float>();
  out.spacing = static_cast<float>(t.index.Spacing(j));
  out.offset = n.dot(q);
  if (o.anchor == SurfaceAnchor::kMean) out.offset = n.dot(q + mean);
  else if (o.anchor == SurfaceAnchor::kQuadric && curved) out.offset = -1.0 / w.norm();
  out.usable = true;
  return out;
}

}  // namespace mirrorcal::calib::internal::reference
