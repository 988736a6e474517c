#pragma once
/// @file eval_set.hpp
/// The paper's evaluation set, generated on demand from the simulator: scenes with different
/// cardboard-box arrangements, each with frames in which the robot arm moves randomly above the
/// boxes and occludes at least one of them in the direct view. Every frame is a capture with a
/// direct scan, reflection scan(s) aimed at the occluded area, and a second-sensor scan (the
/// "two sensors" baseline); every scene has its ground-truth box instances (oriented boxes in
/// W and bird's-eye-view masks). Layout and file formats: docs/datasets.md.
///
/// Frames (docs/conventions.md): boxes and BEV masks are in W (z up, origin on the floor under
/// the sensor); scans are in their sensor's optical frame.

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "mirrorcal/datasets/cell.hpp"
#include "mirrorcal/datasets/simulator.hpp"

namespace mirrorcal::datasets {

/// Options of GenerateEvalSet. Defaults reproduce the paper's set (8 scenes x 50 frames).
struct EvalSetOptions {
  int scenes = 8;   ///< number of scenes; the first (scenes + 1) / 2 are easy, the rest hard
  int frames = 50;  ///< frames per scene
  std::uint64_t seed = 1;  ///< every random choice of the set derives from this
  int decimation = 1;      ///< render every n-th pixel (1 = full sensor resolution)
  bool noise = true;       ///< range noise (dropouts are always on)
  int easy_min_boxes = 1;  ///< box count range of easy scenes (inclusive)
  int easy_max_boxes = 3;
  int hard_min_boxes = 4;  ///< box count range of hard scenes (inclusive)
  int hard_max_boxes = 6;
  /// A box counts as occluded in a frame when at least this fraction of the pixels it covers
  /// in the arm-free direct view show an arm link instead (truth labels).
  double min_hidden_fraction = 0.1;
  /// At least one box of a scene must have its footprint centre within this distance (metres)
  /// of the first robot's base, so that the arm can reach above it.
  double reach_radius_m = 0.4;
  /// Candidate poses are first checked on a render at max(decimation, search_decimation).
  int search_decimation = 8;
  int max_pose_attempts = 5000;  ///< candidate arm poses per frame before giving up
  double clearance_m = 0.02;     ///< arm links keep this distance from floor and boxes (metres)
  int reflection_tilts = 1;      ///< reflection scans per frame (AutoReflectionTilts count)
  double bev_resolution_m = 0.005;  ///< BEV mask cell size (metres per pixel)
  int num_threads = 2;  ///< simulator worker threads (results do not depend on it)
  bool overwrite = false;  ///< replace an existing set (only a directory holding eval_set.yaml)

  /// "" or "<field>: <reason>" for the first field out of range (geometry/error.hpp);
  /// GenerateEvalSet throws it as InputError("<options>", field).
  std::string Validate() const;
};

/// A bird's-eye-view grid on the floor of W. Pixel (col c, row r) covers
/// x in origin.x + [c, c + 1] * res and y in origin.y + [height - r - 1, height - r] * res: row 0
/// is the top (largest y), so the image looks like the cell seen from above, x right, y up.
struct BevGrid {
  Vec2 origin_m = Vec2::Zero();  ///< W (x, y) of the grid's lower-left corner (metres)
  double resolution_m = 0.005;   ///< metres per pixel
  int width_px = 0;
  int height_px = 0;

  /// W (x, y) of the centre of pixel (col, row).
  Vec2 PixelCentre(int col, int row) const;
};

/// The grid covering the box placement region grown by the largest box's half diagonal, snapped
/// to the resolution (every box footprint lies inside it).
BevGrid MakeBevGrid(const datasets::BoxesConfig& boxes, double resolution_m);

/// Occupancy of one box footprint: row-major width*height bytes, 255 where the pixel centre
/// lies inside the box's rotated footprint, else 0.
std::vector<std::uint8_t> RasterizeBoxBev(const BevGrid& grid, const datasets::BoxPlacement& box);

/// Writes an 8-bit binary PGM (P5, maxval 255), atomically. Throws InputError on I/O failure.
void WritePgm(const std::string& path, int width, int height, const std::vector<std::uint8_t>& data,
              const std::string& comment = "");
/// Reads an 8-bit binary PGM written by WritePgm. Throws InputError(path, ...) if malformed.
std::vector<std::uint8_t> ReadPgm(const std::string& path, int* width, int* height);

/// The second sensor the eval set uses when the cell has none: a copy of the main sensor
/// (id "aux"), 1.5 m beside the cell on the +x side (opposite the default mirror), 1.5 m
/// above the floor, looking at the floor point under the main sensor (45 deg down).
datasets::SecondSensorConfig DefaultEvalSecondSensor(const datasets::CellConfig& cell);

/// True when the arm of robot `robot` with these joints keeps `clearance_m` from the floor,
/// from every box and from its own base box (links 2..6 as capsules; link 1 stands on the
/// base). Joint limits are checked too.
bool ArmPoseIsFree(const datasets::CellConfig& cell, const std::vector<datasets::BoxPlacement>& boxes,
                   int robot, const std::vector<double>& joints_rad, double clearance_m = 0.02);

/// Random joints of robot `robot`, uniform within the COBOTTA limits, rejected until
/// ArmPoseIsFree. Deterministic for `seed`. std::nullopt if none is found in max_attempts.
std::optional<std::vector<double>> RandomArmPose(const datasets::CellConfig& cell,
                                                 const std::vector<datasets::BoxPlacement>& boxes,
                                                 std::uint64_t seed, int robot = 0,
                                                 double clearance_m = 0.02,
                                                 int max_attempts = 100000);

/// For each box, the fraction of the pixels it covers in `without_arm` (a render of the same
/// view with no robot; box i has label BoxLabel(0, i)) that show a link of robot 0 in
/// `with_arm` (box i has label BoxLabel(num_robots, i)). 0 for a box not in view.
std::vector<double> HiddenBoxFractions(const datasets::ScanTruth& with_arm,
                                       const datasets::ScanTruth& without_arm, int num_robots,
                                       int num_boxes);

/// One frame of the set.
struct EvalFrame {
  std::string dir;                       ///< relative to the set directory
  std::string hash;                      ///< datasets::HashCapture of the frame
  std::vector<double> joints_rad;        ///< robot 0
  std::vector<double> reflection_tilts_rad;
  std::vector<double> hidden_fraction;   ///< per box (HiddenBoxFractions, direct view)
  std::vector<int> occluded_boxes;       ///< boxes with hidden_fraction >= min_hidden_fraction
  int pose_attempts = 0;                 ///< candidate poses drawn
};

/// One scene: a box arrangement.
struct EvalScene {
  std::string dir;  ///< relative to the set directory
  bool hard = false;
  datasets::CellConfig cell;  ///< the scene's cell: PlaceBoxes(cell) gives `boxes`
  std::vector<datasets::BoxPlacement> boxes;
  std::vector<std::size_t> mask_pixels;  ///< per box: occupied BEV pixels
  std::vector<EvalFrame> frames;
};

/// What GenerateEvalSet wrote.
struct EvalSetSummary {
  BevGrid grid;
  bool default_second_sensor = false;  ///< the cell had none; DefaultEvalSecondSensor was used
  std::vector<EvalScene> scenes;
  std::size_t total_points = 0;  ///< finite points over every scan written
};

/// The simulator state of a frame: the scene's cell and boxes, robot 0 at the frame's joints
/// (what GenerateEvalSet rendered the frame from).
datasets::SceneState EvalFrameState(const EvalScene& scene, const EvalFrame& frame);

/// Renders reflection scan `k` of frame `frame_index` of scene `scene_index` at commanded tilt
/// `tilt_rad` exactly as GenerateEvalSet does (its noise stream, scan index and timestamp), so a
/// consumer can re-aim a frame's reflection scans (e.g. at tilts planned from the direct scan)
/// and compare them scan for scan with the stored ones. `options` must be the set's (decimation,
/// noise, threads).
datasets::RenderedScan RenderEvalReflection(const EvalScene& scene, const EvalFrame& frame,
                                            int scene_index, int frame_index, int k,
                                            double tilt_rad, const EvalSetOptions& options);

/// Generates the evaluation set into `dir` (created; its parent must exist):
/// dir/eval_set.yaml, dir/scene_XX/{cell.yaml, boxes.yaml, bev_instances.pgm, masks/box_II.pgm,
/// frame_YYY/ (a capture with truth)}. Deterministic for options.seed and independent of
/// num_threads. Progress is logged (mirrorcal::Log).
/// @throws InputError on bad options or cell, an existing directory (unless overwrite and it
///         holds eval_set.yaml), or when no occluding arm pose is found in max_pose_attempts
EvalSetSummary GenerateEvalSet(const datasets::CellConfig& cell, const std::string& dir,
                               const EvalSetOptions& options = {});

}  // namespace mirrorcal::datasets
