#include "mirrorcal/calib/report.hpp"

#include <yaml-cpp/yaml.h>

#include <Eigen/Eigenvalues>

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>

#include "internal.hpp"
#include "yaml_number.hpp"
#include "mirrorcal/calib/score.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/tilt.hpp"
#include "mirrorcal/solvers/cloud.hpp"

namespace mirrorcal::calib {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// Median of |values| and their 95th percentile, mean and rms of the signed values.
void Stats(const std::vector<double>& signed_values, double* mean, double* rms, double* median_abs,
           double* p95_abs) {
  *mean = *rms = *median_abs = *p95_abs = 0.0;
  if (signed_values.empty()) return;
  double sum = 0.0;
  std::vector<double> a;
  a.reserve(signed_values.size());
  for (double v : signed_values) sum += v, a.push_back(std::abs(v));
  *mean = sum / signed_values.size();
  const solvers::RobustStats s = solvers::ComputeStats(a);
  *rms = s.rms;
  *median_abs = s.median;
  *p95_abs = s.p95;
}

}  // namespace

ReportCalibration LoadReportCalibration(const std::string& path) {
  ReportCalibration out;
  out.estimate = LoadCalibrationFile(path);  // throws naming the file and field
  const YAML::Node root = YAML::LoadFile(path);
  if (const YAML::Node solver = root["solver"]; solver && solver["termination"])
    out.termination = solver["termination"].as<std::string>("");
  if (const YAML::Node tilt = root["tilt_unit"]; tilt && tilt["radius_estimated"])
    out.radius_estimated = tilt["radius_estimated"].as<bool>(false);
  if (const YAML::Node q = root["quality"]; q && q.IsMap()) {
    out.has_quality = true;
    out.residual_rms_m = internal::FiniteNumber(q["residual_rms_mm"], path, "quality.residual_rms_mm") * 1e-3;
    out.residual_median_m =
        internal::FiniteNumber(q["residual_median_mm"], path, "quality.residual_median_mm") * 1e-3;
    out.residual_p95_m = internal::FiniteNumber(q["residual_p95_mm"], path, "quality.residual_p95_mm") * 1e-3;
    out.inliers = static_cast<int>(internal::FiniteNumber(q["inliers"], path, "quality.inliers"));
    out.inlier_ratio = internal::FiniteNumber(q["inlier_ratio"], path, "quality.inlier_ratio");
    if (q["structure_support"])
      out.structure_support = internal::FiniteNumber(q["structure_support"], path, "quality.structure_support");
  }
  const YAML::Node u = root["uncertainty"];
  if (!u || !u.IsMap()) return out;
  out.normal_std_rad = internal::FiniteNumber(u["normal_std_deg"], path, "uncertainty.normal_std_deg") * kDegToRad;
  out.offset_std_m = internal::FiniteNumber(u["offset_std_mm"], path, "uncertainty.offset_std_mm") * 1e-3;
  out.radius_std_m = internal::FiniteNumber(u["radius_std_mm"], path, "uncertainty.radius_std_mm") * 1e-3;
  const YAML::Node C = u["covariance"];
  if (!C) return out;
  const std::string field = "uncertainty.covariance";
  if (!C.IsSequence() || C.size() != 5) throw InputError(path, field, "must be a 5x5 matrix");
  for (int r = 0; r < 5; ++r) {
    if (!C[r].IsSequence() || C[r].size() != 5) throw InputError(path, field, "must be a 5x5 matrix");
    for (int c = 0; c < 5; ++c)
      out.covariance(r, c) = internal::FiniteNumber(C[r][c], path,
                                    field + "[" + std::to_string(r) + "][" + std::to_string(c) + "]");
  }
  const double scale = std::max(out.covariance.cwiseAbs().maxCoeff(), 1e-300);
  if ((out.covariance - out.covariance.transpose()).cwiseAbs().maxCoeff() > 1e-9 * scale)
    throw InputError(path, field, "must be symmetric");
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, 5, 5>> eig(out.covariance);
  if (eig.eigenvalues().minCoeff() < -1e-9 * scale)
    throw InputError(path, field, "must be positive semi-definite");
  out.has_covariance = true;
  return out;
}

std::string ReportOptions::Validate() const {
  if (!(gate_m > 0.0 && gate_m <= 1.0)) return "gate_m: must be in (0, 1] m";
  if (!(grid_step_m >= 0.005 && grid_step_m <= 1.0)) return "grid_step_m: must be in [0.005, 1] m";
  if (!(area_margin_m >= 0.0 && area_margin_m <= 5.0)) return "area_margin_m: must be in [0, 5] m";
  return "";
}

ResidualReport CalibrationResiduals(const CalibrationProblem& problem_in,
                                    const geometry::Plane& plane_in, double radius_m,
                                    const ReportOptions& ro, const CalibrationOptions& o) {
  ThrowIfInvalid(o.Validate(), "<options>");
  ThrowIfInvalid(ro.Validate(), "<options>");
  // As ScoreCalibration: split at the calibration's mirror, select under the calibration.
  const CalibrationProblem problem = internal::ProblemUnderCalibration(problem_in, plane_in, radius_m);
  ResidualReport out;
  out.tilts.resize(problem.reflection_scans.size());
  for (std::size_t k = 0; k < out.tilts.size(); ++k)
    out.tilts[k].tilt_rad = problem.reflection_scans[k].tilt_rad;
  if (problem.reflection_scans.empty()) {
    out.message = "no reflection scan";
    return out;
  }
  internal::Scene scene = internal::SplitScans(problem, o);
  const internal::State state{plane_in.Canonical(), radius_m};
  const internal::Prepared prep = internal::Prepare(scene, problem, o, &state);
  if (prep.counts.target < o.gates.min_overlap_points || prep.counts.virtual_selected == 0) {
    std::ostringstream os;
    os << "too few points to pair: " << prep.counts.target << " direct samples, "
       << prep.counts.virtual_selected << " virtual points after selection";
    out.message = os.str();
    return out;
  }
  // The sources carry their tilt; the report names the reflection scan.
  auto tilt_index = [&](double tilt) {
    for (std::size_t k = 0; k < problem.reflection_scans.size(); ++k)
      if (problem.reflection_scans[k].tilt_rad == tilt) return static_cast<int>(k);
    return -1;
  };
  std::vector<int> source_tilt(prep.sources.size());
  for (std::size_t s = 0; s < prep.sources.size(); ++s) {
    source_tilt[s] = tilt_index(prep.sources[s].tilt_rad);
    if (prep.sources[s].via_mirror && source_tilt[s] >= 0)
      out.tilts[source_tilt[s]].selected += static_cast<int>(prep.sources[s].points.cols());
  }
  int matched = 0, total = 0;
  const std::vector<internal::Pair> pairs = internal::AssociateAll(
      prep, state, ro.gate_m, o.nls.max_normal_angle_rad, &matched, &total);
  std::vector<std::vector<double>> per_tilt(out.tilts.size());
  std::vector<double> all;
  out.points.reserve(pairs.size());
  for (const internal::Pair& p : pairs) {
    const internal::Source& src = prep.sources[p.source];
    ResidualPoint rp;
    rp.tilt_index = source_tilt[p.source];
    rp.tilt_rad = src.tilt_rad;
    rp.via_mirror = src.via_mirror;
    rp.x_base = Apply(internal::SourceToReal(src, state), p.p);
    rp.residual_m = internal::Residual(prep, p, state);
    out.points.push_back(rp);
    if (!src.via_mirror) continue;
    all.push_back(rp.residual_m);
    if (rp.tilt_index >= 0) per_tilt[rp.tilt_index].push_back(rp.residual_m);
  }
  for (std::size_t k = 0; k < out.tilts.size(); ++k) {
    TiltResiduals& t = out.tilts[k];
    t.matched = static_cast<int>(per_tilt[k].size());
    Stats(per_tilt[k], &t.mean_m, &t.rms_m, &t.median_abs_m, &t.p95_abs_m);
  }
  out.selected = total;
  out.matched = static_cast<int>(all.size());
  out.inlier_ratio = total > 0 ? double(out.matched) / total : 0.0;
  Stats(all, &out.mean_m, &out.rms_m, &out.median_abs_m, &out.p95_abs_m);
  if (out.matched == 0) {
    std::ostringstream os;
    os << "no virtual point lies within " << ro.gate_m * 1e3
       << " mm of the direct surface under this calibration";
    out.message = os.str();
    return out;
  }
  out.ok = true;
  return out;
}

Eigen::Matrix3d ReconstructedPointCovariance(const geometry::Plane& plane_in, double radius_m,
                                             const Eigen::Matrix<double, 5, 5>& covariance,
                                             double tilt_rad, const Vec3& X) {
  const geometry::Plane plane = plane_in.Canonical();
  const Vec3 n = plane.n;
  const double d = plane.d;
  // y = H_S(theta, r) v is the virtual image H_m X; v itself (the measurement) is fixed.
  const Vec3 y = geometry::Reflect(plane, X);
  const double s = n.dot(y) + d;
  Eigen::Matrix<double, 3, 5> J;
  J.leftCols<3>() = -2.0 * s * Eigen::Matrix3d::Identity() - 2.0 * n * y.transpose();
  J.col(3) = -2.0 * n;
  const Vec3 dy_dr(-std::sin(tilt_rad), 0.0, -(1.0 - std::cos(tilt_rad)));
  J.col(4) = (Eigen::Matrix3d::Identity() - 2.0 * n * n.transpose()) * dy_dr;
  return J * covariance * J.transpose();
}

Vec3 FloorPointBase(const datasets::CellConfig& cell, const FloorUncertainty& map, int row,
                    int col) {
  const Vec3 w(map.x0_w + col * map.step_m, map.y0_w + row * map.step_m, 0.0);
  return Apply(cell.T_world_base().inverse(), w);
}

FloorUncertainty ComputeFloorUncertainty(const datasets::CellConfig& cell, int mirror_index,
                                         const geometry::Plane& plane_in, double radius_m,
                                         const Eigen::Matrix<double, 5, 5>& covariance,
                                         const std::vector<double>& tilts_rad,
                                         const ReportOptions& ro) {
  ThrowIfInvalid(ro.Validate(), "<options>");
  if (mirror_index < 0 || mirror_index >= static_cast<int>(cell.mirrors.size()))
    throw InputError("<input>", "mirror_index", "out of range for the cell's mirrors");
  if (!covariance.allFinite()) throw InputError("<input>", "covariance", "must be finite");
  const geometry::Plane plane = plane_in.Canonical();
  const geometry::MirrorRectangle rect =
      RectangleOnPlane(datasets::NominalMirror(cell, mirror_index), plane);
  FloorUncertainty m;
  m.step_m = ro.grid_step_m;
  const Vec2 lo = cell.boxes.region_min_m - Vec2::Constant(ro.area_margin_m);
  const Vec2 hi = cell.boxes.region_max_m + Vec2::Constant(ro.area_margin_m);
  m.x0_w = lo.x();
  m.y0_w = lo.y();
  m.cols = static_cast<int>(std::floor((hi.x() - lo.x()) / m.step_m + 1e-9)) + 1;
  m.rows = static_cast<int>(std::floor((hi.y() - lo.y()) / m.step_m + 1e-9)) + 1;
  m.sigma_m.assign(static_cast<std::size_t>(m.rows) * m.cols, kNaN);
  m.vertical_sigma_m.assign(m.sigma_m.size(), kNaN);
  m.tilt_index.assign(m.sigma_m.size(), -1);
  const Vec3 z_w_in_base = cell.T_world_base().inverse().topLeftCorner<3, 3>() * Vec3::UnitZ();
  const double tan_h = std::tan(0.5 * cell.sensor.hfov_rad), tan_v = std::tan(0.5 * cell.sensor.vfov_rad);
  std::vector<double> seen;
  for (int row = 0; row < m.rows; ++row)
    for (int col = 0; col < m.cols; ++col) {
      const Vec3 X = FloorPointBase(cell, m, row, col);
      const Vec3 Xv = geometry::Reflect(plane, X);  // where the sensor sees it (B)
      const std::size_t k = static_cast<std::size_t>(row) * m.cols + col;
      for (std::size_t t = 0; t < tilts_rad.size(); ++t) {
        const Mat4 H_S = geometry::TiltTransform(tilts_rad[t], radius_m);
        const Vec3 origin = H_S.topRightCorner<3, 1>();
        if (geometry::ClassifyRay(rect, origin, Xv, 0.0) != geometry::RayPath::kViaMirror) continue;
        const Vec3 p = Apply(Mat4(H_S.inverse()), Xv);  // S(theta)
        const double range = p.norm();
        if (!(p.z() > 0.0) || std::abs(p.x()) > tan_h * p.z() || std::abs(p.y()) > tan_v * p.z() ||
            range < cell.sensor.min_range_m || range > cell.sensor.max_range_m)
          continue;
        const Eigen::Matrix3d C =
            ReconstructedPointCovariance(plane, radius_m, covariance, tilts_rad[t], X);
        const double sigma = std::sqrt(std::max(0.0, C.trace()));
        if (std::isnan(m.sigma_m[k]) || sigma < m.sigma_m[k]) {
          m.sigma_m[k] = sigma;
          m.vertical_sigma_m[k] =
              std::sqrt(std::max(0.0, double(z_w_in_base.transpose() * C * z_w_in_base)));
          m.tilt_index[k] = static_cast<int>(t);
        }
      }
      if (!std::isnan(m.sigma_m[k])) seen.push_back(m.sigma_m[k]);
    }
  m.seen = static_cast<int>(seen.size());
  if (!seen.empty()) {
    m.max_m = *std::max_element(seen.begin(), seen.end());
    std::nth_element(seen.begin(), seen.begin() + seen.size() / 2, seen.end());
    m.median_m = seen[seen.size() / 2];
  }
  return m;
}

}  // namespace mirrorcal::calib
