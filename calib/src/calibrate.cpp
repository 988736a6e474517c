#include "mirrorcal/calib/calibrate.hpp"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <optional>
#include <chrono>
#include <cmath>
#include <sstream>

#include "gates.hpp"
#include "internal.hpp"
#include "joint_refinement.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/glass.hpp"
#include "mirrorcal/solvers/cloud.hpp"
#include "mirrorcal/solvers/projective_index.hpp"
#include "start_search.hpp"

namespace mirrorcal::calib {

namespace {

// A second-surface mirror's correction is re-applied when the estimate's normal has turned by
// more than this from the one the points were corrected at (radians): SecondSurfaceOffset
// changes by about 2 t / (n cos_t) per radian of the normal, 5 um per 1e-3 rad for 4 mm glass.
constexpr double kGlassReapplyRad = 1e-3;

double AngleBetween(const Vec3& a, const Vec3& b) {
  return std::atan2(a.cross(b).norm(), std::abs(a.dot(b)));
}

}  // namespace

using geometry::Termination;
using internal::Prepared;
using internal::StageTimer;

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

std::string CalibrationProblem::Validate(bool robot_only) const {
  if (!std::isfinite(floor_z_base_m))
    return "floor_z_base_m: must be finite (metres; the floor is the plane z_B = floor_z_base_m, "
           "the cell's sensor height)";
  if (!(floor_normal_base.allFinite() && std::abs(floor_normal_base.norm() - 1.0) < 1e-9))
    return "floor_normal_base: must be a unit vector (the floor's upward normal in B)";
  if (robot_only && std::isnan(height_threshold_m))
    return "height_threshold_m: required by the robot-only selection (metres above the floor; "
           "the cell's height threshold, datasets::CellConfig::HeightThreshold())";
  if (!std::isnan(height_threshold_m) && !(std::isfinite(height_threshold_m) && height_threshold_m > 0.0))
    return "height_threshold_m: must be finite and > 0 (metres above the floor)";
  if (!(range_noise_exponent >= 0.0 && range_noise_exponent <= 4.0))
    return "range_noise_exponent: must be in [0, 4] (sigma ~ L^p: 2 quadratic, 1 linear)";
  return "";
}

EncoderOffsetEstimate EstimateEncoderOffset(const CalibrationProblem& problem) {
  ThrowIfInvalid(problem.Validate(), "<input>");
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
    if (nn.dot(problem.floor_normal_base) < 0.0) nn = -nn;  // toward the sensor
    *mean = m;
    *normal = nn;
    *spread_x2 = sx2;
    *count = n;
    return true;
  };
  Vec3 mean, normal;
  double sx2 = 0.0;
  int n = 0;
  if (!fit([&](const Vec3& p) { return std::abs(problem.HeightAboveFloor(p)) < 0.05; }, &mean,
           &normal, &sx2, &n)) {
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
  const Vec3& nb = problem.floor_normal_base;
  if (std::hypot(nb.x(), nb.z()) < 0.1) {
    out.ok = false;
    out.message = "the floor normal is (nearly) along the tilt axis y_B: the floor cannot show "
                  "the encoder offset";
    return out;
  }
  // Straight down: atan2(-0, 1) = -0, so the difference is the fitted angle bit for bit.
  out.offset_rad = std::atan2(-normal.x(), -normal.z()) - std::atan2(-nb.x(), -nb.z());
  out.std_rad = sx2 > 0.0 ? sigma / std::sqrt(sx2) : INFINITY;
  return out;
}

CalibrationSummary Calibrate(const CalibrationProblem& problem_in,
                             const CalibrationOptions& options) {
  ThrowIfInvalid(options.Validate(), "<options>");
  ThrowIfInvalid(problem_in.Validate(options.method == Method::kRigid ||
                                      options.selection == PointSelection::kRobotOnly),
                 "<input>");
  // Stage 7's weights follow the sensor unless the options say otherwise.
  CalibrationOptions o = options;
  if (!o.dense.weight_range_exponent)
    o.dense.weight_range_exponent = problem_in.range_noise_exponent;
  const auto t0 = std::chrono::steady_clock::now();
  CalibrationSummary out;
  out.method = o.method;
  out.weight_range_exponent = *o.dense.weight_range_exponent;
  out.selection = o.method == Method::kRigid ? PointSelection::kRobotOnly : o.selection;
  auto finish = [&](CalibrationSummary s) {
    s.H_real_virtual = geometry::ReflectionMatrix(s.plane);
    s.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    return s;
  };
  // With an encoder offset delta the direct scan is really at tilt delta and every reflection
  // scan at theta_i + delta: correct the inputs once, then calibrate in the true base frame.
  CalibrationProblem corrected;
  const CalibrationProblem* problem_ptr = &problem_in;
  if (o.estimate_encoder_offset && !problem_in.reflection_scans.empty()) {
    const EncoderOffsetEstimate enc = EstimateEncoderOffset(problem_in);
    if (!enc.ok) {
      out.plane = problem_in.nominal_mirror.plane().Canonical();
      out.initial_plane = out.plane;
      out.tilt_radius_m = problem_in.nominal_tilt.radius();
      return finish(internal::Fail(out, Termination::kNoData, "encoder offset: " + enc.message));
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
  // A second-surface mirror: the virtual points corrected for the nominal glass, first at the
  // nominal normal, again at the start search's and after the rounds at the estimate's when it
  // turned by more than kGlassReapplyRad (each correction from the uncorrected points).
  const CalibrationProblem& uncorrected = *problem_ptr;
  const bool glass = uncorrected.mirror_glass.enabled();
  CalibrationProblem glass_corrected;
  Vec3 glass_normal = uncorrected.nominal_mirror.normal;
  if (glass) {
    StageTimer t("glass correction");
    glass_corrected = uncorrected;
    internal::CorrectForGlass(uncorrected, uncorrected.mirror_glass, glass_normal,
                              &glass_corrected);
    problem_ptr = &glass_corrected;
  }
  out.mirror_glass = uncorrected.mirror_glass;
  const CalibrationProblem& problem = *problem_ptr;
  out.plane = problem.nominal_mirror.plane().Canonical();
  out.initial_plane = out.plane;
  out.tilt_radius_m = problem.nominal_tilt.radius();

  if (problem.reflection_scans.empty())
    return finish(internal::Fail(out, Termination::kNoData, "no reflection scan given"));
  const Points3& D = problem.direct_points_base;
  bool any_finite = false;
  for (Eigen::Index i = 0; i < D.cols() && !any_finite; ++i) any_finite = D.col(i).allFinite();
  if (!any_finite)
    return finish(internal::Fail(out, Termination::kNoData, "the direct scan has no valid point"));

  // Stages 1-2. The paper's method selects the robot by a height threshold in both views.
  CalibrationOptions eff = o;
  eff.selection = out.selection;
  // Coarse pass for the initialisation and the start search (the constrained method).
  CalibrationOptions coarse = eff;
  if (o.method == Method::kConstrained) {
    // The robot-only choice applies to the joint solve, whose selection uses the start search's
    // estimate: with a mirror displaced by degrees, heights pre-reflected with the nominal
    // mirror are off by decimetres and a height threshold would select the wrong points.
    coarse.selection = PointSelection::kStaticSurfaces;
    coarse.select.max_target_points /= o.select.coarse_budget_divisor;
    coarse.select.max_source_points /= o.select.coarse_budget_divisor;
    coarse.select.max_structure_points /= o.select.coarse_budget_divisor;
  }
  internal::Scene scene;
  {
    StageTimer t("split");
    scene = internal::SplitScans(problem, eff);
  }
  if (o.method == Method::kRigid) {
    // The paper's method selects and samples its robot clouds itself (rigid.cpp).
    StageTimer timer("rigid");
    internal::CalibrateRigid(scene, problem, eff, &out);
    return finish(internal::ApplyResultGates(std::move(out), o.gates));
  }
  Prepared prep;
  {
    StageTimer timer("select");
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
  const int min_overlap = o.gates.min_overlap_points;
  if (prep.counts.target < min_overlap) {
    std::ostringstream os;
    os << "the direct scan keeps only " << prep.counts.target << " points after selection";
    return finish(internal::Fail(out, Termination::kNoOverlap, os.str()));
  }
  if (prep.counts.virtual_selected < min_overlap) {
    std::ostringstream os;
    os << "only " << prep.counts.virtual_selected
       << " points seen through the mirror after selection (need " << min_overlap
       << "): is the mirror covered, or the tilt wrong?";
    return finish(internal::Fail(out, Termination::kNoOverlap, os.str()));
  }

  {
    // Stage 3: RANSAC (or the nominal plane).
    if (o.ransac.enabled) {
      StageTimer timer("RANSAC initialisation");
      const internal::InitResult init = internal::RansacInitialise(prep, problem, o);
      if (!init.ok)
        return finish(internal::Fail(out, Termination::kInitialisationFailed, init.message));
      out.initial_plane = init.plane;
      out.ransac_inliers = init.inliers;
    }
    // Stage 4: the start search and the structure gate.
    const internal::StartSearchResult start =
        internal::SearchStart(prep, problem, out.initial_plane, o);
    out.icp_iterations = start.icp_iterations;
    if (!start.ok)
      return finish(internal::Fail(out, start.termination, "ICP refinement: " + start.message));
    out.structure_support = start.structure > 0 ? double(start.support) / start.structure : 0.0;
    if (const auto gate = internal::CheckStructureSupport(start.support, start.structure, o.gates))
      return finish(internal::Fail(out, gate->termination, gate->reason));
    // Stages 5-6: the joint refinement.
    // Kept only for a glass, whose re-correction after the rounds solves them again from here.
    std::optional<CalibrationSummary> before_rounds;
    if (glass) before_rounds = out;
    // The split of glass-corrected points; the direct scan's samples and index do not depend on
    // the virtual points, so the scene's are kept.
    auto resplit = [&](const CalibrationProblem& glass_problem) {
      internal::Scene s = internal::SplitScans(glass_problem, eff);
      for (int k = 0; k < 2; ++k) s.target[k] = scene.target[k];
      s.direct_index = scene.direct_index;
      return s;
    };
    auto reapply_glass = [&](const Vec3& n) {
      if (!glass || AngleBetween(n, glass_normal) <= kGlassReapplyRad) return false;
      std::ostringstream os;
      os << "glass: re-correcting at a normal " << AngleBetween(n, glass_normal) * 180.0 / M_PI
         << " deg from the last";
      Log(LogLevel::kDebug, os.str());
      StageTimer t("glass correction and split");
      glass_normal = n;
      internal::CorrectForGlass(uncorrected, uncorrected.mirror_glass, glass_normal,
                                &glass_corrected);
      scene = resplit(problem);
      return true;
    };
    reapply_glass(start.plane.n);
    Vec3 covariance_normal = Vec3::Zero();
    internal::RefineJoint(scene, problem, start.plane, o, &out, &covariance_normal);
    if (out.success && reapply_glass(out.plane.n)) {
      CalibrationSummary again = *before_rounds;
      internal::RefineJoint(scene, problem, out.plane, o, &again, &covariance_normal);
      out = std::move(again);
    }
    // The datasheet's thickness tolerance, propagated. The data do not pin the thickness: its
    // column in the residuals is nearly the offset's along the floor (a floor seen in a
    // near-vertical mirror pins d only through n_z, and the minimum slides with the thickness;
    // the slid minimum's pairs agree with it: docs/accuracy.md, "The glass, known"). So the
    // estimate keeps the datasheet's thickness t0 and the covariance gets the thickness's
    // share. The response x(t) of the estimate x = (n, d, r) is measured, not linearised at
    // fixed pairs (the slide is a change of pairs, which a fixed-pair derivative misses): the
    // joint refinement (stages 5-7) re-run from the start search's plane on the points
    // corrected for t0 - tol and for t0 + tol, s_-+ = (x(t0 -+ tol) - x(t0)) / (-+tol). It is
    // not linear (4.2 mm datasheet over 4 mm glass, grid scenes 1-4: d's slope towards 4.0
    // mm -9.1, -8.4, +3.0, -7.6 mm/mm, towards 4.4 mm +2.0, +2.9, -3.5, +0.7), so each side
    // keeps its own slope: the truth lies on one side, unknown, and with t uniform over the band
    // (GUM's rectangular reading of a +- tolerance, sigma_t = tol / sqrt(3)) the second moment
    // of x(t) - x(t0) on a side is sigma_t^2 s s^T for that side's s; their sum covers either:
    //   C += sigma_t^2 (s_- s_-^T + s_+ s_+^T)
    // (conservative by up to sqrt(2) in std where the response is linear).
    const double thickness_std = uncorrected.mirror_glass.ThicknessStd();
    if (out.success && glass && thickness_std > 0.0) {
      StageTimer t("glass thickness sensitivity");
      const double tol = uncorrected.mirror_glass.ThicknessTolerance();
      auto slope = [&](double dt, Eigen::Matrix<double, 5, 1>* s_out) {
        geometry::MirrorGlass moved = uncorrected.mirror_glass;
        moved.thickness_m += dt;
        if (!moved.enabled()) return false;
        CalibrationProblem probe_problem = uncorrected;
        internal::CorrectForGlass(uncorrected, moved, glass_normal, &probe_problem);
        internal::Scene probe_scene = resplit(probe_problem);
        CalibrationOptions probe_o = o;
        probe_o.misfit.enabled = false;  // only the estimate is wanted
        CalibrationSummary probe = *before_rounds;
        internal::RefineJoint(probe_scene, probe_problem, start.plane, probe_o, &probe);
        std::ostringstream os;
        os << "glass: thickness " << moved.thickness_m * 1e3 << " mm: ";
        if (!probe.success) {
          os << "failed (" << probe.failure_reason << ")";
          Log(LogLevel::kDebug, os.str());
          return false;
        }
        const double dr = out.radius_estimated && probe.radius_estimated
                              ? probe.tilt_radius_m - out.tilt_radius_m
                              : 0.0;
        // Both planes canonical (d >= 0), so their difference is the ambient one.
        s_out->head<3>() = (probe.plane.n - out.plane.n) / dt;
        (*s_out)(3) = (probe.plane.d - out.plane.d) / dt;
        (*s_out)(4) = dr / dt;
        os << "d " << (*s_out)(3) << " mm/mm, the normal "
           << s_out->head<3>().norm() * 1e-3 * kRadToDeg << " deg/mm, r " << (*s_out)(4)
           << " mm/mm; residual median " << probe.residual_median_m * 1e3 << " mm (t0: "
           << out.residual_median_m * 1e3 << " mm)";
        Log(LogLevel::kDebug, os.str());
        return true;
      };
      Eigen::Matrix<double, 5, 1> s_minus, s_plus;
      if (slope(-tol, &s_minus) && slope(tol, &s_plus)) {
        // Recorded: the side that moves d more.
        out.glass_thickness_sensitivity =
            std::abs(s_plus(3)) >= std::abs(s_minus(3)) ? s_plus : s_minus;
        out.glass_thickness_std_m = thickness_std;
        const double var = thickness_std * thickness_std;
        // The tangent form in covariance_tangent's coordinates: the basis at the state's normal
        // before canonicalisation, whose sign (that of its d) the tangent's d shares.
        const double sign = covariance_normal.dot(out.plane.n) < 0.0 ? -1.0 : 1.0;
        const Eigen::Matrix<double, 3, 2> B = internal::NormalTangentBasis(covariance_normal);
        for (const Eigen::Matrix<double, 5, 1>* s : {&s_minus, &s_plus}) {
          out.covariance += var * (*s) * s->transpose();
          Eigen::Vector4d st;
          st << sign * (B.transpose() * s->head<3>()), sign * (*s)(3), (*s)(4);
          out.covariance_tangent += var * st * st.transpose();
        }
        out.normal_std_rad =
            std::sqrt(out.covariance_tangent(0, 0) + out.covariance_tangent(1, 1));
        out.offset_std_m = std::sqrt(out.covariance_tangent(2, 2));
        if (out.radius_estimated) out.radius_std_m = std::sqrt(out.covariance_tangent(3, 3));
      } else {
        Log(LogLevel::kWarning,
            "glass: the thickness sensitivity could not be measured (a re-run at the "
            "tolerance's edge failed): the covariance does not include the thickness tolerance");
      }
    }
    if (out.success) {
      // The free-space gate on the estimate: every k-th virtual point (about 20 k in all)
      // mapped to real space, judged along the direct rays.
      StageTimer timer("free-space gate");
      const internal::FreeSpaceCounts fs = internal::FreeSpaceOfPlane(
          scene, problem, out.plane, out.tilt_radius_m, o.gates.free_space_gate_m, o.threads);
      out.free_space_contradiction = fs.contradiction();
      out.free_space_judged = fs.consistent + fs.in_front;
      std::ostringstream os;
      os << "free space: " << fs.consistent << " consistent, " << fs.in_front << " in front, "
         << fs.behind << " behind, " << fs.at_hole << " at a hole of the direct scan, "
         << fs.at_edge << " of those in front only within the margin along their own ray";
      Log(LogLevel::kDebug, os.str());
      // The model check's free-space statistic: the share of the judged virtual points in
      // front of the direct surface. The pair statistics see only the pairs stage 7 kept; a
      // minimum that moved to absorb a departure keeps the pairs that agree with it and drops
      // the structure that does not, which is left in space the direct scan saw empty (4 mm
      // glass unknown to the cell, grid scenes 5 and 6: 54 and 62 mm off, every pair statistic
      // quiet). No std (the judged points are not a sample of independent errors: a wrong
      // minimum moves whole surfaces), so it is judged against a limit, not a z:
      // MisfitOptions::max_free_space_in_front_percent (docs/accuracy.md, "Model misfit").
      if (out.misfit.computed) {
        const MisfitOptions& mo = o.misfit;
        MisfitTerm term;
        term.name = "free_space_in_front";
        term.unit = "%";
        term.value = 100.0 * fs.contradiction_along_rays();
        term.tested = std::find(mo.tested.begin(), mo.tested.end(), term.name) != mo.tested.end();
        out.misfit.terms.push_back(term);
        if (term.tested) {
          out.misfit.max_free_space_in_front_percent = mo.max_free_space_in_front_percent;
          if (term.value > mo.max_free_space_in_front_percent && !out.misfit.flagged) {
            out.misfit.flagged = true;
            out.misfit.flagged_term = term.name;
            out.misfit.flagged_z = 0.0;
            std::ostringstream warn;
            warn << "model misfit: " << term.value << " % of the "
                 << fs.consistent + fs.in_front - fs.at_edge
                 << " judged virtual points lie in space the direct scan saw empty (limit "
                 << mo.max_free_space_in_front_percent
                 << " %): the minimum left structure behind, the estimate and its reported "
                    "standard deviations do not hold";
            Log(LogLevel::kWarning, warn.str());
          }
        }
      }
      if (const auto gate = internal::CheckFreeSpace(fs, o.gates))
        out = internal::Fail(out, gate->termination, gate->reason);
    }
  }
  // The same acceptance gates for both methods.
  return finish(internal::ApplyResultGates(std::move(out), o.gates));
}

}  // namespace mirrorcal::calib
