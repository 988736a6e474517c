#pragma once
// Fixtures shared by the study tests (study_test, study_io_test): file helpers and a study small
// enough for a unit test.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include "../test_dirs.hpp"
#include "mirrorcal/studies/study.hpp"

namespace mirrorcal::studies::test {

inline std::string Slurp(const std::filesystem::path& p) {
  std::ifstream f(p, std::ios::binary);
  EXPECT_TRUE(f.good()) << p;
  std::ostringstream os;
  os << f.rdbuf();
  return os.str();
}

using mirrorcal::test::TmpDir;  // an empty directory <test tmp>/<group>/<name>

// One random pose, two angles, two repetitions, one method, coarse renders.
inline StudyOptions TinyMirrorAngle() {
  StudyOptions o;
  o.kind = StudyKind::kMirrorAngle;
  o.seed = 7;
  o.runs = 2;
  o.decimation = 8;
  o.search_decimation = 8;
  o.random_poses = 1;
  o.poses = {"pose1"};
  o.methods = {"rigid"};
  o.angles_deg = {-1.0, 2.0};
  o.min_reflect_points = 5;
  return o;
}

}  // namespace mirrorcal::studies::test
