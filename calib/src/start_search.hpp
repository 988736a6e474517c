#pragma once
// Stage 4 of the constrained method: the start search. Not installed.
//
// The joint solve (joint_refinement.hpp) is local: it needs a plane whose association pairs the
// virtual points with the right direct surfaces. The reflection ICP (3 DOF) gets there from a
// start in its basin, but the cost over the plane has neighbouring minima the points cannot
// tell apart locally:
//  - horizontal surfaces (floor, box tops) dominate the points and are blind to a shift of a
//    vertical mirror along its normal and to a turn about its vertical axis (both leave the
//    reflected floor in place), so minima sit a few cm apart in d or a few degrees about the
//    vertical; RANSAC, which counts mostly floor inliers, can start in the wrong one;
//  - a turn about the vertical of more than a few degrees lands the structure decimetres off,
//    out of reach of ICP's gate;
//  - a mirror tipped far about its horizontal axis leaves RANSAC few virtual features, and the
//    nominal plane tilts the reflected floor by twice the tip, so no ICP start reaches it.
// The structure above the floor (robot, boxes) does see the shift and the turn. The search
// therefore scores every candidate plane by its structure support: the number of virtual points
// that the plane maps above the floor and within support_radius_m of the direct surface with a
// compatible normal. A plane that explains its structure (support >= the structure gate's share
// of the points it maps above the floor) ranks above one that does not, whatever their support:
// a plane with a wrong tip lifts the reflected floor off the floor and counts it as structure,
// where chance matches outnumber a right plane's support. The steps, each keeping the best
// candidate in that order:
//  1. ICP from the RANSAC plane and from the nominal plane (a start without a pair inside the
//     first gate is tried shifted along its normal by each probe shift, then, while no start
//     has succeeded, retried with a wider gate);
//  2. if none reached the surface: a tip/shift grid about the mirror's horizontal axis through
//     the foot of the virtual centroid on the nominal plane, every point counting, coarse then
//     fine; ICP from the winner;
//  3. probe rounds: the support of the best plane shifted along its normal and turned about the
//     vertical through the mirror centre (association only); when the structure support is
//     below turn_scan_below_support, also a turn/shift grid about a vertical axis through the
//     foot of the structure's centroid (where a turn moves the structure least). A probe that
//     beats the best is polished by ICP; a round without improvement ends the search.
// Grids score one task per turn and break ties by the lowest grid index, so the result does not
// depend on the thread count.
#include <string>

#include "internal.hpp"
#include "mirrorcal/geometry/termination.hpp"

namespace mirrorcal::calib::internal {

struct StartSearchResult {
  bool ok = false;
  /// kConverged / kMaxIterations (the best start's ICP) when ok, else kNoOverlap: no start
  /// reached the direct surface.
  geometry::Termination termination = geometry::Termination::kNotRun;
  std::string message;       ///< the last failed ICP's message when !ok
  geometry::Plane plane;     ///< the best-supported ICP result (canonical)
  int support = -1;          ///< its structure support (points)
  int structure = 0;         ///< virtual points it maps above the floor
  int icp_iterations = 0;    ///< summed over every ICP run, failed ones included
};

/// Runs the search from `ransac_plane` (the nominal plane when RANSAC is off) on the coarse
/// samples. Throws nothing; invalid options are the caller's to reject.
StartSearchResult SearchStart(const Prepared& coarse, const CalibrationProblem& problem,
                              const geometry::Plane& ransac_plane, const CalibrationOptions& o);

/// Structure support of `plane` over virtual points P (frame B, normals N): points landing
/// within radius_m of the direct surface with a compatible normal and, when structure_only,
/// mapped above the floor by more than the floor band.
int StructureSupport(const Prepared& coarse, const CalibrationProblem& problem,
                     const CalibrationOptions& o, const Points3& P, const Points3& N,
                     const geometry::Plane& plane, double radius_m, int threads,
                     bool structure_only = true);

}  // namespace mirrorcal::calib::internal
