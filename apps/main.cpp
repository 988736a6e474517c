// mirrorcal: see and calibrate around a robot arm with a depth sensor, a tilt unit and a mirror.
// Results go to stdout, logs to stderr (wired here: library code only logs through the hook).
#include <cstdlib>
#include <iostream>

#include "commands.hpp"
#include "mirrorcal/geometry/error.hpp"

int main(int argc, char** argv) {
  // Debug messages (per-stage timings) only with MIRRORCAL_LOG=debug.
  const char* env = std::getenv("MIRRORCAL_LOG");
  const bool debug = env != nullptr && std::string(env) == "debug";
  mirrorcal::SetLogSink([debug](mirrorcal::LogLevel level, const std::string& msg) {
    if (level == mirrorcal::LogLevel::kDebug && !debug) return;
    static const char* kNames[] = {"debug", "info", "warning", "error"};
    std::cerr << "[" << kNames[static_cast<int>(level)] << "] " << msg << "\n";
  });
  CLI::App app{"mirrorcal: mirror-assisted depth sensing and unattended mirror calibration"};
  app.set_version_flag("--version", std::string("mirrorcal ") + MIRRORCAL_VERSION);
  app.require_subcommand(1);
  int exit_code = 0;
  mirrorcal::apps::RegisterDemo(app, exit_code);
  mirrorcal::apps::RegisterGeometry(app, exit_code);
  mirrorcal::apps::RegisterCalibrate(app, exit_code);
  mirrorcal::apps::RegisterSimulate(app, exit_code);
  mirrorcal::apps::RegisterDataset(app, exit_code);
  mirrorcal::apps::RegisterPoseSearch(app, exit_code);
  mirrorcal::apps::RegisterStudy(app, exit_code);
  mirrorcal::apps::RegisterOcclusion(app, exit_code);
  mirrorcal::apps::RegisterApply(app, exit_code);
  mirrorcal::apps::RegisterTransform(app, exit_code);
  mirrorcal::apps::RegisterRecalibrate(app, exit_code);
  mirrorcal::apps::RegisterCalibration(app, exit_code);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  } catch (const mirrorcal::InputError& e) {
    std::cerr << "mirrorcal: error: " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "mirrorcal: internal error: " << e.what() << "\n";
    return 3;
  }
  return exit_code;
}
