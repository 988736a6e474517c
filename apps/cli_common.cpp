// Helpers shared by the commands (declared in commands.hpp): the path and calibration checks of
// the commands that take a cell, a calibration and output paths (occlusion, apply).
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <iomanip>
#include <sstream>

#include "commands.hpp"
#include "mirrorcal/calib/calibration_file.hpp"
#include "mirrorcal/datasets/cell.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/mirror.hpp"

namespace mirrorcal::apps {

namespace fs = std::filesystem;

// `inner` is `outer` or lies below it.
void ParseSubcommandArgs(CLI::App& app, const std::vector<std::string>& args) {
  std::vector<std::string> reversed(args.rbegin(), args.rend());  // CLI11 consumes from the back
  try {
    app.parse(reversed);
  } catch (const CLI::ParseError& e) {
    throw InputError("<cli>", "<args>", e.what());
  }
}

bool PathWithin(const std::string& inner, const std::string& outer) {
  std::error_code ec;
  const fs::path i = fs::weakly_canonical(inner, ec), o = fs::weakly_canonical(outer, ec);
  auto it = i.begin();
  for (auto ot = o.begin(); ot != o.end(); ++ot, ++it) {
    if (ot->empty()) continue;  // trailing separator
    if (it == i.end() || *it != *ot) return false;
  }
  return true;
}

void CheckOutputNotInput(const std::string& out, const std::string& flag,
                         const std::vector<NamedInput>& inputs, OutputKind kind) {
  if (out.empty()) throw InputError("<cli>", flag, "must not be empty");
  std::error_code ec;
  for (const NamedInput& in : inputs) {
    if (in.path.empty() || in.path == "<built-in default>" || !fs::exists(in.path, ec)) continue;
    const std::string what = "the input " + in.flag + " '" + in.path + "'";
    std::error_code e2;
    if (fs::exists(out, e2) && fs::equivalent(out, in.path, e2) && !e2)
      throw InputError("<cli>", flag, "'" + out + "' is " + what + "; refusing to overwrite it");
    if (fs::is_directory(in.path, e2) && PathWithin(out, in.path))
      throw InputError("<cli>", flag,
                       "'" + out + "' lies inside " + what +
                           " (inputs are never modified); write the output elsewhere");
    if (kind == OutputKind::kDirectory && PathWithin(in.path, out))
      throw InputError("<cli>", flag,
                       "'" + out + "' holds " + what +
                           " (the output directory is written into; inputs are never modified); "
                           "write the output elsewhere");
  }
}

// Checks that a calibration belongs to this cell: its mirror exists, the sensor matches, and the
// calibrated plane lies near that mirror's nominal one (a calibration of another cell does not).
void CheckCalibrationMatchesCell(const calib::LoadedCalibration& c, const std::string& path,
                                 const datasets::CellConfig& cell, const std::string& cell_path) {
  const int n = static_cast<int>(cell.mirrors.size());
  if (c.mirror_index < 0 || c.mirror_index >= n)
    throw InputError(path, "inputs.mirror_index",
                     "calibrates mirror " + std::to_string(c.mirror_index) + ", but the cell " +
                         cell_path + " has " + std::to_string(n) + " mirror(s)");
  if (!c.sensor_id.empty() && c.sensor_id != cell.sensor.id)
    throw InputError(path, "inputs.sensor_id",
                     "'" + c.sensor_id + "' is not the cell's main sensor '" + cell.sensor.id + "'");
  const geometry::MirrorRectangle nominal = datasets::NominalMirror(cell, c.mirror_index);
  const double angle_deg =
      std::acos(std::min(1.0, std::abs(c.plane.n.dot(nominal.normal.normalized())))) * kRadToDeg;
  const double offset_m = std::abs(c.plane.SignedDistance(nominal.center));
  constexpr double kMaxAngleDeg = 10.0, kMaxOffsetM = 0.25;
  if (angle_deg > kMaxAngleDeg || offset_m > kMaxOffsetM) {
    std::ostringstream os;
    os << std::fixed << std::setprecision(2) << "the calibrated plane is " << angle_deg
       << " deg and " << offset_m * 1e3 << " mm from mirror " << c.mirror_index << " of "
       << cell_path << " (at most " << kMaxAngleDeg << " deg and " << kMaxOffsetM * 1e3
       << " mm): a calibration of another cell or mirror";
    throw InputError(path, "mirror", os.str());
  }
  // The fusion corrects the returns for the cell's glass; a plane calibrated for another glass
  // (or none) is another surface's estimate.
  const geometry::MirrorGlass cell_glass =
      cell.mirrors[c.mirror_index].glass.value_or(geometry::MirrorGlass{});
  auto describe = [](const geometry::MirrorGlass& g) {
    if (!g.enabled()) return std::string("none (first-surface)");
    std::ostringstream os;
    os << g.thickness_m * 1e3 << " mm, n " << g.refractive_index << ", n_g " << g.group_index;
    return os.str();
  };
  const geometry::MirrorGlass& g = c.mirror_glass;
  if (g.enabled() != cell_glass.enabled() ||
      (g.enabled() && (std::abs(g.thickness_m - cell_glass.thickness_m) > 1e-9 ||
                       std::abs(g.refractive_index - cell_glass.refractive_index) > 1e-9 ||
                       std::abs(g.group_index - cell_glass.group_index) > 1e-9)))
    throw InputError(path, "mirror.glass",
                     "calibrated for glass " + describe(g) + ", but mirrors[" +
                         std::to_string(c.mirror_index) + "].glass of " + cell_path + " is " +
                         describe(cell_glass) + ": recalibrate with this cell");
}

}  // namespace mirrorcal::apps
