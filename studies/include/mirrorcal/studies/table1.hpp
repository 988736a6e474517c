#pragma once
/// @file table1.hpp
/// The paper's Table I on the simulator (docs/table1.md): box detection in the bird's-eye view
/// under a moving robot arm, scored with COCO mask mAP@50 / mAP@75 per easy / hard scenes, and
/// the target data coverage, for the four sensing strategies of the paper and what the paper
/// could not show: the mirror left at its nominal pose while the real one is displaced, with
/// and without recalibration.
///
/// One study = evaluation sets (datasets::GenerateEvalSet: scenes x frames, easy 1-3 / hard 4-6
/// boxes, the arm hiding at least one box in every frame) rendered with the true mirror at 0
/// and at each displacement studied; every frame is fused into W (pipeline::FuseToWorld), the
/// points of the strategy's scans rasterised into a BEV height image
/// (pipeline::MakeBevHeightImage), the boxes detected (pipeline::DetectBoxes) and every
/// ground-truth box's observed footprint share measured (pipeline::BoxCoverage). Detections of
/// all frames of a column are scored together (pipeline::EvaluateCoco, COCO's segm protocol).
///
/// Columns (Table1Column):
///   direct              the direct scan only (tilt 0)
///   reflection          the reflection scan(s) only (tilted; via-mirror points unreflected with
///                       the mirror the column fuses with, points beside the mirror as seen)
///   direct+reflection   both (the paper's proposal)
///   two-sensors         the direct scan and the fixed second sensor (the paper's baseline)
///   nominal@D           direct+reflection on the set rendered with the true mirror rotated by D
///                       deg about its horizontal axis, fused with the *nominal* plane
///   calibrated@D        the same frames fused with the plane calib::Calibrate estimated from a
///                       calibration capture of the displaced mirror (recalibration)
/// The four strategies use the undisplaced set, where nominal = true mirror.
///
/// Sharding: the frames of every set, in canonical order (set, scene, frame), are numbered; shard
/// K/N evaluates the frames with number % N == K - 1. Each shard generates the sets itself
/// (deterministic: same seeds, same files) and deletes them unless keep_eval_sets. A shard
/// writes its frames' ground truth and detections as COCO files; MergeTable1 concatenates the
/// shards and scores them, so a merged result equals the unsharded one (mAP is not an average
/// of per-shard mAPs).

#include <cstdint>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include "mirrorcal/datasets/cell.hpp"
#include "mirrorcal/pipeline/bev.hpp"
#include "mirrorcal/pipeline/coco.hpp"
#include "mirrorcal/pipeline/occlusion.hpp"
#include "mirrorcal/pipeline/tilt_planning.hpp"

namespace mirrorcal::studies {

enum class Table1Strategy {
  kDirect,            ///< "direct"
  kReflection,        ///< "reflection"
  kDirectReflection,  ///< "direct+reflection"
  kTwoSensors,        ///< "two-sensors"
};
const char* ToString(Table1Strategy s);

/// Which plane the via-mirror points are unreflected with.
enum class Table1Plane {
  kNominal,     ///< the cell's nominal mirror (the truth when the displacement is 0)
  kCalibrated,  ///< calib::Calibrate on a calibration capture of the displaced mirror
};

/// One column of the table (and one point of the displacement figure).
struct Table1Column {
  std::string name;               ///< "direct", ..., "nominal@+2.000", "calibrated@+2.000"
  Table1Strategy strategy = Table1Strategy::kDirectReflection;
  double displacement_deg = 0.0;  ///< true mirror rotation about its horizontal axis (deg)
  Table1Plane plane = Table1Plane::kNominal;
};

/// Where a frame's reflection scans are aimed.
enum class Table1Tilts {
  /// The pipeline (issue 11, steps 1-2): pipeline::DetectOcclusions on the frame's direct scan,
  /// pipeline::PlanTilts through the mirror plane the column fuses with (nominal or
  /// recalibrated), the scans re-rendered at the planned tilts from the frame's stored scene
  /// (datasets::RenderEvalReflection: the eval set's own noise streams). No joint state used.
  kPlanner,
  /// The eval set's scans, aimed by datasets::AutoReflectionTilts from the true arm joints and
  /// the true mirror (an oracle a real cell does not have).
  kOracle,
};
const char* ToString(Table1Tilts t);

struct Table1Options {
  std::uint64_t seed = 1;  ///< eval-set seed (datasets::EvalSetOptions::seed)
  int scenes = 8;          ///< scenes per set: the first (scenes + 1) / 2 easy, the rest hard
  int frames = 50;         ///< frames per scene
  /// Eval-set render decimation (1 = full 1280 x 1024; 4 renders 320 x 256, ~0.04 s a frame).
  int decimation = 4;
  bool noise = true;  ///< range noise in the eval sets
  /// The fifth column: the true mirror rotated by this about its horizontal axis (deg) while
  /// the fusion keeps the nominal plane; also fused with a recalibrated plane. 0 = no such
  /// columns.
  double displacement_deg = 2.0;
  /// The displacement figure: more rotations (deg), each with nominal and calibrated columns.
  /// 0 and displacement_deg are always included when the figure is drawn.
  std::vector<double> sweep_deg;
  Table1Tilts tilts = Table1Tilts::kPlanner;  ///< how the reflection scans are aimed
  pipeline::OcclusionOptions occlusion;       ///< kPlanner: occlusion detection (defaults)
  pipeline::TiltPlanningOptions planning;     ///< kPlanner: tilt planning (defaults)
  int calibration_decimation = 2;  ///< the recalibration capture's render decimation
  int calibration_tilts = 2;       ///< its reflection scans (AutoReflectionTilts)
  /// BEV height image; height_threshold_m < 0 = the cell's (pipeline::BevOptionsForCell).
  pipeline::BevOptions bev;
  pipeline::BoxDetectorOptions detector;
  double coverage_tolerance_m = 0.02;  ///< pipeline::BoxCoverage: a top pixel within this (m)
  /// Coverage is measured on its own BEV grid of this cell size (metres); 0 = automatic:
  /// 5 mm (the detection grid) times the render decimation. A decimated render samples the
  /// floor n times sparser, sparser still through the mirror, so at 5 mm the share would
  /// measure sampling density as much as visibility; growing the cell with the decimation
  /// keeps it a measure of what the views see (docs/table1.md compares decimations 1, 2, 4).
  double coverage_resolution_m = 0.0;
  /// The coverage grid's cell size this study uses (metres).
  double CoverageResolution() const {
    return coverage_resolution_m > 0.0 ? coverage_resolution_m : 0.005 * decimation;
  }

  // Execution (do not change the results)
  int shard_index = 1;  ///< K of --shard K/N, 1-based
  int shard_count = 1;  ///< N
  int jobs = 1;         ///< frames evaluated concurrently
  int render_threads = 2;
  /// Where the eval sets are generated (one subdirectory per displacement); "" = a
  /// subdirectory "eval_sets" of the output directory given to RunTable1.
  std::string eval_set_root;
  bool keep_eval_sets = false;  ///< keep the generated sets (else deleted after use)

  /// "" or "<field>: <reason>" for the first field out of range (geometry/error.hpp; the BEV
  /// and detector options prefixed "bev." / "detector.").
  std::string Validate() const;
  /// The options that determine the results, one "key=value" line each (canonical order):
  /// written to config.txt, compared by MergeTable1.
  std::string ConfigText() const;
  /// Every column the options ask for, in canonical order: the four strategies, then per
  /// displacement (ascending, without 0) nominal@D and calibrated@D.
  std::vector<Table1Column> Columns() const;
  /// The true mirror rotations with an eval set: 0 first, then the others ascending.
  std::vector<double> Displacements() const;
};

/// One evaluated frame.
struct Table1Frame {
  int index = 0;  ///< in the canonical order of all sets' frames (the shard key)
  int image_id = 0;  ///< COCO image id: scene * 1000 + frame + 1 (the same in every set)
  double displacement_deg = 0.0;
  int scene = 0;
  int frame = 0;
  bool hard = false;
  int boxes = 0;
  std::vector<int> targets;  ///< the frame's occluded boxes (EvalFrame::occluded_boxes)
  double seconds = 0.0;      ///< informational (timings.csv)
};

/// The observed share of one ground-truth box in one column and frame.
struct Table1Coverage {
  std::string column;
  int image_id = 0;
  int box = 0;
  bool target = false;  ///< the box is one the arm hides in the direct view
  double coverage = 0.0;  ///< pipeline::BoxCoverage, in [0, 1]
};

/// The reflection tilts of one frame and mirror plane: the ones used and the eval set's oracle.
struct Table1TiltRecord {
  double displacement_deg = 0.0;
  Table1Plane plane = Table1Plane::kNominal;  ///< the plane planned with (kPlanner)
  int image_id = 0;
  int regions = 0;      ///< occlusion regions detected in the direct scan (kPlanner)
  int unreachable = 0;  ///< of their targets, those no mirror sees (kPlanner)
  std::vector<double> oracle_deg;   ///< the eval set's (AutoReflectionTilts), commanded (deg)
  std::vector<double> planned_deg;  ///< PlanTilts' scans, commanded (deg); = oracle_deg for kOracle
};

/// |planned - oracle| over a result's records (deg): each oracle tilt against the nearest planned
/// tilt of the same frame and plane; frames with no planned scan are counted, not measured.
struct Table1TiltDifference {
  int frames = 0;            ///< records measured
  int frames_unplanned = 0;  ///< records with no planned scan
  double mean_deg = 0.0, max_deg = 0.0;
};
Table1TiltDifference CompareTilts(const std::vector<Table1TiltRecord>& records);

/// The recalibration of one displaced mirror.
struct Table1Calibration {
  double displacement_deg = 0.0;
  bool success = false;
  double rotation_deg = 0.0;    ///< geometry::ComputeMirrorError against the true plane
  double translation_mm = 0.0;
  double nominal_rotation_deg = 0.0;  ///< the nominal plane's error against the true plane
  geometry::Plane plane;              ///< the estimate (B), used by the calibrated columns
  double tilt_radius_m = 0.0;
};

/// What a run (or a merge of shards) holds.
struct Table1Result {
  Table1Options options;
  std::string cell_name;
  std::string cell_hash;
  int planned_frames = 0;
  std::vector<Table1Frame> frames;  ///< this shard's, sorted by index
  pipeline::CocoGroundTruth ground_truth;  ///< images of the undisplaced set's frames evaluated
  std::map<std::string, std::vector<pipeline::CocoDetection>> detections;  ///< per column
  std::vector<Table1Coverage> coverage;
  std::vector<Table1Calibration> calibrations;  ///< per displacement != 0
  std::vector<Table1TiltRecord> tilts;  ///< per set, plane and frame (tilts.csv)
  double seconds = 0.0;
};

/// One row of the summary: a column scored on easy, hard and all images.
struct Table1Row {
  Table1Column column;
  int images_easy = 0, images_hard = 0;
  /// COCO mask mAP (0..1) at IoU 0.50 and 0.75 and the 0.50:0.95 mean: easy, hard, their
  /// mean ("averaged", as the paper) and pooled over all images. -1 when a subset has no image.
  double map50_easy = -1, map50_hard = -1, map50_avg = -1, map50_all = -1;
  double map75_easy = -1, map75_hard = -1, map75_avg = -1, map75_all = -1;
  double map5095_all = -1;
  /// Mean target coverage (target boxes of every frame), absolute (0..1), and relative to the
  /// two-sensor column on the same boxes (1 = as much as two sensors; may exceed 1).
  double coverage_target = 0.0;
  double coverage_relative = 0.0;
  double coverage_all = 0.0;  ///< mean over every box, absolute
  int targets = 0;
  /// The paper's averaged numbers (percent) for the four strategies; NaN for the others.
  double paper_map50 = 0, paper_map75 = 0, paper_coverage = 0;
};

/// Progress: after every evaluated frame (done of total) and at set generation (done = -1).
using Table1Progress = std::function<void(int done, int total, const std::string& what)>;

/// Generates the sets, evaluates this shard's frames, recalibrates each displaced mirror.
/// `out_dir` is where the sets go when options.eval_set_root is empty.
/// @throws InputError on invalid options or cell (no mirror, no robot), or when a set cannot be
///         generated
Table1Result RunTable1(const datasets::CellConfig& cell, const Table1Options& options,
                       const std::string& out_dir, const Table1Progress& progress = {});

/// Scores the result's columns (COCO over its frames) into rows, in Columns() order.
std::vector<Table1Row> SummarizeTable1(const Table1Result& result);

/// Writes config.txt, shard.txt, frames.csv, coverage.csv, calibrations.csv, tilts.csv, timings.csv,
/// coco/ground_truth.json and coco/<column>.json (COCO results), and, when the result holds
/// every planned frame, table1.csv and sweep.csv. InputError on I/O failure.
void WriteTable1(const Table1Result& result, const std::string& dir);

/// Reads a directory written by WriteTable1; InputError naming the file and field.
Table1Result ReadTable1(const std::string& dir);

/// Joins shard directories into `out_dir` (configurations must match, every planned frame must
/// appear exactly once) and writes it as WriteTable1 does.
Table1Result MergeTable1(const std::vector<std::string>& shard_dirs, const std::string& out_dir);

/// One line per (set, plane) of a result's tilts against the oracle's, for stdout and docs.
std::string FormatTable1Tilts(const Table1Result& result);

/// The table as fixed-width text, the paper's averaged numbers beside ours (for stdout, docs).
std::string FormatTable1(const std::vector<Table1Row>& rows);

}  // namespace mirrorcal::studies
