#pragma once
// Subcommand registration for the mirrorcal app. Each cmd_*.cpp adds one subcommand to the CLI11
// app and returns the callback's exit code through `exit_code`.
#include <CLI/CLI.hpp>

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "mirrorcal/datasets/cell.hpp"
#include "mirrorcal/datasets/simulator.hpp"

namespace mirrorcal::apps {

/// Registers `mirrorcal demo`.
void RegisterDemo(CLI::App& app, int& exit_code);
/// Registers `mirrorcal pose-search`.
void RegisterPoseSearch(CLI::App& app, int& exit_code);

/// Registers `mirrorcal simulate`.
void RegisterSimulate(CLI::App& app, int& exit_code);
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
  bool auto_tilts = true;        ///< 0 plus pipeline::AutoReflectionTilts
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

}  // namespace mirrorcal::apps
