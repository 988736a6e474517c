#pragma once
/// @file tilt_planning.hpp
/// Tilt planning through the calibrated mirror (issue 11, step 2): for each occlusion target
/// X_t, the commanded tilt that puts it on the optical axis as seen through a mirror, and, with
/// several mirrors, the mirror whose reflected view covers most of the occluded area.
///
/// For a target and a mirror (the paper's Sec. III-B): the virtual target X_tv = H_m^-1 X_t
/// (H_m of the calibrated plane; geometry::VirtualTarget), the exact commanded tilt that puts
/// X_tv on the optical axis of S(theta) with the tilt axis offset r (and the encoder zero
/// offset; geometry::AimTiltAngle, closed form), quantised to the unit's step and clamped into
/// its limits, then checked: the ray from the tilted optical centre to X_tv must cross the
/// mirror rectangle at least `mirror_margin_m` inside its edges before reaching X_tv
/// (geometry::CheckReflectionRay), X_tv must project into the image, and the optical path must
/// lie within the sensor's range.
///
/// Coverage prediction (what a mirror would see of a region's shadow, on the cell model): up to
/// `coverage_samples` cells of the shadow raster are sampled; a cell's floor point F counts when
/// it passes the same three checks at the planned tilt (through the rectangle, in the image, in
/// range) and neither leg of its optical path (sensor -> mirror hit, mirror hit -> F) passes
/// through an obstacle of the 2.5-D scene model built from the direct scan alone:
///  - occluders (above the height threshold) are their observed footprint extruded from the
///    threshold up to the highest point seen in each floor cell: the arm seen from above, as a
///    solid, with free space below it (the floor there is what is to be seen);
///  - everything else seen below the threshold (boxes, robot bases) is a solid column from the
///    floor up to the highest point seen in its cell, when that is at least
///    `min_obstacle_height_m` (lower tops are the floor and its noise), except within
///    `robot_link_reach_m` of an occluder's footprint, where it is taken for the robot's lower
///    links: a layer `robot_link_thickness_m` thick under its top;
///  - cells nothing was seen in (the shadows themselves, no-returns) are free.
/// Not modelled: the undersides the sensor cannot see (an arm link overhanging a box), the
/// mirror's frame, other mirrors in the path, and dropouts (grazing angle, reflectance).

#include <string>
#include <vector>

#include "mirrorcal/datasets/cell.hpp"
#include "mirrorcal/geometry/aiming.hpp"
#include "mirrorcal/geometry/mirror.hpp"
#include "mirrorcal/geometry/tilt.hpp"
#include "mirrorcal/pipeline/occlusion.hpp"

namespace mirrorcal::pipeline {

/// A mirror as the planner knows it: the calibrated plane and where its rectangle lies.
struct PlanningMirror {
  int index = 0;                        ///< in CellConfig::mirrors
  geometry::Plane plane;                ///< the (calibrated) mirror plane in B: H_m
  geometry::MirrorRectangle rectangle;  ///< its reflecting rectangle in B
};

/// Mirror `index` of the cell on `plane`: the nominal rectangle's centre projected onto the
/// plane, its normal the plane's (turned to face the sensor), its width axis the nominal one
/// made orthogonal to that normal, the nominal sizes.
/// @throws InputError if index is out of range or the plane is not finite with a unit normal
PlanningMirror MakePlanningMirror(const datasets::CellConfig& cell, int index,
                                  const geometry::Plane& plane);

/// The tilt unit the planner aims with: the cell's nominal unit (the paper's H_S, its step and
/// limits) with the calibrated radius and encoder zero offset.
geometry::TiltUnitModel PlanningTiltUnit(const datasets::CellConfig& cell, double tilt_radius_m,
                                         double encoder_zero_offset_rad = 0.0);

/// Options of PlanTilts.
struct TiltPlanningOptions {
  /// The target's ray must cross the mirror at least this far inside its edges (metres), in
  /// [0, 0.5]: the calibrated plane is known, the rectangle's edges only nominally.
  double mirror_margin_m = 0.02;
  /// The target must project at least this far inside the image border (pixels), >= 0.
  double image_margin_px = 20.0;
  /// Shadow cells sampled per region and mirror for the coverage prediction, in [1, 1000000].
  int coverage_samples = 400;
  /// Count optical paths through the scene model's obstacles as blocked (see the file comment).
  bool model_blocking = true;
  /// Below-threshold cells whose top is lower than this are floor, not obstacles (metres), in
  /// [0, 1].
  double min_obstacle_height_m = 0.02;
  /// Below-threshold cells within this distance of an occluder's footprint are the robot's
  /// lower links (metres), in [0, 1]: modelled as a layer, not a column from the floor.
  double robot_link_reach_m = 0.10;
  /// Thickness of that layer under the highest point seen (metres), in (0, 1]: about a link's
  /// diameter (the COBOTTA's capsules: 5-9 cm).
  double robot_link_thickness_m = 0.08;
  /// One reflection scan for several targets when one tilt serves each of them.
  bool merge_targets = true;
  /// A merged tilt must keep at least this share of each target's own predicted coverage,
  /// in (0, 1].
  double merge_min_coverage_ratio = 0.9;

  /// "" or "<field>: <reason>" for the first field out of range (geometry/error.hpp).
  std::string Validate() const;
};

/// A target seen through one mirror at one commanded tilt.
struct MirrorAim {
  int mirror_index = -1;              ///< in CellConfig::mirrors
  bool reachable = false;             ///< all checks passed at tilt_cmd_rad
  std::string reason;                 ///< why not, when !reachable
  Vec3 virtual_target_B = Vec3::Zero();  ///< X_tv = H_m^-1 X_t (B)
  double tilt_exact_rad = 0.0;        ///< AimTiltAngle of X_tv (unquantised; NaN if none)
  double tilt_cmd_rad = 0.0;          ///< commanded: quantised, within the limits
  bool clamped = false;               ///< the exact tilt lay outside the limits
  geometry::MirrorRayCheck ray;       ///< the target's ray at tilt_cmd_rad
  Vec2 target_pixel = Vec2::Zero();   ///< where X_tv projects at tilt_cmd_rad (full resolution)
  double predicted_coverage = 0.0;    ///< share of the region's shadow seen (0 if unreachable)
};

/// The plan of one target (one occlusion region).
struct TargetPlan {
  int region = 0;                     ///< in OcclusionDetection::regions
  Vec3 target_W = Vec3::Zero();
  Vec3 target_B = Vec3::Zero();
  bool reachable = false;             ///< some mirror sees it
  std::string reason;                 ///< when !reachable: every mirror's reason, "; "-joined
  std::vector<MirrorAim> per_mirror;  ///< one per planning mirror, in the order given
  int chosen = -1;                    ///< into per_mirror: the highest predicted coverage
  int scan = -1;                      ///< into TiltPlan::scans
};

/// One reflection scan to take.
struct PlannedScan {
  int mirror_index = 0;               ///< the mirror it looks through
  double tilt_cmd_rad = 0.0;          ///< commanded, quantised, within the limits
  std::vector<int> targets;           ///< into TiltPlan::targets
  std::vector<double> predicted_coverage;  ///< per target in `targets`, at this tilt
};

/// What PlanTilts decided.
struct TiltPlan {
  std::vector<TargetPlan> targets;    ///< one per detected region, same order
  std::vector<PlannedScan> scans;     ///< reflection scans to take
  int unreachable = 0;                ///< targets no mirror sees
};

/// Aims at X_t (B) through `mirror` with the exact tilt, quantised and clamped (see the file
/// comment); reachable when the checks pass. predicted_coverage is left 0.
MirrorAim AimThroughMirror(const datasets::CellConfig& cell, const geometry::TiltUnitModel& tilt,
                           const PlanningMirror& mirror, const Vec3& X_t_B,
                           const TiltPlanningOptions& options = {});

/// The checks of AimThroughMirror for X_t (B) at a given commanded tilt (quantised first).
MirrorAim CheckAimAtTilt(const datasets::CellConfig& cell, const geometry::TiltUnitModel& tilt,
                         const PlanningMirror& mirror, const Vec3& X_t_B, double tilt_cmd_rad,
                         const TiltPlanningOptions& options = {});

/// Predicted share of region `region`'s shadow seen through `mirror` at `tilt_cmd_rad` (see the
/// file comment), in [0, 1]; 0 for an empty shadow.
double PredictCoverage(const datasets::CellConfig& cell, const geometry::TiltUnitModel& tilt,
                       const PlanningMirror& mirror, double tilt_cmd_rad,
                       const OcclusionDetection& detection, int region,
                       const TiltPlanningOptions& options = {});

/// Plans one reflection scan per target (or one for several; merge_targets), choosing for each
/// target the mirror with the highest predicted coverage among those that see it.
/// @throws InputError on invalid options, an invalid tilt unit, or no mirror given
TiltPlan PlanTilts(const datasets::CellConfig& cell, const geometry::TiltUnitModel& tilt,
                   const std::vector<PlanningMirror>& mirrors, const OcclusionDetection& detection,
                   const TiltPlanningOptions& options = {});

}  // namespace mirrorcal::pipeline
