#pragma once
/// @file simulated_calibration.hpp
/// Calibration captures of the simulated cell with the truth they were rendered from, and the
/// "auto" tilt angles that aim the sensor at the occluded target through the nominal mirror.

#include <cmath>
#include <cstdint>
#include <vector>

#include "mirrorcal/datasets/capture.hpp"
#include "mirrorcal/datasets/cell.hpp"
#include "mirrorcal/datasets/simulator.hpp"
#include "mirrorcal/geometry/mirror.hpp"

namespace mirrorcal::datasets {

/// The occluded target of a cell: the floor point under the first robot's arm (the centroid of
/// its link origins projected to the floor), in B. Uses the robot's joint state (the
/// simulator's truth), not sensed data.
Vec3 OccludedTarget(const CellConfig& cell, const SceneState& state);

/// "auto" tilt angles: the commanded tilt that aims the optical axis at the occluded target
/// through the nominal mirror (X_tv = H_m^-1 X_t), plus `extra` more spaced by `spacing_rad`
/// toward the mirror centre, all clamped to the tilt limits and quantised. Different tilts are
/// what makes the tilt radius observable. Throws InputError if the mirror cannot be reached.
std::vector<double> AutoReflectionTilts(const CellConfig& cell, const SceneState& state,
                                        int count = 2, double spacing_rad = 6.0 * M_PI / 180.0,
                                        int mirror_index = 0);

/// Mirror `index` of the cell moved onto `plane` (e.g. a calibrated or a coarse estimate): the
/// nominal rectangle's centre projected onto the plane, its normal the plane's (turned to face
/// the sensor), its width axis the nominal one made orthogonal to that normal, the nominal sizes.
/// Throws InputError if index is out of range or the plane is not finite with a unit normal.
geometry::MirrorRectangle MirrorOnPlane(const CellConfig& cell, int index,
                                        const geometry::Plane& plane);

/// AutoReflectionTilts aimed through `mirror_plane` (B) instead of the nominal mirror: the
/// re-aim after a first, coarse estimate (calib/reaim.hpp).
std::vector<double> AutoReflectionTilts(const CellConfig& cell, const SceneState& state,
                                        const geometry::Plane& mirror_plane, int count,
                                        double spacing_rad = 6.0 * M_PI / 180.0,
                                        int mirror_index = 0);

/// A simulated calibration capture with the truth it was rendered from.
struct SimulatedCalibration {
  CellConfig cell;                    ///< the cell with the true displacement applied
  Capture capture;                    ///< direct scan first, then the reflection scans
  geometry::Plane true_plane;         ///< true mirror plane in B (canonical)
  double true_radius_m = 0.0;         ///< true tilt radius: TiltConfig::True().radius()
};

/// Renders one direct and the given reflection scans of `cell` with its mirror 0 displaced by
/// `displacement`; `seed` sets the sensor's noise seed. Empty `tilts_rad` = AutoReflectionTilts.
SimulatedCalibration SimulateCalibration(const CellConfig& cell,
                                         const MirrorDisplacement& displacement,
                                         std::vector<double> tilts_rad, std::uint64_t seed,
                                         const RenderOptions& render = {});

}  // namespace mirrorcal::datasets
