// `mirrorcal pose-search --json` (apps/cmd_pose_search.cpp): the document is valid JSON whatever
// the strings in it hold (cell names and recorded-capture paths come from the user).
#include <gtest/gtest.h>
#include <yaml-cpp/yaml.h>

#include <string>

#include "commands.hpp"

namespace mirrorcal::apps {
namespace {

calib::PoseSearchResult Result() {
  calib::PoseSearchResult r;
  r.success = true;
  r.termination = "grid_done";
  r.joints_rad = {0.0, 0.1, 1.0, 0.0, 1.0, 0.0};
  r.points.n_points = 6247.0;
  r.information.invertible = false;
  return r;
}

TEST(PoseSearchJson, EscapesTheStringsItCarries) {
  const std::string cell = "lab \"B\" \\ north\tcell\x01";
  const std::string backend = "recorded 'C:\\captures\\\"x\"'";
  calib::PoseSearchResult r = Result();
  r.termination = "stopped\n(by user)";
  const std::string json = PoseSearchJson("alg1", cell, backend, r);
  EXPECT_NE(json.find("\"cell\": \"lab \\\"B\\\" \\\\ north\\tcell\\u0001\""), std::string::npos)
      << json;
  // Parsed back (YAML's flow style reads JSON), every string is what was given.
  const YAML::Node doc = YAML::Load(json);
  ASSERT_TRUE(doc.IsMap()) << json;
  EXPECT_EQ(doc["method"].as<std::string>(), "alg1");
  EXPECT_EQ(doc["cell"].as<std::string>(), cell);
  EXPECT_EQ(doc["backend"].as<std::string>(), backend);
  EXPECT_EQ(doc["termination"].as<std::string>(), r.termination);
  EXPECT_TRUE(doc["success"].as<bool>());
  EXPECT_EQ(doc["n_points"].as<double>(), 6247.0);
  EXPECT_EQ(doc["joints_deg"].size(), 6u);
  EXPECT_TRUE(doc["predicted_normal_std_deg"].IsNull());
}

}  // namespace
}  // namespace mirrorcal::apps
