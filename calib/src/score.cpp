#include "mirrorcal/calib/score.hpp"

#include <cmath>
#include <sstream>

#include "gates.hpp"
#include "internal.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/glass.hpp"
#include "mirrorcal/geometry/mirror.hpp"
#include "mirrorcal/geometry/tilt.hpp"
#include "mirrorcal/solvers/cloud.hpp"
#include "mirrorcal/solvers/reflection_icp.hpp"

namespace mirrorcal::calib {

std::string ScoreOptions::Validate() const {
  if (!(gate_m > 0.0 && std::isfinite(gate_m))) return "gate_m: must be finite and > 0";
  if (!(support_radius_m > 0.0 && std::isfinite(support_radius_m)))
    return "support_radius_m: must be finite and > 0";
  if (step_rounds < 1 || step_rounds > 20) return "step_rounds: must be in [1, 20]";
  return "";
}

geometry::MirrorRectangle RectangleOnPlane(const geometry::MirrorRectangle& nominal,
                                           const geometry::Plane& plane) {
  geometry::MirrorRectangle out = nominal;
  Vec3 n = plane.n.normalized();
  double d = plane.d;
  if (n.dot(nominal.normal) < 0.0) n = -n, d = -d;
  const Mat3 R = Eigen::Quaterniond::FromTwoVectors(nominal.normal, n).toRotationMatrix();
  out.normal = n;
  out.u = (R * nominal.u - (R * nominal.u).dot(n) * n).normalized();
  out.center = nominal.center - (n.dot(nominal.center) + d) * n;
  return out;
}

namespace internal {

void CorrectForGlass(const CalibrationProblem& raw, const geometry::MirrorGlass& glass,
                     const Vec3& normal_base, CalibrationProblem* out) {
  const double r0 = raw.nominal_tilt.radius();
  for (std::size_t k = 0; k < raw.reflection_scans.size(); ++k) {
    const CalibrationProblem::TiltedScan& in = raw.reflection_scans[k];
    Points3& P = out->reflection_scans[k].points_tilted;
    const Mat4 T = geometry::TiltTransform(in.tilt_rad, r0);
    const Vec3 n_tilted = T.topLeftCorner<3, 3>().transpose() * normal_base;
    const geometry::RayClassifier classify(raw.nominal_mirror, T.topRightCorner<3, 1>());
    for (Eigen::Index i = 0; i < in.points_tilted.cols(); ++i) {
      const Vec3 p = in.points_tilted.col(i);
      if (!p.allFinite() || classify(Apply(T, p)) != geometry::RayPath::kViaMirror) continue;
      P.col(i) = geometry::CorrectSecondSurface(Vec3::Zero(), p, n_tilted, glass);
    }
  }
}

CalibrationProblem ProblemUnderCalibration(const CalibrationProblem& problem_in,
                                           const geometry::Plane& plane, double radius_m) {
  ThrowIfInvalid(problem_in.Validate(), "<input>");
  if (!std::isfinite(radius_m) || !plane.n.allFinite() || !std::isfinite(plane.d))
    throw InputError("<input>", "calibration", "plane and radius must be finite");
  CalibrationProblem problem = problem_in;
  problem.nominal_mirror = RectangleOnPlane(problem_in.nominal_mirror, plane);
  problem.nominal_tilt.axis_point = Vec3(0.0, 0.0, -radius_m);
  // A second-surface mirror: the returns through the glass corrected at the calibrated normal,
  // as Calibrate matched them (the rays classified by the calibrated rectangle and radius).
  if (problem.mirror_glass.enabled())
    CorrectForGlass(problem, problem.mirror_glass, problem.nominal_mirror.normal, &problem);
  return problem;
}

}  // namespace internal

CalibrationScore ScoreCalibration(const CalibrationProblem& problem_in,
                                  const geometry::Plane& plane_in, double radius_m,
                                  const CalibrationOptions& o, const ScoreOptions& so) {
  ThrowIfInvalid(o.Validate(), "<options>");
  ThrowIfInvalid(so.Validate(), "<options>");
  const CalibrationProblem problem = internal::ProblemUnderCalibration(problem_in, plane_in, radius_m);
  internal::StageTimer timer("score");
  CalibrationScore out;
  if (problem.reflection_scans.empty()) {
    out.message = "no reflection scan";
    return out;
  }
  internal::Scene scene = internal::SplitScans(problem, o);
  const internal::State state{plane_in.Canonical(), radius_m};
  const internal::Prepared prep = internal::Prepare(scene, problem, o, &state);
  out.virtual_selected = prep.counts.virtual_selected;
  if (prep.counts.target < o.gates.min_overlap_points) {
    std::ostringstream os;
    os << "the direct scan keeps only " << prep.counts.target << " points after selection";
    out.message = os.str();
    return out;
  }
  if (prep.counts.virtual_selected < o.gates.min_overlap_points) {
    std::ostringstream os;
    os << "only " << prep.counts.virtual_selected << " points seen through the mirror (need "
       << o.gates.min_overlap_points << "): is the mirror covered, or the tilt wrong?";
    out.message = os.str();
    return out;
  }
  int matched = 0, total = 0;
  const std::vector<internal::Pair> pairs = internal::AssociateAll(
      prep, state, so.gate_m, o.nls.max_normal_angle_rad, &matched, &total);
  out.virtual_matched = matched;
  out.pairs = static_cast<int>(pairs.size());
  out.inlier_ratio = total > 0 ? double(matched) / total : 0.0;
  std::vector<double> res;
  res.reserve(pairs.size());
  for (const internal::Pair& p : pairs) res.push_back(std::abs(internal::Residual(prep, p, state)));
  const solvers::RobustStats stats = solvers::ComputeStats(res);
  out.residual_rms_m = stats.rms;
  out.residual_median_m = stats.median;
  out.residual_p95_m = stats.p95;

  // Structure support: as the start search's, over every selected virtual point.
  Points3 N;
  const Points3 P = internal::StackVirtual(prep, radius_m, Mat4::Identity(), &N);
  const Mat4 H = geometry::ReflectionMatrix(state.plane);
  const Points3 X = Apply(H, P);
  const Points3 NX = H.topLeftCorner<3, 3>() * N;
  const std::vector<int> match =
      solvers::Associate(X, NX, prep.tree(), prep.target_normals(), so.support_radius_m,
                         o.icp.max_normal_angle_rad, o.threads);
  for (Eigen::Index i = 0; i < X.cols(); ++i) {
    if (!(problem.HeightAboveFloor(X.col(i)) > o.select.floor_band_m)) continue;
    ++out.structure_points;
    out.structure_supported += match[i] >= 0;
  }
  out.structure_support =
      out.structure_points > 0 ? double(out.structure_supported) / out.structure_points : 0.0;
  if (so.free_space) {
    const internal::FreeSpaceCounts fs = internal::FreeSpaceOfPlane(
        scene, problem, state.plane, radius_m, o.gates.free_space_gate_m, o.threads);
    out.free_space_judged = fs.consistent + fs.in_front;
    out.free_space_contradiction = fs.contradiction();
    out.free_space_at_hole = fs.at_hole;
  }
  if (out.pairs < o.gates.min_overlap_points) {
    std::ostringstream os;
    os << "only " << out.pairs << " pairs within " << so.gate_m * 1e3
       << " mm of the direct surface (need " << o.gates.min_overlap_points << ")";
    out.message = os.str();
    return out;
  }
  out.ok = true;
  if (so.estimate_step) {
    internal::State st = state;
    std::vector<internal::Pair> step_pairs = pairs;
    for (int round = 0; round < so.step_rounds; ++round) {
      if (round > 0) {
        int m = 0, t = 0;
        step_pairs = internal::AssociateAll(prep, st, so.gate_m, o.nls.max_normal_angle_rad, &m, &t);
        if (static_cast<int>(step_pairs.size()) < o.gates.min_overlap_points) break;
      }
      const internal::NlsResult step =
          internal::SolveJoint(prep, step_pairs, st, /*estimate_radius=*/false, o.nls, o.threads);
      if (!step.usable) break;
      st = step.state;
      out.step_ok = true;
    }
    if (out.step_ok) {
      out.step_plane = st.plane.Canonical();
      out.step_normal_rad =
          std::acos(std::clamp(std::abs(out.step_plane.n.dot(state.plane.n)), 0.0, 1.0));
      out.step_offset_m = std::abs(out.step_plane.d - state.plane.d);
    }
  }
  return out;
}

}  // namespace mirrorcal::calib
