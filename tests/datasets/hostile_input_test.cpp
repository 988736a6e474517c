// Regression tests for the hostile-input findings of issue 12 and for the inputs the fuzzers
// found (docs/fuzzing.md has the table: finding -> status -> test). Every loader's contract:
// it returns, or throws mirrorcal::InputError naming the file and field; nothing else (no
// crash, no other exception, no hang, no allocation the file's size does not justify).
#include <gtest/gtest.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <sstream>
#include <string>
#include <vector>

#include "mirrorcal/calib/calibration_file.hpp"
#include "mirrorcal/calib/options.hpp"
#include "mirrorcal/calib/sensing_backend.hpp"
#include "mirrorcal/datasets/capture_io.hpp"
#include "mirrorcal/datasets/cell.hpp"
#include "mirrorcal/datasets/file_io.hpp"
#include "mirrorcal/datasets/simulator.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/parallel.hpp"
#include "mirrorcal/solvers/features.hpp"
#include "mirrorcal/solvers/reflection_icp.hpp"
#include "mirrorcal/geometry/limits.hpp"

namespace mirrorcal {
namespace {

namespace fs = std::filesystem;

fs::path FreshDir(const std::string& name) {
  const fs::path dir =
      fs::path(MIRRORCAL_TEST_TMP_DIR) / ("hostile-" + std::to_string(::getpid())) / name;
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

void Put(const fs::path& p, const std::string& bytes) {
  std::ofstream(p, std::ios::binary) << bytes;
}

std::string Slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// The InputError `f` throws (fails the test if it throws nothing or something else).
InputError ErrorOf(const std::function<void()>& f) {
  try {
    f();
  } catch (const InputError& e) {
    return e;
  } catch (const std::exception& e) {
    ADD_FAILURE() << "not an InputError: " << e.what();
    return InputError("?", "?", "?");
  }
  ADD_FAILURE() << "accepted";
  return InputError("?", "?", "?");
}

const std::string kCorpus = std::string(MIRRORCAL_SOURCE_DIR) + "/fuzz/corpus";
const std::string kPcdHeader =
    "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n";

// A small valid capture: one 2 x 2 PCD scan.
fs::path SmallCapture(const std::string& name) {
  const fs::path d = FreshDir(name);
  Put(d / "scan_000.pcd", kPcdHeader + "WIDTH 2\nHEIGHT 2\nDATA ascii\n0 0 1\n0.1 0 1\n0 0.1 1\n0 0 1.1\n");
  Put(d / "capture.yaml",
      "format: mirrorcal-capture\nversion: 1\ncell: c\nunits: m\nframe: tilted_sensor\nscans:\n"
      "  - cloud: scan_000.pcd\n    tilt_deg: 0\n    timestamp: 0\n    width: 2\n    height: 2\n");
  return d;
}

// Runs `body` in a child process whose address space is limited to what it uses now plus
// `extra_mb`; true when the child exits 0. A loader that allocated what a lying header claims
// (gigabytes) would get bad_alloc there instead of refusing the file. Under AddressSanitizer
// (which reserves terabytes of shadow memory) the limit cannot be applied; the body still runs.
bool WithinAddressSpace(long extra_mb, const std::function<bool()>& body) {
  const pid_t pid = ::fork();
  if (pid == 0) {
#if !defined(__SANITIZE_ADDRESS__)
    long pages = 0, dummy = 0;
    if (std::FILE* f = std::fopen("/proc/self/statm", "r")) {
      if (std::fscanf(f, "%ld %ld", &pages, &dummy) != 2) pages = 0;
      std::fclose(f);
    }
    const rlim_t limit = static_cast<rlim_t>(pages) * ::sysconf(_SC_PAGESIZE) +
                         static_cast<rlim_t>(extra_mb) * (1 << 20);
    const rlimit rl{limit, limit};
    ::setrlimit(RLIMIT_AS, &rl);
#endif
    bool ok = false;
    try {
      ok = body();
    } catch (...) {
      ok = false;
    }
    std::_Exit(ok ? 0 : 1);
  }
  int status = 0;
  ::waitpid(pid, &status, 0);
  return WIFEXITED(status) && WEXITSTATUS(status) == 0;
}

// ---- crashes ---------------------------------------------------------------------------------

TEST(HostilePcd, WhitespaceOnlyHeaderLinesAreBlankLines) {
  const fs::path d = FreshDir("ws");
  // "\r\r\n" leaves "\r" after the line reader drops one; "\v" and "\f" are whitespace too.
  Put(d / "a.pcd", "VERSION 0.7\n\r\r\n\v\nFIELDS x y z\n\f\nSIZE 4 4 4\nTYPE F F F\n \t\v\n"
                   "WIDTH 1\nHEIGHT 1\nDATA ascii\n0 0 1\n");
  int w = 0, h = 0;
  const Points3 P = datasets::ReadCloud((d / "a.pcd").string(), &w, &h);
  ASSERT_EQ(P.cols(), 1);
  EXPECT_EQ(P(2, 0), 1.0);
}

// ---- memory bombs: refused before anything is allocated --------------------------------------

TEST(HostilePcd, HeaderClaiming46340SquaredPointsWithA1kBBodyIsRefusedUpFront) {
  const fs::path d = FreshDir("bomb");
  const std::string path = (d / "bomb.pcd").string();
  Put(path, kPcdHeader + "WIDTH 46340\nHEIGHT 46340\nDATA binary\n" + std::string(1000, '\0'));
  EXPECT_TRUE(WithinAddressSpace(64, [&] {
    try {
      datasets::ReadCloud(path);
    } catch (const InputError& e) {
      return e.field() == "DATA" && std::string(e.what()).find("truncated") != std::string::npos;
    }
    return false;
  }));
}

TEST(HostilePcd, AsciiHeaderClaiming1e8PointsIsRefusedUpFront) {
  const fs::path d = FreshDir("bomb_ascii");
  const std::string path = (d / "bomb.pcd").string();
  Put(path, kPcdHeader + "WIDTH 10000\nHEIGHT 10000\nDATA ascii\n0 0 1\n");
  EXPECT_TRUE(WithinAddressSpace(64, [&] {
    try {
      datasets::ReadCloud(path);
    } catch (const InputError& e) {
      return e.field() == "DATA";
    }
    return false;
  }));
}

TEST(HostilePly, HeaderClaiming1e8VerticesIsRefusedUpFront) {
  const fs::path d = FreshDir("bomb_ply");
  const std::string path = (d / "bomb.ply").string();
  Put(path,
      "ply\nformat binary_little_endian 1.0\nelement vertex 100000000\nproperty float x\n"
      "property float y\nproperty float z\nend_header\n" +
          std::string(900, '\0'));
  EXPECT_TRUE(WithinAddressSpace(64, [&] {
    try {
      datasets::ReadCloud(path);
    } catch (const InputError& e) {
      return e.field() == "vertex";
    }
    return false;
  }));
}

TEST(HostileCapture, ManifestDimensionsAgainstABombCloudRefusedUpFront) {
  const fs::path d = SmallCapture("bomb_capture");
  Put(d / "scan_000.pcd", kPcdHeader + "WIDTH 10000\nHEIGHT 10000\nDATA binary\n" +
                              std::string(48, '\0'));
  const std::string dir = d.string();
  EXPECT_TRUE(WithinAddressSpace(64, [&] {
    try {
      datasets::LoadCapture(dir);
    } catch (const InputError&) {
      return true;
    }
    return false;
  }));
}

TEST(HostileFiles, WholeFileReadsHaveALimitAndRefuseNonRegularFiles) {
  const fs::path d = FreshDir("read_limit");
  Put(d / "big.yaml", std::string(5000, '#'));
  EXPECT_EQ(ErrorOf([&] { datasets::ReadTextFile((d / "big.yaml").string(), "cell file", 4096); })
                .field(),
            "<file>");
  EXPECT_EQ(datasets::ReadTextFile((d / "big.yaml").string(), "cell file", 5000).size(), 5000u);
  // /dev/zero never ends; a FIFO would block the open forever without O_NONBLOCK.
  const InputError zero = ErrorOf([] { datasets::LoadCell("/dev/zero"); });
  EXPECT_NE(std::string(zero.what()).find("is a device"), std::string::npos) << zero.what();
  const std::string fifo = (d / "fifo.yaml").string();
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  const InputError pipe = ErrorOf([&] { datasets::LoadCell(fifo); });
  EXPECT_NE(std::string(pipe.what()).find("FIFO"), std::string::npos) << pipe.what();
  const InputError dir = ErrorOf([&] { datasets::LoadCell(d.string()); });
  EXPECT_NE(std::string(dir.what()).find("is a directory"), std::string::npos) << dir.what();
  EXPECT_EQ(ErrorOf([&] { calib::LoadCalibrationFile(fifo); }).field(), "<file>");
}

// ---- misleading messages ---------------------------------------------------------------------

TEST(HostileFiles, ADirectoryFifoOrDeviceGivenAsACloudSaysWhatItIs) {
  const fs::path d = FreshDir("kinds");
  fs::create_directories(d / "dir.pcd");
  const std::string fifo = (d / "fifo.pcd").string();
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  const auto what = [](const std::string& p) {
    return std::string(ErrorOf([&] { datasets::ReadCloud(p); }).what());
  };
  EXPECT_NE(what((d / "dir.pcd").string()).find("is a directory"), std::string::npos);
  EXPECT_NE(what(fifo).find("FIFO"), std::string::npos);
  EXPECT_NE(what("/dev/null").find("device"), std::string::npos);
  EXPECT_NE(what((d / "none.pcd").string()).find("does not exist"), std::string::npos);
  // The same in a capture.
  const fs::path c = SmallCapture("kinds_capture");
  fs::remove(c / "scan_000.pcd");
  fs::create_directories(c / "scan_000.pcd");
  const InputError e = ErrorOf([&] { datasets::LoadCapture(c.string()); });
  EXPECT_EQ(e.field(), "scans[0].cloud");
  EXPECT_NE(std::string(e.what()).find("is a directory"), std::string::npos) << e.what();
}

// ---- escapes ---------------------------------------------------------------------------------

TEST(HostileCapture, SymlinkLeavingTheCaptureIsRefusedWithoutQuotingTheTarget) {
  const fs::path outside = FreshDir("outside");
  Put(outside / "secret.pcd", "TOP-SECRET-CONTENTS of a file outside the capture\n");
  const fs::path c = SmallCapture("escape");
  fs::remove(c / "scan_000.pcd");
  fs::create_symlink(outside / "secret.pcd", c / "scan_000.pcd");
  for (const auto& load : std::vector<std::function<void()>>{
           [&] { datasets::LoadCapture(c.string()); }, [&] { datasets::HashCapture(c.string()); }}) {
    const InputError e = ErrorOf(load);
    EXPECT_EQ(e.field(), "scans[0].cloud");
    EXPECT_EQ(std::string(e.what()).find("TOP-SECRET"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("symbolic link"), std::string::npos) << e.what();
  }
  // A directory symlink on the way out is refused too; a link that stays inside is fine.
  fs::remove(c / "scan_000.pcd");
  fs::create_directory_symlink(outside, c / "sub");
  Put(c / "capture.yaml", Slurp(c / "capture.yaml").replace(Slurp(c / "capture.yaml").find("scan_000.pcd"), 12, "sub/secret.pcd"));
  EXPECT_EQ(ErrorOf([&] { datasets::LoadCapture(c.string()); }).field(), "scans[0].cloud");
  const fs::path ok = SmallCapture("inside_link");
  fs::rename(ok / "scan_000.pcd", ok / "real.pcd");
  fs::create_symlink("real.pcd", ok / "scan_000.pcd");
  EXPECT_EQ(datasets::LoadCapture(ok.string()).scans.size(), 1u);
}

// ---- silently accepted -----------------------------------------------------------------------

TEST(HostileYaml, DuplicateKeysAreRefusedInManifestCellAndCalibration) {
  const fs::path c = SmallCapture("dup_manifest");
  std::string m = Slurp(c / "capture.yaml");
  m.replace(m.find("    tilt_deg: 0\n"), 15, "    tilt_deg: 0\n    tilt_deg: 30\n");
  Put(c / "capture.yaml", m);
  const InputError em = ErrorOf([&] { datasets::LoadCapture(c.string()); });
  EXPECT_EQ(em.field(), "scans[0].tilt_deg");
  EXPECT_NE(std::string(em.what()).find("duplicate"), std::string::npos);

  const std::string cell = datasets::CellToYaml(datasets::DefaultCell());
  const InputError ec = ErrorOf([&] { datasets::ParseCell(cell + "name: second\n", "c.yaml"); });
  EXPECT_EQ(ec.field(), "name");
  const std::string nested = cell.substr(0, cell.find("sensor:\n") + 8) + "  id: again\n" +
                             cell.substr(cell.find("sensor:\n") + 8);
  EXPECT_EQ(ErrorOf([&] { datasets::ParseCell(nested, "c.yaml"); }).field(), "sensor.id");

  const fs::path d = FreshDir("dup_calib");
  const std::string calib = Slurp(kCorpus + "/calibration/demo.yaml");
  ASSERT_NO_THROW(calib::LoadCalibrationFile(kCorpus + "/calibration/demo.yaml"));
  Put(d / "c.yaml", calib + "schema_version: 1\n");
  EXPECT_EQ(ErrorOf([&] { calib::LoadCalibrationFile((d / "c.yaml").string()); }).field(),
            "schema_version");
}

TEST(HostileYaml, NonScalarKeysAndNonMappingRootsAreInputErrors) {
  const fs::path c = SmallCapture("nonscalar");
  Put(c / "capture.yaml", Slurp(c / "capture.yaml") + "? [a, b]\n: c\n");
  EXPECT_EQ(ErrorOf([&] { datasets::LoadCapture(c.string()); }).field(), "<root>");
  EXPECT_EQ(ErrorOf([] { datasets::ParseCell("name: x\n? [a]\n: b\n", "c.yaml"); }).field(),
            "<root>");
  const fs::path d = FreshDir("calib_root");
  for (const std::string text : {"sce:mah [1]\n", "- a\n- b\n", "just a scalar\n", ""}) {
    Put(d / "c.yaml", text);
    EXPECT_NO_FATAL_FAILURE(ErrorOf([&] { calib::LoadCalibrationFile((d / "c.yaml").string()); }))
        << text;
  }
}

TEST(HostileYaml, AliasExpansionAndDeepNestingAreBounded) {
  std::string bomb = "a: &a [x, x, x, x, x, x, x, x, x, x]\n";
  for (char k = 'b'; k <= 'h'; ++k) {
    bomb += std::string(1, k) + ": &" + k + " [";
    for (int i = 0; i < 10; ++i) bomb += std::string(i ? ", " : "") + "*" + char(k - 1);
    bomb += "]\n";
  }
  EXPECT_NE(std::string(ErrorOf([&] { datasets::CheckYamlKeys(bomb, "b.yaml"); }).what())
                .find("alias"),
            std::string::npos);
  EXPECT_NO_FATAL_FAILURE(ErrorOf([] { datasets::ParseCell(std::string(200, '[') + "\n", "n.yaml"); }));
}

TEST(HostilePcd, CountThatWrapsAt2To32IsRefused) {
  const fs::path d = FreshDir("count");
  Put(d / "a.pcd",
      "VERSION 0.7\nFIELDS x y z n\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 4294967297\n"
      "WIDTH 1\nHEIGHT 1\nDATA ascii\n0 0 1 5\n");
  EXPECT_EQ(ErrorOf([&] { datasets::ReadCloud((d / "a.pcd").string()); }).field(), "COUNT");
}

// ---- thread counts, resolutions --------------------------------------------------------------

TEST(HostileOptions, EveryThreadCountIsCapped) {
  solvers::FpfhOptions fpfh;
  fpfh.threads = 100000;
  EXPECT_EQ(fpfh.Validate().rfind("threads:", 0), 0u) << fpfh.Validate();
  fpfh.threads = kMaxThreads;
  EXPECT_EQ(fpfh.Validate(), "");
  solvers::ReflectionIcpOptions icp;
  icp.threads = kMaxThreads + 1;
  EXPECT_EQ(icp.Validate().rfind("threads:", 0), 0u) << icp.Validate();
  calib::CalibrationOptions cal;
  cal.threads = 100000;
  EXPECT_EQ(cal.Validate().rfind("threads", 0), 0u) << cal.Validate();
  calib::SimulatorBackendOptions sim;
  sim.num_threads = 100000;
  EXPECT_EQ(sim.Validate().rfind("num_threads:", 0), 0u) << sim.Validate();
  datasets::RenderOptions render;
  render.num_threads = 100000;
  EXPECT_EQ(render.Validate().rfind("num_threads:", 0), 0u) << render.Validate();
}

TEST(HostileCell, HugeResolutionIsRefusedByTheCellNotByTheAllocator) {
  datasets::CellConfig cell = datasets::DefaultCell();
  cell.sensor.width_px = 1000000000;
  cell.sensor.height_px = 1000000000;
  const InputError e = ErrorOf([&] { datasets::ValidateCell(cell, "c.yaml"); });
  EXPECT_EQ(e.field(), "sensor.resolution_px");
  // 2^31 pixels (the int index limit) is beyond the cap as well; the cap itself is accepted.
  cell.sensor.width_px = 65536;
  cell.sensor.height_px = 32768;
  EXPECT_EQ(ErrorOf([&] { datasets::ValidateCell(cell, "c.yaml"); }).field(),
            "sensor.resolution_px");
  cell.sensor.width_px = 8192;
  cell.sensor.height_px = 8192;
  EXPECT_NO_THROW(datasets::ValidateCell(cell, "c.yaml"));
}

// ---- durability ------------------------------------------------------------------------------

TEST(HostileWrites, AtomicWriteKeepsPermissionsAndCleansStaleTemporaries) {
  const fs::path d = FreshDir("durability");
  const fs::path f = d / "calibration.yaml";
  Put(f, "old\n");
  ASSERT_EQ(::chmod(f.c_str(), 0640), 0);
  // A writer killed between its temporary and the rename: a process that no longer exists.
  const pid_t dead = ::fork();
  if (dead == 0) std::_Exit(0);
  ::waitpid(dead, nullptr, 0);
  const fs::path stale = d / (".calibration.yaml.tmp-" + std::to_string(dead) + "-0");
  const fs::path live = d / ".calibration.yaml.tmp-1-0";  // pid 1 exists
  Put(stale, "half");
  Put(live, "in progress");
  datasets::WriteFileAtomically(f.string(), "new\n");
  EXPECT_EQ(Slurp(f), "new\n");
  struct stat st {};
  ASSERT_EQ(::stat(f.c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 07777, 0640u);
  EXPECT_FALSE(fs::exists(stale));
  EXPECT_TRUE(fs::exists(live));
}

TEST(HostileWrites, FailedRenameNamesTheRealError) {
  const fs::path d = FreshDir("rename");
  fs::create_directories(d / "target" / "child");  // rename(file, non-empty dir) fails
  const InputError e = ErrorOf([&] { datasets::WriteFileAtomically((d / "target").string(), "x"); });
  EXPECT_EQ(std::string(e.what()).find("Success"), std::string::npos) << e.what();
  EXPECT_NE(std::string(e.what()).find("cannot replace"), std::string::npos) << e.what();
}

TEST(HostileWrites, OutputNamingAnInputIsRefused) {
  const fs::path c = SmallCapture("out_input");
  const std::string cell = (c.parent_path() / "cell.yaml").string();
  Put(cell, "x");
  const std::vector<std::string> inputs = {c.string(), cell};
  for (const fs::path& out : {c / "capture.yaml", c / "scan_000.pcd", c / "new.yaml", fs::path(cell)})
    EXPECT_EQ(ErrorOf([&] { datasets::CheckOutputIsNotInput(out.string(), "--out", inputs); })
                  .field(),
              "--out")
        << out;
  // Through a symbolic link, too.
  fs::create_symlink(cell, c.parent_path() / "link.yaml");
  EXPECT_EQ(ErrorOf([&] {
              datasets::CheckOutputIsNotInput((c.parent_path() / "link.yaml").string(), "--out",
                                              inputs);
            }).field(),
            "--out");
  EXPECT_NO_THROW(datasets::CheckOutputIsNotInput((c.parent_path() / "calib.yaml").string(),
                                                  "--out", inputs));
}

// ---- the fuzzers' corpus: seeds, edge cases and every crash found ----------------------------

// Each committed input of fuzz/corpus/<kind>/ (crash-* files are the inputs that once crashed a
// fuzz target) loads or is refused with an InputError.
void ExpectEveryCorpusInputHandled(const std::string& kind,
                                   const std::function<void(const std::string&)>& load) {
  int n = 0;
  for (const auto& e : fs::directory_iterator(kCorpus + "/" + kind)) {
    ++n;
    try {
      load(e.path().string());
    } catch (const InputError&) {
    } catch (const std::exception& x) {
      ADD_FAILURE() << e.path() << ": " << x.what();
    }
  }
  EXPECT_GT(n, 3) << kind;
}

TEST(FuzzCorpus, EveryInputIsLoadedOrRefusedWithAnInputError) {
  const fs::path d = FreshDir("corpus");
  ExpectEveryCorpusInputHandled("pcd", [&](const std::string& p) {
    fs::copy_file(p, d / "x.pcd", fs::copy_options::overwrite_existing);
    try {
      datasets::ReadCloud((d / "x.pcd").string());
    } catch (const InputError&) {
    }
    datasets::ReadTruth((d / "x.pcd").string());
  });
  ExpectEveryCorpusInputHandled("ply", [&](const std::string& p) {
    fs::copy_file(p, d / "x.ply", fs::copy_options::overwrite_existing);
    datasets::ReadCloud((d / "x.ply").string());
  });
  ExpectEveryCorpusInputHandled("cell", [&](const std::string& p) { datasets::LoadCell(p); });
  ExpectEveryCorpusInputHandled("calibration",
                                [&](const std::string& p) { calib::LoadCalibrationFile(p); });
  const fs::path c = SmallCapture("corpus_capture");
  fs::copy_file(c / "scan_000.pcd", c / "scan_001.ply");  // content mismatch: refused, not crashed
  ExpectEveryCorpusInputHandled("manifest", [&](const std::string& p) {
    fs::copy_file(p, c / "capture.yaml", fs::copy_options::overwrite_existing);
    datasets::LoadCapture(c.string());
  });
}

}  // namespace
}  // namespace mirrorcal
