#pragma once
/// @file pose_search.hpp
/// Choosing the robot pose used as the calibration target (the paper's Sec. III-D).
///
///  - CountRobotPoints: the paper's objective N_points = N_direct + alpha * N_reflect, robot
///    points that pass the height-threshold filter in the direct view and, through the nominal
///    mirror, in the reflection view.
///  - PredictInformation: the Fisher information the pose gives about the calibration
///    parameters (n, d, r) of the model X = H_m(n, d) H_S(theta, r) v (calibrate.hpp), from the
///    points seen in both views, and the predicted standard deviations.
///  - RunAlgorithm1: the paper's Algorithm 1, a coordinate-wise grid search spending real
///    captures.
///  - RunModelSearch: a derivative-free global search (NLopt) on the digital twin, maximising
///    N_points or the information, with joint limits, floor clearance and mirror visibility.

#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "mirrorcal/datasets/cell.hpp"
#include "mirrorcal/calib/sensing_backend.hpp"

namespace mirrorcal::calib {

// ---------------------------------------------------------------------------------------------
// N_points

struct PointCountOptions {
  double alpha = 2.0;                ///< weight of reflected points (paper: 2), >= 0
  /// Points count when higher than the cell's height threshold above the floor
  /// (datasets::CellConfig::HeightThreshold(), docs/cell.md). This is an explicit OVERRIDE of
  /// that property for experiments (m, >= 0); unset (the default), the cell's value is used.
  std::optional<double> height_threshold_override_m;
  /// Rays within this of the nominal mirror edges are not counted as reflected (m, >= 0): the
  /// true mirror may be displaced from the nominal one.
  double mirror_margin_m = 0.0;
  int mirror_index = 0;              ///< nominal mirror used for the reflection view

  /// "" or "<field>: <reason>" for the first field out of range (geometry/error.hpp).
  std::string Validate() const;
};

/// The paper's point counts of one scan pair.
struct PointCount {
  int direct = 0;        ///< N_direct
  int reflect = 0;       ///< N_reflect
  double n_points = 0.0; ///< N_direct + alpha * N_reflect
};

/// The height threshold CountRobotPoints applies: the override when set, else the cell's.
double EffectiveHeightThreshold(const datasets::CellConfig& cell, const PointCountOptions& options);

/// Robot points after the height-threshold filter (EffectiveHeightThreshold). Height =
/// CellConfig::HeightAboveFloor (z_W; straight down: sensor.height_m - z_B). N_direct: finite points of the direct scan (T_base_tilted(0) p,
/// nominal tilt) above the threshold. N_reflect: finite points of the reflection scan whose ray
/// from the tilted optical centre crosses the NOMINAL mirror rectangle (shrunk by the margin)
/// and whose pre-reflected position H_m,nominal T_base_tilted p is above the threshold.
/// Throws InputError when the options are invalid or the mirror index is out of range.
PointCount CountRobotPoints(const ScanPair& pair, const datasets::CellConfig& cell,
                            const PointCountOptions& options = {});

/// Boolean masks of the points CountRobotPoints counts (index-aligned with the scans' points).
struct PointMasks {
  std::vector<bool> direct;
  std::vector<bool> reflect;
};
PointMasks RobotPointMasks(const ScanPair& pair, const datasets::CellConfig& cell,
                           const PointCountOptions& options = {});

// ---------------------------------------------------------------------------------------------
// Predicted information

struct InformationOptions {
  PointCountOptions counting;        ///< which points are robot points
  double overlap_distance_m = 0.03;  ///< reflected point to nearest direct robot point (m)
  int normal_neighbours = 10;        ///< k of the PCA normals of the direct robot points (>= 3)
  /// Points whose surface variation exceeds this are not used (1 = keep all).
  double max_planarity = 1.0;
  /// Scale the information by pixel_stride^2: predict a full-resolution capture from a
  /// decimated rendering.
  bool scale_to_full_resolution = true;

  /// "" or "<field path>: <reason>"; counting's fields prefixed "counting.".
  std::string Validate() const;
};

/// Predicted information of (dn1, dn2 [rad, tangent of the normal], d [m], r [m]).
struct InformationPrediction {
  int overlap_points = 0;   ///< reflected robot points with a direct robot point nearby
  Eigen::Matrix4d information = Eigen::Matrix4d::Zero();  ///< sum J^T J / sigma^2
  bool invertible = false;  ///< false: some direction is unobserved (covariance left zero)
  Eigen::Matrix4d covariance = Eigen::Matrix4d::Zero();   ///< information^-1
  double log_det = 0.0;     ///< log det information (-infinity when not positive definite)
  double min_eigenvalue = 0.0;
  /// Same definitions as calib::CalibrationSummary: sqrt of the trace of the normal's 2x2 block.
  double normal_std_rad = 0.0;
  double offset_std_m = 0.0;
  double radius_std_m = 0.0;
};

/// The 1x4 Jacobian of the point-to-plane residual r = m^T (X - q) with
/// X = H_m(n, d) H_S(theta, r) v, with respect to the plane update (geometry::PlanePlus:
/// dn1, dn2, dd) and the tilt radius, at (plane, r). Analytic: with Y = H_S v,
/// X = Y - 2 (n.Y + d) n, so dX/dn = -2 ((n.Y + d) I + n Y^T) (times the 3x2 tangent basis),
/// dX/dd = -2 n, dX/dr = (I - 2 n n^T) dY/dr with dY/dr = (-sin t, 0, cos t - 1).
Eigen::Matrix<double, 1, 4> PointToPlaneJacobian(const geometry::Plane& plane, double theta_rad,
                                                 double r_m, const Vec3& v_tilted,
                                                 const Vec3& target_normal);

/// Fisher information of the calibration parameters for one scan pair: overlap points are the
/// reflected robot points (pre-reflected with the nominal mirror) within overlap_distance_m of
/// a direct robot point; each contributes J^T J / sigma^2 with J = PointToPlaneJacobian at the
/// nominal mirror and tilt radius, the direct neighbour's PCA normal (solvers::EstimateNormals)
/// and sigma = cell.sensor.Sigma(path length) (sensor noise along the ray).
InformationPrediction PredictInformation(const ScanPair& pair, const datasets::CellConfig& cell,
                                         const InformationOptions& options = {});

// ---------------------------------------------------------------------------------------------
// Constraints

/// datasets::LinkFloorClearance of the cell's robot `robot_index` (m; negative = collision).
double FloorClearance(const datasets::CellConfig& cell, int robot_index,
                      const std::vector<double>& joints_rad);

// ---------------------------------------------------------------------------------------------
// Searches

/// What one evaluated pose gave.
struct PoseTrial {
  std::vector<double> joints_rad;
  PointCount points;
  double objective = 0.0;
  bool sensed = false;  ///< false: rejected before sensing (floor clearance)
};

struct PoseSearchResult {
  bool success = false;
  std::string termination;                 ///< "grid_done", NLopt's result, "no_feasible_pose"
  std::vector<double> joints_rad;          ///< chosen pose (six angles, radians)
  PointCount points;                       ///< N_points at the chosen pose
  InformationPrediction information;       ///< predicted information at the chosen pose
  double objective = 0.0;                  ///< the maximised criterion at the chosen pose
  double floor_clearance_m = 0.0;
  int captures_spent = 0;                  ///< Sense() calls on a real backend
  int model_evaluations = 0;               ///< Sense() calls on the digital twin
  int objective_evaluations = 0;           ///< including poses rejected before sensing
  std::vector<PoseTrial> trials;           ///< every evaluation, in order
  double seconds = 0.0;                    ///< wall time (informational)
};

struct Algorithm1Options {
  /// Searched joints, 1-based, in search order (paper: the shoulder and elbow, joints 2 and 3).
  std::vector<int> joints = {2, 3};
  int samples_per_joint = 10;  ///< n angles evenly across each joint's limits, ends included
  PointCountOptions counting;
  /// Skip (without sensing, so no capture) grid poses whose floor clearance is below
  /// floor_margin_m. The paper's robot cannot be asked to hit the floor either.
  bool skip_floor_collisions = true;
  double floor_margin_m = 0.02;  ///< (m)
  int robot_index = 0;
  /// Compute the predicted information of the chosen pose from its scan pair (no extra capture).
  bool predict_information = true;
  InformationOptions information;

  /// "" or "<field path>: <reason>"; nested fields prefixed "counting.", "information.".
  std::string Validate() const;
};

/// The paper's Algorithm 1: for each searched joint in turn, sense the robot at n angles evenly
/// spread across the joint's limits (the other joints at their current values), keep the angle
/// with the largest N_points and move to the next joint. Captures spent = Sense() calls
/// (joints x n when no grid pose is skipped). Ties keep the first angle.
/// @param backend the cell (real captures)
/// @param cell nominal cell (mirror, tilt unit, floor, robot kinematics)
/// @param initial_joints six angles (radians), within the limits
PoseSearchResult RunAlgorithm1(SensingBackend& backend, const datasets::CellConfig& cell,
                               const std::vector<double>& initial_joints,
                               const Algorithm1Options& options = {});

enum class SearchCriterion {
  kPoints,          ///< maximise N_points
  kLogDetInformation,  ///< maximise log det of the predicted information
  kMinEigenvalue,   ///< maximise the smallest eigenvalue (rad counted as m at 1 m lever arm)
};
const char* ToString(SearchCriterion c);

struct ModelSearchOptions {
  std::vector<int> joints = {2, 3};  ///< searched joints, 1-based
  SearchCriterion criterion = SearchCriterion::kPoints;
  /// NLopt global algorithm, by NLopt name without the "NLOPT_" prefix: "GN_DIRECT_L" (default,
  /// deterministic), "GN_CRS2_LM", "GN_ISRES", "GN_ESCH".
  std::string global_algorithm = "GN_DIRECT_L";
  /// Local polish from the global optimum: "LN_BOBYQA", "LN_COBYLA", "LN_SBPLX" or "" (none).
  std::string local_algorithm = "LN_BOBYQA";
  int max_evaluations = 200;        ///< objective evaluations in total (global + local), >= 2
  double local_fraction = 0.25;     ///< share of max_evaluations for the polish, in [0, 1)
  double local_initial_step_rad = 4.0 * M_PI / 180.0;  ///< BOBYQA/COBYLA initial step (rad)
  std::uint64_t seed = 1;           ///< NLopt's random seed (stochastic algorithms)
  double floor_margin_m = 0.02;     ///< required floor clearance of the capsules (m)
  int robot_index = 0;
  PointCountOptions counting;
  InformationOptions information;

  /// "" or "<field path>: <reason>"; nested fields prefixed "counting.", "information.".
  std::string Validate() const;
};

/// Global search over the chosen joints within their limits on a model backend (the digital
/// twin; its Sense() calls are model evaluations, no real capture). Constraints as penalties:
/// floor clearance (checked before sensing) and mirror visibility (N_reflect > 0); an
/// infeasible pose scores below every feasible one, less the deeper the violation. The global
/// stage is followed by a local derivative-free polish. Deterministic for the seed.
PoseSearchResult RunModelSearch(SensingBackend& model, const datasets::CellConfig& cell,
                                const std::vector<double>& initial_joints,
                                const ModelSearchOptions& options = {});

}  // namespace mirrorcal::calib
