#pragma once
/// @file capture_problem.hpp
/// Glue between the data layer (cells, captures, the simulator) and the calibration engine:
/// choosing tilt angles, turning captures into a CalibrationProblem, simulating calibration
/// captures with known truth.

#include <string>
#include <vector>

#include "mirrorcal/calib/calibrate.hpp"
#include "mirrorcal/datasets/capture.hpp"
#include "mirrorcal/datasets/cell.hpp"
#include "mirrorcal/datasets/simulator.hpp"

namespace mirrorcal::pipeline {

/// The occluded target of a cell: the floor point under the first robot's arm (the centroid of
/// its link origins projected to the floor), in B.
Vec3 OccludedTarget(const datasets::CellConfig& cell, const datasets::SceneState& state);

/// "auto" tilt angles: the commanded tilt that aims the optical axis at the occluded target
/// through the nominal mirror (X_tv = H_m^-1 X_t), plus `extra` more spaced by `spacing_rad`
/// toward the mirror centre, all clamped to the tilt limits and quantised. Different tilts are
/// what makes the tilt radius observable. Throws InputError if the mirror cannot be reached.
std::vector<double> AutoReflectionTilts(const datasets::CellConfig& cell,
                                        const datasets::SceneState& state, int count = 2,
                                        double spacing_rad = 6.0 * M_PI / 180.0,
                                        int mirror_index = 0);

/// Builds the calibration problem from captures: every scan of `sensor_id` with commanded tilt
/// 0 is direct (their points are concatenated, in B), every other scan is a reflection scan.
/// The nominal mirror and tilt unit come from the cell. Throws InputError naming `source` when
/// no direct or no reflection scan exists or the mirror index is out of range.
calib::CalibrationProblem MakeCalibrationProblem(const datasets::CellConfig& cell,
                                                 const std::vector<datasets::Capture>& captures,
                                                 int mirror_index = 0,
                                                 const std::string& sensor_id = "main",
                                                 const std::string& source = "<captures>");

/// A simulated calibration capture with the truth it was rendered from.
struct SimulatedCalibration {
  datasets::CellConfig cell;          ///< the cell with the true displacement applied
  datasets::Capture capture;          ///< direct scan first, then the reflection scans
  geometry::Plane true_plane;         ///< true mirror plane in B (canonical)
  double true_radius_m = 0.0;
};

/// Renders one direct and the given reflection scans of `cell` with its mirror 0 displaced by
/// `displacement`; `seed` sets the sensor's noise seed. Empty `tilts_rad` = AutoReflectionTilts.
SimulatedCalibration SimulateCalibration(const datasets::CellConfig& cell,
                                         const datasets::MirrorDisplacement& displacement,
                                         std::vector<double> tilts_rad, std::uint64_t seed,
                                         const datasets::RenderOptions& render = {});

}  // namespace mirrorcal::pipeline
