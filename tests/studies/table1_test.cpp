// Table I on a tiny eval set (2 scenes x 2 frames, decimated): the table has the paper's
// ordering where it must (two sensors see at least what the direct view sees), coverage is a
// share, the files read back, and shards merge into exactly the unsharded result.
#include "mirrorcal/studies/table1.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "mirrorcal/geometry/error.hpp"

namespace mirrorcal::studies {
namespace {

namespace fs = std::filesystem;

// Per process: CTest runs the tests of this suite as separate processes, possibly in parallel,
// and each one runs the fixture's study.
fs::path TmpDir(const std::string& name) {
  const fs::path d =
      fs::path(MIRRORCAL_TEST_TMP_DIR) / ("table1_" + std::to_string(::getpid())) / name;
  fs::remove_all(d);
  fs::create_directories(d.parent_path());
  return d;
}

std::string Slurp(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  std::ostringstream os;
  os << f.rdbuf();
  return os.str();
}

Table1Options Tiny() {
  Table1Options o;
  o.scenes = 2;  // scene 0 easy, scene 1 hard
  o.frames = 2;
  o.decimation = 4;
  o.displacement_deg = 2.0;
  o.calibration_decimation = 4;
  return o;
}

const Table1Row& RowOf(const std::vector<Table1Row>& rows, const std::string& name) {
  for (const Table1Row& r : rows)
    if (r.column.name == name) return r;
  ADD_FAILURE() << "no column " << name;
  return rows.front();
}

class Table1Test : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new fs::path(TmpDir("full"));
    result_ = new Table1Result(RunTable1(datasets::DefaultCell(), Tiny(), dir_->string()));
    WriteTable1(*result_, dir_->string());
  }
  static void TearDownTestSuite() {
    delete result_;
    delete dir_;
    fs::remove_all(fs::path(MIRRORCAL_TEST_TMP_DIR) / ("table1_" + std::to_string(::getpid())));
  }
  static fs::path* dir_;
  static Table1Result* result_;
};
fs::path* Table1Test::dir_ = nullptr;
Table1Result* Table1Test::result_ = nullptr;

TEST_F(Table1Test, TwoSensorsDetectAtLeastAsWellAsTheDirectViewAndCoverageIsAShare) {
  const Table1Result& r = *result_;
  ASSERT_EQ(r.frames.size(), 4u);
  ASSERT_EQ(r.ground_truth.images.size(), 4u);
  const std::vector<Table1Row> rows = SummarizeTable1(r);
  ASSERT_EQ(rows.size(), 6u);  // 4 strategies + nominal@+2 + calibrated@+2
  const Table1Row& direct = RowOf(rows, "direct");
  const Table1Row& two = RowOf(rows, "two-sensors");
  const Table1Row& fused = RowOf(rows, "direct+reflection");
  EXPECT_EQ(direct.images_easy, 2);
  EXPECT_EQ(direct.images_hard, 2);
  for (const Table1Row& x : rows) {
    for (double m : {x.map50_easy, x.map50_hard, x.map50_all, x.map75_all}) {
      EXPECT_GE(m, 0.0) << x.column.name;
      EXPECT_LE(m, 1.0) << x.column.name;
    }
    EXPECT_GE(x.coverage_target, 0.0);
    EXPECT_LE(x.coverage_target, 1.0);
    EXPECT_GT(x.targets, 0) << "every frame hides a box";
  }
  EXPECT_GE(two.map50_all, direct.map50_all);
  EXPECT_GE(two.map75_all, direct.map75_all);
  EXPECT_NEAR(two.coverage_relative, 1.0, 1e-12);  // the reference
  // The arm hides part of every target in the direct view; the second sensor and the mirror
  // see some of it.
  EXPECT_GT(two.coverage_target, direct.coverage_target);
  EXPECT_GT(fused.coverage_target, direct.coverage_target);
  for (const Table1Coverage& c : r.coverage) {
    EXPECT_GE(c.coverage, 0.0);
    EXPECT_LE(c.coverage, 1.0);
  }
  // The recalibration found the 2 deg displacement (reflection error 2 x 2 deg = 4 deg before).
  ASSERT_EQ(r.calibrations.size(), 1u);
  EXPECT_TRUE(r.calibrations[0].success);
  EXPECT_NEAR(r.calibrations[0].nominal_rotation_deg, 4.0, 0.01);
  EXPECT_LT(r.calibrations[0].rotation_deg, 0.1);
  // The generated sets are gone.
  EXPECT_FALSE(fs::exists(*dir_ / "eval_sets"));
}

TEST_F(Table1Test, FilesReadBackAndScoreTheSame) {
  ASSERT_TRUE(fs::exists(*dir_ / "table1.csv"));
  ASSERT_TRUE(fs::exists(*dir_ / "coco" / "ground_truth.json"));
  const Table1Result back = ReadTable1(dir_->string());
  ASSERT_EQ(back.frames.size(), result_->frames.size());
  ASSERT_EQ(back.coverage.size(), result_->coverage.size());
  const std::vector<Table1Row> a = SummarizeTable1(*result_), b = SummarizeTable1(back);
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t k = 0; k < a.size(); ++k) {
    EXPECT_EQ(a[k].map50_all, b[k].map50_all) << a[k].column.name;
    EXPECT_EQ(a[k].map75_avg, b[k].map75_avg) << a[k].column.name;
    EXPECT_EQ(a[k].coverage_relative, b[k].coverage_relative) << a[k].column.name;
  }
  const fs::path again = TmpDir("rewritten");
  WriteTable1(back, again.string());
  for (const char* f : {"table1.csv", "sweep.csv", "coverage.csv", "frames.csv", "calibrations.csv",
                        "config.txt", "coco/ground_truth.json", "coco/direct.json"})
    EXPECT_EQ(Slurp(again / f), Slurp(*dir_ / f)) << f;
}

TEST_F(Table1Test, ShardsMergeIntoTheUnshardedResult) {
  std::vector<std::string> shards;
  for (int k = 1; k <= 2; ++k) {
    Table1Options o = Tiny();
    o.shard_index = k;
    o.shard_count = 2;
    const fs::path d = TmpDir("shard" + std::to_string(k));
    const Table1Result s = RunTable1(datasets::DefaultCell(), o, d.string());
    EXPECT_EQ(s.frames.size(), 2u);
    WriteTable1(s, d.string());
    EXPECT_FALSE(fs::exists(d / "table1.csv")) << "a shard is not scored on its own";
    shards.push_back(d.string());
  }
  const fs::path merged = TmpDir("merged");
  MergeTable1(shards, merged.string());
  for (const char* f : {"table1.csv", "sweep.csv", "coverage.csv", "frames.csv", "calibrations.csv",
                        "config.txt", "coco/ground_truth.json", "coco/direct+reflection.json",
                        "coco/nominal@+2.000.json"})
    EXPECT_EQ(Slurp(merged / f), Slurp(*dir_ / f)) << f;
  // A missing shard is named.
  try {
    MergeTable1({shards[0]}, TmpDir("partial").string());
    FAIL();
  } catch (const InputError& e) {
    EXPECT_EQ(e.field(), "frame 1");
  }
}

}  // namespace
}  // namespace mirrorcal::studies
