// The paper's method (Yoshioka et al. 2021, Sec. III-D), reproduced for comparison: the robot
// points seen through the mirror are pre-reflected with the nominal mirror, a rigid 6-DOF
// correction T is estimated by FPFH + RANSAC and point-to-plane ICP against the direct robot
// points, and T H_nominal (an improper isometry) is projected to the nearest pure reflection.
// The tilt radius stays at its nominal value.
#include <cmath>
#include <sstream>

#include "features_common.hpp"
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

  Eigen::Index total = 0;
  for (const auto& s : prep.sources) total += s.via_mirror ? s.points.cols() : 0;
  Points3 X(3, total);  // pre-reflected virtual points: H_nominal H_S v
  Eigen::Index at = 0;
  for (const auto& s : prep.sources) {
    if (!s.via_mirror) continue;
    X.middleCols(at, s.points.cols()) =
        Apply(H_nominal * geometry::TiltTransform(s.tilt_rad, r0), s.points);
    at += s.points.cols();
  }
  const FeatureCloud src = MakeFeatureCloud(X, geometry::Reflect(nominal, Vec3::Zero()), o);
  const FeatureCloud tgt = MakeFeatureCloud(prep.target, Vec3::Zero(), o);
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
  if (!rr.success) {
    fail("initialisation_failed", "rigid RANSAC: " + rr.failure_reason);
    return;
  }
  out->ransac_inliers = rr.inlier_count;
  solvers::RigidIcpOptions io;
  io.max_correspondence_distance_m = o.icp_initial_gate_m;
  io.min_correspondence_distance_m = o.min_gate_m;
  io.kernel_scale_m = o.huber_m;
  const solvers::RigidIcpResult icp =
      solvers::RigidIcp(X, prep.target, prep.target_normals, rr.T_target_source, io);
  out->icp_iterations = icp.iterations;
  if (icp.termination == solvers::IcpTermination::kTooFewCorrespondences ||
      icp.termination == solvers::IcpTermination::kDegenerate ||
      icp.termination == solvers::IcpTermination::kInvalidInput) {
    fail("no_convergence", std::string("rigid ICP: ") + icp.message);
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
