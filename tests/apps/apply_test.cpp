// `mirrorcal apply` and `mirrorcal transform` through mirrorcal_cli (apps/cmd_apply.cpp,
// apps/cmd_transform.cpp) on a simulated capture whose mirror is displaced from its nominal
// place: applied with a calibration holding the true plane, the unreflected floor lies on the
// floor within the noise and the robot seen through the mirror lands on the robot seen directly;
// the nominal plane does neither (so the checks can fail). The written cloud's per-point fields
// are decoded and compared with the library's fusion. transform's matrix is the library's
// composition with det -1. Bad inputs are refused naming the flag or file.
#include <gtest/gtest.h>
#include <unistd.h>

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "commands.hpp"
#include "mirrorcal/calib/calibration_file.hpp"
#include "mirrorcal/datasets/capture_io.hpp"
#include "mirrorcal/datasets/file_io.hpp"
#include "mirrorcal/datasets/simulator.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/mirror.hpp"
#include "mirrorcal/geometry/tilt.hpp"
#include "mirrorcal/pipeline/fusion.hpp"
#include "../test_dirs.hpp"

namespace mirrorcal::apps {
namespace {

namespace fs = std::filesystem;

fs::path TmpDir() { return test::CurrentTestDir("apply"); }

std::string ReadBytes(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::string WriteCalibration(const geometry::Plane& plane, double r_m, int mirror,
                             const std::string& cell_path, const fs::path& path) {
  calib::CalibrationSummary s;
  s.success = true;
  s.plane = plane.Canonical();
  s.H_real_virtual = geometry::ReflectionMatrix(s.plane);
  s.tilt_radius_m = r_m;
  calib::CalibrationProvenance p;
  p.mirrorcal_version = "test";
  p.created_utc = "2026-12-17T00:00:00Z";
  p.cell = cell_path;
  p.mirror_index = mirror;
  p.sensor_id = "main";
  datasets::WriteFileAtomically(path.string(), calib::CalibrationToYaml(s, p));
  return path.string();
}

// One simulated capture for the whole suite: the mirror turned 2 deg and shifted 15 mm from its
// nominal place, decimation 2, with truth.
class ApplyTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new fs::path(fs::path(MIRRORCAL_TEST_TMP_DIR) / "apply" /
                        ("capture-" + std::to_string(::getpid())));
    fs::remove_all(*dir_);
    fs::create_directories(*dir_);
    const SimulateRequest req =
        ParseSimulateArgs({"--out", (*dir_ / "capture").string(), "--decimation", "2",
                           "--mirror-rot-h-deg", "2", "--mirror-shift-mm", "15,0,-5"});
    ::testing::internal::CaptureStdout();
    ASSERT_EQ(RunSimulate(req), 0);
    ::testing::internal::GetCapturedStdout();
  }
  static void TearDownTestSuite() {
    fs::remove_all(*dir_);
    delete dir_;
  }
  static fs::path Capture() { return *dir_ / "capture"; }
  static std::string CellPath() { return (Capture() / "cell.yaml").string(); }
  static fs::path* dir_;
};
fs::path* ApplyTest::dir_ = nullptr;

// Decoded records of WriteFusedCloud's PLY (22 bytes: 3 float, 3 uchar, uchar, short, int).
struct Record {
  Vec3 p;
  int source, mirror, scan;
};
std::vector<Record> DecodePly(const fs::path& path) {
  const std::string b = ReadBytes(path);
  const std::size_t start = b.find("end_header\n") + 11;
  std::vector<Record> out;
  for (std::size_t o = start; o + 22 <= b.size(); o += 22) {
    float xyz[3];
    std::int16_t m;
    std::int32_t s;
    std::memcpy(xyz, b.data() + o, 12);
    std::memcpy(&m, b.data() + o + 16, 2);
    std::memcpy(&s, b.data() + o + 18, 4);
    out.push_back({Vec3(xyz[0], xyz[1], xyz[2]), static_cast<std::uint8_t>(b[o + 15]), m, s});
  }
  return out;
}

TEST_F(ApplyTest, TrueCalibrationPutsFloorOnFloorAndRobotOnRobot) {
  const fs::path d = TmpDir();
  const datasets::CellConfig cell = datasets::LoadCell(CellPath());
  // The simulator's truth (the written cell file holds the nominal mirror only).
  const YAML::Node t = YAML::LoadFile((Capture() / "simulation_truth.yaml").string());
  const YAML::Node m = t["mirror"];
  const geometry::Plane truth = geometry::MakePlane(
      Vec3(m["normal"][0].as<double>(), m["normal"][1].as<double>(), m["normal"][2].as<double>()),
      m["offset_m"].as<double>());
  const geometry::Plane nominal = datasets::NominalMirror(cell, 0).plane();
  const std::string good = WriteCalibration(truth, cell.tilt.r_m, 0, CellPath(), d / "good.yaml");
  const std::string bad = WriteCalibration(nominal, cell.tilt.r_m, 0, CellPath(), d / "bad.yaml");

  datasets::LoadOptions lo;
  lo.load_truth = true;
  const datasets::Capture cap = datasets::LoadCapture(Capture().string(), lo);
  const geometry::Plane floor = cell.FloorPlane();
  // Floor and robot statistics of a fused cloud (base frame), by the simulator's labels.
  struct Stats {
    double floor_median_mm, floor_p95_mm, robot_on_robot;
    std::size_t floor_n, robot_n;
  };
  auto stats = [&](const geometry::Plane& plane) {
    pipeline::FusionOptions o;
    o.frame = pipeline::FusionFrame::kBase;
    const pipeline::FusedCloud f = pipeline::FuseCapture(cell, cap, plane, cell.tilt.r_m, o);
    std::vector<double> floor_err;
    std::vector<Vec3> direct_robot, virtual_robot;
    for (Eigen::Index i = 0; i < f.points.cols(); ++i) {
      const int label = cap.truth[f.scan_index[i]].label[f.point_index[i]];
      const bool robot = label >= 1 && label <= 7;
      if (f.source[i] == pipeline::PointSource::kViaMirror) {
        if (label == 0) floor_err.push_back(std::abs(floor.SignedDistance(f.points.col(i))) * 1e3);
        if (robot) virtual_robot.push_back(f.points.col(i));
      } else if (f.source[i] == pipeline::PointSource::kDirect && robot) {
        direct_robot.push_back(f.points.col(i));
      }
    }
    Stats s{};
    s.floor_n = floor_err.size();
    s.robot_n = virtual_robot.size();
    std::sort(floor_err.begin(), floor_err.end());
    if (!floor_err.empty()) {
      s.floor_median_mm = floor_err[floor_err.size() / 2];
      s.floor_p95_mm = floor_err[floor_err.size() * 95 / 100];
    }
    // Share of the virtual robot points (every 7th) within 10 mm of a direct robot point (brute
    // force). The mirror also sees sides the direct view cannot, so it is well below 1.
    std::size_t near = 0, tried = 0;
    for (std::size_t k = 0; k < virtual_robot.size(); k += 7, ++tried) {
      double best = 1e9;
      for (const Vec3& q : direct_robot) best = std::min(best, (q - virtual_robot[k]).squaredNorm());
      near += best < 1e-4 ? 1 : 0;
    }
    s.robot_on_robot = tried ? static_cast<double>(near) / tried : 0.0;
    return s;
  };
  const Stats g = stats(truth), n = stats(nominal);
  std::printf("floor via mirror: true plane median %.2f mm p95 %.2f mm (%zu pts), nominal %.2f / "
              "%.2f mm; robot on robot: true %.2f, nominal %.2f (%zu virtual robot pts)\n",
              g.floor_median_mm, g.floor_p95_mm, g.floor_n, n.floor_median_mm, n.floor_p95_mm,
              g.robot_on_robot, n.robot_on_robot, g.robot_n);
  ASSERT_GT(g.floor_n, 1000u);
  ASSERT_GT(g.robot_n, 200u);
  EXPECT_LT(g.floor_median_mm, 2.0);  // range noise of a few mm at 2-3 m
  EXPECT_LT(g.floor_p95_mm, 8.0);
  EXPECT_GT(n.floor_median_mm, 10.0);  // the displaced mirror is far off
  EXPECT_GT(g.robot_on_robot, 0.3);
  EXPECT_LT(n.robot_on_robot, 0.5 * g.robot_on_robot);

  // Through the command: the PLY's fields are the library's fusion, in the world frame.
  ::testing::internal::CaptureStdout();
  ASSERT_EQ(RunApplyArgs({"--calibration", good, "--capture", Capture().string(), "--out",
                          (d / "fused.ply").string(), "--json"}),
            0);
  const YAML::Node doc = YAML::Load(::testing::internal::GetCapturedStdout());
  const pipeline::FusedCloud world = pipeline::FuseToWorld(cell, cap, truth, cell.tilt.r_m);
  const std::vector<Record> rec = DecodePly(d / "fused.ply");
  ASSERT_EQ(rec.size(), static_cast<std::size_t>(world.points.cols()));
  EXPECT_EQ(doc["points"].as<std::size_t>(), rec.size());
  EXPECT_EQ(doc["frame"].as<std::string>(), "world");
  EXPECT_TRUE(doc["success"].as<bool>());  // the --json contract of every command
  std::array<std::size_t, 4> counts{};
  double worst = 0.0;
  for (std::size_t i = 0; i < rec.size(); ++i) {
    ASSERT_EQ(rec[i].source, static_cast<int>(world.source[i])) << i;
    ASSERT_EQ(rec[i].scan, world.scan_index[i]) << i;
    ASSERT_EQ(rec[i].mirror, rec[i].source == 1 ? 0 : -1) << i;
    ++counts[rec[i].source];
    worst = std::max(worst, (rec[i].p - world.points.col(static_cast<Eigen::Index>(i))).norm());
  }
  EXPECT_LT(worst, 1e-5);  // float32 storage
  EXPECT_EQ(doc["counts"]["direct"].as<std::size_t>(), counts[0]);
  EXPECT_EQ(doc["counts"]["via_mirror"].as<std::size_t>(), counts[1]);
  EXPECT_GT(counts[1], 1000u);
  // The PCD twin in the base frame reads back (extra fields skipped) as the base-frame fusion.
  ::testing::internal::CaptureStdout();
  ASSERT_EQ(RunApplyArgs({"--calibration", good, "--capture", Capture().string(), "--out",
                          (d / "fused.pcd").string(), "--frame", "base", "--cell", CellPath()}),
            0);
  const std::string human = ::testing::internal::GetCapturedStdout();
  EXPECT_NE(human.find("via_mirror"), std::string::npos) << human;
  pipeline::FusionOptions o;
  o.frame = pipeline::FusionFrame::kBase;
  const pipeline::FusedCloud base = pipeline::FuseCapture(cell, cap, truth, cell.tilt.r_m, o);
  const Points3 P = datasets::ReadCloud((d / "fused.pcd").string());
  ASSERT_EQ(P.cols(), base.points.cols());
  EXPECT_LT((P - base.points).cwiseAbs().maxCoeff(), 1e-5);
  EXPECT_NE(ReadBytes(d / "fused.pcd").find("FIELDS x y z rgb source mirror scan"),
            std::string::npos);
  (void)bad;
}

TEST_F(ApplyTest, BadInputsAreNamedAndNothingIsOverwritten) {
  const fs::path d = TmpDir();
  const datasets::CellConfig cell = datasets::LoadCell(CellPath());
  const std::string c =
      WriteCalibration(datasets::TrueMirror(cell, 0).plane(), cell.tilt.r_m, 0, CellPath(),
                       d / "c.yaml");
  const std::string c1 =
      WriteCalibration(datasets::TrueMirror(cell, 0).plane(), cell.tilt.r_m, 1, CellPath(),
                       d / "c1.yaml");
  const std::string calib_bytes = ReadBytes(c);
  auto field_of = [&](std::vector<std::string> args) -> std::string {
    try {
      ::testing::internal::CaptureStdout();
      RunApplyArgs(args);
      ::testing::internal::GetCapturedStdout();
    } catch (const InputError& e) {
      ::testing::internal::GetCapturedStdout();
      return e.field();
    }
    return "";
  };
  const std::string cap = Capture().string();
  const std::string out = (d / "out.ply").string();
  EXPECT_EQ(field_of({"--calibration", (d / "none.yaml").string(), "--capture", cap, "--out", out}),
            "<file>");
  EXPECT_EQ(field_of({"--calibration", c, "--capture", (d / "nocap").string(), "--out", out}),
            "<dir>");
  EXPECT_EQ(field_of({"--calibration", c, "--capture", d.string(), "--out", out}), "<dir>");
  EXPECT_EQ(field_of({"--calibration", c, "--capture", cap, "--out", (d / "x.xyz").string()}),
            "--out");
  EXPECT_EQ(field_of({"--calibration", c, "--capture", cap, "--out", (d / "no/x.ply").string()}),
            "--out");
  EXPECT_EQ(field_of({"--calibration", c, "--capture", cap, "--out", (Capture() / "f.ply").string()}),
            "--out");  // inside the capture
  EXPECT_EQ(field_of({"--calibration", c, "--capture", cap, "--out", out, "--frame", "map"}),
            "--frame");
  EXPECT_EQ(field_of({"--calibration", c1, "--capture", cap, "--out", out}),
            "inputs.mirror_index");  // the cell has one mirror
  EXPECT_EQ(field_of({"--calibration", c, "--capture", cap, "--out", out, "--cell",
                      (d / "nocell.yaml").string()}),
            "<file>");
  // A first-surface calibration with a cell whose mirror has a glass: another surface's estimate.
  datasets::CellConfig glass_cell = cell;
  glass_cell.mirrors[0].glass = geometry::MirrorGlass{0.004, 1.5, 1.5, std::nullopt};
  datasets::SaveCell(glass_cell, (d / "glass_cell.yaml").string());
  EXPECT_EQ(field_of({"--calibration", c, "--capture", cap, "--out", out, "--cell",
                      (d / "glass_cell.yaml").string()}),
            "mirror.glass");
  EXPECT_FALSE(fs::exists(out));
  // An existing output needs --force; the calibration itself is never an output.
  EXPECT_EQ(field_of({"--calibration", c, "--capture", cap, "--out", out}), "");
  ASSERT_TRUE(fs::exists(out));
  EXPECT_EQ(field_of({"--calibration", c, "--capture", cap, "--out", out}), "--out");
  EXPECT_EQ(field_of({"--calibration", c, "--capture", cap, "--out", out, "--force"}), "");
  fs::copy_file(c, d / "c.ply");
  EXPECT_EQ(field_of({"--calibration", (d / "c.ply").string(), "--capture", cap, "--out",
                      (d / "c.ply").string(), "--force"}),
            "--out");
  EXPECT_EQ(ReadBytes(d / "c.ply"), calib_bytes);
}

TEST(Transform, MatrixIsTheLibrarysCompositionWithDeterminantMinusOne) {
  const fs::path d = TmpDir();
  const datasets::CellConfig cell = datasets::DefaultCell();
  const geometry::Plane plane = geometry::MakePlane(Vec3(0.92, 0.03, -0.39), 0.71).Canonical();
  const std::string c = WriteCalibration(plane, 0.0612, 0, "<built-in default>", d / "c.yaml");
  for (const double tilt_deg : {0.0, 47.25, -12.5}) {
    ::testing::internal::CaptureStdout();
    ASSERT_EQ(RunTransformArgs({"--calibration", c, "--tilt-deg", std::to_string(tilt_deg),
                                "--json"}),
              0);
    const YAML::Node doc = YAML::Load(::testing::internal::GetCapturedStdout());
    EXPECT_TRUE(doc["success"].as<bool>());
    const Mat4 H_S = geometry::TiltTransform(tilt_deg * kDegToRad, 0.0612);
    const Mat4 expect = geometry::ReflectionMatrix(plane) * H_S;
    Mat4 got, tilted;
    for (int r = 0; r < 4; ++r)
      for (int k = 0; k < 4; ++k) {
        got(r, k) = doc["T_base_virtual"]["matrix"][r][k].as<double>();
        tilted(r, k) = doc["T_base_tilted"]["matrix"][r][k].as<double>();
      }
    // Shortest round-trip numbers: the same doubles up to the file's plane round trip.
    EXPECT_LT((got - expect).cwiseAbs().maxCoeff(), 1e-12) << tilt_deg;
    EXPECT_LT((tilted - H_S).cwiseAbs().maxCoeff(), 1e-14) << tilt_deg;
    const double det = doc["T_base_virtual"]["determinant"].as<double>();
    EXPECT_NEAR(det, -1.0, 1e-12);
    EXPECT_FALSE(doc["T_base_virtual"]["proper"].as<bool>());
    EXPECT_TRUE(doc["T_base_virtual"]["quaternion"].IsNull());
    // The TF part: the quaternion's rotation and the translation rebuild H_S.
    const YAML::Node q = doc["T_base_tilted"]["quaternion_xyzw"];
    const Eigen::Quaterniond quat(q[3].as<double>(), q[0].as<double>(), q[1].as<double>(),
                                  q[2].as<double>());
    EXPECT_LT((quat.toRotationMatrix() - H_S.topLeftCorner<3, 3>()).cwiseAbs().maxCoeff(), 1e-14);
    const YAML::Node t = doc["T_base_tilted"]["translation_m"];
    EXPECT_EQ(Vec3(t[0].as<double>(), t[1].as<double>(), t[2].as<double>()),
              Vec3(H_S.topRightCorner<3, 1>()));
    EXPECT_NEAR(doc["mirror"]["offset_m"].as<double>(), plane.d, 1e-12);
  }
  // A first-surface calibration says so: no glass.
  ::testing::internal::CaptureStdout();
  ASSERT_EQ(RunTransformArgs({"--calibration", c, "--tilt-deg", "10", "--json"}), 0);
  EXPECT_TRUE(YAML::Load(::testing::internal::GetCapturedStdout())["mirror"]["glass"].IsNull());
  // A second-surface calibration names its glass in both forms, and the matrix is unchanged
  // (the glass is a correction of the points before H_m, not a part of it).
  {
    calib::CalibrationSummary s;
    s.success = true;
    s.plane = plane;
    s.H_real_virtual = geometry::ReflectionMatrix(plane);
    s.tilt_radius_m = 0.0612;
    s.mirror_glass = geometry::MirrorGlass{0.004, 1.52, 1.53, std::nullopt};
    calib::CalibrationProvenance p;
    p.mirrorcal_version = "test";
    p.created_utc = "2026-12-17T00:00:00Z";
    p.cell = "<built-in default>";
    p.sensor_id = "main";
    const std::string g = (d / "glass.yaml").string();
    datasets::WriteFileAtomically(g, calib::CalibrationToYaml(s, p));
    ::testing::internal::CaptureStdout();
    ASSERT_EQ(RunTransformArgs({"--calibration", g, "--tilt-deg", "10", "--json"}), 0);
    const YAML::Node doc = YAML::Load(::testing::internal::GetCapturedStdout());
    EXPECT_NEAR(doc["mirror"]["glass"]["thickness_m"].as<double>(), 0.004, 1e-15);
    EXPECT_EQ(doc["mirror"]["glass"]["refractive_index"].as<double>(), 1.52);
    EXPECT_EQ(doc["mirror"]["glass"]["group_index"].as<double>(), 1.53);
    const Mat4 expect = geometry::ReflectionMatrix(plane) * geometry::TiltTransform(10 * kDegToRad, 0.0612);
    for (int r = 0; r < 4; ++r)
      for (int k = 0; k < 4; ++k)
        EXPECT_NEAR(doc["T_base_virtual"]["matrix"][r][k].as<double>(), expect(r, k), 1e-12);
    ::testing::internal::CaptureStdout();
    ASSERT_EQ(RunTransformArgs({"--calibration", g, "--tilt-deg", "10"}), 0);
    const std::string text = ::testing::internal::GetCapturedStdout();
    EXPECT_NE(text.find("second-surface mirror: glass 4 mm"), std::string::npos) << text;
    EXPECT_NE(text.find("CorrectSecondSurface"), std::string::npos) << text;
  }
  // The human form says it is improper.
  ::testing::internal::CaptureStdout();
  ASSERT_EQ(RunTransformArgs({"--calibration", c, "--tilt-deg", "45"}), 0);
  const std::string human = ::testing::internal::GetCapturedStdout();
  EXPECT_NE(human.find("IMPROPER"), std::string::npos) << human;
  EXPECT_NE(human.find("no rotation and no"), std::string::npos) << human;
  // Bad inputs.
  auto field_of = [&](std::vector<std::string> args) -> std::string {
    ::testing::internal::CaptureStdout();
    try {
      RunTransformArgs(args);
    } catch (const InputError& e) {
      ::testing::internal::GetCapturedStdout();
      return e.field();
    }
    ::testing::internal::GetCapturedStdout();
    return "";
  };
  EXPECT_EQ(field_of({"--calibration", c, "--tilt-deg", "nan"}), "--tilt-deg");
  EXPECT_EQ(field_of({"--calibration", c, "--tilt-deg", "120"}), "--tilt-deg");
  EXPECT_EQ(field_of({"--calibration", c, "--tilt-deg", "10", "--mirror", "1"}),
            "inputs.mirror_index");
  EXPECT_EQ(field_of({"--calibration", (d / "none.yaml").string(), "--tilt-deg", "10"}), "<file>");
  EXPECT_EQ(field_of({"--calibration", c}), "<args>");
}

}  // namespace
}  // namespace mirrorcal::apps
