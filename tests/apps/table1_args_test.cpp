// `mirrorcal study table1` argument parsing: values reach Table1Options, bad flags are named.
#include <gtest/gtest.h>

#include "commands.hpp"
#include "mirrorcal/geometry/error.hpp"

namespace mirrorcal::apps {
namespace {

std::string FlagOf(const std::vector<std::string>& args) {
  try {
    ParseStudyArgs(args);
  } catch (const InputError& e) {
    return e.field();
  }
  return "<no error>";
}

TEST(Table1Args, ValuesReachTheOptions) {
  const StudyRequest r = ParseStudyArgs({"table1", "--out", "x", "--scenes", "3", "--frames", "7", "--decimation",
                                         "2", "--sweep-deg", "0.5,1", "--shard", "2/3", "--mask", "region",
                                         "--coverage-res-mm", "15", "--no-noise"});
  ASSERT_TRUE(r.table1);
  const studies::Table1Options& o = r.table1_options;
  EXPECT_EQ(o.scenes, 3);
  EXPECT_EQ(o.frames, 7);
  EXPECT_EQ(o.decimation, 2);
  EXPECT_FALSE(o.noise);
  EXPECT_EQ(o.sweep_deg, (std::vector<double>{0.5, 1.0}));
  EXPECT_EQ(o.shard_index, 2);
  EXPECT_EQ(o.shard_count, 3);
  EXPECT_EQ(o.detector.mask, pipeline::BoxMaskMode::kRegion);
  EXPECT_DOUBLE_EQ(o.CoverageResolution(), 0.015);
  const StudyRequest q = ParseStudyArgs({"table1", "--out", "x", "--quick"});
  EXPECT_EQ(q.table1_options.scenes, 2);
  EXPECT_EQ(q.table1_options.frames, 4);
  EXPECT_DOUBLE_EQ(q.table1_options.CoverageResolution(), 0.02);  // 5 mm x decimation 4
  EXPECT_EQ(q.table1_options.tilts, studies::Table1Tilts::kPlanner);  // the default
  EXPECT_TRUE(q.table1_options.planning.merge_targets);
  const StudyRequest p = ParseStudyArgs({"table1", "--out", "x", "--scan-per-target"});
  EXPECT_FALSE(p.table1_options.planning.merge_targets);
  const StudyRequest t = ParseStudyArgs({"table1", "--out", "x", "--tilts-from", "oracle"});
  EXPECT_EQ(t.table1_options.tilts, studies::Table1Tilts::kOracle);
}

TEST(Table1Args, BadFlagsAreNamed) {
  EXPECT_EQ(FlagOf({"table1", "--out", "x", "--scenes", "0"}), "--scenes");
  EXPECT_EQ(FlagOf({"table1", "--out", "x", "--shard", "3/2"}), "--shard");
  EXPECT_EQ(FlagOf({"table1", "--out", "x", "--mask", "ellipse"}), "--mask");
  EXPECT_EQ(FlagOf({"table1", "--out", "x", "--displacement-deg", "40"}), "--displacement-deg");
  EXPECT_EQ(FlagOf({"table1", "--out", "x", "--coverage-res-mm", "-1"}), "--coverage-res-mm");
  EXPECT_EQ(FlagOf({"table1", "--out", "x", "--tilts-from", "truth"}), "--tilts-from");
  EXPECT_EQ(FlagOf({"table1", "--out", "x", "--tilts-from", "oracle", "--scan-per-target"}), "--scan-per-target");
  EXPECT_EQ(FlagOf({"table1", "--scenes", "2"}), "<args>");  // --out is required
}

}  // namespace
}  // namespace mirrorcal::apps
