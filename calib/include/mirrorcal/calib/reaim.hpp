#pragma once
/// @file reaim.hpp
/// A second capture with the reflection tilts re-aimed from a coarse estimate of the mirror.
///
/// The auto tilts (datasets::AutoReflectionTilts) aim the optical axis at the occluded target
/// through the NOMINAL mirror. When the mirror is displaced far from it (a +15 deg tip: the
/// mirror turned up by 15 deg turns the reflected view up by 30 deg), those tilts look over the
/// cell: only a few per cent of the points come back through the mirror onto surfaces the direct
/// scan sees, and the start search stops with too few correspondences (docs/accuracy.md, "The
/// basin's corners"). The data of that first capture still hold a coarse estimate of the
/// mirror: most of the points that came back through it are the floor beyond what the direct
/// scan sees, so the direct surface cannot score a plane (the start search's ICP loses them as
/// its gate shrinks), but the floor plane, which the cell knows, can: under the right mirror the
/// reflected floor points lie on it. A grid over the mirror's tip and shift finds the plane
/// that puts most of them there. The tilts aimed through that plane see the target again; the
/// second capture is calibrated with the coarse plane in place of the nominal one (the split's
/// rectangle and the start search's first start), through every gate of the calibration: a
/// wrong coarse plane costs a capture and a failure, it passes no gate a wrong start would not.

#include <functional>
#include <string>
#include <vector>

#include "mirrorcal/calib/calibrate.hpp"
#include "mirrorcal/datasets/capture.hpp"
#include "mirrorcal/datasets/cell.hpp"
#include "mirrorcal/datasets/simulator.hpp"
#include "mirrorcal/geometry/mirror.hpp"

namespace mirrorcal::calib {

/// Options of the coarse estimate and the re-aim.
struct ReaimOptions {
  /// Re-aim when the first calibration fails with no overlap (too few correspondences) or by
  /// the free-space gate (GateOptions::max_free_space_contradiction).
  bool enabled = true;
  /// The coarse estimate needs at least this many points seen through the mirror on the floor
  /// (of about 2000 sampled), in [10, 1000].
  int coarse_min_points = 40;
  /// ... and at least this share of the sampled points, in [0, 1] (the +15 deg corners: 26 %;
  /// the rest is the robot, the boxes and what lies beyond the cell).
  double coarse_min_support = 0.1;
  /// Reflection tilts of the second capture, in [1, 20]. Three: on the +15 deg corners two
  /// re-aimed tilts left 6 of 12 failed, three 3 of 12 (docs/accuracy.md, "The basin's corners").
  int tilt_count = 3;
  /// Their spacing (radians), in [0, 0.5].
  double tilt_spacing_rad = 6.0 * M_PI / 180.0;

  /// "" or "<field>: <reason>" for the first field out of range (geometry/error.hpp).
  std::string Validate() const;
};

/// Whether a failed calibration calls for a re-aimed capture: it failed with no overlap (the
/// tilts missed the cell), or the free-space gate rejected its plane (a capture aimed through the
/// nominal mirror at a mirror far from it). The one trigger of CalibrateWithReaim and of the
/// nightly job (RunRecalibration), so that both re-aim on the same failures.
bool ShouldReaim(const CalibrationSummary& first, const CalibrationOptions& options,
                 const ReaimOptions& reaim);

/// A coarse mirror estimated from a capture the calibration could not use.
struct CoarseMirror {
  bool ok = false;
  std::string message;       ///< why not, when !ok; what was found otherwise
  geometry::Plane plane;     ///< canonical, frame B
  int support = 0;           ///< sampled virtual points `plane` reflects onto the floor
  int structure = 0;         ///< virtual points sampled
};

/// Estimates the mirror coarsely from `problem` (see the file comment): stage 1's split, then
/// the (tip, shift) grid about the nominal rectangle's horizontal axis (+-20 deg in 0.5 deg,
/// +-10 cm in 1 cm: the calibration's initialisation range with a margin; the turn about the vertical axis stays nominal), scored by the sampled
/// virtual points reflected within 3 cm of the floor. ok when that count reaches
/// reaim.coarse_min_points and its share reaim.coarse_min_support. Throws InputError only for
/// invalid options or problem (as Calibrate).
CoarseMirror EstimateMirrorCoarsely(const CalibrationProblem& problem,
                                    const CalibrationOptions& options = {},
                                    const ReaimOptions& reaim = {});

/// Predicted share (0..1) of the pixels of a reflection scan at `tilt_cmd_rad` that see,
/// through `mirror`, floor the direct scan sees too: rays of a 40 x 32 grid of the image
/// reflected at the rectangle onto the cell's floor plane, within the sensor's range (the
/// optical path in all) and above its grazing limit, the floor point inside the direct view,
/// also within range and above the grazing limit. Obstacles are not modelled.
double PredictedFloorReturns(const datasets::CellConfig& cell,
                             const geometry::MirrorRectangle& mirror, double tilt_cmd_rad);

/// The displacement of mirror `mirror_index` (datasets::DisplacedMirror's turn about the
/// nominal u, then about v, and a translation along the turned normal) that puts it on `plane`.
datasets::MirrorDisplacement DisplacementOntoPlane(const datasets::CellConfig& cell,
                                                   int mirror_index,
                                                   const geometry::Plane& plane);

/// Predicted share (0..1) of the pixels of a reflection scan at `tilt_cmd_rad` that see, through
/// the mirror moved onto `plane`, a surface the direct scan sees too (within 3 cm): a noise-free
/// rendering of the cell's scene in `state` (robot, boxes, floor) at 1/8 resolution in each
/// direction, with the sensor's range and grazing dropouts.
double PredictedOverlap(const datasets::CellConfig& cell, const datasets::SceneState& state,
                        const geometry::Plane& plane, double tilt_cmd_rad, int mirror_index = 0);

/// The reflection tilts (commanded, quantised, within the limits) to capture again with the
/// mirror on `plane` (a coarse estimate): a scan of the tilt range every 1 deg (the tilts whose
/// image holds at least 5 % of that mirror) for the tilt with the highest predicted overlap
/// (PredictedOverlap's pixels, summed over 9 mirrors about `plane`: turned by -5, 0, +5 deg about
/// the vertical, which the coarse estimate does not see, and shifted by -5, 0, +5 cm, its
/// uncertainty), then reaim.tilt_count - 1 more reaim.tilt_spacing_rad apart toward the better
/// side. Not the floor alone (PredictedFloorReturns): with the mirror tipped up by 15 deg no
/// tilt sees floor the direct scan sees, and the overlap is the robot's and the boxes' sides
/// (`state`: the robot's joints and the boxes the rendering holds). Throws InputError when no
/// tilt is predicted to see anything the direct scan sees.
std::vector<double> ReaimedTilts(const datasets::CellConfig& cell,
                                 const datasets::SceneState& state, const geometry::Plane& plane,
                                 const ReaimOptions& reaim = {}, int mirror_index = 0);

/// Takes a capture (direct scan at tilt 0, then one reflection scan per tilt) at the commanded
/// reflection tilts given (radians): a live backend. Throws InputError when it cannot.
using CaptureAtTilts = std::function<datasets::Capture(const std::vector<double>& tilts_rad)>;

/// What CalibrateWithReaim did.
struct ReaimedCalibration {
  CalibrationSummary summary;          ///< the result: the second calibration when reaimed
  CalibrationSummary first;            ///< the first capture's calibration
  std::vector<double> first_tilts_rad;
  bool reaimed = false;                ///< a second capture was taken and calibrated
  CoarseMirror coarse;                 ///< when the first calibration failed with no overlap
                                       ///< or by the free-space gate
  std::vector<double> reaimed_tilts_rad;
  /// The second capture failed with no overlap too and was calibrated again with the coarse
  /// pass on every selected point (SelectionOptions::coarse_budget_divisor = 1).
  bool full_budget = false;
  datasets::Capture capture;           ///< the capture `summary` comes from
};

/// Captures at `first_tilts_rad`, calibrates, and when that fails with no overlap or by the
/// free-space gate (a capture aimed through the nominal mirror at a mirror far from it),
/// estimates the mirror coarsely, re-aims the tilts through it (ReaimedTilts), captures again
/// and calibrates the second capture from the coarse plane (the problem's nominal_mirror moved
/// onto it, datasets::MirrorOnPlane). A failed coarse estimate leaves the first result, its reason
/// extended by the coarse estimate's. `make_problem` turns a capture into the problem
/// (MakeCalibrationProblem with the cell).
ReaimedCalibration CalibrateWithReaim(
    const datasets::CellConfig& cell, const datasets::SceneState& state,
    const std::vector<double>& first_tilts_rad, const CaptureAtTilts& capture,
    const CalibrationOptions& options = {}, const ReaimOptions& reaim = {});

/// The sentence a failed calibration of a RECORDED capture adds to its reason when the mirror
/// could be estimated coarsely: the tilts to re-take the scans at (degrees, ReaimedTilts) and
/// the plan-tilts command that aims at the target through the coarse plane
/// (`mirrorcal plan-tilts --cell CELL --mirror-index K --mirror-plane nx,ny,nz,d`).
std::string ReaimAdvice(const datasets::CellConfig& cell, const datasets::SceneState& state,
                        const std::string& cell_path, const CoarseMirror& coarse,
                        const ReaimOptions& reaim = {}, int mirror_index = 0);

}  // namespace mirrorcal::calib
