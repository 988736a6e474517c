// `mirrorcal simulate` argument parsing (apps/cmd_simulate.cpp, through mirrorcal_cli): every
// bad input names its flag.
#include <gtest/gtest.h>

#include "commands.hpp"
#include "mirrorcal/geometry/error.hpp"

namespace mirrorcal::apps {
namespace {


// The field of the InputError thrown by parsing `args`, or "" when none is thrown.
std::string FailingField(std::vector<std::string> args) {
  args.insert(args.begin(), {"--out", "/nonexistent/x"});
  try {
    ParseSimulateArgs(args);
  } catch (const InputError& e) {
    return e.field();
  }
  return "";
}

TEST(SimulateArgsTest, DefaultsAndValues) {
  const SimulateRequest r = ParseSimulateArgs(
      {"--out", "o", "--seed", "9", "--mirror-rot-h-deg", "1.5", "--mirror-shift-mm=-5,2,3",
       "--joints-deg", "10,20,90,0,45,0", "--tilts-deg", "0,45.2,51", "--decimation", "4",
       "--no-noise", "--no-truth"});
  EXPECT_EQ(r.out_dir, "o");
  EXPECT_EQ(r.seed, 9u);
  EXPECT_EQ(r.cell.sensor.seed, 9u);
  EXPECT_EQ(r.cell_source, "<built-in default>");
  EXPECT_NEAR(r.cell.mirrors[0].displacement.rot_horizontal_rad, 1.5 * kDegToRad, 1e-12);
  EXPECT_EQ(r.cell.mirrors[0].displacement.rot_vertical_rad, 0.0);
  EXPECT_NEAR((r.cell.mirrors[0].displacement.translation_m - Vec3(-5e-3, 2e-3, 3e-3)).norm(), 0.0,
              1e-12);
  ASSERT_TRUE(r.joints_rad.has_value());
  EXPECT_NEAR((*r.joints_rad)[2], 90.0 * kDegToRad, 1e-12);
  EXPECT_FALSE(r.auto_tilts);
  ASSERT_EQ(r.tilts_rad.size(), 3u);
  EXPECT_NEAR(r.tilts_rad[1], 45.2 * kDegToRad, 1e-12);
  EXPECT_EQ(r.render.decimation, 4);
  EXPECT_FALSE(r.render.noise);
  EXPECT_FALSE(r.truth);

  const SimulateRequest d = ParseSimulateArgs({"--out", "o", "--tilts", "auto", "--random-motion"});
  EXPECT_TRUE(d.auto_tilts);
  EXPECT_TRUE(d.random_motion);
  EXPECT_TRUE(d.truth);
  EXPECT_TRUE(d.render.noise);
  EXPECT_FALSE(d.joints_rad.has_value());
}

TEST(SimulateArgsTest, ErrorsNameTheFlag) {
  EXPECT_EQ(FailingField({"--decimation", "0"}), "--decimation");
  EXPECT_EQ(FailingField({"--decimation", "300"}), "--decimation");
  EXPECT_EQ(FailingField({"--joints-deg", "1,2,3"}), "--joints-deg");
  EXPECT_EQ(FailingField({"--joints-deg", "0,20,100,0,60,abc"}), "--joints-deg");
  EXPECT_EQ(FailingField({"--joints-deg", "0,20,200,0,60,0"}), "--joints-deg");  // limits
  EXPECT_EQ(FailingField({"--joints-deg", "0,20,100,0,60,0", "--random-motion"}), "--joints-deg");
  EXPECT_EQ(FailingField({"--tilts-deg", "0,45,x"}), "--tilts-deg");
  EXPECT_EQ(FailingField({"--tilts-deg", "0,75"}), "--tilts-deg");  // outside [-60, 60]
  EXPECT_EQ(FailingField({"--tilts", "manual"}), "--tilts");
  EXPECT_EQ(FailingField({"--tilts", "auto", "--tilts-deg", "0"}), "--tilts-deg");
  EXPECT_EQ(FailingField({"--mirror-shift-mm", "1,2"}), "--mirror-shift-mm");
  EXPECT_EQ(FailingField({"--mirror-shift-mm", "1,2,nan"}), "--mirror-shift-mm");
  EXPECT_EQ(FailingField({"--mirror-rot-h-deg", "90"}), "--mirror-rot-h-deg");
  EXPECT_EQ(FailingField({"--mirror-rot-v-deg", "-46"}), "--mirror-rot-v-deg");
  EXPECT_EQ(FailingField({"--bogus"}), "<args>");
  EXPECT_EQ(FailingField({"--cell", "/nonexistent/cell.yaml"}), "<file>");
  EXPECT_EQ(FailingField({}), "");
  try {
    ParseSimulateArgs({"--decimation", "2"});  // --out missing
    FAIL() << "no throw";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("--out"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace mirrorcal::apps
