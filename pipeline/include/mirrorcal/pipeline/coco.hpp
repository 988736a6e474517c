#pragma once
/// @file coco.hpp
/// COCO-style instance-mask evaluation (mAP) and COCO JSON files, for scoring the BEV box
/// detector (Table I of the paper) exactly as pycocotools' COCOeval scores `iouType="segm"`.
///
/// Masks are binary images of their image's size: row-major, width x height bytes, non-zero
/// inside. Pixel (col x, row y) is byte y * width + x, row 0 at the top (datasets::BevGrid's
/// layout, and COCO's image coordinates).
///
/// The evaluation (pycocotools/cocoeval.py, evaluateImg + accumulate, area range "all"):
///  - per image and category, detections sorted by score descending with a *stable* sort (ties
///    keep their input order, as numpy's mergesort), at most max_detections per image;
///  - for each IoU threshold t, each detection in that order is matched greedily to the
///    not-yet-matched ground truth of highest mask IoU >= t (an IoU tie goes to the later
///    ground truth, as pycocotools' `if ious < iou: continue` does); unmatched detections,
///    duplicates included, are false positives; crowd ground truth (iscrowd = 1) is "ignored":
///    its IoU is intersection / detection area, it can absorb any number of detections, and
///    those detections count neither way;
///  - per category, the detections of all images (ascending image id, each image's sorted list)
///    are sorted again by score (stable) and the cumulative TP / FP give
///    recall = TP / n_gt and precision = TP / (TP + FP + eps), eps = 2^-52 (np.spacing(1));
///    precision is made monotone (max to the right) and sampled at the 101 recall points
///    0, 0.01, ..., 1 (the first detection with recall >= r; 0 when recall never reaches r);
///    AP = mean of the 101 samples;
///  - a category without (non-crowd) ground truth has no AP (-1 in pycocotools) and is left out;
///    mAP = mean AP over the other categories (-1 when there is none). Images without
///    detections count their ground truth as misses.

#include <cstdint>
#include <string>
#include <vector>

namespace mirrorcal::pipeline {

/// An image of the data set (a BEV grid of one frame).
struct CocoImage {
  int id = 0;             ///< unique, >= 0
  int width_px = 0;       ///< > 0
  int height_px = 0;      ///< > 0
  std::string file_name;  ///< informational (COCO requires the key)
};

struct CocoCategory {
  int id = 1;
  std::string name = "box";
};

/// A ground-truth instance.
struct CocoAnnotation {
  int id = 0;  ///< unique, >= 1 (COCO's convention); WriteCocoGroundTruth requires it
  int image_id = 0;
  int category_id = 1;
  std::vector<std::uint8_t> mask;  ///< the image's width x height, row-major, non-zero inside
  bool iscrowd = false;
};

/// The ground truth of a data set.
struct CocoGroundTruth {
  std::vector<CocoImage> images;
  std::vector<CocoCategory> categories = {CocoCategory{}};
  std::vector<CocoAnnotation> annotations;
};

/// A detected instance (one entry of a COCO results file).
struct CocoDetection {
  int image_id = 0;
  int category_id = 1;
  std::vector<std::uint8_t> mask;  ///< the image's width x height, row-major, non-zero inside
  double score = 0.0;              ///< finite; higher = more confident
};

/// The IoU thresholds of COCO: numpy.linspace(0.5, 0.95, 10) as pycocotools computes them
/// (0.5 + k * step with step = 0.45 / 9, the last exactly 0.95).
std::vector<double> CocoIouThresholds();

struct CocoEvalOptions {
  /// IoU thresholds, each in (0, 1] (pycocotools clamps a threshold of 1 to 1 - 1e-10).
  std::vector<double> iou_thresholds = CocoIouThresholds();
  int max_detections = 100;  ///< per image (COCO's maxDets[-1]), > 0
  /// "" or "<field>: <reason>" for the first field out of range (geometry/error.hpp).
  std::string Validate() const;
};

/// AP of one category.
struct CocoCategoryResult {
  int category_id = 0;
  int ground_truths = 0;  ///< non-crowd ground-truth instances
  int detections = 0;     ///< detections kept (after max_detections per image)
  std::vector<double> ap;      ///< per threshold; -1 when the category has no ground truth
  std::vector<double> recall;  ///< per threshold: final recall; -1 without ground truth
  std::vector<int> true_positives;  ///< per threshold
};

struct CocoEvalSummary {
  std::vector<double> iou_thresholds;
  std::vector<double> map;  ///< per threshold: mean AP over categories with ground truth, or -1
  std::vector<CocoCategoryResult> categories;  ///< in the order of CocoGroundTruth::categories
  int images = 0;
  int ground_truths = 0;  ///< non-crowd, over all categories
  int detections = 0;     ///< scored (known image and category, within max_detections)

  /// The mAP at threshold t (within 1e-9 of one of iou_thresholds); LogicError otherwise.
  double MapAt(double t) const;
  /// Mean of `map` over the thresholds (COCO's AP@[.50:.95] when the thresholds are COCO's);
  /// -1 when no category has ground truth.
  double MeanMap() const;
};

/// Scores `detections` against `gt` as pycocotools' COCOeval (segm, area "all") does; see the
/// file comment. Detections of a category not in gt.categories are ignored (pycocotools
/// evaluates the ground truth's categories only).
/// @throws InputError("<coco>", field) for duplicate image / category / annotation ids, an
///         annotation or detection on an unknown image, a mask of the wrong size, a non-finite
///         score, or invalid options ("<options>")
CocoEvalSummary EvaluateCoco(const CocoGroundTruth& gt, const std::vector<CocoDetection>& detections,
                             const CocoEvalOptions& options = {});

/// Mask IoU as pycocotools' maskUtils.iou: |a and b| / |a or b| (0 when both are empty); for a
/// crowd ground truth |a and b| / |a| (0 when `a` is empty). `a` is the detection.
/// Sizes must match (LogicError otherwise).
double MaskIou(const std::vector<std::uint8_t>& a, const std::vector<std::uint8_t>& b,
               bool b_is_crowd = false);

// ---------------------------------------------------------------------------------------------
// Run-length encoding (pycocotools' maskApi.c)

/// COCO's uncompressed RLE of a row-major mask: run lengths over the pixels in COLUMN-major
/// (Fortran) order, x outer, y inner, alternating 0-runs and 1-runs and starting with a run of
/// zeros (possibly of length 0). The lengths sum to width * height.
std::vector<std::uint32_t> EncodeRle(const std::vector<std::uint8_t>& mask, int width_px,
                                     int height_px);
/// The row-major mask (0 / 255) of an uncompressed RLE.
/// @throws InputError(source, field) when the counts do not sum to width * height
std::vector<std::uint8_t> DecodeRle(const std::vector<std::uint32_t>& counts, int width_px,
                                    int height_px, const std::string& source = "<rle>",
                                    const std::string& field = "counts");
/// COCO's compressed RLE string (maskApi.c rleToString): each count as a LEB128-like signed
/// number, 5 data bits and a continuation bit per character, in ASCII 48..111; counts from the
/// fourth on are stored as the difference to the count two before.
std::string CompressRle(const std::vector<std::uint32_t>& counts);
/// The inverse of CompressRle (rleFrString).
/// @throws InputError(source, field) on a character outside 48..111, a truncated number or a
///         negative count
std::vector<std::uint32_t> DecompressRle(const std::string& text, const std::string& source = "<rle>",
                                         const std::string& field = "counts");

/// Bounding box of a mask as pycocotools' toBbox: [x, y, w, h] in pixels, x = first column,
/// y = first row, w = last column - x + 1 (all 0 for an empty mask).
std::vector<double> MaskBbox(const std::vector<std::uint8_t>& mask, int width_px, int height_px);

// ---------------------------------------------------------------------------------------------
// COCO JSON files

/// Writes the ground truth as a COCO instances file: "info", "licenses" ([]), "images" (id,
/// width, height, file_name), "annotations" (id, image_id, category_id, segmentation as
/// uncompressed RLE {"counts": [...], "size": [h, w]}, area (pixels), bbox [x, y, w, h],
/// iscrowd) and "categories" (id, name, supercategory). pycocotools' COCO() reads it (annToRLE
/// accepts uncompressed RLE for ground truth). Written atomically.
/// @throws InputError naming the field of a bad input (as EvaluateCoco), or the file on I/O
///         failure
void WriteCocoGroundTruth(const std::string& path, const CocoGroundTruth& gt);

/// Reads a COCO instances file with RLE segmentations, uncompressed (counts a list) or
/// compressed (counts a string). Polygons are not supported.
/// @throws InputError(path, field) naming the field, e.g. "annotations[3].segmentation.size"
CocoGroundTruth ReadCocoGroundTruth(const std::string& path);

/// Writes detections as a COCO results file: [{image_id, category_id, segmentation, score}],
/// the segmentation as *compressed* RLE {"size": [h, w], "counts": "<string>"}, because
/// pycocotools' loadRes accepts only compressed RLE for segmentation results. Scores keep full
/// double precision (they read back equal). `images` gives each image's size.
/// @throws InputError as EvaluateCoco for a detection on an unknown image or of the wrong size,
///         or naming the file on I/O failure
void WriteCocoResults(const std::string& path, const std::vector<CocoImage>& images,
                      const std::vector<CocoDetection>& detections);

/// Reads a COCO results file (segmentation in either RLE form), checking each mask's size
/// against its image in `images`.
/// @throws InputError(path, field), e.g. "[2].score"
std::vector<CocoDetection> ReadCocoResults(const std::string& path,
                                           const std::vector<CocoImage>& images);

}  // namespace mirrorcal::pipeline
