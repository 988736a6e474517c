// The model check after stage 7 (model_misfit.hpp, ModelMisfit in calibrate.hpp).
//
// The estimator's model: a flat first-surface mirror (n, d), ranges read exactly, the paper's
// tilt unit (axis parallel to y through z_B = -r, commanded = physical angle). Each effect a
// real cell adds (docs/cell.md, "simulation") enters as one more unknown t with the column
// g = de/dt of the pair residuals at t = 0, the effect linearised. The final dense pairs are
// solved once more, Gauss-Newton from the final state with the k base unknowns and all the
// terms free:
//   [J G]^T W [J G] (dx, dt) = -[J G]^T W e,
// and the terms get stage 7's cluster-robust sandwich. At the base model's optimum J^T W e = 0,
// so dt is what of e the columns G explain beyond J: zero within its std when the model fits.
//
// Notation (frame B): v the point in S(theta), Y = H_S v, L the linear part of the map to B
// (R_m R_S for a virtual point, R_m = I - 2 n n^T; R_S for one seen directly), q the paired
// direct point and m its tangent plane's normal; e = m . (X - q).
//  - range bias b (every range reads b more, both views): v -> v + b v/|v|, q -> q + b q/|q|:
//      g = m . L v/|v| - m . q/|q|
//  - range scale s: v -> (1 + s) v, q -> (1 + s) q: de/ds = m . L v - m . q, which holds the
//    pair's own noise (e = m . (L v + t) - m . q, t the translation of the map): regressed on
//    it, e would explain itself. On the surface (m . (L v + t) = m . q) it is
//      g = -m . t,
//    the scalings about the two optical centres (B's origin and t, the virtual one) disagree by
//    the distance between them along m; that column carries no noise.
//  - the tilt axis turned about x (alpha) or z (beta) from (0, -1, 0) (TiltConfig::True's
//    convention): g = m . R_m dH_S/dalpha [v; 1], by central differences of
//    geometry::TiltUnitModel::TBaseTilted (R_m = I for a point seen directly)
//  - an encoder zero offset delta (every scan, the direct one too, at theta + delta):
//      g = m . R_m dH_S/dtheta(theta) [v; 1] - m . dH_S/dtheta(0) [q; 1]
//  - a bowed mirror, the simulator's profile (datasets/src/simulator.cpp): the surface is the
//    plane moved along n by sigma (1 - b^2 / hh^2) (height) or sigma (1 - a^2 / hw^2) (width),
//    (a, b) the ray's hit h on the plane along (u, v) from the nominal centre. A virtual image
//    is the reflection about the local tangent plane, normal n + sigma eps' (eps' = 2 b / hh^2 v
//    or 2 a / hw^2 u) through h + sigma s' n (s' = 1 - b^2 / hh^2 or 1 - a^2 / hw^2); to first
//    order in sigma the model's flat reflection is off by
//      g = 2 m . ((eps' . (Y - h) - s') n + (n . Y + d) eps')
//  - a second-surface mirror, glass of thickness t in front of the layer (the simulator's
//    ReflectAtMirror): the ray d (unit, from the optical centre to Y) enters at h, leaves
//    2 t tan(theta_t) further along the glass, parallel to d' = R_m d, and its range reads
//    2 n_g t / cos(theta_t) more; the model reflects the reading about the front face:
//      g = m . ((2 n_g / cos_t) d' - (2 eta / cos_t) (d + cos_i n)),  eta = 1 / n_phase
// Constant parts of these columns (a bow's or the glass's offset at normal incidence) lie in
// the span of J and are absorbed by d; only the structure beyond J is tested.
#include "model_misfit.hpp"

#include <Eigen/Cholesky>
#include <array>
#include <cmath>

#include "mirrorcal/geometry/manifold.hpp"
#include "mirrorcal/geometry/tilt.hpp"

namespace mirrorcal::calib::internal {
namespace {

constexpr int kTerms = 8;
constexpr int kMaxColumns = 4 + kTerms;
using Row = Eigen::Matrix<double, 1, kMaxColumns>;
using Square = Eigen::Matrix<double, kMaxColumns, kMaxColumns>;
using Column = Eigen::Matrix<double, kMaxColumns, 1>;

struct TermInfo {
  const char* name;
  const char* unit;
  double to_unit;  // value in SI (m, 1, rad) times this
};
constexpr std::array<TermInfo, kTerms> kInfo = {{
    {"range_bias", "mm", 1e3},
    {"range_scale", "ppm", 1e6},
    {"tilt_axis_x", "deg", kRadToDeg},
    {"tilt_axis_z", "deg", kRadToDeg},
    {"encoder_offset", "deg", kRadToDeg},
    {"mirror_bow_height", "mm", 1e3},
    {"mirror_bow_width", "mm", 1e3},
    {"mirror_glass", "mm", 1e3},
}};

// Per scan: d[T]/d(alpha), d[T]/d(beta), d[T]/d(theta) of T_base_tilted and the optical centre.
struct ScanTerms {
  Mat4 dT_alpha, dT_beta, dT_theta;
  Vec3 centre;
};

Mat4 AxisTurned(double theta, double r, double alpha, double beta) {
  geometry::TiltUnitModel unit = geometry::TiltUnitModel::Paper(r);
  unit.axis_direction = (Eigen::AngleAxisd(beta, Vec3::UnitZ()) *
                         Eigen::AngleAxisd(alpha, Vec3::UnitX())) *
                        (-Vec3::UnitY());
  return unit.TBaseTilted(theta);
}

}  // namespace

ModelMisfit CheckModelMisfit(const Scene& scene, const CalibrationProblem& problem,
                             const Model& model, const std::vector<std::vector<DensePair>>& pairs,
                             const DenseTarget& target, int k, double huber_m,
                             const CalibrationOptions& o) {
  ModelMisfit out;
  const MisfitOptions& mo = o.misfit;
  const int columns = k + kTerms;
  const Points3& D = target.index.points();
  const Vec3& n = model.plane.n;
  const double d = model.plane.d;
  const Mat3 R_m = Mat3::Identity() - 2.0 * n * n.transpose();
  const geometry::MirrorRectangle& rect = problem.nominal_mirror;
  const Vec3 u_axis = rect.u, v_axis = rect.v();
  const double hw2 = rect.half_width * rect.half_width, hh2 = rect.half_height * rect.half_height;
  const double eta = 1.0 / mo.glass_refractive_index, n_g = mo.glass_group_index;
  const Mat4 dT_theta0 = geometry::TiltTransformDerivativeTheta(0.0, model.r);

  std::vector<ScanTerms> st(scene.scans.size());
  constexpr double h = 1e-6;
  for (std::size_t s = 0; s < scene.scans.size(); ++s) {
    const double th = scene.scans[s].tilt_rad;
    st[s].dT_alpha = (AxisTurned(th, model.r, h, 0.0) - AxisTurned(th, model.r, -h, 0.0)) / (2 * h);
    st[s].dT_beta = (AxisTurned(th, model.r, 0.0, h) - AxisTurned(th, model.r, 0.0, -h)) / (2 * h);
    st[s].dT_theta = geometry::TiltTransformDerivativeTheta(th, model.r);
    st[s].centre = model.scans[s].H_S.topRightCorner<3, 1>();
  }

  // One row [J G] and the residual of a pair.
  auto row = [&](const DensePair& p, Row* out_row) {
    Eigen::Matrix<double, 1, 4> J;
    const double e = Evaluate(model, p, &J);
    Row& g = *out_row;
    g.setZero();
    g.head(k) = J.head(k);
    const ScanModel& sm = model.scans[p.scan];
    const ScanTerms& t = st[p.scan];
    const Vec3 v = p.v.cast<double>(), m = p.m.cast<double>(), q = D.col(p.target);
    const Eigen::Vector4d vh(v.x(), v.y(), v.z(), 1.0), qh(q.x(), q.y(), q.z(), 1.0);
    const Mat3 R_S = sm.H_S.topLeftCorner<3, 3>();
    const Mat3 L = p.via ? Mat3(R_m * R_S) : R_S;
    const Mat3 M = p.via ? R_m : Mat3::Identity();
    const double vn = v.norm(), qn = q.norm();
    g(k + 0) = m.dot(L * v) / vn - m.dot(q) / qn;
    g(k + 1) = -m.dot(Vec3((p.via ? sm.HH : sm.H_S).topRightCorner<3, 1>()));
    g(k + 2) = m.dot(M * (t.dT_alpha * vh).head<3>());
    g(k + 3) = m.dot(M * (t.dT_beta * vh).head<3>());
    g(k + 4) = m.dot(M * (t.dT_theta * vh).head<3>()) - m.dot((dT_theta0 * qh).head<3>());
    if (p.via) {
      const Vec3 Y = Apply(sm.H_S, v);
      Vec3 ray = Y - t.centre;
      ray.normalize();
      const double nd = n.dot(ray);
      if (std::abs(nd) > 1e-9) {
        const Vec3 hit = t.centre - ((n.dot(t.centre) + d) / nd) * ray;
        const double a = (hit - rect.center).dot(u_axis), b = (hit - rect.center).dot(v_axis);
        const double sd = n.dot(Y) + d;
        const Vec3 eps_h = (2.0 * b / hh2) * v_axis, eps_w = (2.0 * a / hw2) * u_axis;
        g(k + 5) = 2.0 * m.dot((eps_h.dot(Y - hit) - (1.0 - b * b / hh2)) * n + sd * eps_h);
        g(k + 6) = 2.0 * m.dot((eps_w.dot(Y - hit) - (1.0 - a * a / hw2)) * n + sd * eps_w);
        // Glass: n facing the incoming ray.
        const Vec3 nf = nd < 0.0 ? n : Vec3(-n);
        const double cos_i = -nf.dot(ray);
        const double cos_t = std::sqrt(std::max(0.0, 1.0 - eta * eta * (1.0 - cos_i * cos_i)));
        if (cos_t > 1e-6) {
          const Vec3 reflected = ray - 2.0 * ray.dot(n) * n;
          g(k + 7) = m.dot((2.0 * n_g / cos_t) * reflected - (2.0 * eta / cos_t) * (ray + cos_i * nf));
        }
      }
    }
    return e;
  };

  // Normal equations of the augmented model (columns scaled to unit diagonal for conditioning).
  Square A = Square::Zero();
  Column b = Column::Zero();
  Row g;
  std::size_t n_pairs = 0;
  for (const auto& task : pairs)
    for (const DensePair& p : task) {
      const double e = row(p, &g);
      const double w = HuberWeight(e, huber_m);
      A.noalias() += w * g.transpose() * g;
      b.noalias() += (w * e) * g.transpose();
      ++n_pairs;
    }
  if (n_pairs < static_cast<std::size_t>(4 * columns)) return out;
  // Terms without any support in these pairs (no virtual pair: no bow or glass) are left out.
  std::vector<int> used;
  for (int c = 0; c < columns; ++c)
    if (A(c, c) > 0.0) used.push_back(c);
  const int nu = static_cast<int>(used.size());
  auto solve_with = [&](const std::vector<int>& cols, Eigen::VectorXd* x, Eigen::MatrixXd* bread) {
    const int nc = static_cast<int>(cols.size());
    Eigen::MatrixXd As(nc, nc);
    Eigen::VectorXd bs(nc), scale(nc);
    for (int i = 0; i < nc; ++i) scale(i) = 1.0 / std::sqrt(A(cols[i], cols[i]));
    for (int i = 0; i < nc; ++i) {
      bs(i) = b(cols[i]) * scale(i);
      for (int j = 0; j < nc; ++j) As(i, j) = A(cols[i], cols[j]) * scale(i) * scale(j);
    }
    As.diagonal().array() += 1e-12;
    const Eigen::LDLT<Eigen::MatrixXd> ldlt(As);
    if (ldlt.info() != Eigen::Success || !ldlt.isPositive()) return false;
    *x = (-ldlt.solve(bs)).cwiseProduct(scale);
    if (bread) {
      *bread = ldlt.solve(Eigen::MatrixXd::Identity(nc, nc));
      *bread = scale.asDiagonal() * (*bread) * scale.asDiagonal();
    }
    return x->allFinite();
  };
  Eigen::VectorXd x;
  Eigen::MatrixXd bread;
  if (!solve_with(used, &x, &bread)) return out;

  // Sandwich, clusters = tiles of the direct image, residuals under the augmented solution.
  Column x_full = Column::Zero();
  for (int i = 0; i < nu; ++i) x_full(used[i]) = x(i);
  std::vector<Column> tile_score;
  for (const auto& task : pairs)
    for (const DensePair& p : task) {
      const double e0 = row(p, &g);
      const double w = HuberWeight(e0, huber_m);
      const double e = e0 + g.dot(x_full.transpose());
      const int tile = target.index.Tile(p.target, o.dense.cluster_tile_bins);
      if (tile >= static_cast<int>(tile_score.size()))
        tile_score.resize(static_cast<std::size_t>(tile) + 1, Column::Zero());
      tile_score[tile].noalias() += (w * e) * g.transpose();
    }
  Eigen::MatrixXd meat = Eigen::MatrixXd::Zero(nu, nu);
  for (const Column& full : tile_score) {
    Eigen::VectorXd sc(nu);
    for (int i = 0; i < nu; ++i) sc(i) = full(used[i]);
    meat.noalias() += sc * sc.transpose();
  }
  const Eigen::MatrixXd V = bread * meat * bread;

  std::vector<int> flagged_cols;
  for (int i = 0; i < nu; ++i) {
    const int c = used[i];
    if (c < k) continue;
    const TermInfo& info = kInfo[c - k];
    MisfitTerm term;
    term.name = info.name;
    term.unit = info.unit;
    term.value = x(i) * info.to_unit;
    term.std = std::sqrt(std::max(0.0, V(i, i))) * info.to_unit;
    const double z = std::abs(term.z());
    if (z > out.max_abs_z) {
      out.max_abs_z = z;
      out.worst = term.name;
    }
    if (z > mo.z_limit) flagged_cols.push_back(c);
    out.terms.push_back(term);
  }
  out.significant = !flagged_cols.empty();
  if (out.significant) {
    std::vector<int> cols;
    for (int c = 0; c < k; ++c) cols.push_back(c);
    cols.insert(cols.end(), flagged_cols.begin(), flagged_cols.end());
    Eigen::VectorXd xf;
    if (solve_with(cols, &xf, nullptr)) {
      out.normal_shift_rad = xf.head<2>().norm();
      out.offset_shift_m = xf(2);
    }
  }
  out.computed = true;
  return out;
}

}  // namespace mirrorcal::calib::internal
