#include "mirrorcal/calib/calibration_file.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <yaml-cpp/yaml.h>

#include <cmath>
#include <filesystem>
#include <set>

#include "mirrorcal/datasets/file_io.hpp"
#include "mirrorcal/geometry/error.hpp"

namespace mirrorcal::calib {
namespace {

namespace fs = std::filesystem;

fs::path Tmp(const std::string& name) {
  const fs::path dir = fs::path(MIRRORCAL_TEST_TMP_DIR) / ("calibration_file-" + std::to_string(::getpid()));
  fs::create_directories(dir);
  return dir / name;
}

calib::CalibrationSummary Example() {
  calib::CalibrationSummary s;
  s.success = true;
  s.termination = geometry::Termination::kConverged;
  s.plane = geometry::MakePlane(Vec3(0.998, -0.02, -0.05), 1.23);
  s.H_real_virtual = geometry::ReflectionMatrix(s.plane);
  s.tilt_radius_m = 0.0612;
  s.radius_estimated = true;
  s.normal_std_rad = 1e-4;
  s.covariance = Eigen::Matrix<double, 5, 5>::Identity() * 1e-9;
  return s;
}

CalibrationProvenance Prov() {
  CalibrationProvenance p;
  p.mirrorcal_version = "test";
  p.created_utc = "2026-12-12T00:00:00Z";
  p.cell = "cell.yaml";
  p.captures = {"cap"};
  p.capture_hashes = {"fnv1a64:0123456789abcdef"};
  return p;
}

TEST(CalibrationFile, RoundTripsExactly) {
  const fs::path path = Tmp("ok.yaml");
  datasets::WriteFileAtomically(path.string(), CalibrationToYaml(Example(), Prov()));
  const LoadedCalibration c = LoadCalibrationFile(path.string());
  EXPECT_EQ(c.method, "constrained");
  EXPECT_EQ(c.plane.n, Example().plane.n);  // 17 significant digits: bit-exact
  EXPECT_EQ(c.plane.d, Example().plane.d);
  EXPECT_EQ(c.tilt_radius_m, 0.0612);
  EXPECT_LT((c.H_real_virtual - Example().H_real_virtual).norm(), 1e-15);
  EXPECT_EQ(c.mirror_index, 0);
  EXPECT_EQ(c.sensor_id, "main");
  // The mirror it calibrates is read back (the occlusion job matches it against the cell).
  CalibrationProvenance p = Prov();
  p.mirror_index = 2;
  p.sensor_id = "left";
  datasets::WriteFileAtomically(path.string(), CalibrationToYaml(Example(), p));
  const LoadedCalibration c2 = LoadCalibrationFile(path.string());
  EXPECT_EQ(c2.mirror_index, 2);
  EXPECT_EQ(c2.sensor_id, "left");
}

// The nightly job's stored calibration pose: inputs.robot_joints round-trips bit-exactly, is
// absent unless written, and a bad value is refused naming its field.
TEST(CalibrationFile, RobotJointsRoundTripAndAreChecked) {
  const fs::path path = Tmp("joints.yaml");
  datasets::WriteFileAtomically(path.string(), CalibrationToYaml(Example(), Prov()));
  EXPECT_TRUE(LoadCalibrationFile(path.string()).robot_joints.empty());
  CalibrationProvenance p = Prov();
  p.robot_joints = {{"robot0", {0.0, 0.0731, 0.98452, 0.0, 1.0471975511965976, -0.1}}};
  const std::string yaml = CalibrationToYaml(Example(), p);
  datasets::WriteFileAtomically(path.string(), yaml);
  const LoadedCalibration c = LoadCalibrationFile(path.string());
  ASSERT_EQ(c.robot_joints.size(), 1u);
  EXPECT_EQ(c.robot_joints[0].robot_id, "robot0");
  EXPECT_EQ(c.robot_joints[0].joints_rad, p.robot_joints[0].joints_rad);
  const std::size_t at = yaml.find("1.0471975511965976");
  ASSERT_NE(at, std::string::npos) << yaml;
  std::string bad = yaml;
  bad.replace(at, 18, ".nan");
  datasets::WriteFileAtomically(path.string(), bad);
  try {
    LoadCalibrationFile(path.string());
    ADD_FAILURE() << "a NaN joint was accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(e.field(), "inputs.robot_joints[0].joints_rad[4]");
  }
}

TEST(CalibrationFile, MirrorGlassRoundTripsAndIsChecked) {
  const fs::path path = Tmp("glass.yaml");
  const std::string first_surface = CalibrationToYaml(Example(), Prov());
  EXPECT_EQ(first_surface.find("glass"), std::string::npos);  // no block for a first-surface mirror
  // Stage 7's weight exponent is recorded (the default summary's: the quadratic sensor's 2).
  EXPECT_NE(first_surface.find("\nweight_range_exponent: 2\n"), std::string::npos) << first_surface;
  datasets::WriteFileAtomically(path.string(), first_surface);
  EXPECT_FALSE(LoadCalibrationFile(path.string()).mirror_glass.enabled());
  calib::CalibrationSummary s = Example();
  s.mirror_glass = geometry::MirrorGlass{0.004, 1.52, 1.54, std::nullopt};
  const std::string yaml = CalibrationToYaml(s, Prov());
  datasets::WriteFileAtomically(path.string(), yaml);
  const LoadedCalibration c = LoadCalibrationFile(path.string());
  EXPECT_NEAR(c.mirror_glass.thickness_m, 0.004, 1e-15);
  EXPECT_EQ(c.mirror_glass.refractive_index, 1.52);
  EXPECT_EQ(c.mirror_glass.group_index, 1.54);
  // The tolerance (EN 572-2's for 4 mm) and the thickness's std the covariance includes.
  ASSERT_TRUE(c.mirror_glass.thickness_tolerance_m.has_value());
  EXPECT_NEAR(*c.mirror_glass.thickness_tolerance_m, 0.2e-3, 1e-15);
  EXPECT_NE(yaml.find("thickness_std_mm: 0\n"), std::string::npos) << yaml;
  EXPECT_EQ(yaml.find("glass_thickness_sensitivity"), std::string::npos);
  s.glass_thickness_std_m = 0.2e-3 / std::sqrt(3.0);
  s.glass_thickness_sensitivity << 0.001, 0.0, -0.002, -7.5, -0.5;
  const std::string with_std = CalibrationToYaml(s, Prov());
  EXPECT_NE(with_std.find("thickness_std_mm: 0.11547"), std::string::npos) << with_std;
  EXPECT_NE(with_std.find("glass_thickness_sensitivity:"), std::string::npos) << with_std;
  const std::size_t at = yaml.find("refractive_index: 1.52");
  ASSERT_NE(at, std::string::npos) << yaml;
  std::string bad = yaml;
  bad.replace(at, 22, "refractive_index: 0.5");
  datasets::WriteFileAtomically(path.string(), bad);
  try {
    LoadCalibrationFile(path.string());
    ADD_FAILURE() << "an index below 1 was accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(e.field(), "mirror.glass.refractive_index");
  }
}

TEST(CalibrationFile, RejectsBadFilesNamingTheField) {
  const std::string good = CalibrationToYaml(Example(), Prov());
  struct Bad {
    std::string from, to, field;
  };
  for (const Bad& b : {Bad{"schema: mirrorcal-calibration", "schema: other", "schema"},
                       Bad{"schema_version: 1", "schema_version: 7", "schema_version"},
                       Bad{"offset_m: ", "offset_m: .nan #", "mirror.offset_m"},
                       Bad{"radius_m: ", "radius_m: -3 #", "tilt_unit.radius_m"},
                       Bad{"normal: [", "normal: [2, ", "mirror.normal"},
                       Bad{"mirror_index: 0", "mirror_index: -1", "inputs.mirror_index"},
                       Bad{"mirror_index: 0", "mirror_index: 0.5", "inputs.mirror_index"}}) {
    std::string text = good;
    const auto at = text.find(b.from);
    ASSERT_NE(at, std::string::npos) << b.from;
    text.replace(at, b.from.size(), b.to);
    const fs::path path = Tmp("bad.yaml");
    datasets::WriteFileAtomically(path.string(), text);
    try {
      LoadCalibrationFile(path.string());
      FAIL() << "accepted " << b.to;
    } catch (const InputError& e) {
      EXPECT_EQ(e.field(), b.field) << e.what();
      EXPECT_EQ(e.source(), path.string());
    }
  }
  EXPECT_THROW(LoadCalibrationFile(Tmp("missing.yaml").string()), InputError);
}

// A file cut at any line boundary (what a crash of a non-atomic writer or a full disk leaves)
// is refused, naming the file.
TEST(CalibrationFile, RejectsEveryLineBoundaryTruncation) {
  const std::string good = CalibrationToYaml(Example(), Prov());
  const fs::path path = Tmp("truncated.yaml");
  int cuts = 0;
  for (std::size_t at = good.find('\n'); at != std::string::npos && at + 1 < good.size();
       at = good.find('\n', at + 1)) {
    datasets::WriteFileAtomically(path.string(), good.substr(0, at + 1));
    EXPECT_THROW(LoadCalibrationFile(path.string()), InputError) << "accepted the first " << at + 1 << " bytes";
    ++cuts;
  }
  EXPECT_GT(cuts, 40);
}

// Every key path of a YAML (or JSON: YAML's flow style is a superset) document: "a.b" for
// nested maps, "a[].b" for maps inside lists; lists of scalars (matrices) are leaves.
void KeyPaths(const YAML::Node& node, const std::string& prefix, std::set<std::string>* out) {
  if (node.IsMap()) {
    for (const auto& kv : node) {
      const std::string key = prefix + kv.first.as<std::string>();
      out->insert(key);
      KeyPaths(kv.second, key + ".", out);
    }
  } else if (node.IsSequence()) {
    for (const auto& item : node)
      if (item.IsMap()) KeyPaths(item, prefix.substr(0, prefix.size() - 1) + "[].", out);
  }
}

std::set<std::string> KeyPaths(const std::string& text) {
  std::set<std::string> out;
  KeyPaths(YAML::Load(text), "", &out);
  return out;
}

TEST(CalibrationFile, JsonAndYamlCarryTheSameKeys) {
  CalibrationSummary s = Example();
  s.covariance_tangent = Eigen::Matrix4d::Identity() * 1e-8;
  s.points.virtual_raw = 1200;
  s.points.target = 900;
  const std::set<std::string> yaml = KeyPaths(CalibrationToYaml(s, Prov()));
  const std::set<std::string> json = KeyPaths(CalibrationToJson(s, Prov()));
  for (const char* key : {"uncertainty.covariance_tangent", "uncertainty.covariance_tangent_order",
                          "quality.points.virtual_raw", "quality.points.ambiguous",
                          "inputs.captures[].hash", "solver.termination"})
    EXPECT_EQ(yaml.count(key), 1u) << key;
  std::set<std::string> json_only;
  for (const std::string& k : json)
    if (!yaml.count(k)) json_only.insert(k);
  for (const std::string& k : yaml) EXPECT_EQ(json.count(k), 1u) << "JSON lacks " << k;
  EXPECT_TRUE(json_only.empty()) << "JSON-only key " << *json_only.begin();
  for (const char* key : {"success", "termination", "failure_reason"})
    EXPECT_EQ(yaml.count(key), 1u) << key;
  // And the values agree where the JSON adds them.
  const YAML::Node j = YAML::Load(CalibrationToJson(s, Prov()));
  EXPECT_EQ(j["quality"]["points"]["virtual_raw"].as<int>(), 1200);
  EXPECT_EQ(j["uncertainty"]["covariance_tangent"][3][3].as<double>(), 1e-8);
  EXPECT_EQ(j["inputs"]["sensor_id"].as<std::string>(), "main");
}

TEST(CalibrationFile, JsonOfAFailureLeavesOutOnlyTheEstimate) {
  CalibrationSummary s;
  s.success = false;
  s.termination = geometry::Termination::kNoOverlap;
  std::set<std::string> expected;
  const auto estimate = [](const std::string& k) {
    for (const std::string block : {"mirror", "tilt_unit", "uncertainty"})
      if (k == block || k.rfind(block + ".", 0) == 0) return true;
    return false;
  };
  for (const std::string& k : KeyPaths(CalibrationToYaml(Example(), Prov())))
    if (!estimate(k)) expected.insert(k);
  EXPECT_EQ(KeyPaths(CalibrationToJson(s, Prov())), expected);
}

TEST(CalibrationFile, JsonOfAFailureCarriesTheReasonAndNoEstimate) {
  calib::CalibrationSummary s;
  s.success = false;
  s.termination = geometry::Termination::kNoOverlap;
  s.failure_reason = "only 3 \"points\"";
  const std::string j = CalibrationToJson(s, Prov());
  EXPECT_NE(j.find("\"success\": false"), std::string::npos);
  EXPECT_NE(j.find("only 3 \\\"points\\\""), std::string::npos);
  EXPECT_EQ(j.find("\"mirror\""), std::string::npos);
}

TEST(CalibrationFile, NumbersAreWrittenInTheirShortestRoundTripForm) {
  CalibrationSummary s = Example();
  s.tilt_radius_m = 0.06;
  s.normal_std_rad = 1.0 * kDegToRad;  // 1 deg: printed as 1, not 0.99999999999999989
  const std::string yaml = CalibrationToYaml(s, Prov());
  EXPECT_NE(yaml.find("radius_m: 0.06\n"), std::string::npos) << yaml;
  EXPECT_NE(yaml.find("normal_std_deg: 1\n"), std::string::npos) << yaml;
  const std::string json = CalibrationToJson(s, Prov());
  EXPECT_NE(json.find("\"radius_m\": 0.06,"), std::string::npos) << json;
  // And still exact: the file reads back to the same doubles.
  const fs::path path = Tmp("shortest.yaml");
  datasets::WriteFileAtomically(path.string(), yaml);
  const LoadedCalibration c = LoadCalibrationFile(path.string());
  EXPECT_EQ(c.tilt_radius_m, 0.06);
  EXPECT_EQ(c.plane.n, s.plane.n);
  EXPECT_EQ(c.plane.d, s.plane.d);
}

}  // namespace
}  // namespace mirrorcal::calib
