// COCO mask mAP on hand-computed cases (pycocotools' COCOeval semantics, see coco.hpp), the RLE
// codecs against hand-encoded strings, and the JSON files round trip.
//
// Most cases use 1-pixel-high images, where a mask is an interval [a, b) of columns and the IoU
// of two intervals is |overlap| / |union| by hand. AP = (sum over the 101 recall points
// r = 0, 0.01, ..., 1 of the monotone precision at the first detection with recall >= r) / 101.
#include "mirrorcal/pipeline/coco.hpp"

#include <gtest/gtest.h>

#include <filesystem>
#include <functional>
#include <fstream>
#include <random>
#include <sstream>

#include <nlohmann/json.hpp>

#include "mirrorcal/geometry/error.hpp"

namespace mirrorcal::pipeline {
namespace {

constexpr int kW = 20;  // interval images: kW x 1
constexpr double kTol = 1e-12;

std::vector<std::uint8_t> Interval(int a, int b, int w = kW) {
  std::vector<std::uint8_t> m(w, 0);
  for (int x = a; x < b; ++x) m[x] = 255;
  return m;
}

CocoGroundTruth Images(std::vector<int> ids, int w = kW, int h = 1) {
  CocoGroundTruth gt;
  for (int id : ids) gt.images.push_back({id, w, h, "im" + std::to_string(id)});
  return gt;
}

void AddGt(CocoGroundTruth& gt, int image, std::vector<std::uint8_t> mask, int category = 1,
           bool crowd = false) {
  CocoAnnotation a;
  a.id = static_cast<int>(gt.annotations.size()) + 1;
  a.image_id = image;
  a.category_id = category;
  a.mask = std::move(mask);
  a.iscrowd = crowd;
  gt.annotations.push_back(std::move(a));
}

CocoDetection Det(int image, std::vector<std::uint8_t> mask, double score, int category = 1) {
  CocoDetection d;
  d.image_id = image;
  d.category_id = category;
  d.mask = std::move(mask);
  d.score = score;
  return d;
}

TEST(CocoIou, HandComputed) {
  EXPECT_NEAR(MaskIou(Interval(1, 11), Interval(0, 10)), 9.0 / 11.0, kTol);
  EXPECT_NEAR(MaskIou(Interval(0, 10), Interval(2, 14)), 8.0 / 14.0, kTol);
  EXPECT_EQ(MaskIou(Interval(0, 5), Interval(5, 10)), 0.0);
  EXPECT_EQ(MaskIou(Interval(0, 0), Interval(0, 0)), 0.0);  // both empty: 0, not NaN
  // Crowd: intersection over the detection's area.
  EXPECT_NEAR(MaskIou(Interval(2, 6), Interval(0, 20), true), 1.0, kTol);
  EXPECT_NEAR(MaskIou(Interval(0, 8), Interval(4, 20), true), 0.5, kTol);
}

TEST(CocoThresholds, AreNumpyLinspace) {
  const std::vector<double> t = CocoIouThresholds();
  ASSERT_EQ(t.size(), 10u);
  EXPECT_EQ(t[0], 0.5);
  EXPECT_NEAR(t[5], 0.75, 1e-15);
  EXPECT_EQ(t[9], 0.95);
}

TEST(CocoEval, PerfectDetectionsScoreOne) {
  CocoGroundTruth gt = Images({1, 2});
  AddGt(gt, 1, Interval(0, 5));
  AddGt(gt, 1, Interval(8, 15));
  AddGt(gt, 2, Interval(3, 9));
  const CocoEvalSummary s =
      EvaluateCoco(gt, {Det(1, Interval(0, 5), 0.3), Det(1, Interval(8, 15), 0.9),
                        Det(2, Interval(3, 9), 0.5)});
  for (double m : s.map) EXPECT_NEAR(m, 1.0, kTol);
  EXPECT_NEAR(s.MeanMap(), 1.0, kTol);
  EXPECT_EQ(s.ground_truths, 3);
  EXPECT_EQ(s.detections, 3);
}

TEST(CocoEval, NoDetectionsScoreZero) {
  CocoGroundTruth gt = Images({1});
  AddGt(gt, 1, Interval(0, 5));
  const CocoEvalSummary s = EvaluateCoco(gt, {});
  EXPECT_EQ(s.MapAt(0.5), 0.0);
  EXPECT_EQ(s.MapAt(0.75), 0.0);
  EXPECT_EQ(s.categories[0].recall[0], 0.0);
}

TEST(CocoEval, ImageWithoutDetectionsCountsItsGroundTruthAsMisses) {
  // Two images with one box each; only image 1 is detected (exactly). n_gt = 2, one TP:
  // rc = [0.5], pr = [1]. Recall points 0 .. 0.50 (51 of them) find index 0 -> 1; 0.51 .. 1 are
  // past the end -> 0. AP = 51 / 101.
  CocoGroundTruth gt = Images({1, 2});
  AddGt(gt, 1, Interval(0, 5));
  AddGt(gt, 2, Interval(0, 5));
  const CocoEvalSummary s = EvaluateCoco(gt, {Det(1, Interval(0, 5), 0.9)});
  EXPECT_NEAR(s.MapAt(0.5), 51.0 / 101.0, kTol);
  EXPECT_NEAR(s.categories[0].recall[0], 0.5, kTol);
}

TEST(CocoEval, EmptyGroundTruthHasNoAp) {
  // No annotation at all: the category is excluded (-1), mAP is -1, whatever was detected.
  CocoGroundTruth gt = Images({1});
  const CocoEvalSummary s = EvaluateCoco(gt, {Det(1, Interval(0, 5), 0.9)});
  EXPECT_EQ(s.MapAt(0.5), -1.0);
  EXPECT_EQ(s.categories[0].ap[0], -1.0);
  EXPECT_EQ(s.MeanMap(), -1.0);
  // An image without ground truth among others: its detections are false positives of the
  // category. Image 1: one box detected at score 0.5; image 2 (no box): a detection at 0.9.
  // Sorted: FP, TP -> rc = [0, 1], pr = [0, 0.5] -> envelope [0.5, 0.5]: every recall point
  // gets 0.5, AP = 0.5.
  CocoGroundTruth gt2 = Images({1, 2});
  AddGt(gt2, 1, Interval(0, 5));
  const CocoEvalSummary s2 =
      EvaluateCoco(gt2, {Det(1, Interval(0, 5), 0.5), Det(2, Interval(0, 5), 0.9)});
  EXPECT_NEAR(s2.MapAt(0.5), 0.5, 1e-12);
}

TEST(CocoEval, CategoryWithoutGroundTruthIsExcludedFromTheMean) {
  CocoGroundTruth gt = Images({1});
  gt.categories = {{1, "box"}, {2, "ball"}, {3, "cone"}};
  AddGt(gt, 1, Interval(0, 5), 1);
  AddGt(gt, 1, Interval(10, 15), 2);
  // Category 1 detected exactly (AP 1), category 2 missed (AP 0), category 3 has no ground
  // truth but a detection (excluded), category 9 is unknown (ignored). mAP = (1 + 0) / 2.
  const CocoEvalSummary s = EvaluateCoco(
      gt, {Det(1, Interval(0, 5), 0.9, 1), Det(1, Interval(0, 5), 0.9, 3), Det(1, Interval(10, 15), 0.9, 9)});
  EXPECT_NEAR(s.MapAt(0.5), 0.5, kTol);
  ASSERT_EQ(s.categories.size(), 3u);
  EXPECT_NEAR(s.categories[0].ap[0], 1.0, kTol);
  EXPECT_EQ(s.categories[1].ap[0], 0.0);
  EXPECT_EQ(s.categories[2].ap[0], -1.0);
  EXPECT_EQ(s.detections, 2);  // category 9 is not scored
}

TEST(CocoEval, DuplicatesAreFalsePositives) {
  // Two boxes g1 = [0,5), g2 = [10,15). d1 (0.9) on g1, d2 (0.8) a duplicate of g1, d3 (0.7)
  // on g2. TP = [1, 1, 2], FP = [0, 1, 1]: rc = [.5, .5, 1], pr = [1, .5, 2/3] -> envelope
  // [1, 2/3, 2/3]. Recall 0 .. 0.5 (51 points) -> 1; 0.51 .. 1 (50 points) -> index 2 -> 2/3.
  // AP = (51 + 50 * 2/3) / 101.
  CocoGroundTruth gt = Images({1});
  AddGt(gt, 1, Interval(0, 5));
  AddGt(gt, 1, Interval(10, 15));
  const CocoEvalSummary s = EvaluateCoco(
      gt, {Det(1, Interval(0, 5), 0.9), Det(1, Interval(0, 5), 0.8), Det(1, Interval(10, 15), 0.7)});
  EXPECT_NEAR(s.MapAt(0.5), (51.0 + 50.0 * 2.0 / 3.0) / 101.0, 1e-12);
  EXPECT_EQ(s.categories[0].true_positives[0], 2);
  // A lower-scored duplicate after every true positive costs nothing: rc = [1, 1], pr = [1, .5].
  CocoGroundTruth one = Images({1});
  AddGt(one, 1, Interval(0, 5));
  EXPECT_NEAR(EvaluateCoco(one, {Det(1, Interval(0, 5), 0.9), Det(1, Interval(0, 5), 0.8)}).MapAt(0.5),
              1.0, kTol);
}

TEST(CocoEval, ScoreTiesKeepInputOrder) {
  // g1 = [0,5), g2 = [10,15). Two detections with the same score: a false positive [5,9) and
  // a true positive on g1. Listed FP first: rc = [0, .5], pr = [0, .5] -> envelope [.5, .5];
  // recall 0 (index 0) and 0.01 .. 0.5 (index 1) -> 0.5, 51 points: AP = 25.5 / 101.
  // Listed TP first: rc = [.5, .5], pr = [1, .5] -> 51 points at 1: AP = 51 / 101.
  CocoGroundTruth gt = Images({1});
  AddGt(gt, 1, Interval(0, 5));
  AddGt(gt, 1, Interval(10, 15));
  const CocoDetection fp = Det(1, Interval(5, 9), 0.5), tp = Det(1, Interval(0, 5), 0.5);
  EXPECT_NEAR(EvaluateCoco(gt, {fp, tp}).MapAt(0.5), 25.5 / 101.0, kTol);
  EXPECT_NEAR(EvaluateCoco(gt, {tp, fp}).MapAt(0.5), 51.0 / 101.0, kTol);
}

TEST(CocoEval, ScoreTiesAcrossImagesFollowImageIdOrder) {
  // Image 1: a false positive at 0.5; image 2: a true positive at 0.5; one box in each image.
  // The images' detections are concatenated in ascending image id, then sorted stably:
  // FP, TP -> rc = [0, .5], pr = [0, .5] -> AP = 25.5 / 101, whatever order the images and the
  // detections are listed in.
  for (const std::vector<int>& ids : {std::vector<int>{1, 2}, std::vector<int>{2, 1}}) {
    CocoGroundTruth gt = Images(ids);
    AddGt(gt, 1, Interval(0, 5));
    AddGt(gt, 2, Interval(0, 5));
    const CocoDetection fp = Det(1, Interval(10, 15), 0.5), tp = Det(2, Interval(0, 5), 0.5);
    EXPECT_NEAR(EvaluateCoco(gt, {fp, tp}).MapAt(0.5), 25.5 / 101.0, kTol);
    EXPECT_NEAR(EvaluateCoco(gt, {tp, fp}).MapAt(0.5), 25.5 / 101.0, kTol);
  }
}

TEST(CocoEval, ADetectionOverlappingTwoBoxesTakesTheBestAndMatchingIsGreedy) {
  // g1 = [0,10), g2 = [2,14). d1 = [1,11) (0.9): IoU 9/11 = 0.818 with g1, 9/13 = 0.692 with
  // g2 -> g1. d2 = [0,10) (0.8): g1 is taken; g2 at 8/14 = 0.571.
  // t = 0.50: d2 -> g2, both TP: AP = 1.
  // t = 0.75: d1 -> g1 (0.818), d2 has nothing >= 0.75 left: TP, FP -> rc = [.5, .5],
  // pr = [1, .5]: AP = 51 / 101 (an optimal assignment would do no better here, but the
  // greedy order is what COCO scores).
  CocoGroundTruth gt = Images({1});
  AddGt(gt, 1, Interval(0, 10));
  AddGt(gt, 1, Interval(2, 14));
  const CocoEvalSummary s =
      EvaluateCoco(gt, {Det(1, Interval(1, 11), 0.9), Det(1, Interval(0, 10), 0.8)});
  EXPECT_NEAR(s.MapAt(0.5), 1.0, kTol);
  EXPECT_NEAR(s.MapAt(0.75), 51.0 / 101.0, kTol);
}

TEST(CocoEval, AnIouTieGoesToTheLaterGroundTruth) {
  // g1 = [0,10), g2 = [2,12). d1 = [1,11) (0.9) has IoU 9/11 with both: pycocotools keeps the
  // later one (g2). d2 = [0,10) (0.8) then takes g1 at IoU 1: at t = 0.75 both are TP, AP = 1.
  // (Had the tie gone to g1, d2 would be left with g2 at 8/12 < 0.75: AP = 51/101.)
  CocoGroundTruth gt = Images({1});
  AddGt(gt, 1, Interval(0, 10));
  AddGt(gt, 1, Interval(2, 12));
  const CocoEvalSummary s =
      EvaluateCoco(gt, {Det(1, Interval(1, 11), 0.9), Det(1, Interval(0, 10), 0.8)});
  EXPECT_NEAR(s.MapAt(0.75), 1.0, kTol);
}

TEST(CocoEval, RecallStepsOfThe101PointInterpolation) {
  // Three boxes; detections by descending score TP, FP, TP, FP, TP.
  // TP = [1,1,2,2,3], FP = [0,1,1,2,2]: rc = [1/3, 1/3, 2/3, 2/3, 1],
  // pr = [1, 1/2, 2/3, 1/2, 3/5] -> envelope [1, 2/3, 2/3, 3/5, 3/5].
  // Recall points 0 .. 0.33 (34) -> index 0 -> 1; 0.34 .. 0.66 (33) -> index 2 -> 2/3;
  // 0.67 .. 1.00 (34) -> index 4 -> 3/5. AP = (34 + 33 * 2/3 + 34 * 3/5) / 101 = 76.4 / 101.
  // (VOC's 11-point AP would be (4 + 3 * 2/3 + 4 * 3/5) / 11 = 8.4 / 11: a different number.)
  CocoGroundTruth gt = Images({1});
  AddGt(gt, 1, Interval(0, 3));
  AddGt(gt, 1, Interval(5, 8));
  AddGt(gt, 1, Interval(10, 13));
  const CocoEvalSummary s = EvaluateCoco(
      gt, {Det(1, Interval(0, 3), 0.9), Det(1, Interval(15, 17), 0.8), Det(1, Interval(5, 8), 0.7),
           Det(1, Interval(17, 19), 0.6), Det(1, Interval(10, 13), 0.5)});
  EXPECT_NEAR(s.MapAt(0.5), 76.4 / 101.0, 1e-12);
  EXPECT_NEAR(s.categories[0].recall[0], 1.0, kTol);
}

TEST(CocoEval, ThresholdsSeparateLooseFromTightMasks) {
  // One box [0,25); the detection [0,17) has IoU 17/25 = 0.68: a hit at 0.50, 0.55, 0.60,
  // 0.65, a miss from 0.70 on. The COCO mean over 0.50:0.05:0.95 is 4 of 10 = 0.4.
  CocoGroundTruth gt = Images({1}, 25);
  AddGt(gt, 1, Interval(0, 25, 25));
  const CocoEvalSummary s = EvaluateCoco(gt, {Det(1, Interval(0, 17, 25), 0.9)});
  EXPECT_NEAR(s.MapAt(0.5), 1.0, kTol);
  EXPECT_EQ(s.MapAt(0.75), 0.0);
  EXPECT_NEAR(s.MeanMap(), 0.4, kTol);
}

TEST(CocoEval, MaxDetectionsPerImage) {
  // The only true positive has the lowest of three scores; with 2 detections per image it is
  // cut: AP 0. With the default 100: FP, FP, TP -> rc = [0, 0, 1], pr = [0, 0, 1/3] ->
  // envelope 1/3 everywhere: AP = 1/3.
  CocoGroundTruth gt = Images({1});
  AddGt(gt, 1, Interval(0, 5));
  const std::vector<CocoDetection> d = {Det(1, Interval(10, 12), 0.9), Det(1, Interval(12, 14), 0.8),
                                        Det(1, Interval(0, 5), 0.1)};
  CocoEvalOptions two;
  two.max_detections = 2;
  const CocoEvalSummary cut = EvaluateCoco(gt, d, two);
  EXPECT_EQ(cut.MapAt(0.5), 0.0);
  EXPECT_EQ(cut.detections, 2);
  EXPECT_NEAR(EvaluateCoco(gt, d).MapAt(0.5), 1.0 / 3.0, 1e-12);
}

TEST(CocoEval, CrowdGroundTruthAbsorbsDetections) {
  // A box [0,5) and a crowd region [8,20). d1 (0.9) lies in the crowd (IoU = 1 by the crowd
  // rule): ignored, neither TP nor FP. d2 (0.8) on the box: TP. rc = [0, 1], pr = [0, 1] ->
  // envelope [1, 1]: AP = 1. Without the crowd annotation d1 would be a FP: AP = 0.5.
  CocoGroundTruth gt = Images({1});
  AddGt(gt, 1, Interval(8, 20), 1, /*crowd=*/true);
  AddGt(gt, 1, Interval(0, 5));
  const std::vector<CocoDetection> d = {Det(1, Interval(10, 14), 0.9), Det(1, Interval(0, 5), 0.8)};
  const CocoEvalSummary s = EvaluateCoco(gt, d);
  EXPECT_NEAR(s.MapAt(0.5), 1.0, kTol);
  EXPECT_EQ(s.ground_truths, 1);
  gt.annotations.erase(gt.annotations.begin());
  EXPECT_NEAR(EvaluateCoco(gt, d).MapAt(0.5), 0.5, 1e-12);
}

TEST(CocoEval, RandomTrialsStayInRangeAndPerfectIsOne) {
  std::mt19937 rng(7);
  for (int trial = 0; trial < 50; ++trial) {
    CocoGroundTruth gt = Images({1, 2, 3}, 12, 8);
    std::vector<CocoDetection> perfect, noisy;
    std::uniform_int_distribution<int> coord(0, 11), rows(0, 7), count(0, 3);
    std::uniform_real_distribution<double> score(0.0, 1.0);
    auto rect = [&](int x0, int y0, int x1, int y1) {
      std::vector<std::uint8_t> m(12 * 8, 0);
      for (int y = std::min(y0, y1); y <= std::max(y0, y1); ++y)
        for (int x = std::min(x0, x1); x <= std::max(x0, x1); ++x) m[y * 12 + x] = 255;
      return m;
    };
    for (int image = 1; image <= 3; ++image) {
      for (int k = count(rng); k > 0; --k) {
        auto m = rect(coord(rng), rows(rng), coord(rng), rows(rng));
        AddGt(gt, image, m);
        perfect.push_back(Det(image, m, score(rng)));
      }
      for (int k = count(rng); k > 0; --k)
        noisy.push_back(Det(image, rect(coord(rng), rows(rng), coord(rng), rows(rng)), score(rng)));
    }
    const CocoEvalSummary s = EvaluateCoco(gt, noisy);
    for (double m : s.map) {
      if (gt.annotations.empty()) {
        EXPECT_EQ(m, -1.0);
      } else {
        EXPECT_GE(m, 0.0);
        EXPECT_LE(m, 1.0);
      }
    }
    // Exact masks score 1 (overlapping boxes may make a greedy match take the wrong twin only
    // when two boxes are identical, and then either twin gives IoU 1).
    if (!gt.annotations.empty()) {
      EXPECT_NEAR(EvaluateCoco(gt, perfect).MeanMap(), 1.0, kTol);
    }
    // Adding false positives below every score never raises the AP.
    std::vector<CocoDetection> more = perfect;
    more.push_back(Det(1, rect(0, 0, 0, 0), -1.0));
    if (!gt.annotations.empty()) {
      EXPECT_LE(EvaluateCoco(gt, more).MeanMap(), EvaluateCoco(gt, perfect).MeanMap() + kTol);
    }
  }
}

TEST(CocoEval, BadInputIsNamed) {
  CocoGroundTruth gt = Images({1});
  AddGt(gt, 1, Interval(0, 5));
  try {
    EvaluateCoco(gt, {Det(7, Interval(0, 5), 0.5)});
    FAIL();
  } catch (const InputError& e) {
    EXPECT_EQ(e.field(), "detections[0].image_id");
  }
  try {
    EvaluateCoco(gt, {Det(1, Interval(0, 5, 10), 0.5)});
    FAIL();
  } catch (const InputError& e) {
    EXPECT_EQ(e.field(), "detections[0].mask");
  }
  try {
    EvaluateCoco(gt, {Det(1, Interval(0, 5), std::nan(""))});
    FAIL();
  } catch (const InputError& e) {
    EXPECT_EQ(e.field(), "detections[0].score");
  }
  CocoEvalOptions o;
  o.iou_thresholds = {0.5, 1.5};
  try {
    EvaluateCoco(gt, {}, o);
    FAIL();
  } catch (const InputError& e) {
    EXPECT_EQ(e.field(), "iou_thresholds");
  }
  CocoGroundTruth dup = Images({1, 1});
  EXPECT_THROW(EvaluateCoco(dup, {}), InputError);
}

// ---------------------------------------------------------------------------------------------
// RLE

TEST(CocoRle, ColumnMajorStartingWithZeros) {
  // 3 x 2 mask, rows [0 1 1] and [1 1 0]. Column-major pixel order: (0,0)=0 (0,1)=1 | (1,0)=1
  // (1,1)=1 | (2,0)=1 (2,1)=0 -> 0 1 1 1 1 0 -> counts [1, 4, 1].
  const std::vector<std::uint8_t> m = {0, 255, 255, 255, 255, 0};
  EXPECT_EQ(EncodeRle(m, 3, 2), (std::vector<std::uint32_t>{1, 4, 1}));
  // A mask starting with a one has a leading zero-length run.
  EXPECT_EQ(EncodeRle({1, 1, 1, 1}, 2, 2), (std::vector<std::uint32_t>{0, 4}));
  EXPECT_EQ(EncodeRle({0, 0, 0, 0}, 2, 2), (std::vector<std::uint32_t>{4}));
  EXPECT_EQ(DecodeRle({1, 4, 1}, 3, 2), m);
  EXPECT_EQ(MaskBbox(m, 3, 2), (std::vector<double>{0, 0, 3, 2}));
  EXPECT_EQ(MaskBbox({0, 0, 0, 255, 255, 0}, 3, 2), (std::vector<double>{0, 1, 2, 1}));
  EXPECT_EQ(MaskBbox({0, 0, 0, 0}, 2, 2), (std::vector<double>{0, 0, 0, 0}));
  EXPECT_THROW(DecodeRle({1, 4}, 3, 2), InputError);
}

TEST(CocoRle, CompressedStringsByHand) {
  // rleToString: 0 -> '0', 5 -> '5', 3 -> '3'.
  EXPECT_EQ(CompressRle({0, 5, 3}), "053");
  // 10 -> 58 ':'; 40 = 0b1'01000: low 5 bits 8 with the continuation bit (8 | 32) + 48 = 'X',
  // then 1 -> '1'.
  EXPECT_EQ(CompressRle({10, 40}), ":X1");
  // From the fourth count on the difference to the count two before: 2 - 3 = -1 -> low 5 bits
  // 31 with the sign bit set and nothing left -> 31 + 48 = 'O'.
  EXPECT_EQ(CompressRle({5, 3, 7, 2}), "537O");
  EXPECT_EQ(DecompressRle("537O"), (std::vector<std::uint32_t>{5, 3, 7, 2}));
  EXPECT_EQ(DecompressRle(":X1"), (std::vector<std::uint32_t>{10, 40}));
  EXPECT_THROW(DecompressRle("5 3"), InputError);  // ' ' is outside 48..111
  EXPECT_THROW(DecompressRle("X"), InputError);    // continuation bit at the end
}

TEST(CocoRle, RandomRoundTrips) {
  std::mt19937 rng(3);
  for (int trial = 0; trial < 200; ++trial) {
    const int w = 1 + static_cast<int>(rng() % 40), h = 1 + static_cast<int>(rng() % 40);
    std::vector<std::uint8_t> m(static_cast<std::size_t>(w) * h);
    const unsigned density = rng() % 4;
    for (auto& v : m) v = (rng() % 4) < density ? 255 : 0;
    const auto counts = EncodeRle(m, w, h);
    EXPECT_EQ(DecodeRle(counts, w, h), m);
    EXPECT_EQ(DecompressRle(CompressRle(counts)), counts);
  }
  // Long runs (multi-character numbers, large negative differences).
  const std::vector<std::uint32_t> c = {100000, 3, 1, 250000, 7, 99999, 0, 1};
  EXPECT_EQ(DecompressRle(CompressRle(c)), c);
}

// ---------------------------------------------------------------------------------------------
// Files

std::filesystem::path TmpDir(const std::string& name) {
  const std::filesystem::path d = std::filesystem::path(MIRRORCAL_TEST_TMP_DIR) / "coco" / name;
  std::filesystem::remove_all(d);
  std::filesystem::create_directories(d);
  return d;
}

CocoGroundTruth TwoImageSet() {
  CocoGroundTruth gt = Images({3, 5}, 7, 4);
  auto rect = [](int x0, int y0, int x1, int y1) {
    std::vector<std::uint8_t> m(7 * 4, 0);
    for (int y = y0; y <= y1; ++y)
      for (int x = x0; x <= x1; ++x) m[y * 7 + x] = 255;
    return m;
  };
  AddGt(gt, 3, rect(0, 0, 2, 1));
  AddGt(gt, 3, rect(4, 1, 6, 3));
  AddGt(gt, 5, rect(1, 2, 5, 3));
  return gt;
}

TEST(CocoFiles, GroundTruthAndResultsRoundTrip) {
  const auto dir = TmpDir("roundtrip");
  const CocoGroundTruth gt = TwoImageSet();
  std::vector<CocoDetection> dets = {Det(3, gt.annotations[0].mask, 0.123456789012345678),
                                     Det(5, gt.annotations[1].mask, 1.0 / 3.0)};
  dets[1].image_id = 3;
  dets.push_back(Det(5, gt.annotations[2].mask, 0.75));
  WriteCocoGroundTruth((dir / "gt.json").string(), gt);
  WriteCocoResults((dir / "dt.json").string(), gt.images, dets);

  const CocoGroundTruth gt2 = ReadCocoGroundTruth((dir / "gt.json").string());
  ASSERT_EQ(gt2.images.size(), 2u);
  ASSERT_EQ(gt2.annotations.size(), 3u);
  for (std::size_t i = 0; i < 3; ++i) {
    EXPECT_EQ(gt2.annotations[i].mask, gt.annotations[i].mask);
    EXPECT_EQ(gt2.annotations[i].id, gt.annotations[i].id);
    EXPECT_EQ(gt2.annotations[i].image_id, gt.annotations[i].image_id);
  }
  ASSERT_EQ(gt2.categories.size(), 1u);
  EXPECT_EQ(gt2.categories[0].name, "box");
  const std::vector<CocoDetection> dets2 = ReadCocoResults((dir / "dt.json").string(), gt2.images);
  ASSERT_EQ(dets2.size(), dets.size());
  for (std::size_t i = 0; i < dets.size(); ++i) {
    EXPECT_EQ(dets2[i].mask, dets[i].mask);
    EXPECT_EQ(dets2[i].score, dets[i].score);  // bit-exact
  }
  const CocoEvalSummary a = EvaluateCoco(gt, dets), b = EvaluateCoco(gt2, dets2);
  EXPECT_EQ(a.map, b.map);

  // The file is COCO's: uncompressed column-major RLE with size [h, w], area, bbox, iscrowd.
  std::ifstream f(dir / "gt.json");
  const nlohmann::json doc = nlohmann::json::parse(f);
  const auto& ann = doc["annotations"][1];  // rows 1..3, columns 4..6 of a 7 x 4 image
  EXPECT_EQ(ann["segmentation"]["size"], nlohmann::json({4, 7}));
  // Column-major: 4 columns of 4 zeros + row 0 of column 4 = 17 zeros, then rows 1..3 (3 ones),
  // 1 zero (row 0 of column 5), 3 ones, 1 zero, 3 ones.
  EXPECT_EQ(ann["segmentation"]["counts"], nlohmann::json({17, 3, 1, 3, 1, 3}));
  EXPECT_EQ(ann["area"].get<double>(), 9.0);
  EXPECT_EQ(ann["bbox"], nlohmann::json({4.0, 1.0, 3.0, 3.0}));
  EXPECT_EQ(ann["iscrowd"], 0);
  EXPECT_EQ(doc["categories"][0]["id"], 1);
  std::ifstream g(dir / "dt.json");
  const nlohmann::json res = nlohmann::json::parse(g);
  ASSERT_TRUE(res.is_array());
  EXPECT_TRUE(res[0]["segmentation"]["counts"].is_string());  // compressed, as loadRes wants
  EXPECT_EQ(res[0]["image_id"], 3);
}

TEST(CocoFiles, ReadErrorsNameFileAndField) {
  const auto dir = TmpDir("errors");
  auto write = [&](const std::string& name, const std::string& text) {
    std::ofstream((dir / name).string()) << text;
    return (dir / name).string();
  };
  auto field_of = [](const std::function<void()>& f) -> std::string {
    try {
      f();
    } catch (const InputError& e) {
      return e.field();
    }
    return "<no error>";
  };
  const std::string images = R"("images":[{"id":1,"width":3,"height":2}],"categories":[{"id":1,"name":"box"}])";
  const std::string missing = write("missing.json", "{" + images + R"(,"annotations":[{"id":1,"image_id":1,"category_id":1}]})");
  EXPECT_EQ(field_of([&] { ReadCocoGroundTruth(missing); }), "annotations[0].segmentation");
  try {
    ReadCocoGroundTruth(missing);
  } catch (const InputError& e) {
    EXPECT_EQ(e.source(), missing);
  }
  const std::string size = write("size.json", "{" + images + R"(,"annotations":[{"id":1,"image_id":1,"category_id":1,"segmentation":{"counts":[6],"size":[3,2]}}]})");
  EXPECT_EQ(field_of([&] { ReadCocoGroundTruth(size); }), "annotations[0].segmentation.size");
  const std::string sum = write("sum.json", "{" + images + R"(,"annotations":[{"id":1,"image_id":1,"category_id":1,"segmentation":{"counts":[1,2],"size":[2,3]}}]})");
  EXPECT_EQ(field_of([&] { ReadCocoGroundTruth(sum); }), "annotations[0].segmentation.counts");
  const std::string poly = write("poly.json", "{" + images + R"(,"annotations":[{"id":1,"image_id":1,"category_id":1,"segmentation":[[0,0,1,0,1,1]]}]})");
  EXPECT_EQ(field_of([&] { ReadCocoGroundTruth(poly); }), "annotations[0].segmentation");
  const std::string unknown = write("unknown.json", "{" + images + R"(,"annotations":[{"id":1,"image_id":9,"category_id":1,"segmentation":{"counts":[6],"size":[2,3]}}]})");
  EXPECT_EQ(field_of([&] { ReadCocoGroundTruth(unknown); }), "annotations[0].image_id");
  const std::string no_images = write("noimages.json", R"({"annotations":[],"categories":[]})");
  EXPECT_EQ(field_of([&] { ReadCocoGroundTruth(no_images); }), "images");
  const std::string bad_json = write("bad.json", "{\"images\": [");
  EXPECT_EQ(field_of([&] { ReadCocoGroundTruth(bad_json); }), "<json>");
  EXPECT_EQ(field_of([&] { ReadCocoGroundTruth((dir / "absent.json").string()); }), "<file>");

  const std::vector<CocoImage> ims = {{1, 3, 2, ""}};
  const std::string score = write("score.json", R"([{"image_id":1,"category_id":1,"segmentation":{"counts":"6","size":[2,3]},"score":"high"}])");
  EXPECT_EQ(field_of([&] { ReadCocoResults(score, ims); }), "[0].score");
  const std::string rle = write("rle.json", R"([{"image_id":1,"category_id":1,"segmentation":{"counts":"6 ","size":[2,3]},"score":0.5}])");
  EXPECT_EQ(field_of([&] { ReadCocoResults(rle, ims); }), "[0].segmentation.counts");
  const std::string ok = write("ok.json", R"([{"image_id":1,"category_id":1,"segmentation":{"counts":"15","size":[2,3]},"score":0.5}])");
  const auto dets = ReadCocoResults(ok, ims);
  ASSERT_EQ(dets.size(), 1u);
  // counts [1, 5]: pixel 0 (row 0, col 0) off, the rest on.
  EXPECT_EQ(dets[0].mask, (std::vector<std::uint8_t>{0, 255, 255, 255, 255, 255}));
}

TEST(CocoFiles, WriteRejectsBadInputBeforeWriting) {
  const auto dir = TmpDir("write");
  CocoGroundTruth gt = TwoImageSet();
  gt.annotations[1].id = gt.annotations[0].id;
  EXPECT_THROW(WriteCocoGroundTruth((dir / "gt.json").string(), gt), InputError);
  EXPECT_FALSE(std::filesystem::exists(dir / "gt.json"));
  EXPECT_THROW(WriteCocoResults((dir / "dt.json").string(), gt.images, {Det(4, {}, 0.5)}), InputError);
  EXPECT_FALSE(std::filesystem::exists(dir / "dt.json"));
}

}  // namespace
}  // namespace mirrorcal::pipeline
