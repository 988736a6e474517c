// Studies (studies/study.hpp, apps/cmd_study.cpp): sharding and merging reproduce the unsharded
// files byte for byte, run seeds depend on the run's parameters only, figures are rendered, and
// CLI errors name the flag.
#include "mirrorcal/studies/study.hpp"

#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>

#include "commands.hpp"
#include "mirrorcal/datasets/cell.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "study_fixtures.hpp"

namespace mirrorcal::studies {
namespace {

namespace fs = std::filesystem;

using test::Slurp;
using test::TinyMirrorAngle;
fs::path TmpDir(const std::string& name) { return test::TmpDir("study", name); }

const std::vector<std::string> kComparedFiles = {"config.txt", "poses.csv", "results.csv",
                                                 "results.jsonl", "summary.csv"};

TEST(Study, ShardsMergedEqualTheUnshardedRun) {
  const datasets::CellConfig cell = datasets::DefaultCell();
  const StudyOptions o = TinyMirrorAngle();
  const fs::path whole = TmpDir("whole"), s1 = TmpDir("shard1"), s2 = TmpDir("shard2"),
                 merged = TmpDir("merged");
  const StudyResult all = RunStudy(cell, o);
  ASSERT_EQ(all.planned_runs, 4);
  ASSERT_EQ(all.records.size(), 4u);
  WriteStudy(all, whole.string());

  StudyOptions a = o, b = o;
  a.shard_index = 1;
  a.shard_count = 2;
  b.shard_index = 2;
  b.shard_count = 2;
  b.jobs = 2;  // threads must not change the results
  const StudyResult ra = RunStudy(cell, a), rb = RunStudy(cell, b);
  EXPECT_EQ(ra.records.size() + rb.records.size(), 4u);
  EXPECT_FALSE(ra.records.empty());
  EXPECT_FALSE(rb.records.empty());
  WriteStudy(ra, s1.string());
  WriteStudy(rb, s2.string());
  // Shard order on the command line does not matter either.
  const StudyResult m = MergeStudies({s2.string(), s1.string()}, merged.string());
  EXPECT_EQ(m.records.size(), 4u);
  for (const std::string& f : kComparedFiles)
    EXPECT_EQ(Slurp(whole / f), Slurp(merged / f)) << f << " differs after merging";

  // Incomplete and overlapping shard sets are rejected, naming the problem.
  try {
    MergeStudies({s1.string()}, TmpDir("incomplete").string());
    ADD_FAILURE() << "merging one of two shards must fail";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("missing"), std::string::npos) << e.what();
  }
  EXPECT_THROW(MergeStudies({s1.string(), s1.string(), s2.string()}, TmpDir("dup").string()),
               InputError);
}

TEST(Study, RunSeedsDependOnTheRunNotOnItsPosition) {
  StudyOptions o;
  o.kind = StudyKind::kMirrorAngle;
  o.runs = 3;
  o.angles_deg = {-2.0, 0.0, 3.0};
  o.methods = {"rigid", "constrained-robot"};
  StudyPose p1, p2;
  p1.name = "pose1";
  p1.joints_rad = {0.1, 0.2, 1.5, 0.0, 1.0, 0.0};
  p2.name = "alg1";
  p2.joints_rad = {0.0, -0.1, 1.4, 0.0, 1.0, 0.0};
  const std::vector<StudyRun> plan = PlanStudyRuns(o, {p1, p2});
  ASSERT_EQ(plan.size(), 2u * 3u * 3u * 2u);

  // Another order of poses, angles and methods, and fewer of them: same seeds per run.
  StudyOptions o2 = o;
  o2.angles_deg = {3.0, -2.0};
  o2.methods = {"constrained-robot", "rigid"};
  const std::vector<StudyRun> plan2 = PlanStudyRuns(o2, {p2, p1});
  std::map<std::string, std::pair<std::uint64_t, std::uint64_t>> seeds;
  for (const StudyRun& r : plan) seeds[r.id] = {r.capture_seed, r.run_seed};
  for (const StudyRun& r : plan2) {
    ASSERT_TRUE(seeds.count(r.id)) << r.id;
    EXPECT_EQ(seeds[r.id].first, r.capture_seed) << r.id;
    EXPECT_EQ(seeds[r.id].second, r.run_seed) << r.id;
  }
  // Methods of one capture share its noise; runs of different captures or methods do not
  // share seeds.
  std::set<std::uint64_t> capture_seeds, run_seeds;
  for (const StudyRun& r : plan) {
    capture_seeds.insert(r.capture_seed);
    run_seeds.insert(r.run_seed);
  }
  EXPECT_EQ(capture_seeds.size(), plan.size() / 2);
  EXPECT_EQ(run_seeds.size(), plan.size());
  // A different study seed changes every seed.
  StudyOptions o3 = o;
  o3.seed = 2;
  const std::vector<StudyRun> plan3 = PlanStudyRuns(o3, {p1, p2});
  for (std::size_t i = 0; i < plan.size(); ++i) EXPECT_NE(plan[i].run_seed, plan3[i].run_seed);

  // Every run is in exactly one shard, and both methods of a capture in the same one.
  for (int n : {1, 2, 3, 7}) {
    std::map<int, int> owner;
    for (const StudyRun& r : plan) {
      int count = 0;
      for (int k = 1; k <= n; ++k) {
        if (!InShard(r, k, n)) continue;
        ++count;
        if (owner.count(r.group)) {
          EXPECT_EQ(owner[r.group], k);
        }
        owner[r.group] = k;
      }
      EXPECT_EQ(count, 1) << r.id << " in " << count << " of " << n << " shards";
    }
  }
}

TEST(Study, FiguresAreRenderedFromASmallStudy) {
  const std::string python = MIRRORCAL_TEST_PYTHON;
  const std::string probe = "\"" + python + "\" -c \"import matplotlib\" >/dev/null 2>&1";
  if (python.empty() || std::system(probe.c_str()) != 0)
    GTEST_SKIP() << "no python3 with matplotlib (" << (python.empty() ? "none found" : python)
                 << "); .ci installs python3-matplotlib";
  const datasets::CellConfig cell = datasets::DefaultCell();
  const std::string script = std::string(MIRRORCAL_SOURCE_DIR) + "/tools/plot_study.py";
  for (StudyKind kind : {StudyKind::kPoses, StudyKind::kMirrorAngle}) {
    StudyOptions o = TinyMirrorAngle();
    o.kind = kind;
    o.runs = 1;
    o.methods = {"rigid", "constrained-robot"};
    const fs::path dir = TmpDir(std::string("figures_") + ToString(kind));
    WriteStudy(RunStudy(cell, o), dir.string());
    const std::string cmd =
        "\"" + python + "\" \"" + script + "\" \"" + dir.string() + "\" >/dev/null";
    ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
    const std::vector<std::string> stems =
        kind == StudyKind::kPoses
            ? std::vector<std::string>{"poses_npoints", "poses_error"}
            : std::vector<std::string>{"mirror_angle_error", "mirror_angle_convergence"};
    for (const std::string& stem : stems) {
      for (const char* ext : {".png", ".svg"}) {
        const fs::path f = dir / "figures" / (stem + ext);
        ASSERT_TRUE(fs::exists(f)) << f;
        EXPECT_GT(fs::file_size(f), 1000u) << f;
      }
    }
  }
}

std::string FieldOf(const std::vector<std::string>& args) {
  try {
    apps::ParseStudyArgs(args);
  } catch (const InputError& e) {
    return e.field() + " | " + e.what();
  }
  return "<no error>";
}

TEST(StudyArgs, ErrorsNameTheFlag) {
  const std::vector<std::string> base = {"poses", "--out", "x"};
  auto with = [&](std::vector<std::string> extra, std::vector<std::string> head = {}) {
    std::vector<std::string> a = head.empty() ? base : head;
    a.insert(a.end(), extra.begin(), extra.end());
    return FieldOf(a);
  };
  EXPECT_EQ(with({"--shard", "3/2"}).rfind("--shard |", 0), 0u) << with({"--shard", "3/2"});
  EXPECT_EQ(with({"--shard", "1of2"}).rfind("--shard |", 0), 0u);
  EXPECT_EQ(with({"--runs", "0"}).rfind("--runs |", 0), 0u) << with({"--runs", "0"});
  EXPECT_EQ(with({"--methods", "rigid,icp"}).rfind("--methods |", 0), 0u);
  EXPECT_EQ(with({"--poses", "pose9"}).rfind("--poses |", 0), 0u);
  EXPECT_EQ(with({"--jobs", "0"}).rfind("--jobs |", 0), 0u);
  EXPECT_EQ(with({"--decimation", "0"}).rfind("--decimation |", 0), 0u);
  const std::vector<std::string> angle = {"mirror-angle", "--out", "x"};
  EXPECT_EQ(with({"--range", "40"}, angle).rfind("--range |", 0), 0u);
  EXPECT_EQ(with({"--step", "0"}, angle).rfind("--step |", 0), 0u);
  EXPECT_EQ(with({"--angles-deg", "1,1"}, angle).rfind("--angles-deg |", 0), 0u);
  // CLI11's own conversion errors keep the flag in the message.
  EXPECT_NE(with({"--runs", "many"}).find("--runs"), std::string::npos) << with({"--runs", "many"});
  EXPECT_NE(FieldOf({"poses"}).find("--out"), std::string::npos) << FieldOf({"poses"});
}

TEST(StudyArgs, QuickAndSweepDefaults) {
  const apps::StudyRequest q = apps::ParseStudyArgs(
      {"mirror-angle", "--out", "x", "--quick", "--runs", "3", "--shard", "2/4"});
  EXPECT_EQ(q.options.kind, StudyKind::kMirrorAngle);
  EXPECT_EQ(q.options.runs, 3);        // explicit flag wins over --quick
  EXPECT_EQ(q.options.decimation, 4);  // --quick
  EXPECT_EQ(q.options.shard_index, 2);
  EXPECT_EQ(q.options.shard_count, 4);
  EXPECT_EQ(q.options.angles_deg, (std::vector<double>{-4, -2, 0, 2, 4}));
  const apps::StudyRequest w =
      apps::ParseStudyArgs({"mirror-angle", "--out", "x", "--range", "15", "--step", "5"});
  EXPECT_EQ(w.options.angles_deg, (std::vector<double>{-15, -10, -5, 0, 5, 10, 15}));
  EXPECT_EQ(w.options.EffectivePoses(), (std::vector<std::string>{"pose4", "alg1"}));
  const apps::StudyRequest p = apps::ParseStudyArgs({"poses", "--out", "x"});
  EXPECT_EQ(p.options.EffectivePoses().size(), 8u);
  EXPECT_EQ(p.options.decimation, 2);
  const apps::StudyRequest m = apps::ParseStudyArgs({"merge", "--out", "y", "a", "b"});
  EXPECT_EQ(m.action, apps::StudyRequest::Action::kMerge);
  EXPECT_EQ(m.shard_dirs, (std::vector<std::string>{"a", "b"}));
}

}  // namespace
}  // namespace mirrorcal::studies
