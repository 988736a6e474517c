// mirrorcal: see and calibrate around a robot arm with a depth sensor, a tilt unit and a mirror.
// Results go to stdout, logs to stderr (wired here: library code only logs through the hook).
#include <cstdlib>
#include <new>
#include <iostream>

#include "commands.hpp"
#include "mirrorcal/geometry/error.hpp"

namespace {

// CLI11 (2.1) converts "-1" to 2^64 - 1 and saturates 2^64 for unsigned options. Every seed of
// every subcommand (an option whose long name ends in "seed") takes the decimal digits of an
// integer in [0, 2^64 - 1] and nothing else.
void CheckSeeds(CLI::App& app) {
  const CLI::Validator seed_digits(
      [](std::string& s) -> std::string {
        const std::string max = "18446744073709551615";
        const bool digits = !s.empty() && s.find_first_not_of("0123456789") == std::string::npos;
        if (!digits || s.size() > max.size() || (s.size() == max.size() && s > max))
          return "must be an integer in [0, 2^64 - 1], got '" + s + "'";
        return "";
      },
      "UINT64");
  for (CLI::Option* opt : app.get_options()) {
    for (const std::string& name : opt->get_lnames())
      if (name.size() >= 4 && name.compare(name.size() - 4, 4, "seed") == 0) opt->check(seed_digits);
  }
  for (CLI::App* sub : app.get_subcommands([](CLI::App*) { return true; })) CheckSeeds(*sub);
}

}  // namespace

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
  mirrorcal::apps::RegisterRecalibrate(app, exit_code);
  mirrorcal::apps::RegisterCalibration(app, exit_code);
  CheckSeeds(app);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    // --help and --version are "errors" with code 0. Every other one is a bad argument: CLI11's
    // own codes (101-130) would collide with the documented ones, so they all become 2.
    return app.exit(e) == 0 ? 0 : 2;
  } catch (const mirrorcal::InputError& e) {
    std::cerr << "mirrorcal: error: " << e.what() << "\n";
    return 2;
  } catch (const std::bad_alloc&) {
    // Inputs are checked against the file sizes and the image dimensions before allocating;
    // what still does not fit is an input too large for this machine.
    std::cerr << "mirrorcal: error: out of memory: the inputs (cloud sizes, resolutions, "
                 "decimation) need more memory than is available\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "mirrorcal: internal error: " << e.what() << "\n";
    return 3;
  }
  return exit_code;
}
