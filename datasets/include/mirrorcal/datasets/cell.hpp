#pragma once
/// @file cell.hpp
/// Description of a robot cell: the depth sensor on its tilt unit, mirrors, robots and (for the
/// simulator) cardboard boxes. Loaded from a YAML cell file (docs/cell.md,
/// datasets/cells/default.yaml). The physical description is all a real cell's file needs; the
/// simulator's keys are optional (the `simulation:` block). Inside the library everything is SI
/// (metres, radians); the YAML uses degrees and millimetres where the key name says so (`*_deg`,
/// `*_mm`).
///
/// Frames (docs/conventions.md): B = sensor optical frame at zero tilt; W = world, z up from the
/// floor (z_W = 0). T_world_base() is the sensor mount: the straight-down default
/// geometry::DefaultWorldFromBase(sensor.height_m) (the floor is z_B = sensor.height_m), or any
/// pose from sensor.mounting (CellConfig::mounting_T_world_base). Mirrors are given in B,
/// robots and boxes in W.

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "mirrorcal/geometry/glass.hpp"
#include "mirrorcal/geometry/mirror.hpp"
#include "mirrorcal/geometry/tilt.hpp"
#include "mirrorcal/geometry/types.hpp"

namespace mirrorcal::datasets {

/// How the range noise standard deviation grows with the range.
enum class NoiseModel {
  kQuadratic,  ///< sigma = sigma_2m * (range / 2 m)^2 (triangulation sensors)
  kLinear,     ///< sigma = sigma_2m * (range / 2 m)
};

/// A pinhole depth sensor (Ensenso N35-like defaults).
struct SensorConfig {
  std::string id = "main";                ///< name used in Scan::sensor_id
  int width_px = 1280;                    ///< image columns
  int height_px = 1024;                   ///< image rows
  double hfov_rad = 60.0 * M_PI / 180.0;  ///< horizontal field of view (radians)
  double vfov_rad = 50.0 * M_PI / 180.0;  ///< vertical field of view (radians)
  double height_m = 2.1;                  ///< optical centre above the floor (metres)
  double min_range_m = 0.3;               ///< returns closer than this are dropped (metres)
  double max_range_m = 4.5;  ///< returns farther (total optical path) are dropped (metres)
  NoiseModel noise_model = NoiseModel::kQuadratic;
  double sigma_2m_m = 0.001;  ///< range noise std at 2 m (metres); 0 = noiseless
  /// Returns are dropped when the angle between the ray and the surface plane is below this
  /// (radians): structured light fails at grazing incidence.
  double min_grazing_rad = 30.0 * M_PI / 180.0;
  std::uint64_t seed = 1;  ///< seed of the per-pixel noise and dropout hash
  /// The exponent p of how the sensor's range noise grows with the optical path L,
  /// sigma(L) ~ L^p: a physical property (`sensor.range_noise_exponent`, in [0, 4]; about 2 for
  /// triangulation sensors, stereo and structured light; 0-1 for time of flight). The
  /// calibration weights stage 7's pairs by it (calib::CalibrationProblem::range_noise_exponent).
  /// Unset: noise_model's exponent (RangeNoiseExponent), since the twin's sensor is the
  /// simulated one.
  std::optional<double> range_noise_exponent;

  /// Focal lengths in pixels from the field of view: f = (size / 2) / tan(fov / 2).
  double fx() const;
  double fy() const;
  /// Range noise standard deviation (metres) at a given optical path length (metres).
  double Sigma(double range_m) const;
  /// range_noise_exponent if set, else noise_model's: 2 quadratic, 1 linear.
  double RangeNoiseExponent() const;
};

/// The pan-tilt unit (FLIR PTU-E46 step by default) carrying the main sensor.
struct TiltConfig {
  double r_m = 0.06;                            ///< tilt radius: axis at z_B = -r (metres)
  double min_angle_rad = -60.0 * M_PI / 180.0;  ///< commanded-angle limits (radians)
  double max_angle_rad = 60.0 * M_PI / 180.0;
  double resolution_rad = 0.01286 * M_PI / 180.0;  ///< commanded-angle step (radians)
  /// True encoder zero offset (radians): physical = commanded + offset. Only the true model
  /// has it; the nominal model (what calibration starts from) has zero offset.
  double zero_offset_rad = 0.0;
  /// How the true unit's axis differs from the nominal one (only True() has these): the true
  /// radius is r_m + true_radius_offset_m (metres), and the true axis direction is the nominal
  /// -y turned by true_axis_about_x_rad about x, then by true_axis_about_z_rad about z
  /// (radians): a = R_z(about_z) R_x(about_x) (0, -1, 0), about (about_z, -1, -about_x) for small
  /// angles. The axis still passes through (0, 0, -(r_m + true_radius_offset_m)) in B.
  double true_radius_offset_m = 0.0;
  double true_axis_about_x_rad = 0.0;
  double true_axis_about_z_rad = 0.0;

  /// The paper's H_S unit with this radius, resolution and limits, zero offset 0.
  geometry::TiltUnitModel Nominal() const;
  /// Nominal() with the encoder zero offset, the radius offset and the turned axis: what the
  /// simulator renders with.
  geometry::TiltUnitModel True() const;
};

/// A rigid displacement of a mirror about its own centre, applied to the nominal mirror (the
/// "true" mirror differs from the nominal one by this). Rotations are about the mirror's
/// horizontal in-plane axis (u, width) and its vertical in-plane axis (v, height), applied in
/// that order (R = R_v * R_u), then the translation (base frame).
struct MirrorDisplacement {
  double rot_horizontal_rad = 0.0;    ///< about u (radians)
  double rot_vertical_rad = 0.0;      ///< about v (radians)
  Vec3 translation_m = Vec3::Zero();  ///< base frame (metres)
};

/// A rectangular mirror, nominal pose in the base frame B.
struct MirrorConfig {
  std::string id = "mirror0";
  Vec3 center_m = Vec3(-1.2, 0.0, 1.1);  ///< centre in B (metres); z_B = 1.1 is 1.0 m above floor
  Vec3 normal = Vec3::UnitX();           ///< reflecting side's normal in B (unit, faces the sensor)
  Vec3 width_axis = Vec3::UnitY();       ///< in-plane width direction u in B (unit, normal to n)
  double width_m = 0.9;                  ///< along u (metres)
  double height_m = 1.2;                 ///< along v = n x u (metres)
  double reflectance = 0.92;             ///< in (0, 1]; a return survives with prob. reflectance^2
  MirrorDisplacement displacement;       ///< true pose = nominal displaced by this
  /// The nominal glass of a second-surface mirror, from its datasheet (`glass:` in the cell
  /// file; absent = first-surface). What the calibration and the fusion correct for; the
  /// simulator's truth is simulation.mirror_glass, kept apart so that the two can differ.
  std::optional<geometry::MirrorGlass> glass;
};

/// Number of joints of the COBOTTA arm.
inline constexpr int kRobotJoints = 6;

/// A DENSO COBOTTA arm (kinematics from the public URDF, see cell.cpp).
struct RobotConfig {
  std::string id = "robot0";
  Vec3 base_position_m = Vec3::Zero();  ///< robot base origin in W (metres)
  double base_yaw_rad = 0.0;            ///< rotation of the robot base about W z (radians)
  std::array<double, kRobotJoints> joints_rad{};  ///< default joint angles (radians)
  /// Capsule radii (metres) of links 1..6 (link k spans joint k to joint k+1; link 6 spans
  /// joint 6 to the flange).
  std::array<double, kRobotJoints> link_radii_m{0.045, 0.04, 0.035, 0.035, 0.03, 0.025};
  Vec3 base_box_size_m = Vec3(0.16, 0.16, 0.10);  ///< base box, sitting on the floor (metres)
};

/// Kinematic constants of the COBOTTA (per joint: offset from the parent frame, axis, limits).
struct JointSpec {
  Vec3 offset_m;   ///< origin of joint k in the frame of joint k-1 (metres)
  Vec3 axis;       ///< rotation axis in the joint frame
  double min_rad;  ///< joint limits (radians)
  double max_rad;
};
/// The six joints of the COBOTTA, joint 1 first.
const std::array<JointSpec, kRobotJoints>& CobottaJoints();
/// Flange offset from joint 6 (metres): the end of link 6.
Vec3 CobottaFlangeOffset();

/// Random cardboard boxes on the floor.
struct BoxesConfig {
  int count = 0;                             ///< number of boxes (0 = none)
  Vec3 size_min_m = Vec3(0.15, 0.15, 0.10);  ///< per-axis size range (metres)
  Vec3 size_max_m = Vec3(0.35, 0.30, 0.25);
  Vec2 region_min_m = Vec2(-0.6, -0.6);  ///< placement region on the floor, W x/y (metres)
  Vec2 region_max_m = Vec2(0.6, 0.6);
  double min_gap_m = 0.05;  ///< clearance between footprints (metres)
  std::uint64_t seed = 7;   ///< placement seed
};

/// An extra fixed sensor (the paper's "two sensors" baseline), no tilt unit.
struct SecondSensorConfig {
  SensorConfig sensor;
  Mat4 T_base_sensor = Mat4::Identity();  ///< its optical frame in B
};

/// What the simulator does that the estimator's model does not: departures of the simulated
/// sensor and mirrors from the ideal model (docs/cell.md, "simulation"). Every option is off by
/// default, and then the simulator's output is bit for bit that of the ideal model. Only the
/// Simulator reads these; the nominal models (TiltConfig::Nominal, NominalMirror) ignore them.
/// They apply to every sensor and every mirror of the cell.
struct SimulationConfig {
  /// Returns at grazing incidence kept, with noise growing as the surface turns away: with
  /// alpha the angle between the ray and the surface plane at the real hit,
  /// sigma_eff = sigma(L) * min(1 / sin(alpha), max_noise_factor), and no return below
  /// floor_rad. Replaces the sensor's min_grazing_rad dropout when enabled.
  struct GrazingReturns {
    bool enabled = false;
    double floor_rad = 10.0 * kDegToRad;  ///< no return below this angle, [0, pi/2) radians
    double max_noise_factor = 5.0;        ///< cap of 1 / sin(alpha), [1, 1000]
  };
  /// Mixed ("flying") pixels at depth discontinuities of the organised image.
  struct MixedPixels {
    /// Probability that a pixel with a range jump to a 4-neighbour becomes mixed, [0, 1];
    /// 0 = off.
    double probability = 0.0;
    double jump_m = 0.05;  ///< range difference that counts as a discontinuity, (0, 10] metres
  };
  /// Range scale and bias on the unfolded optical path: L' = (1 + scale) L + bias.
  struct RangeError {
    double scale = 0.0;   ///< relative scale error (0.001 = 0.1 %), within +-0.1
    double bias_m = 0.0;  ///< metres, within +-0.1
  };
  /// Second-surface mirrors: the reflecting layer lies behind a glass sheet whose front face is
  /// the mirror plane. The same description as the datasheet's mirrors[i].glass (the truth here).
  using MirrorGlass = geometry::MirrorGlass;
  /// Mirrors that are not flat: the reflecting surface is displaced along the normal by
  /// s(a, b) = sagitta_height (1 - (2 b / h)^2) + sagitta_width (1 - (2 a / w)^2), with a, b the
  /// in-plane coordinates along u (width w) and v (height h) from the centre; positive values
  /// bulge toward the sensor (convex).
  struct MirrorBow {
    double sagitta_height_m = 0.0;  ///< bow over the height, metres, within +-0.02
    double sagitta_width_m = 0.0;   ///< bow over the width, metres, within +-0.02
  };

  GrazingReturns grazing_returns;
  MixedPixels mixed_pixels;
  RangeError range_error;
  MirrorGlass mirror_glass;
  MirrorBow mirror_bow;
  /// Unorganised output: only the finite points (Scan::width = their number, height = 1), as
  /// many drivers deliver them; ScanTruth compacted alike.
  bool unorganised = false;

  /// True when every field has its default (the ideal model).
  bool IsDefault() const;
  /// "" or "<field path>: <reason>" for the first field out of range, with the cell file's key
  /// names ("mixed_pixels.jump_mm: ..."; error.hpp).
  std::string Validate() const;
};
/// Margin of the default height threshold above the tallest object allowed in the cell (m):
/// several sigma of the range noise at the floor, and the few millimetres a box may stand
/// proud of its nominal size.
inline constexpr double kHeightThresholdMarginM = 0.05;

/// A complete cell.
struct CellConfig {
  std::string name = "default";
  SensorConfig sensor;
  TiltConfig tilt;
  std::vector<MirrorConfig> mirrors;
  std::vector<RobotConfig> robots;
  BoxesConfig boxes;
  std::optional<SecondSensorConfig> second_sensor;
  SimulationConfig simulation;  ///< simulator-only departures from the ideal model
  /// The main sensor's mount T_world_base (maps B into W), from the file's `sensor.mounting`.
  /// Unset: the straight-down mount geometry::DefaultWorldFromBase(sensor.height_m), bit for bit.
  /// When set, it must be a rigid motion with the optical centre above the floor, and
  /// sensor.height_m must equal its z translation (the parser sets it; ValidateCell checks).
  std::optional<Mat4> mounting_T_world_base;
  /// The paper's robot height threshold (m above the floor; Sec. III-D): a point higher than
  /// this is a robot point, as nothing else in the cell is allowed to be that tall. Used by the
  /// pose objective N_points (Algorithm 1 and the model searches), the robot-only selection and
  /// the paper's method. Unset: DefaultHeightThreshold(). Read it through HeightThreshold().
  std::optional<double> height_threshold_m;

  /// height_threshold_m when set, else DefaultHeightThreshold() (m).
  double HeightThreshold() const;
  /// The tallest object allowed in the cell plus kHeightThresholdMarginM (m): the larger of
  /// boxes.size_max_m.z() (when boxes.count > 0) and every robot's base_box_size_m.z(). A cell
  /// without boxes or robots gives the margin alone.
  double DefaultHeightThreshold() const;

  /// T_world_base: mounting_T_world_base when set, else
  /// geometry::DefaultWorldFromBase(sensor.height_m).
  Mat4 T_world_base() const;
  /// The floor z_W = 0 as a plane in B, sensor on the + side: n = the third row of R_world_base,
  /// d = the optical centre's height above the floor. Straight down: n = (0, 0, -1),
  /// d = sensor.height_m (the plane z_B = height).
  geometry::Plane FloorPlane() const;
  /// Height above the floor (z_W, metres) of a point given in B: FloorPlane().n . X + d; for the
  /// straight-down mount exactly sensor.height_m - X.z().
  double HeightAboveFloor(const Vec3& X_base) const;
};

/// The built-in default cell (identical to datasets/cells/default.yaml).
CellConfig DefaultCell();

/// Parses a cell from YAML text. Every bad field throws mirrorcal::InputError naming `source`
/// and the field path (e.g. "mirrors[0].size_m"): missing required keys, unknown keys, wrong
/// types, NaN/inf, negative sizes, values out of range.
/// @param yaml the YAML document
/// @param source file name (or "<string>") used in error messages
CellConfig ParseCell(const std::string& yaml, const std::string& source = "<string>");
/// Reads and parses a cell file (InputError if unreadable or invalid).
CellConfig LoadCell(const std::string& path);
/// The YAML text of a cell (degrees/mm at the edge); ParseCell(CellToYaml(c)) reproduces c.
std::string CellToYaml(const CellConfig& cell);
/// Writes CellToYaml(cell) to path atomically (WriteFileAtomically; InputError if the file
/// cannot be written).
void SaveCell(const CellConfig& cell, const std::string& path);

/// Checks the whole configuration; throws InputError(source, field, ...) on the first problem.
void ValidateCell(const CellConfig& cell, const std::string& source = "<options>");

/// The mirror as designed (no displacement), in B.
geometry::MirrorRectangle NominalMirror(const CellConfig& cell, int index);
/// The mirror displaced by `d` about its centre, in B.
geometry::MirrorRectangle DisplacedMirror(const MirrorConfig& mirror, const MirrorDisplacement& d);
/// The true mirror: NominalMirror displaced by the cell's displacement.
geometry::MirrorRectangle TrueMirror(const CellConfig& cell, int index);

/// Link frames of one robot. Index 0 is the robot base, 1..6 the joint frames (after the
/// joint's rotation), 7 the flange.
struct RobotFrames {
  std::vector<Mat4> T_world_link;  ///< in W
  std::vector<Mat4> T_base_link;   ///< in the sensor base frame B
};
/// Forward kinematics: joint k frame = frame k-1 * Trans(offset_k) * Rot(axis_k, q_k). Limits
/// are not enforced here (see ValidateCell / JointsWithinLimits).
/// @param robot base pose
/// @param joints_rad six joint angles (radians)
/// @param T_base_world maps W into B (inverse of CellConfig::T_world_base())
RobotFrames ForwardKinematics(const RobotConfig& robot, const std::vector<double>& joints_rad,
                              const Mat4& T_base_world);
/// Empty if all six angles are within the COBOTTA limits, else "joints[k]: ...".
std::string JointsWithinLimits(const std::vector<double>& joints_rad);
/// Lowest clearance (m) between the floor (z_W = 0) and the link capsules 2..6 of the robot at
/// the given joints (link k from joint k to joint k+1, link 6 to the flange; capsule bottom =
/// lowest end - radius). Link 1 stands on the base and is left out. Negative = collision.
double LinkFloorClearance(const RobotConfig& robot, const std::vector<double>& joints_rad);

/// A box resting on the floor, in W.
struct BoxPlacement {
  Vec3 size_m = Vec3::Constant(0.2);  ///< full extents x, y, z (metres)
  Vec2 center_xy_m = Vec2::Zero();    ///< footprint centre in W (metres)
  double yaw_rad = 0.0;               ///< about W z (radians)
};
/// Random non-overlapping boxes within the region, avoiding the robot bases. Deterministic for
/// boxes.seed (a counter-based hash, independent of the standard library). Returns fewer than
/// boxes.count boxes if no free spot is found after a bounded number of attempts.
std::vector<BoxPlacement> PlaceBoxes(const CellConfig& cell);

}  // namespace mirrorcal::datasets
