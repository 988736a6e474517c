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

geometry::MirrorRectangle MirrorOnPlane(const CellConfig& cell, int index,
                                        const geometry::Plane& plane) {
  if (index < 0 || index >= static_cast<int>(cell.mirrors.size()))
    throw InputError("<cell>", "mirrors", "the cell has no mirror " + std::to_string(index));
  if (!plane.n.allFinite() || !std::isfinite(plane.d) || std::abs(plane.n.norm() - 1.0) > 1e-6)
    throw InputError("<options>", "mirror", "must be a finite plane with a unit normal");
  const geometry::MirrorRectangle nominal = NominalMirror(cell, index);
  geometry::MirrorRectangle r = nominal;
  r.center = plane.Project(nominal.center);
  // The reflecting side faces the sensor, whose optical centre is the origin of B.
  r.normal = plane.n.dot(-r.center) >= 0.0 ? plane.n : Vec3(-plane.n);
  r.u = (nominal.u - nominal.u.dot(r.normal) * r.normal).normalized();
  return r;
}

namespace {

std::vector<double> TiltsThrough(const CellConfig& cell, const SceneState& state,
                                 const geometry::MirrorRectangle& mirror, int count,
                                 double spacing_rad) {
  const geometry::TiltUnitModel tilt = cell.tilt.Nominal();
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
    double q = tilt.Quantize(t);
    // A limit that is not a multiple of the step: rounding may leave the range; step back in.
    if (q > tilt.max_angle_rad) q -= tilt.resolution_rad;
    if (q < tilt.min_angle_rad) q += tilt.resolution_rad;
    out.push_back(q);
  }
  return out;
}

}  // namespace

std::vector<double> AutoReflectionTilts(const CellConfig& cell,
                                        const SceneState& state, int count,
                                        double spacing_rad, int mirror_index) {
  if (mirror_index < 0 || mirror_index >= static_cast<int>(cell.mirrors.size()))
    throw InputError("<cell>", "mirrors", "the cell has no mirror " + std::to_string(mirror_index));
  return TiltsThrough(cell, state, NominalMirror(cell, mirror_index), count, spacing_rad);
}

std::vector<double> AutoReflectionTilts(const CellConfig& cell, const SceneState& state,
                                        const geometry::Plane& mirror_plane, int count,
                                        double spacing_rad, int mirror_index) {
  return TiltsThrough(cell, state, MirrorOnPlane(cell, mirror_index, mirror_plane), count,
                      spacing_rad);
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
