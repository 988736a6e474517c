// Cell files for real cells (docs/cell.md): the physical description alone loads, the
// simulator's keys are optional in the `simulation:` block or (older layout) under `sensor:`,
// and the main sensor may be mounted at any pose (sensor.mounting).
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <sstream>

#include "mirrorcal/datasets/cell.hpp"
#include "mirrorcal/datasets/simulator.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/frames.hpp"

namespace mirrorcal::datasets {
namespace {

// Only the physical keys.
const char* kRealCell = R"(name: real
sensor:
  id: main
  resolution_px: [1280, 1024]
  fov_deg: [60.0, 50.0]
  range_m: [0.3, 4.5]
  height_m: 2.1
tilt:
  r_m: 0.06
  tilt_limits_deg: [-60.0, 60.0]
  resolution_deg: 0.01286
mirrors:
  - id: mirror0
    center_m: [-1.2, 0.0, 1.1]
    normal: [1.0, 0.0, 0.0]
    width_axis: [0.0, 1.0, 0.0]
    size_m: [0.9, 1.2]
robots:
  - id: robot0
    base_position_m: [0.0, 0.0, 0.0]
    base_yaw_deg: 0.0
    joints_deg: [0.0, 20.0, 100.0, 0.0, 60.0, 0.0]
)";

std::string Read(const std::string& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::string Replace(std::string text, const std::string& from, const std::string& to) {
  const auto pos = text.find(from);
  EXPECT_NE(pos, std::string::npos) << from;
  if (pos != std::string::npos) text.replace(pos, from.size(), to);
  return text;
}

// "<no error>" or the field of the InputError (its source checked).
std::string FieldOf(const std::string& yaml) {
  try {
    ParseCell(yaml, "cell.yaml");
  } catch (const InputError& e) {
    EXPECT_EQ(e.source(), "cell.yaml");
    return e.field();
  }
  return "<no error>";
}

TEST(RealCellFile, PhysicalKeysAloneLoadWithTheDocumentedDefaults) {
  const CellConfig c = ParseCell(kRealCell, "real.yaml");
  const SensorConfig defaults;
  EXPECT_EQ(c.sensor.noise_model, defaults.noise_model);
  EXPECT_EQ(c.sensor.sigma_2m_m, defaults.sigma_2m_m);
  EXPECT_EQ(c.sensor.min_grazing_rad, defaults.min_grazing_rad);
  EXPECT_EQ(c.sensor.seed, defaults.seed);
  EXPECT_EQ(c.tilt.zero_offset_rad, 0.0);
  EXPECT_EQ(c.mirrors[0].reflectance, MirrorConfig{}.reflectance);
  EXPECT_EQ(c.boxes.count, 0);
  EXPECT_FALSE(c.mounting_T_world_base);
  EXPECT_TRUE(c.simulation.IsDefault());
  // Without boxes: the robot base box (0.10 m) + 5 cm.
  EXPECT_NEAR(c.HeightThreshold(), 0.15, 1e-12);
}

TEST(RealCellFile, EveryMissingPhysicalKeyIsNamed) {
  const std::string y = kRealCell;
  struct Case {
    const char* line;
    const char* field;
  };
  for (const Case& k : {Case{"name: real\n", "name"}, Case{"  id: main\n", "sensor.id"},
                        Case{"  resolution_px: [1280, 1024]\n", "sensor.resolution_px"},
                        Case{"  fov_deg: [60.0, 50.0]\n", "sensor.fov_deg"},
                        Case{"  range_m: [0.3, 4.5]\n", "sensor.range_m"},
                        Case{"  height_m: 2.1\n", "sensor.height_m"},
                        Case{"  r_m: 0.06\n", "tilt.r_m"},
                        Case{"  tilt_limits_deg: [-60.0, 60.0]\n", "tilt.tilt_limits_deg"},
                        Case{"  resolution_deg: 0.01286\n", "tilt.resolution_deg"},
                        Case{"    center_m: [-1.2, 0.0, 1.1]\n", "mirrors[0].center_m"},
                        Case{"    normal: [1.0, 0.0, 0.0]\n", "mirrors[0].normal"},
                        Case{"    width_axis: [0.0, 1.0, 0.0]\n", "mirrors[0].width_axis"},
                        Case{"    size_m: [0.9, 1.2]\n", "mirrors[0].size_m"},
                        Case{"    base_position_m: [0.0, 0.0, 0.0]\n", "robots[0].base_position_m"},
                        Case{"    base_yaw_deg: 0.0\n", "robots[0].base_yaw_deg"},
                        Case{"    joints_deg: [0.0, 20.0, 100.0, 0.0, 60.0, 0.0]\n",
                             "robots[0].joints_deg"}})
    EXPECT_EQ(FieldOf(Replace(y, k.line, "")), k.field) << k.line;
}

TEST(RealCellFile, SimulationBlockTakesTheSensorKeysAndEqualsTheOlderLayout) {
  const std::string old_layout = Read(std::string(MIRRORCAL_SOURCE_DIR) + "/datasets/cells/default.yaml");
  const CellConfig a = ParseCell(old_layout, "old.yaml");
  // The same cell with the four keys moved to `simulation:`.
  std::string moved = old_layout;
  for (const char* key : {"  noise_model: quadratic", "  sigma_2m_mm: 1.0", "  min_grazing_deg: 30.0",
                          "  seed: 1  "})
    moved = Replace(moved, key, std::string("  # moved ") + (key + 2));
  moved += "simulation:\n  noise_model: quadratic\n  sigma_2m_mm: 1.0\n  min_grazing_deg: 30.0\n"
           "  seed: 1\n";
  const CellConfig b = ParseCell(moved, "new.yaml");
  EXPECT_EQ(CellToYaml(a), CellToYaml(b));
  // Values other than the defaults land in the main sensor.
  const CellConfig c = ParseCell(std::string(kRealCell) +
                                     "simulation:\n  seed: 9\n  noise_model: linear\n"
                                     "  sigma_2m_mm: 2.5\n  min_grazing_deg: 20\n"
                                     "  mixed_pixels: {probability: 0.5}\n",
                                 "sim.yaml");
  EXPECT_EQ(c.sensor.seed, 9u);
  EXPECT_EQ(c.sensor.noise_model, NoiseModel::kLinear);
  EXPECT_NEAR(c.sensor.sigma_2m_m, 0.0025, 1e-15);
  EXPECT_NEAR(c.sensor.min_grazing_rad, 20.0 * kDegToRad, 1e-15);
  EXPECT_EQ(c.simulation.mixed_pixels.probability, 0.5);
  // Round trip (CellToYaml writes them under sensor:, the layout the studies' cell hash reads).
  const CellConfig d = ParseCell(CellToYaml(c), "roundtrip");
  EXPECT_EQ(CellToYaml(c), CellToYaml(d));
  EXPECT_EQ(d.sensor.seed, 9u);
}

TEST(RealCellFile, SimulatorKeysAreCheckedWhereverTheyAre) {
  const std::string y = kRealCell;
  // Given in both places: one would be dropped silently.
  EXPECT_EQ(FieldOf(Replace(y, "  height_m: 2.1\n", "  height_m: 2.1\n  seed: 3\n") +
                    "simulation:\n  seed: 4\n"),
            "simulation.seed");
  EXPECT_EQ(FieldOf(y + "simulation:\n  sigma_2m_mm: .nan\n"), "simulation.sigma_2m_mm");
  EXPECT_EQ(FieldOf(y + "simulation:\n  sigma_2m_mm: 150\n"), "simulation.sigma_2m_mm");
  EXPECT_EQ(FieldOf(y + "simulation:\n  min_grazing_deg: 95\n"), "simulation.min_grazing_deg");
  EXPECT_EQ(FieldOf(y + "simulation:\n  noise_model: cubic\n"), "simulation.noise_model");
  EXPECT_EQ(FieldOf(y + "simulation:\n  seed: -1\n"), "simulation.seed");
  EXPECT_EQ(FieldOf(y + "simulation:\n  sead: 1\n"), "simulation.sead");
  EXPECT_EQ(FieldOf(Replace(y, "  height_m: 2.1\n", "  height_m: 2.1\n  sigma_2m_mm: -1\n")),
            "sensor.sigma_2m_mm");
}

TEST(RealCellFile, DuplicateKeysAreRefusedNamingTheKey) {
  const std::string y = kRealCell;
  EXPECT_EQ(FieldOf(Replace(y, "  height_m: 2.1\n", "  height_m: 2.1\n  height_m: 2.5\n")),
            "sensor.height_m");
  EXPECT_EQ(FieldOf(Replace(y, "    size_m: [0.9, 1.2]\n", "    size_m: [0.9, 1.2]\n    size_m: [1, 1]\n")),
            "mirrors[0].size_m");
  EXPECT_EQ(FieldOf(y + "name: again\n"), "name");
}

// T_world_base of a sensor straight down turned by `roll_deg` about x_B and `pitch_deg` about
// y_B (both in B, applied in that order).
Mat4 TiltedMount(double height, double roll_deg, double pitch_deg) {
  const Mat3 R_B = (Eigen::AngleAxisd(roll_deg * kDegToRad, Vec3::UnitX()) *
                    Eigen::AngleAxisd(pitch_deg * kDegToRad, Vec3::UnitY()))
                       .toRotationMatrix();
  Mat4 T = geometry::DefaultWorldFromBase(height);
  T.topLeftCorner<3, 3>() = T.topLeftCorner<3, 3>() * R_B;
  return T;
}

TEST(RealCellFile, MountingFromRpyOrRotationRows) {
  const std::string y = kRealCell;
  const std::string rpy = Replace(y, "  height_m: 2.1\n",
                                  "  mounting:\n    position_m: [0.1, -0.2, 2.3]\n"
                                  "    rpy_deg: [180.0, 15.0, 0.0]\n");
  const CellConfig c = ParseCell(rpy, "rpy.yaml");
  ASSERT_TRUE(c.mounting_T_world_base);
  EXPECT_EQ(c.sensor.height_m, 2.3);  // from the mount
  const Mat3 R = (Eigen::AngleAxisd(15.0 * kDegToRad, Vec3::UnitY()) *
                  Eigen::AngleAxisd(M_PI, Vec3::UnitX()))
                     .toRotationMatrix();
  EXPECT_LT((c.T_world_base().topLeftCorner<3, 3>() - R).norm(), 1e-12);
  EXPECT_LT((c.T_world_base().topRightCorner<3, 1>() - Vec3(0.1, -0.2, 2.3)).norm(), 1e-15);
  // The floor in B: the optical centre 2.3 m above it; a point of W's floor has height 0.
  const geometry::Plane floor = c.FloorPlane();
  EXPECT_NEAR(floor.d, 2.3, 1e-15);
  EXPECT_NEAR(floor.n.norm(), 1.0, 1e-12);
  const Mat4 T_base_world = InverseOrthogonal(c.T_world_base());
  for (const Vec3& w : {Vec3(0.5, 0.3, 0.0), Vec3(-1.0, 0.2, 0.0), Vec3(0.0, 0.0, 0.4)}) {
    const Vec3 X = Apply(T_base_world, w);
    EXPECT_NEAR(c.HeightAboveFloor(X), w.z(), 1e-12);
    EXPECT_NEAR(floor.n.dot(X) + floor.d, w.z(), 1e-12);
  }
  // Rows, typed with 4 decimals: accepted and made exactly orthonormal.
  const std::string rows = Replace(y, "  height_m: 2.1\n",
                                   "  mounting:\n    position_m: [0, 0, 2.1]\n"
                                   "    rotation: [[0.9659, 0, 0.2588], [0, -1, 0], "
                                   "[0.2588, 0, -0.9659]]\n");
  const CellConfig r = ParseCell(rows, "rows.yaml");
  const Mat3 Rr = r.T_world_base().topLeftCorner<3, 3>();
  EXPECT_LT((Rr.transpose() * Rr - Mat3::Identity()).norm(), 1e-12);
  EXPECT_NEAR(Rr(0, 2), std::sin(15.0 * kDegToRad), 1e-4);
  // Round trip keeps the mount.
  const CellConfig back = ParseCell(CellToYaml(c), "roundtrip");
  ASSERT_TRUE(back.mounting_T_world_base);
  EXPECT_LT((*back.mounting_T_world_base - *c.mounting_T_world_base).norm(), 1e-14);
  EXPECT_EQ(CellToYaml(back), CellToYaml(c));
}

TEST(RealCellFile, BadMountingIsNamed) {
  const std::string y = kRealCell;
  auto mount = [&](const std::string& body, bool keep_height = false) {
    return FieldOf(Replace(y, "  height_m: 2.1\n",
                           std::string(keep_height ? "  height_m: 2.1\n" : "") + "  mounting:\n" + body));
  };
  EXPECT_EQ(mount("    position_m: [0, 0, 2.1]\n"), "sensor.mounting.rpy_deg");
  EXPECT_EQ(mount("    position_m: [0, 0, 2.1]\n    rpy_deg: [180, 0, 0]\n    rotation: "
                  "[[1, 0, 0], [0, -1, 0], [0, 0, -1]]\n"),
            "sensor.mounting.rotation");
  EXPECT_EQ(mount("    rpy_deg: [180, 0, 0]\n"), "sensor.mounting.position_m");
  EXPECT_EQ(mount("    position_m: [0, 0, -0.5]\n    rpy_deg: [180, 0, 0]\n"),
            "sensor.mounting.position_m[2]");
  EXPECT_EQ(mount("    position_m: [0, .nan, 2]\n    rpy_deg: [180, 0, 0]\n"),
            "sensor.mounting.position_m[1]");
  EXPECT_EQ(mount("    position_m: [0, 0, 2]\n    rpy_deg: [180, 0, 0]\n    colour: red\n"),
            "sensor.mounting.colour");
  EXPECT_EQ(mount("    position_m: [0, 0, 2]\n    rotation: [[1, 0, 0], [0, 1, 0], [0, 0, -1]]\n"),
            "sensor.mounting.rotation");  // det -1
  EXPECT_EQ(mount("    position_m: [0, 0, 2]\n    rotation: [[1, 0, 0], [0, -1, 0]]\n"),
            "sensor.mounting.rotation");
  EXPECT_EQ(mount("    position_m: [0, 0, 2]\n    rotation: [[1, 0, 0], [0, -1, x], [0, 0, -1]]\n"),
            "sensor.mounting.rotation[1][2]");
  // height_m beside the mount must agree with it.
  EXPECT_EQ(mount("    position_m: [0, 0, 2.0]\n    rpy_deg: [180, 0, 0]\n", true), "sensor.height_m");
  EXPECT_EQ(mount("    position_m: [0, 0, 2.1]\n    rpy_deg: [180, 0, 0]\n", true), "<no error>");
  // In memory: a mount that is not rigid, or a height that disagrees.
  CellConfig c = ParseCell(y, "mem");
  c.mounting_T_world_base = TiltedMount(2.1, 10.0, 0.0);
  EXPECT_NO_THROW(ValidateCell(c, "mem"));
  c.mounting_T_world_base->topLeftCorner<3, 3>() *= 1.01;
  try {
    ValidateCell(c, "mem");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_EQ(e.field(), "sensor.mounting");
  }
  c.mounting_T_world_base = TiltedMount(2.0, 10.0, 0.0);
  try {
    ValidateCell(c, "mem");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_EQ(e.field(), "sensor.height_m");
  }
}

TEST(RealCellFile, StraightDownIsTheDefaultBitForBit) {
  const CellConfig c = DefaultCell();
  EXPECT_EQ(c.T_world_base(), geometry::DefaultWorldFromBase(2.1));
  EXPECT_EQ(c.FloorPlane().n, Vec3(0.0, 0.0, -1.0));
  EXPECT_EQ(c.FloorPlane().d, 2.1);
  for (double z : {0.3, 1.7, 2.1, 2.35}) EXPECT_EQ(c.HeightAboveFloor(Vec3(0.2, -0.4, z)), 2.1 - z);
  // The same mount given explicitly: the same geometry to rounding.
  CellConfig m = c;
  m.mounting_T_world_base = TiltedMount(2.1, 0.0, 0.0);
  EXPECT_EQ(*m.mounting_T_world_base, c.T_world_base());
  EXPECT_EQ(m.FloorPlane().n, c.FloorPlane().n);
}

TEST(RealCellFile, TiltedSensorSeesTheFloorAtHeightZero) {
  // Roll 12 deg about x_B and pitch 10 deg about y_B; the mirror and robot are unchanged in B
  // and W. Every noise-free floor return lies on z_W = 0: simulator, FloorPlane and
  // HeightAboveFloor agree.
  CellConfig c = DefaultCell();
  c.mounting_T_world_base = TiltedMount(2.1, 12.0, 10.0);
  ValidateCell(c, "tilted");
  const Simulator sim(c, SceneState::FromCell(c));
  RenderOptions ro;
  ro.decimation = 8;
  ro.noise = false;
  const RenderedScan r = sim.Render(0.0, ro);
  int floor_points = 0, robot_points = 0;
  for (Eigen::Index i = 0; i < r.scan.points.cols(); ++i) {
    if (!r.scan.points.col(i).allFinite()) continue;
    const Vec3 X = r.scan.points.col(i);
    if (r.truth.label[i] == 0) {
      ++floor_points;
      ASSERT_NEAR(c.HeightAboveFloor(X), 0.0, 1e-9);
    } else if (r.truth.label[i] >= 1 && r.truth.label[i] <= 7) {
      ++robot_points;
      EXPECT_GT(c.HeightAboveFloor(X), -1e-9);
    }
  }
  EXPECT_GT(floor_points, 1000);
  EXPECT_GT(robot_points, 20);
}

}  // namespace
}  // namespace mirrorcal::datasets
