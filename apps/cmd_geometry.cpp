// `mirrorcal geometry`: the geometry walkthrough of the default cell. It states the cell, aims the
// tilt unit at an occluded floor target through the mirror, and checks every step numerically
// (the virtual target lands on the optical axis, the ray passes through the mirror rectangle,
// the reflected path length equals the range to the virtual point).
#include <cmath>
#include <iomanip>
#include <iostream>

#include "commands.hpp"
#include "mirrorcal/geometry/aiming.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/frames.hpp"
#include "mirrorcal/geometry/metrics.hpp"

namespace mirrorcal::apps {
namespace {

using mirrorcal::Mat4;
using mirrorcal::Vec3;


void PrintMatrix(const char* name, const Mat4& M) {
  std::cout << name << " =\n";
  const Eigen::IOFormat fmt(6, 0, ", ", "\n", "    [", "]");
  const Mat4 clean = (M.array().abs() < 1e-15).select(0.0, M);  // no "-0" in the printout
  std::cout << clean.format(fmt) << "\n";
}

void PrintPoint(const char* name, const Vec3& p) {
  std::cout << std::fixed << std::setprecision(4) << name << " = (" << p.x() << ", " << p.y()
            << ", " << p.z() << ") m\n";
}

int RunGeometryWalkthrough(const datasets::CellConfig& cell, const std::string& source,
                           double target_x, double target_y) {
  // The cell's nominal mirror 0 and tilt unit. The default cell (paper setup): sensor 2.1 m
  // above the floor looking down, mirror plane x = -1.2 m in B (vertical, facing the cell),
  // tilt radius r = 0.06 m.
  if (cell.mirrors.empty()) throw InputError(source, "mirrors", "the cell has no mirror");
  const double height = cell.sensor.height_m, r = cell.tilt.r_m;
  const geometry::MirrorRectangle rect = datasets::NominalMirror(cell, 0);
  const geometry::Plane mirror = rect.plane().Canonical();
  geometry::TiltUnitModel tilt = cell.tilt.Nominal();
  const geometry::Plane floor = cell.FloorPlane();

  if (source.empty()) {
    std::cout << "mirrorcal geometry walkthrough (default cell)\n"
              << "  base frame B: sensor optical frame at zero tilt (x right, y down, z to floor)\n"
              << "  sensor height " << height << " m, tilt radius r = " << r << " m\n"
              << "  mirror plane n.x + d = 0 with n = (1, 0, 0), d = 1.2 m  (x = -1.2 m)\n"
              << "  mirror rectangle 0.9 m x 1.2 m, centre 1.0 m above the floor\n\n";
  } else {
    std::cout << "mirrorcal geometry walkthrough (cell '" << cell.name << "', " << source << ")\n"
              << "  base frame B: sensor optical frame at zero tilt (x right, y down, z along "
                 "the optical axis)\n"
              << "  sensor height " << height << " m, tilt radius r = " << r << " m\n"
              << "  floor plane in B: n = (" << floor.n.x() << ", " << floor.n.y() << ", "
              << floor.n.z() << "), d = " << floor.d << " m"
              << (cell.mounting_T_world_base ? " (sensor.mounting)" : " (straight down)") << "\n"
              << "  mirror '" << cell.mirrors[0].id << "' plane n.x + d = 0 with n = ("
              << mirror.n.x() << ", " << mirror.n.y() << ", " << mirror.n.z()
              << "), d = " << mirror.d << " m\n"
              << "  mirror rectangle " << 2.0 * rect.half_width << " m x "
              << 2.0 * rect.half_height << " m, centre " << cell.HeightAboveFloor(rect.center)
              << " m above the floor\n\n";
  }

  const Mat4 H_m = geometry::ReflectionMatrix(mirror);
  PrintMatrix("H_m (H_real_virtual, Householder reflection; paper's row 1 col 3 typo fixed)", H_m);
  std::cout << "  det = " << H_m.topLeftCorner<3, 3>().determinant()
            << ", |H_m H_m - I| = " << (H_m * H_m - Mat4::Identity()).norm() << "\n\n";

  // The target on the floor at (target_x, target_y) in B: z_B from the floor plane
  // n.x + d = 0 (straight down: z_B = height).
  Vec3 X_t(target_x, target_y, height);
  if (cell.mounting_T_world_base) {
    if (std::abs(floor.n.z()) < 1e-6)
      throw InputError(source, "sensor.mounting", "the optical axis is parallel to the floor");
    X_t.z() = -(floor.d + floor.n.x() * target_x + floor.n.y() * target_y) / floor.n.z();
  }
  PrintPoint("target under the arm, on the floor, X_t (B)", X_t);
  const Vec3 X_tv = geometry::VirtualTarget(mirror, X_t);
  PrintPoint("virtual target X_tv = H_m^-1 X_t  (B)     ", X_tv);

  const auto theta = geometry::AimTiltAngle(tilt, X_tv);
  if (!theta) {
    std::cout << "no tilt angle aims at the virtual target\n";
    return 1;
  }
  const double theta_q = tilt.Quantize(*theta);
  const double approx = std::atan2(-X_tv.x(), X_tv.z());
  std::cout << std::setprecision(4) << "reflection tilt theta = atan2(-x_v, z_v + r) = "
            << *theta * kRadToDeg << " deg (commanded, quantised to the PTU step: " << theta_q * kRadToDeg
            << " deg)\n"
            << "  the small-offset approximation atan(-x_v / z_v) would give " << approx * kRadToDeg
            << " deg (" << std::abs(approx - *theta) * kRadToDeg * 3600.0 << " arcsec off)\n";

  const Mat4 H_S = tilt.TBaseTilted(theta_q);
  PrintMatrix("H_S(theta, r) (T_base_tilted)", H_S);
  const Vec3 X_S = Apply(InverseOrthogonal(H_S), X_tv);
  std::cout << std::scientific << std::setprecision(2)
            << "  X_tv in S(theta): x_S = " << X_S.x() << " m (on the optical axis; "
            << "quantisation leaves this residue), z_S = " << std::fixed << std::setprecision(4)
            << X_S.z() << " m\n";

  const double D = geometry::ReflectRangeFactor(theta_q);
  std::cout << "range factor D_reflect = 1 / cos(theta) = " << D << "\n";

  const geometry::MirrorRayCheck ray = geometry::CheckReflectionRay(tilt, theta_q, rect, X_tv);
  PrintPoint("reflection ray hits the mirror at (B)", ray.hit_point);
  std::cout << "  inside the mirror rectangle: " << (ray.hits ? "yes" : "NO")
            << ", incidence " << ray.incidence_rad * kRadToDeg << " deg, optical path "
            << ray.path_length_m << " m (direct range to the floor straight below: " << floor.d
            << " m)\n";

  const auto direct = geometry::AimTiltAngle(tilt, X_t);
  std::cout << "direct-sensing tilt for the same target: " << (direct ? *direct * kRadToDeg : NAN)
            << " deg (the arm occludes it from here)\n";

  // What a 1 degree mirror displacement does: the error metrics every study reports.
  const Vec3 n_disp = Eigen::AngleAxisd(1.0 * kDegToRad, rect.u) * mirror.n;
  const geometry::Plane displaced{n_disp, -n_disp.dot(rect.center)};
  const geometry::MirrorError e = geometry::ComputeMirrorError(displaced, mirror);
  const Vec3 X_wrong = geometry::Reflect(displaced, X_tv);
  std::cout << "\nif the mirror tilts by 1.0 deg about its horizontal axis and nobody recalibrates:\n"
            << "  rotational error of H_m " << e.rotation_rad * kRadToDeg << " deg, translational "
            << e.translation_m * 1e3 << " mm, normal " << e.normal_angle_rad * kRadToDeg
            << " deg, offset " << e.offset_m * 1e3 << " mm\n"
            << "  the target maps " << (X_wrong - X_t).norm() * 1e3
            << " mm away from where it really is\n";
  return ray.hits ? 0 : 1;
}

}  // namespace

void RegisterGeometry(CLI::App& app, int& exit_code) {
  auto* cmd = app.add_subcommand(
      "geometry", "Walk through the geometry of a cell (mirror 0; default: the built-in cell)");
  static double target_x = 0.25, target_y = 0.0;
  static std::string cell_path;
  cmd->add_option("--cell", cell_path, "Cell file (default: the built-in default cell)");
  cmd->add_option("--target-x", target_x, "Target x in the base frame (m), on the floor");
  cmd->add_option("--target-y", target_y, "Target y in the base frame (m), on the floor");
  cmd->callback([&exit_code] {
    if (!std::isfinite(target_x)) throw InputError("<cli>", "--target-x", "must be finite");
    if (!std::isfinite(target_y)) throw InputError("<cli>", "--target-y", "must be finite");
    const datasets::CellConfig cell =
        cell_path.empty() ? datasets::DefaultCell() : datasets::LoadCell(cell_path);
    exit_code = RunGeometryWalkthrough(cell, cell_path, target_x, target_y);
  });
}

}  // namespace mirrorcal::apps
