#include "mirrorcal/pipeline/capture_problem.hpp"

#include <algorithm>
#include <cmath>

#include "mirrorcal/geometry/aiming.hpp"
#include "mirrorcal/geometry/error.hpp"

namespace mirrorcal::pipeline {

Vec3 OccludedTarget(const datasets::CellConfig& cell, const datasets::SceneState& state) {
  const double floor_z = cell.sensor.height_m;
  if (cell.robots.empty() || state.robots.empty()) return Vec3(0.0, 0.0, floor_z);
  const Mat4 T_base_world = InverseOrthogonal(cell.T_world_base());
  const datasets::RobotFrames frames = datasets::ForwardKinematics(
      cell.robots[0], state.robots[0].joints_rad, T_base_world);
  Vec3 c = Vec3::Zero();
  for (const Mat4& T : frames.T_base_link) c += T.topRightCorner<3, 1>();
  c /= static_cast<double>(frames.T_base_link.size());
  return Vec3(c.x(), c.y(), floor_z);
}

std::vector<double> AutoReflectionTilts(const datasets::CellConfig& cell,
                                        const datasets::SceneState& state, int count,
                                        double spacing_rad, int mirror_index) {
  if (mirror_index < 0 || mirror_index >= static_cast<int>(cell.mirrors.size()))
    throw InputError("<cell>", "mirrors", "the cell has no mirror " + std::to_string(mirror_index));
  const geometry::TiltUnitModel tilt = cell.tilt.Nominal();
  const geometry::MirrorRectangle mirror = datasets::NominalMirror(cell, mirror_index);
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

calib::CalibrationProblem MakeCalibrationProblem(const datasets::CellConfig& cell,
                                                 const std::vector<datasets::Capture>& captures,
                                                 int mirror_index, const std::string& sensor_id,
                                                 const std::string& source) {
  if (mirror_index < 0 || mirror_index >= static_cast<int>(cell.mirrors.size()))
    throw InputError(source, "mirror", "the cell has no mirror " + std::to_string(mirror_index));
  calib::CalibrationProblem pb;
  pb.nominal_mirror = datasets::NominalMirror(cell, mirror_index);
  pb.nominal_tilt = cell.tilt.Nominal();
  pb.floor_z_base_m = cell.sensor.height_m;
  std::vector<const Points3*> direct;
  Eigen::Index n_direct = 0;
  for (const auto& cap : captures) {
    for (const auto& scan : cap.scans) {
      if (scan.sensor_id != sensor_id) continue;
      if (std::abs(scan.tilt_rad) < 1e-12) {
        direct.push_back(&scan.points);
        n_direct += scan.points.cols();
      } else {
        pb.reflection_scans.push_back({scan.tilt_rad, scan.points});
      }
    }
  }
  if (direct.empty())
    throw InputError(source, "scans", "no direct scan (tilt 0) of sensor '" + sensor_id + "'");
  if (pb.reflection_scans.empty())
    throw InputError(source, "scans", "no reflection scan (tilt != 0) of sensor '" + sensor_id + "'");
  // The direct scan is taken at commanded tilt 0: T_base_tilted(0) maps it to B.
  const Mat4 T0 = pb.nominal_tilt.TBaseTilted(0.0);
  pb.direct_points_base.resize(3, n_direct);
  Eigen::Index at = 0;
  for (const Points3* P : direct) {
    pb.direct_points_base.middleCols(at, P->cols()) = Apply(T0, *P);
    at += P->cols();
  }
  return pb;
}

SimulatedCalibration SimulateCalibration(const datasets::CellConfig& cell_in,
                                         const datasets::MirrorDisplacement& displacement,
                                         std::vector<double> tilts_rad, std::uint64_t seed,
                                         const datasets::RenderOptions& render) {
  SimulatedCalibration out;
  out.cell = cell_in;
  if (out.cell.mirrors.empty()) throw InputError("<cell>", "mirrors", "the cell has no mirror");
  out.cell.mirrors[0].displacement = displacement;
  out.cell.sensor.seed = seed;
  const datasets::SceneState state = datasets::SceneState::FromCell(out.cell);
  if (tilts_rad.empty()) tilts_rad = AutoReflectionTilts(out.cell, state);
  std::vector<double> all = {0.0};
  all.insert(all.end(), tilts_rad.begin(), tilts_rad.end());
  const datasets::Simulator sim(out.cell, state);
  out.capture = sim.RenderCapture(all, render);
  out.true_plane = datasets::TrueMirror(out.cell, 0).plane().Canonical();
  out.true_radius_m = out.cell.tilt.r_m;
  return out;
}

}  // namespace mirrorcal::pipeline
