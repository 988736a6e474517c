#pragma once
// Scratch directories for tests, under the build tree (MIRRORCAL_TEST_TMP_DIR, set by
// mirrorcal_add_gtest), never the working directory.
#include <gtest/gtest.h>

#include <filesystem>
#include <string>

namespace mirrorcal::test {

/// An empty directory <test tmp>/<group>/<name> (removed first if it exists).
inline std::filesystem::path TmpDir(const std::string& group, const std::string& name) {
  const std::filesystem::path d = std::filesystem::path(MIRRORCAL_TEST_TMP_DIR) / group / name;
  std::filesystem::remove_all(d);
  std::filesystem::create_directories(d);
  return d;
}

/// An empty directory for the running test: <test tmp>/<group>/<suite>.<test>.
inline std::filesystem::path CurrentTestDir(const std::string& group) {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  return TmpDir(group, std::string(info->test_suite_name()) + "." + info->name());
}

}  // namespace mirrorcal::test
