#pragma once
/// @file capture_problem.hpp
/// From captures (recorded or simulated) and a cell file to the calibration problem.

#include <string>
#include <vector>

#include "mirrorcal/calib/calibrate.hpp"
#include "mirrorcal/datasets/capture.hpp"
#include "mirrorcal/datasets/cell.hpp"

namespace mirrorcal::calib {

/// Builds the calibration problem from captures: every scan of `sensor_id` with commanded tilt
/// 0 is direct (their points are concatenated, in B), every other scan is a reflection scan.
/// The nominal mirror, the tilt unit, the floor and the robot height threshold
/// (CellConfig::HeightThreshold()) come from the cell. Throws InputError naming `source` when
/// no direct or no reflection scan exists or the mirror index is out of range.
CalibrationProblem MakeCalibrationProblem(const datasets::CellConfig& cell,
                                          const std::vector<datasets::Capture>& captures,
                                          int mirror_index = 0,
                                          const std::string& sensor_id = "main",
                                          const std::string& source = "<captures>");

}  // namespace mirrorcal::calib
