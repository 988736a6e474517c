// `mirrorcal occlusion` through mirrorcal_cli with two mirrors (apps/cmd_occlusion.cpp): the
// default cell's arm reaches +x, so its own lower body stands between the -x mirror and its
// shadow; a second mirror on the +x side sees the shadow, and the job must choose it, sense
// through it and fuse through its calibration. Calibration files are written from the nominal
// planes (the simulated mirrors are not displaced).
#include <gtest/gtest.h>
#include <unistd.h>

#include <yaml-cpp/yaml.h>

#include <filesystem>

#include "commands.hpp"
#include "mirrorcal/calib/calibration_file.hpp"
#include "mirrorcal/datasets/file_io.hpp"
#include "mirrorcal/geometry/error.hpp"

namespace mirrorcal::apps {
namespace {

namespace fs = std::filesystem;

fs::path TmpDir() {
  const fs::path d = fs::path(MIRRORCAL_TEST_TMP_DIR) / ("occlusion_job-" + std::to_string(::getpid()));
  fs::create_directories(d);
  return d;
}

std::string WriteCalibration(const datasets::CellConfig& cell, int mirror, const fs::path& path) {
  calib::CalibrationSummary s;
  s.success = true;
  s.plane = datasets::NominalMirror(cell, mirror).plane().Canonical();
  s.H_real_virtual = geometry::ReflectionMatrix(s.plane);
  s.tilt_radius_m = cell.tilt.r_m;
  calib::CalibrationProvenance p;
  p.mirrorcal_version = "test";
  p.created_utc = "2026-12-17T00:00:00Z";
  p.cell = "cell.yaml";
  p.mirror_index = mirror;
  p.sensor_id = cell.sensor.id;
  datasets::WriteFileAtomically(path.string(), calib::CalibrationToYaml(s, p));
  return path.string();
}

datasets::CellConfig TwoMirrorCell() {
  datasets::CellConfig cell = datasets::DefaultCell();
  datasets::MirrorConfig m1 = cell.mirrors[0];
  m1.id = "mirror1";
  m1.center_m = Vec3(1.2, 0.0, 1.1);
  m1.normal = -Vec3::UnitX();
  cell.mirrors.push_back(m1);
  return cell;
}

TEST(OcclusionJob, TwoMirrorsTheOneThatSeesTheShadowIsChosenAndUsed) {
  const fs::path dir = TmpDir();
  const datasets::CellConfig cell = TwoMirrorCell();
  datasets::SaveCell(cell, (dir / "cell.yaml").string());
  const std::string c0 = WriteCalibration(cell, 0, dir / "calib0.yaml");
  const std::string c1 = WriteCalibration(cell, 1, dir / "calib1.yaml");
  const fs::path out = dir / "out";
  ::testing::internal::CaptureStdout();
  const int rc = RunOcclusionArgs({"--cell", (dir / "cell.yaml").string(), "--calibration", c0,
                                   "--calibration", c1, "--simulated", "--decimation", "2",
                                   "--out", out.string(), "--json"});
  const std::string stdout_text = ::testing::internal::GetCapturedStdout();
  ASSERT_EQ(rc, 0);
  ASSERT_TRUE(fs::exists(out / "fused.ply"));
  ASSERT_TRUE(fs::exists(out / "bev.png"));
  const YAML::Node doc = YAML::LoadFile((out / "occlusions.json").string());
  EXPECT_EQ(YAML::Load(stdout_text)["schema"].as<std::string>(), "mirrorcal-occlusions");
  ASSERT_EQ(doc["regions"].size(), 1u);
  const YAML::Node r = doc["regions"][0];
  ASSERT_TRUE(r["reachable"].as<bool>()) << r["reason"].as<std::string>();
  const double p0 = r["per_mirror"][0]["predicted_coverage"].as<double>();
  const double p1 = r["per_mirror"][1]["predicted_coverage"].as<double>();
  const double observed = r["observed_shadow_share"].as<double>();
  std::printf("predicted coverage: mirror 0 %.2f, mirror 1 %.2f; observed through the chosen %.2f\n",
              p0, p1, observed);
  EXPECT_EQ(r["mirror_index"].as<int>(), 1);
  EXPECT_GT(p1, p0);
  ASSERT_EQ(doc["scans"].size(), 1u);
  EXPECT_EQ(doc["scans"][0]["mirror_index"].as<int>(), 1);
  EXPECT_LT(doc["scans"][0]["tilt_planned_deg"].as<double>(), 0.0);  // +x mirror: negative tilt
  EXPECT_GT(doc["fused"]["via_mirror"].as<double>(), 1000.0);
  // Fused through mirror 1's calibration, the reflection data observe the shadow.
  EXPECT_GT(observed, 0.3);
}

TEST(OcclusionJob, CalibrationsThatDoNotMatchTheCellAreRefused) {
  const fs::path dir = TmpDir();
  const datasets::CellConfig two = TwoMirrorCell();
  datasets::SaveCell(datasets::DefaultCell(), (dir / "one.yaml").string());
  const std::string c0 = WriteCalibration(two, 0, dir / "m0.yaml");
  const std::string c1 = WriteCalibration(two, 1, dir / "m1.yaml");
  auto field_of = [&](std::vector<std::string> extra) -> std::string {
    std::vector<std::string> args = {"--cell", (dir / "one.yaml").string(), "--simulated",
                                     "--decimation", "8", "--out", (dir / "refused").string()};
    args.insert(args.end(), extra.begin(), extra.end());
    try {
      RunOcclusionArgs(args);
    } catch (const InputError& e) {
      return e.field();
    }
    return "";
  };
  EXPECT_EQ(field_of({"--calibration", c1}), "inputs.mirror_index");  // the cell has one mirror
  EXPECT_EQ(field_of({"--calibration", c0, "--calibration", c0}), "inputs.mirror_index");
  EXPECT_EQ(field_of({"--calibration", (dir / "missing.yaml").string()}), "<file>");
  EXPECT_EQ(field_of({"--calibration", c0, "--regions", "-1"}), "--regions");
  EXPECT_FALSE(fs::exists(dir / "refused"));
}

}  // namespace
}  // namespace mirrorcal::apps
