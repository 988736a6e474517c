// Stage 5-6: joint nonlinear least squares over the mirror plane and the tilt radius, and the
// covariance of the estimate. Ceres stays in this file.
#include <ceres/ceres.h>

#include <cmath>

#include "internal.hpp"
#include "mirrorcal/calib/cost.hpp"

namespace mirrorcal::calib::internal {
namespace {

struct Blocks {
  double n[3];
  double d[1];
  double r[1];
};

void BuildProblem(const Prepared& prep, const std::vector<Pair>& pairs, Blocks* b,
                  bool estimate_radius, const CalibrationOptions& o, ceres::Problem* problem) {
  ceres::LossFunction* loss = new ceres::HuberLoss(o.huber_m);  // shared, owned by problem
  for (const Pair& pr : pairs) {
    const Source& s = prep.sources[pr.source];
    if (s.via_mirror) {
      problem->AddResidualBlock(
          VirtualPointCost::Create(pr.p, s.tilt_rad, prep.surfaces[pr.target]), loss, b->n, b->d,
          b->r);
    } else {
      problem->AddResidualBlock(
          TiltedDirectPointCost::Create(pr.p, s.tilt_rad, prep.surfaces[pr.target]), loss, b->r);
    }
  }
  if (problem->HasParameterBlock(b->n)) {
    problem->SetManifold(b->n, new ceres::SphereManifold<3>());
  }
  if (problem->HasParameterBlock(b->r) && !estimate_radius) problem->SetParameterBlockConstant(b->r);
}

}  // namespace

NlsResult SolveJoint(const Prepared& prep, const std::vector<Pair>& pairs, const State& init,
                     bool estimate_radius, const CalibrationOptions& o) {
  NlsResult out;
  out.state = init;
  Blocks b{{init.plane.n.x(), init.plane.n.y(), init.plane.n.z()}, {init.plane.d}, {init.r}};
  ceres::Problem::Options popt;
  popt.loss_function_ownership = ceres::TAKE_OWNERSHIP;
  ceres::Problem problem(popt);
  BuildProblem(prep, pairs, &b, estimate_radius, o, &problem);
  if (!problem.HasParameterBlock(b.n)) {
    out.message = "no virtual point pairs: the mirror is unconstrained";
    return out;
  }
  ceres::Solver::Options so;
  so.linear_solver_type = ceres::DENSE_QR;
  so.max_num_iterations = o.ceres_max_iterations;
  so.num_threads = o.threads;
  so.logging_type = ceres::SILENT;
  so.minimizer_progress_to_stdout = false;
  so.function_tolerance = 1e-10;
  so.parameter_tolerance = 1e-10;
  ceres::Solver::Summary summary;
  ceres::Solve(so, &problem, &summary);
  out.iterations = static_cast<int>(summary.iterations.size());
  out.initial_cost = summary.initial_cost;
  out.final_cost = summary.final_cost;
  out.usable = summary.IsSolutionUsable();
  out.message = summary.message;
  if (!out.usable) return out;
  out.state.plane = geometry::Plane{Vec3(b.n[0], b.n[1], b.n[2]).normalized(), b.d[0]};
  const double norm = Vec3(b.n[0], b.n[1], b.n[2]).norm();
  out.state.plane.d = b.d[0] / norm;
  out.state.r = b.r[0];
  return out;
}

Covariance ComputeCovariance(const Prepared& prep, const std::vector<Pair>& pairs,
                             const State& state, bool estimate_radius, double sigma2,
                             const CalibrationOptions& o) {
  Covariance out;
  Blocks b{{state.plane.n.x(), state.plane.n.y(), state.plane.n.z()}, {state.plane.d}, {state.r}};
  ceres::Problem::Options popt;
  popt.loss_function_ownership = ceres::TAKE_OWNERSHIP;
  ceres::Problem problem(popt);
  BuildProblem(prep, pairs, &b, estimate_radius, o, &problem);
  if (!problem.HasParameterBlock(b.n)) return out;
  ceres::Covariance::Options copt;
  copt.algorithm_type = ceres::DENSE_SVD;
  copt.null_space_rank = -1;  // pseudo-inverse: a degenerate direction shows as huge variance
  copt.num_threads = 1;
  ceres::Covariance cov(copt);
  std::vector<const double*> blocks = {b.n, b.d};
  if (estimate_radius) blocks.push_back(b.r);
  if (!cov.Compute(blocks, &problem)) return out;
  // Ceres returns (J^T J)^-1 for unit-variance residuals; scale by the residual variance.
  if (estimate_radius) {
    Eigen::Matrix4d t;
    Eigen::Matrix<double, 5, 5, Eigen::RowMajor> a;
    Eigen::Matrix4d t_row;
    Eigen::Matrix<double, 4, 4, Eigen::RowMajor> tr;
    cov.GetCovarianceMatrixInTangentSpace(blocks, tr.data());
    cov.GetCovarianceMatrix(blocks, a.data());
    out.tangent = sigma2 * Eigen::Matrix4d(tr);
    out.ambient = sigma2 * Eigen::Matrix<double, 5, 5>(a);
  } else {
    Eigen::Matrix<double, 3, 3, Eigen::RowMajor> tr;
    Eigen::Matrix<double, 4, 4, Eigen::RowMajor> a;
    cov.GetCovarianceMatrixInTangentSpace(blocks, tr.data());
    cov.GetCovarianceMatrix(blocks, a.data());
    out.tangent.topLeftCorner<3, 3>() = sigma2 * Eigen::Matrix3d(tr);
    out.ambient.topLeftCorner<4, 4>() = sigma2 * Eigen::Matrix4d(a);
  }
  out.ok = out.tangent.allFinite() && out.ambient.allFinite();
  return out;
}

}  // namespace mirrorcal::calib::internal
