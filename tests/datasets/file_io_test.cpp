#include "mirrorcal/datasets/file_io.hpp"

#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <thread>
#include <vector>

#include "mirrorcal/geometry/error.hpp"

namespace mirrorcal::datasets {
namespace {

namespace fs = std::filesystem;

// A fresh, empty directory per test.
fs::path FreshDir(const std::string& name) {
  const fs::path dir = fs::path(MIRRORCAL_TEST_TMP_DIR) /
                       ("file_io-" + std::to_string(::getpid())) / name;
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

std::string Slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::vector<std::string> Entries(const fs::path& dir) {
  std::vector<std::string> out;
  for (const auto& e : fs::directory_iterator(dir)) out.push_back(e.path().filename().string());
  std::sort(out.begin(), out.end());
  return out;
}

TEST(WriteFileAtomically, WritesAndReplacesLeavingOnlyTheTarget) {
  const fs::path dir = FreshDir("replace");
  const fs::path path = dir / "out.txt";
  WriteFileAtomically(path.string(), "first\n");
  EXPECT_EQ(Slurp(path), "first\n");
  const std::string binary("a\0b\xff\n", 5);
  WriteFileAtomically(path.string(), binary);
  EXPECT_EQ(Slurp(path), binary);
  WriteFileAtomically(path.string(), "");
  EXPECT_EQ(Slurp(path), "");
  EXPECT_EQ(Entries(dir), std::vector<std::string>{"out.txt"});
}

TEST(WriteFileAtomically, ReplacesTheDirectoryEntryInsteadOfWritingIntoTheOldFile) {
  // A second hard link to the old file keeps the old content: the new file was renamed over
  // the name, the old inode was never truncated (which a reader holding it open would see).
  const fs::path dir = FreshDir("hardlink");
  const fs::path path = dir / "calib.yaml", other = dir / "previous.yaml";
  WriteFileAtomically(path.string(), "old\n");
  fs::create_hard_link(path, other);
  WriteFileAtomically(path.string(), "new\n");
  EXPECT_EQ(Slurp(path), "new\n");
  EXPECT_EQ(Slurp(other), "old\n");
}

TEST(WriteFileAtomically, NewFilesGetTheUsualPermissions) {
  const fs::path dir = FreshDir("mode");
  const fs::path path = dir / "f.txt";
  const mode_t old_mask = ::umask(022);
  WriteFileAtomically(path.string(), "x");
  ::umask(old_mask);
  struct stat st {};
  ASSERT_EQ(::stat(path.c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 0777, 0644u);
}

TEST(WriteFileAtomically, AMissingDirectoryIsAnInputErrorNamingTheFile) {
  const fs::path dir = FreshDir("missing");
  const fs::path path = dir / "no" / "such" / "x.yaml";
  try {
    WriteFileAtomically(path.string(), "x");
    FAIL() << "no error";
  } catch (const InputError& e) {
    EXPECT_EQ(e.source(), path.string());
    EXPECT_EQ(e.field(), "<file>");
  }
  EXPECT_FALSE(fs::exists(path));
  EXPECT_TRUE(Entries(dir).empty());
}

TEST(WriteFileAtomically, AFailedRenameLeavesNoTemporaryFileAndTheTargetAsItWas) {
  // The target is a non-empty directory: the rename over it fails after the temporary file
  // was written.
  const fs::path dir = FreshDir("rename");
  const fs::path path = dir / "results.csv";
  fs::create_directories(path);
  std::ofstream(path / "keep.txt") << "keep";
  try {
    WriteFileAtomically(path.string(), "data");
    FAIL() << "no error";
  } catch (const InputError& e) {
    EXPECT_EQ(e.source(), path.string());
    EXPECT_EQ(e.field(), "<file>");
  }
  EXPECT_EQ(Entries(dir), std::vector<std::string>{"results.csv"});
  EXPECT_EQ(Slurp(path / "keep.txt"), "keep");
}

TEST(WriteFileAtomically, ConcurrentWritersOfOneFileNeverMix) {
  const fs::path dir = FreshDir("concurrent");
  const fs::path path = dir / "shared.txt";
  std::vector<std::string> texts;
  for (int t = 0; t < 4; ++t) texts.push_back(std::string(100000, static_cast<char>('a' + t)));
  std::vector<std::thread> threads;
  for (int t = 0; t < 4; ++t)
    threads.emplace_back([&, t] {
      for (int k = 0; k < 5; ++k) WriteFileAtomically(path.string(), texts[t]);
    });
  for (auto& th : threads) th.join();
  const std::string final_text = Slurp(path);
  EXPECT_NE(std::find(texts.begin(), texts.end(), final_text), texts.end());
  EXPECT_EQ(Entries(dir), std::vector<std::string>{"shared.txt"});
}

TEST(WriteFileAtomically, RejectsAPathWithoutAFileName) {
  const fs::path dir = FreshDir("noname");
  EXPECT_THROW(WriteFileAtomically((dir / "").string(), "x"), InputError);
  EXPECT_THROW(WriteFileAtomically((dir / ".").string(), "x"), InputError);
}

TEST(JsonEscape, EscapesQuotesBackslashesAndEveryControlCharacter) {
  EXPECT_EQ(JsonEscape(""), "");
  EXPECT_EQ(JsonEscape("plain text, 1.5 mm"), "plain text, 1.5 mm");
  EXPECT_EQ(JsonEscape("a\"b"), "a\\\"b");
  EXPECT_EQ(JsonEscape("C:\\dir\\"), "C:\\\\dir\\\\");
  EXPECT_EQ(JsonEscape("l1\nl2\r\tx\b\f"), "l1\\nl2\\r\\tx\\b\\f");
  EXPECT_EQ(JsonEscape(std::string("\0", 1)), "\\u0000");
  EXPECT_EQ(JsonEscape("\x01\x1f"), "\\u0001\\u001f");
  EXPECT_EQ(JsonEscape("\x1b[0m"), "\\u001b[0m");
  // Not control characters in JSON: DEL and UTF-8 sequences pass unchanged.
  EXPECT_EQ(JsonEscape("\x7f"), "\x7f");
  EXPECT_EQ(JsonEscape("\xc2\xb5m \xe2\x80\x94"), "\xc2\xb5m \xe2\x80\x94");
  // Every byte below 0x20 comes out as an escape, never raw.
  for (int c = 0; c < 0x20; ++c) {
    const std::string out = JsonEscape(std::string(1, static_cast<char>(c)));
    ASSERT_EQ(out[0], '\\') << c;
    for (char ch : out) EXPECT_GE(static_cast<unsigned char>(ch), 0x20u) << c;
  }
}

TEST(JsonString, Quotes) {
  EXPECT_EQ(JsonString("cell \"a\""), "\"cell \\\"a\\\"\"");
  EXPECT_EQ(JsonString(""), "\"\"");
}

}  // namespace
}  // namespace mirrorcal::datasets
