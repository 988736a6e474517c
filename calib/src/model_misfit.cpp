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
//
// The verdict is a test of significance AND size (docs/accuracy.md, "Model misfit"): a
// statistic flags a misfit when |z| > z_limit against its jackknife std and the calibration
// shift it implies (MisfitTerm::shift_*, below at the statistics) exceeds the minimum effect,
// half the accuracy targets (MisfitOptions::min_*). Significance alone flags noise-free
// captures (the std shrinks with the noise, the estimator's discretisation structure does not:
// shifts of 1e-5 deg / 0.004 mm at z 10) and 0.2 mm range biases with noise (z 6-7, shifts
// < 0.1 mm); neither moves the calibration by anything that matters.
#include "model_misfit.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <array>
#include <chrono>
#include <functional>
#include <sstream>
#include <cmath>

#include "mirrorcal/geometry/manifold.hpp"
#include "mirrorcal/geometry/metrics.hpp"
#include "mirrorcal/geometry/parallel.hpp"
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

// The family a statistic belongs to, as MisfitOptions::tested names it.
std::string TestedFamily(const std::string& name) {
  if (name.rfind("tilts_", 0) == 0) return "tilts";
  if (name.rfind("surfaces_", 0) == 0) return "surfaces";
  return name;
}

Mat4 AxisTurned(double theta, double r, double alpha, double beta) {
  geometry::TiltUnitModel unit = geometry::TiltUnitModel::Paper(r);
  unit.axis_direction = (Eigen::AngleAxisd(beta, Vec3::UnitZ()) *
                         Eigen::AngleAxisd(alpha, Vec3::UnitX())) *
                        (-Vec3::UnitY());
  return unit.TBaseTilted(theta);
}

// (iii) The direct scan's floor against the cell's: the turn about y_B of the floor plane
// fitted to the direct points within 1 cm of the floor (after a 5 cm pass), as
// EstimateEncoderOffset measures it (calibrate.cpp). An encoder zero offset turns the direct
// scan, and every tilt, by delta about the tilt axis while the model takes commanded for
// physical: the floor then leans by delta about y. Jackknife over `blocks` runs of consecutive
// points (rows of an organised scan). Not computed when the floor normal is nearly y_B.
bool FloorTiltAboutY(const CalibrationProblem& problem, int blocks, int threads,
                     MisfitTerm* term) {
  const Vec3& nb = problem.floor_normal_base;
  if (std::hypot(nb.x(), nb.z()) < 0.1) return false;
  const Points3& D = problem.direct_points_base;
  struct Moments {
    double n = 0.0;
    Vec3 s1 = Vec3::Zero();
    Mat3 s2 = Mat3::Zero();
    void Add(const Vec3& p) { n += 1.0, s1 += p, s2 += p * p.transpose(); }
  };
  auto fit = [](const Moments& m, Vec3* normal, Vec3* mean) {
    if (m.n < 100.0) return false;
    *mean = m.s1 / m.n;
    const Mat3 C = m.s2 / m.n - *mean * mean->transpose();
    const Eigen::SelfAdjointEigenSolver<Mat3> eig(C);
    *normal = eig.eigenvectors().col(0);
    return true;
  };
  // Which points each pass takes is decided on the threads (a test per point of the full scan);
  // the sums run in point order, the whole scan's and the blocks' side by side, so they are
  // the same for any thread count.
  const Eigen::Index n_points = D.cols();
  std::vector<unsigned char> take(static_cast<std::size_t>(n_points));
  constexpr Eigen::Index kTask = 65536;
  const int n_tasks = static_cast<int>((n_points + kTask - 1) / kTask);
  auto select = [&](auto&& keep) {
    ParallelTasks(n_tasks, threads, [&](int t) {
      const Eigen::Index end = std::min(n_points, (t + 1) * kTask);
      for (Eigen::Index i = t * kTask; i < end; ++i)
        take[static_cast<std::size_t>(i)] = D.col(i).allFinite() && keep(D.col(i));
    });
  };
  select([&](const auto& p) { return std::abs(problem.HeightAboveFloor(p)) < 0.05; });
  Moments all;
  for (Eigen::Index i = 0; i < n_points; ++i)
    if (take[static_cast<std::size_t>(i)]) all.Add(D.col(i));
  Vec3 n0, m0;
  if (!fit(all, &n0, &m0)) return false;
  std::vector<Moments> block(blocks);
  const Eigen::Index per = std::max<Eigen::Index>(1, (n_points + blocks - 1) / blocks);
  Moments total;
  select([&](const auto& p) { return std::abs(n0.dot(p - m0)) < 0.01; });
  // Task 0 the whole scan's sums; task b + 1 block b's (its run of points).
  ParallelTasks(blocks + 1, threads, [&](int t) {
    if (t == 0) {
      for (Eigen::Index i = 0; i < n_points; ++i)
        if (take[static_cast<std::size_t>(i)]) total.Add(D.col(i));
      return;
    }
    const int b = t - 1;
    const Eigen::Index end = b == blocks - 1 ? n_points : std::min(n_points, (b + 1) * per);
    for (Eigen::Index i = b * per; i < end; ++i)
      if (take[static_cast<std::size_t>(i)]) block[b].Add(D.col(i));
  });
  const double ref = std::atan2(-nb.x(), -nb.z());
  auto angle = [&](const Moments& m, double* a) {
    Vec3 n, mean;
    if (!fit(m, &n, &mean)) return false;
    if (n.dot(nb) < 0.0) n = -n;
    *a = std::atan2(-n.x(), -n.z()) - ref;
    return true;
  };
  double full = 0.0;
  if (!angle(total, &full)) return false;
  std::vector<double> jack;
  for (const Moments& b : block) {
    if (b.n == 0.0) continue;
    Moments leave = total;
    leave.n -= b.n, leave.s1 -= b.s1, leave.s2 -= b.s2;
    double a = 0.0;
    if (angle(leave, &a)) jack.push_back(a);
  }
  if (jack.size() < 2) return false;
  double mean = 0.0, ss = 0.0;
  for (double a : jack) mean += a;
  mean /= jack.size();
  for (double a : jack) ss += (a - mean) * (a - mean);
  const double J = static_cast<double>(jack.size());
  term->name = "floor_tilt_about_y";
  term->unit = "deg";
  term->value = full * kRadToDeg;
  term->std = std::sqrt((J - 1.0) / J * ss) * kRadToDeg;
  return true;
}

}  // namespace

ModelMisfit CheckModelMisfit(const Scene& scene, const CalibrationProblem& problem,
                             const Model& model, const std::vector<std::vector<DensePair>>& pairs,
                             const DenseTarget& target, int k, double huber_m,
                             const CalibrationOptions& o) {
  const auto t0 = std::chrono::steady_clock::now();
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

  // Normal equations per (scan, group): the groups are tiles of the direct image
  // (MisfitOptions::tile_bins), the unit the jackknife deletes. Groups and scan slots are
  // assigned in pair order first (cheap); then the rows, the expensive part, are accumulated in
  // parallel over groups, each group's pairs in pair order, so every sum is the same for any
  // number of threads.
  std::vector<int> scan_slot(scene.scans.size(), -1);
  std::vector<int> scans;  // scene.scans indices that hold pairs
  // Per tile (index tile + 1: Tile returns -1 for a point outside the image), its group in order
  // of first appearance, -1 before; the tiles of the pairs are looked up on the threads first.
  std::vector<int> group_of_tile;
  int n_groups = 0;
  struct Block {
    Square A = Square::Zero();
    Column b = Column::Zero();
  };
  struct Ref {
    int task, index, group;
  };
  std::vector<Ref> refs;
  std::size_t n_pairs = 0;
  for (const auto& task : pairs) n_pairs += task.size();
  refs.reserve(n_pairs);
  std::vector<std::vector<int>> tile_of(pairs.size());
  ParallelTasks(static_cast<int>(pairs.size()), o.threads, [&](int ti) {
    tile_of[ti].resize(pairs[ti].size());
    for (std::size_t pi = 0; pi < pairs[ti].size(); ++pi)
      tile_of[ti][pi] = target.index.Tile(pairs[ti][pi].target, mo.tile_bins) + 1;
  });
  for (std::size_t ti = 0; ti < pairs.size(); ++ti)
    for (std::size_t pi = 0; pi < pairs[ti].size(); ++pi) {
      const DensePair& p = pairs[ti][pi];
      if (scan_slot[p.scan] < 0) {
        scan_slot[p.scan] = static_cast<int>(scans.size());
        scans.push_back(p.scan);
      }
      const std::size_t tile = static_cast<std::size_t>(tile_of[ti][pi]);
      if (tile >= group_of_tile.size()) group_of_tile.resize(tile + 1, -1);
      if (group_of_tile[tile] < 0) group_of_tile[tile] = n_groups++;
      refs.push_back({static_cast<int>(ti), static_cast<int>(pi), group_of_tile[tile]});
    }
  // Pairs by group, stably (pair order within a group): a counting sort.
  std::vector<int> group_start(n_groups + 1, 0);
  for (const Ref& r : refs) ++group_start[r.group + 1];
  for (int gi = 0; gi < n_groups; ++gi) group_start[gi + 1] += group_start[gi];
  std::vector<int> order(refs.size());
  {
    std::vector<int> fill(group_start.begin(), group_start.end() - 1);
    for (std::size_t i = 0; i < refs.size(); ++i) order[fill[refs[i].group]++] = static_cast<int>(i);
  }
  // [group][slot]: slots 0..S-1 the scans; S and S + 1 the surfaces' split (below), every
  // scan's pairs on the floor and off it, the tilted views' direct pairs (which pin r) in both.
  const int n_slots = static_cast<int>(scans.size());
  std::vector<std::vector<Block>> blocks(n_groups, std::vector<Block>(n_slots + 2));
  // One task per group, handed out as threads come free (a tile holds from a few pairs to thousands).
  ParallelTasks(n_groups, o.threads, [&](int gi) {
    Row g;
    for (int i = group_start[gi]; i < group_start[gi + 1]; ++i) {
      const Ref& r = refs[order[i]];
      const DensePair& p = pairs[r.task][r.index];
      const double e = row(p, &g);
      const double w = HuberWeight(e, huber_m);
      const Square A = w * g.transpose() * g;
      const Column b = (w * e) * g.transpose();
      Block& blk = blocks[gi][scan_slot[p.scan]];
      blk.A += A, blk.b += b;
      const bool on_floor =
          std::abs(problem.HeightAboveFloor(D.col(p.target))) < mo.floor_band_m;
      for (int c = 0; c < 2; ++c)
        if (!p.via || on_floor == (c == 0)) {
          Block& split = blocks[gi][n_slots + c];
          split.A += A, split.b += b;
        }
    }
  });
  const int G = n_groups;
  const int S = static_cast<int>(scans.size());
  if (n_pairs < static_cast<std::size_t>(4 * columns) || G < mo.min_groups) return out;
  std::vector<Block> total(S + 2);  // per slot, over every group
  for (const auto& gr : blocks)
    for (int s = 0; s < S + 2; ++s) total[s].A += gr[s].A, total[s].b += gr[s].b;

  // Least squares in the columns `cols` of the normal equations (A, b), columns scaled to unit
  // diagonal for conditioning: the Gauss-Newton step from the final state.
  auto solve = [](const Square& A, const Column& b, const std::vector<int>& cols,
                  Eigen::VectorXd* x) {
    const int nc = static_cast<int>(cols.size());
    Eigen::MatrixXd As(nc, nc);
    Eigen::VectorXd bs(nc), scale(nc);
    for (int i = 0; i < nc; ++i) {
      if (!(A(cols[i], cols[i]) > 0.0)) return false;
      scale(i) = 1.0 / std::sqrt(A(cols[i], cols[i]));
    }
    for (int i = 0; i < nc; ++i) {
      bs(i) = b(cols[i]) * scale(i);
      for (int j = 0; j < nc; ++j) As(i, j) = A(cols[i], cols[j]) * scale(i) * scale(j);
    }
    const Eigen::LDLT<Eigen::MatrixXd> ldlt(As);
    if (ldlt.info() != Eigen::Success || !ldlt.isPositive()) return false;
    if (ldlt.vectorD().minCoeff() < 1e-10 * ldlt.vectorD().maxCoeff()) return false;
    *x = (-ldlt.solve(bs)).cwiseProduct(scale);
    return x->allFinite();
  };

  // A statistic: a function of the per-scan normal equations. Its value on all the pairs, its
  // delete-one-group jackknife std: var = (G - 1) / G sum_g (f_(-g) - mean f_(-g))^2 (Efron &
  // Stein 1981; with tiles as groups it holds for residuals correlated within a tile, which the
  // per-pair sandwich does not).
  //
  // Each statistic also gives its shift: the change of the base unknowns (dn1, dn2, dd[, dr])
  // the departure it measures implies at its estimated size, to first order. For one effect t
  // freed with the base: dx_t = (the base part of the joint step) - (the base-only step), the
  // omitted-variable bias -A_bb^-1 A_bt t_hat of the unmodelled term; for the tilts' refits
  // half the difference of the two scans' planes (the worse of the two is at least that far
  // from the truth, whatever the truth). The verdict needs the statistic significant AND its
  // shift beyond the minimum effect (MisfitOptions::min_*, Matters below).
  using Shift = Eigen::Vector4d;
  struct Stat {
    std::string name, unit;
    double to_unit;
    std::function<bool(const std::vector<Block>&, double*, Shift*)> f;
  };
  std::vector<Stat> stats;
  std::vector<int> base(k);
  for (int c = 0; c < k; ++c) base[c] = c;
  // (i) One effect at a time: the term's size with the mirror and r free.
  for (int t = 0; t < kTerms; ++t) {
    const int c = k + t;
    std::vector<int> cols = base;
    cols.push_back(c);
    stats.push_back({kInfo[t].name, kInfo[t].unit, kInfo[t].to_unit,
                     [=](const std::vector<Block>& bl, double* v, Shift* shift) {
                       Square A = Square::Zero();
                       Column b = Column::Zero();
                       for (int s = 0; s < S; ++s) A += bl[s].A, b += bl[s].b;
                       Eigen::VectorXd sol;
                       if (!solve(A, b, cols, &sol)) return false;
                       *v = sol(k);
                       if (shift) {
                         Eigen::VectorXd x0;
                         if (!solve(A, b, base, &x0)) return false;
                         shift->setZero();
                         shift->head(k) = sol.head(k) - x0;
                       }
                       return true;
                     }});
  }
  // (ii) The tilts' disagreement: each reflection scan's pairs alone refit (n, d[, r]); the
  // difference of scan s's refit from the first scan's, per component (the normal's two tangent
  // components at the final n, in rad; d, r in m). One capture's tilts share the mirror and
  // the tilt unit: a model that fits gives them one plane within the noise.
  for (int s = 1; s < S; ++s)
    for (int c = 0; c < k; ++c) {
      static const char* const kComp[] = {"normal_a", "normal_b", "offset", "radius"};
      static const char* const kUnit[] = {"deg", "deg", "mm", "mm"};
      static const double kTo[] = {kRadToDeg, kRadToDeg, 1e3, 1e3};
      std::ostringstream name;
      name << "tilts_" << scans[0] << "_" << scans[s] << "_" << kComp[c];
      stats.push_back({name.str(), kUnit[c], kTo[c],
                       [=](const std::vector<Block>& bl, double* v, Shift* shift) {
                         Eigen::VectorXd x0, xs;
                         if (!solve(bl[0].A, bl[0].b, base, &x0) ||
                             !solve(bl[s].A, bl[s].b, base, &xs))
                           return false;
                         *v = xs(c) - x0(c);
                         if (shift) {
                           shift->setZero();
                           shift->head(k) = 0.5 * (xs - x0);
                         }
                         return true;
                       }});
    }

  // (iii) The surfaces' disagreement: the virtual points on the floor alone (with the tilted
  // views' direct pairs, which pin r) refit (n, d[, r]), and those off the floor (the robot,
  // the boxes) alone; the structure's minus the floor's. A model that fits gives both one
  // plane. A floor seen in a near-vertical mirror pins d only through the normal's vertical
  // component (the reflected floor rises by 2 dd n_z, n_z ~ 0.06): a departure that moves the
  // virtual floor by a millimetre vertically moves d by ~10 mm, and the floor's ~95 % of the
  // pairs carry the estimate there, while the structure, whose faces see d along their own
  // normals, disagrees (docs/accuracy.md, "The glass, traced"). Shift: half the difference,
  // as the tilts'.
  for (int c = 0; c < 3; ++c) {
    static const char* const kComp[] = {"normal_a", "normal_b", "offset"};
    static const char* const kUnit[] = {"deg", "deg", "mm"};
    static const double kTo[] = {kRadToDeg, kRadToDeg, 1e3};
    stats.push_back({std::string("surfaces_") + kComp[c], kUnit[c], kTo[c],
                     [=](const std::vector<Block>& bl, double* v, Shift* shift) {
                       Eigen::VectorXd xf, xs;
                       if (!solve(bl[S].A, bl[S].b, base, &xf) ||
                           !solve(bl[S + 1].A, bl[S + 1].b, base, &xs))
                         return false;
                       *v = xs(c) - xf(c);
                       if (shift) {
                         shift->setZero();
                         shift->head(k) = 0.5 * (xs - xf);
                       }
                       return true;
                     }});
  }

  // The jackknife, statistics in parallel (each its own deletion buffer; the results land in
  // their statistic's slot, so the order of the terms does not depend on the threads).
  std::vector<MisfitTerm> computed(stats.size());
  std::vector<char> ok(stats.size(), 0);
  ParallelTasks(static_cast<int>(stats.size()), o.threads, [&](int si) {
    const Stat& st_ = stats[si];
    double full = 0.0;
    Shift shift;
    if (!st_.f(total, &full, &shift)) return;
    std::vector<Block> leave(S + 2);
    std::vector<double> jack;
    jack.reserve(G);
    for (int gi = 0; gi < G; ++gi) {
      for (int s = 0; s < S + 2; ++s)
        leave[s].A = total[s].A - blocks[gi][s].A, leave[s].b = total[s].b - blocks[gi][s].b;
      double v = 0.0;
      if (st_.f(leave, &v, nullptr)) jack.push_back(v);
    }
    if (static_cast<int>(jack.size()) < G - 1 || jack.size() < 2) return;
    double mean = 0.0;
    for (double v : jack) mean += v;
    mean /= jack.size();
    double ss = 0.0;
    for (double v : jack) ss += (v - mean) * (v - mean);
    const double J = static_cast<double>(jack.size());
    MisfitTerm& term = computed[si];
    term.name = st_.name;
    term.unit = st_.unit;
    term.value = full * st_.to_unit;
    term.std = std::sqrt((J - 1.0) / J * ss) * st_.to_unit;
    term.tested = std::find(mo.tested.begin(), mo.tested.end(), TestedFamily(term.name)) !=
                  mo.tested.end();
    const geometry::MirrorError moved =
        geometry::ComputeMirrorError(geometry::PlanePlus(model.plane, shift.head<3>()), model.plane);
    term.shift_rotation_deg = moved.rotation_rad * kRadToDeg;
    term.shift_translation_mm = moved.translation_m * 1e3;
    term.shift_radius_mm = std::abs(shift(3)) * 1e3;
    ok[si] = 1;
  });
  for (std::size_t si = 0; si < stats.size(); ++si)
    if (ok[si]) out.terms.push_back(computed[si]);
  {
    MisfitTerm term;
    if (FloorTiltAboutY(problem, mo.floor_blocks, o.threads, &term)) {
      term.tested = std::find(mo.tested.begin(), mo.tested.end(), term.name) != mo.tested.end();
      // An encoder zero offset delta turns every view by delta about the tilt axis and the
      // reflection doubles a turn: the calibration's rotation moves by ~2 delta (measured: a
      // 0.1 deg offset, 0.1998 deg rotational error; docs/accuracy.md, the realism table).
      term.shift_rotation_deg = 2.0 * std::abs(term.value);
      out.terms.push_back(term);
    }
  }
  // The verdict: significant and large enough to matter.
  for (MisfitTerm& term : out.terms) {
    term.matters = term.shift_rotation_deg > mo.min_rotation_deg ||
                   term.shift_translation_mm > mo.min_translation_mm ||
                   term.shift_radius_mm > mo.min_radius_mm;
    if (!term.tested) continue;
    const double z = std::abs(term.z());
    if (z > out.max_abs_z) out.max_abs_z = z, out.worst = term.name;
    if (term.flagged(mo.z_limit) && z > std::abs(out.flagged_z))
      out.flagged_term = term.name, out.flagged_z = term.z();
  }
  out.groups = G;
  out.z_limit = mo.z_limit;
  out.min_rotation_deg = mo.min_rotation_deg;
  out.min_translation_mm = mo.min_translation_mm;
  out.min_radius_mm = mo.min_radius_mm;
  out.significant = out.max_abs_z > mo.z_limit;
  out.flagged = !out.flagged_term.empty();
  out.computed = true;
  out.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return out;
}

}  // namespace mirrorcal::calib::internal
