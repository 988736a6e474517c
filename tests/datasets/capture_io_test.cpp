// Tests of the recorded-capture format (capture_io.hpp, docs/formats.md): round trips through
// every accepted cloud encoding, the committed sample capture, and rejection of each malformed
// input with an InputError that names the file and the field.

#include "mirrorcal/datasets/capture_io.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <map>
#include <regex>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "mirrorcal/datasets/simulator.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "../test_dirs.hpp"

namespace mirrorcal::datasets {
namespace {

namespace fs = std::filesystem;
constexpr double kPi = 3.14159265358979323846;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

// A fresh, empty directory per test under the build tree (never the working directory).
fs::path TestDir() { return test::CurrentTestDir("capture_io"); }

void WriteText(const fs::path& p, const std::string& s) {
  std::ofstream out(p, std::ios::binary);
  out << s;
  ASSERT_TRUE(out.good()) << p;
}

std::string ReadBytes(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::map<std::string, std::string> Snapshot(const fs::path& dir) {
  std::map<std::string, std::string> files;
  for (const auto& e : fs::recursive_directory_iterator(dir)) {
    if (e.is_regular_file()) files[fs::relative(e.path(), dir).string()] = ReadBytes(e.path());
  }
  return files;
}

// Runs `fn`, expects an InputError whose field() equals `field` and whose source() contains
// `source_part` (the file name).
void ExpectInputError(const std::function<void()>& fn, const std::string& field,
                      const std::string& source_part) {
  try {
    fn();
    ADD_FAILURE() << "expected InputError for field '" << field << "'";
  } catch (const InputError& e) {
    EXPECT_EQ(e.field(), field) << e.what();
    EXPECT_NE(e.source().find(source_part), std::string::npos)
        << "source '" << e.source() << "' does not name '" << source_part << "'; " << e.what();
  }
}

// Organised w x h grid on a plane ~1.5 m in front of the sensor, NaN at `nan_every`-th pixels.
Points3 Grid(int w, int h, int nan_every, double depth = 1.5) {
  Points3 P(3, w * h);
  for (int r = 0; r < h; ++r) {
    for (int c = 0; c < w; ++c) {
      const int i = r * w + c;
      P.col(i) = Vec3(0.01 * c - 0.1 + 1e-9 * i, 0.013 * r - 0.05, depth + 0.001 * i);
      if (nan_every > 0 && i % nan_every == 3) P.col(i).setConstant(kNaN);
    }
  }
  return P;
}

Capture MakeCapture() {
  Capture c;
  c.cell_name = "test cell \"A\"";
  Scan a;
  a.sensor_id = "ensenso";
  a.tilt_rad = 0.0;
  a.timestamp_s = 1633046400.123456;
  a.width = 8;
  a.height = 6;
  a.points = Grid(8, 6, 7);
  a.robots = {{"ur5_left", {0.1, -1.2, 1.3, 0.0, -0.7, 3.0}}, {"ur5_right", {}}};
  Scan b = a;
  b.tilt_rad = 35.0 * kPi / 180.0;
  b.timestamp_s = 1633046401.5;
  b.robots = {{"ur5_left", {0.2, -1.1, 1.2, 0.1, -0.6, 2.9}}};
  b.points = Grid(8, 6, 5, 2.0);
  Scan u;  // unorganised
  u.sensor_id = "aux";
  u.tilt_rad = -0.3;
  u.timestamp_s = 1633046402.0;
  u.width = 20;
  u.height = 1;
  u.points = Grid(20, 1, 0, 1.0);
  c.scans = {a, b, u};
  for (const Scan& s : c.scans) {
    ScanTruth t;
    const auto n = static_cast<std::size_t>(s.points.cols());
    for (std::size_t i = 0; i < n; ++i) {
      const bool valid = s.points.col(static_cast<Eigen::Index>(i)).allFinite();
      t.label.push_back(valid ? static_cast<std::int32_t>(i % 4) : -1);
      t.via_mirror.push_back(valid && i % 2 ? 1 : 0);
      t.mirror_index.push_back(valid && i % 2 ? static_cast<std::int16_t>(i % 3) : -1);
    }
    c.truth.push_back(t);
  }
  return c;
}

// Same NaN pattern, finite values within `tol` (0 = bitwise equal).
void ExpectSamePoints(const Points3& a, const Points3& b, double tol) {
  ASSERT_EQ(a.cols(), b.cols());
  for (Eigen::Index i = 0; i < a.cols(); ++i) {
    for (int k = 0; k < 3; ++k) {
      if (std::isnan(a(k, i))) {
        EXPECT_TRUE(std::isnan(b(k, i))) << "point " << i;
      } else if (tol == 0.0) {
        EXPECT_EQ(a(k, i), b(k, i)) << "point " << i;
      } else {
        EXPECT_NEAR(a(k, i), b(k, i), tol * std::max(1.0, std::abs(a(k, i)))) << "point " << i;
      }
    }
  }
}

void ExpectSameCapture(const Capture& a, const Capture& b, double point_tol) {
  EXPECT_EQ(a.cell_name, b.cell_name);
  ASSERT_EQ(a.scans.size(), b.scans.size());
  for (std::size_t i = 0; i < a.scans.size(); ++i) {
    const Scan& x = a.scans[i];
    const Scan& y = b.scans[i];
    EXPECT_EQ(x.sensor_id, y.sensor_id);
    EXPECT_NEAR(x.tilt_rad, y.tilt_rad, 1e-15);
    EXPECT_EQ(x.timestamp_s, y.timestamp_s);  // %.17g round-trips a double exactly
    EXPECT_EQ(x.width, y.width);
    EXPECT_EQ(x.height, y.height);
    ASSERT_EQ(x.robots.size(), y.robots.size());
    for (std::size_t r = 0; r < x.robots.size(); ++r) {
      EXPECT_EQ(x.robots[r].robot_id, y.robots[r].robot_id);
      ASSERT_EQ(x.robots[r].joints_rad.size(), y.robots[r].joints_rad.size());
      for (std::size_t k = 0; k < x.robots[r].joints_rad.size(); ++k) {
        EXPECT_NEAR(x.robots[r].joints_rad[k], y.robots[r].joints_rad[k], 1e-14);
      }
    }
    ExpectSamePoints(x.points, y.points, point_tol);
  }
}

void ExpectSameTruth(const std::vector<ScanTruth>& a, const std::vector<ScanTruth>& b) {
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].label, b[i].label);
    EXPECT_EQ(a[i].via_mirror, b[i].via_mirror);
    EXPECT_EQ(a[i].mirror_index, b[i].mirror_index);
  }
}

// Saves with float64 coordinates and loads back with the truth: an exact round trip.
Capture SaveAndLoadExactly(const Capture& c) {
  const fs::path dir = TestDir() / "cap";
  SaveOptions so;
  so.precision = PcdPrecision::kFloat64;
  SaveCapture(c, dir.string(), so);
  LoadOptions lo;
  lo.load_truth = true;
  return LoadCapture(dir.string(), lo);
}

// ---- round trips -------------------------------------------------------------------------

TEST(CaptureRoundTrip, Float64IsExactIncludingNaNAndTruth) {
  const Capture c = MakeCapture();
  const Capture d = SaveAndLoadExactly(c);
  ExpectSameCapture(c, d, 0.0);
  EXPECT_EQ(d.scans[0].CountValid(), c.scans[0].CountValid());
  EXPECT_LT(d.scans[0].CountValid(), 48u);
  ASSERT_EQ(d.truth.size(), 3u);
  ExpectSameTruth(c.truth, d.truth);
}

TEST(CaptureRoundTrip, SimulatedUnorganisedScans) {
  // The simulator's unorganised output (CellConfig::simulation.unorganised): 1-row clouds of
  // finite points (formats.md), truth compacted alike.
  CellConfig cell = DefaultCell();
  cell.simulation.unorganised = true;
  RenderOptions ro;
  ro.decimation = 8;
  const Capture c = Simulator(cell).RenderCapture({0.0, 48.0 * kPi / 180.0}, ro);
  for (const Scan& s : c.scans) {
    EXPECT_EQ(s.height, 1);
    EXPECT_EQ(s.CountValid(), static_cast<std::size_t>(s.width));
  }
  const Capture d = SaveAndLoadExactly(c);
  ExpectSameCapture(c, d, 0.0);
  ExpectSameTruth(c.truth, d.truth);
}

TEST(CaptureRoundTrip, Float32WithinFloatPrecisionAndTruthOnlyOnRequest) {
  const fs::path dir = TestDir() / "cap";
  const Capture c = MakeCapture();
  SaveCapture(c, dir.string());
  const Capture d = LoadCapture(dir.string());
  ExpectSameCapture(c, d, 1e-7);
  EXPECT_TRUE(d.truth.empty());  // ground truth never loaded by default
  EXPECT_TRUE(fs::exists(dir / "scan_000.truth.pcd"));
}

TEST(CaptureRoundTrip, NoTruthWrittenWhenDisabled) {
  const fs::path dir = TestDir() / "cap";
  SaveOptions so;
  so.write_truth = false;
  SaveCapture(MakeCapture(), dir.string(), so);
  EXPECT_FALSE(fs::exists(dir / "scan_000.truth.pcd"));
  LoadOptions lo;
  lo.load_truth = true;
  ExpectInputError([&] { LoadCapture(dir.string(), lo); }, "scans[0].truth", "capture.yaml");
}

TEST(CaptureRoundTrip, SaveIntoExistingEmptyDirectory) {
  const fs::path dir = TestDir() / "cap";
  fs::create_directories(dir);
  SaveCapture(MakeCapture(), (dir.string() + "/"));
  EXPECT_EQ(LoadCapture(dir.string()).scans.size(), 3u);
}

TEST(CloudIo, PcdBinaryRoundTripKeepsOrganisation) {
  const fs::path d = TestDir();
  const Points3 P = Grid(5, 4, 3);
  WritePcdBinary((d / "a.pcd").string(), P, 5, 4, PcdPrecision::kFloat64);
  int w = 0, h = 0;
  ExpectSamePoints(P, ReadCloud((d / "a.pcd").string(), &w, &h), 0.0);
  EXPECT_EQ(w, 5);
  EXPECT_EQ(h, 4);
}

TEST(CloudIo, PcdAsciiWithExtraFieldsAndNaN) {
  const fs::path p = TestDir() / "a.PCD";
  WriteText(p,
            "# .PCD v0.7 - written by hand\nVERSION .7\nFIELDS x y z rgb normal\n"
            "SIZE 4 4 8 4 4\nTYPE F F F U F\nCOUNT 1 1 1 1 3\nWIDTH 2\nHEIGHT 2\n"
            "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 4\nDATA ascii\n"
            "0.1 0.2 1.5 4278190080 0 0 1\nnan nan nan 0 0 0 1\n"
            "-0.25 3e-2 2.125 1 0 1 0\n1 2 3 7 1 0 0\n");
  int w = 0, h = 0;
  const Points3 P = ReadCloud(p.string(), &w, &h);
  EXPECT_EQ(w, 2);
  EXPECT_EQ(h, 2);
  ASSERT_EQ(P.cols(), 4);
  EXPECT_NEAR(P(0, 0), 0.1, 1e-7);
  EXPECT_TRUE(P.col(1).array().isNaN().all());
  EXPECT_EQ(P(2, 2), 2.125);
  EXPECT_EQ(P(1, 2), 3e-2);  // float64 column is exact
  EXPECT_EQ(P(2, 3), 3.0);
}

TEST(CloudIo, PcdBinaryWithPaddingAndIntensityFields) {
  // PCL-style layout: x y z _ (padding, COUNT 4) intensity.
  const fs::path p = TestDir() / "pad.pcd";
  std::string bytes =
      "VERSION 0.7\nFIELDS x y z _ intensity\nSIZE 4 4 4 1 4\nTYPE F F F U F\n"
      "COUNT 1 1 1 4 1\nWIDTH 3\nHEIGHT 1\nPOINTS 3\nDATA binary\n";
  for (int i = 0; i < 3; ++i) {
    const float xyz[3] = {0.5f * i, -0.25f, 1.0f + i};
    bytes.append(reinterpret_cast<const char*>(xyz), 12);
    bytes.append(4, '\x7f');
    const float intensity = 99.0f;
    bytes.append(reinterpret_cast<const char*>(&intensity), 4);
  }
  WriteText(p, bytes);
  int w = 0, h = 0;
  const Points3 P = ReadCloud(p.string(), &w, &h);
  EXPECT_EQ(w, 3);
  EXPECT_EQ(h, 1);
  EXPECT_EQ(P.col(2), Vec3(1.0, -0.25, 3.0));
}

TEST(CloudIo, PlyAsciiWithExtraPropertiesAndFaces) {
  const fs::path p = TestDir() / "a.ply";
  WriteText(p,
            "ply\nformat ascii 1.0\ncomment hand written\nelement vertex 3\n"
            "property double x\nproperty float nx\nproperty double y\nproperty double z\n"
            "property uchar red\nelement face 1\nproperty list uchar int vertex_indices\n"
            "end_header\n0.1 0 0.2 1.25 255\n-1 0 2 3 0\nnan 0 nan nan 1\n3 0 1 2\n");
  int w = 0, h = 0;
  const Points3 P = ReadCloud(p.string(), &w, &h);
  EXPECT_EQ(w, 3);
  EXPECT_EQ(h, 1);
  EXPECT_EQ(P.col(0), Vec3(0.1, 0.2, 1.25));
  EXPECT_EQ(P.col(1), Vec3(-1, 2, 3));
  EXPECT_TRUE(P.col(2).array().isNaN().all());
}

TEST(CloudIo, PlyColouredBinaryRoundTripDropsNaN) {
  const fs::path p = TestDir() / "fused.ply";
  const Points3 P = Grid(4, 3, 5);
  Eigen::Matrix<std::uint8_t, 3, Eigen::Dynamic> rgb(3, P.cols());
  rgb.setConstant(200);
  WritePlyColored(p.string(), P, rgb, "fused\ncloud");
  const std::string bytes = ReadBytes(p);
  EXPECT_NE(bytes.find("format binary_little_endian 1.0\n"), std::string::npos);
  EXPECT_NE(bytes.find("property uchar red\n"), std::string::npos);
  EXPECT_NE(bytes.find("comment fused cloud\n"), std::string::npos);
  const Points3 Q = ReadCloud(p.string());
  Points3 finite(3, 0);
  for (Eigen::Index i = 0; i < P.cols(); ++i) {
    if (!P.col(i).allFinite()) continue;
    finite.conservativeResize(3, finite.cols() + 1);
    finite.col(finite.cols() - 1) = P.col(i);
  }
  ASSERT_LT(finite.cols(), P.cols());
  ExpectSamePoints(finite, Q, 1e-7);
}

TEST(CloudIo, PlyBinaryDoubleVertices) {
  const fs::path p = TestDir() / "d.ply";
  std::string bytes =
      "ply\nformat binary_little_endian 1.0\nelement vertex 2\nproperty double x\n"
      "property double y\nproperty double z\nproperty int flags\nend_header\n";
  const double v[2][3] = {{0.1, 0.2, 0.3}, {-4.5, 1e-3, 2.0}};
  for (const auto& row : v) {
    bytes.append(reinterpret_cast<const char*>(row), 24);
    const std::int32_t flags = 7;
    bytes.append(reinterpret_cast<const char*>(&flags), 4);
  }
  WriteText(p, bytes);
  const Points3 P = ReadCloud(p.string());
  ASSERT_EQ(P.cols(), 2);
  EXPECT_EQ(P.col(1), Vec3(-4.5, 1e-3, 2.0));
}

TEST(CloudIo, TruthRoundTrip) {
  const fs::path p = TestDir() / "t.truth.pcd";
  ScanTruth t;
  t.label = {-1, 0, 3, 70000};
  t.via_mirror = {0, 0, 1, 1};
  t.mirror_index = {-1, -1, 0, 2};
  WriteTruth(p.string(), t, 2, 2);
  int w = 0, h = 0;
  const ScanTruth u = ReadTruth(p.string(), &w, &h);
  EXPECT_EQ(u.label, t.label);
  EXPECT_EQ(u.via_mirror, t.via_mirror);
  EXPECT_EQ(u.mirror_index, t.mirror_index);
  EXPECT_EQ(w, 2);
  EXPECT_EQ(h, 2);
}

// ---- the committed sample capture -----------------------------------------------------------

const std::string kSample = std::string(MIRRORCAL_TEST_DATA_DIR) + "/sample_capture";

TEST(SampleCapture, Loads) {
  LoadOptions lo;
  lo.load_truth = true;
  const Capture c = LoadCapture(kSample, lo);
  EXPECT_EQ(c.cell_name, "sample_cell");
  ASSERT_EQ(c.scans.size(), 3u);
  for (const Scan& s : c.scans) {
    EXPECT_EQ(s.width, 32);
    EXPECT_EQ(s.height, 24);
    EXPECT_TRUE(s.organised());
    EXPECT_EQ(s.points.cols(), 32 * 24);
    EXPECT_EQ(s.sensor_id, "ensenso_n35");
    ASSERT_EQ(s.robots.size(), 1u);
    EXPECT_EQ(s.robots[0].joints_rad.size(), 6u);
  }
  EXPECT_EQ(c.scans[0].tilt_rad, 0.0);
  EXPECT_NEAR(c.scans[1].tilt_rad, 35.0 * kPi / 180.0, 1e-15);
  EXPECT_NEAR(c.scans[2].tilt_rad, -20.0 * kPi / 180.0, 1e-15);
  EXPECT_NEAR(c.scans[1].robots[0].joints_rad[1], -80.0 * kPi / 180.0, 1e-15);
  EXPECT_EQ(c.scans[1].timestamp_s, 1633046401.5);
  // Holes: 4x4 (scan 0), 4x12 (scan 1), two full rows (scan 2, the ascii PLY).
  EXPECT_EQ(c.scans[0].CountValid(), 768u - 16u);
  EXPECT_EQ(c.scans[1].CountValid(), 768u - 48u);
  EXPECT_EQ(c.scans[2].CountValid(), 768u - 64u);
  EXPECT_TRUE(c.scans[2].points.col(5 * 32).array().isNaN().all());
  ASSERT_EQ(c.truth.size(), 3u);
  int via = 0;
  for (std::size_t i = 0; i < c.truth[1].via_mirror.size(); ++i) {
    via += c.truth[1].via_mirror[i];
    if (!c.scans[1].points.col(static_cast<Eigen::Index>(i)).allFinite()) {
      EXPECT_EQ(c.truth[1].label[i], -1);
    }
  }
  EXPECT_EQ(via, 12 * 32);
}

TEST(SampleCapture, HashIsContentBased) {
  const std::string h = HashCapture(kSample);
  EXPECT_TRUE(std::regex_match(h, std::regex("fnv1a64:[0-9a-f]{16}"))) << h;
  EXPECT_EQ(h, HashCapture(kSample));
  const fs::path copy = TestDir() / "copy";
  fs::copy(kSample, copy, fs::copy_options::recursive);
  EXPECT_EQ(HashCapture(copy.string()), h);  // the location is not part of the hash
  // Truth files are not hashed.
  fs::remove(copy / "scan_001.truth.pcd");
  EXPECT_EQ(HashCapture(copy.string()), h);
  std::string bytes = ReadBytes(copy / "scan_001.pcd");
  bytes[bytes.size() - 1] ^= 1;
  WriteText(copy / "scan_001.pcd", bytes);
  EXPECT_NE(HashCapture(copy.string()), h);
}

// ---- SaveCapture safety ---------------------------------------------------------------------

TEST(SaveCaptureSafety, RefusesToOverwriteAndLeavesCaptureUntouched) {
  const fs::path dir = TestDir() / "cap";
  SaveCapture(MakeCapture(), dir.string());
  const auto before = Snapshot(dir);
  Capture other = MakeCapture();
  other.cell_name = "other";
  ExpectInputError([&] { SaveCapture(other, dir.string()); }, "<dir>", "cap");
  EXPECT_EQ(Snapshot(dir), before);
}

TEST(SaveCaptureSafety, InvalidCaptureWithOverwriteLeavesCaptureUntouched) {
  const fs::path root = TestDir();
  const fs::path dir = root / "cap";
  SaveCapture(MakeCapture(), dir.string());
  const auto before = Snapshot(dir);
  Capture bad = MakeCapture();
  bad.scans[2].points(1, 4) = kNaN;  // NaN in an unorganised cloud
  SaveOptions so;
  so.overwrite = true;
  ExpectInputError([&] { SaveCapture(bad, dir.string(), so); }, "scans[2].points", "<capture>");
  bad = MakeCapture();
  bad.truth.pop_back();
  ExpectInputError([&] { SaveCapture(bad, dir.string(), so); }, "truth", "<capture>");
  bad = MakeCapture();
  bad.scans[1].tilt_rad = 2.0;
  ExpectInputError([&] { SaveCapture(bad, dir.string(), so); }, "scans[1].tilt_rad", "<capture>");
  bad = MakeCapture();
  bad.scans[0].points.conservativeResize(3, 47);
  ExpectInputError([&] { SaveCapture(bad, dir.string(), so); }, "scans[0].points", "<capture>");
  EXPECT_EQ(Snapshot(dir), before);
  // Nothing but the capture is left beside it (no temporary directories).
  int entries = 0;
  for ([[maybe_unused]] const auto& e : fs::directory_iterator(root)) ++entries;
  EXPECT_EQ(entries, 1);
}

TEST(SaveCaptureSafety, OverwriteReplacesCompletely) {
  const fs::path root = TestDir();
  const fs::path dir = root / "cap";
  SaveCapture(MakeCapture(), dir.string());
  WriteText(dir / "stale.txt", "old");
  Capture one = MakeCapture();
  one.scans.resize(1);
  one.truth.clear();
  SaveOptions so;
  so.overwrite = true;
  SaveCapture(one, dir.string(), so);
  EXPECT_FALSE(fs::exists(dir / "stale.txt"));
  EXPECT_FALSE(fs::exists(dir / "scan_001.pcd"));
  EXPECT_EQ(LoadCapture(dir.string()).scans.size(), 1u);
  int entries = 0;
  for ([[maybe_unused]] const auto& e : fs::directory_iterator(root)) ++entries;
  EXPECT_EQ(entries, 1);
}

TEST(SaveCaptureSafety, NeverReplacesANonCaptureDirectory) {
  const fs::path dir = TestDir() / "photos";
  fs::create_directories(dir);
  WriteText(dir / "holiday.jpg", "precious");
  SaveOptions so;
  so.overwrite = true;
  ExpectInputError([&] { SaveCapture(MakeCapture(), dir.string(), so); }, "<dir>", "photos");
  EXPECT_EQ(ReadBytes(dir / "holiday.jpg"), "precious");
}

// ---- rejection of malformed captures --------------------------------------------------------

// A valid two-scan capture written by hand, which each test below breaks in one way.
const char* kManifest = R"(format: mirrorcal-capture
version: 1
cell: c
units: m
frame: tilted_sensor
scans:
  - cloud: scan_000.pcd
    tilt_deg: 0
    timestamp: 1633046400.5
    sensor_id: main
    width: 8
    height: 6
    robots:
      - id: r1
        joints_deg: [0, 10, 20]
  - cloud: sub/scan_001.pcd
    tilt_deg: 30
    timestamp: 1633046401.5
    width: 8
    height: 6
)";

class BadCapture : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = TestDir();
    fs::create_directories(dir_ / "sub");
    WritePcdBinary((dir_ / "scan_000.pcd").string(), Grid(8, 6, 7), 8, 6);
    WritePcdBinary((dir_ / "sub/scan_001.pcd").string(), Grid(8, 6, 0), 8, 6);
    WriteManifest(kManifest);
    ASSERT_EQ(LoadCapture(dir_.string()).scans.size(), 2u);  // the baseline is valid
  }
  void WriteManifest(const std::string& text) { WriteText(dir_ / "capture.yaml", text); }
  // Writes the baseline manifest with the first occurrence of `from` replaced by `to`.
  void Edit(const std::string& from, const std::string& to) {
    std::string m = kManifest;
    const auto pos = m.find(from);
    ASSERT_NE(pos, std::string::npos) << from;
    m.replace(pos, from.size(), to);
    WriteManifest(m);
  }
  void ExpectLoadError(const std::string& field, const std::string& source_part = "capture.yaml",
                       const LoadOptions& lo = {}) {
    ExpectInputError([&] { LoadCapture(dir_.string(), lo); }, field, source_part);
  }
  fs::path dir_;
};

TEST_F(BadCapture, MissingManifest) {
  fs::remove(dir_ / "capture.yaml");
  ExpectLoadError("<file>");
  ExpectInputError([&] { HashCapture(dir_.string()); }, "<file>", "capture.yaml");
}

TEST_F(BadCapture, YamlSyntaxError) {
  WriteManifest("format: [unclosed\n");
  ExpectLoadError("<yaml>");
}

TEST_F(BadCapture, MissingCloudFile) {
  fs::remove(dir_ / "sub/scan_001.pcd");
  ExpectLoadError("scans[1].cloud");
  ExpectInputError([&] { HashCapture(dir_.string()); }, "scans[1].cloud", "capture.yaml");
}

TEST_F(BadCapture, UnknownFormatOrVersion) {
  Edit("format: mirrorcal-capture", "format: other-capture");
  ExpectLoadError("format");
  Edit("version: 1", "version: 2");
  ExpectLoadError("version");
  Edit("version: 1", "version: one");
  ExpectLoadError("version");
}

TEST_F(BadCapture, MissingRequiredFields) {
  Edit("units: m\n", "");
  ExpectLoadError("units");
  Edit("frame: tilted_sensor\n", "");
  ExpectLoadError("frame");
  Edit("cell: c\n", "");
  ExpectLoadError("cell");
  Edit("    tilt_deg: 30\n", "");
  ExpectLoadError("scans[1].tilt_deg");
  Edit("    timestamp: 1633046400.5\n", "");
  ExpectLoadError("scans[0].timestamp");
  Edit("    width: 8\n", "");
  ExpectLoadError("scans[0].width");
  Edit("  - cloud: scan_000.pcd\n    tilt_deg: 0\n", "  - tilt_deg: 0\n");
  ExpectLoadError("scans[0].cloud");
  Edit("        joints_deg: [0, 10, 20]\n", "");
  ExpectLoadError("scans[0].robots[0].joints_deg");
  WriteManifest(
      "format: mirrorcal-capture\nversion: 1\ncell: c\nunits: m\nframe: tilted_sensor\n"
      "scans: []\n");
  ExpectLoadError("scans");
}

TEST_F(BadCapture, WrongTypes) {
  Edit("tilt_deg: 30", "tilt_deg: thirty");
  ExpectLoadError("scans[1].tilt_deg");
  Edit("tilt_deg: 30", "tilt_deg: [30]");
  ExpectLoadError("scans[1].tilt_deg");
  Edit("    width: 8\n    height: 6\n    robots", "    width: 8.5\n    height: 6\n    robots");
  ExpectLoadError("scans[0].width");
  Edit("joints_deg: [0, 10, 20]", "joints_deg: [0, ten, 20]");
  ExpectLoadError("scans[0].robots[0].joints_deg[1]");
  Edit("joints_deg: [0, 10, 20]", "joints_deg: 10");
  ExpectLoadError("scans[0].robots[0].joints_deg");
  Edit("    robots:\n      - id: r1\n        joints_deg: [0, 10, 20]\n", "    robots: r1\n");
  ExpectLoadError("scans[0].robots");
  Edit("cloud: scan_000.pcd", "cloud: {a: 1}");
  ExpectLoadError("scans[0].cloud");
  Edit("scans:\n", "scans: 3\nx_unused:\n");
  ExpectLoadError("scans");
}

TEST_F(BadCapture, UnknownKeysAreRejectedButXPrefixAllowed) {
  Edit("tilt_deg: 30", "tilt: 30");
  ExpectLoadError("scans[1].tilt");
  Edit("cell: c\n", "cell: c\nunit: m\n");
  ExpectLoadError("unit");
  Edit("cell: c\n", "cell: c\nx_operator: alice\n");
  EXPECT_EQ(LoadCapture(dir_.string()).scans.size(), 2u);
}

TEST_F(BadCapture, NonFiniteManifestNumbers) {
  Edit("tilt_deg: 30", "tilt_deg: .nan");
  ExpectLoadError("scans[1].tilt_deg");
  Edit("timestamp: 1633046401.5", "timestamp: .inf");
  ExpectLoadError("scans[1].timestamp");
  Edit("joints_deg: [0, 10, 20]", "joints_deg: [0, -.inf, 20]");
  ExpectLoadError("scans[0].robots[0].joints_deg[1]");
}

TEST_F(BadCapture, TiltOutOfRange) {
  Edit("tilt_deg: 30", "tilt_deg: 95");
  ExpectLoadError("scans[1].tilt_deg");
  Edit("tilt_deg: 30", "tilt_deg: -90.5");
  ExpectLoadError("scans[1].tilt_deg");
  Edit("tilt_deg: 30", "tilt_deg: -90");
  EXPECT_NEAR(LoadCapture(dir_.string()).scans[1].tilt_rad, -kPi / 2, 1e-15);
}

TEST_F(BadCapture, WrongUnitsOrFrame) {
  Edit("units: m", "units: mm");
  ExpectLoadError("units");
  Edit("frame: tilted_sensor", "frame: base");
  ExpectLoadError("frame");
}

TEST_F(BadCapture, MillimetreCloudFlaggedByMedianRange) {
  WritePcdBinary((dir_ / "sub/scan_001.pcd").string(), Grid(8, 6, 0) * 1000.0, 8, 6);
  try {
    LoadCapture(dir_.string());
    ADD_FAILURE() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_EQ(e.field(), "points");
    EXPECT_NE(e.source().find("scan_001.pcd"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("millimetres"), std::string::npos) << e.what();
  }
  LoadOptions lo;
  lo.max_median_range_m = 0.0;  // disabled
  EXPECT_EQ(LoadCapture(dir_.string(), lo).scans.size(), 2u);
}

TEST_F(BadCapture, DuplicateOrEscapingCloudPaths) {
  Edit("cloud: sub/scan_001.pcd", "cloud: scan_000.pcd");
  ExpectLoadError("scans[1].cloud");
  Edit("cloud: sub/scan_001.pcd", "cloud: ./sub/../scan_000.pcd");
  ExpectLoadError("scans[1].cloud");
  Edit("cloud: sub/scan_001.pcd", "cloud: ../elsewhere.pcd");
  ExpectLoadError("scans[1].cloud");
  Edit("cloud: sub/scan_001.pcd", "cloud: /tmp/scan_001.pcd");
  ExpectLoadError("scans[1].cloud");
  Edit("    width: 8\n    height: 6\n    robots",
       "    truth: scan_000.pcd\n    width: 8\n    height: 6\n    robots");
  ExpectLoadError("scans[0].truth");
}

TEST_F(BadCapture, DuplicateRobotId) {
  Edit("        joints_deg: [0, 10, 20]\n",
       "        joints_deg: [0, 10, 20]\n      - id: r1\n        joints_deg: []\n");
  ExpectLoadError("scans[0].robots[1].id");
}

TEST_F(BadCapture, ManifestSizeDisagreesWithCloudHeader) {
  Edit("    width: 8\n    height: 6\n    robots", "    width: 6\n    height: 8\n    robots");
  ExpectLoadError("scans[0].width");
  WritePcdBinary((dir_ / "scan_000.pcd").string(), Grid(8, 6, 7).leftCols(40), 8, 5);
  WriteManifest(kManifest);
  ExpectLoadError("scans[0].height");
}

TEST_F(BadCapture, NonFinitePoints) {
  Points3 P = Grid(8, 6, 7);
  P(2, 10) = kInf;  // +-inf is never a valid return, even in organised clouds
  WritePcdBinary((dir_ / "scan_000.pcd").string(), P, 8, 6);
  ExpectLoadError("points", "scan_000.pcd");
  // NaN in an unorganised cloud: dropped and counted by default, an error on request.
  Points3 U = Grid(48, 1, 0);
  U(0, 7) = kNaN;
  U.col(20).setConstant(kNaN);
  WritePcdBinary((dir_ / "scan_000.pcd").string(), U, 48, 1);
  Edit("    width: 8\n    height: 6\n    robots", "    width: 48\n    height: 1\n    robots");
  const Capture c = LoadCapture(dir_.string());
  EXPECT_EQ(c.scans[0].nan_points_dropped, 2u);
  EXPECT_EQ(c.scans[0].width, 46);
  EXPECT_EQ(c.scans[0].height, 1);
  ASSERT_EQ(c.scans[0].points.cols(), 46);
  EXPECT_LT((c.scans[0].points.col(7) - U.col(8)).norm(), 1e-6);    // order kept (float32)
  EXPECT_LT((c.scans[0].points.col(19) - U.col(21)).norm(), 1e-6);
  EXPECT_EQ(c.scans[1].nan_points_dropped, 0u);     // organised: NaN kept
  LoadOptions strict;
  strict.drop_unorganised_nan = false;
  ExpectLoadError("points", "scan_000.pcd", strict);
  // +-inf is not dropped with the NaN: still an error.
  U(1, 30) = kInf;
  WritePcdBinary((dir_ / "scan_000.pcd").string(), U, 48, 1);
  ExpectLoadError("points", "scan_000.pcd");
}

TEST_F(BadCapture, EmptyCloud) {
  Points3 P = Points3::Constant(3, 48, kNaN);
  WritePcdBinary((dir_ / "scan_000.pcd").string(), P, 8, 6);
  ExpectLoadError("points", "scan_000.pcd");
}

TEST_F(BadCapture, TruncatedBinaryCloud) {
  const fs::path p = dir_ / "scan_000.pcd";
  const std::string bytes = ReadBytes(p);
  WriteText(p, bytes.substr(0, bytes.size() - 5));
  ExpectLoadError("DATA", "scan_000.pcd");
  ExpectInputError([&] { ReadCloud(p.string()); }, "DATA", "scan_000.pcd");
  // Header cut before DATA.
  WriteText(p, bytes.substr(0, bytes.find("POINTS")));
  ExpectLoadError("DATA", "scan_000.pcd");
}

TEST_F(BadCapture, PointsDisagreesWithWidthTimesHeight) {
  const fs::path p = dir_ / "scan_000.pcd";
  std::string bytes = ReadBytes(p);
  bytes.replace(bytes.find("POINTS 48"), 9, "POINTS 40");
  WriteText(p, bytes);
  ExpectLoadError("POINTS", "scan_000.pcd");
}

TEST_F(BadCapture, TruthProblems) {
  Edit("    width: 8\n    height: 6\n    robots",
       "    truth: scan_000.truth.pcd\n    width: 8\n    height: 6\n    robots");
  LoadOptions lo;
  lo.load_truth = true;
  // Not read unless asked: a missing truth file does not matter by default.
  EXPECT_EQ(LoadCapture(dir_.string()).scans.size(), 2u);
  ExpectLoadError("scans[0].truth", "capture.yaml", lo);
  ScanTruth t;
  t.label.assign(40, 0);
  t.via_mirror.assign(40, 0);
  t.mirror_index.assign(40, -1);
  WriteTruth((dir_ / "scan_000.truth.pcd").string(), t, 8, 5);
  ExpectLoadError("scans[0].truth", "capture.yaml", lo);  // wrong size
  t.label.assign(48, 0);
  t.via_mirror.assign(48, 0);
  t.mirror_index.assign(48, -1);
  t.via_mirror[3] = 2;
  WriteTruth((dir_ / "scan_000.truth.pcd").string(), t, 8, 6);
  ExpectLoadError("via_mirror", "scan_000.truth.pcd", lo);
}

// ---- rejection of malformed cloud files -----------------------------------------------------

TEST(BadCloud, PcdHeaderProblems) {
  const fs::path d = TestDir();
  const std::string base =
      "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 1\nHEIGHT 1\n"
      "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 1\nDATA ascii\n1 2 3\n";
  auto check = [&](const std::string& from, const std::string& to, const std::string& field) {
    std::string s = base;
    s.replace(s.find(from), from.size(), to);
    WriteText(d / "c.pcd", s);
    ExpectInputError([&] { ReadCloud((d / "c.pcd").string()); }, field, "c.pcd");
  };
  WriteText(d / "c.pcd", base);
  EXPECT_EQ(ReadCloud((d / "c.pcd").string()).col(0), Vec3(1, 2, 3));
  check("DATA ascii", "DATA binary_compressed", "DATA");
  check("VIEWPOINT 0 0 0 1 0 0 0", "VIEWPOINT 1 0 0 1 0 0 0", "VIEWPOINT");
  check("FIELDS x y z", "FIELDS x y w", "FIELDS");
  check("TYPE F F F", "TYPE F F I", "TYPE");
  check("SIZE 4 4 4", "SIZE 4 4 2", "TYPE");
  check("SIZE 4 4 4", "SIZE 4 4", "SIZE");
  check("COUNT 1 1 1", "COUNT 1 1 2", "COUNT");
  check("WIDTH 1", "WIDTH -1", "WIDTH");
  check("HEIGHT 1\n", "", "HEIGHT");
  check("VERSION 0.7", "VERSION 0.5", "VERSION");
  check("VERSION 0.7", "VERSION 0.7\nCOLOUR red", "header");
  check("1 2 3\n", "1 2\n", "DATA");
  check("1 2 3\n", "1 2 abc\n", "DATA");
}

TEST(BadCloud, PlyProblems) {
  const fs::path d = TestDir();
  const std::string base =
      "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
      "property float z\nend_header\n1 2 3\n";
  auto check = [&](const std::string& from, const std::string& to, const std::string& field) {
    std::string s = base;
    s.replace(s.find(from), from.size(), to);
    WriteText(d / "c.ply", s);
    ExpectInputError([&] { ReadCloud((d / "c.ply").string()); }, field, "c.ply");
  };
  WriteText(d / "c.ply", base);
  EXPECT_EQ(ReadCloud((d / "c.ply").string()).col(0), Vec3(1, 2, 3));
  check("format ascii 1.0", "format binary_middle_endian 1.0", "format");
  check("property float z", "property int z", "property");
  check("property float z", "property float w", "property");
  check("element vertex 1", "element vertex 2", "vertex");  // truncated ascii
  check("end_header\n", "", "header");  // the data line is then read as a header line
  check("end_header\n1 2 3\n", "", "end_header");
  check("ply\n", "plx\n", "ply");
  check("element vertex 1\n", "element face 0\nproperty uchar a\nelement vertex 1\n", "element");
  // Truncated binary.
  std::string bin =
      "ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\n"
      "property float y\nproperty float z\nend_header\n";
  bin.append(30, '\0');
  WriteText(d / "b.ply", bin);
  ExpectInputError([&] { ReadCloud((d / "b.ply").string()); }, "vertex", "b.ply");
}

TEST(BadCloud, PlyInCaptureTakesManifestOrganisation) {
  const fs::path d = TestDir();
  std::ostringstream ply;
  ply << "ply\nformat ascii 1.0\nelement vertex 6\nproperty float x\nproperty float y\n"
         "property float z\nend_header\n";
  for (int i = 0; i < 6; ++i) ply << (i == 4 ? "nan nan nan" : "0.1 0.2 1.5") << "\n";
  WriteText(d / "s.ply", ply.str());
  const std::string manifest =
      "format: mirrorcal-capture\nversion: 1\ncell: c\nunits: m\nframe: tilted_sensor\n"
      "scans:\n  - cloud: s.ply\n    tilt_deg: 10\n    timestamp: 5\n    width: 3\n    height: 2\n";
  WriteText(d / "capture.yaml", manifest);
  const Capture c = LoadCapture(d.string());
  EXPECT_EQ(c.scans[0].width, 3);
  EXPECT_EQ(c.scans[0].height, 2);
  EXPECT_EQ(c.scans[0].CountValid(), 5u);
  EXPECT_TRUE(c.scans[0].robots.empty());
  EXPECT_EQ(c.scans[0].sensor_id, "main");
  WriteText(d / "capture.yaml", std::regex_replace(manifest, std::regex("width: 3"), "width: 4"));
  ExpectInputError([&] { LoadCapture(d.string()); }, "scans[0].width", "capture.yaml");
  // The same cloud declared unorganised: its NaN point is dropped (or refused when asked).
  WriteText(d / "capture.yaml", std::regex_replace(manifest, std::regex("width: 3\n    height: 2"),
                                                   "width: 6\n    height: 1"));
  const Capture u = LoadCapture(d.string());
  EXPECT_EQ(u.scans[0].width, 5);
  EXPECT_EQ(u.scans[0].nan_points_dropped, 1u);
  LoadOptions strict;
  strict.drop_unorganised_nan = false;
  ExpectInputError([&] { LoadCapture(d.string(), strict); }, "points", "s.ply");
}

TEST(BadCloud, UnknownExtensionAndMissingFile) {
  const fs::path d = TestDir();
  WriteText(d / "c.xyz", "1 2 3\n");
  ExpectInputError([&] { ReadCloud((d / "c.xyz").string()); }, "<file>", "c.xyz");
  ExpectInputError([&] { ReadCloud((d / "none.pcd").string()); }, "<file>", "none.pcd");
}

// ---- decoding paths and size checks ---------------------------------------------------------

// Binary PCD of `P` with the fields given (x y z among others, any order and float size), each
// non-xyz field filled with a marker; every layout must decode to the same points.
std::string LayoutPcd(const Points3& P, const std::vector<std::pair<std::string, int>>& fields) {
  std::string names, sizes, types;
  for (const auto& [name, size] : fields) {
    names += (names.empty() ? "" : " ") + name;
    sizes += (sizes.empty() ? "" : " ") + std::to_string(size);
    types += std::string(types.empty() ? "" : " ") + (name.size() == 1 ? "F" : "U");
  }
  std::string bytes = "VERSION 0.7\nFIELDS " + names + "\nSIZE " + sizes + "\nTYPE " + types +
                      "\nWIDTH " + std::to_string(P.cols()) + "\nHEIGHT 1\nDATA binary\n";
  for (Eigen::Index i = 0; i < P.cols(); ++i) {
    for (const auto& [name, size] : fields) {
      const int k = name == "x" ? 0 : name == "y" ? 1 : name == "z" ? 2 : -1;
      char buf[8] = {};
      if (k < 0) {
        std::memset(buf, 0x5a, sizeof(buf));
      } else if (size == 4) {
        const float f = static_cast<float>(P(k, i));
        std::memcpy(buf, &f, 4);
      } else {
        std::memcpy(buf, &P(k, i), 8);
      }
      bytes.append(buf, static_cast<std::size_t>(size));
    }
  }
  return bytes;
}

TEST(CloudIo, EveryBinaryLayoutDecodesTheSamePoints) {
  const fs::path d = TestDir();
  Points3 P = Grid(300, 1, 0);         // more than one read chunk for the wider layouts
  P = P.cast<float>().cast<double>();  // exactly representable in float32
  const std::vector<std::vector<std::pair<std::string, int>>> layouts = {
      {{"x", 4}, {"y", 4}, {"z", 4}},                           // packed float32
      {{"x", 8}, {"y", 8}, {"z", 8}},                           // packed float64
      {{"x", 4}, {"y", 4}, {"z", 4}, {"rgb", 4}},               // float32 + padding
      {{"id", 2}, {"x", 8}, {"y", 8}, {"z", 8}, {"flags", 1}},  // float64 inside a record
      {{"z", 4}, {"y", 4}, {"x", 4}},                           // reversed: per-field path
      {{"x", 4}, {"y", 8}, {"z", 4}},                           // mixed precision
  };
  for (std::size_t l = 0; l < layouts.size(); ++l) {
    const fs::path p = d / ("layout" + std::to_string(l) + ".pcd");
    WriteText(p, LayoutPcd(P, layouts[l]));
    int w = 0, h = 0;
    const Points3 Q = ReadCloud(p.string(), &w, &h);
    EXPECT_EQ(w, 300) << "layout " << l;
    EXPECT_EQ(h, 1) << "layout " << l;
    ExpectSamePoints(P, Q, 0.0);
  }
}

TEST(BadCloud, SizesTheFileCannotHoldAreRefusedBeforeAllocating) {
  // Each header promises far more data (tens of gigabytes decoded) than the file holds; the
  // reader must refuse from the file size alone, naming the data field.
  const fs::path d = TestDir();
  const std::string pcd_bin =
      "VERSION 0.7\nFIELDS x y z\nSIZE 8 8 8\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2000000000\n"
      "HEIGHT 1\nDATA binary\n" +
      std::string(48, '\0');
  WriteText(d / "bin.pcd", pcd_bin);
  ExpectInputError([&] { ReadCloud((d / "bin.pcd").string()); }, "DATA", "bin.pcd");
  const std::string pcd_ascii =
      "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 50000\nHEIGHT 40000\n"
      "DATA ascii\n1 2 3\n";
  WriteText(d / "ascii.pcd", pcd_ascii);
  ExpectInputError([&] { ReadCloud((d / "ascii.pcd").string()); }, "DATA", "ascii.pcd");
  const std::string truth =
      "VERSION 0.7\nFIELDS label via_mirror mirror_index\nSIZE 4 1 2\nTYPE I U I\n"
      "COUNT 1 1 1\nWIDTH 1000000000\nHEIGHT 2\nDATA binary\n" +
      std::string(70, '\0');
  WriteText(d / "t.truth.pcd", truth);
  ExpectInputError([&] { ReadTruth((d / "t.truth.pcd").string()); }, "DATA", "t.truth.pcd");
  const std::string ply =
      "ply\nformat binary_little_endian 1.0\nelement vertex 2147483647\nproperty double x\n"
      "property double y\nproperty double z\nend_header\n" +
      std::string(100, '\0');
  WriteText(d / "v.ply", ply);
  ExpectInputError([&] { ReadCloud((d / "v.ply").string()); }, "vertex", "v.ply");
  // A COUNT beyond int is refused (it used to wrap around to a small count).
  const std::string count =
      "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 4294967297\nWIDTH 1\n"
      "HEIGHT 1\nDATA ascii\n1 2 3\n";
  WriteText(d / "count.pcd", count);
  ExpectInputError([&] { ReadCloud((d / "count.pcd").string()); }, "COUNT", "count.pcd");
}

TEST_F(BadCapture, MedianRangeLimitIsInclusiveToTheLastBit) {
  // 48 points at 1.5 m (36 on the axes, exactly; 12 at (0, 0.9, 1.2), within rounding): the
  // median is exactly 1.5 m, which passes a 1.5 m limit and fails the next smaller double.
  Points3 P(3, 48);
  for (Eigen::Index i = 0; i < P.cols(); ++i) {
    const double s = i % 2 ? 1.5 : -1.5;
    switch (i % 4) {
      case 0:
        P.col(i) = Vec3(s, 0, 0);
        break;
      case 1:
        P.col(i) = Vec3(0, s, 0);
        break;
      case 2:
        P.col(i) = Vec3(0, 0.9, s * 0.8);
        break;
      default:
        P.col(i) = Vec3(0, 0, s);
    }
  }
  WritePcdBinary((dir_ / "scan_000.pcd").string(), P, 8, 6, PcdPrecision::kFloat64);
  WritePcdBinary((dir_ / "sub/scan_001.pcd").string(), P, 8, 6, PcdPrecision::kFloat64);
  LoadOptions lo;
  lo.max_median_range_m = 1.5;
  EXPECT_EQ(LoadCapture(dir_.string(), lo).scans.size(), 2u);
  lo.max_median_range_m = std::nextafter(1.5, 0.0);
  ExpectLoadError("points", "scan_000.pcd", lo);
  lo.max_median_range_m = 1e-310;  // subnormal limit: decided on the norms themselves
  ExpectLoadError("points", "scan_000.pcd", lo);
}

TEST(SampleCapture, HashIsFnv1aOfTheDocumentedByteSequence) {
  // docs/formats.md: FNV-1a 64 over the manifest's bytes, then per scan the cloud's relative path
  // and its bytes, each preceded by its length as a little-endian uint64. Calibration files
  // record this value, so it must not change.
  std::uint64_t h = 14695981039346656037ull;
  auto update = [&h](const std::string& bytes) {
    for (const char c : bytes) {
      h ^= static_cast<unsigned char>(c);
      h *= 1099511628211ull;
    }
  };
  auto length = [](std::size_t n) {
    std::string le(8, '\0');
    for (int i = 0; i < 8; ++i)
      le[i] = static_cast<char>((static_cast<std::uint64_t>(n) >> (8 * i)) & 0xff);
    return le;
  };
  update(ReadBytes(fs::path(kSample) / "capture.yaml"));
  for (const std::string cloud : {"scan_000.pcd", "scan_001.pcd", "scan_002.ply"}) {
    const std::string bytes = ReadBytes(fs::path(kSample) / cloud);
    update(length(cloud.size()) + cloud + length(bytes.size()));
    update(bytes);
  }
  char expected[32];
  std::snprintf(expected, sizeof(expected), "fnv1a64:%016llx", static_cast<unsigned long long>(h));
  EXPECT_EQ(HashCapture(kSample), expected);
}

TEST(Options, ValidateRejectsNaN) {
  EXPECT_EQ(LoadOptions{}.Validate(), "");
  EXPECT_EQ(SaveOptions{}.Validate(), "");
  LoadOptions lo;
  lo.max_median_range_m = kNaN;
  EXPECT_EQ(lo.Validate().rfind("max_median_range_m: ", 0), 0u) << lo.Validate();
  const fs::path dir = TestDir() / "cap";
  ExpectInputError([&] { LoadCapture(dir.string(), lo); }, "max_median_range_m", "<options>");
  SaveOptions so;
  so.max_median_range_m = kNaN;
  EXPECT_EQ(so.Validate().rfind("max_median_range_m: ", 0), 0u) << so.Validate();
  ExpectInputError([&] { SaveCapture(Capture{}, dir.string(), so); }, "max_median_range_m",
                   "<options>");
}

}  // namespace
}  // namespace mirrorcal::datasets
