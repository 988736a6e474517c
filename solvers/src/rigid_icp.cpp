#include "mirrorcal/solvers/rigid_icp.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>

#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/solvers/kdtree.hpp"

namespace mirrorcal::solvers {

std::string RigidIcpOptions::Validate() const {
  if (max_iterations < 1) return "max_iterations: must be >= 1";
  if (!(std::isfinite(max_correspondence_distance_m) && max_correspondence_distance_m > 0.0))
    return "max_correspondence_distance_m: must be finite and > 0 (metres)";
  if (!(gate_shrink_factor > 0.0 && gate_shrink_factor <= 1.0))
    return "gate_shrink_factor: must be in (0, 1]";
  if (!(std::isfinite(min_correspondence_distance_m) && min_correspondence_distance_m > 0.0))
    return "min_correspondence_distance_m: must be finite and > 0 (metres)";
  if (!(std::isfinite(kernel_scale_m) && kernel_scale_m > 0.0))
    return "kernel_scale_m: must be finite and > 0 (metres)";
  if (!(rotation_tolerance_rad >= 0.0)) return "rotation_tolerance_rad: must be >= 0 (radians)";
  if (!(translation_tolerance_m >= 0.0)) return "translation_tolerance_m: must be >= 0 (metres)";
  if (min_correspondences < 6) return "min_correspondences: must be >= 6";
  if (!(degeneracy_ratio >= 0.0 && degeneracy_ratio < 1.0))
    return "degeneracy_ratio: must be in [0, 1)";
  return "";
}

namespace {

using Mat6 = Eigen::Matrix<double, 6, 6>;
using Vec6 = Eigen::Matrix<double, 6, 1>;

double KernelWeight(RobustKernel kernel, double r, double k) {
  const double a = std::abs(r);
  switch (kernel) {
    case RobustKernel::kNone: return 1.0;
    case RobustKernel::kHuber: return a <= k ? 1.0 : k / a;
    case RobustKernel::kTukey: {
      if (a >= k) return 0.0;
      const double u = 1.0 - (r / k) * (r / k);
      return u * u;
    }
  }
  return 1.0;
}

struct Linearisation {
  Mat6 H = Mat6::Zero();
  Vec6 b = Vec6::Zero();
  double sum_r2 = 0.0;
  int count = 0;
};

// Point-to-plane normal equations at T, over pairs within `gate`. Summed in source order, so the
// result is deterministic.
Linearisation Linearise(const Points3& src, const Points3& normals, const KdTree& tree,
                        const Mat4& T, double gate, const RigidIcpOptions& o) {
  Linearisation L;
  const Mat3 R = T.topLeftCorner<3, 3>();
  const Vec3 t = T.topRightCorner<3, 1>();
  for (Eigen::Index i = 0; i < src.cols(); ++i) {
    if (!src.col(i).allFinite()) continue;
    const Vec3 p = R * src.col(i) + t;
    const int j = tree.NearestWithin(p, gate, nullptr);
    if (j < 0) continue;
    const Vec3 n = normals.col(j);
    const double r = n.dot(p - tree.points().col(j));
    Vec6 J;
    J.head<3>() = p.cross(n);
    J.tail<3>() = n;
    const double w = KernelWeight(o.kernel, r, o.kernel_scale_m);
    L.H.noalias() += w * J * J.transpose();
    L.b.noalias() += w * r * J;
    L.sum_r2 += r * r;
    ++L.count;
  }
  return L;
}

}  // namespace

RigidIcpResult RigidIcp(const Points3& source_points, const Points3& target_points,
                        const Points3& target_normals, const Mat4& T_target_source_init,
                        const RigidIcpOptions& options) {
  ThrowIfInvalid(options.Validate());
  RigidIcpResult result;
  result.T_target_source = T_target_source_init;
  if (target_points.cols() != target_normals.cols())
    throw InputError("<input>", "target_normals", "must have one column per target point");
  if (!T_target_source_init.allFinite()) {
    result.message = "initial transform is not finite";
    return result;
  }
  // Only targets with a usable normal take part.
  Points3 tgt(3, target_points.cols());
  Points3 nrm(3, target_points.cols());
  Eigen::Index m = 0;
  for (Eigen::Index j = 0; j < target_points.cols(); ++j) {
    if (!target_points.col(j).allFinite() || !target_normals.col(j).allFinite()) continue;
    const double len = target_normals.col(j).norm();
    if (!(len > 1e-12)) continue;
    tgt.col(m) = target_points.col(j);
    nrm.col(m) = target_normals.col(j) / len;
    ++m;
  }
  tgt.conservativeResize(3, m);
  nrm.conservativeResize(3, m);
  if (m == 0 || source_points.cols() == 0) {
    result.message = m == 0 ? "no finite target point with a finite normal"
                            : "empty source cloud";
    return result;
  }
  const KdTree tree(tgt);

  Mat4 T = T_target_source_init;
  double gate = options.max_correspondence_distance_m;
  result.termination = geometry::Termination::kMaxIterations;
  result.message = "reached max_iterations";
  bool finished = false;
  for (int it = 0; it < options.max_iterations && !finished; ++it) {
    const Linearisation L = Linearise(source_points, nrm, tree, T, gate, options);
    if (it == 0 && L.count > 0) result.initial_rms_m = std::sqrt(L.sum_r2 / L.count);
    if (L.count < options.min_correspondences) {
      result.termination = geometry::Termination::kTooFewCorrespondences;
      result.message = "only " + std::to_string(L.count) + " correspondences within " +
                       std::to_string(gate) + " m";
      break;
    }
    Eigen::SelfAdjointEigenSolver<Mat6> eig(L.H, Eigen::EigenvaluesOnly);
    const double lmax = eig.eigenvalues()(5);
    if (!(lmax > 0.0) || eig.eigenvalues()(0) < options.degeneracy_ratio * lmax) {
      result.termination = geometry::Termination::kDegenerateGeometry;
      result.message = "normal matrix is rank deficient (e.g. a single plane)";
      break;
    }
    const Vec6 delta = -L.H.ldlt().solve(L.b);
    if (!delta.allFinite()) {
      result.termination = geometry::Termination::kDegenerateGeometry;
      result.message = "non-finite update";
      break;
    }
    ++result.iterations;
    const Vec3 omega = delta.head<3>();
    const double angle = omega.norm();
    const Mat3 dR = angle > 0.0 ? Eigen::AngleAxisd(angle, omega / angle).toRotationMatrix()
                                : Mat3::Identity();
    T = MakeTransform(dR, delta.tail<3>()) * T;
    if (angle <= options.rotation_tolerance_rad &&
        delta.tail<3>().norm() <= options.translation_tolerance_m) {
      result.termination = geometry::Termination::kConverged;
      result.message = "update below tolerances";
      finished = true;
    }
    gate = std::max(options.min_correspondence_distance_m, gate * options.gate_shrink_factor);
  }
  // Re-orthonormalise the accumulated rotation (products of many exact rotations drift by
  // rounding only, but callers compose this with reflections).
  const Eigen::JacobiSVD<Mat3> svd(T.topLeftCorner<3, 3>(), Eigen::ComputeFullU | Eigen::ComputeFullV);
  T.topLeftCorner<3, 3>() = svd.matrixU() * svd.matrixV().transpose();

  const bool ok = result.termination == geometry::Termination::kConverged ||
                  result.termination == geometry::Termination::kMaxIterations;
  result.converged = result.termination == geometry::Termination::kConverged;
  if (ok) {
    result.T_target_source = T;
    const Linearisation L = Linearise(source_points, nrm, tree, T, gate, options);
    result.inlier_count = L.count;
    result.final_rms_m = L.count > 0 ? std::sqrt(L.sum_r2 / L.count) : 0.0;
    result.information = L.H;
  }
  return result;
}

}  // namespace mirrorcal::solvers
