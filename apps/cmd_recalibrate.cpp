// `mirrorcal recalibrate` (the unattended nightly job) and `mirrorcal calibration
// history|show|diff|rollback` (its state directory). The job itself is calib::RunRecalibration
// (calib/recalibrate.hpp); this file parses, prints and maps the outcome to the exit code
// (docs/nightly.md): 0 unchanged, 10 installed, 1 calibration failed, 2 bad input, 3 internal
// error, 4 capture failed, 5 locked, 6 state directory not writable, 20 + N rejected by gate N.
// The summary (or --json) goes to stdout, the stage timings and logs to stderr.
#include <yaml-cpp/yaml.h>

#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <memory>
#include <iostream>
#include <sstream>

#include "commands.hpp"
#include "mirrorcal/calib/recalibrate.hpp"
#include "mirrorcal/datasets/cell.hpp"
#include "mirrorcal/datasets/file_io.hpp"
#include "mirrorcal/geometry/error.hpp"

namespace mirrorcal::apps {
namespace {

namespace fs = std::filesystem;

struct RecalibrateArgs {
  std::string cell;
  std::string state_dir;
  std::vector<std::string> backend = {"simulated"};
  bool json = false;
  bool init = false;
  bool accept_large_change = false;
  bool estimate_encoder_offset = false;
  double drift_deg = 0.0;
  double drift_mm = 0.0;
  std::uint64_t seed = 1;
  std::string fault = "none";
  std::string fault_on;
  int decimation = 4;
  int threads = 2;
};

void PrintScore(std::ostringstream& os, const char* label, const calib::CalibrationScore& s) {
  os << "  " << label << ": ";
  if (!s.ok) {
    os << "not scored (" << s.message << ")\n";
    return;
  }
  os << "rms " << s.residual_rms_m * 1e3 << " mm, inliers " << s.inlier_ratio * 100
     << " %, structure support " << s.structure_support * 100 << " %, pull "
     << s.step_normal_rad * kRadToDeg << " deg / " << s.step_offset_m * 1e3 << " mm\n";
}

void PrintChange(std::ostringstream& os, const char* label, const calib::CalibrationChange& c) {
  os << "  " << label << ": " << c.normal_angle_rad * kRadToDeg << " deg, offset "
     << c.offset_m * 1e3 << " mm, r " << c.radius_m * 1e3 << " mm, working area max "
     << c.working_area_max_m * 1e3 << " mm (rms " << c.working_area_rms_m * 1e3 << ")\n";
}

std::string Summary(const calib::RecalibrateResult& r, const std::string& backend) {
  std::ostringstream os;
  os << std::setprecision(3);
  os << "mirrorcal recalibrate: " << calib::ToString(r.outcome);
  if (r.outcome == calib::Outcome::kRejected) os << " by gate " << r.gate;
  os << " (exit " << calib::ExitCode(r.outcome, r.gate) << ")\n";
  os << "  " << r.reason << "\n";
  os << "  backend: " << backend << "\n";
  if (r.drift_checked) PrintScore(os, "drift check (current calibration)", r.drift);
  if (r.pose.measured || r.pose.searched) {
    os << "  pose: " << r.pose.source;
    for (const datasets::RobotJoints& rj : r.pose.used) {
      os << " " << rj.robot_id << " [";
      for (std::size_t k = 0; k < rj.joints_rad.size(); ++k)
        os << (k ? ", " : "") << std::fixed << std::setprecision(2) << rj.joints_rad[k] * kRadToDeg;
      os << "] deg" << std::defaultfloat << std::setprecision(3);
    }
    if (r.pose.measured)
      os << "; at the stored pose " << r.pose.stored_points.reflect << " robot points via the mirror / "
         << r.pose.stored_points.direct << " direct (ratio " << r.pose.stored_ratio << ")";
    if (r.pose.searched)
      os << "; pose search " << r.pose.search_termination << ", " << r.pose.search_evaluations
         << " evaluations, " << r.pose.search_seconds << " s";
    if (r.pose.checked && r.pose.searched)
      os << "; at the new pose " << r.pose.used_points.reflect << " / " << r.pose.used_points.direct
         << " (ratio " << r.pose.used_ratio << ")";
    os << "\n";
  }
  if (r.calibrated) {
    const calib::CalibrationSummary& s = r.calibration;
    if (s.success) {
      os << "  new calibration: rms " << s.residual_rms_m * 1e3 << " mm, inliers "
         << s.inlier_ratio * 100 << " %, structure support " << s.structure_support * 100
         << " %, std " << s.normal_std_rad * kRadToDeg << " deg / " << s.offset_std_m * 1e3
         << " mm, r " << s.tilt_radius_m * 1e3 << " mm" << (s.radius_estimated ? "" : " (held)")
         << ", " << s.seconds << " s\n";
    } else {
      os << "  new calibration: failed (" << s.termination << "): " << s.failure_reason << "\n";
    }
    PrintChange(os, r.drift_checked ? "change vs current" : "change vs nominal (--init)", r.change);
  }
  if (r.verified) {
    PrintScore(os, "verification, calibration capture", r.verify_calibration);
    PrintScore(os, "verification, independent capture", r.verify_independent);
  }
  if (r.truth_known) PrintChange(os, "current vs simulator truth", r.current_vs_truth);
  if (!r.installed_path.empty()) os << "  installed: " << r.installed_path << "\n";
  if (!r.journal_path.empty()) os << "  journal: " << r.journal_path << "\n";
  os << "  current.yaml " << (r.current_hash_before == r.current_hash_after ? "unchanged" : "replaced")
     << (r.current_hash_after.empty() ? "" : " (" + r.current_hash_after + ")") << "\n";
  return os.str();
}

// Crash injection for the kill -9 tests (tests/apps/cli/recalibrate_cli_test.sh), read from the
// environment so that no flag exists for it: MIRRORCAL_CRASH_AT_WRITE=K makes the K-th file
// write of the run (1-based: the write probe, history entry, current.yaml, journal record) die
// half-way, leaving half its bytes in a temporary file named as WriteFileAtomically names them;
// MIRRORCAL_CRASH_AFTER_WRITE=K dies right after the K-th write completed. Both end the process
// with _exit(137), as kill -9 would: no destructor, no cleanup.
calib::FileWriter CrashInjectingWriter() {
  const char* at = std::getenv("MIRRORCAL_CRASH_AT_WRITE");
  const char* after = std::getenv("MIRRORCAL_CRASH_AFTER_WRITE");
  if (!at && !after) return {};
  const int crash_at = at ? std::atoi(at) : -1, crash_after = after ? std::atoi(after) : -1;
  auto count = std::make_shared<int>(0);
  return [=](const std::string& path, const std::string& bytes) {
    const int k = ++*count;
    if (k == crash_at) {
      const fs::path p(path);
      const fs::path tmp = p.parent_path() / ("." + p.filename().string() + ".tmp-" +
                                              std::to_string(::getpid()) + "-crash");
      std::ofstream(tmp, std::ios::binary) << bytes.substr(0, bytes.size() / 2);
      std::_Exit(137);
    }
    datasets::WriteFileAtomically(path, bytes);
    if (k == crash_after) std::_Exit(137);
  };
}

int RunRecalibrate(const RecalibrateArgs& a) {
  // Every argument is checked before anything is loaded or sensed.
  if (a.backend.empty() || a.backend.size() > 2)
    throw InputError("<cli>", "--backend", "simulated | recorded DIR");
  const bool recorded = a.backend[0] == "recorded";
  if (!recorded && a.backend[0] != "simulated")
    throw InputError("<cli>", "--backend", "unknown backend '" + a.backend[0] + "' (simulated | recorded DIR)");
  if (recorded && a.backend.size() != 2)
    throw InputError("<cli>", "--backend", "recorded needs the directory: --backend recorded DIR");
  if (!recorded && a.backend.size() != 1)
    throw InputError("<cli>", "--backend", "simulated takes no argument");
  if (a.threads < 1 || a.threads > 256) throw InputError("<cli>", "--threads", "must be in [1, 256]");
  calib::SimulatedBackendOptions so;
  so.drift_deg = a.drift_deg;
  so.drift_mm = a.drift_mm;
  so.seed = a.seed;
  so.decimation = a.decimation;
  so.fault = calib::ParseSimulatedFault(a.fault, "--simulate-fault");
  if (!a.fault_on.empty()) {
    if (a.fault_on == "drift-check") so.fault_purpose = calib::CapturePurpose::kDriftCheck;
    else if (a.fault_on == "calibration") so.fault_purpose = calib::CapturePurpose::kCalibration;
    else if (a.fault_on == "verification") so.fault_purpose = calib::CapturePurpose::kVerification;
    else throw InputError("<cli>", "--simulate-fault-on", "drift-check | calibration | verification");
  }
  if (const std::string e = so.Validate(); !e.empty()) throw InputError("<cli>", "--simulate-*", e);
  std::error_code ec;
  if (!fs::is_directory(a.state_dir, ec))
    throw InputError(a.state_dir, "--state-dir", "is not a directory (create it first)");
  // The job writes into the state directory: it must not hold (or lie inside) an input.
  CheckOutputNotInput(a.state_dir, "--state-dir",
                      {{"--cell", a.cell}, {"--backend recorded", recorded ? a.backend[1] : ""}},
                      OutputKind::kDirectory);
  const datasets::CellConfig cell = datasets::LoadCell(a.cell);

  std::unique_ptr<calib::CaptureBackend> backend;
  if (recorded) {
    if (!fs::is_directory(a.backend[1], ec))
      throw InputError(a.backend[1], "--backend", "recorded: not a directory");
    backend = std::make_unique<calib::RecordedCaptureBackend>(a.backend[1]);
  } else {
    backend = std::make_unique<calib::SimulatedCaptureBackend>(cell, so);
  }
  calib::RecalibrateOptions o;
  o.init = a.init;
  o.accept_large_change = a.accept_large_change;
  o.calibration.estimate_encoder_offset = a.estimate_encoder_offset;
  o.calibration.threads = a.threads;
  const calib::RecalibrateResult r =
      calib::RunRecalibration(cell, a.cell, a.state_dir, *backend, o, CrashInjectingWriter());
  {
    std::ostringstream os;
    os << "recalibrate: stage timings:";
    double total = 0.0;
    for (const calib::StageTime& t : r.timings) {
      os << " " << t.stage << " " << std::fixed << std::setprecision(2) << t.seconds << " s;";
      total += t.seconds;
    }
    os << " total " << std::fixed << std::setprecision(2) << total << " s";
    std::cerr << os.str() << "\n";
  }
  if (a.json) {
    std::cout << calib::RecalibrateResultToJson(r) << "\n";
  } else {
    std::cout << Summary(r, backend->name());
  }
  if (r.outcome != calib::Outcome::kUnchanged && r.outcome != calib::Outcome::kInstalled)
    std::cerr << "mirrorcal recalibrate: " << calib::ToString(r.outcome) << ": " << r.reason << "\n";
  return calib::ExitCode(r.outcome, r.gate);
}

// --- mirrorcal calibration ... ----------------------------------------------------------------

struct CalibrationArgs {
  std::string state_dir;
  std::string cell;
  std::string id = "current";
  std::vector<std::string> ids;
  std::string to;
  bool json = false;
};

std::string Field(const std::string& yaml, const char* key) {
  try {
    const YAML::Node n = YAML::Load(yaml);
    if (n[key] && n[key].IsScalar()) return n[key].as<std::string>();
  } catch (const YAML::Exception&) {
  }
  return "";
}

void RequireStateDir(const std::string& dir) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) throw InputError(dir, "--state-dir", "is not a directory");
}

int RunHistory(const CalibrationArgs& a) {
  RequireStateDir(a.state_dir);
  const calib::StateDirectory state(a.state_dir);
  const auto history = state.History();
  const auto journal = state.Journal();
  if (a.json) {
    std::ostringstream os;
    os << "{\"success\": true, \"installed\": [";
    for (std::size_t i = 0; i < history.size(); ++i)
      os << (i ? ", " : "") << "{\"seq\": " << history[i].seq << ", \"utc\": "
         << datasets::JsonString(history[i].utc) << ", \"reason\": "
         << datasets::JsonString(history[i].reason) << ", \"current\": "
         << (history[i].current ? "true" : "false") << ", \"path\": "
         << datasets::JsonString(history[i].path) << "}";
    os << "], \"runs\": [";
    for (std::size_t i = 0; i < journal.size(); ++i)
      os << (i ? ", " : "") << "{\"seq\": " << journal[i].seq << ", \"utc\": "
         << datasets::JsonString(journal[i].utc) << ", \"outcome\": "
         << datasets::JsonString(journal[i].outcome) << ", \"exit_code\": "
         << (Field(journal[i].text, "exit_code").empty() ? "null" : Field(journal[i].text, "exit_code"))
         << ", \"reason\": "
         << datasets::JsonString(Field(journal[i].text, "reason")) << "}";
    os << "]}";
    std::cout << os.str() << "\n";
    return 0;
  }
  std::ostringstream os;
  os << "installed calibrations (" << state.history_dir() << "):\n";
  if (history.empty()) os << "  none\n";
  for (const auto& h : history)
    os << "  " << (h.current ? "* " : "  ") << std::setw(6) << std::setfill('0') << h.seq
       << std::setfill(' ') << "  " << h.utc << "  " << h.reason << "\n";
  os << "runs (" << state.journal_dir() << "):\n";
  if (journal.empty()) os << "  none\n";
  for (const auto& j : journal)
    os << "  " << std::setw(6) << std::setfill('0') << j.seq << std::setfill(' ') << "  " << j.utc
       << "  " << std::left << std::setw(18) << j.outcome << std::right << " exit "
       << std::setw(2) << Field(j.text, "exit_code") << "  " << Field(j.text, "reason") << "\n";
  std::cout << os.str();
  return 0;
}

int RunShow(const CalibrationArgs& a) {
  RequireStateDir(a.state_dir);
  const calib::StateDirectory state(a.state_dir);
  const calib::HistoryEntry e = state.Find(a.id, "--id");
  const calib::LoadedCalibration c = calib::LoadCalibrationFile(e.path);
  std::ostringstream os;
  os << std::setprecision(9);
  os << "calibration " << std::setw(6) << std::setfill('0') << e.seq << std::setfill(' ') << " ("
     << e.reason << (e.current ? ", current" : "") << "): " << e.path << "\n"
     << "  created " << c.created_utc << ", method " << c.method << "\n"
     << "  mirror plane (base frame): n = (" << c.plane.n.x() << ", " << c.plane.n.y() << ", "
     << c.plane.n.z() << "), d = " << c.plane.d << " m\n"
     << "  tilt radius " << c.tilt_radius_m * 1e3 << " mm, encoder zero offset "
     << c.encoder_zero_offset_rad * kRadToDeg << " deg\n";
  for (const datasets::RobotJoints& rj : c.robot_joints) {
    os << "  calibration pose: " << rj.robot_id << " [" << std::fixed << std::setprecision(3);
    for (std::size_t k = 0; k < rj.joints_rad.size(); ++k) os << (k ? ", " : "") << rj.joints_rad[k] * kRadToDeg;
    os << "] deg\n" << std::defaultfloat << std::setprecision(9);
  }
  std::cout << os.str();
  return 0;
}

int RunDiff(const CalibrationArgs& a) {
  RequireStateDir(a.state_dir);
  if (a.ids.size() != 2) throw InputError("<cli>", "ids", "diff needs two ids (e.g. previous current)");
  const calib::StateDirectory state(a.state_dir);
  const calib::HistoryEntry ea = state.Find(a.ids[0], "ids[0]");
  const calib::HistoryEntry eb = state.Find(a.ids[1], "ids[1]");
  const datasets::CellConfig cell = a.cell.empty() ? datasets::DefaultCell() : datasets::LoadCell(a.cell);
  const calib::LoadedCalibration ca = calib::LoadCalibrationFile(ea.path);
  const calib::LoadedCalibration cb = calib::LoadCalibrationFile(eb.path);
  const calib::CalibrationChange c = calib::CompareCalibrations(
      ca.plane, ca.tilt_radius_m, cb.plane, cb.tilt_radius_m, calib::WorkingAreaPoints(cell));
  std::ostringstream os;
  os << std::setprecision(4);
  os << "calibration " << ea.seq << " -> " << eb.seq << " (working area of cell "
     << (a.cell.empty() ? "<built-in default>" : a.cell) << "):\n"
     << "  mirror normal turned " << c.normal_angle_rad * kRadToDeg << " deg, offset moved "
     << c.offset_m * 1e3 << " mm, tilt radius " << c.radius_m * 1e3 << " mm\n"
     << "  a point of the working area seen through the mirror moves " << c.working_area_max_m * 1e3
     << " mm at most (rms " << c.working_area_rms_m * 1e3 << " mm)\n";
  std::cout << os.str();
  return 0;
}

int RunRollback(const CalibrationArgs& a) {
  RequireStateDir(a.state_dir);
  if (a.to.empty()) throw InputError("<cli>", "--to", "required: previous or a sequence number");
  std::string message;
  const calib::Outcome o = calib::RollbackCalibration(a.state_dir, a.to, &message);
  if (o == calib::Outcome::kInstalled) {
    std::cout << "mirrorcal calibration rollback: " << message << "\n";
    return 0;
  }
  std::cerr << "mirrorcal calibration rollback: " << calib::ToString(o) << ": " << message << "\n";
  return calib::ExitCode(o);
}

}  // namespace

void RegisterRecalibrate(CLI::App& app, int& exit_code) {
  auto* cmd = app.add_subcommand(
      "recalibrate", "The nightly job: drift check, recalibrate if needed, gate, install (docs/nightly.md)");
  static RecalibrateArgs args;
  cmd->add_option("--cell", args.cell, "Cell file (YAML, docs/cell.md)")->required();
  cmd->add_option("--state-dir", args.state_dir, "State directory (current.yaml, history/, journal/)")
      ->required();
  cmd->add_option("--backend", args.backend, "simulated (default) | recorded DIR")->expected(1, 2);
  cmd->add_flag("--json", args.json, "Print the night as JSON instead of the summary");
  cmd->add_flag("--init", args.init, "First run: calibrate an empty state directory from the nominal model");
  cmd->add_flag("--accept-large-change", args.accept_large_change,
                "Install a change beyond the plausibility limits (gate 5)");
  cmd->add_flag("--estimate-encoder-offset", args.estimate_encoder_offset,
                "Calibrations estimate the tilt encoder's zero offset from the floor (as calibrate's "
                "flag); the encoder check of gate 1 then compares with the installed estimate");
  cmd->add_option("--simulate-drift-deg", args.drift_deg, "Simulated backend: mirror drift (deg)");
  cmd->add_option("--simulate-drift-mm", args.drift_mm, "Simulated backend: mirror shift (mm)");
  cmd->add_option("--simulate-seed", args.seed, "Simulated backend: seed of the drift direction and noise");
  cmd->add_option("--simulate-fault", args.fault,
                  "Simulated backend: none, mirror-covered, robot-moved, robot-moved-silent, "
                  "empty-scan, nan-scan, dropout-50, millimetres, robot-absent, encoder-offset (0.3 deg), "
                  "mirror-view-blocked");
  cmd->add_option("--simulate-fault-on", args.fault_on,
                  "Only this capture gets the fault: drift-check, calibration, verification");
  cmd->add_option("--decimation", args.decimation, "Simulated backend: render every n-th pixel");
  cmd->add_option("--threads", args.threads, "Solver threads (results do not depend on it)");
  cmd->callback([&exit_code] { exit_code = RunRecalibrate(args); });
}

void RegisterCalibration(CLI::App& app, int& exit_code) {
  auto* cmd = app.add_subcommand("calibration", "The state directory of the nightly job");
  cmd->require_subcommand(1);
  static CalibrationArgs args;
  auto* history = cmd->add_subcommand("history", "List the installed calibrations and the runs");
  history->add_option("--state-dir", args.state_dir, "State directory")->required();
  history->add_flag("--json", args.json, "JSON instead of the table");
  history->callback([&exit_code] { exit_code = RunHistory(args); });
  auto* show = cmd->add_subcommand("show", "Show one calibration");
  show->add_option("--state-dir", args.state_dir, "State directory")->required();
  show->add_option("--id", args.id, "current (default), previous or a sequence number");
  show->callback([&exit_code] { exit_code = RunShow(args); });
  auto* diff = cmd->add_subcommand("diff", "Difference of two calibrations at the working area");
  diff->add_option("--state-dir", args.state_dir, "State directory")->required();
  diff->add_option("--cell", args.cell, "Cell file whose working area is used (default: built-in)");
  diff->add_option("ids", args.ids, "Two ids: current, previous or sequence numbers")->expected(2);
  diff->callback([&exit_code] { exit_code = RunDiff(args); });
  auto* rollback = cmd->add_subcommand("rollback", "Install an earlier calibration again");
  rollback->add_option("--state-dir", args.state_dir, "State directory")->required();
  rollback->add_option("--to", args.to, "previous or a sequence number")->required();
  rollback->callback([&exit_code] { exit_code = RunRollback(args); });
}

}  // namespace mirrorcal::apps
