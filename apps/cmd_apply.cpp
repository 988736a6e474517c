// `mirrorcal apply`: applies a calibration to a capture. Every reflection scan is unreflected
// through the calibrated mirror (X_B = H_m H_S(theta, r) p) and fused with the direct scans into
// one cloud in the base or world frame, each point tagged by its source, mirror and scan
// (pipeline::WriteFusedCloud; docs/apply.md). Every path is checked before anything is loaded;
// inputs are never overwritten; an existing --out is replaced only with --force. Bad input exits
// 2 (main.cpp) naming the file and the field.
#include <cctype>
#include <cstdint>
#include <filesystem>
#include <iostream>
#include <sstream>

#include "commands.hpp"
#include "mirrorcal/calib/calibration_file.hpp"
#include "mirrorcal/datasets/capture_io.hpp"
#include "mirrorcal/datasets/cell.hpp"
#include "mirrorcal/datasets/file_io.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/pipeline/fusion.hpp"

namespace mirrorcal::apps {

namespace {

namespace fs = std::filesystem;
const char* const kCli = "<cli>";
constexpr const char* kBuiltInCell = "<built-in default>";

// The raw flag values, as CLI11 fills them.
struct ApplyFlags {
  std::string calibration, capture, out, cell, frame = "world";
  bool json = false, force = false;
};

void AddApplyOptions(CLI::App& cmd, ApplyFlags& f) {
  cmd.add_option("--calibration", f.calibration, "Calibration file (YAML, docs/formats.md)")
      ->required();
  cmd.add_option("--capture", f.capture, "Capture directory to apply it to (docs/formats.md)")
      ->required();
  cmd.add_option("--out", f.out, "Fused cloud to write: .ply or .pcd (fields: docs/formats.md)")
      ->required();
  cmd.add_option("--cell", f.cell,
                 "Cell file (default: the calibration's inputs.cell): the world frame, the "
                 "mirror's nominal rectangle");
  cmd.add_option("--frame", f.frame, "Frame of the output: world (default) or base");
  cmd.add_flag("--force,--overwrite", f.force, "Replace an existing --out file");
  cmd.add_flag("--json", f.json, "Print the summary as JSON");
}

struct Request {
  std::string calibration_path, capture_dir, out, cell_path;
  bool json = false;
  pipeline::FusionFrame frame = pipeline::FusionFrame::kWorld;
};

// Every argument and path, before anything is loaded.
Request Resolve(const ApplyFlags& f) {
  Request r;
  r.frame = pipeline::ParseFusionFrame(f.frame, "--frame");
  r.json = f.json;
  r.calibration_path = f.calibration;
  r.capture_dir = f.capture;
  r.out = f.out;
  std::error_code ec;
  if (!fs::is_regular_file(f.calibration, ec))
    throw InputError(f.calibration, "<file>", "calibration file cannot be read (--calibration)");
  if (!fs::is_directory(f.capture, ec))
    throw InputError(f.capture, "<dir>", "capture directory cannot be read (--capture)");
  if (!fs::is_regular_file(fs::path(f.capture) / datasets::kCaptureManifestName, ec))
    throw InputError(f.capture, "<dir>",
                     std::string("holds no ") + datasets::kCaptureManifestName +
                         ": not a capture directory (--capture)");
  // The cell: --cell, else the one the calibration was computed in.
  r.cell_path = f.cell;
  if (r.cell_path.empty()) {
    r.cell_path = calib::LoadCalibrationFile(f.calibration).cell;
    if (r.cell_path.empty())
      throw InputError(f.calibration, "inputs.cell", "missing: pass the cell file with --cell");
  }
  if (r.cell_path != kBuiltInCell && !fs::is_regular_file(r.cell_path, ec))
    throw InputError(r.cell_path, "<file>",
                     f.cell.empty() ? "the calibration's inputs.cell cannot be read (relative "
                                      "paths are relative to where calibrate ran); pass --cell"
                                    : "cell file cannot be read (--cell)");
  // The output: a cloud file, in an existing directory, never an input.
  std::string ext = fs::path(f.out).extension().string();
  for (char& c : ext) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  if (ext != ".ply" && ext != ".pcd")
    throw InputError(kCli, "--out", "'" + f.out + "' must end in .ply or .pcd");
  const fs::path parent = fs::path(f.out).has_parent_path() ? fs::path(f.out).parent_path() : ".";
  if (!fs::is_directory(parent, ec))
    throw InputError(kCli, "--out", "directory '" + parent.string() + "' does not exist");
  if (fs::is_directory(f.out, ec)) throw InputError(kCli, "--out", f.out + " is a directory");
  CheckOutputNotInput(f.out, "--out",
                      {{"--capture", f.capture}, {"--calibration", f.calibration},
                       {"--cell", r.cell_path == kBuiltInCell ? std::string() : r.cell_path}},
                      OutputKind::kFile);
  if (!f.force && fs::exists(f.out, ec))
    throw InputError(kCli, "--out", f.out + " exists (pass --force to replace it)");
  return r;
}

std::string Summary(const Request& r, const pipeline::FusedCloud& fused,
                    const datasets::Capture& capture, std::size_t nan_dropped) {
  std::ostringstream os;
  const char* frame = pipeline::FusionFrameName(fused.frame);
  if (r.json) {
    os << "{\"command\": \"apply\", \"success\": true, \"calibration\": " << datasets::JsonString(r.calibration_path)
       << ", \"capture\": " << datasets::JsonString(r.capture_dir)
       << ", \"cell\": " << datasets::JsonString(r.cell_path)
       << ", \"out\": " << datasets::JsonString(r.out) << ", \"frame\": \"" << frame
       << "\", \"mirror_index\": " << fused.mirror_index << ", \"scans\": " << capture.scans.size()
       << ", \"skipped_scans\": " << fused.skipped_scans
       << ", \"nan_points_dropped\": " << nan_dropped << ", \"points\": " << fused.points.cols()
       << ", \"counts\": {";
    for (int s = 0; s < 4; ++s)
      os << (s ? ", " : "") << "\"" << pipeline::PointSourceName(static_cast<pipeline::PointSource>(s))
         << "\": " << fused.counts[s];
    os << "}}\n";
    return os.str();
  }
  os << "mirrorcal apply: " << fused.points.cols() << " points in the " << frame << " frame from "
     << capture.scans.size() << " scan(s), mirror " << fused.mirror_index << "\n";
  static const char* const kWhat[4] = {"direct scans", "via the mirror, unreflected",
                                       "seen directly in tilted scans", "second sensor"};
  for (int s = 0; s < 4; ++s)
    os << "  source " << s << " " << pipeline::PointSourceName(static_cast<pipeline::PointSource>(s))
       << ": " << fused.counts[s] << " (" << kWhat[s] << ")\n";
  if (fused.skipped_scans > 0)
    os << "  skipped " << fused.skipped_scans << " scan(s) of sensors the cell does not know\n";
  if (nan_dropped > 0)
    os << "  dropped " << nan_dropped << " NaN points of unorganised clouds on load\n";
  os << "  written: " << r.out << "\n";
  return os.str();
}

int Run(const Request& r) {
  const calib::LoadedCalibration calibration = calib::LoadCalibrationFile(r.calibration_path);
  const datasets::CellConfig cell =
      r.cell_path == kBuiltInCell ? datasets::DefaultCell() : datasets::LoadCell(r.cell_path);
  CheckCalibrationMatchesCell(calibration, r.calibration_path, cell, r.cell_path);
  const datasets::Capture capture = datasets::LoadCapture(r.capture_dir);
  std::size_t nan_dropped = 0;
  for (const datasets::Scan& s : capture.scans) nan_dropped += s.nan_points_dropped;
  pipeline::FusionOptions o;
  o.frame = r.frame;
  o.mirror_index = calibration.mirror_index;
  o.encoder_zero_offset_rad = calibration.encoder_zero_offset_rad;
  const pipeline::FusedCloud fused =
      pipeline::FuseCapture(cell, capture, calibration.plane, calibration.tilt_radius_m, o);
  if (fused.points.cols() == 0)
    throw InputError(r.capture_dir, "scans", "no finite point of a known sensor to apply it to");
  pipeline::WriteFusedCloud(r.out, fused);
  std::cout << Summary(r, fused, capture, nan_dropped);
  return 0;
}

}  // namespace

int RunApplyArgs(const std::vector<std::string>& args) {
  CLI::App app{"apply"};
  ApplyFlags f;
  AddApplyOptions(app, f);
  ParseSubcommandArgs(app, args);
  return Run(Resolve(f));
}

void RegisterApply(CLI::App& app, int& exit_code) {
  auto* cmd = app.add_subcommand(
      "apply", "Apply a calibration to a capture: unreflect and fuse, points tagged by source");
  static ApplyFlags flags;
  AddApplyOptions(*cmd, flags);
  cmd->callback([&exit_code] { exit_code = Run(Resolve(flags)); });
}

}  // namespace mirrorcal::apps
