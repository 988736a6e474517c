#pragma once
// Subcommand registration for the mirrorcal app. Each cmd_*.cpp adds one subcommand to the CLI11
// app and returns the callback's exit code through `exit_code`.
#include <CLI/CLI.hpp>

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "mirrorcal/calib/calibration_file.hpp"
#include "mirrorcal/calib/pose_search.hpp"
#include "mirrorcal/calib/report.hpp"
#include "mirrorcal/datasets/cell.hpp"
#include "mirrorcal/datasets/simulator.hpp"
#include "mirrorcal/studies/study.hpp"
#include "mirrorcal/studies/table1.hpp"

namespace mirrorcal::apps {

/// Registers `mirrorcal demo` (the main job on the simulated cell).
void RegisterDemo(CLI::App& app, int& exit_code);
/// Registers `mirrorcal geometry` (the geometry walkthrough of a cell; --cell, default built in).
void RegisterGeometry(CLI::App& app, int& exit_code);
/// Registers `mirrorcal cell init` (a commented template of a real cell's file; cmd_cell.cpp).
void RegisterCell(CLI::App& app, int& exit_code);
/// Registers `mirrorcal plan-tilts` (the tilts to command for a calibration; cmd_cell.cpp).
void RegisterPlanTilts(CLI::App& app, int& exit_code);
/// Registers `mirrorcal calibrate`.
void RegisterCalibrate(CLI::App& app, int& exit_code);
/// Registers `mirrorcal pose-search`.
void RegisterPoseSearch(CLI::App& app, int& exit_code);
/// The `pose-search --json` document (one object, strings escaped with datasets::JsonString).
std::string PoseSearchJson(const std::string& method, const std::string& cell_name,
                           const std::string& backend_name, const calib::PoseSearchResult& result);

/// A comma-separated list of finite numbers ("0,45.2,51"), as every list flag takes it; throws
/// InputError("<cli>", flag, ...) naming the item that is not a number.
std::vector<double> ParseNumberList(const std::string& text, const std::string& flag);

/// Registers `mirrorcal simulate`.
void RegisterSimulate(CLI::App& app, int& exit_code);
/// Registers `mirrorcal recalibrate` (the nightly job, cmd_recalibrate.cpp).
void RegisterRecalibrate(CLI::App& app, int& exit_code);
/// Registers `mirrorcal calibration history|show|diff|rollback` (cmd_recalibrate.cpp).
void RegisterCalibration(CLI::App& app, int& exit_code);
/// Registers `mirrorcal dataset` (subcommand `eval`).
void RegisterDataset(CLI::App& app, int& exit_code);

/// `mirrorcal simulate` after parsing and validation (cmd_simulate.cpp).
struct SimulateRequest {
  datasets::CellConfig cell;    ///< mirror 0 displaced as requested; sensor seed = seed
  std::string cell_source;      ///< the --cell path or "<built-in default>"
  std::string out_dir;
  std::uint64_t seed = 1;
  std::optional<std::vector<double>> joints_rad;  ///< robot 0, from --joints-deg (radians)
  bool random_motion = false;
  bool auto_tilts = true;        ///< 0 plus datasets::AutoReflectionTilts
  std::vector<double> tilts_rad;  ///< from --tilts-deg (radians) when !auto_tilts
  datasets::RenderOptions render;
  bool truth = true;
  bool overwrite = false;
};
/// Parses `simulate` arguments (without the program and subcommand names). Every problem
/// throws mirrorcal::InputError("<cli>", "--flag", ...) naming the flag ("<args>" for CLI11's
/// own errors such as an unknown flag); a bad --cell file throws naming that file.
SimulateRequest ParseSimulateArgs(const std::vector<std::string>& args);
/// Renders and writes the capture, prints the summary to stdout; returns the exit code.
int RunSimulate(const SimulateRequest& request);

/// Registers `mirrorcal occlusion` (the occlusion-removal job; cmd_occlusion.cpp).
void RegisterOcclusion(CLI::App& app, int& exit_code);
/// Runs `mirrorcal occlusion` with these arguments (without the program and subcommand names);
/// returns the exit code. Bad input throws mirrorcal::InputError naming the file or flag.
int RunOcclusionArgs(const std::vector<std::string>& args);

/// Registers `mirrorcal report` (the calibration report; cmd_report.cpp).
void RegisterReport(CLI::App& app, int& exit_code);
/// `mirrorcal report` after parsing and validation.
struct ReportRequest {
  std::string calibration;     ///< --calibration
  std::string capture_dir;     ///< --capture
  std::string out_dir;         ///< --out
  std::string cell;            ///< --cell ("" : the capture's cell.yaml)
  bool force = false;          ///< --force: overwrite an earlier report's files in out_dir
  bool figures = true;         ///< false with --no-figures
  std::string python;          ///< --python (empty: search, FindPlotPython)
  calib::ReportOptions options;  ///< --gate-mm, --grid-mm
};
/// Parses the arguments after `report`. Every problem throws mirrorcal::InputError naming the
/// flag ("<args>" for CLI11's own errors).
ReportRequest ParseReportArgs(const std::vector<std::string>& args);
/// Checks the inputs and the output directory (before loading anything), computes, writes
/// DIR/report.{json,html}, the CSVs and (through tools/plot_report.py) the PNGs, prints a
/// summary. Returns 0, or 1 when the figures could not be drawn; bad input throws InputError.
int RunReport(const ReportRequest& request);
/// ParseReportArgs then RunReport.
int RunReportArgs(const std::vector<std::string>& args);
/// Registers `mirrorcal apply` (a calibration applied to a capture; cmd_apply.cpp).
void RegisterApply(CLI::App& app, int& exit_code);
/// Runs `mirrorcal apply` with these arguments (without the program and subcommand names);
/// returns the exit code. Bad input throws mirrorcal::InputError naming the file or flag.
int RunApplyArgs(const std::vector<std::string>& args);
/// Registers `mirrorcal transform` (the per-tilt transforms of a calibration; cmd_transform.cpp).
void RegisterTransform(CLI::App& app, int& exit_code);
/// Runs `mirrorcal transform` with these arguments; returns the exit code (output on stdout).
int RunTransformArgs(const std::vector<std::string>& args);

/// Parses a subcommand's arguments (without the program and subcommand names) into `app`, as
/// the Run*Args entry points that tests call do; CLI11's own errors become
/// InputError("<cli>", "<args>", ...) (exit 2 in main.cpp).
void ParseSubcommandArgs(CLI::App& app, const std::vector<std::string>& args);

/// `inner` is `outer` or lies below it (both resolved with std::filesystem::weakly_canonical).
bool PathWithin(const std::string& inner, const std::string& outer);
/// An input of a command, by the flag that named it (for the message).
struct NamedInput {
  std::string flag;   ///< "--cell", "--capture", ...
  std::string path;   ///< "" or "<built-in default>": none (skipped)
};
/// What a command writes at an output path.
enum class OutputKind {
  kFile,       ///< one file (calibrate, apply): refused when it is an input (the same file,
               ///< through any symlink or hard link) or lies inside an input directory
  kDirectory,  ///< a directory written into or replaced (simulate, occlusion, study, dataset
               ///< eval, the nightly state directory): also refused when an input lies inside
               ///< it or it lies inside an input directory
};
/// The one check of every command that writes next to its inputs (issue 12: `--out` naming an
/// input was overwritten): called before anything is loaded or computed. Inputs that do not
/// exist are skipped (their loaders report them). Throws InputError("<cli>", flag, "'OUT' is
/// / holds / lies inside the input FLAG 'PATH' ...") naming both; main.cpp exits 2.
void CheckOutputNotInput(const std::string& out, const std::string& flag,
                         const std::vector<NamedInput>& inputs, OutputKind kind);

/// Checks that a calibration belongs to this cell: its mirror exists, the sensor matches, and
/// the calibrated plane lies within 10 deg and 250 mm of that mirror's nominal plane (a
/// calibration of another cell does not). Throws InputError(path, field) otherwise.
void CheckCalibrationMatchesCell(const calib::LoadedCalibration& c, const std::string& path,
                                 const datasets::CellConfig& cell, const std::string& cell_path);

/// Registers `mirrorcal study` (poses, mirror-angle, merge; cmd_study.cpp).
void RegisterStudy(CLI::App& app, int& exit_code);

/// `mirrorcal study ...` after parsing and validation (cmd_study.cpp).
struct StudyRequest {
  enum class Action { kRun, kMerge, kHelp };
  Action action = Action::kRun;
  studies::StudyOptions options;   ///< kRun: kind from the subcommand, shard from --shard
  bool table1 = false;              ///< kRun of `study table1` (options in table1_options)
  studies::Table1Options table1_options;
  datasets::CellConfig cell;        ///< kRun: --cell or the built-in default
  std::string cell_source;
  std::string out_dir;              ///< --out
  std::vector<std::string> shard_dirs;  ///< kMerge: the positional directories
  bool plot = false;                ///< --plot
  std::string python;               ///< --python (empty: search)
  bool progress = true;             ///< false with --no-progress (also off without a terminal)
  bool verbose = false;             ///< --verbose: print the calibrations' warnings
  std::string help_text;            ///< kHelp
};
/// Parses the arguments after `study` (starting with the subcommand). Every problem throws
/// mirrorcal::InputError("<cli>", "--flag", ...) naming the flag ("<args>" for CLI11's own
/// errors, whose message names the flag).
StudyRequest ParseStudyArgs(const std::vector<std::string>& args);
/// Runs or merges, prints the tables to stdout, writes --out; returns the exit code.
int RunStudyRequest(const StudyRequest& request);
/// plot_study.py in ../share/mirrorcal relative to the running binary (installed from
/// tools/plot_study.py; env MIRRORCAL_PLOT_SCRIPT overrides it). "" if that cannot be resolved.
std::string PlotScriptPath();
/// The first interpreter that imports matplotlib: `preferred` only when given, else env
/// MIRRORCAL_PYTHON, the build-time MIRRORCAL_PYTHON, /usr/bin/python3, python3. "" if none.
std::string FindPlotPython(const std::string& preferred = "");

}  // namespace mirrorcal::apps
