#include "mirrorcal/datasets/cell.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "mirrorcal/geometry/error.hpp"

namespace mirrorcal::datasets {
namespace {


std::string DefaultPath() {
  return std::string(MIRRORCAL_SOURCE_DIR) + "/datasets/cells/default.yaml";
}

std::string ReadDefault() {
  std::ifstream in(DefaultPath());
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// Replaces the first occurrence (the active key; the commented example comes last).
std::string ReplaceOnce(std::string text, const std::string& from, const std::string& to) {
  const auto pos = text.find(from);
  EXPECT_NE(pos, std::string::npos) << from;
  if (pos != std::string::npos) text.replace(pos, from.size(), to);
  return text;
}

// The field named by the InputError thrown for `yaml`, or "<no error>".
std::string FieldOfError(const std::string& yaml) {
  try {
    ParseCell(yaml, "bad.yaml");
  } catch (const InputError& e) {
    EXPECT_EQ(e.source(), "bad.yaml");
    return e.field();
  }
  return "<no error>";
}

TEST(CellTest, LoadsDefaultYamlAndMatchesBuiltInDefault) {
  const CellConfig c = LoadCell(DefaultPath());
  const CellConfig d = DefaultCell();
  EXPECT_EQ(c.name, "default");
  EXPECT_EQ(c.sensor.width_px, 1280);
  EXPECT_EQ(c.sensor.height_px, 1024);
  EXPECT_NEAR(c.sensor.hfov_rad, d.sensor.hfov_rad, 1e-12);
  EXPECT_NEAR(c.sensor.height_m, 2.1, 1e-12);
  EXPECT_NEAR(c.sensor.sigma_2m_m, 0.001, 1e-12);
  EXPECT_NEAR(c.tilt.r_m, 0.06, 1e-12);
  EXPECT_NEAR(c.tilt.resolution_rad, 0.01286 * kDegToRad, 1e-15);
  ASSERT_EQ(c.mirrors.size(), 1u);
  EXPECT_TRUE(c.mirrors[0].center_m.isApprox(d.mirrors[0].center_m));
  EXPECT_NEAR(c.mirrors[0].reflectance, 0.92, 1e-12);
  ASSERT_EQ(c.robots.size(), 1u);
  for (int k = 0; k < kRobotJoints; ++k)
    EXPECT_NEAR(c.robots[0].joints_rad[k], d.robots[0].joints_rad[k], 1e-12);
  EXPECT_EQ(c.boxes.count, d.boxes.count);
  EXPECT_FALSE(c.second_sensor.has_value());
  const geometry::Plane p = NominalMirror(c, 0).plane();
  EXPECT_TRUE(p.n.isApprox(Vec3::UnitX()));
  EXPECT_NEAR(p.d, 1.2, 1e-12);
}

TEST(CellTest, YamlRoundTripKeepsEveryField) {
  CellConfig c = DefaultCell();
  c.tilt.zero_offset_rad = 0.3 * kDegToRad;
  c.sensor.noise_model = NoiseModel::kLinear;
  c.mirrors[0].displacement = {1.5 * kDegToRad, -2.0 * kDegToRad, Vec3(0.004, -0.002, 0.01)};
  MirrorConfig m2 = c.mirrors[0];
  m2.id = "mirror1";
  m2.center_m = Vec3(0.0, -1.3, 1.1);
  m2.normal = Vec3(0.0, 1.0, 0.0);
  m2.width_axis = Vec3(1.0, 0.0, 0.0);
  c.mirrors.push_back(m2);
  RobotConfig r2 = c.robots[0];
  r2.id = "robot1";
  r2.base_position_m = Vec3(0.5, 0.4, 0.0);
  r2.base_yaw_rad = 30.0 * kDegToRad;
  c.robots.push_back(r2);
  SecondSensorConfig s;
  s.sensor.id = "aux";
  s.T_base_sensor = MakeTransform(Eigen::AngleAxisd(30.0 * kDegToRad, Vec3::UnitY()).toRotationMatrix(),
                                  Vec3(-1.0, 0.0, 0.3));
  c.second_sensor = s;

  const CellConfig b = ParseCell(CellToYaml(c), "roundtrip");
  EXPECT_EQ(b.sensor.noise_model, NoiseModel::kLinear);
  EXPECT_NEAR(b.tilt.zero_offset_rad, c.tilt.zero_offset_rad, 1e-12);
  ASSERT_EQ(b.mirrors.size(), 2u);
  EXPECT_NEAR(b.mirrors[0].displacement.rot_vertical_rad, -2.0 * kDegToRad, 1e-12);
  EXPECT_TRUE(
      b.mirrors[0].displacement.translation_m.isApprox(c.mirrors[0].displacement.translation_m));
  EXPECT_TRUE(b.mirrors[1].normal.isApprox(Vec3::UnitY()));
  ASSERT_EQ(b.robots.size(), 2u);
  EXPECT_NEAR(b.robots[1].base_yaw_rad, 30.0 * kDegToRad, 1e-12);
  ASSERT_TRUE(b.second_sensor.has_value());
  EXPECT_TRUE(b.second_sensor->T_base_sensor.isApprox(s.T_base_sensor, 1e-12));
  EXPECT_EQ(b.second_sensor->sensor.id, "aux");
}

TEST(CellTest, SaveAndLoadFile) {
  std::filesystem::create_directories(MIRRORCAL_TEST_TMP_DIR);
  const std::string path = std::string(MIRRORCAL_TEST_TMP_DIR) + "/cell_roundtrip.yaml";
  SaveCell(DefaultCell(), path);
  EXPECT_EQ(LoadCell(path).boxes.count, 4);
}

TEST(CellTest, RejectsBadFieldsNamingTheField) {
  const std::string y = ReadDefault();
  ASSERT_FALSE(y.empty());
  // missing required key
  EXPECT_EQ(FieldOfError(ReplaceOnce(y, "    size_m: [0.9, 1.2]", "")), "mirrors[0].size_m");
  EXPECT_EQ(FieldOfError(ReplaceOnce(y, "  r_m: 0.06", "")), "tilt.r_m");
  // NaN and infinity
  EXPECT_EQ(FieldOfError(ReplaceOnce(y, "height_m: 2.1", "height_m: .nan")), "sensor.height_m");
  EXPECT_EQ(FieldOfError(ReplaceOnce(y, "sigma_2m_mm: 1.0", "sigma_2m_mm: .inf")),
            "sensor.sigma_2m_mm");
  // negative sizes
  EXPECT_EQ(FieldOfError(ReplaceOnce(y, "size_m: [0.9, 1.2]", "size_m: [-0.9, 1.2]")),
            "mirrors[0].size_m");
  EXPECT_EQ(FieldOfError(ReplaceOnce(y, "size_min_m: [0.15, 0.15, 0.10]",
                                     "size_min_m: [0.15, -0.15, 0.10]")),
            "boxes.size_min_m");
  // unknown key (typo)
  // (reflectance is optional since real cells' files need not give it: the typo is unknown.)
  EXPECT_EQ(FieldOfError(ReplaceOnce(y, "    reflectance: 0.92", "    reflectanse: 0.92")),
            "mirrors[0].reflectanse");
  EXPECT_EQ(FieldOfError(ReplaceOnce(y, "    size_m: [0.9, 1.2]", "    size_n: [0.9, 1.2]")),
            "mirrors[0].size_m");  // a required key is reported missing first
  EXPECT_EQ(FieldOfError(ReplaceOnce(y, "    reflectance: 0.92",
                                     "    reflectance: 0.92\n    colour: silver")),
            "mirrors[0].colour");
  EXPECT_EQ(FieldOfError(y + "\nextra_section: 1\n"), "extra_section");
  // wrong types
  EXPECT_EQ(FieldOfError(ReplaceOnce(y, "count: 4", "count: four")), "boxes.count");
  EXPECT_EQ(FieldOfError(ReplaceOnce(y, "count: 4", "count: 2.5")), "boxes.count");
  EXPECT_EQ(FieldOfError(ReplaceOnce(y, "fov_deg: [60.0, 50.0]", "fov_deg: wide")),
            "sensor.fov_deg");
  EXPECT_EQ(FieldOfError(ReplaceOnce(y, "center_m: [-1.2, 0.0, 1.1]", "center_m: [-1.2, x, 1.1]")),
            "mirrors[0].center_m[1]");
  EXPECT_EQ(FieldOfError(ReplaceOnce(y, "noise_model: quadratic", "noise_model: cubic")),
            "sensor.noise_model");
  // out of range
  EXPECT_EQ(FieldOfError(ReplaceOnce(y, "reflectance: 0.92", "reflectance: 1.5")),
            "mirrors[0].reflectance");
  EXPECT_EQ(FieldOfError(ReplaceOnce(y, "[0.0, 20.0, 100.0, 0.0, 60.0, 0.0]",
                                     "[0.0, 20.0, 10.0, 0.0, 60.0, 0.0]")),
            "robots[0].joints_deg");
  EXPECT_EQ(FieldOfError(ReplaceOnce(y, "normal: [1.0, 0.0, 0.0]", "normal: [-1.0, 0.0, 0.0]")),
            "mirrors[0].normal");  // facing away from the sensor
  EXPECT_EQ(FieldOfError("name: [1"), "<root>");
}

// Every realism option and true-tilt deviation set away from its default.
CellConfig RealisticCell() {
  CellConfig c = DefaultCell();
  c.tilt.true_radius_offset_m = 0.003;
  c.tilt.true_axis_about_x_rad = 0.3 * kDegToRad;
  c.tilt.true_axis_about_z_rad = -0.2 * kDegToRad;
  SimulationConfig& s = c.simulation;
  s.grazing_returns = {true, 7.5 * kDegToRad, 4.0};
  s.mixed_pixels = {0.4, 0.03};
  s.range_error = {0.001, 0.0012};
  s.mirror_glass = {0.006, 1.51, 1.53, std::nullopt};
  s.mirror_bow = {0.0015, -0.0005};
  s.unorganised = true;
  return c;
}

TEST(CellTest, IdealSimulationAndTrueTiltLeaveTheYamlAsItWas) {
  // Off by default: no `simulation` block and no true-tilt keys, so the text (and the studies'
  // cell hash of it) of every existing cell is unchanged.
  const std::string y = CellToYaml(DefaultCell());
  EXPECT_EQ(y.find("simulation"), std::string::npos);
  EXPECT_EQ(y.find("true_"), std::string::npos);
  EXPECT_TRUE(DefaultCell().simulation.IsDefault());
  EXPECT_EQ(SimulationConfig{}.Validate(), "");
  const CellConfig c = LoadCell(DefaultPath());
  EXPECT_TRUE(c.simulation.IsDefault());
  EXPECT_EQ(c.tilt.true_radius_offset_m, 0.0);
  // The true unit of an ideal cell is the nominal one bit for bit, but for the encoder offset.
  const geometry::TiltUnitModel n = c.tilt.Nominal(), t = c.tilt.True();
  EXPECT_EQ(n.axis_direction, t.axis_direction);
  EXPECT_EQ(n.axis_point, t.axis_point);
  EXPECT_FALSE(RealisticCell().simulation.IsDefault());
}

TEST(CellTest, SimulationBlockAndTrueTiltRoundTrip) {
  const CellConfig c = RealisticCell();
  const std::string yaml = CellToYaml(c);
  EXPECT_NE(yaml.find("simulation:"), std::string::npos);
  const CellConfig b = ParseCell(yaml, "roundtrip");
  EXPECT_NEAR(b.tilt.true_radius_offset_m, 0.003, 1e-15);
  EXPECT_NEAR(b.tilt.true_axis_about_x_rad, 0.3 * kDegToRad, 1e-15);
  EXPECT_NEAR(b.tilt.true_axis_about_z_rad, -0.2 * kDegToRad, 1e-15);
  const SimulationConfig& s = b.simulation;
  EXPECT_TRUE(s.grazing_returns.enabled);
  EXPECT_NEAR(s.grazing_returns.floor_rad, 7.5 * kDegToRad, 1e-15);
  EXPECT_EQ(s.grazing_returns.max_noise_factor, 4.0);
  EXPECT_EQ(s.mixed_pixels.probability, 0.4);
  EXPECT_NEAR(s.mixed_pixels.jump_m, 0.03, 1e-15);
  EXPECT_NEAR(s.range_error.scale, 0.001, 1e-15);
  EXPECT_NEAR(s.range_error.bias_m, 0.0012, 1e-15);
  EXPECT_NEAR(s.mirror_glass.thickness_m, 0.006, 1e-15);
  EXPECT_EQ(s.mirror_glass.refractive_index, 1.51);
  EXPECT_EQ(s.mirror_glass.group_index, 1.53);
  EXPECT_NEAR(s.mirror_bow.sagitta_height_m, 0.0015, 1e-15);
  EXPECT_NEAR(s.mirror_bow.sagitta_width_m, -0.0005, 1e-15);
  EXPECT_TRUE(s.unorganised);
  // The file's units: millimetres, degrees, percent.
  EXPECT_NE(yaml.find("true_radius_offset_mm: 3"), std::string::npos) << yaml;
  EXPECT_NE(yaml.find("thickness_mm: 6"), std::string::npos) << yaml;
  EXPECT_NE(yaml.find("scale_percent: 0.1"), std::string::npos) << yaml;
}

TEST(CellTest, SimulationKeysAreOptionalWithTheStructDefaults) {
  const std::string y = ReadDefault() +
                        "\nsimulation:\n  mixed_pixels:\n    probability: 0.5\n"
                        "  mirror_glass:\n    thickness_mm: 4\n  grazing_returns:\n"
                        "    enabled: true\n";
  const CellConfig c = ParseCell(y, "partial");
  const SimulationConfig d;
  EXPECT_EQ(c.simulation.mixed_pixels.probability, 0.5);
  EXPECT_EQ(c.simulation.mixed_pixels.jump_m, d.mixed_pixels.jump_m);
  EXPECT_NEAR(c.simulation.mirror_glass.thickness_m, 0.004, 1e-15);
  EXPECT_EQ(c.simulation.mirror_glass.refractive_index, 1.5);
  EXPECT_TRUE(c.simulation.grazing_returns.enabled);
  EXPECT_EQ(c.simulation.grazing_returns.floor_rad, d.grazing_returns.floor_rad);
  EXPECT_EQ(c.simulation.range_error.bias_m, 0.0);
  EXPECT_FALSE(c.simulation.unorganised);
  EXPECT_TRUE(ParseCell(ReadDefault() + "\nsimulation: {}\n", "empty").simulation.IsDefault());
}

TEST(CellTest, BadSimulationAndTrueTiltFieldsAreNamed) {
  const std::string y = ReadDefault();
  auto sim = [&](const std::string& block) { return FieldOfError(y + "\nsimulation:\n" + block); };
  EXPECT_EQ(sim("  mixed_pixels:\n    probability: 1.5\n"), "simulation.mixed_pixels.probability");
  EXPECT_EQ(sim("  mixed_pixels:\n    jump_mm: 0\n"), "simulation.mixed_pixels.jump_mm");
  EXPECT_EQ(sim("  mixed_pixels:\n    jump_mm: .nan\n"), "simulation.mixed_pixels.jump_mm");
  EXPECT_EQ(sim("  mixed_pixels:\n    probabilty: 0.5\n"), "simulation.mixed_pixels.probabilty");
  EXPECT_EQ(sim("  grazing_returns:\n    floor_deg: 5\n"), "simulation.grazing_returns.enabled");
  EXPECT_EQ(sim("  grazing_returns:\n    enabled: maybe\n"), "simulation.grazing_returns.enabled");
  EXPECT_EQ(sim("  grazing_returns:\n    enabled: true\n    floor_deg: 90\n"),
            "simulation.grazing_returns.floor_deg");
  EXPECT_EQ(sim("  grazing_returns:\n    enabled: true\n    max_noise_factor: 0.5\n"),
            "simulation.grazing_returns.max_noise_factor");
  EXPECT_EQ(sim("  range_error:\n    scale_percent: 20\n"), "simulation.range_error.scale_percent");
  EXPECT_EQ(sim("  range_error:\n    bias_mm: -200\n"), "simulation.range_error.bias_mm");
  EXPECT_EQ(sim("  mirror_glass:\n    thickness_mm: -1\n"), "simulation.mirror_glass.thickness_mm");
  EXPECT_EQ(sim("  mirror_glass:\n    refractive_index: 0.9\n"),
            "simulation.mirror_glass.refractive_index");
  EXPECT_EQ(sim("  mirror_glass:\n    group_index: x\n"), "simulation.mirror_glass.group_index");
  EXPECT_EQ(sim("  mirror_bow:\n    sagitta_height_mm: 30\n"),
            "simulation.mirror_bow.sagitta_height_mm");
  // 4 * 14 mm / 1.2 m = 0.047 alone is fine; with 4 * 1 mm / 0.9 m over the width it is too steep.
  EXPECT_EQ(sim("  mirror_bow:\n    sagitta_height_mm: 14\n"), "<no error>");
  EXPECT_EQ(sim("  mirror_bow:\n    sagitta_height_mm: 14\n    sagitta_width_mm: 1\n"),
            "simulation.mirror_bow");
  EXPECT_EQ(sim("  unorganised: 3\n"), "simulation.unorganised");
  EXPECT_EQ(sim("  noise: 1\n"), "simulation.noise");
  EXPECT_EQ(sim("  - 1\n"), "simulation");
  const std::string tilt = "  encoder_zero_offset_deg: 0.0";
  EXPECT_EQ(FieldOfError(ReplaceOnce(y, tilt, tilt + "\n  true_radius_offset_mm: 200")),
            "tilt.true_radius_offset_mm");
  EXPECT_EQ(FieldOfError(ReplaceOnce(y, tilt, tilt + "\n  true_radius_offset_mm: -61")),
            "tilt.true_radius_offset_mm");  // r + offset < 0
  EXPECT_EQ(FieldOfError(ReplaceOnce(y, tilt, tilt + "\n  true_axis_about_x_deg: 6")),
            "tilt.true_axis_about_x_deg");
  EXPECT_EQ(FieldOfError(ReplaceOnce(y, tilt, tilt + "\n  true_axis_about_z_deg: .inf")),
            "tilt.true_axis_about_z_deg");
  // In-memory configs are checked with the same names.
  CellConfig c = DefaultCell();
  c.simulation.mirror_glass.group_index = 5.0;
  try {
    ValidateCell(c, "mem");
    FAIL() << "no error";
  } catch (const InputError& e) {
    EXPECT_EQ(e.source(), "mem");
    EXPECT_EQ(e.field(), "simulation.mirror_glass.group_index");
  }
}

// mirrors[i].glass: the datasheet's glass, apart from the simulator's simulation.mirror_glass.
TEST(CellTest, MirrorGlassParsesRoundTripsAndNamesBadFields) {
  const std::string y = ReadDefault();
  const std::string anchor = "    reflectance: 0.92";
  EXPECT_FALSE(ParseCell(y, "default").mirrors[0].glass.has_value());
  const CellConfig c = ParseCell(
      ReplaceOnce(y, anchor,
                  anchor + "\n    glass: {thickness_mm: 4, refractive_index: 1.52, group_index: 1.54}"),
      "glass.yaml");
  ASSERT_TRUE(c.mirrors[0].glass.has_value());
  EXPECT_NEAR(c.mirrors[0].glass->thickness_m, 0.004, 1e-15);
  EXPECT_EQ(c.mirrors[0].glass->refractive_index, 1.52);
  EXPECT_EQ(c.mirrors[0].glass->group_index, 1.54);
  EXPECT_EQ(c.simulation.mirror_glass.thickness_m, 0.0);  // the truth is not touched
  const CellConfig b = ParseCell(CellToYaml(c), "roundtrip");
  ASSERT_TRUE(b.mirrors[0].glass.has_value());
  EXPECT_NEAR(b.mirrors[0].glass->thickness_m, 0.004, 1e-15);
  EXPECT_EQ(b.mirrors[0].glass->group_index, 1.54);
  // The indices default to 1.5; the thickness is required.
  const CellConfig d =
      ParseCell(ReplaceOnce(y, anchor, anchor + "\n    glass: {thickness_mm: 3}"), "glass.yaml");
  EXPECT_EQ(d.mirrors[0].glass->refractive_index, 1.5);
  EXPECT_EQ(d.mirrors[0].glass->group_index, 1.5);
  // The thickness tolerance: EN 572-2's when absent (not written back), the datasheet's when
  // given (and round-tripped).
  EXPECT_FALSE(d.mirrors[0].glass->thickness_tolerance_m.has_value());
  EXPECT_NEAR(d.mirrors[0].glass->ThicknessTolerance(), 0.2e-3, 1e-15);
  EXPECT_EQ(CellToYaml(d).find("thickness_tolerance_mm"), std::string::npos);
  const CellConfig tol = ParseCell(
      ReplaceOnce(y, anchor, anchor + "\n    glass: {thickness_mm: 4, thickness_tolerance_mm: 0.1}"),
      "glass.yaml");
  ASSERT_TRUE(tol.mirrors[0].glass->thickness_tolerance_m.has_value());
  EXPECT_NEAR(*tol.mirrors[0].glass->thickness_tolerance_m, 0.1e-3, 1e-15);
  const CellConfig tol_back = ParseCell(CellToYaml(tol), "roundtrip");
  ASSERT_TRUE(tol_back.mirrors[0].glass->thickness_tolerance_m.has_value());
  EXPECT_NEAR(*tol_back.mirrors[0].glass->thickness_tolerance_m, 0.1e-3, 1e-15);
  auto bad = [&](const std::string& block) {
    return FieldOfError(ReplaceOnce(y, anchor, anchor + "\n    glass: " + block));
  };
  EXPECT_EQ(bad("{refractive_index: 1.5}"), "mirrors[0].glass.thickness_mm");
  EXPECT_EQ(bad("{thickness_mm: -1}"), "mirrors[0].glass.thickness_mm");
  EXPECT_EQ(bad("{thickness_mm: 60}"), "mirrors[0].glass.thickness_mm");
  EXPECT_EQ(bad("{thickness_mm: 4, refractive_index: 0.9}"), "mirrors[0].glass.refractive_index");
  EXPECT_EQ(bad("{thickness_mm: 4, group_index: x}"), "mirrors[0].glass.group_index");
  EXPECT_EQ(bad("{thickness_mm: 4, index: 1.5}"), "mirrors[0].glass.index");
  EXPECT_EQ(bad("{thickness_mm: 4, thickness_tolerance_mm: -0.1}"),
            "mirrors[0].glass.thickness_tolerance_mm");
  EXPECT_EQ(bad("4"), "mirrors[0].glass");
}

TEST(CellTest, TrueTiltUnitHasTheOffsetRadiusAndTurnedAxis) {
  CellConfig c = DefaultCell();
  c.tilt.true_radius_offset_m = 0.004;
  c.tilt.true_axis_about_x_rad = 0.01;
  c.tilt.true_axis_about_z_rad = -0.02;
  c.tilt.zero_offset_rad = 0.003;
  const geometry::TiltUnitModel t = c.tilt.True(), n = c.tilt.Nominal();
  EXPECT_NEAR(t.radius(), 0.064, 1e-15);
  EXPECT_NEAR(n.radius(), 0.06, 1e-15);
  // R_z(g) R_x(b) (0, -1, 0) = (sin g cos b, -cos g cos b, -sin b).
  EXPECT_LT((t.axis_direction - Vec3(std::sin(-0.02) * std::cos(0.01),
                                     -std::cos(-0.02) * std::cos(0.01), -std::sin(0.01)))
                .norm(),
            1e-15);
  EXPECT_NEAR(t.axis_direction.norm(), 1.0, 1e-15);
  EXPECT_EQ(t.zero_offset_rad, 0.003);
  EXPECT_EQ(n.zero_offset_rad, 0.0);
  EXPECT_EQ(n.axis_direction, -Vec3::UnitY());
  EXPECT_EQ(t.Validate(), "");
}

// The paper's height threshold is the tallest object allowed in the cell plus the margin.
TEST(CellTest, DefaultHeightThresholdComesFromTheBoxSizesAndRobotBases) {
  CellConfig c = DefaultCell();
  EXPECT_FALSE(c.height_threshold_m.has_value());
  // Default cell: boxes up to 0.25 m, base box 0.10 m: 0.25 + 0.05.
  EXPECT_DOUBLE_EQ(c.DefaultHeightThreshold(), 0.25 + kHeightThresholdMarginM);
  EXPECT_DOUBLE_EQ(c.HeightThreshold(), 0.30);
  EXPECT_DOUBLE_EQ(LoadCell(DefaultPath()).HeightThreshold(), 0.30);
  c.boxes.size_max_m.z() = 0.40;
  EXPECT_DOUBLE_EQ(c.HeightThreshold(), 0.45);
  c.boxes.size_max_m.x() = 0.90;  // only the height counts
  EXPECT_DOUBLE_EQ(c.HeightThreshold(), 0.45);
  // No boxes allowed: the robots' base boxes are the tallest objects.
  c.boxes.count = 0;
  EXPECT_DOUBLE_EQ(c.HeightThreshold(), 0.10 + kHeightThresholdMarginM);
  c.robots[0].base_box_size_m.z() = 0.20;
  EXPECT_DOUBLE_EQ(c.HeightThreshold(), 0.25);
  c.robots.clear();
  EXPECT_DOUBLE_EQ(c.HeightThreshold(), kHeightThresholdMarginM);
  // An explicit value wins over the derived one.
  c.height_threshold_m = 0.42;
  EXPECT_DOUBLE_EQ(c.HeightThreshold(), 0.42);
  EXPECT_DOUBLE_EQ(c.DefaultHeightThreshold(), kHeightThresholdMarginM);
}

TEST(CellTest, HeightThresholdRoundTripsAndStaysDerivedWhenUnset) {
  CellConfig c = DefaultCell();
  const CellConfig derived = ParseCell(CellToYaml(c), "roundtrip");
  EXPECT_FALSE(derived.height_threshold_m.has_value());
  EXPECT_EQ(CellToYaml(c).find("height_threshold_m"), std::string::npos);
  c.height_threshold_m = 0.375;
  const CellConfig set = ParseCell(CellToYaml(c), "roundtrip");
  ASSERT_TRUE(set.height_threshold_m.has_value());
  EXPECT_EQ(*set.height_threshold_m, 0.375);
  const CellConfig from_file =
      ParseCell(ReadDefault() + "\nheight_threshold_m: 0.5\n", "with_threshold.yaml");
  EXPECT_DOUBLE_EQ(from_file.HeightThreshold(), 0.5);
}

TEST(CellTest, BadHeightThresholdIsRejectedNamingTheField) {
  const std::string y = ReadDefault();
  for (const char* bad : {"-0.1", "0", ".nan", "high", "2.5"})  // 2.5: above the 2.1 m sensor
    EXPECT_EQ(FieldOfError(y + "\nheight_threshold_m: " + bad + "\n"), "height_threshold_m")
        << bad;
  // A derived threshold that reaches the sensor: boxes allowed up to 2.08 m.
  EXPECT_EQ(FieldOfError(ReplaceOnce(y, "size_max_m: [0.35, 0.30, 0.25]",
                                     "size_max_m: [0.35, 0.30, 2.08]")),
            "height_threshold_m");
  CellConfig c = DefaultCell();
  c.height_threshold_m = 0.0;
  try {
    ValidateCell(c, "mem");
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_EQ(e.field(), "height_threshold_m");
  }
}

TEST(CellTest, RangeNoiseExponentIsTheSensorsOrItsNoiseModels) {
  const std::string y = ReadDefault();
  // Absent: the noise model's (the default file is quadratic), and the text has no such key.
  const CellConfig quadratic = ParseCell(y, "default.yaml");
  EXPECT_FALSE(quadratic.sensor.range_noise_exponent.has_value());
  EXPECT_EQ(quadratic.sensor.RangeNoiseExponent(), 2.0);
  EXPECT_EQ(CellToYaml(quadratic).find("range_noise_exponent"), std::string::npos);
  const CellConfig linear = ParseCell(
      ReplaceOnce(y, "noise_model: quadratic", "noise_model: linear"), "linear.yaml");
  EXPECT_EQ(linear.sensor.RangeNoiseExponent(), 1.0);
  // Given: it wins over the simulated model, and it round-trips.
  const std::string given = ReplaceOnce(y, "range_m: [0.3, 4.5]",
                                        "range_m: [0.3, 4.5]\n  range_noise_exponent: 0.5");
  const CellConfig set = ParseCell(given, "tof.yaml");
  ASSERT_TRUE(set.sensor.range_noise_exponent.has_value());
  EXPECT_EQ(set.sensor.RangeNoiseExponent(), 0.5);
  EXPECT_EQ(ParseCell(CellToYaml(set), "roundtrip").sensor.RangeNoiseExponent(), 0.5);
  for (const char* bad : {"-1", "4.5", ".nan", "steep"})
    EXPECT_EQ(FieldOfError(ReplaceOnce(y, "range_m: [0.3, 4.5]",
                                       std::string("range_m: [0.3, 4.5]\n  range_noise_exponent: ") +
                                           bad)),
              "sensor.range_noise_exponent")
        << bad;
  CellConfig c = DefaultCell();
  c.sensor.range_noise_exponent = 5.0;
  try {
    ValidateCell(c, "mem");
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_EQ(e.field(), "sensor.range_noise_exponent");
  }
}

TEST(CellTest, MirrorFacingAwayIsRejected) {
  CellConfig c = DefaultCell();
  c.mirrors[0].normal = -Vec3::UnitX();
  try {
    ValidateCell(c, "mem");
    FAIL() << "no error";
  } catch (const InputError& e) {
    EXPECT_EQ(e.field(), "mirrors[0].normal");
  }
}

TEST(CellTest, LoadCellNamesTheFile) {
  std::filesystem::create_directories(MIRRORCAL_TEST_TMP_DIR);
  const std::string path = std::string(MIRRORCAL_TEST_TMP_DIR) + "/bad_cell.yaml";
  {
    std::ofstream out(path);
    out << ReplaceOnce(ReadDefault(), "size_m: [0.9, 1.2]", "size_m: [0.9, -1.2]");
  }
  try {
    LoadCell(path);
    FAIL() << "no error";
  } catch (const InputError& e) {
    EXPECT_EQ(e.source(), path);
    EXPECT_EQ(e.field(), "mirrors[0].size_m");
    EXPECT_NE(std::string(e.what()).find(path), std::string::npos);
  }
  EXPECT_THROW(LoadCell(path + ".does_not_exist"), InputError);
}

TEST(CellTest, ZeroPoseLinkPositionsAreTheSummedOffsets) {
  RobotConfig r;
  r.base_position_m = Vec3(0.3, -0.2, 0.0);
  const CellConfig cell = DefaultCell();
  const Mat4 T_base_world = InverseOrthogonal(cell.T_world_base());
  const RobotFrames f = ForwardKinematics(r, std::vector<double>(6, 0.0), T_base_world);
  ASSERT_EQ(f.T_world_link.size(), 8u);
  Vec3 sum = r.base_position_m;
  EXPECT_LT((f.T_world_link[0].topRightCorner<3, 1>() - sum).norm(), 1e-12);
  for (int k = 0; k < kRobotJoints; ++k) {
    sum += CobottaJoints()[k].offset_m;
    EXPECT_LT((f.T_world_link[k + 1].topRightCorner<3, 1>() - sum).norm(), 1e-12) << k;
  }
  sum += CobottaFlangeOffset();
  EXPECT_LT((f.T_world_link[7].topRightCorner<3, 1>() - sum).norm(), 1e-12);
  // Summed joint offsets of the URDF: z = 0.180 + 0.165 + 0.088 + 0.0895 + 0.042 = 0.5645.
  EXPECT_NEAR(f.T_world_link[6](2, 3), 0.5645, 1e-12);
  EXPECT_NEAR(f.T_world_link[6](1, 3), -0.2 + 0.020 - 0.020 - 0.0445, 1e-12);
  for (std::size_t i = 0; i < f.T_world_link.size(); ++i)
    EXPECT_TRUE(f.T_base_link[i].isApprox(T_base_world * f.T_world_link[i]));
  // In B the robot base is on the floor, z_B = height.
  EXPECT_NEAR(f.T_base_link[0](2, 3), cell.sensor.height_m, 1e-12);
}

TEST(CellTest, JointOneAndYawRotateTheArmAboutTheBaseAxis) {
  RobotConfig r;
  r.base_position_m = Vec3(0.1, 0.2, 0.0);
  std::vector<double> q = {0.0, 0.4, 1.2, 0.3, 0.5, 0.0};
  const Mat4 I = Mat4::Identity();
  const RobotFrames a = ForwardKinematics(r, q, I);
  q[0] = 0.7;
  const RobotFrames b = ForwardKinematics(r, q, I);
  r.base_yaw_rad = 0.7;
  q[0] = 0.0;
  const RobotFrames c = ForwardKinematics(r, q, I);
  const Mat3 Rz = Eigen::AngleAxisd(0.7, Vec3::UnitZ()).toRotationMatrix();
  for (int k = 1; k < 8; ++k) {
    const Vec3 pa = a.T_world_link[k].topRightCorner<3, 1>() - r.base_position_m;
    const Vec3 pb = b.T_world_link[k].topRightCorner<3, 1>() - r.base_position_m;
    const Vec3 pc = c.T_world_link[k].topRightCorner<3, 1>() - r.base_position_m;
    EXPECT_LT((Rz * pa - pb).norm(), 1e-12) << k;
    EXPECT_LT((pc - pb).norm(), 1e-12) << k;
  }
  // Joint 2 tilts the arm toward +x of the base (rotation about +y).
  EXPECT_GT(a.T_world_link[7](0, 3), r.base_position_m.x());
}

TEST(CellTest, JointLimitsAreChecked) {
  EXPECT_TRUE(JointsWithinLimits({0, 0, 18 * kDegToRad, 0, 0, 0}).empty());
  EXPECT_EQ(JointsWithinLimits({0, 0, 0, 0, 0, 0}).rfind("joints[2]", 0), 0u);
  EXPECT_EQ(JointsWithinLimits({0, 101 * kDegToRad, 90 * kDegToRad, 0, 0, 0}).rfind("joints[1]", 0), 0u);
  EXPECT_EQ(JointsWithinLimits({0, 0, 90 * kDegToRad, 0, -96 * kDegToRad, 0}).rfind("joints[4]", 0), 0u);
}

TEST(CellTest, TrueMirrorIsTheNominalOneDisplacedAboutItsCentre) {
  CellConfig c = DefaultCell();
  c.mirrors[0].displacement = {2.0 * kDegToRad, 0.0, Vec3::Zero()};
  geometry::MirrorRectangle m = TrueMirror(c, 0);
  const geometry::MirrorRectangle n = NominalMirror(c, 0);
  EXPECT_TRUE(m.center.isApprox(n.center));
  EXPECT_NEAR(std::acos(m.normal.dot(n.normal)), 2.0 * kDegToRad, 1e-9);
  EXPECT_NEAR(m.normal.dot(n.u), 0.0, 1e-12);  // rotation about u keeps n in the n-v plane
  EXPECT_TRUE(m.u.isApprox(n.u));

  c.mirrors[0].displacement = {0.0, 3.0 * kDegToRad, Vec3(0.0, 0.0, 0.01)};
  m = TrueMirror(c, 0);
  EXPECT_NEAR(std::acos(m.normal.dot(n.normal)), 3.0 * kDegToRad, 1e-9);
  EXPECT_NEAR(m.normal.dot(n.v()), 0.0, 1e-12);
  EXPECT_TRUE(m.center.isApprox(n.center + Vec3(0.0, 0.0, 0.01)));
  EXPECT_THROW(TrueMirror(c, 1), LogicError);
}

TEST(CellTest, BoxPlacementIsDeterministicNonOverlappingAndInRegion) {
  CellConfig c = DefaultCell();
  c.boxes.count = 6;
  const auto a = PlaceBoxes(c);
  const auto b = PlaceBoxes(c);
  ASSERT_EQ(a.size(), 6u);
  for (std::size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].center_xy_m, b[i].center_xy_m);
    EXPECT_EQ(a[i].size_m, b[i].size_m);
    EXPECT_TRUE((a[i].center_xy_m.array() >= c.boxes.region_min_m.array()).all());
    EXPECT_TRUE((a[i].center_xy_m.array() <= c.boxes.region_max_m.array()).all());
    EXPECT_TRUE((a[i].size_m.array() >= c.boxes.size_min_m.array()).all());
    EXPECT_TRUE((a[i].size_m.array() <= c.boxes.size_max_m.array()).all());
    const double ri = 0.5 * a[i].size_m.head<2>().norm();
    const double rr = 0.5 * c.robots[0].base_box_size_m.head<2>().norm();
    EXPECT_GE((a[i].center_xy_m - c.robots[0].base_position_m.head<2>()).norm(), ri + rr);
    for (std::size_t j = 0; j < i; ++j) {
      const double rj = 0.5 * a[j].size_m.head<2>().norm();
      EXPECT_GE((a[i].center_xy_m - a[j].center_xy_m).norm(), ri + rj + c.boxes.min_gap_m);
    }
  }
  c.boxes.seed = 8;
  EXPECT_NE(PlaceBoxes(c)[0].center_xy_m, a[0].center_xy_m);
}

}  // namespace
}  // namespace mirrorcal::datasets
