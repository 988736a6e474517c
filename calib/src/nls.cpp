// Stage 5-6: joint nonlinear least squares over the mirror plane and the tilt radius, and the
// covariance of the estimate. Ceres stays in this file.
#include <ceres/ceres.h>

#include <cmath>
#include <memory>

#include "internal.hpp"
#include "cost.hpp"

namespace mirrorcal::calib::internal {
namespace {

struct Blocks {
  double n[3];
  double d[1];
  double r[1];
};

// The cost functions are owned by `costs` rather than by the problem: with TAKE_OWNERSHIP
// Ceres counts each one in a std::map (one node per residual, allocated on insert and walked
// on destruction), a fifth of the rounds' problem build and tear-down. The problem is built
// here and nowhere else, so Ceres' per-block safety checks are off too; neither changes a
// residual, a Jacobian or their order.
void BuildProblem(const Prepared& prep, const std::vector<Pair>& pairs, Blocks* b,
                  bool estimate_radius, const NlsOptions& o, ceres::Problem* problem,
                  std::vector<std::unique_ptr<ceres::CostFunction>>* costs,
                  std::vector<ceres::ResidualBlockId>* ids = nullptr) {
  if (ids) ids->reserve(pairs.size());
  costs->reserve(costs->size() + pairs.size());
  ceres::LossFunction* loss = new ceres::HuberLoss(o.huber_m);  // shared, owned by problem
  for (const Pair& pr : pairs) {
    const Source& s = prep.sources[pr.source];
    costs->emplace_back(
        s.via_mirror ? VirtualPointCost::Create(pr.p, s.tilt_rad, prep.surface(pr.target))
                     : TiltedDirectPointCost::Create(pr.p, s.tilt_rad, prep.surface(pr.target)));
    const ceres::ResidualBlockId id =
        s.via_mirror ? problem->AddResidualBlock(costs->back().get(), loss, b->n, b->d, b->r)
                     : problem->AddResidualBlock(costs->back().get(), loss, b->r);
    if (ids) ids->push_back(id);
  }
  if (problem->HasParameterBlock(b->n)) {
    problem->SetManifold(b->n, new ceres::SphereManifold<3>());
  }
  if (problem->HasParameterBlock(b->r) && !estimate_radius) problem->SetParameterBlockConstant(b->r);
}

// Problem options of both solves: see BuildProblem.
ceres::Problem::Options ProblemOptions() {
  ceres::Problem::Options popt;
  popt.loss_function_ownership = ceres::TAKE_OWNERSHIP;
  popt.cost_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  popt.disable_all_safety_checks = true;
  return popt;
}

}  // namespace

NlsResult SolveJoint(const Prepared& prep, const std::vector<Pair>& pairs, const State& init,
                     bool estimate_radius, const NlsOptions& o, int threads) {
  NlsResult out;
  out.state = init;
  Blocks b{{init.plane.n.x(), init.plane.n.y(), init.plane.n.z()}, {init.plane.d}, {init.r}};
  std::vector<std::unique_ptr<ceres::CostFunction>> costs;  // outlives the problem
  ceres::Problem problem(ProblemOptions());
  BuildProblem(prep, pairs, &b, estimate_radius, o, &problem, &costs);
  if (!problem.HasParameterBlock(b.n)) {
    out.message = "no virtual point pairs: the mirror is unconstrained";
    return out;
  }
  ceres::Solver::Options so;
  so.linear_solver_type = ceres::DENSE_QR;
  so.max_num_iterations = o.ceres_max_iterations;
  so.num_threads = threads;
  so.logging_type = ceres::SILENT;
  so.minimizer_progress_to_stdout = false;
  so.function_tolerance = o.ceres_function_tolerance;
  so.parameter_tolerance = o.ceres_parameter_tolerance;
  ceres::Solver::Summary summary;
  ceres::Solve(so, &problem, &summary);
  out.iterations = static_cast<int>(summary.iterations.size());
  out.initial_cost = summary.initial_cost;
  out.final_cost = summary.final_cost;
  out.usable = summary.IsSolutionUsable();
  // NO_CONVERGENCE is usable too: Ceres stopped at max_num_iterations (or its time limit).
  out.converged = summary.termination_type == ceres::CONVERGENCE;
  out.message = summary.message;
  if (!out.usable) return out;
  out.state.plane = geometry::Plane{Vec3(b.n[0], b.n[1], b.n[2]).normalized(), b.d[0]};
  const double norm = Vec3(b.n[0], b.n[1], b.n[2]).norm();
  out.state.plane.d = b.d[0] / norm;
  out.state.r = b.r[0];
  return out;
}

Covariance ComputeCovariance(const Prepared& prep, const std::vector<Pair>& pairs,
                             const State& state, bool estimate_radius, const NlsOptions& o,
                             int threads) {
  Covariance out;
  Blocks b{{state.plane.n.x(), state.plane.n.y(), state.plane.n.z()}, {state.plane.d}, {state.r}};
  std::vector<std::unique_ptr<ceres::CostFunction>> costs;  // outlives the problem
  ceres::Problem problem(ProblemOptions());
  std::vector<ceres::ResidualBlockId> ids;
  BuildProblem(prep, pairs, &b, estimate_radius, o, &problem, &costs, &ids);
  if (!problem.HasParameterBlock(b.n)) return out;
  std::vector<double*> blocks = {b.n, b.d};
  if (estimate_radius) blocks.push_back(b.r);
  const int k = estimate_radius ? 4 : 3;  // tangent dimension: 2 (n) + 1 (d) [+ 1 (r)]

  // Bread: (J^T J)^-1 in the tangent space, from Ceres (pseudo-inverse, so that a degenerate
  // direction shows as a huge variance instead of failing).
  ceres::Covariance::Options copt;
  copt.algorithm_type = ceres::DENSE_SVD;
  copt.null_space_rank = -1;
  copt.num_threads = threads;  // the Jacobian's rows; the SVD is serial
  ceres::Covariance cov(copt);
  std::vector<const double*> cblocks(blocks.begin(), blocks.end());
  if (!cov.Compute(cblocks, &problem)) return out;
  Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> tmp(k, k);
  cov.GetCovarianceMatrixInTangentSpace(cblocks, tmp.data());
  const Eigen::MatrixXd bread = tmp;

  // Meat: the residuals are not independent. Virtual points of the two tilts, and tilted-direct
  // points, often pair with the same direct-scan sample and share its noise, so the classical
  // sigma^2 (J^T J)^-1 understates the spread of d and r (by ~2x on the default cell, measured
  // against the spread over noise seeds). A cluster-robust (sandwich) estimate with one cluster
  // per target sample, sum_c g_c g_c^T with g_c = sum_{i in c} J_i^T e_i, covers both that and
  // range-dependent noise. Jacobians and residuals are the robustified ones, like the bread's.
  ceres::Problem::EvaluateOptions eo;
  eo.parameter_blocks = blocks;
  eo.residual_blocks = ids;
  eo.apply_loss_function = true;
  eo.num_threads = threads;  // per-row residuals and Jacobians: the same for any count
  std::vector<double> e;
  ceres::CRSMatrix J;
  if (!problem.Evaluate(eo, nullptr, &e, nullptr, &J) || J.num_cols != k) return out;
  std::vector<Eigen::Vector4d> g(prep.target().cols(), Eigen::Vector4d::Zero());
  for (int row = 0; row < J.num_rows; ++row)
    for (int q = J.rows[row]; q < J.rows[row + 1]; ++q)
      g[pairs[row].target](J.cols[q]) += J.values[q] * e[row];
  Eigen::Matrix4d meat = Eigen::Matrix4d::Zero();
  for (const Eigen::Vector4d& gc : g) meat.noalias() += gc * gc.transpose();
  const Eigen::MatrixXd sandwich = bread * meat.topLeftCorner(k, k) * bread;

  // Ceres' SphereManifold moves the point by half the tangent step's norm (its Plus is the
  // quaternion-style exponential), so its tangent coordinates are twice the normal's rotation
  // angle: halve them, so that the reported tangent covariance is in radians of the normal.
  Eigen::VectorXd scale = Eigen::VectorXd::Ones(k);
  scale.head<2>().setConstant(0.5);
  out.tangent.topLeftCorner(k, k) = scale.asDiagonal() * sandwich * scale.asDiagonal();
  // Ambient form: n = Plus(n0, delta) to first order, J_plus (3x2) from the same manifold.
  Eigen::Matrix<double, 3, 2, Eigen::RowMajor> Jp;
  ceres::SphereManifold<3>().PlusJacobian(b.n, Jp.data());
  Eigen::MatrixXd P = Eigen::MatrixXd::Zero(k + 1, k);
  P.topLeftCorner<3, 2>() = Jp;
  P.bottomRightCorner(k - 2, k - 2).setIdentity();
  out.ambient.topLeftCorner(k + 1, k + 1) = P * sandwich * P.transpose();
  out.ok = out.tangent.allFinite() && out.ambient.allFinite();
  return out;
}

Eigen::Matrix<double, 3, 2> NormalTangentBasis(const Vec3& n) {
  // PlusJacobian is half an orthonormal basis (Plus moves by half the tangent step's norm; the
  // covariance halves the tangent coordinates for the same reason, ComputeCovariance).
  const double x[3] = {n.x(), n.y(), n.z()};
  Eigen::Matrix<double, 3, 2, Eigen::RowMajor> Jp;
  ceres::SphereManifold<3>().PlusJacobian(x, Jp.data());
  return 2.0 * Jp;
}

}  // namespace mirrorcal::calib::internal
