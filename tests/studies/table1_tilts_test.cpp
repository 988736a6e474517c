// The Table I study's planned reflection tilts (Table1Tilts::kPlanner) on a few eval frames:
// occlusion detection and tilt planning from the direct scan alone, checked against the
// simulator's ground truth: the planned tilt's optical axis crosses the *true* mirror rectangle
// toward the reflected target, the scan re-rendered at it (datasets::RenderEvalReflection) sees
// the frame's occluded box through the mirror, and the tilt is near the eval set's oracle
// (AutoReflectionTilts, aimed from the true joints). Also: RenderEvalReflection at the oracle's
// tilt reproduces the stored scan exactly (the same code path as GenerateEvalSet).
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <set>

#include "mirrorcal/datasets/capture_io.hpp"
#include "mirrorcal/datasets/eval_set.hpp"
#include "mirrorcal/datasets/simulator.hpp"
#include "mirrorcal/geometry/aiming.hpp"
#include "mirrorcal/pipeline/fusion.hpp"
#include "mirrorcal/pipeline/occlusion.hpp"
#include "mirrorcal/pipeline/tilt_planning.hpp"
#include "mirrorcal/studies/table1.hpp"

namespace mirrorcal {
namespace {

namespace fs = std::filesystem;

// The planned tilt aims at the shadow centroid of the detected arm; the oracle at the floor under
// the true arm (forward kinematics). On the study's 8 x 50 set at decimation 4 the two differ by
// 0.8 deg on average, 4.5 deg at most (docs/table1.md); 3 deg bounds these frames.
constexpr double kOracleToleranceDeg = 3.0;

class Table1TiltsTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new fs::path(fs::path(MIRRORCAL_TEST_TMP_DIR) /
                        ("table1_tilts_" + std::to_string(::getpid())));
    fs::remove_all(*dir_);
    fs::create_directories(dir_->parent_path());
    options_ = new datasets::EvalSetOptions();
    options_->scenes = 2;
    options_->frames = 4;
    options_->decimation = 4;
    options_->seed = 3;
    set_ = new datasets::EvalSetSummary(
        datasets::GenerateEvalSet(datasets::DefaultCell(), dir_->string(), *options_));
  }
  static void TearDownTestSuite() {
    fs::remove_all(*dir_);
    delete set_;
    delete options_;
    delete dir_;
  }
  static fs::path* dir_;
  static datasets::EvalSetOptions* options_;
  static datasets::EvalSetSummary* set_;
};
fs::path* Table1TiltsTest::dir_ = nullptr;
datasets::EvalSetOptions* Table1TiltsTest::options_ = nullptr;
datasets::EvalSetSummary* Table1TiltsTest::set_ = nullptr;

TEST_F(Table1TiltsTest, RenderEvalReflectionReproducesTheStoredScan) {
  const datasets::EvalScene& sc = set_->scenes.at(1);
  const datasets::EvalFrame& fr = sc.frames.at(2);
  const datasets::Capture stored = datasets::LoadCapture((*dir_ / fr.dir).string());
  ASSERT_GE(stored.scans.size(), 3u);
  const datasets::RenderedScan again =
      datasets::RenderEvalReflection(sc, fr, 1, 2, 0, fr.reflection_tilts_rad.at(0), *options_);
  const datasets::Scan& s = stored.scans.at(1);
  EXPECT_EQ(again.scan.tilt_rad, s.tilt_rad);
  EXPECT_EQ(again.scan.timestamp_s, s.timestamp_s);
  ASSERT_EQ(again.scan.points.cols(), s.points.cols());
  std::size_t differ = 0;
  for (Eigen::Index i = 0; i < s.points.cols(); ++i) {
    const Vec3 a = again.scan.points.col(i);
    const Vec3 b = s.points.col(i);
    const bool both_nan = !a.allFinite() && !b.allFinite();
    if (!both_nan && !((a - b).norm() <= 1e-6)) ++differ;  // stored as float32
  }
  EXPECT_EQ(differ, 0u);
}

TEST_F(Table1TiltsTest, PlannedTiltsSeeTheOccludedBoxThroughTheMirrorNearTheOracle) {
  int planned = 0, frames = 0;
  for (std::size_t si = 0; si < set_->scenes.size(); ++si) {
    const datasets::EvalScene& sc = set_->scenes[si];
    const datasets::CellConfig& cell = sc.cell;
    const geometry::Plane nominal = datasets::NominalMirror(cell, 0).plane().Canonical();
    const geometry::MirrorRectangle true_mirror = datasets::TrueMirror(cell, 0);
    const int R = static_cast<int>(cell.robots.size());
    for (std::size_t fi = 0; fi < sc.frames.size(); ++fi) {
      ++frames;
      const datasets::EvalFrame& fr = sc.frames[fi];
      SCOPED_TRACE(fr.dir);
      const datasets::Capture stored = datasets::LoadCapture((*dir_ / fr.dir).string());
      const pipeline::OcclusionDetection det = pipeline::DetectOcclusions(cell, stored.scans.at(0));
      const geometry::TiltUnitModel tilt = pipeline::PlanningTiltUnit(cell, cell.tilt.Nominal().radius());
      const pipeline::TiltPlan plan =
          pipeline::PlanTilts(cell, tilt, {pipeline::MakePlanningMirror(cell, 0, nominal)}, det);
      if (plan.scans.empty()) continue;  // the arm stayed below the height threshold
      ++planned;
      ASSERT_EQ(plan.scans.size(), 1u);  // one robot, one target
      const double t = plan.scans[0].tilt_cmd_rad;
      // Geometry: the ray toward the target's true mirror image crosses the true rectangle.
      const Vec3 X_tv = geometry::VirtualTarget(true_mirror.plane(), plan.targets.at(0).target_B);
      EXPECT_TRUE(geometry::CheckReflectionRay(cell.tilt.Nominal(), t, true_mirror, X_tv).hits);
      // The simulator: the scan at the planned tilt sees an occluded box through the mirror.
      const datasets::RenderedScan r = datasets::RenderEvalReflection(sc, fr, static_cast<int>(si),
                                                                      static_cast<int>(fi), 0, t, *options_);
      std::set<std::int32_t> occluded;
      for (int b : fr.occluded_boxes) occluded.insert(datasets::BoxLabel(R, b));
      std::size_t seen = 0;
      for (std::size_t i = 0; i < r.truth.label.size(); ++i)
        if (r.truth.via_mirror[i] && occluded.count(r.truth.label[i])) ++seen;
      EXPECT_GE(seen, 20u) << "occluded box pixels seen through the mirror at " << t * kRadToDeg << " deg";
      EXPECT_NEAR(t * kRadToDeg, fr.reflection_tilts_rad.at(0) * kRadToDeg, kOracleToleranceDeg);
    }
  }
  // Most frames put the arm above the threshold (the study reports the share).
  EXPECT_GE(planned, frames / 2);
}

TEST(Table1TiltsCompare, NearestPlannedTiltPerOracleTilt) {
  std::vector<studies::Table1TiltRecord> recs(3);
  recs[0].oracle_deg = {40.0};
  recs[0].planned_deg = {41.5};
  recs[1].oracle_deg = {45.0, 50.0};
  recs[1].planned_deg = {49.0, 45.5};
  recs[2].oracle_deg = {47.0};  // no scan planned
  const studies::Table1TiltDifference d = studies::CompareTilts(recs);
  EXPECT_EQ(d.frames, 2);
  EXPECT_EQ(d.frames_unplanned, 1);
  EXPECT_NEAR(d.mean_deg, (1.5 + 0.5 + 1.0) / 3.0, 1e-12);
  EXPECT_NEAR(d.max_deg, 1.5, 1e-12);
}


// The two-robot cell (datasets/cells/two_robots.yaml, the paper's N robots): the study's planner
// with one scan per target (--scan-per-target) detects two occlusion regions, plans two tilts,
// and each target's shadow is observed better with its reflection scan than by the direct
// scan alone (share of the shadow's floor cells holding a fused point below the threshold).
TEST(Table1TwoRobots, TwoRegionsTwoTiltsAndBothShadowsBetterSeen) {
  const datasets::CellConfig cell0 =
      datasets::LoadCell(std::string(MIRRORCAL_SOURCE_DIR) + "/datasets/cells/two_robots.yaml");
  ASSERT_EQ(cell0.robots.size(), 2u);
  const fs::path dir = fs::path(MIRRORCAL_TEST_TMP_DIR) / ("table1_two_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir.parent_path());
  datasets::EvalSetOptions eo;
  eo.scenes = 1;
  eo.frames = 3;
  eo.decimation = 4;
  const datasets::EvalSetSummary set = datasets::GenerateEvalSet(cell0, dir.string(), eo);
  const datasets::EvalScene& sc = set.scenes.at(0);
  const datasets::CellConfig& cell = sc.cell;
  const geometry::Plane nominal = datasets::NominalMirror(cell, 0).plane().Canonical();
  const double radius = cell.tilt.Nominal().radius();
  pipeline::TiltPlanningOptions po;
  po.merge_targets = false;  // what --scan-per-target sets
  for (std::size_t fi = 0; fi < sc.frames.size(); ++fi) {
    const datasets::EvalFrame& fr = sc.frames[fi];
    SCOPED_TRACE(fr.dir);
    const datasets::Capture stored = datasets::LoadCapture((dir / fr.dir).string());
    const pipeline::OcclusionDetection det = pipeline::DetectOcclusions(cell, stored.scans.at(0));
    ASSERT_EQ(det.regions.size(), 2u);
    const pipeline::TiltPlan plan = pipeline::PlanTilts(cell, pipeline::PlanningTiltUnit(cell, radius),
                                                        {pipeline::MakePlanningMirror(cell, 0, nominal)}, det, po);
    ASSERT_EQ(plan.scans.size(), 2u);
    EXPECT_EQ(plan.unreachable, 0);
    // The shadow share seen: floor cells of region g's shadow holding a point below the threshold.
    auto seen_share = [&](const datasets::Capture& cap, int g) {
      const pipeline::FusedCloud fused = pipeline::FuseToWorld(cell, cap, nominal, radius);
      const datasets::BevGrid& grid = det.grid;
      std::vector<std::uint8_t> hit(det.regions[g].shadow_mask.size(), 0);
      for (Eigen::Index i = 0; i < fused.points.cols(); ++i) {
        const Vec3 p = fused.points.col(i);
        if (p.z() >= det.height_threshold_m) continue;
        const int c = static_cast<int>(std::floor((p.x() - grid.origin_m.x()) / grid.resolution_m));
        const int r = grid.height_px - 1 - static_cast<int>(std::floor((p.y() - grid.origin_m.y()) / grid.resolution_m));
        if (c < 0 || r < 0 || c >= grid.width_px || r >= grid.height_px) continue;
        hit[static_cast<std::size_t>(r) * grid.width_px + c] = 1;
      }
      std::size_t n = 0, seen = 0;
      for (std::size_t k = 0; k < hit.size(); ++k) {
        if (!det.regions[g].shadow_mask[k]) continue;
        ++n;
        seen += hit[k];
      }
      return n ? static_cast<double>(seen) / n : 0.0;
    };
    datasets::Capture direct;
    direct.scans.push_back(stored.scans.at(0));
    for (std::size_t k = 0; k < plan.scans.size(); ++k) {
      ASSERT_EQ(plan.scans[k].targets.size(), 1u);
      const int g = plan.targets.at(plan.scans[k].targets[0]).region;
      datasets::Capture with = direct;
      with.scans.push_back(datasets::RenderEvalReflection(sc, fr, 0, static_cast<int>(fi), static_cast<int>(k),
                                                          plan.scans[k].tilt_cmd_rad, eo)
                               .scan);
      const double before = seen_share(direct, g), after = seen_share(with, g);
      // Strictly better, and by at least a quarter of what the planner predicted from the
      // direct scan (the prediction counts a cell the mirror's rays reach; at decimation 4 the
      // mirror view samples the floor sparser than these 1 cm cells, so about half of them get
      // a point: robot 1's shadow, predicted 92 %, gains 37-41 points). The moving arm
      // (robot 0) reaches toward the mirror and hides most of its own shadow from it too
      // (predicted 2-6 %, gains 2-12 points).
      EXPECT_GT(after, before) << "region " << g;
      EXPECT_GE(after - before, 0.25 * plan.scans[k].predicted_coverage.at(0))
          << "region " << g << ": " << before << " -> " << after << ", predicted "
          << plan.scans[k].predicted_coverage[0] << " at " << plan.scans[k].tilt_cmd_rad * kRadToDeg << " deg";
    }
  }
  fs::remove_all(dir);
}

}  // namespace
}  // namespace mirrorcal
