#include "mirrorcal/calib/capture_problem.hpp"

#include <cmath>

#include "mirrorcal/geometry/error.hpp"

namespace mirrorcal::calib {

CalibrationProblem MakeCalibrationProblem(const datasets::CellConfig& cell,
                                                 const std::vector<datasets::Capture>& captures,
                                                 int mirror_index, const std::string& sensor_id,
                                                 const std::string& source) {
  if (mirror_index < 0 || mirror_index >= static_cast<int>(cell.mirrors.size()))
    throw InputError(source, "mirror", "the cell has no mirror " + std::to_string(mirror_index));
  CalibrationProblem pb;
  pb.nominal_mirror = datasets::NominalMirror(cell, mirror_index);
  pb.nominal_tilt = cell.tilt.Nominal();
  const geometry::Plane floor = cell.FloorPlane();  // the mount's floor in B
  pb.floor_z_base_m = floor.d;
  pb.floor_normal_base = floor.n;
  pb.height_threshold_m = cell.HeightThreshold();
  // The datasheet's glass (mirrors[i].glass), not the simulator's truth (simulation.mirror_glass).
  pb.mirror_glass = cell.mirrors[mirror_index].glass.value_or(geometry::MirrorGlass{});
  const bool second = cell.second_sensor && cell.second_sensor->sensor.id == sensor_id;
  pb.range_noise_exponent =
      (second ? cell.second_sensor->sensor : cell.sensor).RangeNoiseExponent();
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

}  // namespace mirrorcal::calib
