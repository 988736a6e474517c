#pragma once
/// @file calibrate.hpp
/// Automatic mirror displacement calibration (the core of mirrorcal).
///
/// Model: a virtual point v seen at commanded tilt theta through the mirror is the real point
///   X = H_m(n, d) H_S(theta, r) v                                         (paper Sec. III-C)
/// and must lie on the surface seen in the direct scan (tilt 0). Points seen directly in a
/// tilted view satisfy X = H_S(theta, r) p. Unknowns: the mirror plane (n, d) (3 DOF) and the
/// tilt radius r.
///
/// Pipeline (Calibrate):
///  1. split each reflection scan into virtual points (ray through the nominal mirror rectangle,
///     shrunk by a margin) and points seen directly (ray clear of the rectangle grown by the
///     margin); rays in the band between are ambiguous and dropped;
///  2. select the points that constrain the mirror: every static surface seen in both views
///     (default), or the paper's robot-only height-threshold selection;
///  3. global initialisation: FPFH matches between the virtual cloud pre-reflected with the
///     nominal mirror and the direct cloud, 1-point reflection RANSAC (a single correspondence
///     fixes a pure reflection);
///  4. the start search: point-to-plane reflection ICP (3 DOF, Huber, shrinking gate) from the
///     RANSAC and nominal planes, support probes and turn/shift/tip scans that leave the minima
///     the floor cannot tell apart, and the structure-support gate;
///  5. joint nonlinear least squares in Ceres over (n on SphereManifold<3>, d, r), all tilts at
///     once, Huber loss, re-associating between solves with a shrinking gate;
///  6. covariance of (n, d, r), an observability check on r, and the acceptance gates.
/// Each stage has its options struct in CalibrationOptions (options.hpp) and its own internal
/// header that explains its math: select.cpp (1-2), ransac_init.cpp (3), start_search.hpp (4),
/// joint_refinement.hpp and nls.cpp (5-6), gates.hpp (the gates of both methods).
/// `Method::kRigid` instead reproduces the paper's method as published (rigid.cpp): robot points
/// above the cell's height threshold in both views (virtual ones pre-reflected with the nominal
/// mirror), Open3D's FPFH + RANSAC + point-to-plane ICP of a rigid 6-DOF correction of the
/// pre-reflected cloud, projected back to a pure reflection, and its own acceptance gates
/// (RigidOptions). bench/bench_paper_baseline checks it against an Open3D implementation.

#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include "mirrorcal/calib/options.hpp"
#include "mirrorcal/geometry/glass.hpp"
#include "mirrorcal/geometry/mirror.hpp"
#include "mirrorcal/geometry/termination.hpp"
#include "mirrorcal/geometry/tilt.hpp"

namespace mirrorcal::calib {

const char* ToString(Method m);
const char* ToString(PointSelection s);
/// Parses "constrained" / "rigid"; throws InputError naming `field` otherwise.
Method ParseMethod(const std::string& s, const std::string& field = "method");
PointSelection ParseSelection(const std::string& s, const std::string& field = "selection");

/// Inputs, already loaded (the apps build this from a cell file and captures).
struct CalibrationProblem {
  struct TiltedScan {
    double tilt_rad = 0.0;      ///< commanded tilt angle (radians)
    Points3 points_tilted;      ///< frame S(tilt), metres; non-finite columns are ignored
  };
  Points3 direct_points_base;            ///< the direct scan at tilt 0 (frame B), metres
  std::vector<TiltedScan> reflection_scans;
  geometry::MirrorRectangle nominal_mirror;   ///< frame B
  geometry::TiltUnitModel nominal_tilt;       ///< nominal tilt-unit parameters (r = radius())
  /// The floor plane in B is floor_normal_base . X + floor_z_base_m = 0 (heights above the floor
  /// are HeightAboveFloor). floor_z_base_m is the optical centre's height above the floor (m);
  /// with the straight-down mount's normal (0, 0, -1) the floor is the plane z_B = floor_z_base_m.
  /// Required: it is a property of the cell (datasets::CellConfig::FloorPlane().d), and a wrong
  /// value silently mis-splits floor and structure, so there is no default; Calibrate rejects a
  /// non-finite value.
  double floor_z_base_m = std::numeric_limits<double>::quiet_NaN();
  /// Unit normal of the floor in B pointing up (toward the sensor): the third row of
  /// R_world_base (datasets::CellConfig::FloorPlane().n). Default: the straight-down mount.
  Vec3 floor_normal_base = Vec3(0.0, 0.0, -1.0);
  /// The paper's robot height threshold (m above the floor): the robot-only selection and the
  /// paper's method keep only the points higher than this, in both views. A property of the
  /// cell (datasets::CellConfig::HeightThreshold(), which MakeCalibrationProblem copies), so
  /// no default: Calibrate rejects a robot-only calibration (Method::kRigid or
  /// PointSelection::kRobotOnly) whose threshold is unset; the default selection ignores it.
  double height_threshold_m = std::numeric_limits<double>::quiet_NaN();
  /// The nominal glass of a second-surface mirror (the cell's mirrors[i].glass; thickness 0, the
  /// default, is a first-surface mirror). Calibrate estimates the glass's front face and corrects
  /// the points seen through the mirror for the glass (geometry::SecondSurfaceOffset) before
  /// matching them, at the current estimate of the normal (docs/accuracy.md, "The glass, traced").
  geometry::MirrorGlass mirror_glass;
  /// The exponent p of the sensor's range noise, sigma(L) ~ L^p (datasets::SensorConfig::
  /// RangeNoiseExponent, which MakeCalibrationProblem copies): stage 7 weights each pair by its
  /// predicted variance under it (DenseOptions::weight_range_exponent, unless that is set).
  /// Default: 2, the quadratic model of triangulation sensors; in [0, 4].
  double range_noise_exponent = 2.0;

  /// Empty when valid, else "<field>: <reason>" (Calibrate throws InputError("<input>", ...)).
  /// `robot_only`: the selection needs height_threshold_m (finite, > 0); otherwise only a set
  /// (non-NaN) threshold is checked.
  std::string Validate(bool robot_only = false) const;

  /// Height of a point of B above the floor (m): floor_normal_base . X + floor_z_base_m; for the
  /// straight-down normal exactly floor_z_base_m - X.z().
  double HeightAboveFloor(const Vec3& X_base) const {
    if (floor_normal_base.x() == 0.0 && floor_normal_base.y() == 0.0 &&
        floor_normal_base.z() == -1.0)
      return floor_z_base_m - X_base.z();
    return floor_normal_base.dot(X_base) + floor_z_base_m;
  }
};

/// Counts of points through the stages (for reports and failure diagnosis).
struct PointCounts {
  int virtual_raw = 0;          ///< reflection-scan points classified as seen through the mirror
  int tilted_direct_raw = 0;    ///< reflection-scan points seen directly
  int ambiguous = 0;            ///< dropped near the mirror edges
  int virtual_selected = 0;     ///< after downsampling and selection
  int tilted_direct_selected = 0;
  int target = 0;               ///< direct-scan points after downsampling
  /// Pairs of the dense refinement (stage 7; 0 when it is off): virtual points and points seen
  /// directly in the tilted views, each paired with a point of the full direct scan.
  int dense_virtual = 0;
  int dense_tilted_direct = 0;
};

/// One statistic of the model check (ModelMisfit): zero in expectation when the model fits.
struct MisfitTerm {
  /// tilts_<i>_<j>_{normal_a,normal_b,offset,radius}: scan j's own refit of the mirror (normal
  /// tangent components, d) and r minus scan i's; or one effect at a time, its size with the
  /// mirror and r free: range_bias, range_scale, tilt_axis_x, tilt_axis_z, encoder_offset,
  /// mirror_bow_height, mirror_bow_width, mirror_glass; surfaces_{normal_a,normal_b,offset}:
  /// the refit on the virtual points off the floor minus the refit on those on it;
  /// floor_tilt_about_y; free_space_in_front (no std, judged against
  /// MisfitOptions::max_free_space_in_front_percent: the share of the free-space gate's judged
  /// virtual points in front of the direct surface, %).
  std::string name;
  std::string unit;    ///< of value and std: mm, ppm, deg
  double value = 0.0;
  double std = 0.0;    ///< delete-one-tile jackknife standard deviation
  bool tested = false; ///< enters the verdict (MisfitOptions::tested)
  /// The statistic's size in the calibration's own units: what the departure it measures, at
  /// its estimated size, moves the calibration by (to first order; model_misfit.cpp). The
  /// rotation and translation of the mirror's reflection H_m (as geometry::ComputeMirrorError
  /// measures the accuracy targets), and the tilt radius.
  double shift_rotation_deg = 0.0;
  double shift_translation_mm = 0.0;
  double shift_radius_mm = 0.0;
  /// The shift exceeds a minimum effect (MisfitOptions::min_rotation_deg, min_translation_mm,
  /// min_radius_mm): large enough to matter to the accuracy targets.
  bool matters = false;
  double z() const { return std > 0.0 ? value / std : 0.0; }
  /// Significant (|z| > z_limit) and large enough to matter: the model does not fit.
  bool flagged(double z_limit) const { return tested && matters && std::abs(z()) > z_limit; }
};

/// The model check (MisfitOptions; docs/accuracy.md, "Model misfit"). Does the model the
/// estimator assumes (a flat first-surface mirror, a range-exact sensor, the paper's tilt unit)
/// explain the data? Statistics of the final dense pairs that are zero when it does, each
/// against its own noise (a jackknife over tiles of the direct image). The main one: every
/// reflection scan refits the mirror and r alone; a tilt axis off y, an encoder offset, a bowed
/// mirror or refracting glass make the tilts' planes disagree, since each tilt sees the mirror
/// at its own angles and places. When flagged, the estimate is not to be trusted to its
/// reported standard deviations, however small its residuals.
struct ModelMisfit {
  bool computed = false;        ///< false: no dense refinement, MisfitOptions::enabled off, or too few groups
  std::vector<MisfitTerm> terms;
  int groups = 0;               ///< jackknife groups (tiles)
  double max_abs_z = 0.0;       ///< the largest |z| over the tested statistics
  std::string worst;            ///< the name of that statistic
  /// Some tested statistic is beyond MisfitOptions::z_limit (significant, whatever its size).
  bool significant = false;
  /// The verdict, misfit: some tested statistic is significant AND its shift of the
  /// calibration exceeds the minimum effect (MisfitTerm::flagged). A significant statistic too
  /// small to matter (a noise-free capture's discretisation structure, a 0.2 mm range bias) is
  /// not a misfit.
  bool flagged = false;
  /// When flagged: the flagged statistic with the largest |z|, its z and its shift.
  std::string flagged_term;
  double flagged_z = 0.0;
  double seconds = 0.0;         ///< wall time of the check (part of CalibrationSummary::seconds)
  /// The limits the verdict used (MisfitOptions), carried into the calibration file.
  double z_limit = 0.0, min_rotation_deg = 0.0, min_translation_mm = 0.0, min_radius_mm = 0.0;
  /// free_space_in_front's limit (%; 0 when that statistic is not tested). It has no std: when
  /// it alone flags, flagged_term names it and flagged_z is 0.
  double max_free_space_in_front_percent = 0.0;
};

struct CalibrationSummary {
  bool success = false;
  std::string failure_reason;           ///< empty on success
  Method method = Method::kConstrained;
  PointSelection selection = PointSelection::kStaticSurfaces;
  /// The exponent p stage 7 weighted its pairs by (DenseOptions::weight_range_exponent if set,
  /// else the problem's range_noise_exponent; 0: unweighted).
  double weight_range_exponent = 2.0;

  geometry::Plane plane;                ///< estimated mirror, canonical (d >= 0), frame B
  Mat4 H_real_virtual = Mat4::Identity();
  /// The nominal glass the virtual points were corrected for (the problem's mirror_glass):
  /// `plane` is then the glass's front face, and H_real_virtual maps a virtual point to the real
  /// one only after geometry::CorrectSecondSurface at `plane`'s normal.
  geometry::MirrorGlass mirror_glass;
  /// The std of the glass's thickness (metres) the covariance includes,
  /// mirror_glass.ThicknessStd() (the datasheet's tolerance band read as uniform); 0 for a
  /// first-surface mirror, a tolerance of 0 or a sensitivity that could not be measured.
  /// The thickness itself is mirror_glass.thickness_m: the data do not pin it (a floor seen in
  /// a near-vertical mirror trades it against d; docs/accuracy.md, "The glass, known").
  double glass_thickness_std_m = 0.0;
  /// d(n_x, n_y, n_z, d, r)/dt per metre of thickness (the canonical plane): the difference of
  /// the joint refinement re-run with the glass one tolerance thicker, over the tolerance.
  /// covariance += glass_thickness_std_m^2 s s^T (and its tangent form). Zero when not measured.
  Eigen::Matrix<double, 5, 1> glass_thickness_sensitivity = Eigen::Matrix<double, 5, 1>::Zero();
  double tilt_radius_m = 0.0;
  bool radius_estimated = false;        ///< false: r held at its prior
  /// r was estimated and its std is within NlsOptions::radius_max_std_m. False when r was not
  /// estimated at all (estimate_radius off, the rigid method): nothing was observed.
  bool radius_observable = false;

  /// Covariance in the tangent space (dn1, dn2 [rad of normal rotation], d [m], r [m]) and its
  /// ambient 5x5 form over (n_x, n_y, n_z, d, r). Rows/cols of r are zero when r was held.
  /// Cluster-robust: Ceres' (J^T J)^-1 around the sum over direct-scan samples of the
  /// residual-weighted Jacobians of the pairs that share the sample (their errors correlate).
  Eigen::Matrix4d covariance_tangent = Eigen::Matrix4d::Zero();
  Eigen::Matrix<double, 5, 5> covariance = Eigen::Matrix<double, 5, 5>::Zero();
  double normal_std_rad = 0.0;          ///< sqrt of the trace of the normal's 2x2 block
  double offset_std_m = 0.0;
  double radius_std_m = 0.0;

  // Quality
  double residual_rms_m = 0.0;
  double residual_median_m = 0.0;
  double residual_p95_m = 0.0;
  int inliers = 0;                      ///< residual pairs of the final solve (virtual + tilted direct)
  double inlier_ratio = 0.0;            ///< matched / selected virtual points
  double overlap = 0.0;                 ///< same ratio at the first refinement association
  /// Fraction of the (coarse) virtual points above the floor within 1 cm of the direct surface
  /// after the start search (StartSearchOptions::support_radius_m): what separates the right plane from the minima the floor cannot tell apart.
  double structure_support = 0.0;
  /// The free-space gate's share (GateOptions::max_free_space_contradiction): of the virtual
  /// points the direct view can judge under the estimate, those in front of the direct surface
  /// (constrained method; 0 when not checked).
  double free_space_contradiction = 0.0;
  int free_space_judged = 0;            ///< the points it judged (consistent + in front)
  PointCounts points;

  // Solver bookkeeping
  int ransac_inliers = 0;
  int icp_iterations = 0;
  int outer_iterations = 0;
  int ceres_iterations = 0;             ///< summed over outer iterations
  int dense_iterations = 0;             ///< Gauss-Newton iterations of the dense refinement
  double initial_cost = 0.0;            ///< Ceres cost at the first solve
  double final_cost = 0.0;
  /// Why the pipeline stopped. On success: kConverged, or kMaxIterations when the association
  /// rounds (or the last Ceres solve) used up their iteration limit; such a result passed every
  /// gate and is usable, it is only not a fixed point. On failure: the gate or stage that
  /// failed (kNoData, kNoOverlap, kInitialisationFailed, kNoConvergence, kResidualTooHigh,
  /// kDegenerateGeometry).
  geometry::Termination termination = geometry::Termination::kNotRun;
  double seconds = 0.0;                 ///< wall time of Calibrate (informational)
  geometry::Plane initial_plane;        ///< after RANSAC (before ICP)

  bool encoder_offset_estimated = false;
  double encoder_offset_rad = 0.0;      ///< physical tilt = commanded + offset
  double encoder_offset_std_rad = 0.0;

  ModelMisfit misfit;                   ///< the model check on the dense pairs (when enabled)
};

/// Result of EstimateEncoderOffset.
struct EncoderOffsetEstimate {
  bool ok = false;
  std::string message;
  double offset_rad = 0.0;
  double std_rad = 0.0;
  int floor_points = 0;
};

/// The tilt encoder's zero offset delta (physical = commanded + delta). Relative data cannot see
/// it: every scan, the direct one at commanded 0 included, turns by the same delta. The floor
/// can: the mount fixes the floor's normal in B, floor_normal_base (the straight-down mount:
/// (0, 0, -1), the plane z_B = floor_z_base_m). With the direct scan really at tilt delta, the
/// floor normal fitted in it is n_S = R_y(delta) n_B, the straight-down one
/// (-sin delta, 0, -cos delta); so delta = atan2(-n_S.x, -n_S.z) - atan2(-n_B.x, -n_B.z), the
/// turn about the tilt axis y_B (a floor normal along y_B, the tilt axis vertical, cannot show
/// it: the estimate then fails). The plane is fitted by PCA to the points within 5 cm of the
/// nominal floor, refitted on those within 1 cm of the first fit; its std follows from the
/// residual spread and the extent of the floor along x. Throws InputError when
/// `problem.floor_z_base_m` is not finite.
EncoderOffsetEstimate EstimateEncoderOffset(const CalibrationProblem& problem);

/// Runs the pipeline. Throws InputError only for invalid options or an invalid problem
/// (CalibrationProblem::Validate); every data or numerical failure is a summary with
/// success = false, a termination and a reason.
CalibrationSummary Calibrate(const CalibrationProblem& problem,
                             const CalibrationOptions& options = {});

}  // namespace mirrorcal::calib
