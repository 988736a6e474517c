#pragma once
// A synthetic cell for calibration tests, independent of the simulator: surfaces sampled as
// points in B (floor, boxes, an upright "robot" column), a true mirror, and the direct and
// tilted clouds a sensor would return (visibility by facing, no occlusion), with optional noise
// along the ray.
#include <random>

#include "mirrorcal/calib/calibrate.hpp"

namespace mirrorcal::test {

struct SurfacePoint {
  Vec3 X;
  Vec3 n;
};

inline void SampleRect(const Vec3& origin, const Vec3& e1, const Vec3& e2, double step,
                       std::vector<SurfacePoint>* out) {
  const Vec3 n = e1.cross(e2).normalized();
  const int n1 = std::max(1, int(e1.norm() / step)), n2 = std::max(1, int(e2.norm() / step));
  for (int i = 0; i <= n1; ++i)
    for (int j = 0; j <= n2; ++j) out->push_back({origin + e1 * (double(i) / n1) + e2 * (double(j) / n2), n});
}

// Axis-aligned box standing on the floor z_B = floor_z (z points down in B).
inline void SampleBox(const Vec3& c, const Vec3& size, double floor_z, double step,
                      std::vector<SurfacePoint>* out) {
  const double top = floor_z - size.z();
  const double x0 = c.x() - size.x() / 2, x1 = c.x() + size.x() / 2;
  const double y0 = c.y() - size.y() / 2, y1 = c.y() + size.y() / 2;
  SampleRect(Vec3(x0, y0, top), Vec3(0, size.y(), 0), Vec3(size.x(), 0, 0), step, out);  // n = -z
  SampleRect(Vec3(x0, y0, top), Vec3(0, 0, size.z()), Vec3(0, size.y(), 0), step, out);  // n = -x
  SampleRect(Vec3(x1, y0, top), Vec3(0, size.y(), 0), Vec3(0, 0, size.z()), step, out);  // n = +x
  SampleRect(Vec3(x0, y0, top), Vec3(size.x(), 0, 0), Vec3(0, 0, size.z()), step, out);  // n = -y
  SampleRect(Vec3(x0, y1, top), Vec3(0, 0, size.z()), Vec3(size.x(), 0, 0), step, out);  // n = +y
}

// Cylinder of radius rad from a to b (a capsule's body, like a robot link).
inline void SampleCylinder(const Vec3& a, const Vec3& b, double rad, double step,
                           std::vector<SurfacePoint>* out) {
  const Vec3 axis = (b - a).normalized();
  const Vec3 e1 = axis.unitOrthogonal(), e2 = axis.cross(e1);
  const int na = std::max(1, int((b - a).norm() / step)), nc = std::max(8, int(2 * M_PI * rad / step));
  for (int i = 0; i <= na; ++i)
    for (int j = 0; j < nc; ++j) {
      const double phi = 2 * M_PI * j / nc;
      const Vec3 n = std::cos(phi) * e1 + std::sin(phi) * e2;
      out->push_back({a + (b - a) * (double(i) / na) + rad * n, n});
    }
}

inline void SampleSphere(const Vec3& c, double rad, double step, std::vector<SurfacePoint>* out) {
  const int nt = std::max(8, int(M_PI * rad / step));
  for (int i = 0; i <= nt; ++i) {
    const double th = M_PI * i / nt;
    const int np = std::max(1, int(2 * M_PI * rad * std::sin(th) / step));
    for (int j = 0; j < np; ++j) {
      const double ph = 2 * M_PI * j / np;
      const Vec3 n(std::sin(th) * std::cos(ph), std::sin(th) * std::sin(ph), std::cos(th));
      out->push_back({c + rad * n, n});
    }
  }
}

struct SyntheticCell {
  std::vector<SurfacePoint> surface;
  geometry::MirrorRectangle true_mirror;
  double true_r = 0.06;
  double floor_z = 2.1;
};

inline SyntheticCell MakeSyntheticCell(double step = 0.01) {
  SyntheticCell cell;
  SampleRect(Vec3(-1.1, -0.9, cell.floor_z), Vec3(0, 1.8, 0), Vec3(2.2, 0, 0), step,
             &cell.surface);  // floor, normal -z (up)
  SampleBox(Vec3(0.2, 0.25, 0), Vec3(0.3, 0.25, 0.25), cell.floor_z, step, &cell.surface);
  SampleBox(Vec3(-0.3, -0.3, 0), Vec3(0.2, 0.35, 0.15), cell.floor_z, step, &cell.surface);
  SampleBox(Vec3(0.0, 0.0, 0), Vec3(0.12, 0.12, 0.9), cell.floor_z, step, &cell.surface);  // "robot"
  SampleBox(Vec3(0.15, -0.1, 0), Vec3(0.35, 0.1, 0.1), cell.floor_z - 0.7, step,
            &cell.surface);  // "arm" held 0.7 m above the floor
  // Curved links: surfaces of every orientation, seen from above and through the mirror.
  SampleCylinder(Vec3(0.0, 0.0, cell.floor_z - 0.9), Vec3(0.35, 0.1, cell.floor_z - 0.6), 0.05,
                 step, &cell.surface);
  SampleCylinder(Vec3(0.35, 0.1, cell.floor_z - 0.6), Vec3(0.3, -0.3, cell.floor_z - 0.35), 0.04,
                 step, &cell.surface);
  SampleSphere(Vec3(0.0, 0.0, cell.floor_z - 0.9), 0.07, step, &cell.surface);
  cell.true_mirror.center = Vec3(-1.2, 0.0, cell.floor_z - 1.0);
  cell.true_mirror.normal = Vec3::UnitX();
  cell.true_mirror.u = Vec3::UnitY();
  cell.true_mirror.half_width = 0.45;
  cell.true_mirror.half_height = 0.6;
  return cell;
}

// Rotates the mirror about its horizontal axis (u) and its vertical axis (v), degrees, and
// shifts it along its normal (metres), about its centre.
inline geometry::MirrorRectangle Displace(const geometry::MirrorRectangle& m, double horiz_deg,
                                          double vert_deg, double shift_m) {
  const double k = M_PI / 180.0;
  const Mat3 R = (Eigen::AngleAxisd(horiz_deg * k, m.u) * Eigen::AngleAxisd(vert_deg * k, m.v()))
                     .toRotationMatrix();
  geometry::MirrorRectangle out = m;
  out.normal = R * m.normal;
  out.u = R * m.u;
  out.center = m.center + shift_m * m.normal;
  return out;
}

// No return below ~11.5 degrees between ray and surface (sin = 0.2). Laxer than the
// simulator's 30 degrees, so that this small scene keeps enough overlap at 15 degree
// displacements.
constexpr double kMinGrazingSin = 0.2;

inline double NoiseAlongRay(std::mt19937_64& rng, double sigma) {
  return sigma > 0 ? std::normal_distribution<double>(0.0, sigma)(rng) : 0.0;
}

// A departure from the estimator's model for the model-check tests: the true tilt axis turned
// about x_B from -y_B (TiltConfig::True's convention).
struct ModelDeparture {
  double axis_about_x_rad = 0.0;
};

// The scans: a direct one at tilt 0 and one per tilt angle; each tilted scan returns points
// seen through the true mirror (as virtual points) and points seen directly.
inline calib::CalibrationProblem MakeProblem(const SyntheticCell& cell,
                                             const std::vector<double>& tilts_rad,
                                             double sigma_m, std::uint64_t seed,
                                             double sigma_direct_m = -1.0,
                                             const ModelDeparture& departure = {}) {
  if (sigma_direct_m < 0.0) sigma_direct_m = sigma_m;
  std::mt19937_64 rng(seed);
  calib::CalibrationProblem pb;
  pb.floor_z_base_m = cell.floor_z;
  pb.height_threshold_m = 0.30;  // the tallest box (0.25 m) + 5 cm, as a cell file would derive
  pb.nominal_tilt = geometry::TiltUnitModel::Paper(0.06);
  std::vector<Vec3> direct;
  for (const auto& s : cell.surface) {
    const Vec3 ray = s.X;  // sensor at the origin
    if (s.n.dot(-ray) <= kMinGrazingSin * ray.norm()) continue;  // facing, and not grazing
    if (cell.true_mirror.IntersectRay(Vec3::Zero(), ray.normalized(), 0.0).value_or(1e9) <
        ray.norm())
      continue;
    direct.push_back(s.X + ray.normalized() * NoiseAlongRay(rng, sigma_direct_m));
  }
  pb.direct_points_base.resize(3, direct.size());
  for (std::size_t i = 0; i < direct.size(); ++i) pb.direct_points_base.col(i) = direct[i];

  const geometry::Plane mirror = cell.true_mirror.plane();
  for (double theta : tilts_rad) {
    geometry::TiltUnitModel true_unit = geometry::TiltUnitModel::Paper(cell.true_r);
    true_unit.axis_direction =
        Eigen::AngleAxisd(departure.axis_about_x_rad, Vec3::UnitX()) * (-Vec3::UnitY());
    const Mat4 T_base_tilted = departure.axis_about_x_rad == 0.0
                                   ? geometry::TiltTransform(theta, cell.true_r)
                                   : true_unit.TBaseTilted(theta);
    const Mat4 T_tilted_base = InverseOrthogonal(T_base_tilted);
    const Vec3 C = T_base_tilted.topRightCorner<3, 1>();
    const Vec3 axis = T_base_tilted.topLeftCorner<3, 3>() * Vec3::UnitZ();
    const double max_off_axis = std::cos(35.0 * M_PI / 180.0);  // ~60 x 50 deg field of view
    std::vector<Vec3> pts;
    for (const auto& s : cell.surface) {
      // Through the mirror: the virtual point and the virtual normal, seen from C.
      const Vec3 Xv = geometry::Reflect(mirror, s.X);
      const Vec3 nv = s.n - 2.0 * mirror.n.dot(s.n) * mirror.n;
      Vec3 ray = Xv - C;
      const auto hit = cell.true_mirror.IntersectRay(C, ray.normalized(), 0.0);
      if (hit && *hit < ray.norm() && nv.dot(-ray) > kMinGrazingSin * ray.norm() &&
          axis.dot(ray.normalized()) > max_off_axis && geometry::Reflect(mirror, C).x() < s.X.x() + 10) {
        const Vec3 noisy = Xv + ray.normalized() * NoiseAlongRay(rng, sigma_m);
        pts.push_back(Apply(T_tilted_base, noisy));
      }
      // Directly, where the ray does not meet the mirror.
      ray = s.X - C;
      if (s.n.dot(-ray) > kMinGrazingSin * ray.norm() && axis.dot(ray.normalized()) > max_off_axis &&
          !cell.true_mirror.IntersectRay(C, ray.normalized(), 0.0)) {
        const Vec3 noisy = s.X + ray.normalized() * NoiseAlongRay(rng, sigma_m);
        pts.push_back(Apply(T_tilted_base, noisy));
      }
    }
    calib::CalibrationProblem::TiltedScan scan;
    scan.tilt_rad = theta;
    scan.points_tilted.resize(3, pts.size());
    for (std::size_t i = 0; i < pts.size(); ++i) scan.points_tilted.col(i) = pts[i];
    pb.reflection_scans.push_back(std::move(scan));
  }
  return pb;
}

}  // namespace mirrorcal::test
