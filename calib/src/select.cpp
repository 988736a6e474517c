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

// Keeps the columns whose neighbourhood is a surface: point-to-plane residuals are only
// meaningful there, and the normals at edges and corners (which mix two faces) bias the fit.
void KeepSurfacePoints(Points3* points, Points3* normals, const std::vector<double>& spread,
                double max_spread) {
  Eigen::Index m = 0;
  for (Eigen::Index i = 0; i < points->cols(); ++i) {
    if (!(spread[i] <= max_spread) || !normals->col(i).allFinite()) continue;
    points->col(m) = points->col(i);
    normals->col(m) = normals->col(i);
    ++m;
  }
  points->conservativeResize(3, m);
  normals->conservativeResize(3, m);
}

Points3 Gather(const Points3& P, const std::vector<int>& idx) {
  Points3 out(3, idx.size());
  for (std::size_t j = 0; j < idx.size(); ++j) out.col(j) = P.col(idx[j]);
  return out;
}

// Subsamples the floor and the structure above it (robot, boxes) separately: the floor fixes
// only the mirror's tilt about its horizontal axis, while the mirror's offset and its rotation
// about the vertical come from the far fewer structure points, which are all kept (up to
// max_structure). `heights` are the points' heights above the floor (metres).
Points3 SubsampleFloorAndStructure(const Points3& points, const std::vector<double>& heights,
                                   double floor_band_m, Eigen::Index max_floor,
                                   Eigen::Index max_structure) {
  std::vector<int> floor, structure;
  for (Eigen::Index i = 0; i < points.cols(); ++i)
    (std::abs(heights[i]) < floor_band_m ? floor : structure).push_back(static_cast<int>(i));
  const Points3 f = solvers::StrideSubsample(Gather(points, floor), max_floor);
  const Points3 st = solvers::StrideSubsample(Gather(points, structure), max_structure);
  Points3 out(3, f.cols() + st.cols());
  out << f, st;
  return out;
}

// Normals of `points` on a fixed metric scale, computed against a voxel-decimated copy of the
// full cloud they were subsampled from (the normal of a neighbourhood does not need every
// sample, and k nearest neighbours of the full-density structure would span only the noise).
// Oriented toward the origin of the cloud's frame (the sensor).
Points3 SurfaceNormals(const Points3& points, const Points3& full, const CalibrationOptions& o,
                       std::vector<double>* spread) {
  // A few hundred thousand samples fill the reference voxels as well as all of them (at 2 m a
  // full-resolution scan samples every ~2 mm; the voxels are ~8 mm).
  const Points3 reference =
      solvers::VoxelDownsample(solvers::StrideSubsample(full, 250000), o.normal_radius_m / 3.0);
  const solvers::KdTree tree(reference);
  return solvers::EstimateNormalsRadius(points, tree, o.normal_radius_m, 24, Vec3::Zero(), spread,
                                        o.threads);
}

// The samples of a cloud the estimators use: floor and structure subsampled separately, normals
// on the metric scale, edges and clutter dropped.
void SurfaceSamples(const Points3& full, const std::vector<double>& heights, Eigen::Index max_floor,
                    Eigen::Index max_structure, const CalibrationOptions& o, Points3* points,
                    Points3* normals) {
  *points = SubsampleFloorAndStructure(full, heights, o.floor_band_m, max_floor, max_structure);
  if (points->cols() < 3) {
    points->resize(3, 0);
    normals->resize(3, 0);
    return;
  }
  std::vector<double> spread;
  *normals = SurfaceNormals(*points, full, o, &spread);
  KeepSurfacePoints(points, normals, spread, o.max_normal_spread_m);
}

Source MakeSource(const Points3& points, const std::vector<double>& heights, double tilt,
                  bool via_mirror, const CalibrationOptions& o) {
  Source s;
  s.tilt_rad = tilt;
  s.via_mirror = via_mirror;
  SurfaceSamples(points, heights, o.max_source_points, o.max_structure_points, o, &s.points,
                 &s.normals);
  return s;
}

}  // namespace

Prepared Prepare(const CalibrationProblem& problem, const CalibrationOptions& o,
                 const State* estimate) {
  Prepared prep;
  prep.threads = o.threads;
  const double r0 = estimate ? estimate->r : problem.nominal_tilt.radius();
  const Mat4 H_nominal = geometry::ReflectionMatrix(problem.nominal_mirror.plane());
  // Heights of virtual points for the floor/structure split: with the current estimate when
  // there is one (mm-accurate after ICP), else with the nominal mirror.
  const Mat4 H_height = estimate ? geometry::ReflectionMatrix(estimate->plane) : H_nominal;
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
    const Points3 kept = Gather(D, keep);
    std::vector<double> h(kept.cols());
    for (Eigen::Index i = 0; i < kept.cols(); ++i) h[i] = height(kept.col(i));
    SurfaceSamples(kept, h, o.max_target_points, 2 * o.max_structure_points, o, &prep.target,
                   &prep.target_normals);
    prep.counts.target = static_cast<int>(prep.target.cols());
    prep.tree = std::make_unique<solvers::KdTree>(prep.target);
    prep.surfaces.resize(prep.target.cols());
    for (Eigen::Index i = 0; i < prep.target.cols(); ++i)
      prep.surfaces[i] = LocalSurface{prep.target.col(i), prep.target_normals.col(i)};
  }

  // Stage 1: a point seen at tilt theta is virtual when the ray from the tilted optical centre
  // to it crosses the nominal mirror rectangle before reaching it. Rays within split_margin_m of
  // the rectangle's edges are ambiguous under a displaced mirror and dropped.
  for (const auto& scan : problem.reflection_scans) {
    const Mat4 T_base_tilted = geometry::TiltTransform(scan.tilt_rad, r0);
    const Vec3 C = T_base_tilted.topRightCorner<3, 1>();
    std::vector<int> virt, direct;
    std::vector<double> h_virt, h_direct;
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
        if (!robot_only || height(X) >= o.robot_height_threshold_m) {
          direct.push_back(static_cast<int>(i));
          h_direct.push_back(height(X));
        }
        continue;
      }
      const auto inner = problem.nominal_mirror.IntersectRay(C, dir, -o.split_margin_m);
      if (!inner || *inner >= len) {
        ++prep.counts.ambiguous;
        continue;
      }
      // Stage 2 (robot-only): height of the point pre-reflected with the nominal mirror.
      if (robot_only && height(Apply(H_height, X)) < o.robot_height_threshold_m) continue;
      virt.push_back(static_cast<int>(i));
      h_virt.push_back(height(Apply(H_height, X)));
    }
    prep.counts.virtual_raw += static_cast<int>(virt.size());
    prep.counts.tilted_direct_raw += static_cast<int>(direct.size());
    Source vs = MakeSource(Gather(scan.points_tilted, virt), h_virt, scan.tilt_rad, true, o);
    prep.counts.virtual_selected += static_cast<int>(vs.points.cols());
    prep.sources.push_back(std::move(vs));
    if (o.use_direct_in_tilted && o.method == Method::kConstrained) {
      Source ds = MakeSource(Gather(scan.points_tilted, direct), h_direct, scan.tilt_rad, false, o);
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

Points3 StackVirtual(const Prepared& prep, double r, const Mat4& T_left, Points3* normals) {
  Eigen::Index total = 0;
  for (const auto& s : prep.sources) total += s.via_mirror ? s.points.cols() : 0;
  Points3 P(3, total);
  if (normals) normals->resize(3, total);
  Eigen::Index at = 0;
  for (const auto& s : prep.sources) {
    if (!s.via_mirror) continue;
    const Mat4 T = T_left * geometry::TiltTransform(s.tilt_rad, r);
    P.middleCols(at, s.points.cols()) = Apply(T, s.points);
    if (normals) normals->middleCols(at, s.points.cols()) = T.topLeftCorner<3, 3>() * s.normals;
    at += s.points.cols();
  }
  return P;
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
        solvers::Associate(X, N, *prep.tree, prep.target_normals, gate_m, max_normal_angle_rad,
                           prep.threads);
    for (Eigen::Index i = 0; i < X.cols(); ++i) {
      // Only surfaces the direct sensor (at the origin of B) sees at a non-grazing angle can be
      // in the target. Faces seen only through the mirror (e.g. box sides facing it) otherwise
      // pair with the nearest edge of the direct view and pull the mirror one way.
      const Vec3 x = X.col(i), nx = N.col(i);
      if (nx.allFinite() && nx.dot(-x) < std::sin(kMinDirectViewAngleRad) * x.norm()) continue;
      if (s.via_mirror) ++tv;
      if (match[i] < 0) continue;
      if (s.via_mirror) ++mv;
      pairs.push_back(Pair{static_cast<int>(k), s.points.col(i), match[i]});
    }
  }
  if (matched_virtual) *matched_virtual = mv;
  if (total_virtual) *total_virtual = tv;
  return pairs;
}

double Residual(const Prepared& prep, const Pair& pair, const State& state) {
  const Vec3 x = Apply(SourceToReal(prep.sources[pair.source], state), pair.p);
  return prep.surfaces[pair.target].Residual(x.data());
}

}  // namespace mirrorcal::calib::internal
