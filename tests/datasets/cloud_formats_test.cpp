// Clouds written by the tools users have: PCL's PCD writers (ascii, binary, binary_compressed)
// and PLY writers, Open3D's writers (through a python script; skipped with a message when
// `import open3d` fails), big-endian PLY, and the named errors of a corrupt binary_compressed
// file. Every cloud is compared with the points it was written from.
#include <gtest/gtest.h>
#include <pcl/io/pcd_io.h>
#include <pcl/io/ply_io.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <sys/wait.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <sstream>
#include <string>

#include "mirrorcal/datasets/capture_io.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "../test_dirs.hpp"

namespace mirrorcal::datasets {
namespace {

namespace fs = std::filesystem;
constexpr float kNaNf = std::numeric_limits<float>::quiet_NaN();

fs::path TestDir() { return test::CurrentTestDir("cloud_formats"); }

std::string ReadBytes(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

void WriteBytes(const fs::path& p, const std::string& s) {
  std::ofstream out(p, std::ios::binary);
  out << s;
  ASSERT_TRUE(out.good()) << p;
}

void ExpectInputError(const std::function<void()>& fn, const std::string& field,
                      const std::string& source_part) {
  try {
    fn();
    ADD_FAILURE() << "expected InputError for field '" << field << "'";
  } catch (const InputError& e) {
    EXPECT_EQ(e.field(), field) << e.what();
    EXPECT_NE(e.source().find(source_part), std::string::npos) << e.what();
  }
}

// An organised w x h cloud of a tilted plane about 1.5 m away, NaN at every 7th pixel.
pcl::PointCloud<pcl::PointXYZ> OrganisedCloud(int w, int h) {
  pcl::PointCloud<pcl::PointXYZ> c(w, h);
  for (int r = 0; r < h; ++r) {
    for (int col = 0; col < w; ++col) {
      const int i = r * w + col;
      pcl::PointXYZ& p = c.at(col, r);
      if (i % 7 == 3) {
        p.x = p.y = p.z = kNaNf;
      } else {
        p.x = 0.01f * static_cast<float>(col) - 0.3f;
        p.y = 0.013f * static_cast<float>(r) - 0.2f;
        p.z = 1.5f + 0.001f * static_cast<float>(i % 11);
      }
    }
  }
  c.is_dense = false;
  return c;
}

// ReadCloud's points against the float cloud: exactly (float -> double is exact), NaN where NaN.
template <typename PointT>
void ExpectSamePoints(const pcl::PointCloud<PointT>& c, const Points3& P, const std::string& what) {
  ASSERT_EQ(P.cols(), static_cast<Eigen::Index>(c.size())) << what;
  int mismatches = 0;
  for (std::size_t i = 0; i < c.size(); ++i) {
    const float v[3] = {c[i].x, c[i].y, c[i].z};
    for (int k = 0; k < 3; ++k) {
      const double got = P(k, static_cast<Eigen::Index>(i));
      const bool same = std::isnan(v[k]) ? std::isnan(got) : got == static_cast<double>(v[k]);
      mismatches += same ? 0 : 1;
    }
  }
  EXPECT_EQ(mismatches, 0) << what;
}

TEST(PclFiles, EveryPcdEncodingReadsBackExactly) {
  const fs::path d = TestDir();
  const pcl::PointCloud<pcl::PointXYZ> c = OrganisedCloud(40, 24);
  ASSERT_EQ(pcl::io::savePCDFileASCII((d / "ascii.pcd").string(), c), 0);
  ASSERT_EQ(pcl::io::savePCDFileBinary((d / "binary.pcd").string(), c), 0);
  ASSERT_EQ(pcl::io::savePCDFileBinaryCompressed((d / "compressed.pcd").string(), c), 0);
  ASSERT_NE(ReadBytes(d / "compressed.pcd").find("DATA binary_compressed"), std::string::npos);
  for (const char* name : {"binary.pcd", "compressed.pcd"}) {
    int w = 0, h = 0;
    const Points3 P = ReadCloud((d / name).string(), &w, &h);
    EXPECT_EQ(w, 40);
    EXPECT_EQ(h, 24);
    ExpectSamePoints(c, P, name);
  }
  // PCL's ascii writer prints 8 significant digits: equal to float precision.
  const Points3 A = ReadCloud((d / "ascii.pcd").string());
  ASSERT_EQ(A.cols(), 40 * 24);
  double worst = 0.0;
  for (Eigen::Index i = 0; i < A.cols(); ++i) {
    if (std::isnan(c[i].x)) {
      EXPECT_TRUE(A.col(i).hasNaN()) << i;
      continue;
    }
    worst = std::max(worst, (A.col(i) - Vec3(c[i].x, c[i].y, c[i].z)).cwiseAbs().maxCoeff());
  }
  EXPECT_LT(worst, 1e-7);
}

TEST(PclFiles, CompressedWithExtraFieldsAndPaddingReadsBack) {
  // PointXYZRGBNormal has padding ("_") fields, packed rgb and normals around x y z; in the
  // field-major compressed layout every field has its own block.
  const fs::path d = TestDir();
  pcl::PointCloud<pcl::PointXYZRGBNormal> c;
  for (int i = 0; i < 333; ++i) {
    pcl::PointXYZRGBNormal p;
    p.x = 0.002f * static_cast<float>(i) - 0.3f;
    p.y = 0.25f - 0.001f * static_cast<float>(i);
    p.z = 1.1f + 0.0005f * static_cast<float>(i);
    p.r = static_cast<std::uint8_t>(i);
    p.g = 7;
    p.b = 200;
    p.normal_x = 0.0f;
    p.normal_y = 0.0f;
    p.normal_z = -1.0f;
    p.curvature = 0.5f;
    c.push_back(p);
  }
  ASSERT_EQ(pcl::io::savePCDFileBinaryCompressed((d / "rgbn.pcd").string(), c), 0);
  int w = 0, h = 0;
  const Points3 P = ReadCloud((d / "rgbn.pcd").string(), &w, &h);
  EXPECT_EQ(w, 333);
  EXPECT_EQ(h, 1);
  ExpectSamePoints(c, P, "rgbn.pcd");
}

TEST(PclFiles, PlyAsciiAndBinaryReadBack) {
  const fs::path d = TestDir();
  pcl::PointCloud<pcl::PointXYZ> c;
  for (const auto& p : OrganisedCloud(20, 10))
    if (std::isfinite(p.x)) c.push_back(p);
  ASSERT_EQ(pcl::io::savePLYFileBinary((d / "binary.ply").string(), c), 0);
  ASSERT_EQ(pcl::io::savePLYFileASCII((d / "ascii.ply").string(), c), 0);
  ExpectSamePoints(c, ReadCloud((d / "binary.ply").string()), "binary.ply");
  const Points3 A = ReadCloud((d / "ascii.ply").string());
  ASSERT_EQ(A.cols(), static_cast<Eigen::Index>(c.size()));
  for (Eigen::Index i = 0; i < A.cols(); ++i)
    EXPECT_LT((A.col(i) - Vec3(c[i].x, c[i].y, c[i].z)).cwiseAbs().maxCoeff(), 1e-6) << i;
}

// ---- big-endian PLY ---------------------------------------------------------------------------

template <typename T>
void Put(std::string* out, T v, bool big_endian) {
  char b[sizeof(T)];
  std::memcpy(b, &v, sizeof(T));
  if (big_endian) std::reverse(b, b + sizeof(T));
  out->append(b, sizeof(T));
}

// A binary PLY with `uchar intensity`, x y z of type T, `short tag` and a trailing face element.
template <typename T>
std::string BinaryPly(const std::vector<Vec3>& pts, bool big_endian) {
  const char* type = sizeof(T) == 4 ? "float" : "double";
  std::string s = std::string("ply\nformat ") +
                  (big_endian ? "binary_big_endian" : "binary_little_endian") +
                  " 1.0\ncomment written by cloud_formats_test\nelement vertex " +
                  std::to_string(pts.size()) + "\nproperty uchar intensity\nproperty " + type +
                  " x\nproperty " + type + " y\nproperty " + type +
                  " z\nproperty short tag\nelement face 0\nproperty list uchar int "
                  "vertex_indices\nend_header\n";
  for (std::size_t i = 0; i < pts.size(); ++i) {
    Put<std::uint8_t>(&s, static_cast<std::uint8_t>(i), big_endian);
    for (int k = 0; k < 3; ++k) Put<T>(&s, static_cast<T>(pts[i][k]), big_endian);
    Put<std::int16_t>(&s, static_cast<std::int16_t>(-static_cast<int>(i)), big_endian);
  }
  return s;
}

TEST(BigEndianPly, ReadsAsTheLittleEndianTwin) {
  const fs::path d = TestDir();
  std::vector<Vec3> pts;
  for (int i = 0; i < 1000; ++i)  // more than one decoding chunk is not needed: every path is
    pts.emplace_back(0.001 * i - 0.4, std::sin(0.01 * i), 1.0 + 1e-4 * i);  // per record
  pts[17] = Vec3::Constant(std::numeric_limits<double>::quiet_NaN());
  for (const bool f64 : {false, true}) {
    const std::string le = f64 ? BinaryPly<double>(pts, false) : BinaryPly<float>(pts, false);
    const std::string be = f64 ? BinaryPly<double>(pts, true) : BinaryPly<float>(pts, true);
    WriteBytes(d / "le.ply", le);
    WriteBytes(d / "be.ply", be);
    const Points3 L = ReadCloud((d / "le.ply").string());
    const Points3 B = ReadCloud((d / "be.ply").string());
    ASSERT_EQ(B.cols(), 1000);
    for (Eigen::Index i = 0; i < B.cols(); ++i) {
      if (i == 17) {
        EXPECT_TRUE(B.col(i).array().isNaN().all());
        continue;
      }
      EXPECT_EQ(B.col(i), L.col(i)) << "f64 " << f64 << " point " << i;
      const double tol = f64 ? 0.0 : 1e-7;
      EXPECT_LE((B.col(i) - pts[i]).cwiseAbs().maxCoeff(), tol) << i;
    }
  }
  // x y z as the only properties (the f64 path that reads the file's bytes as the matrix).
  std::string s = "ply\nformat binary_big_endian 1.0\nelement vertex 2\nproperty double x\n"
                  "property double y\nproperty double z\nend_header\n";
  for (double v : {1.0, -2.5, 3.25, 0.125, 7.0, -0.0625}) Put<double>(&s, v, true);
  WriteBytes(d / "xyz.ply", s);
  const Points3 X = ReadCloud((d / "xyz.ply").string());
  EXPECT_EQ(X.col(0), Vec3(1.0, -2.5, 3.25));
  EXPECT_EQ(X.col(1), Vec3(0.125, 7.0, -0.0625));
  // No vertex at all (fuzz_ply: the byte swap of zero records once offset a null pointer): an
  // empty cloud or a named error, never undefined behaviour (the asan preset runs UBSan).
  const std::string none = "ply\nformat binary_big_endian 1.0\nelement vertex 0\n"
                           "property double x\nproperty double y\nproperty double z\nend_header\n";
  WriteBytes(d / "none.ply", none);
  try {
    EXPECT_EQ(ReadCloud((d / "none.ply").string()).cols(), 0);
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("none.ply"), std::string::npos) << e.what();
  }
  // Truncated big-endian data is named like little-endian data.
  WriteBytes(d / "cut.ply", s.substr(0, s.size() - 3));
  ExpectInputError([&] { ReadCloud((d / "cut.ply").string()); }, "vertex", "cut.ply");
}

// ---- corrupt binary_compressed ----------------------------------------------------------------

TEST(CompressedPcd, CorruptFilesAreNamedErrorsBeforeAllocation) {
  const fs::path d = TestDir();
  ASSERT_EQ(pcl::io::savePCDFileBinaryCompressed((d / "ok.pcd").string(), OrganisedCloud(40, 24)),
            0);
  const std::string ok = ReadBytes(d / "ok.pcd");
  const std::size_t data = ok.find("DATA binary_compressed\n") + 23;  // the two size words
  std::uint32_t sizes[2];
  std::memcpy(sizes, ok.data() + data, 8);
  ASSERT_EQ(sizes[1], 40u * 24u * 12u);  // PCL's uncompressed size: WIDTH * HEIGHT * 12 bytes
  ASSERT_EQ(ok.size(), data + 8 + sizes[0]);
  auto check = [&](const std::string& bytes, const std::string& what) {
    WriteBytes(d / "bad.pcd", bytes);
    SCOPED_TRACE(what);
    ExpectInputError([&] { ReadCloud((d / "bad.pcd").string()); }, "DATA", "bad.pcd");
  };
  auto with_sizes = [&](std::uint32_t compressed, std::uint32_t uncompressed) {
    std::string s = ok;
    std::memcpy(s.data() + data, &compressed, 4);
    std::memcpy(s.data() + data + 4, &uncompressed, 4);
    return s;
  };
  check(ok.substr(0, ok.size() - 10), "compressed data cut short");
  check(ok.substr(0, data + 5), "size words cut short");
  check(with_sizes(sizes[0], sizes[1] + 12), "uncompressed size disagrees with the header");
  check(with_sizes(0xFFFFFFF0u, sizes[1]), "compressed size beyond the file");
  check(with_sizes(sizes[0] - 1, sizes[1]), "LZF stream one byte short");
  {
    // A header promising 2^28 points (3 GiB uncompressed) from a few bytes: refused by the LZF
    // expansion bound before the 3 GiB buffer is allocated.
    std::string s = ok.substr(0, data);
    const std::string from = "WIDTH 40\nHEIGHT 24\n", to = "WIDTH 268435456\nHEIGHT 1\n";
    s.replace(s.find(from), from.size(), to);
    s.replace(s.find("POINTS 960"), 10, "POINTS 268435456");
    const std::uint32_t sz[2] = {16, 268435456u * 12u};
    s.append(reinterpret_cast<const char*>(sz), 8);
    s.append(16, '\0');
    check(s, "expansion beyond LZF's bound");
  }
  {
    // A back-reference before the start of the output: PCL's decoder refuses it.
    std::string s = ok;
    s[data + 8] = static_cast<char>(0xE0);  // a long back-reference as the first instruction
    s[data + 9] = static_cast<char>(0x10);
    s[data + 10] = static_cast<char>(0xFF);
    check(s, "back-reference before the output");
  }
}

// ---- Open3D -----------------------------------------------------------------------------------

// Point i of open3d_write_clouds.py.
Vec3 OpenThreeDPoint(int i) { return Vec3(0.01 * i - 0.2, 0.5 - 0.003 * i, 1.25 + 0.002 * i); }

TEST(Open3dFiles, EveryFormatOpen3dWritesReadsBack) {
  const fs::path d = TestDir();
  const std::string cmd = std::string(MIRRORCAL_TEST_PYTHON) + " " + MIRRORCAL_SOURCE_DIR +
                          "/tests/datasets/open3d_write_clouds.py " + d.string() + " > " +
                          (d / "log.txt").string() + " 2>&1";
  const int status = std::system(cmd.c_str());
  const int rc = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  if (rc == 77) GTEST_SKIP() << "open3d is not importable by " << MIRRORCAL_TEST_PYTHON
                             << " (apt-get install python3-open3d): " << ReadBytes(d / "log.txt");
  ASSERT_EQ(rc, 0) << ReadBytes(d / "log.txt");
  std::printf("%s", ReadBytes(d / "log.txt").c_str());
  for (const char* name : {"ascii.pcd", "binary.pcd", "binary_compressed.pcd", "ascii.ply",
                           "binary.ply"}) {
    SCOPED_TRACE(name);
    int w = 0, h = 0;
    const Points3 P = ReadCloud((d / name).string(), &w, &h);
    ASSERT_EQ(P.cols(), 64);
    EXPECT_EQ(w, 64);
    EXPECT_EQ(h, 1);
    // PCD holds float32 (Open3D writes F 4), PLY double; ascii prints ~10 significant digits.
    double worst = 0.0;
    for (int i = 0; i < 64; ++i) {
      if (i == 5) {
        EXPECT_TRUE(P.col(i).hasNaN());
        continue;
      }
      worst = std::max(worst, (P.col(i) - OpenThreeDPoint(i)).cwiseAbs().maxCoeff());
    }
    EXPECT_LT(worst, 1e-7);
  }
  // The unorganised compressed cloud in a capture: its NaN point is dropped and counted.
  std::ofstream(d / "capture.yaml")
      << "format: mirrorcal-capture\nversion: 1\ncell: c\nunits: m\nframe: tilted_sensor\n"
         "scans:\n  - cloud: binary_compressed.pcd\n    tilt_deg: 0\n    timestamp: 1\n"
         "    width: 64\n    height: 1\n";
  const Capture c = LoadCapture(d.string());
  EXPECT_EQ(c.scans[0].nan_points_dropped, 1u);
  EXPECT_EQ(c.scans[0].width, 63);
  EXPECT_LT((c.scans[0].points.col(5) - OpenThreeDPoint(6)).norm(), 1e-6);
}

}  // namespace
}  // namespace mirrorcal::datasets
