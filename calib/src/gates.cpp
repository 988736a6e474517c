// The acceptance gates (gates.hpp).
#include "gates.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <vector>

#include "internal.hpp"
#include "mirrorcal/geometry/tilt.hpp"

namespace mirrorcal::calib::internal {

using geometry::Termination;

CalibrationSummary Fail(CalibrationSummary s, Termination termination, const std::string& reason) {
  s.success = false;
  s.termination = termination;
  s.failure_reason = reason;
  return s;
}

std::optional<GateFailure> CheckStructureSupport(int support, int structure,
                                                 const GateOptions& gates) {
  const double ratio = structure > 0 ? double(support) / structure : 0.0;
  if (structure < gates.min_overlap_points || ratio >= gates.min_structure_support)
    return std::nullopt;
  std::ostringstream os;
  os << "only " << support << " of the " << structure
     << " points above the floor seen through the mirror land on the direct surface ("
     << 100.0 * ratio << "%, need " << 100.0 * gates.min_structure_support
     << "%): no plane found that explains the robot and the boxes (displacement beyond "
        "the search range, or the scene changed between scans)";
  return GateFailure{Termination::kNoConvergence, os.str()};
}

std::optional<GateFailure> CheckRigidProjection(const geometry::ReflectionProjection& p,
                                                const RigidOptions& rig) {
  if (p.rotation_residual_rad <= rig.max_projection_rotation_rad &&
      p.translation_residual <= rig.max_projection_translation_m)
    return std::nullopt;
  std::ostringstream os;
  os << "the rigid correction is not a mirror displacement: projecting it to a reflection "
        "discards a rotation of "
     << p.rotation_residual_rad * kRadToDeg << " deg (limit "
     << rig.max_projection_rotation_rad * kRadToDeg << ") and a translation of "
     << p.translation_residual * 1e3 << " mm (limit " << rig.max_projection_translation_m * 1e3
     << "): the registration locked onto a wrong alignment of the robot";
  return GateFailure{Termination::kNoConvergence, os.str()};
}

namespace {

enum class FreeSpaceClass { kUnjudged, kConsistent, kInFront, kBehind, kAtHole };

// One point against the direct scan (FreeSpaceCounts): q the direct return nearest in
// direction, its 3 x 3 bins.
FreeSpaceClass ClassifyFreeSpace(const solvers::ProjectiveIndex& direct, const Vec3& x,
                                 double gate_m, double max_dir) {
  if (!x.allFinite() || !(x.z() > 0.0)) return FreeSpaceClass::kUnjudged;
  const int j = direct.NearestInDirection(x);
  if (j < 0) return FreeSpaceClass::kUnjudged;
  const Vec3 q = direct.points().col(j);
  // Compared on the image plane z = 1, as the index bins.
  if ((x.head<2>() / x.z() - q.head<2>() / q.z()).norm() > max_dir)
    return FreeSpaceClass::kUnjudged;
  // In front only of every direct return in the 3 x 3 bins about q: at a depth step (a box's
  // edge) the nearest ray may have passed the edge that x lies on.
  const double rx = x.norm(), rq = q.norm();
  double nearest_range = rq;
  unsigned occupied = 0;  // bit (da + 1) * 3 + (db + 1): a bin of the 3 x 3 window holds a return
  direct.ForEachInWindow(j, 1, [&](int k, int da, int db) {
    nearest_range = std::min(nearest_range, Vec3(direct.points().col(k)).norm());
    occupied |= 1u << ((da + 1) * 3 + (db + 1));
  });
  if (std::abs(rq - rx) <= gate_m) return FreeSpaceClass::kConsistent;
  // A hole of the direct scan next to q: its rays returned nothing, which on a cell with a
  // floor means a surface the sensor dropped (a face seen at grazing incidence: a box's or a
  // link's side near the sensor's foot, which the mirror sees face-on), not empty space.
  if (occupied != 0x1FFu) return FreeSpaceClass::kAtHole;
  if (rx < nearest_range - gate_m) return FreeSpaceClass::kInFront;
  if (rx > rq) return FreeSpaceClass::kBehind;
  return FreeSpaceClass::kUnjudged;
}

}  // namespace

FreeSpaceCounts CountFreeSpace(const solvers::ProjectiveIndex& direct, const Points3& X_base,
                               double gate_m, const Points3* ray_base) {
  FreeSpaceCounts c;
  const double max_dir = 2.0 * direct.bin_size();
  for (Eigen::Index i = 0; i < X_base.cols(); ++i) {
    const Vec3 x = X_base.col(i);
    const FreeSpaceClass cls = ClassifyFreeSpace(direct, x, gate_m, max_dir);
    // The margin along the other ray too. The direct range is compared within gate_m along
    // the direct ray; the virtual point's own range error moves it along its own ray, which at
    // a depth step of the direct image is across the step: a box's side faces the mirror
    // head-on (its range noise is the face's normal) and the direct view edge-on, so a point of
    // the face a few millimetres outward lands beyond the box's silhouette, over the floor 5-10
    // cm below (docs/accuracy.md, "The free-space margin along the virtual ray"). In front only
    // if it stays in front when moved by the same margin either way along its ray (else
    // at_edge, still counted in front by the gate: moving wrong planes' points along their rays
    // took a plane tipped by 2 deg from 56 % to 32 %, under the gate's 35 %).
    if (cls == FreeSpaceClass::kInFront && ray_base != nullptr) {
      const Vec3 u = ray_base->col(i);
      for (const double s : {-gate_m, gate_m}) {
        if (ClassifyFreeSpace(direct, x + s * u, gate_m, max_dir) != FreeSpaceClass::kInFront) {
          ++c.at_edge;
          break;
        }
      }
    }
    switch (cls) {
      case FreeSpaceClass::kConsistent: ++c.consistent; break;
      case FreeSpaceClass::kInFront: ++c.in_front; break;
      case FreeSpaceClass::kBehind: ++c.behind; break;
      case FreeSpaceClass::kAtHole: ++c.at_hole; break;
      case FreeSpaceClass::kUnjudged: break;
    }
  }
  return c;
}

FreeSpaceCounts FreeSpaceOfPlane(Scene& scene, const CalibrationProblem& problem,
                                 const geometry::Plane& plane, double radius_m, double gate_m,
                                 int threads) {
  Eigen::Index total = 0;
  for (const SplitScan& sc : scene.scans) total += sc.virtual_points.cols();
  const Eigen::Index stride = std::max<Eigen::Index>(1, total / 20000);
  std::vector<Vec3> xs, us;
  const Mat4 H = geometry::ReflectionMatrix(plane);
  for (const SplitScan& sc : scene.scans) {
    const Mat4 T = H * geometry::TiltTransform(sc.tilt_rad, radius_m);
    for (Eigen::Index i = 0; i < sc.virtual_points.cols(); i += stride) {
      xs.push_back(Apply(T, Vec3(sc.virtual_points.col(i))));
      // The virtual point's range moves it along its reflected ray: the tilted-frame ray
      // direction under the rotation part of H_m H_S.
      us.push_back(T.topLeftCorner<3, 3>() * Vec3(sc.virtual_points.col(i)).normalized());
    }
  }
  Points3 X(3, static_cast<Eigen::Index>(xs.size())), U(3, X.cols());
  for (std::size_t i = 0; i < xs.size(); ++i) {
    X.col(static_cast<Eigen::Index>(i)) = xs[i];
    U.col(static_cast<Eigen::Index>(i)) = us[i];
  }
  return CountFreeSpace(*DirectIndex(scene, problem, threads), X, gate_m, &U);
}

std::optional<GateFailure> CheckFreeSpace(const FreeSpaceCounts& counts,
                                          const GateOptions& gates) {
  if (counts.consistent + counts.in_front < gates.min_overlap_points ||
      counts.contradiction() <= gates.max_free_space_contradiction)
    return std::nullopt;
  std::ostringstream os;
  os << counts.in_front << " of the " << counts.consistent + counts.in_front
     << " virtual points the direct view can judge (" << 100.0 * counts.contradiction()
     << "%, limit " << 100.0 * gates.max_free_space_contradiction
     << "%) lie in space the direct scan saw empty, in front of its surface by more than "
     << gates.free_space_gate_m * 1e3 << " mm: the plane is wrong";
  return GateFailure{Termination::kNoConvergence, os.str()};
}

CalibrationSummary ApplyResultGates(CalibrationSummary s, const GateOptions& gates) {
  if (s.success && s.inliers < gates.min_overlap_points) {
    std::ostringstream os;
    os << "only " << s.inliers << " point pairs support the result (need "
       << gates.min_overlap_points << ")";
    s = Fail(s, Termination::kNoOverlap, os.str());
  }
  if (s.success && s.residual_rms_m > gates.max_residual_rms_m) {
    std::ostringstream os;
    os << "residual RMS " << s.residual_rms_m * 1e3 << " mm exceeds the limit "
       << gates.max_residual_rms_m * 1e3 << " mm";
    s = Fail(s, Termination::kResidualTooHigh, os.str());
  }
  if (s.success && s.inlier_ratio < gates.min_inlier_ratio) {
    std::ostringstream os;
    os << "only " << s.inlier_ratio * 100 << "% of the virtual points match the direct view "
       << "(need " << gates.min_inlier_ratio * 100 << "%)";
    s = Fail(s, Termination::kNoOverlap, os.str());
  }
  return s;
}

}  // namespace mirrorcal::calib::internal
