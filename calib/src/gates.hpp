#pragma once
// The acceptance gates and the failure bookkeeping of the summary, shared by both methods.
// Not installed.
//
// A calibration is a success only when the data it rests on are enough and fit: a local solver
// reports a state whatever the data, so a plane fitted to a handful of pairs, to a scene that
// changed between scans, or in a wrong minimum would otherwise come back as a result. Four
// nets, each a necessary condition, none sufficient:
//  - overlap: at least min_overlap_points residual pairs support the result;
//  - residual: the RMS point-to-surface residual is at most max_residual_rms_m (a few sigma of
//    the sensor noise: a wrong association or a moved scene shows as centimetres);
//  - inlier ratio: at least min_inlier_ratio of the selected virtual points are matched (coarse:
//    occlusions alone leave 5-40 % unmatched);
//  - projection (the paper's method): its rigid correction composed with the nominal mirror
//    must be a reflection; what the projection to one discards (a rotation about the normal, a
//    glide along the plane) is what a wrong registration leaves;
//  - structure support (constrained method, after the start search): the floor cannot tell a
//    shift along the normal or a turn about the vertical from the right plane, the structure
//    above it can; a plane that brings almost none of the structure onto the direct surface is
//    a wrong minimum whatever its residuals.
#include <optional>
#include <string>

#include "mirrorcal/calib/calibrate.hpp"
#include "mirrorcal/geometry/mirror.hpp"

namespace mirrorcal::calib::internal {

/// A failed gate: the termination and a reason naming the counts.
struct GateFailure {
  geometry::Termination termination = geometry::Termination::kNoOverlap;
  std::string reason;
};

/// Marks `s` failed with `termination` and `reason` (the estimate fields stay as they are).
CalibrationSummary Fail(CalibrationSummary s, geometry::Termination termination,
                        const std::string& reason);

/// The structure-support gate: `support` of the `structure` virtual points above the floor land
/// on the direct surface. Checked only when structure >= min_overlap_points (fewer points cannot
/// tell a wrong minimum). Fails with kNoConvergence.
std::optional<GateFailure> CheckStructureSupport(int support, int structure,
                                                 const GateOptions& gates);

/// The paper's method: the registered T H_nominal must be a reflection up to
/// rig.max_projection_rotation_rad / max_projection_translation_m (the rotation about the
/// mirror normal and the glide along the plane the projection discards). Fails with
/// kNoConvergence naming both.
std::optional<GateFailure> CheckRigidProjection(const geometry::ReflectionProjection& projection,
                                                const RigidOptions& rig);

/// The result gates, in order overlap, residual, inlier ratio, on a successful summary; the
/// first that fails marks it failed. A failed summary is returned unchanged.
CalibrationSummary ApplyResultGates(CalibrationSummary s, const GateOptions& gates);

}  // namespace mirrorcal::calib::internal
