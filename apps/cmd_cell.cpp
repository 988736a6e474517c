// `mirrorcal cell init`: a commented template of a real cell's file (physical keys only), and
// `mirrorcal plan-tilts`: the tilts to command for a calibration of a cell (docs/cell.md).
#include <cmath>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <optional>
#include <sstream>

#include "commands.hpp"
#include "mirrorcal/datasets/file_io.hpp"
#include "mirrorcal/datasets/simulated_calibration.hpp"
#include "mirrorcal/geometry/aiming.hpp"
#include "mirrorcal/geometry/error.hpp"

namespace mirrorcal::apps {
namespace {

constexpr const char* kCli = "<cli>";

// Mirror i of the template: 0 on the -x wall, 1 on the +x wall, reflecting side toward the
// sensor. The tilt unit turns about y_B only, so the reflection rays to a target stay in the
// x-z plane through it: a mirror must stand on a wall facing x, and one per wall serves a target.
std::string TemplateMirror(int i) {
  const bool minus_x = i == 0;
  std::ostringstream os;
  os << "  - id: mirror" << i << "\n"
     << "    center_m: [" << (minus_x ? "-1.2" : "1.2")
     << ", 0.0, 1.1]    # MEASURE: rectangle centre in B, metres\n"
     << "    normal: [" << (minus_x ? "1.0" : "-1.0")
     << ", 0.0, 0.0]      # MEASURE: reflecting side's unit normal in B, toward the sensor\n"
     << "    width_axis: [0.0, 1.0, 0.0]  # unit in-plane width direction u in B (height: v = "
        "normal x u)\n"
     << "    size_m: [0.9, 1.2]          # MEASURE: [width along u, height along v], metres\n";
  return os.str();
}

std::string CellTemplate(int mirrors) {
  std::ostringstream os;
  os << R"(# mirrorcal cell file for a real cell: the physical description only (docs/cell.md and
# docs/real-cell.md). Every value below is a placeholder (the built-in default cell): replace the
# ones marked MEASURE with your cell's, with a tape and a level. The initialisation forgives
# about +-15 deg and +-50 mm on a mirror; the sensor's intrinsics come from its datasheet.
#
# Frames: B = the sensor's optical frame at zero tilt (x right, y down = image rows, z along the
# optical axis). W = world, z up, the floor is z_W = 0. Mirrors are given in B, robots in W.
# Units are in the key names: _m metres, _deg degrees, _px pixels.
# The simulator's keys (noise, seeds, boxes, reflectance) are not needed: they have defaults and
# go in an optional `simulation:` block (docs/cell.md).

name: my_cell

sensor:
  id: main                    # the sensor_id of the scans in your captures
  resolution_px: [1280, 1024] # [width, height] of the depth image, pixels
  fov_deg: [60.0, 50.0]       # [horizontal, vertical] field of view, degrees (datasheet)
  range_m: [0.3, 4.5]         # [min, max] range with a return, metres (datasheet)
  height_m: 2.1               # MEASURE: optical centre above the floor, metres
  # range_noise_exponent: 2.0 # range noise ~ L^p: 2 stereo / structured light (the default),
  #                           # 1 or less for time of flight (datasheet: noise against distance)
  # A sensor that does not look straight down: replace height_m by its mount, T_world_base
  # (B into W). Straight down (image x along x_W) is rpy_deg [180, 0, 0].
  # mounting:
  #   position_m: [0.0, 0.0, 2.1]   # optical centre in W, metres
  #   rpy_deg: [180.0, 15.0, 0.0]   # R_world_base = Rz(yaw) Ry(pitch) Rx(roll), degrees
  #   # or rotation: [[1, 0, 0], [0, -1, 0], [0, 0, -1]]  (rows of R_world_base)

tilt:
  r_m: 0.06                   # MEASURE: tilt radius, axis (parallel to y_B) to optical centre, metres
  tilt_limits_deg: [-60.0, 60.0]  # [min, max] commanded angle, degrees (+ turns toward -x_B)
  resolution_deg: 0.01286     # commanded-angle step, degrees (FLIR PTU-E46); 0 = continuous

mirrors:
)";
  for (int i = 0; i < mirrors; ++i) os << TemplateMirror(i);
  os << R"(
robots:
  - id: robot0
    base_position_m: [0.0, 0.0, 0.0]   # MEASURE: robot base origin in W, metres (on the floor)
    base_yaw_deg: 0.0                  # MEASURE: base rotation about z_W, degrees
    joints_deg: [0.0, 20.0, 100.0, 0.0, 60.0, 0.0]  # the calibration pose, joints 1..6, degrees

# Nothing but the robot stands higher than this above the floor, metres (the paper's height
# threshold). Without it: the robots' base boxes + 5 cm.
height_threshold_m: 0.30
)";
  return os.str();
}

int RunCellInit(const std::string& out, int mirrors, bool force) {
  namespace fs = std::filesystem;
  if (out.empty()) throw InputError(kCli, "--out", "required");
  if (mirrors < 1 || mirrors > 2)
    throw InputError(kCli, "--mirrors",
                     "must be 1 or 2 (the tilt unit turns about y_B: one mirror on the -x wall, "
                     "one on the +x wall)");
  std::error_code ec;
  if (fs::is_directory(out, ec)) throw InputError(kCli, "--out", out + " is a directory");
  if (!force && fs::exists(out, ec))
    throw InputError(kCli, "--out", out + " exists (pass --force to replace it)");
  const std::string text = CellTemplate(mirrors);
  datasets::ParseCell(text, out);  // the template must load as it is
  datasets::WriteFileAtomically(out, text);
  std::cout << "wrote " << out << " (" << mirrors << " mirror" << (mirrors > 1 ? "s" : "")
            << "): replace the values marked MEASURE, then `mirrorcal plan-tilts --cell " << out
            << "`\n";
  return 0;
}

struct MirrorPlan {
  std::string id;
  bool ok = false;
  std::string reason;          // when !ok
  double aim_rad = 0.0;        // exact tilt that sees the target through the mirror plane
  std::vector<double> tilts;   // the ones to command (quantised)
  bool through_rectangle = false;
  double incidence_rad = 0.0;
};

std::string Num(double v, int precision) {
  std::ostringstream os;
  os << std::setprecision(precision) << v;
  return os.str();
}

int RunPlanTilts(const std::string& cell_path, int count, double spacing_deg, bool json,
                 int mirror_index, const std::string& mirror_plane) {
  if (cell_path.empty()) throw InputError(kCli, "--cell", "required");
  // --mirror-plane: plan mirror --mirror-index only, through that plane (a coarse or calibrated
  // estimate, e.g. the one a failed calibration prints) instead of the nominal one.
  std::optional<geometry::Plane> plane;
  if (!mirror_plane.empty()) {
    const std::vector<double> v = ParseNumberList(mirror_plane, "--mirror-plane");
    if (v.size() != 4) throw InputError(kCli, "--mirror-plane", "need exactly 4 values nx,ny,nz,d");
    const Vec3 n(v[0], v[1], v[2]);
    if (!(n.allFinite() && std::isfinite(v[3]) && std::abs(n.norm() - 1.0) < 1e-3))
      throw InputError(kCli, "--mirror-plane", "n must be a finite unit vector (within 1e-3; it is normalised) and d finite");
    plane = geometry::Plane{n.normalized(), v[3]};
  }
  if (count < 1 || count > 20) throw InputError(kCli, "--count", "must be in [1, 20]");
  if (!(spacing_deg >= 0.0 && spacing_deg <= 30.0))
    throw InputError(kCli, "--spacing-deg", "must be in [0, 30]");
  const datasets::CellConfig cell = datasets::LoadCell(cell_path);
  const datasets::SceneState state = datasets::SceneState::FromCell(cell);
  const geometry::TiltUnitModel tilt = cell.tilt.Nominal();
  const Vec3 X_t = datasets::OccludedTarget(cell, state);
  std::vector<MirrorPlan> plans;
  if (plane && (mirror_index < 0 || mirror_index >= static_cast<int>(cell.mirrors.size())))
    throw InputError(kCli, "--mirror-index",
                     "the cell has " + std::to_string(cell.mirrors.size()) + " mirror(s)");
  for (int k = 0; k < static_cast<int>(cell.mirrors.size()); ++k) {
    if (plane && k != mirror_index) continue;
    MirrorPlan p;
    p.id = cell.mirrors[k].id;
    const geometry::MirrorRectangle mirror =
        plane ? datasets::MirrorOnPlane(cell, k, *plane) : datasets::NominalMirror(cell, k);
    const auto theta = geometry::ReflectionTiltAngle(tilt, mirror.plane(), X_t);
    if (!theta) {
      p.reason = "no tilt within the limits aims at the target through this mirror's plane";
    } else {
      p.aim_rad = *theta;
      p.tilts = plane ? datasets::AutoReflectionTilts(cell, state, *plane, count,
                                                      spacing_deg * kDegToRad, k)
                      : datasets::AutoReflectionTilts(cell, state, count, spacing_deg * kDegToRad, k);
      const Vec3 X_tv = geometry::VirtualTarget(mirror.plane(), X_t);
      const geometry::MirrorRayCheck ray =
          geometry::CheckReflectionRay(tilt, p.tilts.front(), mirror, X_tv);
      p.through_rectangle = ray.hits;
      p.incidence_rad = ray.incidence_rad;
      p.ok = ray.hits;
      if (!ray.hits) p.reason = "the ray to the target misses the mirror rectangle";
    }
    plans.push_back(p);
  }
  bool all_ok = true;
  std::vector<double> command = {0.0};
  for (const MirrorPlan& p : plans) {
    all_ok = all_ok && p.ok;
    if (p.ok) command.insert(command.end(), p.tilts.begin(), p.tilts.end());
  }
  const Vec3 X_w = Apply(cell.T_world_base(), X_t);
  if (json) {
    std::ostringstream os;
    auto list = [&](const std::vector<double>& v) {
      std::string s = "[";
      for (std::size_t i = 0; i < v.size(); ++i) s += (i ? ", " : "") + Num(v[i] * kRadToDeg, 10);
      return s + "]";
    };
    os << "{\n  \"success\": " << (all_ok ? "true" : "false") << ",\n  \"cell\": " << datasets::JsonString(cell.name) << ",\n"
       << "  \"target_world_m\": [" << Num(X_w.x(), 10) << ", " << Num(X_w.y(), 10) << ", "
       << Num(X_w.z(), 10) << "],\n"
       << "  \"tilt_resolution_deg\": " << Num(cell.tilt.resolution_rad * kRadToDeg, 10) << ",\n"
       << "  \"mirrors\": [";
    for (std::size_t i = 0; i < plans.size(); ++i) {
      const MirrorPlan& p = plans[i];
      os << (i ? "," : "") << "\n    {\"id\": " << datasets::JsonString(p.id)
         << ", \"ok\": " << (p.ok ? "true" : "false");
      if (!p.reason.empty()) os << ", \"reason\": " << datasets::JsonString(p.reason);
      if (!p.tilts.empty())
        os << ", \"aim_tilt_deg\": " << Num(p.aim_rad * kRadToDeg, 10)
           << ", \"tilts_deg\": " << list(p.tilts)
           << ", \"incidence_deg\": " << Num(p.incidence_rad * kRadToDeg, 6);
      os << "}";
    }
    os << "\n  ],\n  \"command_tilts_deg\": " << list(command) << "\n}\n";
    std::cout << os.str();
  } else {
    std::cout << std::fixed << "tilt plan for cell '" << cell.name << "' (" << cell_path << ")\n"
              << std::setprecision(3) << "  target: the floor under robot "
              << (cell.robots.empty() ? std::string("(none: under the sensor)") : cell.robots[0].id)
              << ", W (" << X_w.x() << ", " << X_w.y() << ", " << X_w.z() << ") m\n"
              << std::setprecision(5) << "  tilt step " << cell.tilt.resolution_rad * kRadToDeg
              << " deg, limits [" << cell.tilt.min_angle_rad * kRadToDeg << ", "
              << cell.tilt.max_angle_rad * kRadToDeg << "] deg\n"
              << "  direct scan: 0 deg\n";
    for (const MirrorPlan& p : plans) {
      std::cout << "  " << p.id << ": ";
      if (p.tilts.empty()) {
        std::cout << "NO TILT (" << p.reason << ")\n";
        continue;
      }
      std::cout << "aim " << std::setprecision(4) << p.aim_rad * kRadToDeg
                << " deg; command";
      for (double t : p.tilts) std::cout << " " << std::setprecision(5) << t * kRadToDeg;
      std::cout << " deg (quantised); incidence " << std::setprecision(1)
                << p.incidence_rad * kRadToDeg << " deg"
                << (p.ok ? "" : "; WARNING: " + p.reason) << "\n";
    }
    std::cout << "command tilts (deg):";
    for (double t : command) std::cout << " " << std::setprecision(5) << t * kRadToDeg;
    std::cout << "\n";
  }
  return all_ok ? 0 : 1;
}

}  // namespace

void RegisterCell(CLI::App& app, int& exit_code) {
  auto* cell = app.add_subcommand("cell", "Cell files: `cell init` writes a real cell's template");
  cell->require_subcommand(1);
  auto* init = cell->add_subcommand("init", "Write a commented template of a real cell's file");
  static std::string out;
  static int mirrors = 1;
  static bool force = false;
  init->add_option("--out", out, "Cell file to write (CELL.yaml)")->required();
  init->add_option("--mirrors", mirrors, "Mirrors in the template: 1 (-x wall) or 2 (and +x wall)");
  init->add_flag("--force", force, "Replace an existing file");
  init->callback([&exit_code] { exit_code = RunCellInit(out, mirrors, force); });
}

void RegisterPlanTilts(CLI::App& app, int& exit_code) {
  auto* cmd = app.add_subcommand(
      "plan-tilts", "Print the tilts to command for a calibration of a cell (direct + per mirror)");
  static std::string cell_path;
  static int count = 2;
  static double spacing_deg = 6.0;
  static bool json = false;
  static int mirror_index = 0;
  static std::string mirror_plane;
  cmd->add_option("--cell", cell_path, "Cell file")->required();
  cmd->add_option("--mirror-plane", mirror_plane,
                  "Aim through this plane of B, \"nx,ny,nz,d\" (n.X + d = 0; e.g. the coarse "
                  "estimate a failed calibration prints) instead of the nominal mirror");
  cmd->add_option("--mirror-index", mirror_index, "The mirror --mirror-plane is (default 0)");
  cmd->add_option("--count", count, "Reflection tilts per mirror (1..20)");
  cmd->add_option("--spacing-deg", spacing_deg,
                  "Step between a mirror's tilts, toward the mirror centre (degrees)");
  cmd->add_flag("--json", json, "Print the plan as JSON (bad input: main.cpp's error object)");
  cmd->callback([&exit_code] {
    exit_code = RunPlanTilts(cell_path, count, spacing_deg, json, mirror_index, mirror_plane);
  });
}

}  // namespace mirrorcal::apps
