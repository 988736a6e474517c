#include "information_bound.hpp"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <vector>

#include "mirrorcal/calib/pose_search.hpp"
#include "mirrorcal/geometry/manifold.hpp"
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

// The tangent-plane normals stage 7 uses (calib/src/dense_refinement.cpp, ComputeSurface): the
// PCA of the +-half pixels window of the organised scan, NaN without enough points.
Points3 WindowPcaNormals(const datasets::Scan& scan, int half) {
  const int W = scan.width, H = scan.height;
  Points3 N = Points3::Constant(3, scan.points.cols(), NAN);
  for (int v = half; v + half < H; ++v)
    for (int u = half; u + half < W; ++u) {
      const Vec3 q = scan.points.col(static_cast<Eigen::Index>(v) * W + u);
      if (!q.allFinite()) continue;
      Vec3 sum = Vec3::Zero();
      Mat3 sum2 = Mat3::Zero();
      int count = 0;
      for (int b = -half; b <= half; ++b)
        for (int a = -half; a <= half; ++a) {
          const Vec3 p = scan.points.col(static_cast<Eigen::Index>(v + b) * W + u + a);
          if (!p.allFinite() || (p - q).norm() > 0.02) continue;
          const Vec3 d = p - q;
          sum += d;
          sum2 += d * d.transpose();
          ++count;
        }
      if (count < 6) continue;
      const Vec3 mean = sum / count;
      const Mat3 C = sum2 / count - mean * mean.transpose();
      Eigen::SelfAdjointEigenSolver<Mat3> eig;
      eig.computeDirect(C);
      Vec3 n = eig.eigenvectors().col(0).normalized();
      if (n.dot(q) > 0.0) n = -n;
      N.col(static_cast<Eigen::Index>(v) * W + u) = n;
    }
  return N;
}

// One residual of the full data at the truth: the direct pixel j that holds the tilted-view
// point's true surface point, its Jacobian, the variances of its two noise terms (a: the tilted
// view's, b: the direct sample's, both along m) and, with a noisy rendering, the two terms.
struct Residual {
  Eigen::Index j = 0;
  Eigen::Matrix<double, 1, 4> J;
  double a2 = 0.0, b2 = 0.0;
  double e_tilted = 0.0, e_direct = 0.0;
  bool via = false;
  // With estimated normals: the Jacobian and the full residual m_hat . (X_noisy - q_noisy)
  // against the noisy direct scan's window normal m_hat (the tilted scan's noise per the caller).
  Eigen::Matrix<double, 1, 4> J_hat;
  double e_hat_clean_tilted = 0.0, e_hat_noisy_tilted = 0.0;
  bool hat_ok = false;
};

std::vector<Residual> CollectResiduals(const datasets::SimulatedCalibration& sim,
                                       const datasets::SimulatedCalibration* noisy,
                                       int pca_half = 0) {
  std::vector<Residual> out;
  const datasets::CellConfig& cell = sim.cell;
  const datasets::SensorConfig& s = cell.sensor;
  const datasets::Scan& direct = sim.capture.scans.at(0);
  const int W = direct.width, H = direct.height;
  if (W * H != direct.points.cols() || H < 3) return out;  // needs the organised direct scan
  if (noisy && (noisy->capture.scans.size() != sim.capture.scans.size() ||
                noisy->capture.scans[0].points.cols() != direct.points.cols()))
    return out;
  const geometry::TiltUnitModel tilt = cell.tilt.True();
  const Mat4 T_base_direct = tilt.TBaseTilted(direct.tilt_rad);
  const Mat4 T_direct_base = InverseOrthogonal(T_base_direct);
  const Mat3 R_base_direct = T_base_direct.topLeftCorner<3, 3>();
  const Points3 normals = OrganisedNormals(direct, 0.01);
  const Points3 hat_normals =
      noisy && pca_half > 0 ? WindowPcaNormals(noisy->capture.scans[0], pca_half) : Points3();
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

  for (std::size_t k = 1; k < sim.capture.scans.size(); ++k) {
    const datasets::Scan& scan = sim.capture.scans[k];
    const datasets::ScanTruth& truth = sim.capture.truth[k];
    const double theta = scan.tilt_rad;
    const Mat4 H_S = tilt.TBaseTilted(theta);
    const Mat4 HH = H_m * H_S;
    const Points3* noisy_points = nullptr;
    if (noisy) {
      noisy_points = &noisy->capture.scans[k].points;
      if (noisy_points->cols() != scan.points.cols()) return {};
    }
    for (Eigen::Index i = 0; i < scan.points.cols(); ++i) {
      const Vec3 p = scan.points.col(i);
      if (!p.allFinite()) continue;
      const bool via = truth.via_mirror[i] != 0;
      if (via && truth.mirror_index[i] != 0) continue;
      const Mat4& T = via ? HH : H_S;
      const Vec3 X = Apply(T, p);
      const Eigen::Index j = direct_sample(X);
      if (j < 0) continue;
      const Vec3 m = R_base_direct * Vec3(normals.col(j));
      const Vec3 q_B = Apply(T_base_direct, Vec3(direct.points.col(j)));
      const double L = p.norm(), L_t = direct.points.col(j).norm();
      const double a = s.Sigma(L) * m.dot(T.topLeftCorner<3, 3>() * p / L);
      const double b = s.Sigma(L_t) * m.dot(q_B.normalized());
      if (!(a * a + b * b > 0.0)) continue;
      Residual res;
      res.j = j;
      res.a2 = a * a;
      res.b2 = b * b;
      res.via = via;
      if (via) {
        res.J = calib::PointToPlaneJacobian(plane, theta, r, p, m);
      } else {
        const Vec3 dX_dr(-std::sin(theta), 0.0, std::cos(theta) - 1.0);
        res.J.setZero();
        res.J(3) = m.dot(dX_dr);
      }
      if (noisy) {
        const Vec3 pn = noisy_points->col(i);
        const Vec3 qn = noisy->capture.scans[0].points.col(j);
        if (!pn.allFinite() || !qn.allFinite()) continue;
        // Residual m . (X_noisy - q_noisy) at the truth, split by source.
        res.e_tilted = m.dot(T.topLeftCorner<3, 3>() * (pn - p));
        res.e_direct = -m.dot(R_base_direct * (qn - Vec3(direct.points.col(j))));
        if (pca_half > 0 && hat_normals.col(j).allFinite()) {
          const Vec3 mh = R_base_direct * Vec3(hat_normals.col(j));
          const Vec3 qn_B = Apply(T_base_direct, qn);
          res.hat_ok = true;
          res.e_hat_clean_tilted = mh.dot(X - qn_B);
          res.e_hat_noisy_tilted = mh.dot(Apply(T, pn) - qn_B);
          if (via) {
            res.J_hat = calib::PointToPlaneJacobian(plane, theta, r, p, mh);
          } else {
            const Vec3 dX_dr(-std::sin(theta), 0.0, std::cos(theta) - 1.0);
            res.J_hat.setZero();
            res.J_hat(3) = mh.dot(dX_dr);
          }
        }
      }
      out.push_back(res);
    }
  }
  std::stable_sort(out.begin(), out.end(),
                   [](const Residual& x, const Residual& y) { return x.j < y.j; });
  return out;
}

BoundStd StdFromCovariance(const Eigen::Matrix4d& C) {
  BoundStd out;
  out.covariance = C;
  out.ok = C.allFinite();
  out.normal_std_rad = std::sqrt(C(0, 0) + C(1, 1));
  out.rotation_std_rad = 2.0 * out.normal_std_rad;
  out.offset_std_m = std::sqrt(C(2, 2));
  out.radius_std_m = std::sqrt(C(3, 3));
  return out;
}

bool Invert(const Eigen::Matrix4d& F, Eigen::Matrix4d* C) {
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix4d> es(F);
  const Eigen::Vector4d ev = es.eigenvalues();
  if (!(ev(0) > 1e-12 * ev(3))) return false;
  *C = es.eigenvectors() * ev.cwiseInverse().asDiagonal() * es.eigenvectors().transpose();
  return true;
}

// The oracle's one Gauss-Newton step from the truth over the residuals `res` (true association
// and normals): each residual's reflection and direct parts as chosen, or with estimated
// normals (pca_half > 0) the tilted residual against the noisy direct scan's planes. False when
// there is no residual or the normal equations are singular.
bool OracleStep(const std::vector<Residual>& res, bool direct_noise, bool reflection_noise,
                int pca_half, Eigen::Vector4d* delta) {
  Eigen::Matrix4d A = Eigen::Matrix4d::Zero();
  Eigen::Vector4d b = Eigen::Vector4d::Zero();
  for (const Residual& e : res) {
    if (pca_half > 0) {
      // Estimated normals: the direct scan is the noisy one (its noise is in m_hat and q).
      if (!e.hat_ok) continue;
      const double r = reflection_noise ? e.e_hat_noisy_tilted : e.e_hat_clean_tilted;
      A.noalias() += e.J_hat.transpose() * e.J_hat;
      b.noalias() += r * e.J_hat.transpose();
      continue;
    }
    const double r = (reflection_noise ? e.e_tilted : 0.0) + (direct_noise ? e.e_direct : 0.0);
    A.noalias() += e.J.transpose() * e.J;
    b.noalias() += r * e.J.transpose();
  }
  Eigen::Matrix4d A_inv;
  if (res.empty() || !Invert(A, &A_inv)) return false;
  *delta = -A_inv * b;
  return true;
}

}  // namespace

InformationBound ComputeInformationBound(const datasets::SimulatedCalibration& sim) {
  InformationBound out;
  const std::vector<Residual> res = CollectResiduals(sim, nullptr);
  Eigen::Matrix4d F_independent = Eigen::Matrix4d::Zero(), F = Eigen::Matrix4d::Zero();
  Eigen::Matrix4d A = Eigen::Matrix4d::Zero(), M = Eigen::Matrix4d::Zero();
  Eigen::Matrix4d M_direct = Eigen::Matrix4d::Zero(), M_reflection = Eigen::Matrix4d::Zero();
  Eigen::Matrix4d F_known = Eigen::Matrix4d::Zero();
  double weighted_k = 0.0;
  for (std::size_t begin = 0; begin < res.size();) {
    std::size_t end = begin;
    Eigen::Matrix<double, 1, 4> g = Eigen::Matrix<double, 1, 4>::Zero();
    Eigen::Matrix<double, 1, 4> G = Eigen::Matrix<double, 1, 4>::Zero();
    double w_sum = 0.0;
    const double b2 = res[begin].b2;  // one direct sample: the same for every residual of j
    for (; end < res.size() && res[end].j == res[begin].j; ++end) {
      const Residual& e = res[end];
      F_independent.noalias() += e.J.transpose() * e.J / (e.a2 + e.b2);
      F.noalias() += e.J.transpose() * e.J / e.a2;
      g += e.J / e.a2;
      w_sum += 1.0 / e.a2;
      A.noalias() += e.J.transpose() * e.J;
      M_reflection.noalias() += e.a2 * e.J.transpose() * e.J;
      F_known.noalias() += e.J.transpose() * e.J / e.a2;
      G += e.J;
      ++(e.via ? out.virtual_points : out.tilted_direct_points);
    }
    F.noalias() -= g.transpose() * g / (1.0 / b2 + w_sum);
    M_direct.noalias() += b2 * G.transpose() * G;
    const double k = static_cast<double>(end - begin);
    weighted_k += k * k;
    ++out.direct_pixels;
    begin = end;
  }
  if (!res.empty()) out.mean_points_per_pixel = weighted_k / static_cast<double>(res.size());
  out.information = F;
  Eigen::Matrix4d C;
  if (Invert(F_independent, &C)) out.independent = StdFromCovariance(C);
  Eigen::Matrix4d A_inv;
  M = M_direct + M_reflection;
  if (Invert(A, &A_inv)) {
    out.oracle_predicted = StdFromCovariance(A_inv * M * A_inv);
    out.oracle_predicted_direct = StdFromCovariance(A_inv * M_direct * A_inv);
    out.oracle_predicted_reflection = StdFromCovariance(A_inv * M_reflection * A_inv);
  }
  if (Invert(F_known, &C)) out.known_surface = StdFromCovariance(C);
  if (!Invert(F, &C)) return out;
  const BoundStd b = StdFromCovariance(C);
  out.ok = b.ok;
  out.normal_std_rad = b.normal_std_rad;
  out.rotation_std_rad = b.rotation_std_rad;
  out.offset_std_m = b.offset_std_m;
  out.radius_std_m = b.radius_std_m;
  return out;
}

OracleError ComputeOracleError(const datasets::SimulatedCalibration& noise_free,
                               const datasets::SimulatedCalibration& noisy, bool direct_noise,
                               bool reflection_noise, int pca_half) {
  OracleError out;
  const std::vector<Residual> res = CollectResiduals(noise_free, &noisy, pca_half);
  if (!OracleStep(res, direct_noise, reflection_noise, pca_half, &out.delta)) return out;
  out.rotation_error_rad = 2.0 * out.delta.head<2>().norm();
  out.ok = out.delta.allFinite();
  return out;
}

FusionCheck ComputeFusionCheck(const datasets::SimulatedCalibration& truth,
                               const datasets::SimulatedCalibration& sensed,
                               const geometry::Plane& estimate, double estimate_radius_m) {
  FusionCheck out;
  const std::vector<Residual> res = CollectResiduals(truth, &sensed);
  Eigen::Vector4d x_eff;  // the oracle step from the truth, both scans as sensed
  if (!OracleStep(res, true, true, 0, &x_eff)) return out;
  const geometry::Plane front = truth.true_plane.Canonical();
  out.effective_plane = geometry::PlanePlus(front, x_eff.head<3>()).Canonical();
  out.effective_radius_m = truth.true_radius_m + x_eff(3);
  Eigen::Vector4d x_est;
  x_est.head<3>() = geometry::PlaneMinus(estimate.Canonical(), front);
  x_est(3) = estimate_radius_m - truth.true_radius_m;
  double s[6] = {0, 0, 0, 0, 0, 0};
  for (const Residual& e : res) {
    if (!e.via) continue;
    const double direct = e.e_tilted + e.e_direct, world = e.e_tilted;
    const double je = e.J.dot(x_est), jf = e.J.dot(x_eff);
    s[0] += direct * direct, s[1] += (direct + je) * (direct + je), s[2] += (direct + jf) * (direct + jf);
    s[3] += world * world, s[4] += (world + je) * (world + je), s[5] += (world + jf) * (world + jf);
    ++out.virtual_points;
  }
  if (out.virtual_points == 0) return out;
  for (double& v : s) v = std::sqrt(v / out.virtual_points);
  out.rms_vs_direct_true_m = s[0], out.rms_vs_direct_estimate_m = s[1], out.rms_vs_direct_effective_m = s[2];
  out.rms_vs_world_true_m = s[3], out.rms_vs_world_estimate_m = s[4], out.rms_vs_world_effective_m = s[5];
  out.ok = x_eff.allFinite();
  return out;
}

}  // namespace mirrorcal::bench
