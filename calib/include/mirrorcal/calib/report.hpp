#pragma once
/// @file report.hpp
/// The numbers of a calibration report (`mirrorcal report`, docs/report.md): what a user checks
/// before trusting a calibration, computed from the calibration file and a capture. The figures
/// and the page are drawn at the edge (apps/cmd_report.cpp, tools/plot_report.py); this header
/// only speaks Eigen.
///
///  - Residuals (CalibrationResiduals): the capture is split at the calibration's own mirror and
///    selected as ScoreCalibration does (score.hpp); every selected virtual point v of the scan
///    at tilt theta is unreflected, X = H_m H_S(theta, r) v (Eq. (1)-(3) of the paper), and
///    paired with the nearest direct-scan sample within the gate; its residual is the signed
///    distance of X from that sample's tangent plane, positive on the sensor's side (the target
///    normals face the sensor). Points seen directly in the tilted views are paired alike. The
///    gate is wider than the solver's (30 mm against 10 mm) so that a wrong calibration shows
///    its residuals instead of losing its pairs.
///  - Uncertainty where it matters (FloorUncertainty): a floor point X of the working area seen
///    through the mirror at tilt theta is measured as the virtual point
///    v = H_S(theta, r)^-1 H_m X; reconstructed with a plane and radius drawn from the
///    calibration's covariance it lands at X' = H_m' H_S(theta, r') v. To first order
///    dX = J dp with J = dX/d(n, d, r), so the covariance of X is J Sigma J^T and its 1-sigma
///    displacement (the rms of |X' - X|) is sqrt(trace(J Sigma J^T)). For
///    X = y - 2 (n.y + d) n with y = H_S(theta, r) v:
///      dX/dn = -2 (n.y + d) I - 2 n y^T,  dX/dd = -2 n,  dX/dr = (I - 2 n n^T) dy/dr,
///      dy/dr = (-sin theta, 0, -(1 - cos theta)).
///    Sigma is the ambient 5 x 5 covariance over (n_x, n_y, n_z, d, r) of the file (its normal
///    block lies in the tangent plane of n, so the derivative with respect to an unnormalised n
///    is the right one).

#include <string>
#include <vector>

#include "mirrorcal/calib/calibrate.hpp"
#include "mirrorcal/calib/calibration_file.hpp"
#include "mirrorcal/datasets/cell.hpp"

namespace mirrorcal::calib {

/// A calibration file with what the report shows besides the estimate: the solver's
/// termination, its quality figures and its covariance. The blocks are optional (an older or
/// hand-written file has only the estimate): has_quality / has_covariance say what was found.
struct ReportCalibration {
  LoadedCalibration estimate;
  std::string termination;          ///< solver.termination ("" when absent)
  bool has_quality = false;
  double residual_rms_m = 0.0;      ///< quality.residual_rms_mm
  double residual_median_m = 0.0;
  double residual_p95_m = 0.0;
  int inliers = 0;
  double inlier_ratio = 0.0;
  double structure_support = 0.0;
  bool radius_estimated = false;    ///< tilt_unit.radius_estimated
  bool has_covariance = false;
  double normal_std_rad = 0.0;      ///< uncertainty.normal_std_deg
  double offset_std_m = 0.0;
  double radius_std_m = 0.0;
  /// uncertainty.covariance, over (n_x, n_y, n_z, d, r): m and m^2.
  Eigen::Matrix<double, 5, 5> covariance = Eigen::Matrix<double, 5, 5>::Zero();
};

/// LoadCalibrationFile plus the optional blocks. Throws InputError naming the file and the
/// field for what LoadCalibrationFile refuses, and for a present block that is malformed (a
/// covariance that is not 5 x 5, not finite, not symmetric within 1e-9 relative, or with a
/// negative eigenvalue beyond rounding).
ReportCalibration LoadReportCalibration(const std::string& path);

struct ReportOptions {
  double gate_m = 0.03;              ///< association gate of the reported residuals (m)
  double grid_step_m = 0.05;         ///< spacing of the uncertainty map over the working area (m)
  /// Margin around the cell's box region (BoxesConfig::region_*) the map also covers (m).
  double area_margin_m = 0.1;

  /// "" or "<field>: <reason>".
  std::string Validate() const;
};

/// One residual pair of the report.
struct ResidualPoint {
  int tilt_index = 0;        ///< index into CalibrationProblem::reflection_scans
  double tilt_rad = 0.0;     ///< its commanded tilt
  bool via_mirror = true;    ///< a virtual point (false: seen directly in the tilted view)
  Vec3 x_base = Vec3::Zero();  ///< the point mapped to real space, frame B (m)
  double residual_m = 0.0;   ///< signed point-to-plane residual (m), + toward the sensor
};

/// Residual statistics of one tilt (virtual points only).
struct TiltResiduals {
  double tilt_rad = 0.0;
  int selected = 0;             ///< selected virtual points of this tilt
  int matched = 0;              ///< of them, paired within the gate
  double mean_m = 0.0;          ///< mean signed residual (a bias says the plane is off)
  double rms_m = 0.0;
  double median_abs_m = 0.0;
  double p95_abs_m = 0.0;
};

struct ResidualReport {
  bool ok = false;
  std::string message;                 ///< why not ok ("" when ok)
  std::vector<ResidualPoint> points;
  std::vector<TiltResiduals> tilts;    ///< one per reflection scan, same order
  /// Over every tilt's virtual points:
  int selected = 0;
  int matched = 0;
  double inlier_ratio = 0.0;           ///< matched / selected
  double mean_m = 0.0;
  double rms_m = 0.0;
  double median_abs_m = 0.0;
  double p95_abs_m = 0.0;
};

/// The residuals of the calibration (plane in B, tilt radius radius_m) on `problem` (see the
/// file comment). Throws InputError for invalid options or an invalid problem; too little data
/// is a report with ok = false and a message.
ResidualReport CalibrationResiduals(const CalibrationProblem& problem, const geometry::Plane& plane,
                                    double radius_m, const ReportOptions& report = {},
                                    const CalibrationOptions& options = {});

/// The first-order covariance (3 x 3, m^2) of the real point reconstructed from the virtual
/// image of `X_base` at tilt theta, under the 5 x 5 covariance of (n, d, r) (file comment).
Eigen::Matrix3d ReconstructedPointCovariance(const geometry::Plane& plane, double radius_m,
                                             const Eigen::Matrix<double, 5, 5>& covariance,
                                             double tilt_rad, const Vec3& X_base);

/// The uncertainty map: a grid of floor points over the working area (frame W on the floor
/// z_W = 0; rows along y_W, columns along x_W) and, per point, the 1-sigma displacement of the
/// point seen through the mirror (sqrt of the trace of ReconstructedPointCovariance), at the
/// tilt of `tilts_rad` that sees it through the calibrated mirror rectangle within the sensor's
/// field of view with the smallest displacement. NaN where no tilt sees the point.
struct FloorUncertainty {
  double x0_w = 0.0, y0_w = 0.0, step_m = 0.05;  ///< centre of cell (0, 0) and spacing (m)
  int cols = 0, rows = 0;
  std::vector<double> sigma_m;     ///< row-major, rows x cols; NaN where not seen
  std::vector<int> tilt_index;     ///< the tilt used (-1 where not seen)
  std::vector<double> vertical_sigma_m;  ///< the z_W part alone (NaN where not seen)
  int seen = 0;                    ///< grid points seen through the mirror
  double max_m = 0.0;              ///< over the seen points (0 when none)
  double median_m = 0.0;
};
FloorUncertainty ComputeFloorUncertainty(const datasets::CellConfig& cell, int mirror_index,
                                         const geometry::Plane& plane, double radius_m,
                                         const Eigen::Matrix<double, 5, 5>& covariance,
                                         const std::vector<double>& tilts_rad,
                                         const ReportOptions& report = {});

/// The floor point of a map cell in B (z_W = 0).
Vec3 FloorPointBase(const datasets::CellConfig& cell, const FloorUncertainty& map, int row, int col);

}  // namespace mirrorcal::calib
