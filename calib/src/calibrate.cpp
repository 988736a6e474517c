#include "mirrorcal/calib/calibrate.hpp"

#include <Eigen/Eigenvalues>
#include <chrono>
#include <cmath>
#include <sstream>

#include "internal.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/manifold.hpp"
#include "mirrorcal/solvers/cloud.hpp"
#include "mirrorcal/geometry/parallel.hpp"
#include "mirrorcal/solvers/reflection_icp.hpp"

namespace mirrorcal::calib {

const char* ToString(Method m) { return m == Method::kRigid ? "rigid" : "constrained"; }
const char* ToString(PointSelection s) {
  return s == PointSelection::kRobotOnly ? "robot-only" : "static-surfaces";
}
Method ParseMethod(const std::string& s, const std::string& field) {
  if (s == "constrained") return Method::kConstrained;
  if (s == "rigid") return Method::kRigid;
  throw InputError("<cli>", field, "unknown method '" + s + "' (expected constrained or rigid)");
}
PointSelection ParseSelection(const std::string& s, const std::string& field) {
  if (s == "static-surfaces" || s == "static") return PointSelection::kStaticSurfaces;
  if (s == "robot-only" || s == "robot") return PointSelection::kRobotOnly;
  throw InputError("<cli>", field,
                   "unknown point selection '" + s + "' (expected static-surfaces or robot-only)");
}

std::string CalibrationOptions::Validate() const {
  std::ostringstream os;
  auto positive = [&os](double v, const char* name) {
    if (!(v > 0.0) && os.tellp() == 0) os << name << ": must be > 0 (got " << v << ")";
  };
  positive(split_margin_m, "split_margin_m");
  positive(robot_height_threshold_m, "robot_height_threshold_m");
  positive(max_range_m, "max_range_m");
  positive(fpfh_voxel_m, "fpfh_voxel_m");
  positive(fpfh_radius_m, "fpfh_radius_m");
  positive(rigid_fpfh_voxel_m, "rigid_fpfh_voxel_m");
  positive(rigid_fpfh_radius_m, "rigid_fpfh_radius_m");
  positive(rigid_icp_initial_gate_m, "rigid_icp_initial_gate_m");
  positive(ransac_inlier_m, "ransac_inlier_m");
  positive(max_displacement_rad, "max_displacement_rad");
  positive(max_shift_m, "max_shift_m");
  positive(icp_initial_gate_m, "icp_initial_gate_m");
  positive(min_gate_m, "min_gate_m");
  positive(huber_m, "huber_m");
  positive(radius_max_std_m, "radius_max_std_m");
  positive(max_residual_rms_m, "max_residual_rms_m");
  if (os.tellp() != 0) return os.str();
  if (!(normal_radius_m > 0.0)) return "normal_radius_m: must be > 0";
  if (!(max_normal_spread_m > 0.0)) return "max_normal_spread_m: must be > 0";
  if (max_target_points < 100) return "max_target_points: must be >= 100";
  if (max_source_points < 100) return "max_source_points: must be >= 100";
  if (max_structure_points < 100) return "max_structure_points: must be >= 100";
  if (coarse_budget_divisor < 1) return "coarse_budget_divisor: must be >= 1";
  if (!(floor_band_m > 0.0)) return "floor_band_m: must be > 0";
  if (normal_neighbours < 3) return "normal_neighbours: must be >= 3";
  if (ransac_iterations < 1) return "ransac_iterations: must be >= 1";
  if (max_outer_iterations < 1) return "max_outer_iterations: must be >= 1";
  if (ceres_max_iterations < 1) return "ceres_max_iterations: must be >= 1";
  if (threads < 1) return "threads: must be >= 1";
  if (min_overlap_points < 10) return "min_overlap_points: must be >= 10";
  if (!(min_inlier_ratio >= 0.0 && min_inlier_ratio < 1.0)) return "min_inlier_ratio: must be in [0, 1)";
  if (!(min_structure_support >= 0.0 && min_structure_support < 1.0))
    return "min_structure_support: must be in [0, 1)";
  if (min_gate_m > icp_initial_gate_m) return "min_gate_m: must not exceed icp_initial_gate_m";
  return "";
}

namespace {

using internal::Pair;
using internal::Prepared;
using internal::State;
using internal::StageTimer;

constexpr double kMaxNormalAngle = 0.7;  // rad, normal-compatibility test of the associations

CalibrationSummary Fail(CalibrationSummary s, const std::string& termination,
                        const std::string& reason) {
  s.success = false;
  s.termination = termination;
  s.failure_reason = reason;
  return s;
}

// Residual statistics and the robust scale of the pairs under a state.
solvers::RobustStats PairStats(const Prepared& prep, const std::vector<Pair>& pairs,
                               const State& state) {
  std::vector<double> abs_res;
  abs_res.reserve(pairs.size());
  for (const Pair& p : pairs) abs_res.push_back(std::abs(internal::Residual(prep, p, state)));
  return solvers::ComputeStats(std::move(abs_res));
}

void RefineConstrained(const Prepared& coarse, internal::Scene& scene,
                       const CalibrationProblem& problem,
                       const CalibrationOptions& o, CalibrationSummary* out) {
  const double r_prior = problem.nominal_tilt.radius();
  State state{out->initial_plane, r_prior};

  // Stage 4: reflection ICP on all virtual points (r at its prior), to enter the basin of the
  // joint problem with a correct association.
  {
    Points3 N;
    const Points3 P = internal::StackVirtual(coarse, r_prior, Mat4::Identity(), &N);
    solvers::ReflectionIcpOptions io;
    io.initial_gate_m = o.icp_initial_gate_m;
    io.min_gate_m = o.min_gate_m;
    io.huber_m = o.huber_m;
    io.max_normal_angle_rad = kMaxNormalAngle;
    io.min_correspondences = o.min_overlap_points;
    io.threads = o.threads;
    // This ICP only has to bring the joint solve into its basin with the right association;
    // the joint solve re-associates and polishes. Updates of 1e-5 (0.0006 deg, 0.01 mm) are
    // far below what it needs, and tighter tolerances never end on noisy data (the gated pair
    // set changes every iteration): both starts ran their 40 iterations at -10 deg.
    io.convergence_rotation_rad = 1e-5;
    io.convergence_offset_m = 1e-5;
    StageTimer timer("reflection ICP");
    // Multi-start. Horizontal surfaces (floor, box tops) dominate the points and are blind to a
    // shift of a vertical mirror along its normal, so the cost has local minima a few cm apart
    // in d; RANSAC, which counts mostly floor inliers, can start in the wrong one. ICP runs from
    // the RANSAC plane and from the nominal plane, and the result that brings more of the
    // structure above the floor (which does see the shift) within 1 cm of the direct surface wins.
    const geometry::Plane nominal = problem.nominal_mirror.plane().Canonical();
    const double floor_z = problem.floor_z_base_m;
    // Structure support of a plane: virtual points above the floor that land within 1 cm of the
    // direct surface with a compatible normal (every landing point counts when !structure_only).
    auto support_of = [&](const Points3& Ps, const Points3& Ns, const geometry::Plane& plane,
                          double radius_m, int threads, bool structure_only = true) {
      const Mat4 H = geometry::ReflectionMatrix(plane);
      const Points3 X = Apply(H, Ps);
      const Points3 NX = H.topLeftCorner<3, 3>() * Ns;
      const std::vector<int> match = solvers::Associate(
          X, NX, coarse.tree(), coarse.target_normals(), radius_m, kMaxNormalAngle, threads);
      int score = 0;
      for (Eigen::Index i = 0; i < X.cols(); ++i)
        score += match[i] >= 0 && (!structure_only || floor_z - X(2, i) > o.floor_band_m);
      return score;
    };
    auto support = [&](const geometry::Plane& plane) { return support_of(P, N, plane, 0.01, o.threads); };
    // Columns of P that `plane` maps above the floor: the structure the support is counted on.
    auto structure_of = [&](const geometry::Plane& plane) {
      const Mat4 H = geometry::ReflectionMatrix(plane);
      std::vector<int> idx;
      for (Eigen::Index i = 0; i < P.cols(); ++i)
        if (floor_z - Apply(H, Vec3(P.col(i))).z() > o.floor_band_m) idx.push_back(int(i));
      return idx;
    };
    // Best plane of a (turn, shift) grid around `around`: turns about `axis` (in the mirror
    // plane) through `pivot` (on `around`), then shifts along the turned normal; scored by the
    // support of the samples (Ps, Ns) within radius_m. One task per turn; ties go to the lowest
    // grid index, so the result does not depend on the thread count.
    auto grid_scan = [&](const Points3& Ps, const Points3& Ns, const Vec3& pivot, const Vec3& axis,
                         const geometry::Plane& around, double turn_step_deg, int turns,
                         double shift_step_m, int shifts, double radius_m, bool structure_only) {
      const int nt = 2 * turns + 1, ns = 2 * shifts + 1;
      auto cell = [&](int t, int k) {
        const Vec3 n =
            Eigen::AngleAxisd((t - turns) * turn_step_deg * M_PI / 180.0, axis) * around.n;
        return geometry::Plane{n, -n.dot(pivot) + (around.d + around.n.dot(pivot)) +
                                      (k - shifts) * shift_step_m};
      };
      std::vector<int> score(nt * ns, -1);
      ParallelTasks(nt, o.threads, [&](int t) {
        for (int k = 0; k < ns; ++k)
          score[t * ns + k] = support_of(Ps, Ns, cell(t, k), radius_m, 1, structure_only);
      });
      const int best_cell =
          static_cast<int>(std::max_element(score.begin(), score.end()) - score.begin());
      return cell(best_cell / ns, best_cell % ns);
    };
    solvers::ReflectionIcpSummary best;
    int best_score = -1;
    std::string last_message;
    auto try_start = [&](const geometry::Plane& start, const char* name) {
      // A start a decimetre off (RANSAC on the few virtual points a strongly tilted mirror
      // leaves) has no pair within the initial gate: widen it, up to 4x, before giving up -
      // but only while no start has succeeded (a far nominal start after a good RANSAC start
      // would otherwise run its whole iteration budget at a 24 cm gate for nothing: +1.2 s).
      solvers::ReflectionIcpSummary icp;
      solvers::ReflectionIcpOptions wide = io;
      const int attempts = best_score < 0 ? 3 : 1;
      for (int attempt = 0; attempt < attempts; ++attempt, wide.initial_gate_m *= 2.0) {
        icp = solvers::ReflectionIcp(P, N, coarse.tree(), coarse.target_normals(), start, wide);
        out->icp_iterations += icp.iterations;
        if (icp.termination != solvers::Termination::kTooFewCorrespondences || icp.iterations > 1)
          break;
      }
      if (icp.termination == solvers::Termination::kTooFewCorrespondences ||
          icp.termination == solvers::Termination::kNumericalFailure) {
        last_message = icp.message;
        return;
      }
      const int score = support(icp.plane);
      std::ostringstream os;
      os << "ICP start " << name << ": " << score << " structure points within 1 cm (n "
         << icp.plane.n.transpose() << ", d " << icp.plane.d << "), " << icp.iterations
         << " iterations, " << icp.message;
      Log(LogLevel::kDebug, os.str());
      if (score > best_score) best_score = score, best = icp;
    };
    try_start(state.plane, "RANSAC");
    if (geometry::PlaneMinus(nominal, state.plane).norm() > 1e-9) try_start(nominal, "nominal");
    // Neither start reached the surface: a mirror tipped far about its horizontal axis (RANSAC
    // has few virtual features left then, and the nominal plane tilts the reflected floor by
    // twice the tip). The floor does see that tip, so scan it with every point counting: turns
    // about the horizontal axis through the foot of the virtual centroid on the nominal plane
    // (1 deg x 2 cm over +-20 deg x +-50 cm within 3 cm, then 0.5 deg x 1 cm within 2 cm, on
    // ~600 samples), and start ICP from the winner.
    if (best_score < 0 && P.cols() >= o.min_overlap_points) {
      const Eigen::Index stride = std::max<Eigen::Index>(1, P.cols() / 600);
      Points3 Ps(3, (P.cols() + stride - 1) / stride), Ns(3, Ps.cols());
      for (Eigen::Index j = 0; j < Ps.cols(); ++j)
        Ps.col(j) = P.col(j * stride), Ns.col(j) = N.col(j * stride);
      const Vec3 pivot = nominal.Project(Ps.rowwise().mean());
      const Vec3 horizontal = problem.nominal_mirror.u.normalized();
      const geometry::Plane c =
          grid_scan(Ps, Ns, pivot, horizontal, nominal, 1.0, 20, 0.02, 25, 0.03, false);
      const geometry::Plane f = grid_scan(Ps, Ns, pivot, horizontal, c, 0.5, 2, 0.01, 2, 0.02, false);
      std::ostringstream os;
      os << "horizontal tip/shift scan: n " << f.n.transpose() << ", d " << f.d;
      Log(LogLevel::kDebug, os.str());
      try_start(f, "tip scan");
    }
    // The neighbouring minima sit a few cm apart along the normal or a few degrees about the
    // mirror's vertical axis (both leave the floor in place): probe the support there
    // (association only, about the mirror centre) and polish from a probe that beats the best.
    // Up to three rounds: a polished probe moves the pivot and the plane, and the next round
    // probes around it; a round that finds nothing better ends the search.
    for (int round = 0; round < 3 && best_score >= 0; ++round) {
      geometry::Plane probe_best = best.plane;
      int probe_score = best_score;
      const Vec3 centre = best.plane.Project(problem.nominal_mirror.center);
      const Vec3 vertical = problem.nominal_mirror.v().normalized();
      auto probe = [&](const geometry::Plane& p) {
        const int score = support(p);
        if (score > probe_score) probe_score = score, probe_best = p;
      };
      for (const double shift : {-0.08, -0.06, -0.04, -0.02, 0.02, 0.04, 0.06, 0.08})
        probe(geometry::Plane{best.plane.n, best.plane.d + shift});
      for (const double deg : {-6.0, -4.5, -3.0, -1.5, 1.5, 3.0, 4.5, 6.0}) {
        const Vec3 n = Eigen::AngleAxisd(deg * M_PI / 180.0, vertical) * best.plane.n;
        probe(geometry::Plane{n, -n.dot(centre)});
      }
      // A turn about the vertical of more than a few degrees is out of reach of those probes
      // and of ICP (the structure that sees it lands decimetres off), and comes with an offset
      // error where the structure is seen. When less than 40 % of the structure supports the
      // best plane (right solutions: 28-100 % on the default cell, by how much of the structure
      // the tilted views see), scan both: turns about a vertical axis through the foot of the
      // virtual structure's centroid on the plane, where a turn moves the structure least, and
      // shifts of the plane there; coarse (1 deg x 2 cm over +-20 deg x +-50 cm, support
      // within 3 cm) then fine (0.5 deg x 1 cm, within 2 cm) on ~300 structure samples. The
      // shift range is wide because the plane it starts from can be far off there: after a
      // 15 deg turn with +50 mm, RANSAC's plane was 32 cm off at the pivot (bench_init_range;
      // +-24 cm missed it). The winner is probed like the others.
      const std::vector<int> idx = structure_of(best.plane);
      if (idx.size() >= 50 && best_score < 0.4 * idx.size()) {
        const std::size_t stride = std::max<std::size_t>(1, idx.size() / 300);
        Points3 Ps(3, (idx.size() + stride - 1) / stride), Ns(3, Ps.cols());
        Vec3 centroid = Vec3::Zero();
        for (Eigen::Index j = 0; j < Ps.cols(); ++j) {
          Ps.col(j) = P.col(idx[j * stride]);
          Ns.col(j) = N.col(idx[j * stride]);
          centroid += Ps.col(j);
        }
        const Vec3 pivot = best.plane.Project(centroid / Ps.cols());
        const geometry::Plane coarse_plane =
            grid_scan(Ps, Ns, pivot, vertical, best.plane, 1.0, 20, 0.02, 25, 0.03, true);
        const geometry::Plane fine_plane =
            grid_scan(Ps, Ns, pivot, vertical, coarse_plane, 0.5, 2, 0.01, 2, 0.02, true);
        std::ostringstream os;
        os << "turn/shift scan (support " << best_score << " of " << idx.size()
           << " structure points): n " << fine_plane.n.transpose() << ", d " << fine_plane.d;
        Log(LogLevel::kDebug, os.str());
        probe(fine_plane);
      }
      if (probe_score <= best_score) break;
      const int before = best_score;
      try_start(probe_best, "probe");
      if (best_score <= before) break;
    }
    if (best_score < 0) {
      *out = Fail(*out, "no_overlap", "ICP refinement: " + last_message);
      return;
    }
    // The structure decides between the minima the floor cannot tell apart: a plane that brings
    // almost none of it onto the direct surface is a wrong minimum, whatever its residuals. Only
    // a coarse net: right solutions on the default cell range from 3 % (mirror tipped 12.5 deg
    // up: it sees mostly the sides the direct view cannot) to 100 %, and a wrong minimum seen
    // before the wide turn/shift scan had 7 % (bench_init_range); the searches above are what
    // avoid wrong minima.
    {
      const int structure = static_cast<int>(structure_of(best.plane).size());
      out->structure_support = structure > 0 ? double(best_score) / structure : 0.0;
      if (structure >= o.min_overlap_points && out->structure_support < o.min_structure_support) {
        std::ostringstream os;
        os << "only " << best_score << " of the " << structure
           << " points above the floor seen through the mirror land on the direct surface ("
           << 100.0 * out->structure_support << "%, need " << 100.0 * o.min_structure_support
           << "%): no plane found that explains the robot and the boxes (displacement beyond "
              "the search range, or the scene changed between scans)";
        *out = Fail(*out, "no_convergence", os.str());
        return;
      }
    }
    state.plane = best.plane;
  }

  // Re-select with the ICP estimate: heights of virtual points are now accurate to millimetres,
  // so the floor and the structure above it can be subsampled separately.
  Prepared prep;
  {
    StageTimer timer("re-select");
    prep = internal::Prepare(scene, problem, o, &state);
  }
  out->points = prep.counts;

  // Stage 5: joint Ceres solves, re-associating in between with a shrinking gate.
  double gate = std::max(o.min_gate_m, 0.5 * o.icp_initial_gate_m);
  std::vector<Pair> pairs;
  bool estimate_r = o.estimate_radius;
  StageTimer nls_timer("joint NLS and covariance");
  for (int outer = 0; outer < o.max_outer_iterations; ++outer) {
    int matched = 0, total = 0;
    pairs = internal::AssociateAll(prep, state, gate, kMaxNormalAngle, &matched, &total);
    if (outer == 0) out->overlap = total > 0 ? double(matched) / total : 0.0;
    if (matched < o.min_overlap_points) {
      std::ostringstream os;
      os << "only " << matched << " virtual points overlap the direct view within "
         << gate * 1e3 << " mm (need " << o.min_overlap_points << ")";
      *out = Fail(*out, "no_overlap", os.str());
      return;
    }
    const internal::NlsResult nls = internal::SolveJoint(prep, pairs, state, estimate_r, o);
    out->outer_iterations = outer + 1;
    out->ceres_iterations += nls.iterations;
    if (outer == 0) out->initial_cost = nls.initial_cost;
    out->final_cost = nls.final_cost;
    if (!nls.usable) {
      *out = Fail(*out, "no_convergence", "Ceres: " + nls.message);
      return;
    }
    const double moved = geometry::PlaneMinus(nls.state.plane, state.plane).norm() +
                         std::abs(nls.state.r - state.r);
    state = nls.state;
    const solvers::RobustStats st = PairStats(prep, pairs, state);
    gate = std::clamp(4.0 * 1.4826 * st.median, o.min_gate_m, gate);
    if (moved < 1e-7 && outer > 0) break;
  }

  // Stage 6: covariance and the observability of r. With one tilt angle (or too little seen
  // directly in the tilted views) r trades off against the mirror offset; its std then exceeds
  // radius_max_std_m and r is held at its prior rather than returning noise.
  int matched = 0, total = 0;
  pairs = internal::AssociateAll(prep, state, gate, kMaxNormalAngle, &matched, &total);
  solvers::RobustStats st = PairStats(prep, pairs, state);
  internal::Covariance cov = internal::ComputeCovariance(prep, pairs, state, estimate_r, o);
  out->radius_observable = cov.ok && std::sqrt(cov.tangent(3, 3)) <= o.radius_max_std_m;
  if (estimate_r && !out->radius_observable) {
    std::ostringstream os;
    os << "tilt radius unobservable (std " << (cov.ok ? std::sqrt(cov.tangent(3, 3)) * 1e3 : NAN)
       << " mm > " << o.radius_max_std_m * 1e3 << " mm): holding r at its prior "
       << r_prior * 1e3 << " mm";
    Log(LogLevel::kWarning, os.str());
    estimate_r = false;
    state.r = r_prior;
    const internal::NlsResult nls = internal::SolveJoint(prep, pairs, state, false, o);
    out->ceres_iterations += nls.iterations;
    if (!nls.usable) {
      *out = Fail(*out, "no_convergence", "Ceres (r held): " + nls.message);
      return;
    }
    out->final_cost = nls.final_cost;
    state = nls.state;
    pairs = internal::AssociateAll(prep, state, gate, kMaxNormalAngle, &matched, &total);
    st = PairStats(prep, pairs, state);
    cov = internal::ComputeCovariance(prep, pairs, state, false, o);
  }
  out->radius_estimated = estimate_r;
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
    out->normal_std_rad = std::sqrt(cov.tangent(0, 0) + cov.tangent(1, 1));
    out->offset_std_m = std::sqrt(cov.tangent(2, 2));
    out->radius_std_m = estimate_r ? std::sqrt(cov.tangent(3, 3)) : 0.0;
  }
  out->residual_rms_m = st.rms;
  out->residual_median_m = st.median;
  out->residual_p95_m = st.p95;
  out->inliers = static_cast<int>(pairs.size());
  out->inlier_ratio = total > 0 ? double(matched) / total : 0.0;
  out->success = true;
  out->termination = "converged";
  if (!cov.ok) {
    *out = Fail(*out, "degenerate_geometry",
                "the covariance of (n, d) could not be computed: the overlap does not constrain "
                "the mirror");
  }
}

}  // namespace

EncoderOffsetEstimate EstimateEncoderOffset(const CalibrationProblem& problem) {
  EncoderOffsetEstimate out;
  const Points3& D = problem.direct_points_base;
  auto fit = [&](auto keep, Vec3* mean, Vec3* normal, double* spread_x2, int* count) {
    Vec3 m = Vec3::Zero();
    int n = 0;
    for (Eigen::Index i = 0; i < D.cols(); ++i)
      if (D.col(i).allFinite() && keep(Vec3(D.col(i)))) m += D.col(i), ++n;
    if (n < 100) return false;
    m /= n;
    Mat3 C = Mat3::Zero();
    double sx2 = 0.0;
    for (Eigen::Index i = 0; i < D.cols(); ++i) {
      if (!D.col(i).allFinite() || !keep(Vec3(D.col(i)))) continue;
      const Vec3 q = D.col(i) - m;
      C += q * q.transpose();
      sx2 += q.x() * q.x();
    }
    Eigen::SelfAdjointEigenSolver<Mat3> eig(C);
    Vec3 nn = eig.eigenvectors().col(0);
    if (nn.z() > 0.0) nn = -nn;  // toward the sensor
    *mean = m;
    *normal = nn;
    *spread_x2 = sx2;
    *count = n;
    return true;
  };
  Vec3 mean, normal;
  double sx2 = 0.0;
  int n = 0;
  const double floor_z = problem.floor_z_base_m;
  if (!fit([&](const Vec3& p) { return std::abs(p.z() - floor_z) < 0.05; }, &mean, &normal, &sx2,
           &n)) {
    out.message = "fewer than 100 direct-scan points within 5 cm of the nominal floor";
    return out;
  }
  const Vec3 mean0 = mean, normal0 = normal;
  if (!fit([&](const Vec3& p) { return std::abs(normal0.dot(p - mean0)) < 0.01; }, &mean, &normal,
           &sx2, &n)) {
    out.message = "the floor could not be refitted";
    return out;
  }
  std::vector<double> res;
  for (Eigen::Index i = 0; i < D.cols(); ++i) {
    if (!D.col(i).allFinite()) continue;
    const double e = normal.dot(D.col(i) - mean);
    if (std::abs(e) < 0.01) res.push_back(std::abs(e));
  }
  const double sigma = 1.4826 * solvers::ComputeStats(res).median;
  out.ok = true;
  out.floor_points = n;
  out.offset_rad = std::atan2(-normal.x(), -normal.z());
  out.std_rad = sx2 > 0.0 ? sigma / std::sqrt(sx2) : INFINITY;
  return out;
}

CalibrationSummary Calibrate(const CalibrationProblem& problem_in, const CalibrationOptions& o) {
  if (const std::string err = o.Validate(); !err.empty()) {
    const auto colon = err.find(':');
    throw InputError("<options>", err.substr(0, colon), err.substr(colon + 2));
  }
  const auto t0 = std::chrono::steady_clock::now();
  CalibrationSummary out;
  // With an encoder offset delta the direct scan is really at tilt delta and every reflection
  // scan at theta_i + delta: correct the inputs once, then calibrate in the true base frame.
  CalibrationProblem corrected;
  const CalibrationProblem* problem_ptr = &problem_in;
  if (o.estimate_encoder_offset && !problem_in.reflection_scans.empty()) {
    const EncoderOffsetEstimate enc = EstimateEncoderOffset(problem_in);
    if (!enc.ok) {
      out.termination = "no_data";
      out.failure_reason = "encoder offset: " + enc.message;
      out.plane = problem_in.nominal_mirror.plane().Canonical();
      out.H_real_virtual = geometry::ReflectionMatrix(out.plane);
      return out;
    }
    corrected = problem_in;
    const double r0 = problem_in.nominal_tilt.radius();
    corrected.direct_points_base =
        Apply(geometry::TiltTransform(enc.offset_rad, r0), problem_in.direct_points_base);
    for (auto& scan : corrected.reflection_scans) scan.tilt_rad += enc.offset_rad;
    problem_ptr = &corrected;
    out.encoder_offset_estimated = true;
    out.encoder_offset_rad = enc.offset_rad;
    out.encoder_offset_std_rad = enc.std_rad;
  }
  const CalibrationProblem& problem = *problem_ptr;
  out.method = o.method;
  out.selection = o.selection;
  out.plane = problem.nominal_mirror.plane().Canonical();
  out.initial_plane = out.plane;
  out.tilt_radius_m = problem.nominal_tilt.radius();
  auto finish = [&](CalibrationSummary s) {
    s.H_real_virtual = geometry::ReflectionMatrix(s.plane);
    s.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    return s;
  };

  if (problem.reflection_scans.empty())
    return finish(Fail(out, "no_data", "no reflection scan given"));
  const Points3& D = problem.direct_points_base;
  bool any_finite = false;
  for (Eigen::Index i = 0; i < D.cols() && !any_finite; ++i) any_finite = D.col(i).allFinite();
  if (!any_finite)
    return finish(Fail(out, "no_data", "the direct scan has no valid point"));

  // The paper's method selects the robot by a height threshold in both views.
  CalibrationOptions eff = o;
  if (o.method == Method::kRigid) {
    eff.selection = PointSelection::kRobotOnly;
    eff.fpfh_voxel_m = o.rigid_fpfh_voxel_m;
    eff.fpfh_radius_m = o.rigid_fpfh_radius_m;
  }
  out.selection = eff.selection;
  // Coarse pass for the initialisation and ICP (the rigid method uses it throughout, at full
  // budget: it has no second pass).
  CalibrationOptions coarse = eff;
  if (o.method == Method::kConstrained) {
    // The robot-only choice applies to the joint solve, whose selection uses the ICP estimate:
    // with a mirror displaced by degrees, heights pre-reflected with the nominal mirror are off
    // by decimetres and a height threshold would select the wrong points.
    coarse.selection = PointSelection::kStaticSurfaces;
    coarse.max_target_points /= o.coarse_budget_divisor;
    coarse.max_source_points /= o.coarse_budget_divisor;
    coarse.max_structure_points /= o.coarse_budget_divisor;
  }
  internal::Scene scene;
  Prepared prep;
  {
    StageTimer timer("select");
    {
      StageTimer t("split");
      scene = internal::SplitScans(problem, eff);
    }
    prep = internal::Prepare(scene, problem, coarse);
  }
  out.points = prep.counts;
  {
    std::ostringstream os;
    os << "selected: virtual " << prep.counts.virtual_raw << " -> " << prep.counts.virtual_selected
       << ", tilted-direct " << prep.counts.tilted_direct_raw << " -> "
       << prep.counts.tilted_direct_selected << ", target " << prep.counts.target
       << ", ambiguous " << prep.counts.ambiguous;
    Log(LogLevel::kDebug, os.str());
  }
  if (prep.counts.target < o.min_overlap_points) {
    std::ostringstream os;
    os << "the direct scan keeps only " << prep.counts.target << " points after selection";
    return finish(Fail(out, "no_overlap", os.str()));
  }
  if (prep.counts.virtual_selected < o.min_overlap_points) {
    std::ostringstream os;
    os << "only " << prep.counts.virtual_selected
       << " points seen through the mirror after selection (need " << o.min_overlap_points
       << "): is the mirror covered, or the tilt wrong?";
    return finish(Fail(out, "no_overlap", os.str()));
  }

  if (o.method == Method::kRigid) {
    internal::CalibrateRigid(prep, problem, eff, &out);
  } else {
    if (o.use_ransac) {
      StageTimer timer("RANSAC initialisation");
      const internal::InitResult init = internal::RansacInitialise(prep, problem, o);
      if (!init.ok) return finish(Fail(out, "initialisation_failed", init.message));
      out.initial_plane = init.plane;
      out.ransac_inliers = init.inliers;
    }
    RefineConstrained(prep, scene, problem, o, &out);
  }
  // The same acceptance gates for both methods: a result is only a success when enough of the
  // virtual points land on the direct surface, closely enough.
  if (out.success && out.inliers < o.min_overlap_points) {
    std::ostringstream os;
    os << "only " << out.inliers << " point pairs support the result (need "
       << o.min_overlap_points << ")";
    out = Fail(out, "no_overlap", os.str());
  }
  if (out.success && out.residual_rms_m > o.max_residual_rms_m) {
    std::ostringstream os;
    os << "residual RMS " << out.residual_rms_m * 1e3 << " mm exceeds the limit "
       << o.max_residual_rms_m * 1e3 << " mm";
    out = Fail(out, "residual_too_high", os.str());
  }
  if (out.success && out.inlier_ratio < o.min_inlier_ratio) {
    std::ostringstream os;
    os << "only " << out.inlier_ratio * 100 << "% of the virtual points match the direct view "
       << "(need " << o.min_inlier_ratio * 100 << "%)";
    out = Fail(out, "no_overlap", os.str());
  }
  return finish(out);
}

}  // namespace mirrorcal::calib
