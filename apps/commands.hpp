#pragma once
// Subcommand registration for the mirrorcal app. Each cmd_*.cpp adds one subcommand to the CLI11
// app and returns the callback's exit code through `exit_code`.
#include <CLI/CLI.hpp>

namespace mirrorcal::apps {

/// Registers `mirrorcal demo`.
void RegisterDemo(CLI::App& app, int& exit_code);

}  // namespace mirrorcal::apps
