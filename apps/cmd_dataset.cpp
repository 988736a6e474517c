// `mirrorcal dataset eval`: generate the paper's evaluation set from the simulator
// (docs/datasets.md). Generated on demand into a build folder; never committed.
#include <chrono>
#include <iomanip>
#include <iostream>

#include "commands.hpp"
#include "mirrorcal/datasets/cell.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/datasets/eval_set.hpp"

namespace mirrorcal::apps {

void RegisterDataset(CLI::App& app, int& exit_code) {
  auto* cmd = app.add_subcommand("dataset", "Generate simulated data sets");
  cmd->require_subcommand(1);
  auto* eval = cmd->add_subcommand("eval", "The evaluation set: scenes x frames of occluded boxes");
  static std::string out, cell_path;
  static datasets::EvalSetOptions o;
  static bool no_noise = false;
  eval->add_option("--out", out, "Output directory")->required();
  eval->add_option("--cell", cell_path, "Cell file (default: the built-in default cell)");
  eval->add_option("--frames", o.frames, "Frames per scene")->capture_default_str();
  eval->add_option("--scenes", o.scenes, "Scenes (first half easy, rest hard)")
      ->capture_default_str();
  eval->add_option("--seed", o.seed, "Seed of every random choice")->capture_default_str();
  eval->add_option("--decimation", o.decimation, "Render every n-th pixel")->capture_default_str();
  eval->add_option("--reflection-tilts", o.reflection_tilts, "Reflection scans per frame")
      ->capture_default_str();
  eval->add_option("--threads", o.num_threads, "Simulator threads (0 = all cores)")
      ->capture_default_str();
  eval->add_flag("--no-noise", no_noise, "Noiseless ranges");
  eval->add_flag("--force,--overwrite", o.overwrite, "Replace an existing eval set directory");
  eval->callback([&exit_code] {
    o.noise = !no_noise;
    CheckOutputNotInput(out, "--out", {{"--cell", cell_path}}, OutputKind::kDirectory);
    const datasets::CellConfig cell =
        cell_path.empty() ? datasets::DefaultCell() : datasets::LoadCell(cell_path);
    const auto t0 = std::chrono::steady_clock::now();
    const datasets::EvalSetSummary s = datasets::GenerateEvalSet(cell, out, o);
    const double sec =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::size_t frames = 0, attempts = 0;
    for (const auto& sc : s.scenes) {
      frames += sc.frames.size();
      for (const auto& f : sc.frames) attempts += static_cast<std::size_t>(f.pose_attempts);
    }
    std::cout << "eval set " << out << ": " << s.scenes.size() << " scenes, " << frames
              << " frames, " << s.total_points << " points, decimation " << o.decimation
              << ", seed " << o.seed << "\n";
    for (const auto& sc : s.scenes)
      std::cout << "  " << sc.dir << ": " << (sc.hard ? "hard" : "easy") << ", "
                << sc.boxes.size() << " boxes\n";
    std::cout << "second sensor: "
              << (s.default_second_sensor ? "default (the cell has none; see docs/datasets.md)"
                                          : "from the cell")
              << "\nBEV masks: " << s.grid.width_px << "x" << s.grid.height_px << " px at "
              << s.grid.resolution_m * 1e3 << " mm/px, origin (" << s.grid.origin_m.x() << ", "
              << s.grid.origin_m.y() << ") m in W\n"
              << std::fixed << std::setprecision(1) << "time: " << sec << " s ("
              << std::setprecision(3) << sec / static_cast<double>(frames) << " s/frame, "
              << attempts << " candidate poses)\n";
    exit_code = 0;
  });
}

}  // namespace mirrorcal::apps
