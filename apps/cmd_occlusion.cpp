// `mirrorcal occlusion`: the occlusion-removal job (docs/occlusion.md). Direct scan (recorded or
// rendered) -> occlusion regions and targets from the sensed data -> tilts planned through the
// calibrated mirror(s) -> reflection scans (rendered at the planned tilts, or the recorded
// capture's tilted scans) -> fused cloud (PLY), occlusions.json, a BEV picture (PNG), and a
// one-screen summary or --json. Every argument and output path is checked before any work;
// inputs are never overwritten. Bad input exits 2 (main.cpp) naming the file and the field.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <limits>
#include <set>
#include <sstream>

#include "commands.hpp"
#include "mirrorcal/calib/calibration_file.hpp"
#include "mirrorcal/datasets/capture_io.hpp"
#include "mirrorcal/datasets/file_io.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/datasets/eval_set.hpp"
#include "mirrorcal/pipeline/bev.hpp"
#include "mirrorcal/pipeline/coco.hpp"
#include "mirrorcal/pipeline/fusion.hpp"
#include "mirrorcal/pipeline/occlusion.hpp"
#include "mirrorcal/pipeline/occlusion_figure.hpp"
#include "mirrorcal/pipeline/tilt_planning.hpp"

namespace mirrorcal::apps {

namespace {

namespace fs = std::filesystem;
const char* const kCli = "<cli>";
constexpr const char* kFusedName = "fused.ply";
constexpr const char* kJsonName = "occlusions.json";
constexpr const char* kBevName = "bev.png";
constexpr const char* kDetectionsName = "detections.json";  // COCO results
constexpr const char* kBoxesPngName = "boxes.png";          // the detector's height image

// The raw flag values, as CLI11 fills them.
struct OcclusionFlags {
  std::string cell, out, capture;
  std::vector<std::string> calibrations;
  bool simulated = false, json = false, overwrite = false, no_noise = false;
  int decimation = 1;
  int max_regions = 0;
  double tilt_tolerance_deg = 0.5;
  double mirror_margin_mm = 20.0;
  bool no_merge = false;
};

void AddOcclusionOptions(CLI::App& cmd, OcclusionFlags& f) {
  cmd.add_option("--cell", f.cell, "Cell file (YAML, docs/cell.md)")->required();
  cmd.add_option("--calibration", f.calibrations,
                 "Calibration file of a cell mirror (repeatable: one per mirror, each naming its "
                 "inputs.mirror_index)")
      ->required();
  cmd.add_option("--out", f.out, "Output directory (fused.ply, occlusions.json, bev.png)")->required();
  cmd.add_option("--capture", f.capture,
                 "Recorded capture: its tilt-0 scan is the direct scan, its tilted scans the "
                 "reflection scans");
  cmd.add_flag("--simulated", f.simulated,
               "Render the direct and the planned reflection scans with the simulator (the cell "
               "file's own state is the truth)");
  cmd.add_option("--decimation", f.decimation,
                 "With --simulated: render every n-th pixel (1 = full resolution)");
  cmd.add_flag("--no-noise", f.no_noise, "With --simulated: noiseless ranges");
  cmd.add_option("--regions", f.max_regions,
                 "Occlusion regions to keep, largest first (default: the number of robots)");
  cmd.add_option("--tilt-tolerance-deg", f.tilt_tolerance_deg,
                 "With --capture: a recorded tilt within this of the planned one matches it");
  cmd.add_option("--mirror-margin-mm", f.mirror_margin_mm,
                 "A target's ray must cross the mirror this far inside its edges (mm)");
  cmd.add_flag("--no-merge", f.no_merge, "One reflection scan per target, never shared");
  cmd.add_flag("--json", f.json, "Print occlusions.json to stdout instead of the summary");
  cmd.add_flag("--force,--overwrite", f.overwrite, "Replace the outputs in an existing --out directory");
}

struct Request {
  datasets::CellConfig cell;
  std::string cell_path;
  std::vector<std::string> calibration_paths;
  std::vector<calib::LoadedCalibration> calibrations;  // same order
  std::string out_dir, capture_dir;
  bool simulated = false, json = false, overwrite = false;
  datasets::RenderOptions render;
  pipeline::OcclusionOptions occlusion;
  pipeline::TiltPlanningOptions planning;
  double tilt_tolerance_rad = 0.5 * kDegToRad;
};

Request Resolve(const OcclusionFlags& f) {
  Request r;
  if (f.simulated == !f.capture.empty())
    throw InputError(kCli, "--capture", "give exactly one of --capture DIR and --simulated");
  if (!f.simulated && (f.decimation != 1 || f.no_noise))
    throw InputError(kCli, f.decimation != 1 ? "--decimation" : "--no-noise",
                     "only with --simulated");
  if (f.decimation < 1 || f.decimation > 64)
    throw InputError(kCli, "--decimation", "must be in [1, 64]");
  if (f.max_regions < 0 || f.max_regions > 100)
    throw InputError(kCli, "--regions", "must be in [0, 100] (0 = number of robots)");
  if (!(f.tilt_tolerance_deg >= 0.0 && f.tilt_tolerance_deg <= 10.0))
    throw InputError(kCli, "--tilt-tolerance-deg", "must be in [0, 10]");
  if (!(f.mirror_margin_mm >= 0.0 && f.mirror_margin_mm <= 500.0))
    throw InputError(kCli, "--mirror-margin-mm", "must be in [0, 500]");
  if (f.out.empty()) throw InputError(kCli, "--out", "required");
  r.cell_path = f.cell;
  r.out_dir = f.out;
  r.capture_dir = f.capture;
  r.simulated = f.simulated;
  r.json = f.json;
  r.overwrite = f.overwrite;
  r.render.decimation = f.decimation;
  r.render.noise = !f.no_noise;
  r.occlusion.max_regions = f.max_regions;
  r.planning.mirror_margin_m = f.mirror_margin_mm * 1e-3;
  r.planning.merge_targets = !f.no_merge;
  r.tilt_tolerance_rad = f.tilt_tolerance_deg * kDegToRad;

  // Output paths first: never an input, never a half-checked directory.
  const fs::path out(f.out);
  std::error_code ec;
  if (fs::exists(out, ec) && !fs::is_directory(out, ec))
    throw InputError(kCli, "--out", f.out + " exists and is not a directory");
  std::vector<std::pair<std::string, std::string>> inputs = {{"--cell", f.cell}};
  for (const std::string& c : f.calibrations) inputs.push_back({"--calibration", c});
  for (const auto& [flag, path] : inputs)
    if (!fs::is_regular_file(path, ec)) throw InputError(path, "<file>", "cannot be read (" + flag + ")");
  if (!f.capture.empty() && !fs::is_directory(f.capture, ec))
    throw InputError(f.capture, "<dir>", "capture directory cannot be read (--capture)");
  {
    std::vector<NamedInput> named;
    for (const auto& [flag, path] : inputs) named.push_back({flag, path});
    named.push_back({"--capture", f.capture});
    CheckOutputNotInput(f.out, "--out", named, OutputKind::kDirectory);
  }
  if (!f.overwrite)
    for (const char* name : {kFusedName, kJsonName, kBevName, kDetectionsName, kBoxesPngName})
      if (fs::exists(out / name, ec))
        throw InputError(kCli, "--out", (out / name).string() + " exists (pass --force)");

  r.cell = datasets::LoadCell(f.cell);
  std::set<int> mirrors_seen;
  for (const std::string& path : f.calibrations) {
    calib::LoadedCalibration c = calib::LoadCalibrationFile(path);
    CheckCalibrationMatchesCell(c, path, r.cell, f.cell);
    if (!mirrors_seen.insert(c.mirror_index).second)
      throw InputError(path, "inputs.mirror_index",
                       "mirror " + std::to_string(c.mirror_index) +
                           " is calibrated by two --calibration files");
    r.calibration_paths.push_back(path);
    r.calibrations.push_back(c);
  }
  if (r.calibrations.empty()) throw InputError(kCli, "--calibration", "at least one is needed");
  ThrowIfInvalid(r.occlusion.Validate(), kCli);
  ThrowIfInvalid(r.planning.Validate(), kCli);
  ThrowIfInvalid(r.render.Validate(), kCli);
  return r;
}

std::string Num(double v, int precision = 9) {
  if (!std::isfinite(v)) return "null";
  std::ostringstream os;
  os << std::setprecision(precision) << v;
  return os.str();
}
std::string Vec(const Eigen::VectorXd& v, int precision = 9) {
  std::string s = "[";
  for (Eigen::Index i = 0; i < v.size(); ++i) s += (i ? ", " : "") + Num(v[i], precision);
  return s + "]";
}

// One reflection scan actually used.
struct UsedScan {
  int planned = -1;          // into plan.scans
  double tilt_rad = 0.0;     // commanded tilt of the scan used
  double differs_rad = 0.0;  // used - planned
  std::string origin;        // "rendered" or "capture scan <i>"
  datasets::Scan scan;
};

// Share of each region's shadow cells that hold a point seen via the mirror below the height
// threshold: what the reflection scans actually observed of the occluded floor (sensed data).
std::vector<double> ObservedShadowShare(const pipeline::OcclusionDetection& det,
                                        const pipeline::FusedCloud& fused) {
  const datasets::BevGrid& g = det.grid;
  std::vector<std::uint8_t> seen(static_cast<std::size_t>(g.width_px) * g.height_px, 0);
  for (Eigen::Index i = 0; i < fused.points.cols(); ++i) {
    if (fused.source[i] != pipeline::PointSource::kViaMirror) continue;
    const Vec3 X = fused.points.col(i);
    if (!(X.z() < det.height_threshold_m)) continue;
    const double fc = (X.x() - g.origin_m.x()) / g.resolution_m;
    const double fr = (X.y() - g.origin_m.y()) / g.resolution_m;
    if (!(fc >= 0.0 && fr >= 0.0 && fc < g.width_px && fr < g.height_px)) continue;
    seen[static_cast<std::size_t>(g.height_px - 1 - static_cast<int>(fr)) * g.width_px +
         static_cast<std::size_t>(fc)] = 1;
  }
  std::vector<double> out;
  for (const pipeline::OcclusionRegion& r : det.regions) {
    std::size_t hit = 0;
    for (std::size_t i = 0; i < r.shadow_mask.size(); ++i) hit += r.shadow_mask[i] && seen[i];
    out.push_back(r.shadow_cells ? static_cast<double>(hit) / r.shadow_cells : 0.0);
  }
  return out;
}

void Append(pipeline::FusedCloud& to, const pipeline::FusedCloud& from, int scan_offset) {
  const Eigen::Index n0 = to.points.cols();
  to.points.conservativeResize(3, n0 + from.points.cols());
  to.points.rightCols(from.points.cols()) = from.points;
  to.source.insert(to.source.end(), from.source.begin(), from.source.end());
  for (int s : from.scan_index) to.scan_index.push_back(s + scan_offset);
  to.point_index.insert(to.point_index.end(), from.point_index.begin(), from.point_index.end());
  for (int k = 0; k < 4; ++k) to.counts[k] += from.counts[k];
  to.skipped_scans += from.skipped_scans;
}

int Run(const Request& r) {
  const datasets::CellConfig& cell = r.cell;
  fs::create_directories(r.out_dir);

  // 1. The direct scan.
  std::optional<datasets::Simulator> sim;
  datasets::Capture recorded;
  datasets::Scan direct;
  if (r.simulated) {
    sim.emplace(cell);
    datasets::RenderOptions ro = r.render;
    ro.scan_index = 0;
    direct = sim->Render(0.0, ro).scan;
  } else {
    recorded = datasets::LoadCapture(r.capture_dir);
    bool found = false;
    for (const datasets::Scan& s : recorded.scans)
      if (s.sensor_id == cell.sensor.id && std::abs(s.tilt_rad) <= 1e-12) {
        direct = s;
        found = true;
        break;
      }
    if (!found)
      throw InputError(r.capture_dir, "scans", "no scan of sensor '" + cell.sensor.id +
                                                   "' at commanded tilt 0 (the direct scan)");
  }

  // 2. Occlusions from the direct scan alone.
  const pipeline::OcclusionDetection det = pipeline::DetectOcclusions(cell, direct, r.occlusion);

  // 3. Tilts through the calibrated mirrors. The tilt unit: the first calibration's radius and
  // encoder offset (every calibration of one cell estimates the same unit).
  std::vector<pipeline::PlanningMirror> mirrors;
  for (const calib::LoadedCalibration& c : r.calibrations)
    mirrors.push_back(pipeline::MakePlanningMirror(cell, c.mirror_index, c.plane));
  const geometry::TiltUnitModel tilt = pipeline::PlanningTiltUnit(
      cell, r.calibrations.front().tilt_radius_m, r.calibrations.front().encoder_zero_offset_rad);
  const pipeline::TiltPlan plan = pipeline::PlanTilts(cell, tilt, mirrors, det, r.planning);

  // 4. Reflection scans at the planned tilts.
  std::vector<UsedScan> used;
  std::vector<std::string> notes;
  for (std::size_t k = 0; k < plan.scans.size(); ++k) {
    const pipeline::PlannedScan& p = plan.scans[k];
    UsedScan u;
    u.planned = static_cast<int>(k);
    if (r.simulated) {
      datasets::RenderOptions ro = r.render;
      ro.scan_index = 1 + k;
      u.scan = sim->Render(p.tilt_cmd_rad, ro).scan;
      u.tilt_rad = u.scan.tilt_rad;
      u.origin = "rendered";
    } else {
      int best = -1;
      for (std::size_t i = 0; i < recorded.scans.size(); ++i) {
        const datasets::Scan& s = recorded.scans[i];
        if (s.sensor_id != cell.sensor.id || std::abs(s.tilt_rad) <= 1e-12) continue;
        if (best < 0 || std::abs(s.tilt_rad - p.tilt_cmd_rad) <
                            std::abs(recorded.scans[best].tilt_rad - p.tilt_cmd_rad))
          best = static_cast<int>(i);
      }
      if (best < 0) {
        notes.push_back("planned scan " + std::to_string(k) +
                        ": the capture has no tilted scan; not sensed");
        continue;
      }
      u.scan = recorded.scans[best];
      u.tilt_rad = u.scan.tilt_rad;
      u.origin = "capture scan " + std::to_string(best);
    }
    u.differs_rad = u.tilt_rad - p.tilt_cmd_rad;
    if (std::abs(u.differs_rad) > r.tilt_tolerance_rad) {
      std::ostringstream os;
      os << std::fixed << std::setprecision(3) << "planned scan " << k << ": planned "
         << p.tilt_cmd_rad * kRadToDeg << " deg, the capture's nearest tilt is "
         << u.tilt_rad * kRadToDeg << " deg (differs by " << u.differs_rad * kRadToDeg
         << " deg, tolerance " << r.tilt_tolerance_rad * kRadToDeg << ")";
      notes.push_back(os.str());
    }
    used.push_back(std::move(u));
  }

  // 5. Fusion: the direct scan, then each reflection scan through its mirror's calibration
  // (FuseToWorld unreflects through mirror 0 of the cell it is given, so each mirror's scans are
  // fused with a one-mirror view of the cell).
  datasets::Capture direct_only;
  direct_only.scans.push_back(direct);
  pipeline::FusedCloud fused = pipeline::FuseToWorld(
      cell, direct_only, r.calibrations.front().plane, r.calibrations.front().tilt_radius_m);
  for (std::size_t k = 0; k < used.size(); ++k) {
    const int mirror_index = plan.scans[used[k].planned].mirror_index;
    std::size_t c = 0;
    while (r.calibrations[c].mirror_index != mirror_index) ++c;
    datasets::CellConfig one = cell;
    one.mirrors = {cell.mirrors[mirror_index]};
    datasets::Capture cap;
    cap.scans.push_back(used[k].scan);
    Append(fused, pipeline::FuseToWorld(one, cap, r.calibrations[c].plane, r.calibrations[c].tilt_radius_m),
           static_cast<int>(k) + 1);
  }
  const std::vector<double> observed = ObservedShadowShare(det, fused);

  // 6. Box detection on the fused cloud (docs/occlusion.md, "BEV box detection"): the robots
  // removed by the cell's height threshold, the BEV height image on the evaluation set's grid
  // (the box placement region, 5 mm), the classical detector; COCO results for any evaluator.
  const datasets::BevGrid bev_grid = datasets::MakeBevGrid(cell.boxes, 0.005);
  const pipeline::BevHeightImage bev_image =
      pipeline::MakeBevHeightImage(fused, bev_grid, pipeline::BevOptionsForCell(cell));
  const std::vector<pipeline::BoxDetection> boxes =
      pipeline::DetectBoxes(bev_image, pipeline::BoxDetectorOptionsForCell(cell));
  const pipeline::CocoImage coco_image{1, bev_grid.width_px, bev_grid.height_px, kBoxesPngName};
  std::vector<pipeline::CocoDetection> coco_boxes;
  for (const pipeline::BoxDetection& b : boxes)
    coco_boxes.push_back(pipeline::CocoDetection{1, 1, b.mask, b.score});

  // 7. Outputs.
  const fs::path out(r.out_dir);
  pipeline::WriteCocoResults((out / kDetectionsName).string(), {coco_image}, coco_boxes);
  pipeline::WriteBevPng((out / kBoxesPngName).string(), bev_image, boxes);
  pipeline::WriteFusedPly((out / kFusedName).string(), fused);
  pipeline::WriteOcclusionBevPng((out / kBevName).string(), fused.points, det, &plan);

  std::ostringstream js;
  js << "{\"schema\": \"mirrorcal-occlusions\", \"schema_version\": 1, \"success\": true"
     << ", \"mirrorcal_version\": " << datasets::JsonString(MIRRORCAL_VERSION)
     << ", \"cell\": " << datasets::JsonString(r.cell_path) << ", \"calibrations\": [";
  for (std::size_t i = 0; i < r.calibrations.size(); ++i)
    js << (i ? ", " : "") << "{\"path\": " << datasets::JsonString(r.calibration_paths[i])
       << ", \"mirror_index\": " << r.calibrations[i].mirror_index
       << ", \"normal\": " << Vec(r.calibrations[i].plane.n, 12)
       << ", \"offset_m\": " << Num(r.calibrations[i].plane.d, 12)
       << ", \"tilt_radius_m\": " << Num(r.calibrations[i].tilt_radius_m) << "}";
  js << "], \"source\": "
     << (r.simulated ? std::string("\"simulated\"") : datasets::JsonString("capture"))
     << ", \"capture\": " << (r.simulated ? std::string("null") : datasets::JsonString(r.capture_dir))
     << ", \"decimation\": " << (r.simulated ? r.render.decimation : 1)
     << ", \"height_threshold_m\": " << Num(det.height_threshold_m)
     << ", \"grid\": {\"frame\": \"W\", \"origin_m\": " << Vec(det.grid.origin_m)
     << ", \"resolution_m\": " << Num(det.grid.resolution_m) << ", \"width_px\": " << det.grid.width_px
     << ", \"height_px\": " << det.grid.height_px << "}"
     << ", \"direct_scan\": {\"width\": " << direct.width << ", \"height\": " << direct.height
     << ", \"valid_points\": " << det.valid_points << ", \"occluder_points\": " << det.occluder_points
     << ", \"components\": " << det.components << ", \"max_regions\": " << det.max_regions << "}"
     << ", \"regions\": [";
  for (std::size_t k = 0; k < det.regions.size(); ++k) {
    const pipeline::OcclusionRegion& g = det.regions[k];
    const pipeline::TargetPlan& t = plan.targets[k];
    js << (k ? ", " : "") << "{\"index\": " << k << ", \"occluder_points\": " << g.point_indices.size()
       << ", \"footprint_cells\": " << g.footprint_cells << ", \"max_height_m\": " << Num(g.max_height_m)
       << ", \"shadow_cells\": " << g.shadow_cells << ", \"shadow_area_m2\": " << Num(g.shadow_area_m2)
       << ", \"shadow_centroid_W\": " << Vec(g.shadow_centroid_W) << ", \"target_W\": " << Vec(g.target_W)
       << ", \"target_B\": " << Vec(g.target_B) << ", \"reachable\": " << (t.reachable ? "true" : "false")
       << ", \"reason\": " << datasets::JsonString(t.reason) << ", \"scan\": " << t.scan
       << ", \"mirror_index\": " << (t.chosen >= 0 ? t.per_mirror[t.chosen].mirror_index : -1)
       << ", \"observed_shadow_share\": " << Num(observed[k], 4) << ", \"per_mirror\": [";
    for (std::size_t m = 0; m < t.per_mirror.size(); ++m) {
      const pipeline::MirrorAim& a = t.per_mirror[m];
      js << (m ? ", " : "") << "{\"mirror_index\": " << a.mirror_index
         << ", \"reachable\": " << (a.reachable ? "true" : "false")
         << ", \"reason\": " << datasets::JsonString(a.reason)
         << ", \"virtual_target_B\": " << Vec(a.virtual_target_B)
         << ", \"tilt_exact_deg\": " << Num(a.tilt_exact_rad * kRadToDeg)
         << ", \"tilt_cmd_deg\": " << Num(a.tilt_cmd_rad * kRadToDeg)
         << ", \"clamped\": " << (a.clamped ? "true" : "false")
         << ", \"mirror_hit_B\": " << Vec(a.ray.hit_point)
         << ", \"path_length_m\": " << Num(a.ray.path_length_m)
         << ", \"target_pixel\": " << Vec(a.target_pixel, 6)
         << ", \"predicted_coverage\": " << Num(a.predicted_coverage, 4) << "}";
    }
    js << "]}";
  }
  js << "], \"scans\": [";
  for (std::size_t k = 0; k < plan.scans.size(); ++k) {
    const pipeline::PlannedScan& p = plan.scans[k];
    const UsedScan* u = nullptr;
    for (const UsedScan& x : used)
      if (x.planned == static_cast<int>(k)) u = &x;
    js << (k ? ", " : "") << "{\"mirror_index\": " << p.mirror_index
       << ", \"tilt_planned_deg\": " << Num(p.tilt_cmd_rad * kRadToDeg) << ", \"targets\": [";
    for (std::size_t i = 0; i < p.targets.size(); ++i) js << (i ? ", " : "") << p.targets[i];
    js << "], \"predicted_coverage\": [";
    for (std::size_t i = 0; i < p.predicted_coverage.size(); ++i)
      js << (i ? ", " : "") << Num(p.predicted_coverage[i], 4);
    js << "], \"tilt_used_deg\": " << (u ? Num(u->tilt_rad * kRadToDeg) : "null")
       << ", \"differs_deg\": " << (u ? Num(u->differs_rad * kRadToDeg) : "null")
       << ", \"origin\": " << (u ? datasets::JsonString(u->origin) : "null") << "}";
  }
  js << "], \"unreachable_targets\": " << plan.unreachable << ", \"notes\": [";
  for (std::size_t i = 0; i < notes.size(); ++i) js << (i ? ", " : "") << datasets::JsonString(notes[i]);
  js << "], \"fused\": {\"path\": " << datasets::JsonString(kFusedName) << ", \"frame\": \"W\"";
  for (int s = 0; s < 4; ++s)
    js << ", \"" << pipeline::PointSourceName(static_cast<pipeline::PointSource>(s))
       << "\": " << fused.counts[s];
  js << "}, \"bev_png\": " << datasets::JsonString(kBevName)
     << ", \"detections\": {\"path\": " << datasets::JsonString(kDetectionsName)
     << ", \"format\": \"COCO results, image_id 1, category 1 (box), compressed RLE\""
     << ", \"png\": " << datasets::JsonString(kBoxesPngName)
     << ", \"grid\": {\"frame\": \"W\", \"origin_m\": " << Vec(bev_grid.origin_m)
     << ", \"resolution_m\": " << Num(bev_grid.resolution_m) << ", \"width_px\": "
     << bev_grid.width_px << ", \"height_px\": " << bev_grid.height_px << "}, \"boxes\": [";
  for (std::size_t i = 0; i < boxes.size(); ++i)
    js << (i ? ", " : "") << "{\"score\": " << Num(boxes[i].score, 4)
       << ", \"centre_W\": " << Vec(boxes[i].centre_m) << ", \"size_m\": " << Vec(boxes[i].size_m)
       << ", \"yaw_deg\": " << Num(boxes[i].yaw_rad * kRadToDeg)
       << ", \"top_height_m\": " << Num(boxes[i].top_height_m) << "}";
  js << "]}}";
  const std::string json = js.str();
  datasets::WriteFileAtomically((out / kJsonName).string(), json + "\n");

  if (r.json) {
    std::cout << json << "\n";
    return 0;
  }
  std::ostringstream os;
  os << std::fixed << std::setprecision(3);
  os << "mirrorcal occlusion: cell " << cell.name << " (" << r.cell_path << "), "
     << (r.simulated ? "simulated" : "capture " + r.capture_dir);
  if (r.simulated) os << ", decimation " << r.render.decimation;
  os << "\n";
  os << "direct scan: " << direct.width << "x" << direct.height << ", " << det.valid_points
     << " points, " << det.occluder_points << " above the " << std::setprecision(2)
     << det.height_threshold_m << " m threshold, " << det.components << " component(s), "
     << det.regions.size() << " kept (N = " << det.max_regions << ")\n";
  for (std::size_t k = 0; k < det.regions.size(); ++k) {
    const pipeline::OcclusionRegion& g = det.regions[k];
    const pipeline::TargetPlan& t = plan.targets[k];
    os << std::setprecision(3) << "region " << k << ": " << g.point_indices.size()
       << " occluder points (top " << std::setprecision(2) << g.max_height_m << " m), shadow "
       << std::setprecision(4) << g.shadow_area_m2 << " m^2, target W (" << std::setprecision(3)
       << g.target_W.x() << ", " << g.target_W.y() << ") m\n";
    if (t.reachable) {
      const pipeline::MirrorAim& a = t.per_mirror[t.chosen];
      const pipeline::PlannedScan& p = plan.scans[t.scan];
      double at_scan = a.predicted_coverage;
      for (std::size_t i = 0; i < p.targets.size(); ++i)
        if (p.targets[i] == static_cast<int>(k)) at_scan = p.predicted_coverage[i];
      os << "  mirror " << a.mirror_index << ", scan " << t.scan << ": tilt "
         << p.tilt_cmd_rad * kRadToDeg << " deg (own: exact " << a.tilt_exact_rad * kRadToDeg
         << ", commanded " << a.tilt_cmd_rad * kRadToDeg << (a.clamped ? ", clamped" : "")
         << "); shadow seen: predicted " << std::setprecision(0) << at_scan * 100.0
         << " %, observed " << observed[k] * 100.0 << " %\n";
    } else {
      os << "  unreachable: " << t.reason << "\n";
    }
  }
  if (det.regions.empty()) os << "no occlusion above the threshold: no reflection scan needed\n";
  os << std::setprecision(3) << "reflection scans: " << plan.scans.size();
  for (const UsedScan& u : used)
    os << " [mirror " << plan.scans[u.planned].mirror_index << " at " << u.tilt_rad * kRadToDeg
       << " deg, " << u.origin << "]";
  os << "\n";
  for (const std::string& n : notes) os << "note: " << n << "\n";
  os << "fused: " << fused.points.cols() << " points (direct " << fused.counts[0]
     << ", via mirror " << fused.counts[1] << ", direct in tilted " << fused.counts[2] << ")\n";
  os << "boxes detected: " << boxes.size();
  for (const pipeline::BoxDetection& b : boxes)
    os << std::setprecision(2) << " [(" << b.centre_m.x() << ", " << b.centre_m.y() << ") m, "
       << b.size_m.x() * 100 << "x" << b.size_m.y() * 100 << " cm, top " << b.top_height_m * 100
       << " cm, score " << b.score << "]";
  os << "\n";
  os << "wrote " << (out / kFusedName).string() << ", " << (out / kJsonName).string() << ", "
     << (out / kBevName).string() << ", " << (out / kDetectionsName).string() << ", "
     << (out / kBoxesPngName).string() << "\n";
  std::cout << os.str();
  return 0;
}

}  // namespace

int RunOcclusionArgs(const std::vector<std::string>& args) {
  CLI::App app{"occlusion"};
  OcclusionFlags f;
  AddOcclusionOptions(app, f);
  ParseSubcommandArgs(app, args);
  return Run(Resolve(f));
}

void RegisterOcclusion(CLI::App& app, int& exit_code) {
  auto* cmd = app.add_subcommand(
      "occlusion", "Detect occlusions in the direct scan, plan and take reflection scans, fuse");
  static OcclusionFlags flags;
  AddOcclusionOptions(*cmd, flags);
  cmd->callback([&exit_code] { exit_code = Run(Resolve(flags)); });
}

}  // namespace mirrorcal::apps
