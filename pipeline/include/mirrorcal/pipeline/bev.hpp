#pragma once
/// @file bev.hpp
/// Bird's-eye-view (BEV) box detection, step 4 of the occlusion-removal pipeline (paper
/// Sec. IV-B): the fused cloud with the robot removed by the height threshold, rasterised into a
/// height image of the floor region (height as intensity, as in the paper's Fig. 8), and the
/// cardboard boxes segmented in it. The paper fine-tunes a Mask R-CNN on such images; with no
/// training data here, DetectBoxes is a classical stand-in (height-continuous region growing,
/// oriented-rectangle fit, a score from fill ratio and top flatness; docs/occlusion.md, "BEV box
/// detection"). It fails the way the paper's detector does: a box the arm hides is missed, a box
/// cut in two by an occlusion cavity gives two detections.
///
/// Also the paper's "target data coverage" (Table I): the share of each ground-truth box
/// footprint whose top was observed.
///
/// Frames (docs/conventions.md): everything is in W (z up, origin on the floor under the
/// sensor); the floor is z_W = 0. Images are row-major on a datasets::BevGrid (row 0 = largest y,
/// so the image looks like the cell seen from above, x right, y up).

#include <cstdint>
#include <string>
#include <vector>

#include "mirrorcal/datasets/cell.hpp"
#include "mirrorcal/datasets/eval_set.hpp"
#include "mirrorcal/pipeline/fusion.hpp"

namespace mirrorcal::pipeline {

/// BEV height image on a datasets::BevGrid (datasets/eval_set.hpp; row 0 = largest y).
struct BevHeightImage {
  datasets::BevGrid grid;
  /// Row-major width_px * height_px: per pixel, the largest z_W (metres above the floor) of the
  /// points below the height threshold that fell in it; NaN where no point fell.
  std::vector<float> height_m;
  std::vector<std::uint32_t> count;  ///< points per pixel (row-major, same size)
  double height_threshold_m = 0;     ///< the threshold used (metres)
  std::size_t points_used = 0;       ///< points rasterised (selected source, below threshold, in grid)
  std::size_t points_above = 0;      ///< selected points at or above the threshold (robot removed)
  std::size_t points_excluded = 0;   ///< selected points in an excluded footprint

  /// Row-major index of pixel (col, row).
  std::size_t Index(int col, int row) const {
    return static_cast<std::size_t>(row) * static_cast<std::size_t>(grid.width_px) +
           static_cast<std::size_t>(col);
  }
};

/// Options of MakeBevHeightImage.
struct BevOptions {
  /// The paper's robot height threshold (metres above the floor, Sec. III-D): points at or above
  /// it are the robot and are dropped. < 0: the cell's CellConfig::HeightThreshold(), which only
  /// BevOptionsForCell can resolve (MakeBevHeightImage has no cell and refuses a negative value).
  double height_threshold_m = -1;
  /// Points within this band above the floor (metres) are floor: they count as observed but
  /// are no object (DetectBoxes' floor_band_m should match). Also the lowest z kept is
  /// -floor_band_m - 0.05 (points far below the floor are outliers, e.g. a misplaced mirror).
  double floor_band_m = 0.01;
  /// Footprints in W whose points are dropped before rasterising: fixed cell furniture below
  /// the threshold that is not a box, e.g. the robots' base boxes (BevOptionsForCell adds
  /// them, grown by exclude_margin_m). Only size_m.x/y, center_xy_m and yaw_rad are used.
  std::vector<datasets::BoxPlacement> exclude_footprints;
  /// Growth of each footprint in BevOptionsForCell (metres per side): the base box edges and
  /// the arm's first link just above them.
  double exclude_margin_m = 0.03;

  /// "" or "<field>: <reason>" for the first field out of range (geometry/error.hpp).
  std::string Validate() const;
};

/// `base` with the cell filled in: height_threshold_m = cell.HeightThreshold() when negative,
/// and every robot's base box footprint (grown by base.exclude_margin_m) appended to
/// exclude_footprints. No joint state is used: the base box is fixed cell geometry.
BevOptions BevOptionsForCell(const datasets::CellConfig& cell, BevOptions base = {});

/// Points of `cloud` (FusedCloud from pipeline/fusion.hpp, W frame) with z below the threshold (robot
/// removed), optionally only some sources (direct / via mirror / second sensor), rasterised onto
/// `grid`. Points outside the grid are ignored.
/// @param cloud the fused cloud in W
/// @param grid the BEV grid (datasets::MakeBevGrid)
/// @param options threshold (resolved: >= 0), floor band, exclusions
/// @param sources sources kept; empty = all
/// @throws InputError on invalid options (including an unresolved threshold), an empty or
///         non-finite grid, or a cloud whose provenance vectors do not match its points
BevHeightImage MakeBevHeightImage(const FusedCloud& cloud, const datasets::BevGrid& grid,
                                  const BevOptions& options,
                                  const std::vector<PointSource>& sources = {});

/// One detected box: an oriented rectangle on the floor of W and its mask.
struct BoxDetection {
  std::vector<std::uint8_t> mask;  ///< grid-sized (row-major), 255 inside; see BoxDetectorOptions::mask
  double score = 0;                ///< in [0, 1]: fill ratio * top flatness
  Vec2 centre_m = Vec2::Zero();    ///< rectangle centre in W (metres)
  Vec2 size_m = Vec2::Zero();      ///< full extents along the rectangle's own x and y (metres)
  double yaw_rad = 0;              ///< of the rectangle's x axis about W z, in [-pi/2, pi/2)
  double top_height_m = 0;         ///< median height of the region (metres above the floor)
  std::size_t region_px = 0;       ///< pixels of the segmented region
  double fill_ratio = 0;           ///< region pixels / rectangle pixels, in [0, 1]
  double flatness = 0;             ///< share of region pixels within top_tolerance_m of the top
};

/// Which pixels BoxDetection::mask holds.
enum class BoxMaskMode {
  kRectangle,  ///< the fitted rectangle, filled (datasets::RasterizeBoxBev): the footprint
  kRegion,     ///< the segmented region itself (holes and cavities stay holes)
};

/// Options of DetectBoxes. Lengths in metres; pixels are derived from the grid's resolution.
struct BoxDetectorOptions {
  /// A pixel is an object candidate when its height exceeds this (metres above the floor);
  /// should be >= BevOptions::floor_band_m. The smallest box of the default cell is 0.10 m.
  double min_object_height_m = 0.03;
  /// Unobserved (NaN) pixels within this distance of observed object pixels are filled before
  /// segmenting (a morphological closing of the candidate mask; the filled pixels take their
  /// neighbours' largest height): sampling gaps and dropouts. Larger gaps, like the cavity the
  /// arm leaves in a box top, stay open (metres; 0 = no filling).
  double close_radius_m = 0.01;
  /// Region growing joins 4-neighbours whose heights differ by at most this (metres): touching
  /// boxes with tops further apart are split, and a seam seen as a dip deeper than this too.
  double height_step_m = 0.02;
  /// Regions smaller than this are dropped (square metres). The smallest box top of the default
  /// cell is 0.15 x 0.15 m = 0.0225 m^2.
  double min_area_m2 = 0.004;
  /// Regions whose fitted rectangle has a side shorter than this are dropped (metres): slivers
  /// at box edges and thin arm remnants below the threshold.
  double min_side_m = 0.04;
  /// A region pixel counts as on the top plane when within this of the median height (metres).
  double top_tolerance_m = 0.01;
  double min_score = 0.3;  ///< detections with a lower score are dropped, in [0, 1]
  /// kRectangle by default: the target is a box footprint, a rectangle; the region misses the
  /// top's dropouts and the shadowed rim, so it scores a lower IoU against a correct footprint.
  BoxMaskMode mask = BoxMaskMode::kRectangle;

  /// "" or "<field>: <reason>" for the first field out of range (geometry/error.hpp).
  std::string Validate() const;
};

/// Segments the boxes of a BEV height image: candidate pixels above min_object_height_m (small
/// gaps closed), grown into regions of continuous height (cv::floodFill, floating range
/// height_step_m), each fitted with its minimum-area rectangle (cv::minAreaRect). Score =
/// fill ratio (region / rectangle) * flatness (share of the region on the top plane).
/// Detections are sorted by decreasing score (ties: larger region first, then position).
/// @throws InputError on invalid options or an image whose vectors do not match its grid
std::vector<BoxDetection> DetectBoxes(const BevHeightImage& image,
                                      const BoxDetectorOptions& options = {});

/// Target coverage (the paper's "target data coverage"): for each ground-truth box footprint
/// mask (grid-sized, 255 inside; datasets::RasterizeBoxBev), the share of its pixels observed
/// (count > 0 with a height within `tolerance_m` of the box's top height, i.e. the box top was
/// seen, not the floor under it). A mask with no pixel gives 0.
/// @param gt_top_heights_m per mask, the box height (metres; BoxPlacement::size_m.z())
/// @throws InputError if the masks and heights differ in number, a mask is not grid-sized, or
///         the tolerance is not finite and >= 0
std::vector<double> BoxCoverage(const BevHeightImage& image,
                                const std::vector<std::vector<std::uint8_t>>& gt_masks,
                                const std::vector<double>& gt_top_heights_m,
                                double tolerance_m = 0.02);

/// Writes the height image as an 8-bit PNG (height as intensity, as in the paper: unobserved
/// black, the floor dark grey, the threshold white), upscaled by `scale` (nearest neighbour),
/// with the detections drawn as rotated rectangles (green) labelled with their scores and the
/// optional ground-truth outlines (red). RGB, written atomically.
/// @throws InputError naming `path` if it cannot be written, or if a mask is not grid-sized
void WriteBevPng(const std::string& path, const BevHeightImage& image,
                 const std::vector<BoxDetection>& detections,
                 const std::vector<std::vector<std::uint8_t>>& gt_masks = {}, int scale = 2);

}  // namespace mirrorcal::pipeline
