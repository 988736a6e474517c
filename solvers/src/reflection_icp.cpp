#include "mirrorcal/solvers/reflection_icp.hpp"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <sstream>

#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/manifold.hpp"
#include "mirrorcal/solvers/cloud.hpp"
#include "mirrorcal/geometry/parallel.hpp"
#include "mirrorcal/geometry/limits.hpp"

namespace mirrorcal::solvers {

std::string ReflectionIcpOptions::Validate() const {
  std::ostringstream os;
  if (max_iterations < 1) os << "max_iterations: must be >= 1";
  else if (!(initial_gate_m > 0.0)) os << "initial_gate_m: must be > 0";
  else if (!(min_gate_m > 0.0) || min_gate_m > initial_gate_m)
    os << "min_gate_m: must be in (0, initial_gate_m]";
  else if (!(gate_residual_factor > 0.0)) os << "gate_residual_factor: must be > 0";
  else if (!(huber_m > 0.0)) os << "huber_m: must be > 0";
  else if (!(max_normal_angle_rad > 0.0) || max_normal_angle_rad > M_PI)
    os << "max_normal_angle_rad: must be in (0, pi]";
  else if (min_correspondences < 3) os << "min_correspondences: must be >= 3";
  else if (threads < 1 || threads > kMaxThreads) os << "threads: must be in [1, " << kMaxThreads << "]";
  return os.str();
}

std::vector<int> Associate(const Points3& mapped_source, const Points3& mapped_source_normals,
                           const KdTree& target, const Points3& target_normals, double gate_m,
                           double max_normal_angle_rad, int threads) {
  const double min_cos = std::cos(max_normal_angle_rad);
  const bool check_normals = mapped_source_normals.cols() == mapped_source.cols();
  std::vector<int> match(mapped_source.cols(), -1);
  ParallelFor(mapped_source.cols(), threads, [&](Eigen::Index begin, Eigen::Index end) {
    for (Eigen::Index i = begin; i < end; ++i) {
      const int j = target.NearestWithin(mapped_source.col(i), gate_m, nullptr);
      if (j < 0) continue;
      const Vec3 nt = target_normals.col(j);
      if (!nt.allFinite()) continue;
      if (check_normals) {
        const Vec3 ns = mapped_source_normals.col(i);
        if (ns.allFinite() && ns.dot(nt) < min_cos) continue;
      }
      match[i] = j;
    }
  });
  return match;
}

ReflectionIcpSummary ReflectionIcp(const Points3& source, const Points3& source_normals,
                                   const KdTree& target, const Points3& target_normals,
                                   const geometry::Plane& initial,
                                   const ReflectionIcpOptions& options) {
  ThrowIfInvalid(options.Validate(), "<options>");
  ReflectionIcpSummary out;
  out.plane = initial.Canonical();
  double gate = options.initial_gate_m;
  geometry::Plane plane = out.plane;
  for (int iter = 0; iter < options.max_iterations; ++iter) {
    out.iterations = iter + 1;
    const Mat4 H = geometry::ReflectionMatrix(plane);
    const Points3 mapped = Apply(H, source);
    Points3 mapped_normals;
    if (source_normals.cols() == source.cols())
      mapped_normals = H.topLeftCorner<3, 3>() * source_normals;
    const std::vector<int> match = Associate(mapped, mapped_normals, target, target_normals, gate,
                                             options.max_normal_angle_rad, options.threads);

    // Gauss-Newton on the 3-vector update delta = (dn (2), dd). Reflection of v:
    //   f(n, d) = v - 2 (n.v + d) n,  df/dn = -2 (n v^T + (n.v + d) I),  df/dd = -2 n,
    // and dn/d(delta_n) = SpherePlusJacobian(n) (3x2). Residual e = n_q . (f - q).
    const Eigen::Matrix<double, 3, 2> B = geometry::SpherePlusJacobian(plane.n);
    Eigen::Matrix3d JtWJ = Eigen::Matrix3d::Zero();
    Vec3 JtWe = Vec3::Zero();
    std::vector<double> abs_res;
    abs_res.reserve(source.cols());
    double sq = 0.0;
    for (Eigen::Index i = 0; i < source.cols(); ++i) {
      if (match[i] < 0) continue;
      const Vec3 v = source.col(i);
      const Vec3 q = target.points().col(match[i]);
      const Vec3 nq = target_normals.col(match[i]);
      const double e = nq.dot(mapped.col(i) - q);
      const double s = plane.n.dot(v) + plane.d;
      const Mat3 dfdn = -2.0 * (plane.n * v.transpose() + s * Mat3::Identity());
      Eigen::RowVector3d J;
      J.head<2>() = nq.transpose() * dfdn * B;
      J(2) = -2.0 * nq.dot(plane.n);
      const double w = std::abs(e) <= options.huber_m ? 1.0 : options.huber_m / std::abs(e);
      JtWJ += w * J.transpose() * J;
      JtWe += w * J.transpose() * e;
      abs_res.push_back(std::abs(e));
      sq += e * e;
    }
    out.correspondences = static_cast<int>(abs_res.size());
    if (out.correspondences < options.min_correspondences) {
      out.termination = geometry::Termination::kTooFewCorrespondences;
      std::ostringstream os;
      os << "only " << out.correspondences << " correspondences within " << gate * 1e3
         << " mm at iteration " << iter + 1 << " (need " << options.min_correspondences << ")";
      out.message = os.str();
      out.plane = plane.Canonical();
      return out;
    }
    const double rms = std::sqrt(sq / out.correspondences);
    if (iter == 0) out.initial_rms_m = rms;
    out.final_rms_m = rms;
    out.final_gate_m = gate;
    out.information = JtWJ;
    Eigen::LDLT<Eigen::Matrix3d> ldlt(JtWJ);
    const Vec3 delta = -ldlt.solve(JtWe);
    if (ldlt.info() != Eigen::Success || !delta.allFinite()) {
      out.termination = geometry::Termination::kNumericalFailure;
      out.message = "normal equations are singular: the overlap does not constrain the mirror";
      out.plane = plane.Canonical();
      return out;
    }
    plane = geometry::PlanePlus(plane, delta);
    // Shrink the gate to a multiple of the robust residual scale (1.4826 * MAD ~ sigma).
    // The median of |e| (ComputeStats' median: the element of rank floor(n / 2)), selected in
    // place: abs_res is not used after it, and the copy, RMS and p95 ComputeStats adds are not.
    const auto mid = abs_res.begin() + static_cast<std::ptrdiff_t>(
                                           std::min(abs_res.size() - 1, abs_res.size() / 2));
    std::nth_element(abs_res.begin(), mid, abs_res.end());
    const double scale = 1.4826 * *mid;
    gate = std::clamp(options.gate_residual_factor * scale, options.min_gate_m, gate);
    if (delta.head<2>().norm() < options.convergence_rotation_rad &&
        std::abs(delta.z()) < options.convergence_offset_m) {
      out.converged = true;
      out.termination = geometry::Termination::kConverged;
      break;
    }
  }
  out.plane = plane.Canonical();
  if (!out.converged) out.message = "reached max_iterations before the update became negligible";
  return out;
}

}  // namespace mirrorcal::solvers
