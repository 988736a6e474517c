// Stages 5-6: the joint refinement (joint_refinement.hpp).
#include "joint_refinement.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>

#include "dense_refinement.hpp"
#include "gates.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/manifold.hpp"
#include "mirrorcal/solvers/cloud.hpp"

namespace mirrorcal::calib::internal {
namespace {

using geometry::Termination;

// 1.4826 x median |residual| estimates sigma for Gaussian residuals (the MAD's consistency
// factor).
constexpr double kMadToSigma = 1.4826;

// Residual statistics of the pairs under a state: Residual's values, with each source's
// transform formed once rather than per pair (a sine and a cosine each, on the calling thread).
solvers::RobustStats PairStats(const Prepared& prep, const std::vector<Pair>& pairs,
                               const State& state) {
  std::vector<Mat4> to_real(prep.sources.size());
  for (std::size_t k = 0; k < prep.sources.size(); ++k)
    to_real[k] = SourceToReal(prep.sources[k], state);
  std::vector<double> abs_res;
  abs_res.reserve(pairs.size());
  for (const Pair& p : pairs) {
    const Vec3 x = Apply(to_real[static_cast<std::size_t>(p.source)], p.p);
    abs_res.push_back(std::abs(prep.surface(p.target).Residual(x.data())));
  }
  return solvers::ComputeStats(std::move(abs_res));
}

// The normal's std (rad): sqrt of the trace of the covariance's 2x2 tangent block, the
// definition of CalibrationSummary::normal_std_rad.
double NormalStd(const Covariance& c) { return std::sqrt(c.tangent(0, 0) + c.tangent(1, 1)); }

}  // namespace

void RefineJoint(Scene& scene, const CalibrationProblem& problem, const geometry::Plane& start,
                 const CalibrationOptions& o, CalibrationSummary* out,
                 Vec3* covariance_normal) {
  const NlsOptions& nls_o = o.nls;
  const double r_prior = problem.nominal_tilt.radius();
  State state{start, r_prior};

  Prepared prep;
  {
    StageTimer timer("re-select");
    prep = Prepare(scene, problem, o, &state);
  }
  out->points = prep.counts;

  double gate = nls_o.initial_gate_m;
  std::vector<Pair> pairs;
  bool estimate_r = o.estimate_radius;
  bool rounds_converged = false;
  bool last_solve_converged = false;
  StageTimer nls_timer("joint NLS and covariance");
  for (int outer = 0; outer < nls_o.max_outer_iterations; ++outer) {
    int matched = 0, total = 0;
    pairs = AssociateAll(prep, state, gate, nls_o.max_normal_angle_rad, &matched, &total,
                         nls_o.tangential_gate_factor);
    if (outer == 0) out->overlap = total > 0 ? double(matched) / total : 0.0;
    if (matched < o.gates.min_overlap_points) {
      std::ostringstream os;
      os << "only " << matched << " virtual points overlap the direct view within "
         << gate * 1e3 << " mm (need " << o.gates.min_overlap_points << ")";
      *out = Fail(*out, Termination::kNoOverlap, os.str());
      return;
    }
    const NlsResult nls = SolveJoint(prep, pairs, state, estimate_r, nls_o, o.threads);
    out->outer_iterations = outer + 1;
    out->ceres_iterations += nls.iterations;
    if (outer == 0) out->initial_cost = nls.initial_cost;
    out->final_cost = nls.final_cost;
    if (!nls.usable) {
      *out = Fail(*out, Termination::kNoConvergence, "Ceres: " + nls.message);
      return;
    }
    last_solve_converged = nls.converged;
    const double moved = geometry::PlaneMinus(nls.state.plane, state.plane).norm() +
                         std::abs(nls.state.r - state.r);
    state = nls.state;
    const solvers::RobustStats st = PairStats(prep, pairs, state);
    gate = std::clamp(nls_o.gate_residual_factor * kMadToSigma * st.median, nls_o.min_gate_m,
                      gate);
    if (outer > 0 && (moved < nls_o.convergence_step ||
                      (o.dense.enabled && moved < nls_o.dense_handover_step))) {
      rounds_converged = true;
      break;
    }
  }

  int matched = 0, total = 0;
  pairs = AssociateAll(prep, state, gate, nls_o.max_normal_angle_rad, &matched, &total,
                         nls_o.tangential_gate_factor);
  solvers::RobustStats st = PairStats(prep, pairs, state);
  Covariance cov;
  int inliers = static_cast<int>(pairs.size());
  // The final estimate and its covariance. The covariance is stage 6's, on the rounds' pairs,
  // in both cases. Stage 7 (over every point, when enabled) moves the estimate; its own
  // sandwich, which treats the dense pairs as independent, came out 4-8x smaller than the
  // spread of its estimates over noise seeds on the simulated cell (docs/accuracy.md, "Over
  // varied scenes"), for r too (RMS z 2-2.5 over 30-100 scenes), while stage 6's covers that
  // spread (conservatively for r): an honest figure beats a small one.
  std::unique_ptr<DenseTarget> dense_target;
  auto finish_estimate = [&](bool with_r) {
    cov = ComputeCovariance(prep, pairs, state, with_r, nls_o, o.threads);
    if (!o.dense.enabled) return true;
    StageTimer timer("dense refinement");
    if (!dense_target)
      dense_target = std::make_unique<DenseTarget>(DirectIndex(scene, problem, o.threads));
    const double dense_gate = std::max(
        o.dense.min_gate_m, o.dense.gate_residual_factor * kMadToSigma * st.median);
    const DenseResult dense =
        RefineDense(scene, *dense_target, problem, state, dense_gate, with_r, o);
    if (!dense.ok) {
      *out = Fail(*out, Termination::kNoConvergence, "dense refinement: " + dense.message);
      return false;
    }
    out->points.dense_virtual = dense.virtual_pairs;
    out->points.dense_tilted_direct = dense.tilted_direct_pairs;
    out->dense_iterations += dense.iterations;
    out->misfit = dense.misfit;
    // Stage 7 is meant to use more of the data than the rounds. Where its own (optimistic)
    // figure for the normal is no better than the rounds', it found less to pair: a mirror
    // tipped up sees mostly the sides of the robot and the boxes, which the direct view sees at
    // grazing angles near range steps (+15 deg tip: ~800 dense pairs, its std 0.0094 deg
    // against the rounds' 0.0072, and 2.1-2.5 mm error instead of 1.2-1.8 mm). Then its
    // estimate is not used.
    const double dense_normal_std = NormalStd(dense.covariance);
    const double rounds_normal_std = NormalStd(cov);
    const bool use_dense = dense.covariance.ok && dense_normal_std < rounds_normal_std;
    {
      std::ostringstream os;
      os << "dense refinement: " << dense.virtual_pairs << " virtual + "
         << dense.tilted_direct_pairs << " tilted-direct pairs, its own normal std "
         << dense_normal_std * kRadToDeg << " deg, the rounds' " << rounds_normal_std * kRadToDeg
         << " deg: " << (use_dense ? "using its estimate" : "keeping the rounds' estimate");
      Log(LogLevel::kDebug, os.str());
    }
    if (!use_dense) return true;
    // r's std from stage 7. Stage 6's covariance covers stage 7's error in the normal and the
    // offset (over 30 grid scenes RMS z 0.91 and 1.23, where stage 7's own sandwich gives 1.8
    // and 2.6), but not its r: r is pinned by the points seen directly in the tilted views,
    // which stage 6 subsamples (~5 k) and stage 7 uses every fourth of (~150 k), and stage 6's r
    // std came out ~4x stage 7's and 2.5-3x the observed r error (RMS z 0.32), stage 7's
    // sandwich 1.42 (docs/accuracy.md, "Honest uncertainty"). So r's row and column of stage
    // 6's covariance are scaled to stage 7's r variance: the correlations are kept and the
    // matrix stays positive semi-definite (D C D, D diagonal and positive).
    if (with_r && cov.ok && dense.covariance.ok && cov.tangent(3, 3) > 0.0 &&
        dense.covariance.tangent(3, 3) > 0.0) {
      const double scale = std::sqrt(dense.covariance.tangent(3, 3) / cov.tangent(3, 3));
      cov.tangent.row(3) *= scale;
      cov.tangent.col(3) *= scale;
      cov.ambient.row(4) *= scale;
      cov.ambient.col(4) *= scale;
    }
    state = dense.state;
    st = dense.stats;
    inliers = dense.virtual_pairs + dense.tilted_direct_pairs;
    return true;
  };
  if (!finish_estimate(estimate_r)) return;
  // Observable only when estimated: with r held its covariance row is zero, which says nothing.
  out->radius_observable =
      estimate_r && cov.ok && std::sqrt(cov.tangent(3, 3)) <= nls_o.radius_max_std_m;
  if (estimate_r && !out->radius_observable) {
    std::ostringstream os;
    os << "tilt radius unobservable (std " << (cov.ok ? std::sqrt(cov.tangent(3, 3)) * 1e3 : NAN)
       << " mm > " << nls_o.radius_max_std_m * 1e3 << " mm): holding r at its prior "
       << r_prior * 1e3 << " mm";
    Log(LogLevel::kWarning, os.str());
    estimate_r = false;
    state.r = r_prior;
    const NlsResult nls = SolveJoint(prep, pairs, state, false, nls_o, o.threads);
    out->ceres_iterations += nls.iterations;
    if (!nls.usable) {
      *out = Fail(*out, Termination::kNoConvergence, "Ceres (r held): " + nls.message);
      return;
    }
    last_solve_converged = nls.converged;
    out->final_cost = nls.final_cost;
    state = nls.state;
    pairs = AssociateAll(prep, state, gate, nls_o.max_normal_angle_rad, &matched, &total,
                         nls_o.tangential_gate_factor);
    st = PairStats(prep, pairs, state);
    inliers = static_cast<int>(pairs.size());
    if (!finish_estimate(false)) return;
  }
  out->radius_estimated = estimate_r;
  if (covariance_normal) *covariance_normal = state.plane.n;
  out->plane = state.plane.Canonical();
  out->tilt_radius_m = state.r;
  if (cov.ok) {
    // Canonicalisation may flip (n, d): flip the covariance's n/d rows with them.
    if (state.plane.d < 0.0) {
      Eigen::Matrix<double, 5, 5> F = Eigen::Matrix<double, 5, 5>::Identity();
      F.topLeftCorner<4, 4>() *= -1.0;
      cov.ambient = F * cov.ambient * F;
    }
    out->covariance_tangent = cov.tangent;
    out->covariance = cov.ambient;
    out->normal_std_rad = NormalStd(cov);
    out->offset_std_m = std::sqrt(cov.tangent(2, 2));
    out->radius_std_m = estimate_r ? std::sqrt(cov.tangent(3, 3)) : 0.0;
  }
  const ModelMisfit& misfit = out->misfit;
  if (misfit.flagged) {
    std::ostringstream os;
    os << "model misfit: " << misfit.flagged_term << " at " << std::abs(misfit.flagged_z)
       << " standard deviations (jackknife over " << misfit.groups
       << " tiles), large enough to move the calibration beyond the minimum effect: the data "
          "hold structure the model does not explain, the estimate and its reported standard "
          "deviations do not hold";
    Log(LogLevel::kWarning, os.str());
  }
  out->residual_rms_m = st.rms;
  out->residual_median_m = st.median;
  out->residual_p95_m = st.p95;
  out->inliers = inliers;
  out->inlier_ratio = total > 0 ? double(matched) / total : 0.0;
  out->success = true;
  out->termination = rounds_converged && last_solve_converged ? Termination::kConverged
                                                              : Termination::kMaxIterations;
  if (!cov.ok) {
    *out = Fail(*out, Termination::kDegenerateGeometry,
                "the covariance of (n, d) could not be computed: the overlap does not constrain "
                "the mirror");
  }
}

}  // namespace mirrorcal::calib::internal
