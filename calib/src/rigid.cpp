// The paper's method (Yoshioka et al. 2021, Sec. III-D), reproduced for comparison: the robot
// points seen through the mirror are pre-reflected with the nominal mirror, a rigid 6-DOF
// correction T is estimated by FPFH + RANSAC and point-to-plane ICP against the direct robot
// points, and T H_nominal (an improper isometry) is projected to the nearest pure reflection.
// The tilt radius stays at its nominal value.
#include <cmath>
#include <sstream>

#include "features_common.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "internal.hpp"
#include "mirrorcal/solvers/cloud.hpp"
#include "mirrorcal/solvers/rigid_icp.hpp"

namespace mirrorcal::calib::internal {

void CalibrateRigid(const Prepared& prep, const CalibrationProblem& problem,
                    const CalibrationOptions& o, CalibrationSummary* out) {
  const double r0 = problem.nominal_tilt.radius();
  const geometry::Plane nominal = problem.nominal_mirror.plane().Canonical();
  const Mat4 H_nominal = geometry::ReflectionMatrix(nominal);
  auto fail = [out](const std::string& termination, const std::string& reason) {
    out->success = false;
    out->termination = termination;
    out->failure_reason = reason;
  };

  const Points3 X = StackVirtual(prep, r0, H_nominal);  // pre-reflected: H_nominal H_S v
  const FeatureCloud src = MakeFeatureCloud(X, geometry::Reflect(nominal, Vec3::Zero()), o);
  const FeatureCloud tgt = MakeFeatureCloud(prep.target(), Vec3::Zero(), o);
  const solvers::Correspondences matches = MatchClouds(src, tgt);
  if (matches.size() < 3) {
    fail("initialisation_failed", "rigid RANSAC: too few feature matches");
    return;
  }
  solvers::RigidRansacOptions ro;
  ro.seed = o.seed;
  ro.max_iterations = std::max(o.ransac_iterations, 10000);
  ro.inlier_threshold_m = o.ransac_inlier_m;
  const solvers::RigidRansacResult rr = solvers::RigidRansac(src.points, tgt.points, matches, ro);
  out->ransac_inliers = rr.success ? rr.inlier_count : 0;
  solvers::RigidIcpOptions io;
  // The pre-reflected robot is off by ~2 x (mirror angle) x (distance to the mirror): ~10 cm
  // per degree-and-a-half at 1.5 m, so the rigid ICP starts with a wide gate.
  io.max_correspondence_distance_m = o.rigid_icp_initial_gate_m;
  io.min_correspondence_distance_m = o.min_gate_m;
  io.kernel_scale_m = o.huber_m;
  // ICP from the RANSAC transform and from the identity (the nominal pre-reflection itself, the
  // natural start for a displacement of a degree or two); the result with more pairs within the
  // final gate wins. On the small, smooth robot-only clouds FPFH RANSAC alone often lands far off.
  std::vector<Mat4> starts = {Mat4::Identity()};
  if (rr.success) starts.insert(starts.begin(), rr.T_target_source);
  solvers::RigidIcpResult icp;
  bool have = false;
  int best_support = -1;
  std::string last;
  for (const Mat4& start : starts) {
    const solvers::RigidIcpResult r = solvers::RigidIcp(X, prep.target(), prep.target_normals(), start, io);
    out->icp_iterations += r.iterations;
    if (r.termination == solvers::IcpTermination::kTooFewCorrespondences ||
        r.termination == solvers::IcpTermination::kDegenerate ||
        r.termination == solvers::IcpTermination::kInvalidInput) {
      last = r.message;
      Log(LogLevel::kDebug, "rigid ICP start failed: " + r.message);
      continue;
    }
    // Support of the candidate as a mirror: virtual points within 1 cm of the direct surface
    // after projecting T H_nominal to the nearest pure reflection.
    const auto cand = geometry::NearestReflection(r.T_target_source * H_nominal);
    if (!cand) continue;
    int matched = 0, all = 0;
    AssociateAll(prep, State{cand->plane, r0}, 0.01, 0.7, &matched, &all);
    Log(LogLevel::kDebug, "rigid ICP start " + std::string(&start == &starts.back() ? "identity" : "RANSAC") +
                              ": support " + std::to_string(matched) + ", pairs " +
                              std::to_string(r.inlier_count) + ", " + r.message);
    if (!have || matched > best_support) icp = r, have = true, best_support = matched;
  }
  if (!have) {
    fail("no_convergence", std::string("rigid ICP: ") + last +
                               (rr.success ? "" : " (RANSAC: " + rr.failure_reason + ")"));
    return;
  }
  const auto proj = geometry::NearestReflection(icp.T_target_source * H_nominal);
  if (!proj) {
    fail("degenerate_geometry", "the rigid correction could not be projected to a reflection");
    return;
  }
  out->initial_plane = nominal;
  out->plane = proj->plane;
  out->tilt_radius_m = r0;
  out->radius_estimated = false;
  int matched = 0, all = 0;
  const State state{proj->plane, r0};
  const std::vector<Pair> pairs =
      AssociateAll(prep, state, std::max(o.min_gate_m, icp.final_rms_m * 4.0), 0.7, &matched, &all);
  std::vector<double> res;
  for (const Pair& p : pairs) res.push_back(std::abs(Residual(prep, p, state)));
  const solvers::RobustStats st = solvers::ComputeStats(std::move(res));
  out->residual_rms_m = st.rms;
  out->residual_median_m = st.median;
  out->residual_p95_m = st.p95;
  out->inliers = static_cast<int>(pairs.size());
  out->inlier_ratio = all > 0 ? double(matched) / all : 0.0;
  out->overlap = out->inlier_ratio;
  out->success = true;
  out->termination = icp.converged ? "converged" : "max_iterations";
}

}  // namespace mirrorcal::calib::internal
