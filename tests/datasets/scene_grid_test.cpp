// The scene-variation grid: reproducible draws within the ranges, valid robot poses, and
// scenes that the simulator renders as drawn.
#include <gtest/gtest.h>

#include <cmath>
#include <algorithm>
#include <set>

#include "mirrorcal/datasets/scene_grid.hpp"
#include "mirrorcal/geometry/error.hpp"

namespace mirrorcal::datasets {
namespace {

TEST(SceneGrid, DrawsAreReproducibleAndIndependentOfTheCount) {
  const CellConfig cell = DefaultCell();
  const SceneGridOptions o;
  const std::vector<SceneSample> a = DrawScenes(cell, o, 20);
  const std::vector<SceneSample> b = DrawScenes(cell, o, 5, 10);  // scenes 10..14 alone
  ASSERT_EQ(a.size(), 20u);
  ASSERT_EQ(b.size(), 5u);
  for (int k = 0; k < 5; ++k) {
    const SceneSample& x = a[10 + k];
    const SceneSample& y = b[k];
    EXPECT_EQ(x.index, y.index);
    EXPECT_EQ(x.displacement.rot_horizontal_rad, y.displacement.rot_horizontal_rad);
    EXPECT_EQ(x.displacement.translation_m, y.displacement.translation_m);
    EXPECT_EQ(x.box_seed, y.box_seed);
    EXPECT_EQ(x.noise_seed, y.noise_seed);
    EXPECT_EQ(x.joints_rad, y.joints_rad);
  }
  SceneGridOptions other = o;
  other.seed = 2;
  EXPECT_NE(DrawScenes(cell, other, 1)[0].displacement.rot_horizontal_rad,
            a[0].displacement.rot_horizontal_rad);
}

TEST(SceneGrid, DrawsStayWithinTheRangesAndCoverThem) {
  const CellConfig cell = DefaultCell();
  SceneGridOptions o;
  o.min_boxes = 1;
  o.max_boxes = 4;
  const std::vector<SceneSample> s = DrawScenes(cell, o, 200);
  const Vec3 n = NominalMirror(cell, 0).normal;
  std::set<int> counts;
  std::set<std::uint64_t> box_seeds, noise_seeds;
  double tip_lo = 1, tip_hi = -1, yaw_lo = 1, yaw_hi = -1;
  const auto& limits = CobottaJoints();
  for (const SceneSample& x : s) {
    const MirrorDisplacement& d = x.displacement;
    EXPECT_LE(std::abs(d.rot_horizontal_rad), o.tip_max_rad);
    EXPECT_LE(std::abs(d.rot_vertical_rad), o.yaw_max_rad);
    EXPECT_LE(std::abs(d.translation_m.dot(n)), o.shift_max_m + 1e-12);
    tip_lo = std::min(tip_lo, d.rot_horizontal_rad);
    tip_hi = std::max(tip_hi, d.rot_horizontal_rad);
    yaw_lo = std::min(yaw_lo, d.rot_vertical_rad);
    yaw_hi = std::max(yaw_hi, d.rot_vertical_rad);
    EXPECT_GE(x.box_count, o.min_boxes);
    EXPECT_LE(x.box_count, o.max_boxes);
    counts.insert(x.box_count);
    box_seeds.insert(x.box_seed);
    noise_seeds.insert(x.noise_seed);
    ASSERT_EQ(x.joints_rad.size(), cell.robots.size());
    for (int k = 0; k < kRobotJoints; ++k) {
      EXPECT_GE(x.joints_rad[0][k], limits[k].min_rad);
      EXPECT_LE(x.joints_rad[0][k], limits[k].max_rad);
      EXPECT_LE(std::abs(x.joints_rad[0][k] - cell.robots[0].joints_rad[k]),
                o.joint_spread_rad[k] + 1e-12);
    }
    EXPECT_GE(LinkFloorClearance(cell.robots[0], x.joints_rad[0]), o.min_link_clearance_m);
  }
  // 200 uniform draws cover most of each range and every box count.
  EXPECT_LT(tip_lo, -0.9 * o.tip_max_rad);
  EXPECT_GT(tip_hi, 0.9 * o.tip_max_rad);
  EXPECT_LT(yaw_lo, -0.9 * o.yaw_max_rad);
  EXPECT_GT(yaw_hi, 0.9 * o.yaw_max_rad);
  EXPECT_EQ(counts.size(), 4u);
  EXPECT_EQ(box_seeds.size(), s.size());
  EXPECT_EQ(noise_seeds.size(), s.size());
}

TEST(SceneGrid, ZeroRangesGiveTheCellsOwnScene) {
  const CellConfig cell = DefaultCell();
  SceneGridOptions o;
  o.tip_max_rad = o.yaw_max_rad = o.shift_max_m = o.in_plane_shift_max_m = 0.0;
  o.joint_spread_rad.fill(0.0);
  o.min_boxes = o.max_boxes = 3;
  const SceneSample s = DrawScenes(cell, o, 1)[0];
  EXPECT_EQ(s.displacement.rot_horizontal_rad, 0.0);
  EXPECT_EQ(s.displacement.translation_m, Vec3::Zero());
  EXPECT_EQ(s.box_count, 3);
  for (int k = 0; k < kRobotJoints; ++k) EXPECT_EQ(s.joints_rad[0][k], cell.robots[0].joints_rad[k]);
}

TEST(SceneGrid, SimulatedSceneIsTheDrawnOne) {
  const CellConfig cell = DefaultCell();
  SceneGridOptions o;
  o.min_boxes = o.max_boxes = 2;
  const SceneSample s = DrawScenes(cell, o, 1, 3)[0];
  RenderOptions ro;
  ro.decimation = 8;
  const SimulatedCalibration sim = SimulateScene(cell, s, ro);
  EXPECT_EQ(sim.cell.boxes.count, 2);
  EXPECT_EQ(sim.cell.sensor.seed, s.noise_seed);
  EXPECT_EQ(sim.capture.scans.size(), 3u);  // direct + two auto tilts
  const geometry::Plane truth = DisplacedMirror(cell.mirrors[0], s.displacement).plane().Canonical();
  EXPECT_LT((sim.true_plane.n - truth.n).norm(), 1e-12);
  EXPECT_NEAR(sim.true_plane.d, truth.d, 1e-12);
  // The scene's robot pose is what the scans carry as joint readbacks.
  ASSERT_EQ(sim.capture.scans[0].robots.size(), 1u);
  EXPECT_EQ(sim.capture.scans[0].robots[0].joints_rad, s.joints_rad[0]);
  // Both box labels occur in the direct scan.
  const auto& label = sim.capture.truth[0].label;
  for (int b = 0; b < 2; ++b)
    EXPECT_NE(std::find(label.begin(), label.end(), BoxLabel(1, b)), label.end()) << "box " << b;
}

TEST(SceneGrid, RejectsBadOptions) {
  const CellConfig cell = DefaultCell();
  SceneGridOptions o;
  o.tip_max_rad = NAN;
  EXPECT_THROW(DrawScenes(cell, o, 1), InputError);
  o = SceneGridOptions{};
  o.min_boxes = 5;
  o.max_boxes = 2;
  EXPECT_THROW(DrawScenes(cell, o, 1), InputError);
  o = SceneGridOptions{};
  o.min_link_clearance_m = 0.9;  // no COBOTTA pose keeps every link 0.9 m up
  EXPECT_THROW(DrawScenes(cell, o, 1), InputError);
  EXPECT_THROW(DrawScenes(cell, SceneGridOptions{}, -1), InputError);
}

}  // namespace
}  // namespace mirrorcal::datasets
