// The paper's method (Yoshioka et al. 2021, Sec. III-D), reproduced for comparison: the robot
// points seen through the mirror are pre-reflected with the nominal mirror, a rigid 6-DOF
// correction T is estimated by FPFH + RANSAC and point-to-plane ICP against the direct robot
// points, and T H_nominal (an improper isometry) is projected to the nearest pure reflection.
// The tilt radius stays at its nominal value.
#include <cmath>
#include <sstream>

#include "features_common.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "gates.hpp"
#include "internal.hpp"
#include "mirrorcal/solvers/cloud.hpp"
#include "mirrorcal/solvers/rigid_icp.hpp"

namespace mirrorcal::calib::internal {

void CalibrateRigid(const Prepared& prep, const CalibrationProblem& problem,
                    const CalibrationOptions& o, CalibrationSummary* out) {
  const double r0 = problem.nominal_tilt.radius();
  const geometry::Plane nominal = problem.nominal_mirror.plane().Canonical();
  const Mat4 H_nominal = geometry::ReflectionMatrix(nominal);
  const RigidOptions& rig = o.rigid;
  auto fail = [out](geometry::Termination termination, const std::string& reason) {
    *out = Fail(*out, termination, reason);
  };

  const Points3 X = StackVirtual(prep, r0, H_nominal);  // pre-reflected: H_nominal H_S v
  const FeatureCloudOptions fo{rig.fpfh_voxel_m, rig.fpfh_radius_m, o.select.normal_neighbours,
                               o.threads};
  const FeatureCloud src = MakeFeatureCloud(X, geometry::Reflect(nominal, Vec3::Zero()), fo);
  const FeatureCloud tgt = MakeFeatureCloud(prep.target(), Vec3::Zero(), fo);
  const solvers::Correspondences matches = MatchClouds(src, tgt, rig.min_mutual_matches);
  if (matches.size() < 3) {
    fail(geometry::Termination::kInitialisationFailed, "rigid RANSAC: too few feature matches");
    return;
  }
  solvers::RigidRansacOptions ro;
  ro.seed = o.seed;
  ro.max_iterations = rig.ransac_iterations;
  ro.inlier_threshold_m = rig.ransac_inlier_m;
  const solvers::RigidRansacResult rr = solvers::RigidRansac(src.points, tgt.points, matches, ro);
  out->ransac_inliers = rr.success ? rr.inlier_count : 0;
  solvers::RigidIcpOptions io;
  io.max_correspondence_distance_m = rig.icp_initial_gate_m;
  io.min_correspondence_distance_m = rig.icp_min_gate_m;
  io.kernel_scale_m = rig.icp_kernel_m;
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
    if (r.termination == geometry::Termination::kTooFewCorrespondences ||
        r.termination == geometry::Termination::kDegenerateGeometry ||
        r.termination == geometry::Termination::kInvalidInput) {
      last = r.message;
      Log(LogLevel::kDebug, "rigid ICP start failed: " + r.message);
      continue;
    }
    // Support of the candidate as a mirror: virtual points within support_radius_m of the
    // direct surface after projecting T H_nominal to the nearest pure reflection.
    const auto cand = geometry::NearestReflection(r.T_target_source * H_nominal);
    if (!cand) continue;
    int matched = 0, all = 0;
    AssociateAll(prep, State{cand->plane, r0}, rig.support_radius_m, rig.max_normal_angle_rad,
                 &matched, &all);
    Log(LogLevel::kDebug, "rigid ICP start " + std::string(&start == &starts.back() ? "identity" : "RANSAC") +
                              ": support " + std::to_string(matched) + ", pairs " +
                              std::to_string(r.inlier_count) + ", " + r.message);
    if (!have || matched > best_support) icp = r, have = true, best_support = matched;
  }
  if (!have) {
    fail(geometry::Termination::kNoConvergence, std::string("rigid ICP: ") + last +
                               (rr.success ? "" : " (RANSAC: " + rr.failure_reason + ")"));
    return;
  }
  const auto proj = geometry::NearestReflection(icp.T_target_source * H_nominal);
  if (!proj) {
    fail(geometry::Termination::kDegenerateGeometry, "the rigid correction could not be projected to a reflection");
    return;
  }
  out->initial_plane = nominal;
  out->plane = proj->plane;
  out->tilt_radius_m = r0;
  out->radius_estimated = false;
  int matched = 0, all = 0;
  const State state{proj->plane, r0};
  const std::vector<Pair> pairs =
      AssociateAll(prep, state, std::max(rig.icp_min_gate_m, icp.final_rms_m * rig.final_gate_rms_factor),
                   rig.max_normal_angle_rad, &matched, &all);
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
  out->termination =
      icp.converged ? geometry::Termination::kConverged : geometry::Termination::kMaxIterations;
}

}  // namespace mirrorcal::calib::internal
