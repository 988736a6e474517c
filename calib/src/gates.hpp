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
#include "mirrorcal/solvers/projective_index.hpp"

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

/// The free-space test of virtual points mapped to real space against the direct scan (the
/// sensor at the origin of B). Along the direct ray nearest in direction to a point x (within
/// two bins of the index), the direct scan returned the surface at range |q|: x is
///  - consistent when | |q| - |x| | <= gate_m (on the surface the direct view sees);
///  - in front when |x| is less than the nearest direct range in the 3 x 3 bins about q by more
///    than gate_m: x lies in space the direct rays crossed without a return, which no real
///    surface can (the plane that put it there is wrong); the window keeps a point on a depth
///    step's near edge from counting against the far side's ray;
///  - behind when |x| > |q| + gate_m: occluded from the direct view (a robot's side), neither
///    for nor against. (In front of q but not of its whole window: not counted.)
/// Not consistent and a bin of the 3 x 3 window about q empty (a hole of the direct scan: rays
/// that returned nothing, on a cell with a floor a surface the sensor dropped, such as a side
/// face seen at grazing incidence): at_hole, not judged.
/// Points outside the direct image or without a direct return nearby are not counted.
struct FreeSpaceCounts {
  int consistent = 0;
  int in_front = 0;
  int behind = 0;
  int at_hole = 0;
  /// Of in_front: not in front when moved by gate_m along its own (virtual) ray either way,
  /// the virtual point's range error at a depth step of the direct image (counted only when
  /// the rays are given).
  int at_edge = 0;
  /// in_front / (consistent + in_front): the share of the points the direct view can judge that
  /// contradict it (0 when none can be judged).
  double contradiction() const {
    return consistent + in_front > 0 ? double(in_front) / (consistent + in_front) : 0.0;
  }
  /// The same share with the margin along both rays: the points at_edge not judged. The model
  /// check's free_space_in_front; the gate keeps contradiction(), which rejects wrong planes
  /// with a wider margin (the +15 deg corners' right planes: at most 7.2 % against its 35 %).
  double contradiction_along_rays() const {
    const int front = in_front - at_edge;
    return consistent + front > 0 ? double(front) / (consistent + front) : 0.0;
  }
};
/// `ray_base` (optional, one unit column per point): the direction of the ray each point was
/// measured along, mapped to B (the reflected leg); with it the in-front points that are not in
/// front when moved by gate_m either way along that ray are counted at_edge.
FreeSpaceCounts CountFreeSpace(const solvers::ProjectiveIndex& direct, const Points3& X_base,
                               double gate_m, const Points3* ray_base = nullptr);

struct Scene;
/// CountFreeSpace of a plane and tilt radius on the scene: every k-th virtual point of the
/// split (about 20 k in all) mapped to real space by H_m H_S(theta, r), judged against the full
/// direct scan's projective index (DirectIndex, built here if not yet).
FreeSpaceCounts FreeSpaceOfPlane(Scene& scene, const CalibrationProblem& problem,
                                 const geometry::Plane& plane, double radius_m, double gate_m,
                                 int threads);

/// The free-space gate: fails (kNoConvergence) when more than gates.max_free_space_contradiction
/// of the judged points lie in front of the direct surface (checked when at least
/// gates.min_overlap_points points are judged).
std::optional<GateFailure> CheckFreeSpace(const FreeSpaceCounts& counts, const GateOptions& gates);

/// The result gates, in order overlap, residual, inlier ratio, on a successful summary; the
/// first that fails marks it failed. A failed summary is returned unchanged.
CalibrationSummary ApplyResultGates(CalibrationSummary s, const GateOptions& gates);

}  // namespace mirrorcal::calib::internal
