// mirrorcal: see and calibrate around a robot arm with a depth sensor, a tilt unit and a mirror.
// Results go to stdout, logs to stderr (wired here: library code only logs through the hook).
//
// One exit-code contract for every command: 0 success, 1 the job ran and failed (or an internal
// error), 2 bad input (argument, file or field: the message names it; also an input too large
// for the memory); the nightly job adds its
// own (docs/nightly.md). With --json, a failure to start also prints an error object on stdout
// ({"success": false, "error": {"kind", "file", "field", "message"}}), so a script that reads
// stdout never gets an empty document.
#include <algorithm>
#include <cstdlib>
#include <malloc.h>
#include <iostream>
#include <new>
#include <string>

#include "commands.hpp"
#include "mirrorcal/datasets/document.hpp"
#include "mirrorcal/geometry/error.hpp"

namespace {

// Prints the --json error object on stdout.
void PrintJsonError(const std::string& kind, const std::string& file, const std::string& field,
                    const std::string& message) {
  mirrorcal::datasets::Document doc = mirrorcal::datasets::Document::Object();
  doc["success"] = false;
  mirrorcal::datasets::Document& error = doc["error"];
  error["kind"] = kind;
  error["file"] = file;
  error["field"] = field;
  error["message"] = message;
  std::cout << doc.Json() << "\n";
}

// The reason of an InputError without its "<file>: field '<field>': " prefix.
std::string Reason(const mirrorcal::InputError& e) {
  const std::string what = e.what();
  const std::string prefix = e.source() + ": field '" + e.field() + "': ";
  return what.rfind(prefix, 0) == 0 ? what.substr(prefix.size()) : what;
}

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
  // glibc returns freed blocks above 128 kB (mmap'ed) and the heap's free top to the system;
  // the calibration's stages allocate and free clouds of 10-100 MB one after the other, so each
  // stage paid the kernel for zeroing and mapping fresh pages again (~7 % of a calibration's
  // samples in perf). Blocks up to 32 MB from the heap and no trimming keep them for the next
  // stage: the process holds its peak for its (short) life. docs/accuracy.md, "Where the time
  // goes". Set here, these take precedence over GLIBC_TUNABLES.
  mallopt(M_MMAP_THRESHOLD, 32 * 1024 * 1024);
  mallopt(M_TRIM_THRESHOLD, 1 << 30);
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
  mirrorcal::apps::RegisterCell(app, exit_code);
  mirrorcal::apps::RegisterPlanTilts(app, exit_code);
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
  mirrorcal::apps::RegisterReport(app, exit_code);
  CheckSeeds(app);
  const bool json = std::any_of(argv + 1, argv + argc,
                                [](const char* a) { return std::string(a) == "--json"; });
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    // --help and --version are "errors" with code 0 to CLI11: they print and succeed.
    if (e.get_exit_code() == 0) return app.exit(e);
    std::cerr << "mirrorcal: error: <cli>: " << e.what() << "\n"
              << "Run with --help for the options.\n";
    if (json) PrintJsonError("input", "<cli>", "<args>", e.what());
    return 2;
  } catch (const mirrorcal::InputError& e) {
    std::cerr << "mirrorcal: error: " << e.what() << "\n";
    if (json) PrintJsonError("input", e.source(), e.field(), Reason(e));
    return 2;
  } catch (const std::bad_alloc&) {
    // Inputs are checked against the file sizes and the image dimensions before allocating;
    // what still does not fit is an input too large for this machine: bad input.
    const std::string msg =
        "out of memory: the inputs (cloud sizes, resolutions, decimation) need more memory than "
        "is available";
    std::cerr << "mirrorcal: error: " << msg << "\n";
    if (json) PrintJsonError("input", "", "", msg);
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "mirrorcal: internal error: " << e.what() << "\n";
    if (json) PrintJsonError("internal", "", "", e.what());
    return 1;
  }
  return exit_code;
}
