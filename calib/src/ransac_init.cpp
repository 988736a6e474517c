// Stage 3: global initialisation of the mirror plane.
//
// FPFH is not reflection-invariant, so features of the virtual cloud are computed after
// pre-reflecting it with the nominal mirror; the correspondences then pair a virtual point v
// (NOT pre-reflected) with a real point p, and a single pair fixes a hypothesis: the mirror is
// the perpendicular bisector plane of v and p (solvers::ReflectionRansac).
#include <sstream>

#include "features_common.hpp"
#include "internal.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/solvers/cloud.hpp"

namespace mirrorcal::calib::internal {

FeatureCloud MakeFeatureCloud(const Points3& points, const Vec3& viewpoint,
                              const FeatureCloudOptions& o) {
  FeatureCloud fc;
  fc.points = solvers::VoxelDownsample(points, o.voxel_m);
  if (fc.points.cols() < 3) return fc;
  const solvers::KdTree tree(fc.points);
  fc.normals =
      solvers::EstimateNormals(fc.points, tree, o.normal_neighbours, viewpoint, nullptr, o.threads);
  solvers::FpfhOptions fo;
  fo.radius_m = o.fpfh_radius_m;
  fo.threads = o.threads;
  fc.features = solvers::ComputeFpfh(fc.points, fc.normals, fo);
  return fc;
}

solvers::Correspondences MatchClouds(const FeatureCloud& source, const FeatureCloud& target,
                                     int min_mutual, int threads) {
  if (source.points.cols() == 0 || target.points.cols() == 0) return {};
  solvers::Correspondences c =
      solvers::MatchFeatures(source.features, target.features, true, threads);
  if (c.size() < static_cast<std::size_t>(min_mutual))
    c = solvers::MatchFeatures(source.features, target.features, false, threads);
  return c;
}

InitResult RansacInitialise(const Prepared& prep, const CalibrationProblem& problem,
                            const CalibrationOptions& o) {
  InitResult out;
  const double r0 = problem.nominal_tilt.radius();
  const geometry::Plane nominal = problem.nominal_mirror.plane().Canonical();
  const Mat4 H_nominal = geometry::ReflectionMatrix(nominal);

  // Virtual points in B (v_B = H_S v), all tilts stacked.
  const Points3 v_B = StackVirtual(prep, r0, Mat4::Identity());
  // Features of the pre-reflected virtual cloud; its normals face the virtual sensor, i.e. the
  // reflection of the (zero-tilt) optical centre.
  const Vec3 virtual_sensor = geometry::Reflect(nominal, Vec3::Zero());
  const RansacInitOptions& ri = o.ransac;
  const FeatureCloudOptions fo{ri.fpfh_voxel_m, ri.fpfh_radius_m, o.select.normal_neighbours,
                               o.threads};
  FeatureCloud src = MakeFeatureCloud(Apply(H_nominal, v_B), virtual_sensor, fo);
  const FeatureCloud tgt = MakeFeatureCloud(prep.target(), Vec3::Zero(), fo);
  const solvers::Correspondences matches = MatchClouds(src, tgt, ri.min_mutual_matches, o.threads);
  if (matches.size() < 3) {
    std::ostringstream os;
    os << "only " << matches.size() << " feature matches between the virtual and direct clouds";
    out.message = os.str();
    return out;
  }
  // Undo the pre-reflection: the hypotheses pair virtual points with real ones.
  const Points3 src_virtual = Apply(H_nominal, src.points);
  solvers::ReflectionRansacOptions ro;
  ro.seed = o.seed;
  ro.max_iterations = ri.iterations;
  ro.inlier_threshold_m = ri.inlier_m;
  ro.prior = nominal;
  ro.max_normal_deviation_rad = ri.max_displacement_rad;
  ro.max_offset_deviation_m = ri.max_shift_m;
  const solvers::ReflectionRansacResult rr =
      solvers::ReflectionRansac(src_virtual, tgt.points, matches, ro);
  if (!rr.success) {
    out.message = "reflection RANSAC: " + rr.failure_reason;
    return out;
  }
  out.ok = true;
  out.plane = rr.plane;
  out.inliers = rr.inlier_count;
  std::ostringstream os;
  os << "RANSAC: " << matches.size() << " feature matches (" << src.points.cols() << " virtual, "
     << tgt.points.cols() << " direct feature points), " << rr.inlier_count << " inliers, n "
     << rr.plane.n.transpose() << ", d " << rr.plane.d;
  Log(LogLevel::kDebug, os.str());
  return out;
}

}  // namespace mirrorcal::calib::internal
