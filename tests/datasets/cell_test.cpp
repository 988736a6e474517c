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
  EXPECT_EQ(FieldOfError(ReplaceOnce(y, "    reflectance: 0.92", "")), "mirrors[0].reflectance");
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
  EXPECT_EQ(FieldOfError(ReplaceOnce(y, "    reflectance: 0.92", "    reflectanse: 0.92")),
            "mirrors[0].reflectance");  // the required key is reported missing first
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
