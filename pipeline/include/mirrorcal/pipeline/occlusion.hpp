#pragma once
/// @file occlusion.hpp
/// Occlusion detection from sensed data (issue 11, step 1): from the direct scan alone, which
/// parts of the floor the robots hide from the sensor, and where to look for them through the
/// mirror. No joint state is used: a real cell does not know a second robot's.
///
/// Method (the paper's Sec. III-D height rule, then a floor grid):
///  1. Every finite point of the direct scan (commanded tilt 0, frame S(0) = B, since
///     H_S(0, r) = I) is mapped to W by T_world_base (as pipeline::FuseToWorld does). A point
///     higher above the floor than the cell's height threshold (CellConfig::HeightThreshold(),
///     the same property the calibration's robot-only selection uses) is an occluder: nothing
///     else in the cell is allowed to be that tall. The others are binned into the floor grid
///     (highest point per cell: what stands on the floor, for the planner's blocker model).
///  2. Occluders are binned by their vertical projection (x_W, y_W) into a floor grid; the
///     occupancy, dilated by `join_gap_m` to join the links of one arm that the threshold cut
///     apart, is labelled by connected components (OpenCV's connectedComponentsWithStats,
///     8-connected). Components are ranked by their (undilated) footprint cells; the N largest
///     are kept (N = the number of robots in the cell, or OcclusionOptions::max_regions).
///  3. The floor a region shadows from the sensor: each occluder point X is projected from the
///     optical centre C = (0, 0, h) of W onto the floor z_W = 0,
///     F = C + (X - C) h / (h - z_X), which is where that pixel's ray would have met the floor.
///     The cells hit form the shadow raster, closed morphologically over the floor spacing of
///     neighbouring pixels (so a decimated scan leaves no holes). Its area is cells x cell^2 and
///     its centroid (mean of the cell centres, on the floor) is the target X_t (the nearest
///     shadow cell instead when the centroid of a non-convex shadow falls outside it).

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "mirrorcal/datasets/capture.hpp"
#include "mirrorcal/datasets/cell.hpp"
#include "mirrorcal/datasets/eval_set.hpp"

namespace mirrorcal::pipeline {

/// Options of DetectOcclusions.
struct OcclusionOptions {
  /// Regions kept, largest first; 0 = the number of robots in the cell (at least 1).
  int max_regions = 0;
  /// Height threshold above the floor (metres); unset = CellConfig::HeightThreshold().
  std::optional<double> height_threshold_override_m;
  /// Floor grid cell size, for the occluder footprint and the shadow raster (metres), in
  /// [0.001, 0.2].
  double cell_size_m = 0.01;
  /// Occluder cells closer than this are one region (the footprint is dilated by half of it
  /// before labelling; metres), in [0, 1].
  double join_gap_m = 0.04;
  /// Regions whose footprint has fewer cells are dropped as specks (noise, mixed pixels), >= 1.
  int min_region_cells = 4;
  /// Closing radius of the shadow raster (metres); unset = the floor spacing of neighbouring
  /// pixels of the scan (h * 2 tan(hfov / 2) / scan width) plus one cell. In [0, 0.5].
  std::optional<double> shadow_closing_m;

  /// "" or "<field>: <reason>" for the first field out of range (geometry/error.hpp).
  std::string Validate() const;
};

/// One occlusion region: a group of occluder points and the floor they hide.
struct OcclusionRegion {
  /// Columns of the direct scan's points that belong to this region.
  std::vector<int> point_indices;
  Points3 occluder_points_W;              ///< the same points in W (metres)
  std::size_t footprint_cells = 0;        ///< floor cells under its occluder points
  double max_height_m = 0.0;              ///< highest occluder point above the floor (metres)
  /// Shadow raster on OcclusionDetection::grid: row-major width*height bytes, 255 where the
  /// floor cell is hidden from the sensor by this region, else 0.
  std::vector<std::uint8_t> shadow_mask;
  std::size_t shadow_cells = 0;           ///< cells set in shadow_mask
  double shadow_area_m2 = 0.0;            ///< shadow_cells * cell_size^2 (square metres)
  Vec3 shadow_centroid_W = Vec3::Zero();  ///< mean of the shadow cells' centres, W (z = 0)
  /// The target X_t, W (z = 0): the shadow centroid, or, when the centroid falls outside a
  /// non-convex shadow, the centre of the shadow cell nearest to it.
  Vec3 target_W = Vec3::Zero();
  Vec3 target_B = Vec3::Zero();           ///< the target in B
};

/// What DetectOcclusions found.
struct OcclusionDetection {
  datasets::BevGrid grid;            ///< the floor grid (x right, y up; row 0 = largest y)
  double height_threshold_m = 0.0;   ///< the threshold used (metres above the floor)
  std::size_t valid_points = 0;      ///< finite points of the scan
  std::size_t occluder_points = 0;   ///< points above the threshold (all regions, kept or not)
  int components = 0;                ///< components found (before min_region_cells and N)
  int max_regions = 0;               ///< N used
  std::vector<OcclusionRegion> regions;  ///< kept regions, largest footprint first
  /// The scene below the threshold as seen from above: per grid cell (row-major width*height)
  /// the highest z_W (metres) of the points below the threshold that fall into it, NaN where
  /// none does (no return, or hidden by an occluder). The tilt planner's blocker model uses it.
  std::vector<float> below_threshold_top_m;

  /// Union of the regions' shadow masks (255 / 0), on `grid`.
  std::vector<std::uint8_t> ShadowUnion() const;
};

/// Detects the occlusion regions of a direct scan (see the file comment).
/// @param cell sensor height and field of view, T_world_base, height threshold, robot count
/// @param direct_scan a scan of the main sensor (sensor_id == cell.sensor.id) at commanded tilt
///        0; points in S(0) = B (metres), organised or not; non-finite points are skipped
/// @param options see OcclusionOptions
/// @throws InputError if the options are invalid (source "<options>"), the scan is not the main
///         sensor's, not at tilt 0, empty or without a finite point (source "<scan>")
OcclusionDetection DetectOcclusions(const datasets::CellConfig& cell,
                                    const datasets::Scan& direct_scan,
                                    const OcclusionOptions& options = {});

/// The floor grid DetectOcclusions uses: the floor footprint of the main sensor's field of view
/// at tilt 0 (straight down: x_W within +-h tan(hfov/2), y_W within +-h tan(vfov/2)) grown by
/// one cell, snapped to cell_size_m. For any other mount (CellConfig::mounting_T_world_base): the
/// bounding box in W of the floor points of the image's edge rays (a ray that misses the floor
/// counts at the sensor's maximum range, dropped onto the floor), grown by one cell and snapped.
datasets::BevGrid OcclusionGrid(const datasets::CellConfig& cell, double cell_size_m);

}  // namespace mirrorcal::pipeline
