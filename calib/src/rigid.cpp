// The paper's method (Yoshioka et al. 2021, Sec. III-D), reproduced as published for
// comparison. The paper registers the robot seen through the mirror to the robot seen directly
// with Open3D's global registration; this is that pipeline (Open3D's tutorial, every length a
// multiple of the voxel), and bench/peers/open3d_paper_baseline.py runs the same steps in
// Open3D itself:
//  1. robot points by the cell's height threshold in both views: direct points X_B = p, virtual
//     points pre-reflected with the NOMINAL mirror, X = H_nominal H_S(theta, r0) v, their
//     heights taken there (a tip of the true mirror by delta tilts that pre-reflected floor by
//     2 delta, so far floor points rise above the threshold: the published method's weakness,
//     kept);
//  2. PCA normals (radius, at most k neighbours) oriented toward the (virtual) sensor, of the
//     full clouds and of their voxel clouds; FPFH of the voxel clouds;
//  3. RANSAC on mutual feature matches of the voxel clouds (3-point rigid hypotheses,
//     edge-length checker);
//  4. point-to-plane ICP from the RANSAC transform on the full clouds (fixed correspondence
//     distance of 0.4 voxel, no kernel: the tutorial's refinement; on the voxel clouds the
//     unregularised point-to-plane step diverges on these few, near-cylindrical links);
//  5. T H_nominal, an improper isometry, projected to the nearest pure reflection
//     (geometry::NearestReflection; docs/conventions.md, "Mirror planes").
// The tilt radius stays at its nominal value.
//
// A rigid registration of two partial views of the robot can lock onto a wrong alignment (a
// link sliding along itself, the robot's image matched to the floor that leaked in), and a
// projection always returns *some* plane. The acceptance gates therefore judge the reported
// reflection itself (gates.hpp): how far the registered T H_nominal was from any reflection at
// all (a pure mirror displacement leaves no rotation about the normal and no glide along the
// plane), and its fitness: of the virtual points that are robot points under the REPORTED
// plane (heights taken through it, not through the nominal one, so that floor that leaked into
// the registration does not count against a right plane), the share that lands on the direct
// robot.
#include <cmath>
#include <sstream>

#include "features_common.hpp"
#include "gates.hpp"
#include "internal.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/solvers/cloud.hpp"
#include "mirrorcal/solvers/rigid_icp.hpp"

namespace mirrorcal::calib::internal {
namespace {

using geometry::Termination;

// Radius normals of `points` toward `viewpoint`; points without one (too few neighbours) are
// dropped, as Open3D's features and ICP cannot use them.
void WithNormals(const Vec3& viewpoint, const RigidOptions& rig, int threads, Points3* points,
                 Points3* normals) {
  if (points->cols() < 3) {
    normals->resize(3, 0);
    points->resize(3, 0);
    return;
  }
  const solvers::KdTree tree(*points);
  std::vector<double> spread;  // unused: Open3D keeps every point with a normal
  *normals = solvers::EstimateNormalsRadius(*points, tree, rig.normal_radius_m,
                                            rig.normal_max_neighbours, viewpoint, &spread, threads);
  Eigen::Index m = 0;
  for (Eigen::Index i = 0; i < points->cols(); ++i) {
    if (!normals->col(i).allFinite()) continue;
    points->col(m) = points->col(i);
    normals->col(m) = normals->col(i);
    ++m;
  }
  points->conservativeResize(3, m);
  normals->conservativeResize(3, m);
}

// One robot cloud (step 2): the full cloud with normals, and its voxel cloud with normals and
// FPFH.
struct RobotCloud {
  Points3 points, normals;
  FeatureCloud voxels;
};
RobotCloud MakeRobotCloud(Points3 points, const Vec3& viewpoint, const RigidOptions& rig,
                          int threads) {
  RobotCloud rc;
  rc.points = std::move(points);
  WithNormals(viewpoint, rig, threads, &rc.points, &rc.normals);
  FeatureCloud& fc = rc.voxels;
  fc.points = solvers::VoxelDownsample(rc.points, rig.voxel_m);
  WithNormals(viewpoint, rig, threads, &fc.points, &fc.normals);
  if (fc.points.cols() < 3) return rc;
  solvers::FpfhOptions fo;
  fo.radius_m = rig.fpfh_radius_m;
  fo.threads = threads;
  fo.own_spfh = true;  // Open3D's FPFH, which the paper used
  fc.features = solvers::ComputeFpfh(fc.points, fc.normals, fo);
  return rc;
}

// The fitness of a reported plane (Open3D's definition, on other points): the virtual points
// above the height threshold under `plane`, their share with a direct robot point within
// `gate`, and the point-to-plane residuals of those pairs.
struct Fit {
  int candidates = 0;
  int pairs = 0;
  double fitness = 0.0;
  solvers::RobustStats residuals;
};
Fit Evaluate(const Scene& scene, const geometry::Plane& plane, double r,
             const CalibrationProblem& problem,
             double threshold, double max_range, const solvers::KdTree& tree,
             const Points3& target_normals, double gate) {
  Fit f;
  std::vector<double> res;
  const Mat4 H = geometry::ReflectionMatrix(plane);
  for (const SplitScan& s : scene.scans) {
    const Mat4 T = H * geometry::TiltTransform(s.tilt_rad, r);
    for (Eigen::Index i = 0; i < s.virtual_points.cols(); ++i) {
      const Vec3 v = s.virtual_points.col(i);
      if (!v.allFinite() || v.norm() > max_range) continue;
      const Vec3 x = Apply(T, v);
      if (!(problem.HeightAboveFloor(x) > threshold)) continue;
      ++f.candidates;
      const int j = tree.NearestWithin(x, gate, nullptr);
      if (j < 0) continue;
      res.push_back(std::abs(target_normals.col(j).dot(x - tree.points().col(j))));
    }
  }
  f.pairs = static_cast<int>(res.size());
  f.fitness = f.candidates > 0 ? double(f.pairs) / double(f.candidates) : 0.0;
  f.residuals = solvers::ComputeStats(std::move(res));
  return f;
}

}  // namespace

RobotPoints SelectRobotPoints(const Scene& scene, const CalibrationProblem& problem,
                              const CalibrationOptions& o) {
  const double r0 = problem.nominal_tilt.radius();
  const Mat4 H_nominal = geometry::ReflectionMatrix(problem.nominal_mirror.plane().Canonical());
  const double threshold = problem.height_threshold_m;
  auto robot = [&](const Points3& P, const Mat4& T, Points3* kept) {
    kept->resize(3, P.cols());
    Eigen::Index m = 0;
    for (Eigen::Index i = 0; i < P.cols(); ++i) {
      const Vec3 p = P.col(i);
      if (!p.allFinite() || p.norm() > o.select.max_range_m) continue;
      const Vec3 X = Apply(T, p);
      if (problem.HeightAboveFloor(X) > threshold) kept->col(m++) = X;
    }
    kept->conservativeResize(3, m);
  };
  RobotPoints rp;
  robot(*scene.direct, Mat4::Identity(), &rp.direct);
  Eigen::Index n_virtual = 0;
  std::vector<Points3> per_scan(scene.scans.size());
  for (std::size_t k = 0; k < scene.scans.size(); ++k) {
    const SplitScan& s = scene.scans[k];
    robot(s.virtual_points, H_nominal * geometry::TiltTransform(s.tilt_rad, r0), &per_scan[k]);
    n_virtual += per_scan[k].cols();
  }
  rp.virtual_pre.resize(3, n_virtual);
  Eigen::Index at = 0;
  for (const Points3& P : per_scan) {
    rp.virtual_pre.middleCols(at, P.cols()) = P;
    at += P.cols();
  }
  return rp;
}

void CalibrateRigid(const Scene& scene, const CalibrationProblem& problem,
                    const CalibrationOptions& o, CalibrationSummary* out) {
  const double r0 = problem.nominal_tilt.radius();
  const geometry::Plane nominal = problem.nominal_mirror.plane().Canonical();
  const Mat4 H_nominal = geometry::ReflectionMatrix(nominal);
  const RigidOptions& rig = o.rigid;
  const double threshold = problem.height_threshold_m;
  auto fail = [out](Termination termination, const std::string& reason) {
    *out = Fail(*out, termination, reason);
  };
  out->initial_plane = nominal;
  out->tilt_radius_m = r0;
  out->radius_estimated = false;

  // Step 1: the robot points of both views, in B.
  RobotPoints rp = SelectRobotPoints(scene, problem, o);
  const Points3& direct = rp.direct;
  const Points3& virtual_pre = rp.virtual_pre;
  for (const SplitScan& s : scene.scans) {
    out->points.virtual_raw += static_cast<int>(s.virtual_points.cols());
    out->points.tilted_direct_raw += static_cast<int>(s.direct_points.cols());
  }
  out->points.ambiguous = scene.ambiguous;
  out->points.virtual_selected = static_cast<int>(virtual_pre.cols());
  out->points.target = static_cast<int>(direct.cols());
  const int min_points = o.gates.min_overlap_points;
  if (direct.cols() < min_points || virtual_pre.cols() < min_points) {
    std::ostringstream os;
    os << "robot points above the height threshold " << threshold << " m: " << direct.cols()
       << " direct, " << virtual_pre.cols() << " through the mirror (need " << min_points
       << " each): is the robot below the threshold, or not seen through the mirror?";
    fail(Termination::kNoOverlap, os.str());
    return;
  }

  // Step 2. The pre-reflected cloud is seen from the virtual sensor, the reflection of the
  // (zero-tilt) optical centre.
  const RobotCloud source =
      MakeRobotCloud(virtual_pre, geometry::Reflect(nominal, Vec3::Zero()), rig, o.threads);
  const RobotCloud target = MakeRobotCloud(direct, Vec3::Zero(), rig, o.threads);
  const FeatureCloud& src = source.voxels;
  const FeatureCloud& tgt = target.voxels;
  // Step 3.
  const solvers::Correspondences matches =
      MatchClouds(src, tgt, rig.min_mutual_matches, o.threads);
  if (matches.size() < 3) {
    fail(Termination::kInitialisationFailed, "rigid RANSAC: too few feature matches");
    return;
  }
  solvers::RigidRansacOptions ro;
  ro.seed = o.seed;
  ro.max_iterations = rig.ransac_iterations;
  ro.confidence = rig.ransac_confidence;
  ro.inlier_threshold_m = rig.ransac_inlier_m;
  ro.edge_length_similarity = rig.ransac_edge_similarity;
  // Open3D checks the edge-length similarity and the distances only; no minimum sample size
  // (on 5 mm voxels a right sample can span less than the solver's default 1 cm).
  ro.min_sample_edge_m = 0.0;
  const solvers::RigidRansacResult rr = solvers::RigidRansac(src.points, tgt.points, matches, ro);
  if (!rr.success) {
    std::ostringstream os;
    os << "rigid RANSAC: " << rr.failure_reason << " (" << matches.size()
       << " feature matches between " << src.points.cols() << " virtual and "
       << tgt.points.cols() << " direct robot voxels)";
    fail(Termination::kInitialisationFailed, os.str());
    return;
  }
  out->ransac_inliers = rr.inlier_count;
  {
    std::ostringstream os;
    os << "rigid: robot points " << direct.cols() << " direct / " << virtual_pre.cols()
       << " virtual, voxels with a normal " << tgt.points.cols() << " / " << src.points.cols()
       << ", " << matches.size() << " feature matches; RANSAC " << rr.iterations << " draws, "
       << rr.correspondence_inliers << " inlier matches, " << rr.inlier_count << " inlier voxels";
    Log(LogLevel::kDebug, os.str());
  }
  // Step 4.
  solvers::RigidIcpOptions io;
  io.max_iterations = rig.icp_max_iterations;
  io.max_correspondence_distance_m = rig.icp_max_correspondence_m;
  io.min_correspondence_distance_m = rig.icp_max_correspondence_m;
  io.gate_shrink_factor = 1.0;
  io.kernel = solvers::RobustKernel::kNone;
  const solvers::RigidIcpResult icp =
      solvers::RigidIcp(source.points, target.points, target.normals, rr.T_target_source, io);
  out->icp_iterations = icp.iterations;
  if (icp.termination != Termination::kConverged && icp.termination != Termination::kMaxIterations) {
    fail(icp.termination, "rigid ICP: " + icp.message);
    return;
  }
  // Step 5.
  const auto proj = geometry::NearestReflection(icp.T_target_source * H_nominal);
  if (!proj) {
    fail(Termination::kDegenerateGeometry,
         "the rigid correction could not be projected to a reflection");
    return;
  }
  out->plane = proj->plane.Canonical();

  // Quality of the reported reflection against the full direct robot cloud.
  const solvers::KdTree tree(target.points);
  const Fit fit = Evaluate(scene, out->plane, r0, problem, threshold, o.select.max_range_m, tree,
                           target.normals, rig.evaluation_distance_m);
  out->residual_rms_m = fit.residuals.rms;
  out->residual_median_m = fit.residuals.median;
  out->residual_p95_m = fit.residuals.p95;
  out->inliers = fit.pairs;
  out->inlier_ratio = fit.fitness;
  out->overlap =
      source.points.cols() > 0 ? double(icp.inlier_count) / double(source.points.cols()) : 0.0;
  {
    std::ostringstream os;
    os << "rigid: ICP " << icp.iterations << " it. ("
       << geometry::ToString(icp.termination) << "), ICP fitness " << out->overlap
       << ", reported plane's fitness " << fit.fitness << " (" << fit.pairs << " of "
       << fit.candidates << "), rms " << fit.residuals.rms * 1e3
       << " mm, projection residual " << proj->rotation_residual_rad * kRadToDeg << " deg, "
       << proj->translation_residual * 1e3 << " mm";
    Log(LogLevel::kDebug, os.str());
  }
  out->success = true;
  out->termination = icp.converged ? Termination::kConverged : Termination::kMaxIterations;
  if (const auto gate = CheckRigidProjection(*proj, rig)) {
    fail(gate->termination, gate->reason);
    return;
  }
  if (fit.fitness < rig.min_fitness) {
    std::ostringstream os;
    os << "under the reported plane only " << fit.pairs << " of the " << fit.candidates
       << " robot points seen through the mirror (" << 100.0 * fit.fitness << "%) land within "
       << rig.evaluation_distance_m * 1e3 << " mm of the direct robot (need "
       << 100.0 * rig.min_fitness << "%): the registration did not find the robot";
    fail(Termination::kNoOverlap, os.str());
  }
}

}  // namespace mirrorcal::calib::internal
