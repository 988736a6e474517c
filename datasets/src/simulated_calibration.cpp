#include "mirrorcal/datasets/simulated_calibration.hpp"

#include <algorithm>
#include <cmath>

#include "mirrorcal/geometry/aiming.hpp"
#include "mirrorcal/geometry/error.hpp"

namespace mirrorcal::datasets {

Vec3 OccludedTarget(const CellConfig& cell, const SceneState& state) {
  const double floor_z = cell.sensor.height_m;
  if (cell.robots.empty() || state.robots.empty()) {
    if (!cell.mounting_T_world_base) return Vec3(0.0, 0.0, floor_z);
    // The floor point under the optical centre.
    Vec3 o_world = cell.T_world_base().topRightCorner<3, 1>();
    o_world.z() = 0.0;
    return Apply(InverseOrthogonal(cell.T_world_base()), o_world);
  }
  const Mat4 T_base_world = InverseOrthogonal(cell.T_world_base());
  const RobotFrames frames = ForwardKinematics(
      cell.robots[0], state.robots[0].joints_rad, T_base_world);
  Vec3 c = Vec3::Zero();
  for (const Mat4& T : frames.T_base_link) c += T.topRightCorner<3, 1>();
  c /= static_cast<double>(frames.T_base_link.size());
  if (!cell.mounting_T_world_base) return Vec3(c.x(), c.y(), floor_z);
  // Any mount: the mean joint position dropped vertically (along z_W) onto the floor z_W = 0.
  Vec3 c_world = Apply(cell.T_world_base(), c);
  c_world.z() = 0.0;
  return Apply(T_base_world, c_world);
}

std::vector<double> AutoReflectionTilts(const CellConfig& cell,
                                        const SceneState& state, int count,
                                        double spacing_rad, int mirror_index) {
  if (mirror_index < 0 || mirror_index >= static_cast<int>(cell.mirrors.size()))
    throw InputError("<cell>", "mirrors", "the cell has no mirror " + std::to_string(mirror_index));
  const geometry::TiltUnitModel tilt = cell.tilt.Nominal();
  const geometry::MirrorRectangle mirror = NominalMirror(cell, mirror_index);
  const Vec3 X_t = OccludedTarget(cell, state);
  const auto theta = geometry::ReflectionTiltAngle(tilt, mirror.plane(), X_t);
  if (!theta) throw InputError("<cell>", "mirrors", "no tilt aims at the target via the mirror");
  // Further tilts turn toward the mirror centre, whose tilt sits between target and mirror.
  const auto theta_c = geometry::AimTiltAngle(tilt, mirror.center);
  const double dir = (theta_c && *theta_c < *theta) ? -1.0 : 1.0;
  std::vector<double> out;
  for (int k = 0; k < count; ++k) {
    const double t = std::clamp(*theta + dir * k * spacing_rad, tilt.min_angle_rad,
                                tilt.max_angle_rad);
    out.push_back(tilt.Quantize(t));
  }
  return out;
}

SimulatedCalibration SimulateCalibration(const CellConfig& cell_in,
                                         const MirrorDisplacement& displacement,
                                         std::vector<double> tilts_rad, std::uint64_t seed,
                                         const RenderOptions& render) {
  SimulatedCalibration out;
  out.cell = cell_in;
  if (out.cell.mirrors.empty()) throw InputError("<cell>", "mirrors", "the cell has no mirror");
  out.cell.mirrors[0].displacement = displacement;
  out.cell.sensor.seed = seed;
  const SceneState state = SceneState::FromCell(out.cell);
  if (tilts_rad.empty()) tilts_rad = AutoReflectionTilts(out.cell, state);
  std::vector<double> all = {0.0};
  all.insert(all.end(), tilts_rad.begin(), tilts_rad.end());
  const Simulator sim(out.cell, state);
  out.capture = sim.RenderCapture(all, render);
  out.true_plane = TrueMirror(out.cell, 0).plane().Canonical();
  out.true_radius_m = sim.true_tilt().radius();  // r_m + tilt.true_radius_offset_m
  return out;
}

}  // namespace mirrorcal::datasets
