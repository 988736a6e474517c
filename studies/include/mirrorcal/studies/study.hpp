#pragma once
/// @file study.hpp
/// The paper's calibration studies on the simulator (docs/studies.md):
///
///  - poses: five random robot poses (Pose 1-5) and the searched poses (Algorithm 1,
///    nlopt-points, nlopt-info); per pose N_points and the calibration error over repeated
///    runs with a fixed small mirror displacement (the paper's Sec. IV pose study);
///  - mirror-angle: the error and convergence rate against the true mirror rotation about its
///    horizontal axis, for chosen poses and methods.
///
/// A study is a list of independent runs. One run = one calibration: render a direct and the
/// reflection scans of the cell with the robot at the pose and the mirror displaced by the
/// angle (SimulateCalibration), calibrate with one method, compare with the truth
/// (geometry::ComputeMirrorError). The runs of one capture group (same pose, angle and
/// repetition, different methods) share the rendered capture, so methods are compared on the
/// same noise. Every run's seeds are hashes of the study seed and the run's parameters, never
/// of its position, so a shard (--shard K/N, a deterministic partition of the groups) computes
/// exactly the rows the unsharded study computes, and MergeStudies joins shards into files
/// byte-identical to a single run. Wall times live in timings.csv, outside the compared files.

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "mirrorcal/calib/calibrate.hpp"
#include "mirrorcal/datasets/cell.hpp"
#include "mirrorcal/calib/pose_search.hpp"

namespace mirrorcal::studies {

enum class StudyKind {
  kPoses,        ///< "poses"
  kMirrorAngle,  ///< "mirror-angle"
};
const char* ToString(StudyKind k);
/// Parses "poses" / "mirror-angle"; InputError naming `field` otherwise.
StudyKind ParseStudyKind(const std::string& s, const std::string& field = "kind");

/// A calibration method of a study, by name:
///   "rigid"              calib::Method::kRigid (the paper's method; robot-only points)
///   "constrained-robot"  calib::Method::kConstrained on the paper's robot-only points
///   "constrained"        calib::Method::kConstrained on every static surface (the default of
///                        calib::Calibrate)
struct StudyMethod {
  std::string name;
  calib::Method method = calib::Method::kRigid;
  calib::PointSelection selection = calib::PointSelection::kRobotOnly;
};
/// InputError naming `field` for an unknown name.
StudyMethod ParseStudyMethod(const std::string& name, const std::string& field = "methods");

/// Names of the searched poses: "alg1" (RunAlgorithm1), "nlopt-points", "nlopt-info"
/// (RunModelSearch with kPoints / kLogDetInformation). Random poses are "pose1".."poseN".
bool IsSearchPoseName(const std::string& name);

struct StudyOptions {
  StudyKind kind = StudyKind::kPoses;
  std::uint64_t seed = 1;  ///< study seed; every random choice derives from it
  int runs = 10;           ///< repetitions (noise seeds) per pose, angle and method
  /// Calibration captures render every n-th pixel (1 = full resolution, ~2 s per run; 2 keeps
  /// a quarter of the points at ~0.5 s per run).
  int decimation = 2;
  int search_decimation = 4;  ///< N_points, information and the pose searches
  int reflection_tilts = 2;   ///< reflection scans per capture (AutoReflectionTilts)
  std::vector<std::string> methods = {"rigid", "constrained-robot"};

  // Poses
  int random_poses = 5;  ///< Pose 1..N, sorted by N_points (ascending)
  /// Poses study with empty `poses`: the searches appended after the random poses.
  std::vector<std::string> searches = {"alg1", "nlopt-points", "nlopt-info"};
  /// The poses studied, in order ("pose1".., "alg1", "nlopt-points", "nlopt-info"). Empty =
  /// the kind's default: poses study, every random pose then every search; mirror-angle
  /// study, {"pose4", "alg1"}.
  std::vector<std::string> poses;
  /// A random pose needs this many reflected robot points (N_reflect at search_decimation)
  /// to count as "visible through the mirror".
  int min_reflect_points = 20;
  double floor_margin_m = 0.02;     ///< required FloorClearance of random poses (m)
  int max_pose_attempts = 2000;     ///< random candidates per pose before giving up
  int alg1_samples = 10;            ///< Algorithm 1: angles per joint (paper: 10)
  int nlopt_max_evaluations = 200;  ///< nlopt-points / nlopt-info objective evaluations
  /// N_points definition (alpha 2; the cell's height threshold unless overridden).
  calib::PointCountOptions counting;

  // Scenes
  /// Boxes per capture: with vary_boxes every (pose, angle, repetition) capture gets its own
  /// box count, uniform in [min_boxes, max_boxes], and its own placement (the cell's size range
  /// and region, seeded by the capture's seed), as the scene grid (datasets/scene_grid.hpp)
  /// draws them, so a study measures the estimator over scenes, not over noise draws of one
  /// scene. Off: the cell's boxes in every capture (the layout before this option). N_points
  /// and the pose searches always use the cell's boxes (a pose is chosen once, then used
  /// whatever the boxes of the night are).
  bool vary_boxes = true;
  int min_boxes = 0;
  int max_boxes = 6;

  // Mirror displacement
  /// Poses study: the fixed true rotation of the mirror about its horizontal axis (degrees,
  /// user-facing). The searches are run in the cell with this displacement too.
  double displacement_deg = 2.0;
  /// Mirror-angle study: the swept rotations about the horizontal axis (degrees).
  std::vector<double> angles_deg = {-5, -4, -3, -2, -1, 0, 1, 2, 3, 4, 5};

  // Convergence (summaries)
  double converge_rotation_deg = 0.5;     ///< converged: success and rotation error below (deg)
  double converge_translation_mm = 10.0;  ///< ... and translation error below (mm)

  // Execution (do not change the results)
  int shard_index = 1;     ///< K of --shard K/N, 1-based
  int shard_count = 1;     ///< N
  int jobs = 1;            ///< capture groups calibrated concurrently
  int render_threads = 2;  ///< simulator threads per render

  /// "" or "<field path>: <reason>" for the first field out of range (geometry/error.hpp;
  /// counting's fields prefixed "counting."). RunStudy and ResolveStudyPoses throw it as
  /// InputError("<options>", field), ReadStudy as InputError(<config.txt>, field).
  std::string Validate() const;
  /// The options that determine the results, one "key=value" line each (canonical order,
  /// without the shard and the execution knobs): written to config.txt, compared by merge.
  std::string ConfigText() const;
  /// The poses studied: `poses`, or the kind's default when empty.
  std::vector<std::string> EffectivePoses() const;
};

/// One pose of a study.
struct StudyPose {
  std::string name;    ///< "pose1".., "alg1", "nlopt-points", "nlopt-info"
  std::string source;  ///< "random" or the search method
  std::vector<double> joints_rad;
  calib::PointCount points;                  ///< at search_decimation, nominal mirror
  calib::InformationPrediction information;  ///< predicted (full resolution) from the same scan pair
  double floor_clearance_m = 0.0;
  int captures_spent = 0;     ///< searches: Sense() calls on the cell (Algorithm 1)
  int model_evaluations = 0;  ///< searches: Sense() calls on the digital twin
  int attempts = 0;           ///< random poses: candidates drawn
  double seconds = 0.0;       ///< wall time to find it (informational; timings.csv)
};

/// One planned run.
struct StudyRun {
  int index = 0;   ///< position in the unsharded plan (canonical order)
  int group = 0;   ///< capture group (pose, angle, repetition)
  std::string id;  ///< "<pose>/<angle>/<method>/r<rep>", readable
  std::string pose;
  std::vector<double> joints_rad;
  double angle_deg = 0.0;  ///< true mirror rotation about its horizontal axis
  std::string method;
  int repetition = 0;              ///< 0-based
  std::uint64_t capture_seed = 0;  ///< sensor noise seed: hash(study seed, joints, angle, rep)
  std::uint64_t run_seed = 0;      ///< calibration seed: hash(capture seed, method)
};

/// The outcome of one run. Numbers are rounded to the precision they are written with, so a
/// record read back from results.csv equals the record written.
struct StudyRecord {
  StudyRun run;
  double n_points = 0.0;  ///< of the pose (StudyPose::points)
  bool success = false;
  geometry::Termination termination = geometry::Termination::kNotRun;
  std::string failure_reason;  ///< calib::CalibrationSummary::failure_reason (no commas)
  double rotation_deg = 0.0;   ///< geometry::ComputeMirrorError, E = H_est^-1 H_true
  double translation_mm = 0.0;
  double normal_deg = 0.0;
  double offset_mm = 0.0;
  double radius_mm = 0.0;        ///< estimated tilt radius r
  double radius_error_mm = 0.0;  ///< r - r_true
  int virtual_points = 0;        ///< selected virtual points
  int inliers = 0;
  double residual_rms_mm = 0.0;
  bool converged = false;  ///< success and below both convergence thresholds
  double seconds = 0.0;    ///< wall time (informational; timings.csv only)
};

/// Statistics of the runs of one (pose, angle, method).
struct StudySummaryRow {
  std::string pose;
  double angle_deg = 0.0;
  std::string method;
  double n_points = 0.0;
  int runs = 0;
  int successes = 0;
  int converged = 0;
  double convergence_rate = 0.0;  ///< converged / runs
  /// Over successful runs (NaN when there is none).
  double rotation_mean_deg = 0.0, rotation_median_deg = 0.0, rotation_max_deg = 0.0;
  double translation_mean_mm = 0.0, translation_median_mm = 0.0, translation_max_mm = 0.0;
};

struct StudyResult {
  StudyOptions options;
  std::vector<StudyPose> poses;      ///< every pose the plan uses, in plan order
  int planned_runs = 0;              ///< runs of the unsharded plan
  std::vector<StudyRecord> records;  ///< this shard's runs, sorted by run index
  std::string cell_name;             ///< the cell's name
  std::string cell_hash;             ///< FNV-1a of datasets::CellToYaml (hex)
  double seconds = 0.0;              ///< wall time of RunStudy (informational)
};

/// Progress of RunStudy: called after every finished run (and once per pose while poses are
/// found, with done = -1). Library code never prints; the app decides.
using StudyProgress = std::function<void(int done, int total, const std::string& what)>;

/// Finds the poses the study needs (random poses, searches) in `cell` (robot 0). Deterministic
/// for the options. InputError when a random pose is not found within max_pose_attempts.
std::vector<StudyPose> ResolveStudyPoses(const datasets::CellConfig& cell,
                                         const StudyOptions& options,
                                         const StudyProgress& progress = {});

/// The unsharded run list for the poses, in canonical order: pose, angle, repetition, method.
std::vector<StudyRun> PlanStudyRuns(const StudyOptions& options,
                                    const std::vector<StudyPose>& poses);

/// True when the run belongs to shard k of n (1-based): its capture group % n == k - 1.
bool InShard(const StudyRun& run, int shard_index, int shard_count);

/// Renders the group's capture once and calibrates it with every method of `runs` (all of one
/// group). Returns one record per run, in the same order.
std::vector<StudyRecord> ExecuteStudyGroup(const datasets::CellConfig& cell,
                                           const StudyOptions& options,
                                           const std::vector<StudyRun>& runs, double n_points);

/// Resolves the poses, plans, and executes this shard's runs (options.jobs groups at a time;
/// results do not depend on it).
StudyResult RunStudy(const datasets::CellConfig& cell, const StudyOptions& options,
                     const StudyProgress& progress = {});

/// Summary rows in canonical order (pose order of the plan, angle, method order).
std::vector<StudySummaryRow> SummarizeStudy(const StudyResult& result);

/// Writes config.txt, poses.csv, results.csv, results.jsonl, summary.csv and timings.csv into
/// `dir` (created). InputError on I/O failure.
void WriteStudy(const StudyResult& result, const std::string& dir);

/// Reads a study directory written by WriteStudy. Every number is parsed checked (the whole
/// cell, integers in range, finite except the columns that hold nan for failed runs or
/// singular poses); InputError naming the file and the row and column of a bad cell (field
/// "row 3:rotation_deg", rows 1-based below the header), the key of config.txt and shard.txt,
/// or the line of a table with the wrong number of cells.
StudyResult ReadStudy(const std::string& dir);

/// Joins shard directories into `out_dir`: the configurations must match, every planned run
/// must appear exactly once. The written files equal those of an unsharded run, except
/// timings.csv (the shards' wall times). InputError naming the directory otherwise.
StudyResult MergeStudies(const std::vector<std::string>& shard_dirs, const std::string& out_dir);

/// The summary as a fixed-width text table (for stdout and docs).
std::string FormatSummaryTable(const StudyResult& result);
/// The pose table (name, joints, N_points, information, captures).
std::string FormatPoseTable(const StudyResult& result);

}  // namespace mirrorcal::studies
