// DetectOcclusions: occluder pixels against the simulator's truth labels (recall and precision),
// the shadow of a synthetic plate against its closed form, and the edge cases (no occluder,
// empty scan, NaNs, wrong inputs).
#include "mirrorcal/pipeline/occlusion.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <set>

#include "mirrorcal/datasets/simulator.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/pipeline/tilt_planning.hpp"
#include "occlusion_scene.hpp"

namespace mirrorcal::pipeline {
namespace {

using testing::Plate;
using testing::PlateScan;
using testing::SmallSensorCell;

struct PixelScores {
  double recall = 0.0, precision = 0.0;
  std::size_t truth = 0, detected = 0;
};

// Truth occluders: pixels whose label is a robot part and whose noise-free point lies above the
// threshold. Detected: the points of the kept regions.
PixelScores Score(const datasets::CellConfig& cell, const datasets::RenderedScan& noisy,
                  const datasets::RenderedScan& noiseless, const OcclusionDetection& det) {
  const int num_robots = static_cast<int>(cell.robots.size());
  const Mat4 T = cell.T_world_base();
  std::vector<char> detected(static_cast<std::size_t>(noisy.scan.points.cols()), 0);
  for (const OcclusionRegion& r : det.regions)
    for (int i : r.point_indices) detected[static_cast<std::size_t>(i)] = 1;
  PixelScores s;
  std::size_t tp = 0, robot_detected = 0;
  for (Eigen::Index i = 0; i < noisy.scan.points.cols(); ++i) {
    const std::int32_t label = noiseless.truth.label[i];
    const bool robot = label >= 1 && label < datasets::RobotLabel(num_robots, 0);
    const Vec3 p = noiseless.scan.points.col(i);
    const bool above = p.allFinite() && Apply(T, p).z() > cell.HeightThreshold();
    const bool truth = robot && above && noisy.scan.points.col(i).allFinite();
    s.truth += truth;
    if (detected[i]) {
      ++s.detected;
      tp += truth;
      robot_detected += noisy.truth.label[i] >= 1 && noisy.truth.label[i] < datasets::RobotLabel(num_robots, 0);
    }
  }
  s.recall = s.truth ? static_cast<double>(tp) / s.truth : 0.0;
  s.precision = s.detected ? static_cast<double>(robot_detected) / s.detected : 0.0;
  return s;
}

// The direct-view pixel that looks at a floor point shows a robot: the point is in its shadow.
bool InRobotShadow(const datasets::CellConfig& cell, const datasets::RenderedScan& r, const Vec3& X_B,
                   int decimation) {
  const int w = r.scan.width, h = r.scan.height;
  const double fx = cell.sensor.fx() / decimation, fy = cell.sensor.fy() / decimation;
  const int u = static_cast<int>(std::floor(fx * X_B.x() / X_B.z() + 0.5 * w));
  const int v = static_cast<int>(std::floor(fy * X_B.y() / X_B.z() + 0.5 * h));
  if (u < 0 || v < 0 || u >= w || v >= h) return false;
  const std::int32_t label = r.truth.label[static_cast<std::size_t>(v) * w + u];
  return label >= 1 && label < datasets::RobotLabel(static_cast<int>(cell.robots.size()), 0);
}

TEST(OcclusionTruth, OccluderPixelsMatchTheSimulatorsRobotLabels) {
  const datasets::CellConfig cell = datasets::DefaultCell();
  const datasets::Simulator sim(cell);
  datasets::RenderOptions ro;
  ro.decimation = 2;
  const datasets::RenderedScan noisy = sim.Render(0.0, ro);
  ro.noise = false;
  const datasets::RenderedScan clean = sim.Render(0.0, ro);

  const OcclusionDetection det = DetectOcclusions(cell, noisy.scan);
  ASSERT_EQ(det.max_regions, 1);
  ASSERT_EQ(det.regions.size(), 1u);
  EXPECT_DOUBLE_EQ(det.height_threshold_m, cell.HeightThreshold());
  const PixelScores s = Score(cell, noisy, clean, det);
  std::printf("default cell, decimation 2, noisy: %zu truth occluder pixels, %zu detected, "
              "recall %.4f precision %.4f, shadow %.4f m^2\n",
              s.truth, s.detected, s.recall, s.precision, det.regions[0].shadow_area_m2);
  EXPECT_GT(s.truth, 500u);
  EXPECT_GE(s.recall, 0.99);
  EXPECT_GE(s.precision, 0.999);
  // The target lies in the arm's shadow: its direct-view pixel shows the robot.
  EXPECT_TRUE(InRobotShadow(cell, clean, det.regions[0].target_B, 2));
  EXPECT_NEAR(det.regions[0].target_W.z(), 0.0, 1e-12);
  EXPECT_GT(det.regions[0].shadow_area_m2, 0.01);
}

// The default cell seen by a sensor whose mount is turned by roll about x_B and pitch about
// y_B from straight down (sensor.mounting); the mirror re-expressed in the new B.
datasets::CellConfig TiltedSensorCell(double roll_deg, double pitch_deg) {
  datasets::CellConfig cell = datasets::DefaultCell();
  const Mat4 T_default = cell.T_world_base();
  Mat4 T = T_default;
  T.topLeftCorner<3, 3>() = T_default.topLeftCorner<3, 3>() *
                            (Eigen::AngleAxisd(roll_deg * kDegToRad, Vec3::UnitX()) *
                             Eigen::AngleAxisd(pitch_deg * kDegToRad, Vec3::UnitY()))
                                .toRotationMatrix();
  cell.mounting_T_world_base = T;
  const Mat4 T_new_default = InverseOrthogonal(T) * T_default;
  for (datasets::MirrorConfig& m : cell.mirrors) {
    m.center_m = Apply(T_new_default, m.center_m);
    m.normal = T_new_default.topLeftCorner<3, 3>() * m.normal;
    m.width_axis = T_new_default.topLeftCorner<3, 3>() * m.width_axis;
  }
  datasets::ValidateCell(cell, "tilted");
  return cell;
}

TEST(OcclusionTruth, TiltedSensorHeightsAreMeasuredFromTheFloorInW) {
  // Roll 12 deg, pitch -10 deg: occluders are the robot's points above the threshold in W, and
  // the shadow is cast from the real optical centre onto the floor z_W = 0.
  const datasets::CellConfig cell = TiltedSensorCell(12.0, -10.0);
  const datasets::Simulator sim(cell);
  datasets::RenderOptions ro;
  ro.decimation = 2;
  const datasets::RenderedScan noisy = sim.Render(0.0, ro);
  ro.noise = false;
  const datasets::RenderedScan clean = sim.Render(0.0, ro);
  const OcclusionDetection det = DetectOcclusions(cell, noisy.scan);
  ASSERT_EQ(det.regions.size(), 1u);
  const PixelScores s = Score(cell, noisy, clean, det);
  std::printf("tilted sensor, decimation 2, noisy: %zu truth occluder pixels, recall %.4f "
              "precision %.4f, shadow %.4f m^2\n",
              s.truth, s.recall, s.precision, det.regions[0].shadow_area_m2);
  EXPECT_GT(s.truth, 500u);
  EXPECT_GE(s.recall, 0.99);
  EXPECT_GE(s.precision, 0.999);
  EXPECT_TRUE(InRobotShadow(cell, clean, det.regions[0].target_B, 2));
  EXPECT_NEAR(det.regions[0].target_W.z(), 0.0, 1e-12);
  EXPECT_NEAR(cell.HeightAboveFloor(det.regions[0].target_B), 0.0, 1e-9);
  // Shadow cells: the direct view shows the robot there (as ShadowCellsAreFloorTheRobotHides).
  const OcclusionDetection clean_det = DetectOcclusions(cell, clean.scan);
  ASSERT_EQ(clean_det.regions.size(), 1u);
  const Mat4 T_base_world = InverseOrthogonal(cell.T_world_base());
  std::size_t hidden = 0, total = 0;
  for (int r = 0; r < clean_det.grid.height_px; ++r)
    for (int c = 0; c < clean_det.grid.width_px; ++c) {
      if (!clean_det.regions[0].shadow_mask[static_cast<std::size_t>(r) * clean_det.grid.width_px + c])
        continue;
      const Vec2 xy = clean_det.grid.PixelCentre(c, r);
      ++total;
      hidden += InRobotShadow(cell, clean, Apply(T_base_world, Vec3(xy.x(), xy.y(), 0.0)), 2);
    }
  EXPECT_GT(total, 100u);
  EXPECT_GE(static_cast<double>(hidden) / total, 0.85);
}

TEST(OcclusionTruth, ShadowCellsAreFloorTheRobotHides) {
  // Every shadow cell's floor point, looked at in the noise-free direct view, shows a robot,
  // except along the outline: a cell is marked when any pixel's floor point falls into it, so
  // the raster grows by up to a cell on each side (1 cm against an arm shadow ~8 cm wide).
  const datasets::CellConfig cell = datasets::DefaultCell();
  const datasets::Simulator sim(cell);
  datasets::RenderOptions ro;
  ro.decimation = 2;
  ro.noise = false;
  const datasets::RenderedScan clean = sim.Render(0.0, ro);
  const OcclusionDetection det = DetectOcclusions(cell, clean.scan);
  ASSERT_EQ(det.regions.size(), 1u);
  const Mat4 T_base_world = InverseOrthogonal(cell.T_world_base());
  std::size_t hidden = 0, total = 0;
  for (int r = 0; r < det.grid.height_px; ++r)
    for (int c = 0; c < det.grid.width_px; ++c) {
      if (!det.regions[0].shadow_mask[static_cast<std::size_t>(r) * det.grid.width_px + c]) continue;
      const Vec2 xy = det.grid.PixelCentre(c, r);
      ++total;
      hidden += InRobotShadow(cell, clean, Apply(T_base_world, Vec3(xy.x(), xy.y(), 0.0)), 2);
    }
  std::printf("shadow cells %zu, of which the direct view shows the robot at %zu (%.3f)\n", total,
              hidden, static_cast<double>(hidden) / total);
  EXPECT_GE(static_cast<double>(hidden) / total, 0.85);
}

TEST(OcclusionTruth, TwoRobotsGiveTwoRegionsTwoTargetsTwoTilts) {
  // datasets/cells/two_robots.yaml: each region is one robot's, each target in that robot's
  // shadow, and the per-target tilts through the mirror differ.
  const datasets::CellConfig cell =
      datasets::LoadCell(std::string(MIRRORCAL_SOURCE_DIR) + "/datasets/cells/two_robots.yaml");
  ASSERT_EQ(cell.robots.size(), 2u);
  const datasets::Simulator sim(cell);
  datasets::RenderOptions ro;
  ro.decimation = 2;
  const datasets::RenderedScan noisy = sim.Render(0.0, ro);
  ro.noise = false;
  const datasets::RenderedScan clean = sim.Render(0.0, ro);
  const OcclusionDetection det = DetectOcclusions(cell, noisy.scan);
  ASSERT_EQ(det.max_regions, 2);
  ASSERT_EQ(det.regions.size(), 2u);
  const PixelScores s = Score(cell, noisy, clean, det);
  std::printf("two robots: %zu truth occluder pixels, recall %.4f precision %.4f\n", s.truth,
              s.recall, s.precision);
  EXPECT_GE(s.recall, 0.99);
  EXPECT_GE(s.precision, 0.999);
  std::set<int> robots_seen;
  for (const OcclusionRegion& r : det.regions) {
    // Every point of a region belongs to one robot (labels 1 + 7 r .. 7 + 7 r).
    std::set<int> robots;
    for (int i : r.point_indices) {
      const std::int32_t label = noisy.truth.label[static_cast<std::size_t>(i)];
      ASSERT_GE(label, 1);
      robots.insert((label - 1) / 7);
    }
    ASSERT_EQ(robots.size(), 1u);
    robots_seen.insert(*robots.begin());
    EXPECT_TRUE(InRobotShadow(cell, clean, r.target_B, 2));
  }
  EXPECT_EQ(robots_seen.size(), 2u);

  // Two targets, two tilts through the mirror (one scan each without merging).
  const std::vector<PlanningMirror> mirrors = {
      MakePlanningMirror(cell, 0, datasets::NominalMirror(cell, 0).plane())};
  TiltPlanningOptions po;
  po.merge_targets = false;
  const TiltPlan plan = PlanTilts(cell, cell.tilt.Nominal(), mirrors, det, po);
  ASSERT_EQ(plan.unreachable, 0) << plan.targets[0].reason << " | " << plan.targets[1].reason;
  ASSERT_EQ(plan.scans.size(), 2u);
  std::printf("two robots: tilts %.3f and %.3f deg, predicted coverage %.2f and %.2f\n",
              plan.scans[0].tilt_cmd_rad * kRadToDeg, plan.scans[1].tilt_cmd_rad * kRadToDeg,
              plan.scans[0].predicted_coverage[0], plan.scans[1].predicted_coverage[0]);
  EXPECT_GT(std::abs(plan.scans[0].tilt_cmd_rad - plan.scans[1].tilt_cmd_rad), 2.0 * kDegToRad);
}

TEST(OcclusionSynthetic, PlateShadowMatchesTheClosedForm) {
  // A square plate of side s at height z0 seen from C = (0, 0, h) shadows the square of side
  // s h / (h - z0) centred at c h / (h - z0) (central projection onto z = 0).
  const datasets::CellConfig cell = SmallSensorCell(640, 512);
  const double h = cell.sensor.height_m;
  const Plate plate{Vec2(0.2, -0.1), 0.3, 0.8};
  OcclusionOptions o;
  o.cell_size_m = 0.005;
  const OcclusionDetection det = DetectOcclusions(cell, PlateScan(cell, {plate}), o);
  ASSERT_EQ(det.regions.size(), 1u);
  const OcclusionRegion& r = det.regions[0];
  const double k = h / (h - plate.height_m);
  const double area = std::pow(plate.side_m * k, 2);
  const Vec2 centre = plate.centre_W * k;
  std::printf("plate shadow: area %.5f m^2 (closed form %.5f), centroid (%.4f, %.4f) (closed "
              "form (%.4f, %.4f))\n",
              r.shadow_area_m2, area, r.shadow_centroid_W.x(), r.shadow_centroid_W.y(),
              centre.x(), centre.y());
  EXPECT_NEAR(r.shadow_area_m2, area, 0.03 * area);
  EXPECT_NEAR(r.shadow_centroid_W.x(), centre.x(), 0.005);
  EXPECT_NEAR(r.shadow_centroid_W.y(), centre.y(), 0.005);
  EXPECT_EQ(r.target_W, r.shadow_centroid_W);  // convex: the centroid is inside
  EXPECT_NEAR(r.max_height_m, plate.height_m, 1e-9);
  // The footprint is the plate seen from above (s^2), not the dilated image that joins regions.
  const double cell2 = det.grid.resolution_m * det.grid.resolution_m;
  EXPECT_NEAR(static_cast<double>(r.footprint_cells) * cell2, plate.side_m * plate.side_m,
              0.05 * plate.side_m * plate.side_m);
  EXPECT_EQ(r.point_indices.size(), static_cast<std::size_t>(r.occluder_points_W.cols()));
  // target_B is target_W in B.
  EXPECT_LT((Apply(cell.T_world_base(), r.target_B) - r.target_W).norm(), 1e-12);
}

TEST(OcclusionSynthetic, KeepsTheNLargestRegionsLargestFirst) {
  const datasets::CellConfig cell = SmallSensorCell();
  const std::vector<Plate> plates = {{Vec2(-0.5, 0.3), 0.2, 0.6}, {Vec2(0.4, -0.2), 0.35, 0.6},
                                     {Vec2(0.3, 0.5), 0.1, 0.6}};
  const datasets::Scan scan = PlateScan(cell, plates);
  OcclusionOptions o;
  o.max_regions = 3;
  OcclusionDetection det = DetectOcclusions(cell, scan, o);
  ASSERT_EQ(det.regions.size(), 3u);
  EXPECT_EQ(det.components, 3);
  EXPECT_GT(det.regions[0].footprint_cells, det.regions[1].footprint_cells);
  EXPECT_GT(det.regions[1].footprint_cells, det.regions[2].footprint_cells);
  EXPECT_GT(det.regions[0].target_W.x(), 0.3);  // the biggest plate, at +x
  // N defaults to the robot count (1 here): only the largest.
  det = DetectOcclusions(cell, scan);
  ASSERT_EQ(det.regions.size(), 1u);
  EXPECT_GT(det.regions[0].target_W.x(), 0.3);
  EXPECT_EQ(det.components, 3);
  // The regions' points are disjoint and all above the threshold.
  o.max_regions = 3;
  det = DetectOcclusions(cell, scan, o);
  std::set<int> seen;
  for (const OcclusionRegion& r : det.regions)
    for (Eigen::Index i = 0; i < r.occluder_points_W.cols(); ++i) {
      EXPECT_TRUE(seen.insert(r.point_indices[i]).second);
      EXPECT_GT(r.occluder_points_W(2, i), det.height_threshold_m);
    }
  EXPECT_EQ(seen.size(), det.occluder_points);
}

TEST(OcclusionEdgeCases, NoOccluderGivesNoRegion) {
  const datasets::CellConfig cell = SmallSensorCell();
  const OcclusionDetection det = DetectOcclusions(cell, PlateScan(cell, {}));
  EXPECT_EQ(det.occluder_points, 0u);
  EXPECT_TRUE(det.regions.empty());
  EXPECT_EQ(det.valid_points, static_cast<std::size_t>(320 * 256));
  // A plate below the threshold (a box) is no occluder either.
  const OcclusionDetection low = DetectOcclusions(cell, PlateScan(cell, {{Vec2(0, 0), 0.3, 0.25}}));
  EXPECT_TRUE(low.regions.empty());
}

TEST(OcclusionEdgeCases, NaNsAreSkippedAndAnEmptyScanIsRefused) {
  const datasets::CellConfig cell = SmallSensorCell();
  const Plate plate{Vec2(0.1, 0.1), 0.3, 0.7};
  datasets::Scan scan = PlateScan(cell, {plate});
  const OcclusionDetection clean = DetectOcclusions(cell, scan);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  for (Eigen::Index i = 0; i < scan.points.cols(); i += 3) scan.points.col(i).setConstant(nan);
  scan.points(0, 1) = nan;  // a single NaN coordinate drops the point too
  const OcclusionDetection holed = DetectOcclusions(cell, scan);
  ASSERT_EQ(holed.regions.size(), 1u);
  EXPECT_EQ(holed.valid_points, clean.valid_points - (scan.points.cols() + 2) / 3 - 1);
  EXPECT_NEAR(holed.regions[0].shadow_area_m2, clean.regions[0].shadow_area_m2,
              0.05 * clean.regions[0].shadow_area_m2);
  EXPECT_LT((holed.regions[0].target_W - clean.regions[0].target_W).norm(), 0.01);

  scan.points.setConstant(nan);
  try {
    DetectOcclusions(cell, scan);
    FAIL() << "an all-NaN scan was accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(e.field(), "points");
  }
  datasets::Scan empty;
  empty.sensor_id = cell.sensor.id;
  EXPECT_THROW(DetectOcclusions(cell, empty), InputError);
  // Unorganised clouds work too.
  datasets::Scan flat = PlateScan(cell, {plate});
  flat.width = static_cast<int>(flat.points.cols());
  flat.height = 1;
  const OcclusionDetection u = DetectOcclusions(cell, flat);
  ASSERT_EQ(u.regions.size(), 1u);
  EXPECT_NEAR(u.regions[0].shadow_area_m2, clean.regions[0].shadow_area_m2,
              0.05 * clean.regions[0].shadow_area_m2);
}

TEST(OcclusionEdgeCases, WrongScanOrOptionsNameTheField) {
  const datasets::CellConfig cell = SmallSensorCell();
  datasets::Scan scan = PlateScan(cell, {});
  auto field_of = [&](const datasets::Scan& s, const OcclusionOptions& o) -> std::string {
    try {
      DetectOcclusions(cell, s, o);
    } catch (const InputError& e) {
      return e.field();
    }
    return "";
  };
  datasets::Scan tilted = scan;
  tilted.tilt_rad = 0.5;
  EXPECT_EQ(field_of(tilted, {}), "tilt_rad");
  datasets::Scan other = scan;
  other.sensor_id = "aux";
  EXPECT_EQ(field_of(other, {}), "sensor_id");
  OcclusionOptions o;
  o.cell_size_m = 0.0;
  EXPECT_EQ(field_of(scan, o), "cell_size_m");
  o = {};
  o.max_regions = -1;
  EXPECT_EQ(field_of(scan, o), "max_regions");
  o = {};
  o.height_threshold_override_m = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(field_of(scan, o), "height_threshold_override_m");
  o.height_threshold_override_m = 3.0;  // above the sensor
  EXPECT_EQ(field_of(scan, o), "height_threshold_override_m");
  EXPECT_EQ(OcclusionOptions{}.Validate(), "");
}

}  // namespace
}  // namespace mirrorcal::pipeline
