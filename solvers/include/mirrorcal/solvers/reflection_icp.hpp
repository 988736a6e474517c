#pragma once
/// @file reflection_icp.hpp
/// Point-to-plane ICP whose motion model is a pure reflection (3 DOF: the mirror plane), not a
/// rigid motion. It refines a mirror plane so that virtual points v (already in the base frame)
/// reflected by H_m(n, d) land on a target surface:
///   minimise  sum_i rho( (n_q_i . (H_m(n, d) v_i - q_i)) / s )
/// over the plane on S^2 x R (geometry::PlanePlus), with correspondences q_i re-associated by
/// nearest neighbour each iteration inside a gate that shrinks as the fit converges, and a
/// normal-compatibility test (surfaces must face the same way after reflection).

#include <string>
#include <vector>

#include "mirrorcal/geometry/mirror.hpp"
#include "mirrorcal/geometry/termination.hpp"
#include "mirrorcal/solvers/kdtree.hpp"

namespace mirrorcal::solvers {

struct ReflectionIcpOptions {
  int max_iterations = 40;
  double initial_gate_m = 0.05;      ///< correspondence distance gate at the first iteration (m)
  double min_gate_m = 0.008;         ///< the gate never shrinks below this (m)
  double gate_residual_factor = 4.0; ///< gate = max(min_gate, factor * robust residual scale)
  double huber_m = 0.004;            ///< Huber kernel threshold (m)
  double max_normal_angle_rad = 0.6; ///< reject pairs whose normals disagree by more (rad)
  double convergence_rotation_rad = 1e-6;  ///< stop when the normal moves less than this
  double convergence_offset_m = 1e-6;      ///< and the offset less than this (m)
  int min_correspondences = 30;
  int threads = 1;                   ///< association threads (results do not depend on it)

  /// Empty when valid, else "<field>: <reason>".
  std::string Validate() const;
};

struct ReflectionIcpSummary {
  bool converged = false;
  /// kConverged, kMaxIterations, kTooFewCorrespondences or kNumericalFailure.
  geometry::Termination termination = geometry::Termination::kMaxIterations;
  std::string message;
  geometry::Plane plane;             ///< canonical (d >= 0)
  int iterations = 0;
  int correspondences = 0;           ///< in the last iteration
  double initial_rms_m = 0.0;        ///< point-to-plane RMS of the gated pairs, first iteration
  double final_rms_m = 0.0;          ///< last iteration
  double final_gate_m = 0.0;
  Eigen::Matrix3d information = Eigen::Matrix3d::Zero();  ///< J^T W J in (dn1, dn2, dd), unscaled
};

/// Refines `initial` so that H_m v_i match the target. `source_normals` (same size as source,
/// may be empty to skip the normal test) are the virtual points' normals in the base frame;
/// target normals are required. Throws InputError("<options>", <field>, ...) when
/// `options.Validate()` fails; every numerical outcome is a termination in the summary.
ReflectionIcpSummary ReflectionIcp(const Points3& source, const Points3& source_normals,
                                   const KdTree& target, const Points3& target_normals,
                                   const geometry::Plane& initial,
                                   const ReflectionIcpOptions& options = {});

/// One association step shared by the ICP and the joint calibration: for every source point
/// (already mapped to real space, with its mapped normal or NaN), the nearest target point
/// within `gate_m` whose normal is compatible. Returns target indices, -1 for no match.
/// `threads` splits the source points (the result does not depend on it).
std::vector<int> Associate(const Points3& mapped_source, const Points3& mapped_source_normals,
                           const KdTree& target, const Points3& target_normals, double gate_m,
                           double max_normal_angle_rad, int threads = 1);

}  // namespace mirrorcal::solvers
