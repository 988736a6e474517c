#pragma once
/// @file simulator.hpp
/// Ray-cast depth sensing in a simulated cell, with one mirror bounce.
///
/// A pixel's ray leaves the optical centre of S(theta). If it first meets the reflecting side of
/// a mirror rectangle it is reflected (d' = d - 2 (n.d) n) and continues; any other mirror hit
/// (back side, or a second mirror on the reflected leg) ends the ray without a return. As a real
/// sensor does, the simulator reports the point at the total optical path length L along the
/// *unfolded* ray, p_S = L * d_S: for a reflected ray that is the virtual point behind the mirror,
/// and H_m * T_base_tilted * p_S is the real surface point (PointsToBase).
///
/// Noise: the range is perturbed along the ray by N(0, sigma(L)^2), SensorConfig::Sigma.
/// Dropouts: grazing angle (ray to surface plane at the real hit) below min_grazing, L outside
/// range_m, and for reflected rays with probability 1 - reflectance^2 (light crosses the mirror
/// twice: projector and camera). Every random number is a hash of (seed, scan index, sensor,
/// quantised tilt, pixel), so scans are reproducible and independent of the thread count.
///
/// That is the ideal model the estimator assumes. CellConfig::simulation departs from it (each
/// option off by default; docs/cell.md, "simulation"): grazing returns kept with
/// angle-dependent noise, mixed pixels at depth discontinuities, range scale and bias,
/// second-surface (glass) mirrors, bowed mirrors, and unorganised output. The true tilt unit
/// (TiltConfig::True) may differ from the nominal one in radius, axis direction and encoder
/// zero offset.

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "mirrorcal/datasets/capture.hpp"
#include "mirrorcal/datasets/cell.hpp"

namespace mirrorcal::datasets {

/// The state of the scene during a capture.
struct SceneState {
  /// True displacement per mirror (size = number of mirrors).
  std::vector<MirrorDisplacement> mirror_displacements;
  /// Joint angles per robot (same order and ids as the cell's robots).
  std::vector<RobotJoints> robots;
  /// Boxes on the floor, in W.
  std::vector<BoxPlacement> boxes;

  /// The cell's own state: its mirror displacements, default joints, PlaceBoxes(cell).
  static SceneState FromCell(const CellConfig& cell);
};

/// Options of one rendering.
struct RenderOptions {
  /// Render every n-th pixel in both directions (same field of view, (W/n) x (H/n) pixels,
  /// focal lengths / n). 1 = full resolution.
  int decimation = 1;
  bool noise = true;             ///< range noise along the ray
  bool dropouts = true;          ///< grazing, range and mirror-attenuation dropouts
  int num_threads = 2;           ///< worker threads over image rows; 0 = hardware concurrency
  std::uint64_t scan_index = 0;  ///< mixed into the per-pixel hash (distinct noise per scan)

  /// "" or "<field>: <reason>" for the first field out of range (geometry/error.hpp); the
  /// Simulator throws it as InputError("<options>", field).
  std::string Validate() const;
};

/// One rendered scan with its ground truth.
struct RenderedScan {
  Scan scan;
  ScanTruth truth;
};

/// Label table entry of a cell (see CellTruthLabels).
struct TruthLabel {
  std::int32_t label = 0;
  std::string name;  ///< "floor", "<robot id>/base", "<robot id>/link3", "box2", ...
};

/// Labels used in ScanTruth::label: 0 floor; robot r (0-based) uses 1 + 7 r (base box) and
/// 1 + 7 r + k for link k = 1..6; box i uses 1 + 7 R + i with R robots. -1 = no return.
std::vector<TruthLabel> CellTruthLabels(const CellConfig& cell, int num_boxes);
/// The label of robot `robot`'s part (0 = base box, 1..6 = links).
std::int32_t RobotLabel(int robot, int part);
/// The label of box `box` in a cell with `num_robots` robots.
std::int32_t BoxLabel(int num_robots, int box);

/// Renders scans of one scene. Thread-safe: Render is const.
class Simulator {
 public:
  /// Throws InputError if the cell or the state is invalid (state sizes must match the cell;
  /// joints within limits).
  Simulator(CellConfig cell, SceneState state);
  /// The cell's own state (SceneState::FromCell).
  explicit Simulator(CellConfig cell);
  ~Simulator();
  Simulator(Simulator&&) noexcept;
  Simulator& operator=(Simulator&&) noexcept;

  /// Scan of the main sensor at commanded tilt theta_cmd_rad (quantised by the unit's
  /// resolution; rendered with the true tilt model including the encoder zero offset).
  /// Scan::tilt_rad holds the commanded (quantised) angle. Throws InputError on bad options
  /// or a tilt outside the limits.
  RenderedScan Render(double theta_cmd_rad, const RenderOptions& options = {}) const;
  /// Scan of the second sensor (fixed, frame from SecondSensorConfig). Throws InputError if
  /// the cell has none.
  RenderedScan RenderSecondSensor(const RenderOptions& options = {}) const;
  /// Renders one scan per tilt into a Capture (scan_index = position in the list).
  Capture RenderCapture(const std::vector<double>& tilts_cmd_rad,
                        const RenderOptions& options = {}) const;

  const CellConfig& cell() const;
  const SceneState& state() const;
  /// The true tilt unit model (with the encoder zero offset).
  const geometry::TiltUnitModel& true_tilt() const;
  /// The true mirrors (nominal displaced by the scene state), base frame.
  const std::vector<geometry::MirrorRectangle>& true_mirrors() const;
  /// Robot link frames for the scene state, one per robot.
  const std::vector<RobotFrames>& robot_frames() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// Maps a scan of the main sensor (points in S(scan.tilt_rad)) to the base frame with the given
/// models: direct points X_B = T_base_tilted * p; virtual points (truth.via_mirror) with mirror
/// k = truth.mirror_index: X_B = H_m(k) * T_base_tilted * p (geometry::ReflectionMatrix). NaN
/// columns stay NaN.
Points3 PointsToBase(const Scan& scan, const ScanTruth& truth, const geometry::TiltUnitModel& tilt,
                     const std::vector<geometry::Plane>& mirrors);

}  // namespace mirrorcal::datasets
