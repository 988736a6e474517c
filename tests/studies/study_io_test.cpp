// Study files without running a study (studies/src/io.cpp): ReadStudy parses every number
// checked and names the file, row and column of a bad one; WriteStudy leaves no temporary file
// behind; StudyOptions::Validate names the field path.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "mirrorcal/datasets/cell.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "study_fixtures.hpp"
#include "mirrorcal/studies/study.hpp"

namespace mirrorcal::studies {
namespace {

namespace fs = std::filesystem;

using test::Slurp;
using test::TinyMirrorAngle;
fs::path TmpDir(const std::string& name) { return test::TmpDir("study_io", name); }

// A study written without running it: one pose, the tiny plan, one successful record per
// capture group and the others failed (nan errors, as a failed calibration leaves them).
StudyResult HandMadeStudy() {
  StudyResult r;
  r.options = TinyMirrorAngle();
  r.cell_name = "default";
  r.cell_hash = "0123456789abcdef";
  StudyPose p;
  p.name = "pose1";
  p.source = "random";
  p.joints_rad = {0.1, 0.2, 1.5, 0.0, 1.0, 0.0};
  p.points.n_points = 6099.0;
  p.points.direct = 5131;
  p.points.reflect = 484;
  p.information.overlap_points = 30;
  p.information.log_det = 55.44;
  p.information.invertible = true;
  p.information.normal_std_rad = 0.004;
  p.floor_clearance_m = 0.1;
  p.attempts = 3;
  r.poses = {p};
  for (const StudyRun& run : PlanStudyRuns(r.options, r.poses)) {
    StudyRecord x;
    x.run = run;
    x.n_points = 6099.0;
    x.success = run.repetition == 0;
    x.termination =
        x.success ? geometry::Termination::kConverged : geometry::Termination::kNoOverlap;
    const double v = x.success ? 0.25 : std::nan("");
    x.rotation_deg = x.translation_mm = x.normal_deg = x.offset_mm = v;
    x.radius_mm = x.radius_error_mm = x.residual_rms_mm = v;
    x.virtual_points = 1200;
    x.inliers = 900;
    r.records.push_back(x);
  }
  r.planned_runs = static_cast<int>(r.records.size());
  return r;
}

// Replaces the cell (data row `row`, 1-based, column `column`) of a study table.
void SetCell(const fs::path& file, int row, const std::string& column, const std::string& text) {
  std::istringstream is(Slurp(file));
  std::vector<std::string> lines;
  for (std::string line; std::getline(is, line);) lines.push_back(line);
  auto split = [](const std::string& line) {
    std::vector<std::string> cells;
    std::stringstream ss(line);
    for (std::string c; std::getline(ss, c, ',');) cells.push_back(c);
    if (!line.empty() && line.back() == ',') cells.push_back("");
    return cells;
  };
  const std::vector<std::string> header = split(lines.at(0));
  const auto col = std::find(header.begin(), header.end(), column) - header.begin();
  ASSERT_LT(col, static_cast<long>(header.size())) << column;
  std::vector<std::string> cells = split(lines.at(row));
  cells.at(col) = text;
  std::string joined;
  for (std::size_t i = 0; i < cells.size(); ++i) joined += (i ? "," : "") + cells[i];
  lines.at(row) = joined;
  std::ofstream out(file, std::ios::binary | std::ios::trunc);
  for (const std::string& line : lines) out << line << "\n";
}

// Replaces the line starting with `key=` of a key=value file.
void SetValue(const fs::path& file, const std::string& key, const std::string& value) {
  std::istringstream is(Slurp(file));
  std::string text;
  for (std::string line; std::getline(is, line);)
    text += (line.rfind(key + "=", 0) == 0 ? key + "=" + value : line) + "\n";
  std::ofstream(file, std::ios::binary | std::ios::trunc) << text;
}

TEST(Study, ReadStudyRoundTripsAndKeepsTheNanOfFailedRuns) {
  const fs::path dir = TmpDir("readback");
  const StudyResult r = HandMadeStudy();
  WriteStudy(r, dir.string());
  const StudyResult back = ReadStudy(dir.string());
  ASSERT_EQ(back.records.size(), r.records.size());
  EXPECT_EQ(back.planned_runs, r.planned_runs);
  EXPECT_EQ(back.options.ConfigText(), r.options.ConfigText());
  for (std::size_t i = 0; i < r.records.size(); ++i) {
    EXPECT_EQ(back.records[i].run.capture_seed, r.records[i].run.capture_seed);
    EXPECT_EQ(back.records[i].success, r.records[i].success);
    if (r.records[i].success)
      EXPECT_EQ(back.records[i].rotation_deg, 0.25);
    else
      EXPECT_TRUE(std::isnan(back.records[i].rotation_deg));
  }
  ASSERT_EQ(back.poses.size(), 1u);
  EXPECT_EQ(back.poses[0].points.direct, 5131);
}

TEST(Study, ReadStudyRejectsACorruptNumberNamingTheFileRowAndColumn) {
  struct Case {
    std::string file;  // row > 0: a table's SetCell(row, column); else SetValue(column)
    int row;
    std::string column, text, field;
  };
  const std::vector<Case> cases = {
      {"results.csv", 3, "rotation_deg", "abc", "row 3:rotation_deg"},
      {"results.csv", 1, "translation_mm", "1.5mm", "row 1:translation_mm"},
      {"results.csv", 2, "residual_rms_mm", "", "row 2:residual_rms_mm"},
      {"results.csv", 1, "mirror_deg", "nan", "row 1:mirror_deg"},  // must be finite
      {"results.csv", 2, "run_index", "1.5", "row 2:run_index"},
      {"results.csv", 2, "inliers", "99999999999", "row 2:inliers"},  // beyond int
      {"results.csv", 1, "capture_seed", "-1", "row 1:capture_seed"},
      {"results.csv", 1, "success", "tru", "row 1:success"},
      {"results.csv", 4, "joints_deg", "1;2;x;4;5;6", "row 4:joints_deg"},
      {"results.csv", 1, "n_points", " 6099.0", "row 1:n_points"},
      {"poses.csv", 1, "n_points", "1e999", "row 1:n_points"},
      {"poses.csv", 1, "attempts", "3x", "row 1:attempts"},
      {"config.txt", 0, "runs", "2x", "runs"},
      {"config.txt", 0, "seed", "-7", "seed"},
      {"config.txt", 0, "floor_margin_m", "0.02.1", "floor_margin_m"},
      {"config.txt", 0, "angles_deg", "-1,two", "angles_deg"},
      {"shard.txt", 0, "planned_runs", "4x", "planned_runs"},
      {"shard.txt", 0, "shard", "1/1x", "shard"},
  };
  for (const Case& c : cases) {
    const fs::path dir = TmpDir("corrupt");
    WriteStudy(HandMadeStudy(), dir.string());
    if (c.row > 0)
      SetCell(dir / c.file, c.row, c.column, c.text);
    else
      SetValue(dir / c.file, c.column, c.text);
    try {
      ReadStudy(dir.string());
      ADD_FAILURE() << c.file << " " << c.field << " = '" << c.text << "' was accepted";
    } catch (const InputError& e) {
      EXPECT_EQ(e.source(), (dir / c.file).string()) << e.what();
      EXPECT_EQ(e.field(), c.field) << e.what();
    }
  }
  // timings.csv: "run,<index>,<seconds>" lines.
  const fs::path dir = TmpDir("corrupt_timings");
  WriteStudy(HandMadeStudy(), dir.string());
  std::ofstream(dir / "timings.csv", std::ios::trunc) << "kind,name,seconds\nrun,0,fast\n";
  try {
    ReadStudy(dir.string());
    ADD_FAILURE() << "timings.csv seconds 'fast' was accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(e.source(), (dir / "timings.csv").string());
    EXPECT_EQ(e.field(), "row 1:seconds");
  }
}

TEST(Study, AFailedWriteLeavesNoTemporaryFiles) {
  // results.csv is taken by a non-empty directory: WriteStudy fails naming it, and no
  // temporary file is left in the study directory.
  const fs::path dir = TmpDir("failed_write");
  fs::create_directories(dir / "results.csv");
  std::ofstream(dir / "results.csv" / "keep.txt") << "keep";
  try {
    WriteStudy(HandMadeStudy(), dir.string());
    ADD_FAILURE() << "no error";
  } catch (const InputError& e) {
    EXPECT_EQ(e.source(), (dir / "results.csv").string());
  }
  for (const auto& e : fs::directory_iterator(dir))
    EXPECT_EQ(e.path().filename().string().find(".tmp"), std::string::npos) << e.path();
}

TEST(StudyOptions, ValidateNamesTheFieldPath) {
  EXPECT_EQ(StudyOptions{}.Validate(), "");
  EXPECT_EQ(TinyMirrorAngle().Validate(), "");
  StudyOptions o;
  o.runs = 0;
  EXPECT_EQ(o.Validate(), "runs: must be in [1, 100000]");
  o = StudyOptions{};
  o.methods = {"rigid", "bogus"};
  EXPECT_EQ(o.Validate().rfind("methods: 'bogus' is not a method", 0), 0u) << o.Validate();
  o = StudyOptions{};
  o.counting.alpha = -1.0;  // nested: prefixed with the member name
  EXPECT_EQ(o.Validate().rfind("counting.alpha: ", 0), 0u) << o.Validate();
  try {
    RunStudy(datasets::DefaultCell(), o);
    ADD_FAILURE() << "no InputError";
  } catch (const InputError& e) {
    EXPECT_EQ(e.source(), "<options>");
    EXPECT_EQ(e.field(), "counting.alpha");
  }
  // Read back from a study directory, the error names config.txt and states the reason once.
  const fs::path dir = TmpDir("bad_config");
  WriteStudy(HandMadeStudy(), dir.string());
  SetValue(dir / "config.txt", "runs", "0");
  try {
    ReadStudy(dir.string());
    ADD_FAILURE() << "no InputError";
  } catch (const InputError& e) {
    EXPECT_EQ(e.source(), (dir / "config.txt").string());
    EXPECT_EQ(e.field(), "runs");
    EXPECT_EQ(std::string(e.what()),
              (dir / "config.txt").string() + ": field 'runs': must be in [1, 100000]");
  }
}

TEST(StudyOptions, VariedBoxesRoundTripAndOldStudiesReadAsFixed) {
  StudyOptions o;
  EXPECT_TRUE(o.vary_boxes);  // a study measures over scenes unless told otherwise
  o.min_boxes = 3;
  o.max_boxes = 2;
  EXPECT_EQ(o.Validate(), "max_boxes: must be in [min_boxes, 20]");
  o.max_boxes = 21;
  EXPECT_EQ(o.Validate(), "max_boxes: must be in [min_boxes, 20]");
  o.min_boxes = -1;
  EXPECT_EQ(o.Validate(), "min_boxes: must be in [0, 20]");

  StudyResult r = HandMadeStudy();
  r.options.vary_boxes = true;
  r.options.min_boxes = 2;
  r.options.max_boxes = 5;
  const fs::path dir = TmpDir("varied_boxes");
  WriteStudy(r, dir.string());
  StudyResult back = ReadStudy(dir.string());
  EXPECT_TRUE(back.options.vary_boxes);
  EXPECT_EQ(back.options.min_boxes, 2);
  EXPECT_EQ(back.options.max_boxes, 5);
  // A config.txt written before the option (no vary_boxes line) had the cell's boxes.
  std::istringstream is(Slurp(dir / "config.txt"));
  std::string text;
  for (std::string line; std::getline(is, line);)
    if (line.rfind("vary_boxes=", 0) != 0 && line.rfind("min_boxes=", 0) != 0 &&
        line.rfind("max_boxes=", 0) != 0)
      text += line + "\n";
  std::ofstream(dir / "config.txt", std::ios::binary | std::ios::trunc) << text;
  back = ReadStudy(dir.string());
  EXPECT_FALSE(back.options.vary_boxes);
}

}  // namespace
}  // namespace mirrorcal::studies
