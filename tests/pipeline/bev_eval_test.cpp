// The BEV detector and target coverage on simulated evaluation-set frames (GenerateEvalSet at
// decimation 2, 2 scenes x 4 frames; heavy: it renders the cell): with two sensors the boxes are
// found with their footprints, and the reflection raises the coverage and the mask IoU of the
// boxes the arm occludes in the direct view.
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <iostream>

#include "mirrorcal/datasets/capture_io.hpp"
#include "mirrorcal/datasets/eval_set.hpp"
#include "mirrorcal/pipeline/bev.hpp"
#include "mirrorcal/pipeline/fusion.hpp"

namespace mirrorcal::pipeline {
namespace {

namespace fs = std::filesystem;

double Iou(const std::vector<std::uint8_t>& a, const std::vector<std::uint8_t>& b) {
  std::size_t inter = 0, uni = 0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    inter += a[i] && b[i];
    uni += a[i] || b[i];
  }
  return uni ? static_cast<double>(inter) / static_cast<double>(uni) : 0.0;
}

struct Scores {
  std::size_t gt = 0, matched = 0, false_positives = 0, frames = 0;
  double iou_sum = 0;
  double occluded_coverage_sum = 0;
  double occluded_iou_sum = 0;  // best IoU of a detection with each occluded box (0: none)
  std::size_t occluded = 0;
};

const std::vector<PointSource> kDirect = {PointSource::kDirect};
const std::vector<PointSource> kDirectReflection = {PointSource::kDirect, PointSource::kViaMirror,
                                                    PointSource::kDirectInTilted};
const std::vector<PointSource> kTwoSensors = {PointSource::kDirect, PointSource::kSecondSensor};

// Generates the set (per process: CTest runs each test in its own) and scores one strategy.
class BevEvalTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::path(MIRRORCAL_TEST_TMP_DIR) / "bev_eval_test" / std::to_string(::getpid());
    fs::remove_all(dir_);
    fs::create_directories(dir_.parent_path());
    datasets::EvalSetOptions o;
    o.scenes = 2;  // one easy, one hard
    o.frames = 4;
    o.decimation = 2;  // 3.8 mm between floor points: every 5 mm BEV pixel gets some
    o.seed = 1;
    set_ = datasets::GenerateEvalSet(datasets::DefaultCell(), dir_.string(), o);
  }
  void TearDown() override { fs::remove_all(dir_); }

  Scores Score(const std::vector<PointSource>& sources) const {
    Scores s;
    for (const datasets::EvalScene& sc : set_.scenes) {
      // The eval set's mirror is where the cell says: fusing with the nominal mirror is exact.
      for (const auto& m : sc.cell.mirrors) {
        EXPECT_EQ(m.displacement.rot_horizontal_rad, 0.0);
        EXPECT_EQ(m.displacement.rot_vertical_rad, 0.0);
        EXPECT_TRUE(m.displacement.translation_m.isZero());
      }
      const BevOptions bev = BevOptionsForCell(sc.cell);
      const BoxDetectorOptions det = BoxDetectorOptionsForCell(sc.cell);
      std::vector<std::vector<std::uint8_t>> gt;
      std::vector<double> tops;
      for (const auto& b : sc.boxes) {
        gt.push_back(datasets::RasterizeBoxBev(set_.grid, b));
        tops.push_back(b.size_m.z());
      }
      const geometry::Plane mirror = datasets::NominalMirror(sc.cell, 0).plane().Canonical();
      for (const datasets::EvalFrame& fr : sc.frames) {
        const datasets::Capture cap = datasets::LoadCapture((dir_ / fr.dir).string());
        const FusedCloud fused = FuseToWorld(sc.cell, cap, mirror, sc.cell.tilt.r_m);
        const BevHeightImage img = MakeBevHeightImage(fused, set_.grid, bev, sources);
        const std::vector<BoxDetection> dets = DetectBoxes(img, det);
        ++s.frames;
        s.gt += gt.size();
        // Greedy one-to-one matching at IoU 0.5 in score order.
        std::vector<bool> taken(gt.size(), false);
        for (const BoxDetection& d : dets) {
          int best = -1;
          double best_iou = 0.5;
          for (std::size_t g = 0; g < gt.size(); ++g) {
            const double iou = taken[g] ? 0.0 : Iou(d.mask, gt[g]);
            if (iou >= best_iou) best = static_cast<int>(g), best_iou = iou;
          }
          if (best < 0) {
            ++s.false_positives;
            continue;
          }
          taken[static_cast<std::size_t>(best)] = true;
          ++s.matched;
          s.iou_sum += best_iou;
        }
        const std::vector<double> cov = BoxCoverage(img, gt, tops);
        for (int b : fr.occluded_boxes) {
          s.occluded_coverage_sum += cov[static_cast<std::size_t>(b)];
          double best = 0.0;
          for (const BoxDetection& d : dets) best = std::max(best, Iou(d.mask, gt[static_cast<std::size_t>(b)]));
          s.occluded_iou_sum += best;
          ++s.occluded;
        }
      }
    }
    return s;
  }

  fs::path dir_;
  datasets::EvalSetSummary set_;
};

TEST_F(BevEvalTest, TwoSensorsFindTheBoxesWithTheirFootprints) {
  const Scores s = Score(kTwoSensors);
  ASSERT_EQ(s.frames, 8u);
  ASSERT_GT(s.gt, 8u);
  // Measured 28 / 28 boxes, mean IoU 0.952, 0.12 false positives per frame (the arm's lower
  // part lying over a box). At decimation 2 (under 2 points per pixel) the edge trimming
  // cannot judge coverage, and a region is about one pixel (5 mm) too large across
  // (docs/occlusion.md), IoU ~0.95 for a 0.2 m box; 0.90 leaves a second pixel.
  EXPECT_GE(static_cast<double>(s.matched) / s.gt, 0.95);
  EXPECT_GE(s.iou_sum / s.matched, 0.90);
  EXPECT_LE(static_cast<double>(s.false_positives) / s.frames, 0.5);
}

TEST_F(BevEvalTest, ReflectionRaisesTheCoverageOfOccludedBoxes) {
  const Scores direct = Score(kDirect);
  const Scores fused = Score(kDirectReflection);
  const Scores two = Score(kTwoSensors);
  ASSERT_GT(direct.occluded, 0u);  // every frame occludes a box
  const double c_direct = direct.occluded_coverage_sum / direct.occluded;
  const double c_fused = fused.occluded_coverage_sum / fused.occluded;
  const double c_two = two.occluded_coverage_sum / two.occluded;
  // Measured 0.79 (direct), 0.85 (direct + reflection), 0.91 (two sensors).
  EXPECT_LT(c_direct + 0.03, c_fused);
  EXPECT_LT(c_direct + 0.03, c_two);
  EXPECT_GT(c_fused, 0.8);
  // The region masks follow what was seen: the occluded boxes' IoU rises with the reflection.
  const double iou_direct = direct.occluded_iou_sum / direct.occluded;
  const double iou_fused = fused.occluded_iou_sum / fused.occluded;
  std::cout << "occluded boxes: coverage " << c_direct << " / " << c_fused << " / " << c_two
            << ", IoU " << iou_direct << " / " << iou_fused << " (direct / direct + reflection)\n";
  // Measured 0.76 and 0.89.
  EXPECT_LT(iou_direct + 0.05, iou_fused);
  // All three still find every box: the eval set's arm hides a fifth of a box on average.
  EXPECT_GE(static_cast<double>(direct.matched) / direct.gt, 0.95);
  EXPECT_GE(static_cast<double>(fused.matched) / fused.gt, 0.95);
}

}  // namespace
}  // namespace mirrorcal::pipeline
