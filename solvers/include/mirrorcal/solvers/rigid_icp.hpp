#pragma once
/// @file rigid_icp.hpp
/// 6-DOF point-to-plane ICP (the refinement the paper ran in Open3D after RANSAC), with a
/// shrinking correspondence gate and a robust kernel applied as IRLS weights.
///
/// Each iteration: transform the source with the current T, take each point's nearest target
/// point within the gate, and solve the linearised (small-angle) problem
///   min sum_i w_i (n_i.(p_i' - q_i) + (p_i' x n_i).omega + n_i.t)^2,
/// p_i' = T p_i, for delta = (omega, t); then T <- [Exp(omega) | t] T. Weights w_i come from the
/// kernel on the current residuals. Single-threaded, hence independent of any thread count.

#include <Eigen/Core>
#include <string>

#include "mirrorcal/geometry/termination.hpp"
#include "mirrorcal/geometry/types.hpp"

namespace mirrorcal::solvers {

enum class RobustKernel { kNone, kHuber, kTukey };

struct RigidIcpOptions {
  int max_iterations = 50;                    ///< >= 1
  double max_correspondence_distance_m = 0.05;  ///< metres, > 0: initial gate
  /// Gate multiplier per iteration, in (0, 1]; the gate never goes below
  /// min_correspondence_distance_m.
  double gate_shrink_factor = 0.9;
  double min_correspondence_distance_m = 0.005;  ///< metres, > 0
  RobustKernel kernel = RobustKernel::kHuber;
  double kernel_scale_m = 0.01;               ///< metres, > 0 (Huber k / Tukey c)
  double rotation_tolerance_rad = 1e-7;       ///< converged when |omega| below and ...
  double translation_tolerance_m = 1e-7;      ///< ... |t| below (metres)
  int min_correspondences = 6;                ///< >= 6
  /// Smallest / largest eigenvalue of the 6x6 normal matrix below which the problem is
  /// declared degenerate (e.g. one plane only), in [0, 1).
  double degeneracy_ratio = 1e-9;

  /// "" or "<field>: <reason>" for the first field out of range (geometry/error.hpp).
  std::string Validate() const;
};


struct RigidIcpResult {
  /// On failure it is the initial guess (never an identity), and `converged` is false.
  Mat4 T_target_source = Mat4::Identity();
  bool converged = false;
  /// kConverged, kMaxIterations, kTooFewCorrespondences, kDegenerateGeometry (rank-deficient
  /// normal matrix, non-finite update) or kInvalidInput (empty clouds).
  geometry::Termination termination = geometry::Termination::kInvalidInput;
  std::string message;          ///< human-readable reason for the termination
  int iterations = 0;
  double initial_rms_m = 0.0;   ///< point-to-plane RMS over the first iteration's pairs
  double final_rms_m = 0.0;     ///< point-to-plane RMS at the final T, within the final gate
  int inlier_count = 0;         ///< pairs within the final gate
  /// Gauss-Newton normal matrix J^T W J at the final T, order (omega, t); its inverse scaled by
  /// the residual variance is the covariance of the solution.
  Eigen::Matrix<double, 6, 6> information = Eigen::Matrix<double, 6, 6>::Zero();
};

/// @param source_points 3 x N (metres).
/// @param target_points 3 x M (metres).
/// @param target_normals 3 x M unit normals; columns with non-finite normal are not used.
/// @param T_target_source_init initial guess (proper rigid; not checked beyond finiteness).
RigidIcpResult RigidIcp(const Points3& source_points, const Points3& target_points,
                        const Points3& target_normals, const Mat4& T_target_source_init,
                        const RigidIcpOptions& options);

}  // namespace mirrorcal::solvers
