// Stages 1-2 of the calibration: split the tilted scans at the nominal mirror rectangle, select
// the points that constrain the mirror, downsample, estimate normals.
#include <cmath>

#include "internal.hpp"
#include "mirrorcal/solvers/cloud.hpp"
#include "mirrorcal/solvers/reflection_icp.hpp"

namespace mirrorcal::calib::internal {
namespace {

// The direct sensor loses returns below ~30 degrees grazing (docs/cell.md); surfaces seen
// flatter than this from the origin cannot be matched in the direct scan.
constexpr double kMinDirectViewAngleRad = 25.0 * M_PI / 180.0;

// Keeps the columns whose neighbourhood is planar: point-to-plane residuals are only meaningful
// there, and the normals at edges and corners (which mix two faces) bias the fit.
void KeepPlanar(Points3* points, Points3* normals, const std::vector<double>& planarity,
                double max_planarity) {
  Eigen::Index m = 0;
  for (Eigen::Index i = 0; i < points->cols(); ++i) {
    if (!(planarity[i] <= max_planarity) || !normals->col(i).allFinite()) continue;
    points->col(m) = points->col(i);
    normals->col(m) = normals->col(i);
    ++m;
  }
  points->conservativeResize(3, m);
  normals->conservativeResize(3, m);
}

Source MakeSource(const Points3& points, double tilt, bool via_mirror, const CalibrationOptions& o) {
  Source s;
  s.tilt_rad = tilt;
  s.via_mirror = via_mirror;
  s.points = solvers::VoxelRepresentatives(points, o.source_voxel_m);
  if (s.points.cols() >= 3) {
    const solvers::KdTree tree(s.points);
    std::vector<double> planarity;
    s.normals =
        solvers::EstimateNormals(s.points, tree, o.normal_neighbours, Vec3::Zero(), &planarity);
    KeepPlanar(&s.points, &s.normals, planarity, o.max_planarity);
  } else {
    s.points.resize(3, 0);
    s.normals.resize(3, 0);
  }
  return s;
}

Points3 Gather(const Points3& P, const std::vector<int>& idx) {
  Points3 out(3, idx.size());
  for (std::size_t j = 0; j < idx.size(); ++j) out.col(j) = P.col(idx[j]);
  return out;
}

}  // namespace

Prepared Prepare(const CalibrationProblem& problem, const CalibrationOptions& o) {
  Prepared prep;
  const double r0 = problem.nominal_tilt.radius();
  const Mat4 H_nominal = geometry::ReflectionMatrix(problem.nominal_mirror.plane());
  const bool robot_only = o.selection == PointSelection::kRobotOnly;
  auto height = [&](const Vec3& X_B) { return problem.floor_z_base_m - X_B.z(); };

  // Target: the direct scan, downsampled; robot-only keeps what rises above the threshold.
  {
    std::vector<int> keep;
    const Points3& D = problem.direct_points_base;
    for (Eigen::Index i = 0; i < D.cols(); ++i) {
      const Vec3 p = D.col(i);
      if (!p.allFinite() || p.norm() > o.max_range_m) continue;
      if (robot_only && height(p) < o.robot_height_threshold_m) continue;
      keep.push_back(static_cast<int>(i));
    }
    prep.target = solvers::VoxelRepresentatives(Gather(D, keep), o.target_voxel_m);
    if (prep.target.cols() >= 3) {
      const solvers::KdTree tree(prep.target);
      std::vector<double> planarity;
      prep.target_normals = solvers::EstimateNormals(prep.target, tree, o.normal_neighbours,
                                                     Vec3::Zero(), &planarity);
      KeepPlanar(&prep.target, &prep.target_normals, planarity, o.max_planarity);
    } else {
      prep.target.resize(3, 0);
      prep.target_normals.resize(3, 0);
    }
    prep.counts.target = static_cast<int>(prep.target.cols());
    prep.tree = std::make_unique<solvers::KdTree>(prep.target);
  }

  // Stage 1: a point seen at tilt theta is virtual when the ray from the tilted optical centre
  // to it crosses the nominal mirror rectangle before reaching it. Rays within split_margin_m of
  // the rectangle's edges are ambiguous under a displaced mirror and dropped.
  for (const auto& scan : problem.reflection_scans) {
    const Mat4 T_base_tilted = geometry::TiltTransform(scan.tilt_rad, r0);
    const Vec3 C = T_base_tilted.topRightCorner<3, 1>();
    std::vector<int> virt, direct;
    for (Eigen::Index i = 0; i < scan.points_tilted.cols(); ++i) {
      const Vec3 p = scan.points_tilted.col(i);
      if (!p.allFinite() || p.norm() > o.max_range_m) continue;
      const Vec3 X = Apply(T_base_tilted, p);
      const Vec3 ray = X - C;
      const double len = ray.norm();
      const Vec3 dir = ray / len;
      const auto outer = problem.nominal_mirror.IntersectRay(C, dir, o.split_margin_m);
      if (!outer || *outer >= len) {
        // Clear of the grown rectangle: seen directly.
        if (!robot_only || height(X) >= o.robot_height_threshold_m) direct.push_back(int(i));
        continue;
      }
      const auto inner = problem.nominal_mirror.IntersectRay(C, dir, -o.split_margin_m);
      if (!inner || *inner >= len) {
        ++prep.counts.ambiguous;
        continue;
      }
      // Stage 2 (robot-only): height of the point pre-reflected with the nominal mirror.
      if (robot_only && height(Apply(H_nominal, X)) < o.robot_height_threshold_m) continue;
      virt.push_back(static_cast<int>(i));
    }
    prep.counts.virtual_raw += static_cast<int>(virt.size());
    prep.counts.tilted_direct_raw += static_cast<int>(direct.size());
    Source vs = MakeSource(Gather(scan.points_tilted, virt), scan.tilt_rad, true, o);
    prep.counts.virtual_selected += static_cast<int>(vs.points.cols());
    prep.sources.push_back(std::move(vs));
    if (o.use_direct_in_tilted && o.method == Method::kConstrained) {
      Source ds = MakeSource(Gather(scan.points_tilted, direct), scan.tilt_rad, false, o);
      prep.counts.tilted_direct_selected += static_cast<int>(ds.points.cols());
      prep.sources.push_back(std::move(ds));
    }
  }
  return prep;
}

Mat4 SourceToReal(const Source& s, const State& state) {
  const Mat4 H_S = geometry::TiltTransform(s.tilt_rad, state.r);
  return s.via_mirror ? Mat4(geometry::ReflectionMatrix(state.plane) * H_S) : H_S;
}

std::vector<Pair> AssociateAll(const Prepared& prep, const State& state, double gate_m,
                               double max_normal_angle_rad, int* matched_virtual,
                               int* total_virtual) {
  std::vector<Pair> pairs;
  int mv = 0, tv = 0;
  for (std::size_t k = 0; k < prep.sources.size(); ++k) {
    const Source& s = prep.sources[k];
    const Mat4 T = SourceToReal(s, state);
    const Points3 X = Apply(T, s.points);
    const Points3 N = T.topLeftCorner<3, 3>() * s.normals;
    const std::vector<int> match =
        solvers::Associate(X, N, *prep.tree, prep.target_normals, gate_m, max_normal_angle_rad);
    for (Eigen::Index i = 0; i < X.cols(); ++i) {
      // Only surfaces the direct sensor (at the origin of B) sees at a non-grazing angle can be
      // in the target. Faces seen only through the mirror (e.g. box sides facing it) otherwise
      // pair with the nearest edge of the direct view and pull the mirror one way.
      const Vec3 x = X.col(i), nx = N.col(i);
      if (nx.allFinite() && nx.dot(-x) < std::sin(kMinDirectViewAngleRad) * x.norm()) continue;
      if (s.via_mirror) ++tv;
      if (match[i] < 0) continue;
      if (s.via_mirror) ++mv;
      pairs.push_back(Pair{static_cast<int>(k), s.points.col(i), prep.target.col(match[i]),
                           prep.target_normals.col(match[i])});
    }
  }
  if (matched_virtual) *matched_virtual = mv;
  if (total_virtual) *total_virtual = tv;
  return pairs;
}

double Residual(const Prepared& prep, const Pair& pair, const State& state) {
  const Mat4 T = SourceToReal(prep.sources[pair.source], state);
  return pair.nq.dot(Apply(T, pair.p) - pair.q);
}

}  // namespace mirrorcal::calib::internal
