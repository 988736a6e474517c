// Where `mirrorcal study` finds its figure script: beside the running binary's prefix
// (<prefix>/share/mirrorcal/plot_study.py), never a path of the source tree compiled in.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>

#include "commands.hpp"

namespace mirrorcal::apps {
namespace {

TEST(PlotScript, FoundRelativeToTheBinaryNotInTheSourceTree) {
  ::unsetenv("MIRRORCAL_PLOT_SCRIPT");
  const std::filesystem::path script = PlotScriptPath();
  ASSERT_FALSE(script.empty());
  EXPECT_TRUE(std::filesystem::exists(script)) << script;
  EXPECT_EQ(script.filename(), "plot_study.py");
  EXPECT_EQ(script.parent_path().filename(), "mirrorcal");
  EXPECT_EQ(script.parent_path().parent_path().filename(), "share");
  // The build tree's copy, not tools/plot_study.py of the sources.
  EXPECT_EQ(script.string().find(std::string(MIRRORCAL_SOURCE_DIR) + "/tools"), std::string::npos)
      << script;
}

TEST(PlotScript, EnvironmentOverrides) {
  ::setenv("MIRRORCAL_PLOT_SCRIPT", "/opt/elsewhere/plot.py", 1);
  EXPECT_EQ(PlotScriptPath(), "/opt/elsewhere/plot.py");
  ::unsetenv("MIRRORCAL_PLOT_SCRIPT");
}

}  // namespace
}  // namespace mirrorcal::apps
