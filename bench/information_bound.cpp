#include "information_bound.hpp"

#include <Eigen/Eigenvalues>
#include <cmath>

#include "mirrorcal/calib/pose_search.hpp"
#include "mirrorcal/geometry/mirror.hpp"

namespace mirrorcal::bench {
namespace {

// Normals of an organised scan from its neighbours (NaN where a neighbour is missing or lies
// across a depth step), oriented toward the sensor at the origin.
Points3 OrganisedNormals(const datasets::Scan& scan, double max_step_m) {
  const int W = scan.width, H = scan.height;
  Points3 N = Points3::Constant(3, scan.points.cols(), NAN);
  auto at = [&](int u, int v) -> Vec3 { return scan.points.col(static_cast<Eigen::Index>(v) * W + u); };
  for (int v = 1; v + 1 < H; ++v) {
    for (int u = 1; u + 1 < W; ++u) {
      const Vec3 p = at(u, v);
      if (!p.allFinite()) continue;
      const Vec3 a = at(u + 1, v), b = at(u - 1, v), c = at(u, v + 1), d = at(u, v - 1);
      if (!(a.allFinite() && b.allFinite() && c.allFinite() && d.allFinite())) continue;
      if ((a - p).norm() > max_step_m || (b - p).norm() > max_step_m ||
          (c - p).norm() > max_step_m || (d - p).norm() > max_step_m)
        continue;
      Vec3 n = (a - b).cross(c - d);
      if (n.norm() == 0.0) continue;
      n.normalize();
      if (n.dot(p) > 0.0) n = -n;
      N.col(static_cast<Eigen::Index>(v) * W + u) = n;
    }
  }
  return N;
}

}  // namespace

InformationBound ComputeInformationBound(const datasets::SimulatedCalibration& sim) {
  InformationBound out;
  const datasets::CellConfig& cell = sim.cell;
  const datasets::SensorConfig& s = cell.sensor;
  const datasets::Scan& direct = sim.capture.scans.at(0);
  const int W = direct.width, H = direct.height;
  if (W * H != direct.points.cols() || H < 3) return out;  // needs the organised direct scan
  const geometry::TiltUnitModel tilt = cell.tilt.True();
  const Mat4 T_base_direct = tilt.TBaseTilted(direct.tilt_rad);
  const Mat4 T_direct_base = InverseOrthogonal(T_base_direct);
  const Points3 normals = OrganisedNormals(direct, 0.01);
  const double fx = W / (2.0 * std::tan(0.5 * s.hfov_rad)), fy = H / (2.0 * std::tan(0.5 * s.vfov_rad));
  const double cx = 0.5 * W, cy = 0.5 * H;
  const geometry::Plane plane = sim.true_plane;
  const Mat4 H_m = geometry::ReflectionMatrix(plane);
  const double r = tilt.radius();

  // The direct view's sample of the surface at X (B): its index, or -1 when X is not what the
  // direct pixel through X sees.
  auto direct_sample = [&](const Vec3& X_B) -> Eigen::Index {
    const Vec3 x = Apply(T_direct_base, X_B);
    if (!(x.z() > 0.0)) return -1;
    const int u = static_cast<int>(std::floor(fx * x.x() / x.z() + cx));
    const int v = static_cast<int>(std::floor(fy * x.y() / x.z() + cy));
    if (u < 1 || v < 1 || u + 1 >= W || v + 1 >= H) return -1;
    const Eigen::Index j = static_cast<Eigen::Index>(v) * W + u;
    const Vec3 m = normals.col(j);
    if (!m.allFinite()) return -1;
    const Vec3 q = direct.points.col(j);
    // Same surface: within a pixel footprint of X, and on its tangent plane.
    if ((q - x).norm() > 0.005 || std::abs(m.dot(q - x)) > 0.002) return -1;
    return j;
  };

  Eigen::Matrix4d F = Eigen::Matrix4d::Zero();
  for (std::size_t k = 1; k < sim.capture.scans.size(); ++k) {
    const datasets::Scan& scan = sim.capture.scans[k];
    const datasets::ScanTruth& truth = sim.capture.truth[k];
    const double theta = scan.tilt_rad;
    const Mat4 H_S = tilt.TBaseTilted(theta);
    const Mat4 HH = H_m * H_S;
    for (Eigen::Index i = 0; i < scan.points.cols(); ++i) {
      const Vec3 p = scan.points.col(i);
      if (!p.allFinite()) continue;
      const bool via = truth.via_mirror[i] != 0;
      if (via && truth.mirror_index[i] != 0) continue;
      const Mat4& T = via ? HH : H_S;
      const Vec3 X = Apply(T, p);
      const Eigen::Index j = direct_sample(X);
      if (j < 0) continue;
      const Vec3 m = T_base_direct.topLeftCorner<3, 3>() * Vec3(normals.col(j));
      const Vec3 q_B = Apply(T_base_direct, Vec3(direct.points.col(j)));
      const double L = p.norm(), L_t = direct.points.col(j).norm();
      const double a = s.Sigma(L) * m.dot(T.topLeftCorner<3, 3>() * p / L);
      const double b = s.Sigma(L_t) * m.dot(q_B.normalized());
      const double var = a * a + b * b;
      if (!(var > 0.0)) continue;
      Eigen::Matrix<double, 1, 4> J;
      if (via) {
        J = calib::PointToPlaneJacobian(plane, theta, r, p, m);
        ++out.virtual_points;
      } else {
        const Vec3 dX_dr(-std::sin(theta), 0.0, std::cos(theta) - 1.0);
        J.setZero();
        J(3) = m.dot(dX_dr);
        ++out.tilted_direct_points;
      }
      F.noalias() += J.transpose() * J / var;
    }
  }
  out.information = F;
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix4d> es(F);
  const Eigen::Vector4d ev = es.eigenvalues();
  if (!(ev(0) > 1e-12 * ev(3))) return out;
  const Eigen::Matrix4d C =
      es.eigenvectors() * ev.cwiseInverse().asDiagonal() * es.eigenvectors().transpose();
  out.ok = true;
  out.normal_std_rad = std::sqrt(C(0, 0) + C(1, 1));
  out.rotation_std_rad = 2.0 * out.normal_std_rad;
  out.offset_std_m = std::sqrt(C(2, 2));
  out.radius_std_m = std::sqrt(C(3, 3));
  return out;
}

}  // namespace mirrorcal::bench
