#pragma once
/// @file scene_grid.hpp
/// Varied scenes for accuracy measurements: the benchmark, the honesty test and the studies
/// draw each calibration's scene (mirror displacement, robot pose, box count and placement,
/// noise seed) from a seeded grid instead of reusing one box placement per cell seed, so that
/// what is measured is the estimator over scenes, not over noise draws of one scene.
///
/// Every draw is a pure function of (SceneGridOptions::seed, scene index): scene k is the same
/// whatever the number of scenes drawn, so a grid can be extended or sharded.

#include <array>
#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

#include "mirrorcal/datasets/cell.hpp"
#include "mirrorcal/datasets/simulated_calibration.hpp"
#include "mirrorcal/datasets/simulator.hpp"

namespace mirrorcal::datasets {

/// Ranges the scenes are drawn from (uniform in each, independently).
struct SceneGridOptions {
  /// Mirror tip about its horizontal in-plane axis: uniform in [-tip_max, tip_max] (radians).
  double tip_max_rad = 10.0 * M_PI / 180.0;
  /// Mirror yaw about its vertical in-plane axis: uniform in [-yaw_max, yaw_max] (radians).
  double yaw_max_rad = 5.0 * M_PI / 180.0;
  /// Mirror shift along its nominal normal: uniform in [-shift_max, shift_max] (metres).
  double shift_max_m = 0.02;
  /// Mirror shift within its plane (both in-plane axes): moves the rectangle's edges against
  /// the nominal ones, [-in_plane_shift_max, in_plane_shift_max] (metres).
  double in_plane_shift_max_m = 0.01;
  /// Number of boxes: uniform integer in [min_boxes, max_boxes]; placement seeded per scene
  /// (PlaceBoxes with the cell's box size range and region).
  int min_boxes = 0;
  int max_boxes = 6;
  /// Robot pose: each joint of every robot uniform in the cell's default angle +- this, per
  /// joint (radians), clipped to the joint limits; poses whose links come closer to the floor
  /// than min_link_clearance_m (LinkFloorClearance) are redrawn. All zero = the cell's default
  /// pose.
  std::array<double, kRobotJoints> joint_spread_rad{
      60.0 * M_PI / 180.0, 15.0 * M_PI / 180.0, 15.0 * M_PI / 180.0,
      45.0 * M_PI / 180.0, 30.0 * M_PI / 180.0, 90.0 * M_PI / 180.0};
  double min_link_clearance_m = 0.05;  ///< links (capsule surfaces) above the floor (metres)
  std::uint64_t seed = 1;              ///< seed of the grid

  /// "" or "<field>: <reason>" for the first field out of range (geometry/error.hpp).
  std::string Validate() const;
};

/// One drawn scene.
struct SceneSample {
  int index = 0;                        ///< position in the grid
  MirrorDisplacement displacement;      ///< of mirror 0
  int box_count = 0;
  std::uint64_t box_seed = 0;           ///< BoxesConfig::seed of the scene
  std::vector<std::vector<double>> joints_rad;  ///< per robot, six angles (radians)
  std::uint64_t noise_seed = 1;         ///< SensorConfig::seed of the scene
};

/// Scenes first..first+count-1 of the grid for `cell` (its robots, joint limits and box ranges).
/// Throws InputError if the options are invalid or no valid robot pose is found for a scene.
std::vector<SceneSample> DrawScenes(const CellConfig& cell, const SceneGridOptions& options,
                                    int count, int first = 0);

/// `cell` with the scene applied: mirror 0's displacement, the robots' joints, the box count
/// and seed, the sensor's noise seed.
CellConfig ApplyScene(const CellConfig& cell, const SceneSample& scene);

/// One direct and the auto reflection scans (AutoReflectionTilts, `tilt_count` tilts) of the
/// scene: SimulateCalibration on ApplyScene(cell, scene).
SimulatedCalibration SimulateScene(const CellConfig& cell, const SceneSample& scene,
                                   const RenderOptions& render = {}, int tilt_count = 2);

/// One line describing the scene (degrees, millimetres), for logs and tables.
std::string Describe(const SceneSample& scene);

}  // namespace mirrorcal::datasets
