// The paper's Table I on the simulator: eval sets, fusion per strategy, BEV detection, COCO mAP
// and target coverage; shards and merging (table1.hpp, docs/table1.md).
#include "mirrorcal/studies/table1.hpp"

#include "study_internal.hpp"

#include <cerrno>
#include <limits>
#include <set>

#include "mirrorcal/calib/calibrate.hpp"
#include "mirrorcal/datasets/capture_io.hpp"
#include "mirrorcal/datasets/file_io.hpp"
#include "mirrorcal/pipeline/fusion.hpp"
#include "mirrorcal/geometry/limits.hpp"

namespace mirrorcal::studies {

using namespace internal;
namespace fs = std::filesystem;

namespace {

constexpr const char* kStrategyNames[] = {"direct", "reflection", "direct+reflection", "two-sensors"};

// The paper's Table I, "averaged" (percent): mAP@50, mAP@75, target coverage.
struct PaperRow {
  double map50, map75, coverage;
};
constexpr PaperRow kPaper[] = {{70.2, 47.4, 70.1}, {85.8, 78.9, 83.9}, {95.0, 93.0, 96.9}, {95.1, 93.5, 100.0}};

// Image ids: one per (scene, frame), the same in every set.
int ImageId(int scene, int frame) { return scene * 1000 + frame + 1; }
// Annotation ids: unique over the study (<= 100 boxes per scene by Validate).
int AnnotationId(int image_id, int box) { return image_id * 100 + box + 1; }

std::string DisplacementTag(double deg) { return AngleTag(deg); }

std::vector<pipeline::PointSource> SourcesOf(Table1Strategy s) {
  using P = pipeline::PointSource;
  switch (s) {
    case Table1Strategy::kDirect: return {P::kDirect};
    case Table1Strategy::kReflection: return {P::kViaMirror, P::kDirectInTilted};
    case Table1Strategy::kDirectReflection: return {P::kDirect, P::kViaMirror, P::kDirectInTilted};
    case Table1Strategy::kTwoSensors: return {P::kDirect, P::kSecondSensor};
  }
  return {};
}

// Checked parsing of our own files.
double ParseNumber(const std::string& s, const std::string& source, const std::string& field) {
  char* end = nullptr;
  errno = 0;
  const double v = std::strtod(s.c_str(), &end);
  if (s.empty() || end != s.c_str() + s.size() || errno == ERANGE || !std::isfinite(v))
    throw InputError(source, field, "'" + s + "' is not a finite number");
  return v;
}
int ParseInteger(const std::string& s, const std::string& source, const std::string& field) {
  char* end = nullptr;
  errno = 0;
  const long long v = std::strtoll(s.c_str(), &end, 10);
  if (s.empty() || end != s.c_str() + s.size() || errno == ERANGE ||
      v < std::numeric_limits<int>::min() || v > std::numeric_limits<int>::max())
    throw InputError(source, field, "'" + s + "' is not an integer");
  return static_cast<int>(v);
}
bool ParseFlag(const std::string& s, const std::string& source, const std::string& field) {
  if (s == "true") return true;
  if (s == "false") return false;
  throw InputError(source, field, "'" + s + "' is not true or false");
}

std::string ReadAll(const fs::path& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw InputError(path.string(), "<file>", "cannot read");
  std::ostringstream os;
  os << f.rdbuf();
  return os.str();
}

// A CSV of our own (no quoting): header checked, rows with the header's cell count.
struct Csv {
  std::string source;
  std::vector<std::vector<std::string>> rows;
  std::string Field(std::size_t row, const std::string& column) const {
    return "row " + std::to_string(row + 1) + ":" + column;
  }
};
Csv ReadCsvFile(const fs::path& path, const std::string& header) {
  Csv t;
  t.source = path.string();
  std::istringstream is(ReadAll(path));
  std::string line;
  if (!std::getline(is, line) || line != header)
    throw InputError(t.source, "header", "not a mirrorcal table1 file of this version");
  const std::size_t n = Split(header, ',').size();
  for (int ln = 2; std::getline(is, line); ++ln) {
    if (line.empty()) continue;
    std::vector<std::string> cells = Split(line, ',');
    if (cells.size() != n)
      throw InputError(t.source, "line " + std::to_string(ln),
                       "has " + std::to_string(cells.size()) + " cells, expected " + std::to_string(n));
    t.rows.push_back(std::move(cells));
  }
  return t;
}

const char* kFramesHeader = "index,image_id,scene,frame,hard,boxes,targets";
const char* kCoverageHeader = "column,image_id,box,target,coverage";
const char* kTiltsHeader = "mirror_deg,plane,image_id,regions,unreachable,oracle_deg,planned_deg";
const char* kCalibrationsHeader =
    "mirror_deg,success,rotation_deg,translation_mm,nominal_rotation_deg,normal_x,normal_y,"
    "normal_z,offset_m,tilt_radius_m";
const char* kTableHeader =
    "column,strategy,mirror_deg,plane,images_easy,images_hard,map50_easy,map50_hard,map50_avg,"
    "map50_all,map75_easy,map75_hard,map75_avg,map75_all,map50_95_all,coverage_target,"
    "coverage_relative,coverage_all,targets,paper_map50_avg,paper_map75_avg,paper_coverage";

std::string Pct(double v) { return v < 0 ? "nan" : Fmt(100.0 * v, 2); }

// Evaluates one frame of one set in the given columns (all of one displacement).
struct FrameOutput {
  std::map<std::string, std::vector<pipeline::CocoDetection>> detections;
  std::vector<Table1Coverage> coverage;
  std::vector<Table1TiltRecord> tilts;
};

// Where a frame is in its set, and how the set was rendered (for re-rendering its scans).
struct FrameContext {
  const datasets::EvalScene* scene = nullptr;
  const datasets::EvalFrame* frame = nullptr;
  int scene_index = 0, frame_index = 0;
  datasets::EvalSetOptions set_options;
};

// The capture a plane's columns fuse: with Table1Tilts::kPlanner the stored direct and
// second-sensor scans plus reflection scans rendered at the tilts the pipeline plans from the
// direct scan through `plane` (occlusion detection, then PlanTilts; no joint state, no true
// mirror); with kOracle the stored capture as it is.
datasets::Capture CaptureForPlane(const FrameContext& fc, const datasets::Capture& stored,
                                  const geometry::Plane& plane, double tilt_radius_m,
                                  const Table1Options& o, Table1TiltRecord* record) {
  const datasets::CellConfig& cell = fc.scene->cell;
  for (double t : fc.frame->reflection_tilts_rad) record->oracle_deg.push_back(Round(t * kRadToDeg, 6));
  if (o.tilts == Table1Tilts::kOracle) {
    record->planned_deg = record->oracle_deg;
    return stored;
  }
  const datasets::Scan* direct = nullptr;
  std::vector<const datasets::Scan*> others;  // the second sensor's
  for (const datasets::Scan& s : stored.scans) {
    if (s.sensor_id != cell.sensor.id) others.push_back(&s);
    else if (!direct && std::abs(s.tilt_rad) <= 1e-12) direct = &s;
  }
  if (!direct) throw InputError(fc.frame->dir, "scans", "no direct scan (main sensor at tilt 0)");
  const pipeline::OcclusionDetection det = pipeline::DetectOcclusions(cell, *direct, o.occlusion);
  const std::vector<pipeline::PlanningMirror> mirrors = {pipeline::MakePlanningMirror(cell, 0, plane)};
  const pipeline::TiltPlan plan =
      pipeline::PlanTilts(cell, pipeline::PlanningTiltUnit(cell, tilt_radius_m), mirrors, det, o.planning);
  record->regions = static_cast<int>(det.regions.size());
  record->unreachable = plan.unreachable;
  datasets::Capture out;
  out.cell_name = stored.cell_name;
  out.scans.push_back(*direct);
  for (std::size_t k = 0; k < plan.scans.size(); ++k) {
    const double tilt = plan.scans[k].tilt_cmd_rad;
    record->planned_deg.push_back(Round(tilt * kRadToDeg, 6));
    out.scans.push_back(datasets::RenderEvalReflection(*fc.scene, *fc.frame, fc.scene_index, fc.frame_index,
                                                       static_cast<int>(k), tilt, fc.set_options)
                            .scan);
  }
  for (const datasets::Scan* s : others) out.scans.push_back(*s);
  return out;
}

FrameOutput EvaluateFrame(const FrameContext& fc, const datasets::BevGrid& grid, const std::string& set_dir,
                          int image_id, const std::vector<Table1Column>& columns, const Table1Options& o,
                          const std::map<double, Table1Calibration>& calibrations) {
  const datasets::EvalScene& scene = *fc.scene;
  const datasets::EvalFrame& frame = *fc.frame;
  FrameOutput out;
  const datasets::Capture stored = datasets::LoadCapture((fs::path(set_dir) / frame.dir).string());
  const pipeline::BevOptions bev = pipeline::BevOptionsForCell(scene.cell, o.bev);
  const bool own_grid = std::abs(o.CoverageResolution() - grid.resolution_m) > 1e-12;
  const datasets::BevGrid coverage_grid =
      own_grid ? datasets::MakeBevGrid(scene.cell.boxes, o.CoverageResolution()) : grid;
  std::vector<std::vector<std::uint8_t>> masks;
  std::vector<double> heights;
  for (const auto& b : scene.boxes) {
    masks.push_back(datasets::RasterizeBoxBev(coverage_grid, b));
    heights.push_back(b.size_m.z());
  }
  const std::set<int> targets(frame.occluded_boxes.begin(), frame.occluded_boxes.end());
  // One fusion per plane.
  std::map<int, pipeline::FusedCloud> fused;
  for (const Table1Column& c : columns) {
    const int key = static_cast<int>(c.plane);
    if (!fused.count(key)) {
      geometry::Plane plane;
      double radius = 0.0;
      if (c.plane == Table1Plane::kNominal) {
        plane = datasets::NominalMirror(scene.cell, 0).plane().Canonical();
        radius = scene.cell.tilt.Nominal().radius();
      } else {
        const Table1Calibration& cal = calibrations.at(c.displacement_deg);
        plane = cal.plane;
        radius = cal.tilt_radius_m;
      }
      Table1TiltRecord record;
      record.displacement_deg = c.displacement_deg;
      record.plane = c.plane;
      record.image_id = image_id;
      const datasets::Capture capture = CaptureForPlane(fc, stored, plane, radius, o, &record);
      out.tilts.push_back(std::move(record));
      fused[key] = pipeline::FuseToWorld(scene.cell, capture, plane, radius);
    }
    const pipeline::BevHeightImage image =
        pipeline::MakeBevHeightImage(fused.at(key), grid, bev, SourcesOf(c.strategy));
    std::vector<pipeline::CocoDetection>& dets = out.detections[c.name];
    for (pipeline::BoxDetection& d : pipeline::DetectBoxes(image, o.detector)) {
      pipeline::CocoDetection cd;
      cd.image_id = image_id;
      cd.category_id = 1;
      cd.mask = std::move(d.mask);
      cd.score = d.score;
      dets.push_back(std::move(cd));
    }
    const std::vector<double> cov = pipeline::BoxCoverage(
        own_grid ? pipeline::MakeBevHeightImage(fused.at(key), coverage_grid, bev, SourcesOf(c.strategy))
            : image,
        masks, heights, o.coverage_tolerance_m);
    for (std::size_t b = 0; b < cov.size(); ++b)
      out.coverage.push_back({c.name, image_id, static_cast<int>(b), targets.count(static_cast<int>(b)) > 0,
                              Round(cov[b], 6)});
  }
  return out;
}

Table1Calibration Recalibrate(const datasets::CellConfig& cell, const Table1Options& o, double deg) {
  Table1Calibration c;
  c.displacement_deg = deg;
  datasets::MirrorDisplacement disp;
  disp.rot_horizontal_rad = deg * kDegToRad;
  datasets::CellConfig displaced = cell;
  displaced.mirrors.at(0).displacement = disp;
  const std::vector<double> tilts = datasets::AutoReflectionTilts(
      displaced, datasets::SceneState::FromCell(displaced), o.calibration_tilts);
  datasets::RenderOptions ro;
  ro.decimation = o.calibration_decimation;
  ro.num_threads = o.render_threads;
  const std::uint64_t seed = Key(Key(o.seed, Fnv1a("table1-calibration")), Quantised(deg, 1e3)) >> 1;
  datasets::CellConfig nominal = cell;
  nominal.mirrors.at(0).displacement = datasets::MirrorDisplacement{};
  const datasets::SimulatedCalibration sim = datasets::SimulateCalibration(nominal, disp, tilts, seed, ro);
  const calib::CalibrationProblem problem = calib::MakeCalibrationProblem(sim.cell, {sim.capture});
  calib::CalibrationOptions co;
  co.seed = seed;
  co.threads = o.render_threads;
  const calib::CalibrationSummary s = calib::Calibrate(problem, co);
  const geometry::Plane nominal_plane = problem.nominal_mirror.plane().Canonical();
  c.nominal_rotation_deg =
      Round(geometry::ComputeMirrorError(nominal_plane, sim.true_plane).rotation_rad * kRadToDeg, 6);
  c.success = s.success;
  if (s.success) {
    const geometry::MirrorError e = geometry::ComputeMirrorError(s.plane, sim.true_plane);
    c.rotation_deg = Round(e.rotation_rad * kRadToDeg, 6);
    c.translation_mm = Round(e.translation_m * 1e3, 6);
    c.plane = s.plane;
    c.tilt_radius_m = s.tilt_radius_m;
  } else {
    // A failed calibration leaves the nominal model in place (what a cell would keep using).
    c.rotation_deg = c.nominal_rotation_deg;
    c.translation_mm = Round(geometry::ComputeMirrorError(nominal_plane, sim.true_plane).translation_m * 1e3, 6);
    c.plane = nominal_plane;
    c.tilt_radius_m = problem.nominal_tilt.radius();
    Log(LogLevel::kWarning, "table1: recalibration at " + DisplacementTag(deg) +
                                " deg failed (" + s.failure_reason + "); its columns use the nominal plane");
  }
  // Written with %.17g: what is read back is what was used.
  return c;
}

std::string ColumnFile(const std::string& column) { return column + ".json"; }

void SortCanonically(Table1Result& r) {
  std::sort(r.frames.begin(), r.frames.end(),
            [](const Table1Frame& a, const Table1Frame& b) { return a.index < b.index; });
  std::map<std::string, int> order;
  const std::vector<Table1Column> columns = r.options.Columns();
  for (std::size_t k = 0; k < columns.size(); ++k) order[columns[k].name] = static_cast<int>(k);
  std::stable_sort(r.coverage.begin(), r.coverage.end(), [&](const Table1Coverage& a, const Table1Coverage& b) {
    const int ca = order.count(a.column) ? order[a.column] : -1, cb = order.count(b.column) ? order[b.column] : -1;
    if (ca != cb) return ca < cb;
    if (a.image_id != b.image_id) return a.image_id < b.image_id;
    return a.box < b.box;
  });
  std::stable_sort(r.tilts.begin(), r.tilts.end(), [](const Table1TiltRecord& a, const Table1TiltRecord& b) {
    if (a.displacement_deg != b.displacement_deg) return a.displacement_deg < b.displacement_deg;
    if (a.plane != b.plane) return a.plane < b.plane;
    return a.image_id < b.image_id;
  });
  for (auto& [name, dets] : r.detections)
    std::stable_sort(dets.begin(), dets.end(), [](const pipeline::CocoDetection& a, const pipeline::CocoDetection& b) {
      return a.image_id < b.image_id;
    });
  std::sort(r.ground_truth.images.begin(), r.ground_truth.images.end(),
            [](const pipeline::CocoImage& a, const pipeline::CocoImage& b) { return a.id < b.id; });
  std::sort(r.ground_truth.annotations.begin(), r.ground_truth.annotations.end(),
            [](const pipeline::CocoAnnotation& a, const pipeline::CocoAnnotation& b) { return a.id < b.id; });
}

}  // namespace

const char* ToString(Table1Strategy s) { return kStrategyNames[static_cast<int>(s)]; }
const char* ToString(Table1Tilts t) { return t == Table1Tilts::kPlanner ? "planner" : "oracle"; }

Table1TiltDifference CompareTilts(const std::vector<Table1TiltRecord>& records) {
  Table1TiltDifference d;
  double sum = 0.0;
  int n = 0;
  for (const Table1TiltRecord& r : records) {
    if (r.oracle_deg.empty()) continue;
    if (r.planned_deg.empty()) {
      ++d.frames_unplanned;
      continue;
    }
    ++d.frames;
    for (double t : r.oracle_deg) {
      double best = std::numeric_limits<double>::infinity();
      for (double p : r.planned_deg) best = std::min(best, std::abs(p - t));
      sum += best;
      ++n;
      d.max_deg = std::max(d.max_deg, best);
    }
  }
  d.mean_deg = n ? sum / n : 0.0;
  return d;
}

std::string Table1Options::Validate() const {
  if (scenes < 1 || scenes > 99) return "scenes: must be in [1, 99]";
  if (frames < 1 || frames > 999) return "frames: must be in [1, 999]";
  if (decimation < 1 || decimation > 16) return "decimation: must be in [1, 16]";
  if (!std::isfinite(displacement_deg) || std::abs(displacement_deg) > 15.0)
    return "displacement_deg: must be finite, within +-15 deg";
  for (double d : sweep_deg)
    if (!std::isfinite(d) || std::abs(d) > 15.0) return "sweep_deg: each must be finite, within +-15 deg";
  if (const std::string e = occlusion.Validate(); !e.empty()) return NestedError("occlusion", e);
  if (const std::string e = planning.Validate(); !e.empty()) return NestedError("planning", e);
  if (calibration_decimation < 1 || calibration_decimation > 16)
    return "calibration_decimation: must be in [1, 16]";
  if (calibration_tilts < 1 || calibration_tilts > 8) return "calibration_tilts: must be in [1, 8]";
  {
    // A negative threshold means "the cell's", resolved per scene (BevOptionsForCell).
    pipeline::BevOptions b = bev;
    if (b.height_threshold_m < 0.0) b.height_threshold_m = 0.3;
    if (const std::string e = b.Validate(); !e.empty()) return NestedError("bev", e);
  }
  if (const std::string e = detector.Validate(); !e.empty()) return NestedError("detector", e);
  if (!std::isfinite(coverage_tolerance_m) || coverage_tolerance_m < 0.0)
    return "coverage_tolerance_m: must be finite and >= 0";
  if (!std::isfinite(coverage_resolution_m) || coverage_resolution_m < 0.0 || coverage_resolution_m > 0.2)
    return "coverage_resolution_m: must be in [0, 0.2] m";
  if (shard_count < 1) return "shard_count: must be >= 1";
  if (shard_index < 1 || shard_index > shard_count) return "shard_index: must be in [1, shard_count]";
  if (jobs < 1 || jobs > kMaxThreads)
    return "jobs: must be in [1, " + std::to_string(kMaxThreads) + "]";
  if (render_threads < 1 || render_threads > kMaxThreads)
    return "render_threads: must be in [1, " + std::to_string(kMaxThreads) + "]";
  return "";
}

std::vector<double> Table1Options::Displacements() const {
  // Quantised to the 0.001 deg they are written with; 0 (the undisplaced set) first.
  std::vector<double> d;
  for (double x : sweep_deg) d.push_back(Round(x, 3));
  d.push_back(Round(displacement_deg, 3));
  std::sort(d.begin(), d.end());
  std::vector<double> out = {0.0};
  for (double x : d)
    if (std::abs(x) >= 5e-4 && std::abs(x - out.back()) >= 5e-4) out.push_back(x);
  return out;
}

std::vector<Table1Column> Table1Options::Columns() const {
  std::vector<Table1Column> c;
  for (int k = 0; k < 4; ++k) c.push_back({kStrategyNames[k], static_cast<Table1Strategy>(k), 0.0, Table1Plane::kNominal});
  for (double d : Displacements()) {
    if (d == 0.0) continue;
    c.push_back({"nominal@" + DisplacementTag(d), Table1Strategy::kDirectReflection, d, Table1Plane::kNominal});
    c.push_back({"calibrated@" + DisplacementTag(d), Table1Strategy::kDirectReflection, d, Table1Plane::kCalibrated});
  }
  return c;
}

std::string Table1Options::ConfigText() const {
  std::ostringstream os;
  std::vector<std::string> sweep;
  for (double d : sweep_deg) sweep.push_back(Fmt(d, 3));
  os << "study=table1\nseed=" << seed << "\nscenes=" << scenes << "\nframes=" << frames
     << "\ndecimation=" << decimation << "\nnoise=" << (noise ? "true" : "false")
     << "\ndisplacement_deg=" << Fmt(displacement_deg, 3) << "\nsweep_deg=" << Join(sweep, ';')
     << "\ntilts=" << ToString(tilts)
     << "\nplanning.merge_targets=" << (planning.merge_targets ? "true" : "false")
     << "\ncalibration_decimation=" << calibration_decimation
     << "\ncalibration_tilts=" << calibration_tilts
     << "\nbev.height_threshold_m=" << Exact(bev.height_threshold_m)
     << "\nbev.floor_band_m=" << Exact(bev.floor_band_m)
     << "\nbev.exclude_footprints=" << bev.exclude_footprints.size()
     << "\nbev.exclude_margin_m=" << Exact(bev.exclude_margin_m)
     << "\ndetector.min_object_height_m=" << Exact(detector.min_object_height_m)
     << "\ndetector.close_radius_m=" << Exact(detector.close_radius_m)
     << "\ndetector.height_step_m=" << Exact(detector.height_step_m)
     << "\ndetector.min_area_m2=" << Exact(detector.min_area_m2)
     << "\ndetector.min_side_m=" << Exact(detector.min_side_m)
     << "\ndetector.top_tolerance_m=" << Exact(detector.top_tolerance_m)
     << "\ndetector.min_score=" << Exact(detector.min_score)
     << "\ndetector.mask=" << (detector.mask == pipeline::BoxMaskMode::kRectangle ? "rectangle" : "region")
     << "\ncoverage_tolerance_m=" << Exact(coverage_tolerance_m)
     << "\ncoverage_resolution_m=" << Exact(coverage_resolution_m) << "\n";
  return os.str();
}

Table1Result RunTable1(const datasets::CellConfig& cell_in, const Table1Options& o,
                       const std::string& out_dir, const Table1Progress& progress) {
  ThrowIfInvalid(o.Validate());
  datasets::ValidateCell(cell_in, "<cell>");
  if (cell_in.mirrors.empty()) throw InputError("<cell>", "mirrors", "Table I needs a mirror");
  if (cell_in.robots.empty()) throw InputError("<cell>", "robots", "Table I needs a robot");
  const auto t0 = std::chrono::steady_clock::now();
  Table1Result r;
  r.options = o;
  r.cell_name = cell_in.name;
  {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%016llx",
                  static_cast<unsigned long long>(Fnv1a(datasets::CellToYaml(cell_in))));
    r.cell_hash = buf;
  }
  r.planned_frames = o.scenes * o.frames;
  // The output directory is checked before minutes of rendering, not after.
  std::error_code ec;
  fs::create_directories(out_dir, ec);
  if (ec || !fs::is_directory(out_dir)) throw InputError(out_dir, "<dir>", "cannot create the output directory");
  const fs::path root = o.eval_set_root.empty() ? fs::path(out_dir) / "eval_sets" : fs::path(o.eval_set_root);
  fs::create_directories(root, ec);
  if (ec) throw InputError(root.string(), "<dir>", "cannot create: " + ec.message());

  const std::vector<Table1Column> all_columns = o.Columns();
  std::map<double, Table1Calibration> calibrations;
  for (double d : o.Displacements()) {
    if (d == 0.0) continue;
    if (progress) progress(-1, 0, "recalibrating the mirror at " + DisplacementTag(d) + " deg");
    calibrations[d] = Recalibrate(cell_in, o, d);
    r.calibrations.push_back(calibrations[d]);
  }

  std::vector<int> mine;  // this shard's (scene, frame) numbers
  for (int k = 0; k < r.planned_frames; ++k)
    if (k % o.shard_count == o.shard_index - 1) mine.push_back(k);
  const int total = static_cast<int>(mine.size() * o.Displacements().size());
  int done = 0;
  std::vector<double> frame_seconds(mine.size(), 0.0);
  std::mutex mu;

  for (double d : o.Displacements()) {
    std::vector<Table1Column> columns;
    for (const Table1Column& c : all_columns)
      if (std::abs(c.displacement_deg - d) < 5e-4) columns.push_back(c);
    datasets::CellConfig cell = cell_in;
    cell.mirrors.at(0).displacement = datasets::MirrorDisplacement{};
    cell.mirrors.at(0).displacement.rot_horizontal_rad = d * kDegToRad;
    datasets::EvalSetOptions eo;
    eo.scenes = o.scenes;
    eo.frames = o.frames;
    eo.seed = o.seed;
    eo.decimation = o.decimation;
    eo.noise = o.noise;
    eo.num_threads = o.render_threads;
    eo.overwrite = true;  // only ever replaces a directory holding eval_set.yaml
    const std::string set_dir = (root / ("mirror_" + DisplacementTag(d))).string();
    if (progress) progress(-1, 0, "generating the eval set with the mirror at " + DisplacementTag(d) + " deg");
    const datasets::EvalSetSummary set = datasets::GenerateEvalSet(cell, set_dir, eo);

    if (d == 0.0) {
      for (int k : mine) {
        const int si = k / o.frames, fi = k % o.frames;
        const datasets::EvalScene& sc = set.scenes.at(si);
        const int id = ImageId(si, fi);
        r.ground_truth.images.push_back({id, set.grid.width_px, set.grid.height_px, sc.frames.at(fi).dir});
        for (std::size_t b = 0; b < sc.boxes.size(); ++b) {
          pipeline::CocoAnnotation a;
          a.id = AnnotationId(id, static_cast<int>(b));
          a.image_id = id;
          a.mask = datasets::RasterizeBoxBev(set.grid, sc.boxes[b]);
          r.ground_truth.annotations.push_back(std::move(a));
        }
        Table1Frame f;
        f.index = k;
        f.image_id = id;
        f.scene = si;
        f.frame = fi;
        f.hard = sc.hard;
        f.boxes = static_cast<int>(sc.boxes.size());
        f.targets = sc.frames.at(fi).occluded_boxes;
        r.frames.push_back(f);
      }
    }
    std::vector<FrameOutput> outputs(mine.size());
    ParallelTasks(static_cast<int>(mine.size()), o.jobs, [&](int i) {
      const auto t1 = std::chrono::steady_clock::now();
      const int si = mine[i] / o.frames, fi = mine[i] % o.frames;
      const datasets::EvalScene& sc = set.scenes.at(si);
      FrameContext fc;
      fc.scene = &sc;
      fc.frame = &sc.frames.at(fi);
      fc.scene_index = si;
      fc.frame_index = fi;
      fc.set_options = eo;
      // Frames run concurrently (jobs); each re-render uses the render threads of one frame.
      outputs[i] = EvaluateFrame(fc, set.grid, set_dir, ImageId(si, fi), columns, o, calibrations);
      const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t1).count();
      std::lock_guard<std::mutex> lock(mu);
      frame_seconds[i] += s;
      ++done;
      if (progress) progress(done, total, sc.frames.at(fi).dir + " (mirror " + DisplacementTag(d) + ")");
    });
    for (FrameOutput& f : outputs) {
      for (auto& [name, dets] : f.detections)
        for (auto& x : dets) r.detections[name].push_back(std::move(x));
      for (auto& c : f.coverage) r.coverage.push_back(std::move(c));
      for (auto& t : f.tilts) r.tilts.push_back(std::move(t));
    }
    for (const Table1Column& c : columns) r.detections[c.name];  // a column with no detection
    if (!o.keep_eval_sets) {
      fs::remove_all(set_dir, ec);
      if (ec) Log(LogLevel::kWarning, "table1: cannot remove " + set_dir + ": " + ec.message());
    }
  }
  for (std::size_t i = 0; i < r.frames.size(); ++i) r.frames[i].seconds = frame_seconds[i];
  if (!o.keep_eval_sets && o.eval_set_root.empty()) fs::remove(root, ec);  // only if empty
  SortCanonically(r);
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return r;
}

std::vector<Table1Row> SummarizeTable1(const Table1Result& r) {
  std::vector<Table1Row> rows;
  std::set<int> easy_ids, hard_ids;
  for (const Table1Frame& f : r.frames) (f.hard ? hard_ids : easy_ids).insert(f.image_id);
  auto subset = [&](const std::set<int>& ids) {
    pipeline::CocoGroundTruth g;
    for (const auto& im : r.ground_truth.images)
      if (ids.count(im.id)) g.images.push_back(im);
    for (const auto& a : r.ground_truth.annotations)
      if (ids.count(a.image_id)) g.annotations.push_back(a);
    return g;
  };
  const pipeline::CocoGroundTruth gt_easy = subset(easy_ids), gt_hard = subset(hard_ids);
  auto dets_in = [](const std::vector<pipeline::CocoDetection>& d, const std::set<int>& ids) {
    std::vector<pipeline::CocoDetection> out;
    for (const auto& x : d)
      if (ids.count(x.image_id)) out.push_back(x);
    return out;
  };
  // Target coverage of the two-sensor column per (image, box): the reference.
  std::map<std::pair<int, int>, double> reference;
  for (const Table1Coverage& c : r.coverage)
    if (c.column == ToString(Table1Strategy::kTwoSensors)) reference[{c.image_id, c.box}] = c.coverage;

  const std::vector<Table1Column> columns = r.options.Columns();
  for (std::size_t k = 0; k < columns.size(); ++k) {
    Table1Row row;
    row.column = columns[k];
    row.images_easy = static_cast<int>(gt_easy.images.size());
    row.images_hard = static_cast<int>(gt_hard.images.size());
    const auto it = r.detections.find(columns[k].name);
    const std::vector<pipeline::CocoDetection> none;
    const std::vector<pipeline::CocoDetection>& dets = it == r.detections.end() ? none : it->second;
    auto score = [&](const pipeline::CocoGroundTruth& g, const std::set<int>& ids, double& m50, double& m75,
                     double* m5095) {
      if (g.images.empty()) return;
      const pipeline::CocoEvalSummary s = pipeline::EvaluateCoco(g, dets_in(dets, ids));
      m50 = s.MapAt(0.5);
      m75 = s.MapAt(0.75);
      if (m5095) *m5095 = s.MeanMap();
    };
    std::set<int> all_ids = easy_ids;
    all_ids.insert(hard_ids.begin(), hard_ids.end());
    score(gt_easy, easy_ids, row.map50_easy, row.map75_easy, nullptr);
    score(gt_hard, hard_ids, row.map50_hard, row.map75_hard, nullptr);
    score(r.ground_truth, all_ids, row.map50_all, row.map75_all, &row.map5095_all);
    auto avg = [](double a, double b) { return a < 0 ? b : b < 0 ? a : 0.5 * (a + b); };
    row.map50_avg = avg(row.map50_easy, row.map50_hard);
    row.map75_avg = avg(row.map75_easy, row.map75_hard);
    double sum_t = 0.0, sum_ref = 0.0, sum_all = 0.0;
    int n_all = 0;
    for (const Table1Coverage& c : r.coverage) {
      if (c.column != columns[k].name) continue;
      sum_all += c.coverage;
      ++n_all;
      if (!c.target) continue;
      sum_t += c.coverage;
      const auto ref = reference.find({c.image_id, c.box});
      sum_ref += ref == reference.end() ? 0.0 : ref->second;
      ++row.targets;
    }
    row.coverage_target = row.targets ? sum_t / row.targets : 0.0;
    row.coverage_relative = sum_ref > 0.0 ? sum_t / sum_ref : 0.0;
    row.coverage_all = n_all ? sum_all / n_all : 0.0;
    if (k < 4) {
      row.paper_map50 = kPaper[k].map50;
      row.paper_map75 = kPaper[k].map75;
      row.paper_coverage = kPaper[k].coverage;
    } else {
      row.paper_map50 = row.paper_map75 = row.paper_coverage = std::nan("");
    }
    rows.push_back(row);
  }
  return rows;
}

void WriteTable1(const Table1Result& r_in, const std::string& dir) {
  Table1Result r = r_in;
  SortCanonically(r);
  std::error_code ec;
  fs::create_directories(fs::path(dir) / "coco", ec);
  if (ec) throw InputError(dir, "<dir>", "cannot create: " + ec.message());
  const fs::path d(dir);
  datasets::WriteFileAtomically((d / "config.txt").string(),
                                r.options.ConfigText() + "cell=" + r.cell_name + "\ncell_hash=" + r.cell_hash + "\n");
  {
    std::ostringstream os;
    os << "shard=" << r.options.shard_index << "/" << r.options.shard_count << "\nframes=" << r.frames.size()
       << "\nplanned_frames=" << r.planned_frames << "\n";
    datasets::WriteFileAtomically((d / "shard.txt").string(), os.str());
  }
  {
    std::ostringstream os;
    os << kFramesHeader << "\n";
    for (const Table1Frame& f : r.frames) {
      std::vector<std::string> t;
      for (int b : f.targets) t.push_back(std::to_string(b));
      os << f.index << "," << f.image_id << "," << f.scene << "," << f.frame << "," << (f.hard ? "true" : "false")
         << "," << f.boxes << "," << Join(t, ';') << "\n";
    }
    datasets::WriteFileAtomically((d / "frames.csv").string(), os.str());
  }
  {
    std::ostringstream os;
    os << kCoverageHeader << "\n";
    for (const Table1Coverage& c : r.coverage)
      os << c.column << "," << c.image_id << "," << c.box << "," << (c.target ? "true" : "false") << ","
         << Fmt(c.coverage, 6) << "\n";
    datasets::WriteFileAtomically((d / "coverage.csv").string(), os.str());
  }
  {
    std::ostringstream os;
    os << kCalibrationsHeader << "\n";
    for (const Table1Calibration& c : r.calibrations)
      os << Fmt(c.displacement_deg, 3) << "," << (c.success ? "true" : "false") << "," << Fmt(c.rotation_deg, 6)
         << "," << Fmt(c.translation_mm, 6) << "," << Fmt(c.nominal_rotation_deg, 6) << "," << Exact(c.plane.n.x())
         << "," << Exact(c.plane.n.y()) << "," << Exact(c.plane.n.z()) << "," << Exact(c.plane.d) << ","
         << Exact(c.tilt_radius_m) << "\n";
    datasets::WriteFileAtomically((d / "calibrations.csv").string(), os.str());
  }
  {
    std::ostringstream os;
    os << kTiltsHeader << "\n";
    auto degs = [](const std::vector<double>& v) {
      std::vector<std::string> t;
      for (double x : v) t.push_back(Fmt(x, 6));
      return Join(t, ';');
    };
    for (const Table1TiltRecord& t : r.tilts)
      os << Fmt(t.displacement_deg, 3) << "," << (t.plane == Table1Plane::kNominal ? "nominal" : "calibrated")
         << "," << t.image_id << "," << t.regions << "," << t.unreachable << "," << degs(t.oracle_deg) << ","
         << degs(t.planned_deg) << "\n";
    datasets::WriteFileAtomically((d / "tilts.csv").string(), os.str());
  }
  {
    std::ostringstream os;
    os << "kind,name,seconds\n";
    for (const Table1Frame& f : r.frames) os << "frame," << f.index << "," << Fmt(f.seconds, 3) << "\n";
    os << "study,total," << Fmt(r.seconds, 3) << "\n";
    datasets::WriteFileAtomically((d / "timings.csv").string(), os.str());
  }
  pipeline::WriteCocoGroundTruth((d / "coco" / "ground_truth.json").string(), r.ground_truth);
  for (const Table1Column& c : r.options.Columns()) {
    const auto it = r.detections.find(c.name);
    pipeline::WriteCocoResults((d / "coco" / ColumnFile(c.name)).string(), r.ground_truth.images,
                               it == r.detections.end() ? std::vector<pipeline::CocoDetection>{} : it->second);
  }
  if (static_cast<int>(r.frames.size()) != r.planned_frames) return;  // a shard: merge scores it
  const std::vector<Table1Row> rows = SummarizeTable1(r);
  std::ostringstream t, s;
  t << kTableHeader << "\n";
  s << "mirror_deg,plane,map50_avg,map75_avg,map50_all,map75_all,coverage_relative\n";
  for (const Table1Row& x : rows) {
    const Table1Column& c = x.column;
    const char* plane = c.plane == Table1Plane::kNominal ? "nominal" : "calibrated";
    t << c.name << "," << ToString(c.strategy) << "," << Fmt(c.displacement_deg, 3) << "," << plane << ","
      << x.images_easy << "," << x.images_hard << "," << Pct(x.map50_easy) << "," << Pct(x.map50_hard) << ","
      << Pct(x.map50_avg) << "," << Pct(x.map50_all) << "," << Pct(x.map75_easy) << "," << Pct(x.map75_hard)
      << "," << Pct(x.map75_avg) << "," << Pct(x.map75_all) << "," << Pct(x.map5095_all) << ","
      << Fmt(100 * x.coverage_target, 2) << "," << Fmt(100 * x.coverage_relative, 2) << ","
      << Fmt(100 * x.coverage_all, 2) << "," << x.targets << "," << Fmt(x.paper_map50, 1) << ","
      << Fmt(x.paper_map75, 1) << "," << Fmt(x.paper_coverage, 1) << "\n";
    // The displacement figure: direct+reflection at every displacement (0 is both planes).
    if (c.strategy != Table1Strategy::kDirectReflection) continue;
    const std::vector<const char*> planes =
        c.displacement_deg == 0.0 ? std::vector<const char*>{"nominal", "calibrated"} : std::vector<const char*>{plane};
    for (const char* p : planes)
      s << Fmt(c.displacement_deg, 3) << "," << p << "," << Pct(x.map50_avg) << "," << Pct(x.map75_avg) << ","
        << Pct(x.map50_all) << "," << Pct(x.map75_all) << "," << Fmt(100 * x.coverage_relative, 2) << "\n";
  }
  datasets::WriteFileAtomically((d / "table1.csv").string(), t.str());
  datasets::WriteFileAtomically((d / "sweep.csv").string(), s.str());
}

Table1Result ReadTable1(const std::string& dir) {
  const fs::path d(dir);
  Table1Result r;
  // config.txt: the options that matter for reading (columns, shard size) are parsed; the
  // rest is compared as text by MergeTable1.
  {
    const std::string source = (d / "config.txt").string();
    std::map<std::string, std::string> kv;
    std::istringstream is(ReadAll(d / "config.txt"));
    std::string line;
    while (std::getline(is, line)) {
      const auto eq = line.find('=');
      if (eq != std::string::npos) kv[line.substr(0, eq)] = line.substr(eq + 1);
    }
    auto get = [&](const std::string& k) {
      const auto it = kv.find(k);
      if (it == kv.end()) throw InputError(source, k, "missing");
      return it->second;
    };
    if (get("study") != "table1") throw InputError(source, "study", "not a table1 result");
    r.options.seed = std::strtoull(get("seed").c_str(), nullptr, 10);
    r.options.scenes = ParseInteger(get("scenes"), source, "scenes");
    r.options.frames = ParseInteger(get("frames"), source, "frames");
    r.options.decimation = ParseInteger(get("decimation"), source, "decimation");
    r.options.noise = ParseFlag(get("noise"), source, "noise");
    r.options.displacement_deg = ParseNumber(get("displacement_deg"), source, "displacement_deg");
    r.options.sweep_deg.clear();
    for (const std::string& s : Split(get("sweep_deg"), ';'))
      r.options.sweep_deg.push_back(ParseNumber(s, source, "sweep_deg"));
    // Results written before the planner existed read their scans' tilts from the eval set.
    const std::string tilts = kv.count("tilts") ? kv.at("tilts") : "oracle";
    if (tilts != "planner" && tilts != "oracle") throw InputError(source, "tilts", "'" + tilts + "' is not planner or oracle");
    r.options.tilts = tilts == "planner" ? Table1Tilts::kPlanner : Table1Tilts::kOracle;
    if (kv.count("planning.merge_targets"))
      r.options.planning.merge_targets = ParseFlag(kv.at("planning.merge_targets"), source, "planning.merge_targets");
    r.options.calibration_decimation = ParseInteger(get("calibration_decimation"), source, "calibration_decimation");
    r.options.calibration_tilts = ParseInteger(get("calibration_tilts"), source, "calibration_tilts");
    r.options.bev.height_threshold_m = ParseNumber(get("bev.height_threshold_m"), source, "bev.height_threshold_m");
    r.options.bev.floor_band_m = ParseNumber(get("bev.floor_band_m"), source, "bev.floor_band_m");
    r.options.bev.exclude_margin_m = ParseNumber(get("bev.exclude_margin_m"), source, "bev.exclude_margin_m");
    auto& det = r.options.detector;
    det.min_object_height_m = ParseNumber(get("detector.min_object_height_m"), source, "detector.min_object_height_m");
    det.close_radius_m = ParseNumber(get("detector.close_radius_m"), source, "detector.close_radius_m");
    det.height_step_m = ParseNumber(get("detector.height_step_m"), source, "detector.height_step_m");
    det.min_area_m2 = ParseNumber(get("detector.min_area_m2"), source, "detector.min_area_m2");
    det.min_side_m = ParseNumber(get("detector.min_side_m"), source, "detector.min_side_m");
    det.top_tolerance_m = ParseNumber(get("detector.top_tolerance_m"), source, "detector.top_tolerance_m");
    det.min_score = ParseNumber(get("detector.min_score"), source, "detector.min_score");
    det.mask = get("detector.mask") == "region" ? pipeline::BoxMaskMode::kRegion : pipeline::BoxMaskMode::kRectangle;
    r.options.coverage_tolerance_m = ParseNumber(get("coverage_tolerance_m"), source, "coverage_tolerance_m");
    r.options.coverage_resolution_m = ParseNumber(get("coverage_resolution_m"), source, "coverage_resolution_m");
    r.cell_name = get("cell");
    r.cell_hash = get("cell_hash");
    ThrowIfInvalid(r.options.Validate(), source);
  }
  {
    const std::string source = (d / "shard.txt").string();
    std::istringstream is(ReadAll(d / "shard.txt"));
    std::string line;
    while (std::getline(is, line)) {
      if (line.rfind("planned_frames=", 0) == 0)
        r.planned_frames = ParseInteger(line.substr(15), source, "planned_frames");
      if (line.rfind("shard=", 0) == 0) {
        const std::vector<std::string> kn = Split(line.substr(6), '/');
        if (kn.size() != 2) throw InputError(source, "shard", "malformed");
        r.options.shard_index = ParseInteger(kn[0], source, "shard");
        r.options.shard_count = ParseInteger(kn[1], source, "shard");
      }
    }
  }
  {
    const Csv t = ReadCsvFile(d / "frames.csv", kFramesHeader);
    for (std::size_t i = 0; i < t.rows.size(); ++i) {
      const auto& c = t.rows[i];
      Table1Frame f;
      f.index = ParseInteger(c[0], t.source, t.Field(i, "index"));
      f.image_id = ParseInteger(c[1], t.source, t.Field(i, "image_id"));
      f.scene = ParseInteger(c[2], t.source, t.Field(i, "scene"));
      f.frame = ParseInteger(c[3], t.source, t.Field(i, "frame"));
      f.hard = ParseFlag(c[4], t.source, t.Field(i, "hard"));
      f.boxes = ParseInteger(c[5], t.source, t.Field(i, "boxes"));
      for (const std::string& b : Split(c[6], ';')) f.targets.push_back(ParseInteger(b, t.source, t.Field(i, "targets")));
      r.frames.push_back(f);
    }
  }
  {
    const Csv t = ReadCsvFile(d / "coverage.csv", kCoverageHeader);
    for (std::size_t i = 0; i < t.rows.size(); ++i) {
      const auto& c = t.rows[i];
      Table1Coverage x;
      x.column = c[0];
      x.image_id = ParseInteger(c[1], t.source, t.Field(i, "image_id"));
      x.box = ParseInteger(c[2], t.source, t.Field(i, "box"));
      x.target = ParseFlag(c[3], t.source, t.Field(i, "target"));
      x.coverage = ParseNumber(c[4], t.source, t.Field(i, "coverage"));
      r.coverage.push_back(x);
    }
  }
  {
    const Csv t = ReadCsvFile(d / "calibrations.csv", kCalibrationsHeader);
    for (std::size_t i = 0; i < t.rows.size(); ++i) {
      const auto& c = t.rows[i];
      Table1Calibration x;
      x.displacement_deg = ParseNumber(c[0], t.source, t.Field(i, "mirror_deg"));
      x.success = ParseFlag(c[1], t.source, t.Field(i, "success"));
      x.rotation_deg = ParseNumber(c[2], t.source, t.Field(i, "rotation_deg"));
      x.translation_mm = ParseNumber(c[3], t.source, t.Field(i, "translation_mm"));
      x.nominal_rotation_deg = ParseNumber(c[4], t.source, t.Field(i, "nominal_rotation_deg"));
      x.plane.n = Vec3(ParseNumber(c[5], t.source, t.Field(i, "normal_x")), ParseNumber(c[6], t.source, t.Field(i, "normal_y")),
                       ParseNumber(c[7], t.source, t.Field(i, "normal_z")));
      x.plane.d = ParseNumber(c[8], t.source, t.Field(i, "offset_m"));
      x.tilt_radius_m = ParseNumber(c[9], t.source, t.Field(i, "tilt_radius_m"));
      r.calibrations.push_back(x);
    }
  }
  if (fs::exists(d / "tilts.csv")) {
    const Csv t = ReadCsvFile(d / "tilts.csv", kTiltsHeader);
    for (std::size_t i = 0; i < t.rows.size(); ++i) {
      const auto& c = t.rows[i];
      Table1TiltRecord x;
      x.displacement_deg = ParseNumber(c[0], t.source, t.Field(i, "mirror_deg"));
      if (c[1] != "nominal" && c[1] != "calibrated") throw InputError(t.source, t.Field(i, "plane"), "'" + c[1] + "'");
      x.plane = c[1] == "nominal" ? Table1Plane::kNominal : Table1Plane::kCalibrated;
      x.image_id = ParseInteger(c[2], t.source, t.Field(i, "image_id"));
      x.regions = ParseInteger(c[3], t.source, t.Field(i, "regions"));
      x.unreachable = ParseInteger(c[4], t.source, t.Field(i, "unreachable"));
      for (const std::string& v : Split(c[5], ';')) x.oracle_deg.push_back(ParseNumber(v, t.source, t.Field(i, "oracle_deg")));
      for (const std::string& v : Split(c[6], ';')) x.planned_deg.push_back(ParseNumber(v, t.source, t.Field(i, "planned_deg")));
      r.tilts.push_back(x);
    }
  }
  if (fs::exists(d / "timings.csv")) {
    std::istringstream is(ReadAll(d / "timings.csv"));
    std::string line;
    std::map<int, double> s;
    while (std::getline(is, line)) {
      const auto c = Split(line, ',');
      if (c.size() != 3) continue;
      if (c[0] == "frame") s[std::atoi(c[1].c_str())] = std::atof(c[2].c_str());
      if (c[0] == "study") r.seconds = std::atof(c[2].c_str());
    }
    for (auto& f : r.frames)
      if (s.count(f.index)) f.seconds = s[f.index];
  }
  r.ground_truth = pipeline::ReadCocoGroundTruth((d / "coco" / "ground_truth.json").string());
  for (const Table1Column& c : r.options.Columns())
    r.detections[c.name] =
        pipeline::ReadCocoResults((d / "coco" / ColumnFile(c.name)).string(), r.ground_truth.images);
  return r;
}

Table1Result MergeTable1(const std::vector<std::string>& dirs, const std::string& out_dir) {
  if (dirs.empty()) throw InputError("<merge>", "shards", "no shard directory given");
  Table1Result m;
  std::string config0;
  std::map<int, std::string> seen;
  for (std::size_t i = 0; i < dirs.size(); ++i) {
    const std::string config = ReadAll(fs::path(dirs[i]) / "config.txt");
    Table1Result s = ReadTable1(dirs[i]);
    if (i == 0) {
      config0 = config;
      m = s;
      m.frames.clear();
      m.coverage.clear();
      m.tilts.clear();
      m.ground_truth.images.clear();
      m.ground_truth.annotations.clear();
      for (auto& [name, dets] : m.detections) dets.clear();
      m.seconds = 0.0;
    } else if (config != config0) {
      throw InputError((fs::path(dirs[i]) / "config.txt").string(), "<config>",
                       "differs from " + dirs[0] + ": not shards of one study");
    }
    for (const Table1Frame& f : s.frames) {
      const auto [it, inserted] = seen.emplace(f.index, dirs[i]);
      if (!inserted)
        throw InputError(dirs[i], "frame " + std::to_string(f.index), "also in " + it->second + " (overlapping shards)");
      m.frames.push_back(f);
    }
    for (auto& x : s.coverage) m.coverage.push_back(std::move(x));
    for (auto& x : s.tilts) m.tilts.push_back(std::move(x));
    for (auto& x : s.ground_truth.images) m.ground_truth.images.push_back(std::move(x));
    for (auto& x : s.ground_truth.annotations) m.ground_truth.annotations.push_back(std::move(x));
    for (auto& [name, dets] : s.detections)
      for (auto& x : dets) m.detections[name].push_back(std::move(x));
    m.seconds += s.seconds;
  }
  for (int k = 0; k < m.planned_frames; ++k)
    if (!seen.count(k))
      throw InputError("<merge>", "frame " + std::to_string(k),
                       "missing: no shard holds it (" + std::to_string(seen.size()) + " of " +
                           std::to_string(m.planned_frames) + " frames present)");
  m.options.shard_index = 1;
  m.options.shard_count = 1;
  SortCanonically(m);
  WriteTable1(m, out_dir);
  return m;
}

std::string FormatTable1Tilts(const Table1Result& r) {
  std::ostringstream os;
  os << "reflection tilts: " << ToString(r.options.tilts) << "\n";
  if (r.options.tilts == Table1Tilts::kOracle) return os.str();
  std::map<std::pair<double, int>, std::vector<Table1TiltRecord>> groups;
  for (const Table1TiltRecord& t : r.tilts) groups[{t.displacement_deg, static_cast<int>(t.plane)}].push_back(t);
  for (const auto& [key, records] : groups) {
    const Table1TiltDifference d = CompareTilts(records);
    int scans = 0, unreachable = 0;
    for (const auto& t : records) {
      scans += static_cast<int>(t.planned_deg.size());
      unreachable += t.unreachable;
    }
    os << "  mirror " << DisplacementTag(key.first) << " deg, "
       << (key.second == static_cast<int>(Table1Plane::kNominal) ? "nominal" : "calibrated") << " plane: "
       << scans << " scans planned for " << records.size() << " frames (" << d.frames_unplanned
       << " without a scan, " << unreachable << " unreachable targets); |planned - oracle| mean "
       << Fmt(d.mean_deg, 3) << " deg, max " << Fmt(d.max_deg, 3) << " deg\n";
  }
  return os.str();
}

std::string FormatTable1(const std::vector<Table1Row>& rows) {
  std::ostringstream os;
  char buf[512];
  std::snprintf(buf, sizeof buf, "%-19s %21s   %21s   %14s   %s\n", "", "mAP@50 (%)", "mAP@75 (%)",
                "coverage (%)", "paper (averaged)");
  os << buf;
  std::snprintf(buf, sizeof buf, "%-19s %6s %6s %7s   %6s %6s %7s   %6s %7s   %6s %6s %6s\n", "column", "easy",
                "hard", "avg", "easy", "hard", "avg", "target", "rel.", "mAP50", "mAP75", "cov.");
  os << buf;
  auto p = [](double v) { return v < 0 ? std::string("   n/a") : Fmt(100.0 * v, 1); };
  for (const Table1Row& r : rows) {
    const std::string paper = std::isfinite(r.paper_map50)
                                  ? Fmt(r.paper_map50, 1) + "   " + Fmt(r.paper_map75, 1) + "  " + Fmt(r.paper_coverage, 1)
                                  : "";
    std::snprintf(buf, sizeof buf, "%-19s %6s %6s %7s   %6s %6s %7s   %6s %7s%s%s\n", r.column.name.c_str(),
                  p(r.map50_easy).c_str(), p(r.map50_hard).c_str(), p(r.map50_avg).c_str(), p(r.map75_easy).c_str(),
                  p(r.map75_hard).c_str(), p(r.map75_avg).c_str(), Fmt(100 * r.coverage_target, 1).c_str(),
                  Fmt(100 * r.coverage_relative, 1).c_str(), paper.empty() ? "" : "   ", paper.c_str());
    os << buf;
  }
  return os.str();
}

}  // namespace mirrorcal::studies
