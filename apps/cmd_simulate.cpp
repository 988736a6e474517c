// `mirrorcal simulate`: render a capture of a simulated cell (docs/datasets.md). The direct scan
// and reflection scans are written as a capture directory (docs/formats.md); the simulator's
// ground truth goes into separate files beside the clouds, never into the capture itself.
#include <cmath>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <sstream>

#include <yaml-cpp/yaml.h>

#include "commands.hpp"
#include "mirrorcal/datasets/capture_io.hpp"
#include "mirrorcal/datasets/document.hpp"
#include "mirrorcal/datasets/file_io.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/datasets/simulated_calibration.hpp"
#include "mirrorcal/datasets/eval_set.hpp"

namespace mirrorcal::apps {

namespace {

const char* const kCli = "<cli>";

// The raw flag values, as CLI11 fills them.
struct SimulateFlags {
  std::string cell, out, shift_mm, joints_deg, tilts_deg, tilts;
  std::uint64_t seed = 1;
  double rot_h_deg = 0.0, rot_v_deg = 0.0;
  bool random_motion = false, no_noise = false, truth = true, overwrite = false;
  int decimation = 1;
  CLI::Option* rot_h = nullptr;
  CLI::Option* rot_v = nullptr;
  CLI::Option* shift = nullptr;
};

void AddSimulateOptions(CLI::App& cmd, SimulateFlags& f) {
  cmd.add_option("--cell", f.cell, "Cell file (default: the built-in default cell)");
  cmd.add_option("--out", f.out, "Capture directory to write")->required();
  cmd.add_option("--seed", f.seed, "Sensor noise seed, and the seed of --random-motion");
  f.rot_h = cmd.add_option("--mirror-rot-h-deg", f.rot_h_deg,
                           "True mirror 0 rotation about its horizontal axis (deg)");
  f.rot_v = cmd.add_option("--mirror-rot-v-deg", f.rot_v_deg,
                           "True mirror 0 rotation about its vertical axis (deg)");
  f.shift = cmd.add_option("--mirror-shift-mm", f.shift_mm,
                           "True mirror 0 translation in B, \"dx,dy,dz\" (mm; use = for a "
                           "leading minus: --mirror-shift-mm=-5,0,0)");
  cmd.add_option("--joints-deg", f.joints_deg, "Robot 0 joints \"j1,...,j6\" (deg)");
  cmd.add_flag("--random-motion", f.random_motion,
               "Random robot 0 joints within the limits, clear of floor and boxes (seeded)");
  cmd.add_option("--tilts-deg", f.tilts_deg, "Commanded tilts \"0,45.2,51\" (deg)");
  cmd.add_option("--tilts", f.tilts, "\"auto\": 0 plus AutoReflectionTilts (the default)");
  cmd.add_option("--decimation", f.decimation, "Render every n-th pixel (1 = full resolution)");
  cmd.add_flag("--no-noise", f.no_noise, "Noiseless ranges");
  cmd.add_flag("--truth,!--no-truth", f.truth, "Write the simulator ground truth (default on)");
  cmd.add_flag("--force,--overwrite", f.overwrite, "Replace an existing capture directory");
}


SimulateRequest Resolve(const SimulateFlags& f) {
  SimulateRequest r;
  if (f.out.empty()) throw InputError(kCli, "--out", "required");
  // --overwrite replaces the directory: it must not hold the cell file.
  CheckOutputNotInput(f.out, "--out", {{"--cell", f.cell}}, OutputKind::kDirectory);
  r.out_dir = f.out;
  r.cell_source = f.cell.empty() ? "<built-in default>" : f.cell;
  r.cell = f.cell.empty() ? datasets::DefaultCell() : datasets::LoadCell(f.cell);
  r.seed = f.seed;
  r.truth = f.truth;
  r.overwrite = f.overwrite;
  r.cell.sensor.seed = f.seed;
  if (f.decimation < 1 || f.decimation > 256)
    throw InputError(kCli, "--decimation", "must be in [1, 256]");
  r.render.decimation = f.decimation;
  r.render.noise = !f.no_noise;

  // Mirror displacement: flags given replace the cell's mirror 0 displacement.
  datasets::MirrorDisplacement& d = r.cell.mirrors.at(0).displacement;
  if (f.rot_h && f.rot_h->count()) {
    if (!std::isfinite(f.rot_h_deg) || std::abs(f.rot_h_deg) > 45.0)
      throw InputError(kCli, "--mirror-rot-h-deg", "must be within +-45 degrees");
    d.rot_horizontal_rad = f.rot_h_deg * kDegToRad;
  }
  if (f.rot_v && f.rot_v->count()) {
    if (!std::isfinite(f.rot_v_deg) || std::abs(f.rot_v_deg) > 45.0)
      throw InputError(kCli, "--mirror-rot-v-deg", "must be within +-45 degrees");
    d.rot_vertical_rad = f.rot_v_deg * kDegToRad;
  }
  if (f.shift && f.shift->count()) {
    const std::vector<double> t = ParseNumberList(f.shift_mm, "--mirror-shift-mm");
    if (t.size() != 3) throw InputError(kCli, "--mirror-shift-mm", "need exactly 3 values dx,dy,dz");
    for (double v : t)
      if (std::abs(v) > 500.0) throw InputError(kCli, "--mirror-shift-mm", "must be within +-500 mm");
    d.translation_m = Vec3(t[0], t[1], t[2]) * 1e-3;
  }

  if (!f.joints_deg.empty() && f.random_motion)
    throw InputError(kCli, "--joints-deg", "cannot be combined with --random-motion");
  if ((!f.joints_deg.empty() || f.random_motion) && r.cell.robots.empty())
    throw InputError(kCli, f.random_motion ? "--random-motion" : "--joints-deg",
                     "the cell has no robot");
  if (!f.joints_deg.empty()) {
    std::vector<double> q = ParseNumberList(f.joints_deg, "--joints-deg");
    if (q.size() != datasets::kRobotJoints)
      throw InputError(kCli, "--joints-deg", "need exactly 6 joint angles");
    for (double& v : q) v *= kDegToRad;
    const std::string lim = datasets::JointsWithinLimits(q);
    if (!lim.empty()) throw InputError(kCli, "--joints-deg", lim);
    r.joints_rad = q;
  }
  r.random_motion = f.random_motion;

  if (!f.tilts_deg.empty() && !f.tilts.empty())
    throw InputError(kCli, "--tilts-deg", "cannot be combined with --tilts");
  if (!f.tilts.empty() && f.tilts != "auto")
    throw InputError(kCli, "--tilts", "only 'auto' is accepted (use --tilts-deg for a list)");
  r.auto_tilts = f.tilts_deg.empty();
  if (!r.auto_tilts) {
    for (double t : ParseNumberList(f.tilts_deg, "--tilts-deg")) {
      const double rad = t * kDegToRad;
      if (rad < r.cell.tilt.min_angle_rad - 1e-12 || rad > r.cell.tilt.max_angle_rad + 1e-12) {
        std::ostringstream os;
        os << t << " deg is outside the tilt limits [" << r.cell.tilt.min_angle_rad * kRadToDeg << ", "
           << r.cell.tilt.max_angle_rad * kRadToDeg << "]";
        throw InputError(kCli, "--tilts-deg", os.str());
      }
      r.tilts_rad.push_back(rad);
    }
  }
  datasets::ValidateCell(r.cell, r.cell_source);
  return r;
}

void PrintMatrix(std::ostream& os, const Mat4& M) {
  const Mat4 clean = (M.array().abs() < 1e-15).select(0.0, M);
  os << clean.format(Eigen::IOFormat(9, 0, ", ", "\n", "    [", "]")) << "\n";
}

// The truth names the plane with the calibration file's keys (mirror.normal, mirror.offset_m,
// mirror.H_real_virtual), so a reader compares the two files key for key.
std::string TruthYaml(const SimulateRequest& r, const datasets::SceneState& state,
                      const geometry::Plane& plane) {
  using datasets::Document;
  const datasets::MirrorDisplacement& d = r.cell.mirrors[0].displacement;
  Document doc = Document::Object();
  doc["format"] = "mirrorcal-simulation-truth";
  doc["version"] = 2;
  doc["frame"] = "base";
  doc["cell"] = r.cell_source;
  doc["seed"] = r.seed;
  Document& mirror = doc["mirror"];
  mirror["frame"] = "base";
  mirror["normal"] = Document::Vector(plane.n);
  mirror["offset_m"] = plane.d;
  mirror["H_real_virtual"] = Document::Matrix(geometry::ReflectionMatrix(plane));
  Document& disp = doc["mirror_displacement"];
  disp["rot_horizontal_deg"] = d.rot_horizontal_rad * kRadToDeg;
  disp["rot_vertical_deg"] = d.rot_vertical_rad * kRadToDeg;
  disp["translation_mm"] = Document::Vector(d.translation_m * 1e3);
  Document& tilt = doc["tilt_unit"];
  tilt["radius_m"] = r.cell.tilt.True().radius();
  tilt["encoder_zero_offset_rad"] = r.cell.tilt.zero_offset_rad;
  Document& robots = doc["robots"] = Document::Array();
  for (const auto& rj : state.robots) {
    Document& robot = robots.Append(Document::Object());
    robot["id"] = rj.robot_id;
    Document& q = robot["joints_deg"] = Document::Array();
    for (double v : rj.joints_rad) q.Append(v * kRadToDeg);
  }
  Document& boxes = doc["boxes"] = Document::Array();
  for (const auto& b : state.boxes) {
    Document& box = boxes.Append(Document::Object());
    box["size_m"] = Document::Vector(b.size_m);
    box["center_m"] = Document::Vector(Vec3(b.center_xy_m.x(), b.center_xy_m.y(), 0.5 * b.size_m.z()));
    box["yaw_deg"] = b.yaw_rad * kRadToDeg;
  }
  return doc.Yaml();
}

}  // namespace

std::vector<double> ParseNumberList(const std::string& text, const std::string& flag) {
  std::vector<double> out;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    std::size_t used = 0;
    double v = 0.0;
    try {
      v = std::stod(item, &used);
    } catch (const std::exception&) {
      throw InputError("<cli>", flag, "'" + item + "' is not a number (expected a comma-separated list)");
    }
    if (item.find_first_not_of(" \t", used) != std::string::npos)
      throw InputError("<cli>", flag, "'" + item + "' is not a number");
    if (!std::isfinite(v)) throw InputError("<cli>", flag, "values must be finite");
    out.push_back(v);
  }
  if (out.empty()) throw InputError("<cli>", flag, "empty list");
  return out;
}

SimulateRequest ParseSimulateArgs(const std::vector<std::string>& args) {
  CLI::App app{"simulate"};
  SimulateFlags f;
  AddSimulateOptions(app, f);
  ParseSubcommandArgs(app, args);
  return Resolve(f);
}

int RunSimulate(const SimulateRequest& r) {
  namespace fs = std::filesystem;
  const datasets::CellConfig& cell = r.cell;
  datasets::SceneState state = datasets::SceneState::FromCell(cell);
  if (r.joints_rad) state.robots.at(0).joints_rad = *r.joints_rad;
  if (r.random_motion) {
    const auto q = datasets::RandomArmPose(cell, state.boxes, r.seed);
    if (!q) throw InputError(kCli, "--random-motion", "no collision-free pose found");
    state.robots.at(0).joints_rad = *q;
  }
  std::vector<double> tilts = r.tilts_rad;
  if (r.auto_tilts) {
    tilts = {0.0};
    for (double t : datasets::AutoReflectionTilts(cell, state)) tilts.push_back(t);
  }
  Log(LogLevel::kInfo, "simulate: rendering " + std::to_string(tilts.size()) + " scans of cell '" +
                           cell.name + "' at decimation " + std::to_string(r.render.decimation));
  const datasets::Simulator sim(cell, state);
  datasets::Capture cap = sim.RenderCapture(tilts, r.render);
  for (std::size_t i = 0; i < cap.scans.size(); ++i)
    cap.scans[i].timestamp_s = 1633046400.0 + static_cast<double>(i);  // reproducible files

  const fs::path out(r.out_dir);
  std::error_code ec;
  if (!r.overwrite && fs::exists(out, ec) && !fs::is_empty(out, ec))
    throw InputError(kCli, "--out", r.out_dir + " exists and is not empty (pass --force)");
  if (out.has_parent_path()) fs::create_directories(out.parent_path());
  datasets::SaveOptions so;
  so.overwrite = r.overwrite;
  so.write_truth = r.truth;
  datasets::SaveCapture(cap, r.out_dir, so);
  // The nominal cell (no displacement) beside the clouds, for `mirrorcal calibrate --cell`.
  datasets::CellConfig nominal = cell;
  for (auto& m : nominal.mirrors) m.displacement = {};
  datasets::SaveCell(nominal, (out / "cell.yaml").string());
  const geometry::Plane plane = sim.true_mirrors().at(0).plane().Canonical();
  if (r.truth)
    datasets::WriteFileAtomically((out / "simulation_truth.yaml").string(), TruthYaml(r, state, plane));
  Log(LogLevel::kInfo, "simulate: wrote " + r.out_dir);

  std::size_t total = 0;
  std::cout << std::fixed << "simulated capture " << r.out_dir << " (cell " << r.cell_source
            << ", seed " << r.seed << ", decimation " << r.render.decimation
            << (r.render.noise ? "" : ", noiseless") << ")\n";
  std::cout << "scans: " << cap.scans.size() << "\n";
  for (std::size_t i = 0; i < cap.scans.size(); ++i) {
    const datasets::Scan& s = cap.scans[i];
    std::size_t via = 0;
    for (std::size_t k = 0; k < cap.truth[i].via_mirror.size(); ++k)
      via += cap.truth[i].via_mirror[k] && std::isfinite(s.points(0, k)) ? 1 : 0;
    total += s.CountValid();
    std::cout << "  scan " << i << ": tilt " << std::setprecision(5) << s.tilt_rad * kRadToDeg
              << " deg, " << s.width << "x" << s.height << ", " << s.CountValid()
              << " points (" << via << " via mirror)\n";
  }
  std::cout << "points: " << total << "\n";
  std::cout << "tilt angles (deg):";
  for (const auto& s : cap.scans) std::cout << " " << std::setprecision(5) << s.tilt_rad * kRadToDeg;
  std::cout << "\n";
  if (!state.robots.empty()) {
    std::cout << "robot " << state.robots[0].robot_id << " joints (deg):";
    for (double q : state.robots[0].joints_rad) std::cout << " " << std::setprecision(3) << q * kRadToDeg;
    std::cout << "\n";
  }
  std::cout << std::setprecision(9) << "true mirror plane in B: n = (" << plane.n.x() << ", "
            << plane.n.y() << ", " << plane.n.z() << "), d = " << plane.d << " m\n";
  std::cout << "H_real_virtual =\n";
  PrintMatrix(std::cout, geometry::ReflectionMatrix(plane));
  std::cout << "truth: "
            << (r.truth ? "scan_NNN.truth.pcd + simulation_truth.yaml" : "not written") << "\n";
  return 0;
}

void RegisterSimulate(CLI::App& app, int& exit_code) {
  auto* cmd = app.add_subcommand("simulate", "Render a capture of a simulated cell");
  static SimulateFlags flags;
  AddSimulateOptions(*cmd, flags);
  cmd->callback([&exit_code] { exit_code = RunSimulate(Resolve(flags)); });
}

}  // namespace mirrorcal::apps
