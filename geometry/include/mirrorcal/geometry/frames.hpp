#pragma once
/// @file frames.hpp
/// Frames of a mirrorcal cell (docs/conventions.md):
///  - B, base: the depth sensor's optical frame at zero tilt. x right, y down (image rows),
///    z along the optical axis, pointing to the floor.
///  - S(theta), tilted: the optical frame after the tilt unit turned by theta; T_base_tilted(theta)
///    maps S to B (the paper's H_S).
///  - W, world: z up from the floor. T_world_base is fixed by the sensor mount.

#include "mirrorcal/geometry/types.hpp"

namespace mirrorcal::geometry {

/// T_world_base for a sensor `height_m` above the floor, looking straight down, with the image
/// x axis along world x. World axes in B: x_W = x_B, y_W = -y_B, z_W = -z_B (a proper rotation).
Mat4 DefaultWorldFromBase(double height_m);

}  // namespace mirrorcal::geometry
