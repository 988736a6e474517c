// The realism presets of the benchmarks (--realism) and the glass's effective plane.
#pragma once

#include <Eigen/Dense>
#include <cmath>
#include <cstdlib>
#include <string>

#include "mirrorcal/datasets/cell.hpp"
#include "mirrorcal/datasets/simulated_calibration.hpp"
#include "mirrorcal/geometry/mirror.hpp"

namespace mirrorcal::bench {

// One departure from the model the estimator assumes, at a size a real cell shows
// (docs/cell.md, "simulation:" and the tilt's true-unit keys).
inline const char* const kRealismPresets =
    "none, grazing, flying-pixels, range-error, range-bias, range-scale, glass, glass-known, glass-known-<T>mm (e.g. glass-known-3mm), bow, tilt-radius, tilt-axis, encoder, "
    "unorganised";

inline bool ApplyRealism(const std::string& name, datasets::CellConfig* cell) {
  constexpr double kDeg = M_PI / 180.0;
  datasets::SimulationConfig& sim = cell->simulation;
  if (name == "none") return true;
  if (name == "grazing") {
    sim.grazing_returns.enabled = true;  // floor 10 deg, noise x5 at most
  } else if (name == "flying-pixels") {
    sim.mixed_pixels.probability = 0.5;
    sim.mixed_pixels.jump_m = 0.05;
  } else if (name == "range-error") {
    sim.range_error.bias_m = 0.001;
    sim.range_error.scale = 0.001;
  } else if (name == "range-bias") {  // range-error's two parts, one at a time
    sim.range_error.bias_m = 0.001;
  } else if (name == "range-scale") {
    sim.range_error.scale = 0.001;
  } else if (name == "glass") {  // the estimator does not know the glass
    sim.mirror_glass.thickness_m = 0.004;
  } else if (name == "glass-known") {
    // The cell file's glass is the truth, its thickness measured (tolerance 0: nothing to
    // propagate). glass-known-4mm is the same datasheet with EN 572-2's +-0.2 mm.
    sim.mirror_glass.thickness_m = 0.004;
    for (datasets::MirrorConfig& m : cell->mirrors)
      m.glass = geometry::MirrorGlass{0.004, 1.5, 1.5, 0.0};
  } else if (name.rfind("glass-known-", 0) == 0 && name.size() > 14 &&
             name.compare(name.size() - 2, 2, "mm") == 0) {
    // glass-known-<T>mm: 4 mm true glass, the cell's datasheet says T mm (T in (0, 50]), its
    // tolerance EN 572-2's (geometry::MirrorGlass::ThicknessTolerance: +-0.2 mm up to 6 mm).
    const std::string t = name.substr(12, name.size() - 14);
    char* end = nullptr;
    const double nominal_mm = std::strtod(t.c_str(), &end);
    if (end != t.c_str() + t.size() || !(nominal_mm > 0.0 && nominal_mm <= 50.0)) return false;
    sim.mirror_glass.thickness_m = 0.004;
    for (datasets::MirrorConfig& m : cell->mirrors)
      m.glass = geometry::MirrorGlass{nominal_mm * 1e-3, 1.5, 1.5, std::nullopt};
  } else if (name == "bow") {
    sim.mirror_bow.sagitta_height_m = 0.0003;
  } else if (name == "tilt-radius") {
    cell->tilt.true_radius_offset_m = 0.003;
  } else if (name == "tilt-axis") {
    cell->tilt.true_axis_about_x_rad = 0.3 * kDeg;
    cell->tilt.true_axis_about_z_rad = 0.2 * kDeg;
  } else if (name == "encoder") {
    cell->tilt.zero_offset_rad = 0.1 * kDeg;
  } else if (name == "unorganised") {
    sim.unorganised = true;
  } else {
    return false;
  }
  return true;
}

// The effective plane of a second-surface mirror, from the simulator's truth.
//
// A return through glass of thickness t (index n, group index n_g) at incidence theta_i
// (refraction angle theta_t) is reported at the range of the front-face hit plus the path on the
// exit leg plus 2 n_g t / cos(theta_t); the exit leg is the first-surface reflection's, shifted
// 2 t tan(theta_t) along the plane (datasets/src/simulator.cpp, ReflectAtMirror). Reflected about
// the front face, the virtual point lands off the true surface point by
//   along the mirror normal:  2 n_g t cos(theta_i) / cos(theta_t)   (deeper),
//   along the plane:          2 t tan(theta_t) (n n_g - 1)          (towards the incidence).
// A plane moved back by delta maps a virtual point 2 delta further along the normal, so the
// plane that best fuses the cloud with the true surfaces, as far as a plane can (the in-plane
// displacement is not a reflection and no plane removes it), moves each hit's point back by
// delta_i = n_g t cos(theta_i) / cos(theta_t). The effective plane is the least-squares plane
// delta(a, b) = c0 + c1 a + c2 b over the capture's virtual returns (a, b their hit on the
// front face, in-plane coordinates): its offset is the front face's moved back by delta at the
// returns' centroid, its normal tilted by the gradient (c1, c2).
struct EffectivePlane {
  bool ok = false;
  geometry::Plane plane;        // canonical, in B
  double mean_shift_m = 0.0;    // mean delta_i over the virtual returns
  double shift_range_m = 0.0;   // max - min delta_i
  double mean_incidence_rad = 0.0;
  int returns = 0;
};

inline EffectivePlane GlassEffectivePlane(const datasets::SimulatedCalibration& sim) {
  EffectivePlane out;
  const auto& glass = sim.cell.simulation.mirror_glass;
  if (!(glass.thickness_m > 0.0)) return out;
  // The calibration corrects for the cell's nominal glass (mirrors[0].glass, same indices in the
  // presets): delta_i is linear in t, so what is left is the glass of the thickness difference.
  const double nominal_t =
      sim.cell.mirrors.empty() || !sim.cell.mirrors[0].glass ? 0.0 : sim.cell.mirrors[0].glass->thickness_m;
  const double t_left = glass.thickness_m - nominal_t;
  if (t_left == 0.0) return out;
  const geometry::TiltUnitModel tilt = sim.cell.tilt.True();
  const geometry::Plane front = sim.true_plane.Canonical();  // n towards the sensor (d >= 0)
  const Vec3 n = front.n;
  const Vec3 u = n.unitOrthogonal(), v = n.cross(u);
  const Vec3 c = -front.d * n;  // the foot of the origin on the plane
  Eigen::Matrix3d AtA = Eigen::Matrix3d::Zero();
  Eigen::Vector3d Atb = Eigen::Vector3d::Zero();
  double sum = 0.0, lo = INFINITY, hi = -INFINITY, inc = 0.0;
  Eigen::Vector2d centroid = Eigen::Vector2d::Zero();
  for (std::size_t s = 1; s < sim.capture.scans.size(); ++s) {
    const datasets::Scan& scan = sim.capture.scans[s];
    const datasets::ScanTruth& truth = sim.capture.truth[s];
    const Mat4 T = tilt.TBaseTilted(scan.tilt_rad);
    const Vec3 o = T.block<3, 1>(0, 3);
    for (Eigen::Index i = 0; i < scan.points.cols(); ++i) {
      if (!truth.via_mirror[i] || truth.mirror_index[i] != 0 || !scan.points.col(i).allFinite())
        continue;
      const Vec3 d = (T.block<3, 3>(0, 0) * scan.points.col(i)).normalized();
      const double cos_i = -n.dot(d);
      if (!(cos_i > 1e-6)) continue;
      const double t_hit = front.SignedDistance(o) / cos_i;
      const Vec3 hit = o + t_hit * d - c;
      const double eta = 1.0 / glass.refractive_index;
      const double cos_t = std::sqrt(1.0 - eta * eta * (1.0 - cos_i * cos_i));
      const double delta = glass.group_index * t_left * cos_i / cos_t;
      const Eigen::Vector3d row(1.0, hit.dot(u), hit.dot(v));
      AtA += row * row.transpose();
      Atb += row * delta;
      sum += delta, lo = std::min(lo, delta), hi = std::max(hi, delta);
      inc += std::acos(std::min(1.0, cos_i));
      centroid += row.tail<2>();
      ++out.returns;
    }
  }
  if (out.returns < 3) return out;
  const Eigen::Vector3d coef = AtA.ldlt().solve(Atb);
  centroid /= out.returns;
  // The surface x(a, b) = c + a u + b v - delta(a, b) n; its normal and the point at the centroid.
  const Vec3 normal = (n + coef[1] * u + coef[2] * v).normalized();
  const Vec3 p = c + centroid[0] * u + centroid[1] * v -
                 (coef[0] + coef[1] * centroid[0] + coef[2] * centroid[1]) * n;
  out.plane = geometry::MakePlane(normal, -normal.dot(p)).Canonical();
  out.mean_shift_m = sum / out.returns;
  out.shift_range_m = hi - lo;
  out.mean_incidence_rad = inc / out.returns;
  out.ok = true;
  return out;
}

}  // namespace mirrorcal::bench
