// BEV height images and the classical box detector on synthetic images with known rectangles:
// rotated, touching with different heights, a seam, noise, sampling holes; the paper's two
// failure modes (a box the arm hides is missed, an occlusion cavity splits a box in two); the
// target coverage on hand-counted masks; the PNG; bad input.
#include "mirrorcal/pipeline/bev.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <random>

#include "mirrorcal/geometry/error.hpp"

namespace mirrorcal::pipeline {
namespace {

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

// 1.2 x 1.2 m at 5 mm, origin (-0.6, -0.6): the eval set's resolution.
datasets::BevGrid Grid() {
  datasets::BevGrid g;
  g.origin_m = Vec2(-0.6, -0.6);
  g.resolution_m = 0.005;
  g.width_px = 240;
  g.height_px = 240;
  return g;
}

datasets::BoxPlacement Box(double cx, double cy, double sx, double sy, double h, double yaw_deg) {
  datasets::BoxPlacement b;
  b.center_xy_m = Vec2(cx, cy);
  b.size_m = Vec3(sx, sy, h);
  b.yaw_rad = yaw_deg * kDegToRad;
  return b;
}

// The floor observed everywhere (height 0, one point), box tops at their heights.
BevHeightImage Synthetic(const std::vector<datasets::BoxPlacement>& boxes) {
  BevHeightImage img;
  img.grid = Grid();
  img.height_threshold_m = 0.3;
  const std::size_t n = static_cast<std::size_t>(img.grid.width_px) * img.grid.height_px;
  img.height_m.assign(n, 0.0f);
  img.count.assign(n, 1);
  for (const auto& b : boxes) {
    const auto m = datasets::RasterizeBoxBev(img.grid, b);
    for (std::size_t i = 0; i < n; ++i)
      if (m[i]) img.height_m[i] = std::max(img.height_m[i], static_cast<float>(b.size_m.z()));
  }
  return img;
}

void Unobserve(BevHeightImage* img, std::size_t i) {
  img->height_m[i] = kNaN;
  img->count[i] = 0;
}

double Iou(const std::vector<std::uint8_t>& a, const std::vector<std::uint8_t>& b) {
  std::size_t inter = 0, uni = 0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    inter += a[i] && b[i];
    uni += a[i] || b[i];
  }
  return uni ? static_cast<double>(inter) / static_cast<double>(uni) : 0.0;
}

// Best IoU of each truth box over the detections.
std::vector<double> BestIou(const BevHeightImage& img, const std::vector<datasets::BoxPlacement>& truth,
                            const std::vector<BoxDetection>& dets) {
  std::vector<double> out;
  for (const auto& b : truth) {
    const auto m = datasets::RasterizeBoxBev(img.grid, b);
    double best = 0.0;
    for (const auto& d : dets) best = std::max(best, Iou(m, d.mask));
    out.push_back(best);
  }
  return out;
}

TEST(BevDetectorTest, RandomRotatedBoxesAreFoundWithTheirFootprints) {
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  for (int trial = 0; trial < 20; ++trial) {
    // Two boxes in separate halves of the grid (never touching), random size, height and yaw.
    std::vector<datasets::BoxPlacement> truth;
    for (int k = 0; k < 2; ++k) {
      const double cx = (k == 0 ? -0.3 : 0.3) + 0.05 * (U(rng) - 0.5);
      truth.push_back(Box(cx, 0.2 * (U(rng) - 0.5), 0.15 + 0.2 * U(rng), 0.15 + 0.15 * U(rng),
                          0.10 + 0.15 * U(rng), 180.0 * (U(rng) - 0.5)));
    }
    const BevHeightImage img = Synthetic(truth);
    const auto dets = DetectBoxes(img);
    ASSERT_EQ(dets.size(), 2u) << "trial " << trial;
    for (double iou : BestIou(img, truth, dets)) EXPECT_GT(iou, 0.9) << "trial " << trial;
    for (const auto& d : dets) {
      EXPECT_GT(d.score, 0.9);  // a full flat rectangle
      EXPECT_LE(d.score, 1.0);
      EXPECT_GE(d.yaw_rad, -M_PI / 2);
      EXPECT_LT(d.yaw_rad, M_PI / 2);
      // Centre, top height and area against the box that lies in the same half.
      const auto& b = truth[d.centre_m.x() < 0 ? 0 : 1];
      EXPECT_LT((d.centre_m - b.center_xy_m).norm(), 0.005) << "trial " << trial;
      EXPECT_NEAR(d.top_height_m, b.size_m.z(), 1e-6);
      EXPECT_NEAR(d.size_m.prod(), b.size_m.x() * b.size_m.y(), 0.08 * b.size_m.x() * b.size_m.y());
    }
  }
}

TEST(BevDetectorTest, YawAndSizeMatchAnAxisAlignedAndARotatedBox) {
  const std::vector<datasets::BoxPlacement> truth = {Box(-0.3, 0.0, 0.30, 0.16, 0.2, 0.0),
                                                     Box(0.3, 0.0, 0.30, 0.16, 0.2, 30.0)};
  const auto dets = DetectBoxes(Synthetic(truth));
  ASSERT_EQ(dets.size(), 2u);
  for (const auto& d : dets) {
    const double want = d.centre_m.x() < 0 ? 0.0 : 30.0 * kDegToRad;
    // The fitted rectangle may name its sides either way: (sx, sy, yaw) = (sy, sx, yaw + 90).
    const bool swapped = d.size_m.x() < d.size_m.y();
    const double yaw = swapped ? d.yaw_rad + M_PI / 2 : d.yaw_rad;
    const double dyaw = std::remainder(yaw - want, M_PI);
    EXPECT_LT(std::abs(dyaw), 1.5 * kDegToRad);
    EXPECT_NEAR(std::max(d.size_m.x(), d.size_m.y()), 0.30, 0.011);
    EXPECT_NEAR(std::min(d.size_m.x(), d.size_m.y()), 0.16, 0.011);
  }
}

TEST(BevDetectorTest, TouchingBoxesOfDifferentHeightsAreSplit) {
  // Sharing the edge x = 0, tops 0.15 and 0.22 m; and two rotated ones touching at a corner
  // region, tops 0.12 and 0.25 m.
  const std::vector<datasets::BoxPlacement> truth = {
      Box(-0.1, 0.3, 0.2, 0.2, 0.15, 0.0), Box(0.1, 0.3, 0.2, 0.2, 0.22, 0.0),
      Box(-0.09, -0.25, 0.2, 0.16, 0.12, 20.0), Box(0.09, -0.25, 0.2, 0.16, 0.25, 20.0)};
  const BevHeightImage img = Synthetic(truth);
  const auto dets = DetectBoxes(img);
  EXPECT_EQ(dets.size(), 4u);
  for (double iou : BestIou(img, truth, dets)) EXPECT_GT(iou, 0.85);
}

TEST(BevDetectorTest, SameHeightBoxesSplitAtASeenSeamAndMergeWithout) {
  const std::vector<datasets::BoxPlacement> truth = {Box(-0.1, 0.0, 0.2, 0.2, 0.2, 0.0),
                                                     Box(0.1, 0.0, 0.2, 0.2, 0.2, 0.0)};
  BevHeightImage img = Synthetic(truth);
  EXPECT_EQ(DetectBoxes(img).size(), 1u);  // one flat top: nothing to split at
  // The seam between the flaps, seen 3 cm lower in one pixel column at x = 0.
  const int col = static_cast<int>(std::lround((0.0 - img.grid.origin_m.x()) / img.grid.resolution_m));
  for (int r = 0; r < img.grid.height_px; ++r) {
    float& h = img.height_m[img.Index(col, r)];
    if (h > 0.1f) h -= 0.03f;
  }
  const auto dets = DetectBoxes(img);
  ASSERT_EQ(dets.size(), 2u);
  for (double iou : BestIou(img, truth, dets)) EXPECT_GT(iou, 0.85);
}

TEST(BevDetectorTest, NoiseAndSamplingHolesAreTolerated) {
  const std::vector<datasets::BoxPlacement> truth = {Box(-0.25, 0.2, 0.3, 0.2, 0.15, 15.0),
                                                     Box(0.25, -0.2, 0.2, 0.2, 0.25, -40.0),
                                                     Box(0.25, 0.25, 0.16, 0.25, 0.10, 60.0)};
  BevHeightImage img = Synthetic(truth);
  std::mt19937_64 rng(5);
  std::normal_distribution<float> noise(0.0f, 0.002f);  // 2 mm height noise
  std::uniform_real_distribution<double> U(0.0, 1.0);
  for (std::size_t i = 0; i < img.height_m.size(); ++i) {
    if (U(rng) < 0.25) {  // a quarter of the pixels unobserved (dropouts, sampling gaps)
      Unobserve(&img, i);
      continue;
    }
    img.height_m[i] += noise(rng);
  }
  const auto dets = DetectBoxes(img);
  ASSERT_EQ(dets.size(), 3u);
  for (double iou : BestIou(img, truth, dets)) EXPECT_GT(iou, 0.85);
  for (const auto& d : dets) EXPECT_GT(d.score, 0.7);
}

// Points of a synthetic height image as a fused cloud (one point per observed pixel centre).
FusedCloud CloudOf(const BevHeightImage& img) {
  FusedCloud c;
  std::vector<Vec3> pts;
  for (int r = 0; r < img.grid.height_px; ++r)
    for (int col = 0; col < img.grid.width_px; ++col) {
      const float h = img.height_m[img.Index(col, r)];
      if (!std::isnan(h)) pts.emplace_back(img.grid.PixelCentre(col, r).x(), img.grid.PixelCentre(col, r).y(), h);
    }
  c.points.resize(3, static_cast<Eigen::Index>(pts.size()));
  for (std::size_t i = 0; i < pts.size(); ++i) c.points.col(static_cast<Eigen::Index>(i)) = pts[i];
  c.source.assign(pts.size(), PointSource::kDirect);
  c.scan_index.assign(pts.size(), 0);
  c.point_index.assign(pts.size(), 0);
  c.counts[0] = pts.size();
  return c;
}

TEST(BevDetectorTest, ABoxTheArmHidesIsMissed) {
  // The paper's first failure mode: where the arm hides a box top, the direct view sees the arm
  // (above the threshold, removed) and nothing of the box.
  const std::vector<datasets::BoxPlacement> truth = {Box(-0.3, 0.0, 0.2, 0.2, 0.2, 10.0),
                                                     Box(0.3, 0.0, 0.2, 0.2, 0.2, 0.0)};
  BevHeightImage img = Synthetic(truth);
  const auto hidden = datasets::RasterizeBoxBev(img.grid, Box(0.3, 0.0, 0.24, 0.24, 0.2, 0.0));
  for (std::size_t i = 0; i < hidden.size(); ++i)
    if (hidden[i]) img.height_m[i] = 0.45f;  // the arm, 45 cm above the floor
  BevOptions bo;
  bo.height_threshold_m = 0.3;
  const BevHeightImage bev = MakeBevHeightImage(CloudOf(img), img.grid, bo);
  EXPECT_GT(bev.points_above, 2000u);
  const auto dets = DetectBoxes(bev);
  ASSERT_EQ(dets.size(), 1u);
  EXPECT_LT(dets[0].centre_m.x(), 0.0);
  const auto iou = BestIou(bev, truth, dets);
  EXPECT_GT(iou[0], 0.9);
  EXPECT_EQ(iou[1], 0.0);
  // ... and its coverage is 0 while the other's is complete.
  const auto cov = BoxCoverage(bev, {datasets::RasterizeBoxBev(img.grid, truth[0]),
                                     datasets::RasterizeBoxBev(img.grid, truth[1])},
                               {0.2, 0.2});
  EXPECT_NEAR(cov[0], 1.0, 1e-12);
  EXPECT_NEAR(cov[1], 0.0, 1e-12);
}

TEST(BevDetectorTest, AnOcclusionCavitySplitsABoxInTwo) {
  // The paper's second failure mode: an arm link lying across a box top leaves an unobserved
  // band (6 cm wide, a link's diameter plus its shadow), wider than the gap closing.
  const std::vector<datasets::BoxPlacement> truth = {Box(0.0, 0.0, 0.34, 0.2, 0.2, 0.0)};
  BevHeightImage img = Synthetic(truth);
  const auto band = datasets::RasterizeBoxBev(img.grid, Box(0.0, 0.0, 0.06, 0.5, 0.0, 0.0));
  for (std::size_t i = 0; i < band.size(); ++i)
    if (band[i]) Unobserve(&img, i);
  const auto dets = DetectBoxes(img);
  ASSERT_EQ(dets.size(), 2u);
  EXPECT_LT(dets[0].centre_m.x() * dets[1].centre_m.x(), 0.0);  // one each side
  const double iou = BestIou(img, truth, dets)[0];
  EXPECT_GT(iou, 0.35);  // each half about 0.41 of the box
  EXPECT_LT(iou, 0.5);
  // A narrow cavity (1 cm, within the closing radius) is filled instead.
  BevHeightImage narrow = Synthetic(truth);
  const auto thin = datasets::RasterizeBoxBev(img.grid, Box(0.0, 0.0, 0.01, 0.5, 0.0, 0.0));
  for (std::size_t i = 0; i < thin.size(); ++i)
    if (thin[i]) Unobserve(&narrow, i);
  const auto one = DetectBoxes(narrow);
  ASSERT_EQ(one.size(), 1u);
  EXPECT_GT(BestIou(narrow, truth, one)[0], 0.9);
}

TEST(BevDetectorTest, RegionMasksAreTheSegmentedPixels) {
  const std::vector<datasets::BoxPlacement> truth = {Box(0.0, 0.0, 0.3, 0.2, 0.2, 25.0)};
  BevHeightImage img = Synthetic(truth);
  const auto gt = datasets::RasterizeBoxBev(img.grid, truth[0]);
  // Unobserve a 6 cm square inside the top: the rectangle mask covers it, the region does not
  // (but for the hole's rim, which the 1 cm closing fills).
  const auto hole = datasets::RasterizeBoxBev(img.grid, Box(0.0, 0.0, 0.06, 0.06, 0.0, 0.0));
  for (std::size_t i = 0; i < hole.size(); ++i)
    if (hole[i]) Unobserve(&img, i);
  BoxDetectorOptions o;
  o.mask = BoxMaskMode::kRegion;
  const auto region = DetectBoxes(img, o);
  const auto rect = DetectBoxes(img);
  ASSERT_EQ(region.size(), 1u);
  ASSERT_EQ(rect.size(), 1u);
  std::size_t hole_px = 0, in_region = 0, in_rect = 0;
  for (std::size_t i = 0; i < hole.size(); ++i) {
    if (!hole[i]) continue;
    ++hole_px;
    in_region += region[0].mask[i] != 0;
    in_rect += rect[0].mask[i] != 0;
  }
  EXPECT_LT(in_region, hole_px / 4);
  EXPECT_EQ(in_rect, hole_px);
  EXPECT_GT(Iou(gt, rect[0].mask), Iou(gt, region[0].mask));
  EXPECT_EQ(region[0].region_px, static_cast<std::size_t>(std::count(region[0].mask.begin(), region[0].mask.end(), 255)));
  EXPECT_LT(region[0].fill_ratio, 0.99);  // the hole lowers the fill ratio and the score
}

TEST(BevDetectorTest, SlantedLowSurfacesScoreLowOrVanish) {
  // An arm link below the threshold, seen from above: a thin slanted strip (4 cm wide, 0.05 to
  // 0.28 m over 40 cm): too narrow or not flat.
  BevHeightImage img = Synthetic({});
  for (int r = 110; r < 118; ++r)
    for (int c = 40; c < 120; ++c) img.height_m[img.Index(c, r)] = 0.05f + 0.23f * (c - 40) / 80.0f;
  EXPECT_TRUE(DetectBoxes(img).empty());
  // The floor alone gives nothing, and an image with nothing observed neither.
  EXPECT_TRUE(DetectBoxes(Synthetic({})).empty());
  BevHeightImage empty = Synthetic({});
  for (std::size_t i = 0; i < empty.height_m.size(); ++i) Unobserve(&empty, i);
  EXPECT_TRUE(DetectBoxes(empty).empty());
}

TEST(BevDetectorTest, DetectionsAreSortedByScore) {
  BevHeightImage img = Synthetic({Box(-0.3, 0.0, 0.2, 0.2, 0.2, 0.0), Box(0.3, 0.0, 0.2, 0.2, 0.2, 0.0)});
  // Roughen the right one's top: +-2 cm alternating rows lower its flatness.
  for (int r = 0; r < img.grid.height_px; r += 2)
    for (int c = 0; c < img.grid.width_px; ++c) {
      float& h = img.height_m[img.Index(c, r)];
      if (h > 0.1f && img.grid.PixelCentre(c, r).x() > 0) h += 0.015f;
    }
  BoxDetectorOptions o;
  o.height_step_m = 0.03;
  const auto dets = DetectBoxes(img, o);
  ASSERT_EQ(dets.size(), 2u);
  EXPECT_GE(dets[0].score, dets[1].score);
  EXPECT_LT(dets[0].centre_m.x(), 0.0);
  EXPECT_LT(dets[1].flatness, 0.8);
}

TEST(BevHeightImageTest, RasterisesMaxHeightCountsThresholdSourcesAndExclusions) {
  const datasets::BevGrid g = Grid();
  FusedCloud c;
  // Pixel (col 120, row 119) holds W (0.0025, 0.0025); three points there, one above the
  // threshold; one point at the lower-left corner pixel; one outside the grid; one excluded;
  // one from the second sensor.
  c.points.resize(3, 7);
  c.points.col(0) = Vec3(0.001, 0.002, 0.10);
  c.points.col(1) = Vec3(0.004, 0.001, 0.12);
  c.points.col(2) = Vec3(0.002, 0.003, 0.50);
  c.points.col(3) = Vec3(-0.599, -0.599, 0.0);
  c.points.col(4) = Vec3(0.7, 0.0, 0.1);
  c.points.col(5) = Vec3(0.3, 0.3, 0.1);
  c.points.col(6) = Vec3(0.0035, 0.0035, 0.2);
  c.source = {PointSource::kDirect,  PointSource::kDirect, PointSource::kDirect, PointSource::kViaMirror,
              PointSource::kDirect, PointSource::kDirect, PointSource::kSecondSensor};
  c.scan_index.assign(7, 0);
  c.point_index.assign(7, 0);
  BevOptions o;
  o.height_threshold_m = 0.3;
  o.exclude_footprints = {Box(0.3, 0.3, 0.02, 0.02, 0.1, 0.0)};
  const BevHeightImage all = MakeBevHeightImage(c, g, o);
  const std::size_t centre = all.Index(120, 119);
  EXPECT_FLOAT_EQ(all.height_m[centre], 0.2f);
  EXPECT_EQ(all.count[centre], 3u);
  EXPECT_EQ(all.count[all.Index(0, g.height_px - 1)], 1u);
  EXPECT_EQ(all.points_above, 1u);
  EXPECT_EQ(all.points_excluded, 1u);
  EXPECT_EQ(all.points_used, 4u);
  EXPECT_DOUBLE_EQ(all.height_threshold_m, 0.3);
  std::size_t observed = 0;
  for (std::uint32_t n : all.count) observed += n > 0;
  EXPECT_EQ(observed, 2u);
  EXPECT_TRUE(std::isnan(all.height_m[all.Index(5, 5)]));

  const BevHeightImage direct = MakeBevHeightImage(c, g, o, {PointSource::kDirect});
  EXPECT_FLOAT_EQ(direct.height_m[centre], 0.12f);
  EXPECT_EQ(direct.count[centre], 2u);
  EXPECT_EQ(direct.count[direct.Index(0, g.height_px - 1)], 0u);
  const BevHeightImage second = MakeBevHeightImage(c, g, o, {PointSource::kSecondSensor});
  EXPECT_EQ(second.points_used, 1u);
}

TEST(BevHeightImageTest, OptionsForCellResolveTheThresholdAndExcludeTheRobotBase) {
  const datasets::CellConfig cell = datasets::DefaultCell();
  const BevOptions o = BevOptionsForCell(cell);
  EXPECT_DOUBLE_EQ(o.height_threshold_m, cell.HeightThreshold());
  ASSERT_EQ(o.exclude_footprints.size(), cell.robots.size());
  EXPECT_NEAR(o.exclude_footprints[0].size_m.x(), cell.robots[0].base_box_size_m.x() + 0.06, 1e-12);
  BevOptions set;
  set.height_threshold_m = 0.4;
  EXPECT_DOUBLE_EQ(BevOptionsForCell(cell, set).height_threshold_m, 0.4);
}

TEST(BevHeightImageTest, BadInputIsRejected) {
  const datasets::BevGrid g = Grid();
  FusedCloud c;
  BevOptions unresolved;  // threshold -1: needs the cell
  EXPECT_THROW(MakeBevHeightImage(c, g, unresolved), InputError);
  BevOptions o;
  o.height_threshold_m = 0.3;
  EXPECT_NO_THROW(MakeBevHeightImage(c, g, o));
  datasets::BevGrid empty = g;
  empty.width_px = 0;
  EXPECT_THROW(MakeBevHeightImage(c, empty, o), InputError);
  datasets::BevGrid nan_res = g;
  nan_res.resolution_m = NAN;
  EXPECT_THROW(MakeBevHeightImage(c, nan_res, o), InputError);
  c.points.resize(3, 2);
  c.points.setZero();
  c.source = {PointSource::kDirect};  // one source for two points
  EXPECT_THROW(MakeBevHeightImage(c, g, o), InputError);

  BevOptions bad = o;
  bad.floor_band_m = -1;
  EXPECT_NE(bad.Validate().find("floor_band_m"), std::string::npos);
  bad = o;
  bad.height_threshold_m = 0.005;  // below the floor band
  EXPECT_NE(bad.Validate().find("height_threshold_m"), std::string::npos);
  bad = o;
  bad.exclude_footprints = {Box(NAN, 0, 0.1, 0.1, 0.1, 0)};
  EXPECT_NE(bad.Validate().find("exclude_footprints[0]"), std::string::npos);
  EXPECT_EQ(o.Validate(), "");

  BoxDetectorOptions d;
  EXPECT_EQ(d.Validate(), "");
  d.height_step_m = 0;
  EXPECT_NE(d.Validate().find("height_step_m"), std::string::npos);
  d = {};
  d.min_score = 1.5;
  EXPECT_NE(d.Validate().find("min_score"), std::string::npos);
  EXPECT_THROW(DetectBoxes(Synthetic({}), d), InputError);
  BevHeightImage wrong = Synthetic({});
  wrong.count.pop_back();
  EXPECT_THROW(DetectBoxes(wrong), InputError);
}

TEST(BoxCoverageTest, CountsPixelsWhereTheTopWasSeen) {
  BevHeightImage img = Synthetic({});
  const std::size_t n = img.height_m.size();
  std::vector<std::uint8_t> mask(n, 0);
  // Ten mask pixels: six seen at the top (0.2 m, two of them 1.5 cm off: within 2 cm), two
  // seen on the floor (under the box: not its top), one unobserved, one 3 cm off.
  for (std::size_t i = 0; i < 10; ++i) mask[1000 + i] = 255;
  for (std::size_t i = 0; i < 6; ++i) img.height_m[1000 + i] = i < 4 ? 0.2f : 0.185f;
  Unobserve(&img, 1008);
  img.height_m[1009] = 0.23f;
  // Outside the mask: ignored.
  img.height_m[2000] = 0.2f;
  const auto cov = BoxCoverage(img, {mask, std::vector<std::uint8_t>(n, 0)}, {0.2, 0.2});
  ASSERT_EQ(cov.size(), 2u);
  EXPECT_NEAR(cov[0], 0.6, 1e-12);
  EXPECT_EQ(cov[1], 0.0);  // an empty mask
  EXPECT_NEAR(BoxCoverage(img, {mask}, {0.2}, 0.04)[0], 0.7, 1e-12);
  EXPECT_NEAR(BoxCoverage(img, {mask}, {0.2}, 1e-6)[0], 0.4, 1e-12);  // float heights
  EXPECT_TRUE(BoxCoverage(img, {}, {}).empty());

  EXPECT_THROW(BoxCoverage(img, {mask}, {}), InputError);
  EXPECT_THROW(BoxCoverage(img, {std::vector<std::uint8_t>(5, 0)}, {0.2}), InputError);
  EXPECT_THROW(BoxCoverage(img, {mask}, {0.2}, -0.1), InputError);
  EXPECT_THROW(BoxCoverage(img, {mask}, {NAN}), InputError);
}

TEST(BevPngTest, WritesAnRgbPngOfTheScaledGrid) {
  const std::vector<datasets::BoxPlacement> truth = {Box(-0.2, 0.1, 0.3, 0.2, 0.2, 20.0)};
  const BevHeightImage img = Synthetic(truth);
  const auto dets = DetectBoxes(img);
  const std::filesystem::path dir = std::filesystem::path(MIRRORCAL_TEST_TMP_DIR) / "bev_test";
  std::filesystem::create_directories(dir);
  const std::string path = (dir / "bev.png").string();
  WriteBevPng(path, img, dets, {datasets::RasterizeBoxBev(img.grid, truth[0])}, 3);
  std::ifstream in(path, std::ios::binary);
  std::vector<unsigned char> b((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  ASSERT_GT(b.size(), 33u);
  EXPECT_EQ(b[1], 'P');
  EXPECT_EQ(b[2], 'N');
  EXPECT_EQ(b[3], 'G');
  auto be32 = [&](std::size_t o) { return (b[o] << 24) | (b[o + 1] << 16) | (b[o + 2] << 8) | b[o + 3]; };
  EXPECT_EQ(be32(16), 3 * img.grid.width_px);   // IHDR width
  EXPECT_EQ(be32(20), 3 * img.grid.height_px);  // IHDR height
  EXPECT_EQ(b[24], 8);  // bit depth
  EXPECT_EQ(b[25], 2);  // colour type RGB

  EXPECT_THROW(WriteBevPng((dir / "missing" / "x.png").string(), img, dets), InputError);
  EXPECT_THROW(WriteBevPng("", img, dets), InputError);
  EXPECT_THROW(WriteBevPng(path, img, dets, {std::vector<std::uint8_t>(3, 0)}), InputError);
  EXPECT_THROW(WriteBevPng(path, img, dets, {}, 0), InputError);
}

}  // namespace
}  // namespace mirrorcal::pipeline
