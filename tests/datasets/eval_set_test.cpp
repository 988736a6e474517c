// The evaluation-set generator on a tiny configuration: scene box counts, determinism, the arm
// occluding a box in every frame's direct view (checked from the written truth labels against
// an arm-free render), BEV masks matching the box footprints.
#include "mirrorcal/datasets/eval_set.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "mirrorcal/datasets/capture_io.hpp"
#include "mirrorcal/geometry/error.hpp"

namespace mirrorcal::datasets {
namespace {

namespace fs = std::filesystem;

// Per process: CTest runs each test of the suite in its own process, in parallel, and each
// generates the shared set in its SetUpTestSuite.
std::string TmpDir(const std::string& name) {
  const fs::path p = fs::path(MIRRORCAL_TEST_TMP_DIR) / "eval_set_test" /
                     (name + "-" + std::to_string(::getpid()));
  fs::remove_all(p);
  fs::create_directories(p.parent_path());
  return p.string();
}

std::string ReadFile(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

EvalSetOptions Tiny() {
  EvalSetOptions o;
  o.scenes = 2;  // one easy, one hard
  o.frames = 2;
  o.decimation = 8;
  o.seed = 42;
  return o;
}

// One generated set shared by the tests (generation is the expensive part).
class EvalSetTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new std::string(TmpDir("a"));
    summary_ = new EvalSetSummary(GenerateEvalSet(datasets::DefaultCell(), *dir_, Tiny()));
  }
  static void TearDownTestSuite() {
    fs::remove_all(*dir_);
    delete summary_;
    delete dir_;
  }
  static std::string* dir_;
  static EvalSetSummary* summary_;
};
std::string* EvalSetTest::dir_ = nullptr;
EvalSetSummary* EvalSetTest::summary_ = nullptr;

TEST_F(EvalSetTest, SceneBoxCountsAreInRange) {
  ASSERT_EQ(summary_->scenes.size(), 2u);
  const EvalScene& easy = summary_->scenes[0];
  const EvalScene& hard = summary_->scenes[1];
  EXPECT_FALSE(easy.hard);
  EXPECT_TRUE(hard.hard);
  EXPECT_GE(easy.boxes.size(), 1u);
  EXPECT_LE(easy.boxes.size(), 3u);
  EXPECT_GE(hard.boxes.size(), 4u);
  EXPECT_LE(hard.boxes.size(), 6u);
  EXPECT_TRUE(summary_->default_second_sensor);  // the default cell has none
  for (const EvalScene& sc : summary_->scenes) {
    EXPECT_EQ(sc.frames.size(), 2u);
    EXPECT_TRUE(fs::exists(fs::path(*dir_) / sc.dir / "boxes.yaml"));
    // The scene's cell reproduces its boxes.
    const datasets::CellConfig cell = datasets::LoadCell((fs::path(*dir_) / sc.dir / "cell.yaml").string());
    const auto boxes = datasets::PlaceBoxes(cell);
    ASSERT_EQ(boxes.size(), sc.boxes.size());
    for (std::size_t i = 0; i < boxes.size(); ++i)
      EXPECT_NEAR((boxes[i].center_xy_m - sc.boxes[i].center_xy_m).norm(), 0.0, 1e-9);
  }
  const std::string index = ReadFile(fs::path(*dir_) / "eval_set.yaml");
  EXPECT_NE(index.find("complete: true"), std::string::npos);
  EXPECT_NE(index.find("seed: 42"), std::string::npos);
}

TEST_F(EvalSetTest, SameSeedGivesIdenticalFiles) {
  const std::string dir2 = TmpDir("b");
  const EvalSetSummary again = GenerateEvalSet(datasets::DefaultCell(), dir2, Tiny());
  ASSERT_EQ(again.scenes.size(), summary_->scenes.size());
  for (std::size_t s = 0; s < again.scenes.size(); ++s) {
    const EvalScene& a = summary_->scenes[s];
    const EvalScene& b = again.scenes[s];
    ASSERT_EQ(a.frames.size(), b.frames.size());
    for (std::size_t f = 0; f < a.frames.size(); ++f) {
      EXPECT_EQ(datasets::HashCapture((fs::path(*dir_) / a.frames[f].dir).string()),
                datasets::HashCapture((fs::path(dir2) / b.frames[f].dir).string()));
      EXPECT_EQ(a.frames[f].hash, b.frames[f].hash);
    }
    EXPECT_EQ(ReadFile(fs::path(*dir_) / a.dir / "boxes.yaml"),
              ReadFile(fs::path(dir2) / b.dir / "boxes.yaml"));
  }
  EXPECT_EQ(ReadFile(fs::path(*dir_) / "eval_set.yaml"), ReadFile(fs::path(dir2) / "eval_set.yaml"));

  // A different seed gives a different set.
  EvalSetOptions other = Tiny();
  other.seed = 43;
  other.scenes = 1;
  other.frames = 1;
  const EvalSetSummary c = GenerateEvalSet(datasets::DefaultCell(), TmpDir("c"), other);
  EXPECT_NE(c.scenes[0].frames[0].hash, summary_->scenes[0].frames[0].hash);
}

TEST_F(EvalSetTest, ExistingDirectoryIsNotReplacedWithoutOverwrite) {
  EXPECT_THROW(GenerateEvalSet(datasets::DefaultCell(), *dir_, Tiny()), InputError);
  const std::string foreign = TmpDir("foreign");
  fs::create_directories(foreign);
  std::ofstream(fs::path(foreign) / "precious.txt") << "keep";
  EvalSetOptions o = Tiny();
  o.overwrite = true;
  EXPECT_THROW(GenerateEvalSet(datasets::DefaultCell(), foreign, o), InputError);
  EXPECT_TRUE(fs::exists(fs::path(foreign) / "precious.txt"));
}

// (Not in the fixture's suite: nothing needs the shared set.)
TEST(EvalSetCellTest, UnorganisedScansAreRefusedNamingTheField) {
  datasets::CellConfig cell = datasets::DefaultCell();
  cell.simulation.unorganised = true;
  const std::string dir = TmpDir("unorganised");
  try {
    GenerateEvalSet(cell, dir, Tiny());
    FAIL() << "no error";
  } catch (const InputError& e) {
    EXPECT_EQ(e.field(), "simulation.unorganised");
  }
  EXPECT_FALSE(fs::exists(dir));
}

TEST_F(EvalSetTest, ArmOccludesABoxInEveryDirectView) {
  for (const EvalScene& sc : summary_->scenes) {
    const int B = static_cast<int>(sc.boxes.size());
    // Arm-free direct view of the same boxes: box i has label BoxLabel(0, i).
    datasets::CellConfig free_cell = sc.cell;
    free_cell.robots.clear();
    datasets::SceneState free_state = datasets::SceneState::FromCell(free_cell);
    free_state.boxes = sc.boxes;
    datasets::RenderOptions ro;
    ro.decimation = Tiny().decimation;
    const datasets::ScanTruth ref = datasets::Simulator(free_cell, free_state).Render(0.0, ro).truth;
    std::vector<std::size_t> ref_count(B, 0);
    for (std::int32_t l : ref.label)
      if (l >= datasets::BoxLabel(0, 0) && l < datasets::BoxLabel(0, B)) ++ref_count[l - 1];

    for (const EvalFrame& f : sc.frames) {
      datasets::LoadOptions lo;
      lo.load_truth = true;
      const datasets::Capture cap = datasets::LoadCapture((fs::path(*dir_) / f.dir).string(), lo);
      ASSERT_EQ(cap.scans.size(), 3u);  // direct, reflection, second sensor
      EXPECT_EQ(cap.scans[0].tilt_rad, 0.0);
      EXPECT_GT(std::abs(cap.scans[1].tilt_rad), 0.5);
      EXPECT_EQ(cap.scans[2].sensor_id, "aux");
      std::size_t via = 0;
      for (std::uint8_t v : cap.truth[1].via_mirror) via += v;
      EXPECT_GT(via, 100u) << "the reflection scan sees the cell through the mirror";

      const int R = static_cast<int>(sc.cell.robots.size());
      std::vector<std::size_t> count(B, 0);
      for (std::int32_t l : cap.truth[0].label)
        if (l >= datasets::BoxLabel(R, 0) && l < datasets::BoxLabel(R, B))
          ++count[l - datasets::BoxLabel(R, 0)];
      bool dropped = false;
      for (int b = 0; b < B; ++b)
        dropped = dropped || (ref_count[b] > 0 && count[b] <= 0.9 * ref_count[b]);
      EXPECT_TRUE(dropped) << f.dir << ": no box lost >= 10 % of its pixels to the arm";
      EXPECT_FALSE(f.occluded_boxes.empty());
    }
  }
}

TEST_F(EvalSetTest, BevMasksMatchTheBoxFootprints) {
  const BevGrid& g = summary_->grid;
  for (const EvalScene& sc : summary_->scenes) {
    int w = 0, h = 0;
    const auto instances = ReadPgm((fs::path(*dir_) / sc.dir / "bev_instances.pgm").string(), &w, &h);
    EXPECT_EQ(w, g.width_px);
    EXPECT_EQ(h, g.height_px);
    for (std::size_t i = 0; i < sc.boxes.size(); ++i) {
      std::ostringstream name;
      name << "box_" << (i < 10 ? "0" : "") << i << ".pgm";
      const auto mask = ReadPgm((fs::path(*dir_) / sc.dir / "masks" / name.str()).string(), &w, &h);
      std::size_t area = 0, in_instances = 0;
      Vec2 centroid = Vec2::Zero();
      for (int r = 0; r < h; ++r)
        for (int c = 0; c < w; ++c) {
          const std::size_t k = static_cast<std::size_t>(r) * w + c;
          if (!mask[k]) continue;
          ++area;
          centroid += g.PixelCentre(c, r);
          in_instances += instances[k] == i + 1 ? 1 : 0;
        }
      const datasets::BoxPlacement& b = sc.boxes[i];
      const double expected = b.size_m.x() * b.size_m.y() / (g.resolution_m * g.resolution_m);
      EXPECT_NEAR(area / expected, 1.0, 0.03) << sc.dir << " box " << i;
      EXPECT_EQ(area, sc.mask_pixels[i]);
      EXPECT_EQ(in_instances, area);  // boxes do not overlap
      EXPECT_LT((centroid / area - b.center_xy_m).norm(), g.resolution_m);
    }
  }
}

TEST(BevGridTest, RowZeroIsTheTopOfTheCell) {
  datasets::BoxesConfig cfg;
  const BevGrid g = MakeBevGrid(cfg, 0.01);
  EXPECT_LT(g.PixelCentre(0, g.height_px - 1).y(), g.PixelCentre(0, 0).y());
  datasets::BoxPlacement b;
  b.size_m = Vec3(0.1, 0.1, 0.1);
  b.center_xy_m = Vec2(0.3, 0.3);  // upper right quadrant
  const auto m = RasterizeBoxBev(g, b);
  std::size_t upper_right = 0, total = 0;
  for (int r = 0; r < g.height_px; ++r)
    for (int c = 0; c < g.width_px; ++c)
      if (m[static_cast<std::size_t>(r) * g.width_px + c]) {
        ++total;
        upper_right += (r < g.height_px / 2 && c > g.width_px / 2) ? 1 : 0;
      }
  EXPECT_EQ(total, 100u);
  EXPECT_EQ(upper_right, total);
}

TEST(ArmPoseTest, RandomPosesAreFreeAndDeterministic) {
  const datasets::CellConfig cell = datasets::DefaultCell();
  const auto boxes = datasets::PlaceBoxes(cell);
  const auto a = RandomArmPose(cell, boxes, 5);
  const auto b = RandomArmPose(cell, boxes, 5);
  const auto c = RandomArmPose(cell, boxes, 6);
  ASSERT_TRUE(a && b && c);
  EXPECT_EQ(*a, *b);
  EXPECT_NE(*a, *c);
  EXPECT_TRUE(ArmPoseIsFree(cell, boxes, 0, *a));
  // Arm folded down into the floor: joint 2 at its limit leaning forward, elbow folded down.
  EXPECT_FALSE(ArmPoseIsFree(cell, {}, 0, {0.0, 100.0 * M_PI / 180, 100.0 * M_PI / 180, 0, 0, 0}));
}

TEST(PgmTest, AFailedWriteIsAnInputErrorAndLeavesNoTemporaryFile) {
  // The mask's name is taken by a non-empty directory, so the final rename fails.
  const fs::path dir = TmpDir("pgm");
  const fs::path path = dir / "box_00.pgm";
  fs::create_directories(path);
  std::ofstream(path / "keep.txt") << "keep";
  try {
    WritePgm(path.string(), 2, 1, {0, 255});
    FAIL() << "no throw";
  } catch (const InputError& e) {
    EXPECT_EQ(e.source(), path.string());
    EXPECT_EQ(e.field(), "<file>");
  }
  std::vector<std::string> entries;
  for (const auto& e : fs::directory_iterator(dir)) entries.push_back(e.path().filename().string());
  EXPECT_EQ(entries, std::vector<std::string>{"box_00.pgm"});
  // And a good write reads back.
  WritePgm((dir / "ok.pgm").string(), 2, 1, {0, 255}, "comment");
  int w = 0, h = 0;
  EXPECT_EQ(ReadPgm((dir / "ok.pgm").string(), &w, &h), (std::vector<std::uint8_t>{0, 255}));
  EXPECT_EQ(w, 2);
  EXPECT_EQ(h, 1);
  fs::remove_all(dir);
}

TEST(EvalSetOptionsTest, ValidateNamesTheField) {
  EXPECT_EQ(EvalSetOptions{}.Validate(), "");
  EvalSetOptions o;
  o.frames = 0;
  EXPECT_EQ(o.Validate().rfind("frames: ", 0), 0u) << o.Validate();
  // GenerateEvalSet, the API boundary, throws it before touching the directory.
  const std::string dir = TmpDir("bad_options");
  try {
    GenerateEvalSet(datasets::DefaultCell(), dir, o);
    FAIL() << "no throw";
  } catch (const InputError& e) {
    EXPECT_EQ(e.source(), "<options>");
    EXPECT_EQ(e.field(), "frames");
  }
  EXPECT_FALSE(fs::exists(dir));
  o = EvalSetOptions{};
  o.easy_min_boxes = 4;  // > easy_max_boxes
  EXPECT_EQ(o.Validate().rfind("easy_min_boxes: ", 0), 0u) << o.Validate();
  o = EvalSetOptions{};
  o.bev_resolution_m = std::nan("");
  EXPECT_EQ(o.Validate().rfind("bev_resolution_m: ", 0), 0u) << o.Validate();
}

}  // namespace
}  // namespace mirrorcal::datasets
