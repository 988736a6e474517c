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
///  4. point-to-plane reflection ICP (3 DOF, Huber, shrinking gate);
///  5. joint nonlinear least squares in Ceres over (n on SphereManifold<3>, d, r), all tilts at
///     once, Huber loss, re-associating between solves;
///  6. covariance of (n, d, r), an observability check on r, and quality figures.
/// `Method::kRigid` instead reproduces the paper's method: robot-only points, a rigid 6-DOF
/// RANSAC + ICP correction of the pre-reflected cloud, projected back to a pure reflection.

#include <string>
#include <vector>

#include "mirrorcal/geometry/mirror.hpp"
#include "mirrorcal/geometry/tilt.hpp"

namespace mirrorcal::calib {

enum class Method {
  kConstrained,  ///< mirror-plane model + tilt radius (default)
  kRigid,        ///< the paper's: rigid 6-DOF correction, projected to a reflection
};
enum class PointSelection {
  kStaticSurfaces,  ///< every surface seen in both views: robot, boxes, floor (default)
  kRobotOnly,       ///< the paper's height-threshold selection
};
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
  double floor_z_base_m = 2.1;                ///< floor plane z_B = floor_z (for heights)
};

struct CalibrationOptions {
  Method method = Method::kConstrained;
  PointSelection selection = PointSelection::kStaticSurfaces;
  bool estimate_radius = true;          ///< estimate r (held at its prior if unobservable)
  bool use_direct_in_tilted = true;     ///< use points seen directly in tilted views (constrain r)
  /// Estimate the tilt encoder's zero offset from the floor seen in the direct scan (see
  /// EstimateEncoderOffset); off: the offset is the nominal 0.
  bool estimate_encoder_offset = false;

  // Stage 1-2: splitting and selection
  double split_margin_m = 0.06;         ///< ambiguous band around the nominal mirror edges (m)
  double robot_height_threshold_m = 0.06;  ///< robot-only selection: height above floor (m)
  double max_range_m = 6.0;             ///< ignore returns farther than this (m)
  /// Point budgets after subsampling (every k-th point, which keeps the noise zero-mean):
  int max_target_points = 30000;        ///< floor points of the direct (target) cloud
  int max_source_points = 8000;         ///< floor points per virtual / tilted-direct cloud
  int max_structure_points = 15000;     ///< points above the floor per source cloud (target: 2x)
  /// Budget divisor of the coarse first pass that feeds RANSAC and ICP (its estimate then
  /// selects the points of the joint solve). Its target is every k-th of the full target.
  int coarse_budget_divisor = 4;
  double floor_band_m = 0.02;           ///< |height| below this counts as floor (m)
  int normal_neighbours = 12;           ///< k for PCA normals of the feature clouds
  double normal_radius_m = 0.025;       ///< support radius of the residuals' normals (m)
  /// Points whose neighbourhood spreads more than this along its normal are dropped (edges,
  /// corners, clutter; ~radius/4 across an edge, ~sigma on a noisy plane) (m).
  double max_normal_spread_m = 0.005;

  // Stage 3: RANSAC initialisation
  bool use_ransac = true;               ///< false: start from the nominal mirror
  double fpfh_voxel_m = 0.03;           ///< cloud resolution for features (m)
  double fpfh_radius_m = 0.15;          ///< FPFH support radius (m)
  /// The rigid method matches robot-only clouds, small and smooth: finer features.
  double rigid_fpfh_voxel_m = 0.015;    ///< (m)
  double rigid_fpfh_radius_m = 0.06;    ///< (m)
  double rigid_icp_initial_gate_m = 0.15;  ///< first correspondence gate of the rigid ICP (m)
  int ransac_iterations = 3000;
  double ransac_inlier_m = 0.03;        ///< RANSAC inlier distance (m)
  double max_displacement_rad = 0.5;    ///< prior: hypotheses farther from nominal are rejected
  double max_shift_m = 0.25;            ///< prior on |d - d_nominal| (m)

  // Stage 4-5: refinement
  double icp_initial_gate_m = 0.06;     ///< (m)
  double min_gate_m = 0.008;            ///< (m)
  double huber_m = 0.004;               ///< Huber threshold of the residuals (m)
  int max_outer_iterations = 6;         ///< association / Ceres solve rounds
  int ceres_max_iterations = 30;
  int threads = 2;                      ///< worker threads; results do not depend on it

  // Stage 6: gates
  /// r counts as unobservable (and is held at its prior) when its std exceeds this: 3 sigma
  /// must stay within the 0.5 mm accuracy goal (m).
  double radius_max_std_m = 0.00015;
  int min_overlap_points = 150;         ///< fewer matched virtual points: fail (no overlap)
  double max_residual_rms_m = 0.010;    ///< larger final RMS: fail (m)
  /// Fewer matched virtual points among the selected ones: fail. Only a coarse gate: how many
  /// virtual points have a direct counterpart depends on the scene's occlusions (60-95%), so it
  /// cannot tell a wrong local minimum (~60-75% on the simulated cell) from a right solution.
  double min_inlier_ratio = 0.15;
  /// Fewer of the virtual points above the floor within 1 cm of the direct surface after ICP:
  /// fail (a wrong minimum; checked when there are >= min_overlap_points such points). A coarse
  /// net only: right solutions on the default cell have 3-100 % (a mirror tipped up sees mostly
  /// the sides of the robot and boxes that the direct view cannot).
  double min_structure_support = 0.02;

  std::uint64_t seed = 1;

  /// Empty when valid, else "<field>: <reason>".
  std::string Validate() const;
};

/// Counts of points through the stages (for reports and failure diagnosis).
struct PointCounts {
  int virtual_raw = 0;          ///< reflection-scan points classified as seen through the mirror
  int tilted_direct_raw = 0;    ///< reflection-scan points seen directly
  int ambiguous = 0;            ///< dropped near the mirror edges
  int virtual_selected = 0;     ///< after downsampling and selection
  int tilted_direct_selected = 0;
  int target = 0;               ///< direct-scan points after downsampling
};

struct CalibrationSummary {
  bool success = false;
  std::string failure_reason;           ///< empty on success
  Method method = Method::kConstrained;
  PointSelection selection = PointSelection::kStaticSurfaces;

  geometry::Plane plane;                ///< estimated mirror, canonical (d >= 0), frame B
  Mat4 H_real_virtual = Mat4::Identity();
  double tilt_radius_m = 0.0;
  bool radius_estimated = false;        ///< false: r held at its prior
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
  int inliers = 0;                      ///< matched residual pairs (virtual + tilted direct)
  double inlier_ratio = 0.0;            ///< matched / selected virtual points
  double overlap = 0.0;                 ///< same ratio at the first refinement association
  /// Fraction of the (coarse) virtual points above the floor within 1 cm of the direct surface
  /// after ICP: what separates the right plane from the minima the floor cannot tell apart.
  double structure_support = 0.0;
  PointCounts points;

  // Solver bookkeeping
  int ransac_inliers = 0;
  int icp_iterations = 0;
  int outer_iterations = 0;
  int ceres_iterations = 0;             ///< summed over outer iterations
  double initial_cost = 0.0;            ///< Ceres cost at the first solve
  double final_cost = 0.0;
  std::string termination;              ///< e.g. "converged", "no_overlap", "residual_too_high"
  double seconds = 0.0;                 ///< wall time of Calibrate (informational)
  geometry::Plane initial_plane;        ///< after RANSAC (before ICP)

  bool encoder_offset_estimated = false;
  double encoder_offset_rad = 0.0;      ///< physical tilt = commanded + offset
  double encoder_offset_std_rad = 0.0;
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
/// can: the base frame B is defined by the mount so that the floor is the plane
/// z_B = floor_z_base_m with normal (0, 0, -1). With the direct scan really at tilt delta, the
/// floor normal fitted in it is n_S = R_y(delta) (0, 0, -1) = (-sin delta, 0, -cos delta), so
/// delta = atan2(-n_S.x, -n_S.z). The plane is fitted by PCA to the points within 5 cm of the
/// nominal floor, refitted on those within 1 cm of the first fit; its std follows from the
/// residual spread and the extent of the floor along x.
EncoderOffsetEstimate EstimateEncoderOffset(const CalibrationProblem& problem);

/// Runs the pipeline. Throws InputError only for invalid options; every data or numerical
/// failure is a summary with success = false and a reason.
CalibrationSummary Calibrate(const CalibrationProblem& problem,
                             const CalibrationOptions& options = {});

}  // namespace mirrorcal::calib
