// The simulator's departures from the ideal model (CellConfig::simulation and the true tilt unit,
// docs/cell.md "simulation"): each checked against its closed form.
#include <gtest/gtest.h>

#include <cmath>

#include "mirrorcal/datasets/simulator.hpp"
#include "simulator_fixtures.hpp"

namespace mirrorcal::datasets {
namespace {

using namespace test;  // NOLINT(google-build-using-namespace): the shared fixtures

// The floor alone: the one mirror the cell needs stands far out of view.
CellConfig FloorOnlyCell() {
  CellConfig c = FlatCell();
  c.mirrors[0].center_m = Vec3(-50.0, 0.0, 1.1);
  return c;
}

// The ray of column i of a scan of the main sensor, in B.
struct Ray {
  Vec3 o, d;
};
Ray PixelRay(const Simulator& sim, const Scan& scan, Eigen::Index i) {
  const Mat4 T = sim.true_tilt().TBaseTilted(scan.tilt_rad);
  return {T.topRightCorner<3, 1>(),
          T.topLeftCorner<3, 3>() * Vec3(scan.points.col(i)).normalized()};
}

// Standard deviation of a sample with known zero mean.
class ZeroMeanStd {
 public:
  void Add(double x) { s2_ += x * x, ++n_; }
  int n() const { return n_; }
  double std() const { return std::sqrt(s2_ / n_); }

 private:
  double s2_ = 0.0;
  int n_ = 0;
};

// ---- 1. grazing returns ---------------------------------------------------------------------

TEST(RealismTest, GrazingReturnsAreKeptAboveTheFloorWithNoiseOverSinAlpha) {
  CellConfig c = FloorOnlyCell();
  c.sensor.max_range_m = 50.0;
  c.tilt.max_angle_rad = 80.0 * kDegToRad;
  c.simulation.grazing_returns = {true, 5.0 * kDegToRad, 5.0};
  const Simulator sim(c);
  const double theta = 75.0 * kDegToRad;  // the floor seen from 45 degrees down to the horizon
  const RenderedScan r = sim.Render(theta, LowRes(2));
  RenderOptions all = LowRes(2);
  all.dropouts = false;
  all.noise = false;
  const RenderedScan a = sim.Render(theta, all);

  // sigma_eff = sigma(L) min(1 / sin(alpha), 5): capped below asin(1/5) = 11.54 degrees.
  const double cap_deg = std::asin(1.0 / 5.0) * kRadToDeg;
  ZeroMeanStd capped, steep, above30, capped_raw;
  int kept_below_30 = 0;
  for (Eigen::Index i = 0; i < a.scan.points.cols(); ++i) {
    if (a.truth.label[i] != 0) continue;
    const Ray ray = PixelRay(sim, a.scan, i);
    const double sin_alpha = std::abs(ray.d.z());
    const double alpha_deg = std::asin(sin_alpha) * kRadToDeg;
    const double L = (c.sensor.height_m - ray.o.z()) / ray.d.z();
    // A return exactly where the ray meets the floor at >= 5 degrees (L <= 24.5 m < 50 m here).
    const bool returned = r.truth.label[i] == 0;
    ASSERT_EQ(returned, alpha_deg >= 5.0) << alpha_deg;
    if (!returned) continue;
    kept_below_30 += alpha_deg < 30.0;
    const double e = r.scan.points.col(i).norm() - L;
    const double sigma = c.sensor.Sigma(L);
    if (alpha_deg < cap_deg) {
      capped.Add(e / (5.0 * sigma));
      capped_raw.Add(e / sigma);
    } else {
      (alpha_deg < 30.0 ? steep : above30).Add(e * sin_alpha / sigma);
    }
  }
  // The ideal sensor drops everything below 30 degrees.
  EXPECT_GT(kept_below_30, 20000);
  for (const ZeroMeanStd* s : {&capped, &steep, &above30}) {
    EXPECT_GT(s->n(), 5000);
    EXPECT_NEAR(s->std(), 1.0, 0.03);
  }
  EXPECT_NEAR(capped_raw.std(), 5.0, 0.15);  // the cap, seen in the raw residuals
}

// ---- 2. mixed pixels ------------------------------------------------------------------------

struct EdgePixel {
  Eigen::Index i;
  double r_own, r_other;  // the pixel's range and that of its neighbour with the largest jump
};

// The pixels of an organised scan with a 4-neighbour more than `jump` away in range.
std::vector<EdgePixel> EdgePixels(const Scan& s, double jump) {
  std::vector<EdgePixel> out;
  auto range = [&](int u, int v) {
    const Vec3 p = s.points.col(static_cast<Eigen::Index>(v) * s.width + u);
    return p.allFinite() ? p.norm() : NAN;
  };
  for (int v = 0; v < s.height; ++v) {
    for (int u = 0; u < s.width; ++u) {
      const double r = range(u, v);
      if (!std::isfinite(r)) continue;
      double best = 0.0, other = NAN;
      for (const auto& [du, dv] : {std::pair{-1, 0}, {1, 0}, {0, -1}, {0, 1}}) {
        const int uu = u + du, vv = v + dv;
        if (uu < 0 || vv < 0 || uu >= s.width || vv >= s.height) continue;
        const double rn = range(uu, vv);
        if (std::abs(rn - r) > best) best = std::abs(rn - r), other = rn;
      }
      if (best > jump) out.push_back({static_cast<Eigen::Index>(v) * s.width + u, r, other});
    }
  }
  return out;
}

TEST(RealismTest, MixedPixelsLieOnTheirRayBetweenForegroundAndBackground) {
  CellConfig c = DefaultCell();  // the arm and ten boxes on the floor: edges
  c.boxes.count = 10;
  RenderOptions o = LowRes(2);
  o.noise = false;
  const RenderedScan ideal_render = Simulator(c).Render(0.0, o);
  const Scan& ideal = ideal_render.scan;
  const std::vector<EdgePixel> edges = EdgePixels(ideal, 0.05);
  ASSERT_GT(edges.size(), 2000u);

  c.simulation.mixed_pixels = {1.0, 0.05};
  const Simulator every(c);
  const RenderedScan m = every.Render(0.0, o);
  std::vector<bool> is_edge(ideal.points.cols(), false);
  double sum_w = 0.0, sum_w2 = 0.0;
  for (const EdgePixel& e : edges) {
    is_edge[e.i] = true;
    const Vec3 p0 = ideal.points.col(e.i), p1 = m.scan.points.col(e.i);
    EXPECT_LT((p1.normalized() - p0.normalized()).norm(), 1e-12);  // on its own ray
    const double w = (p1.norm() - e.r_own) / (e.r_other - e.r_own);
    ASSERT_TRUE(w > -1e-9 && w < 1.0 + 1e-9) << w;  // between its range and the neighbour's
    sum_w += w;
    sum_w2 += w * w;
  }
  // The fraction w is uniform on (0, 1): mean 1/2, second moment 1/3 (standard errors 0.005).
  const double n = static_cast<double>(edges.size());
  EXPECT_NEAR(sum_w / n, 0.5, 0.02);
  EXPECT_NEAR(sum_w2 / n, 1.0 / 3.0, 0.02);
  for (Eigen::Index i = 0; i < ideal.points.cols(); ++i) {
    if (is_edge[i]) continue;
    ASSERT_TRUE(BitwiseEqual(ideal.points.col(i), m.scan.points.col(i))) << i;
  }

  // With p = 0.3, a binomial 30 % of the edge pixels (standard error < 0.01), each at the same
  // range as with p = 1 (same random stream); nothing depends on the thread count.
  c.simulation.mixed_pixels.probability = 0.3;
  const Simulator some(c);
  o.num_threads = 1;
  const Scan p1 = some.Render(0.0, o).scan;
  o.num_threads = 3;
  EXPECT_TRUE(BitwiseEqual(p1.points, some.Render(0.0, o).scan.points));
  int moved = 0;
  for (const EdgePixel& e : edges) {
    if (BitwiseEqual(p1.points.col(e.i), ideal.points.col(e.i))) continue;
    ++moved;
    EXPECT_TRUE(BitwiseEqual(p1.points.col(e.i), m.scan.points.col(e.i)));
  }
  EXPECT_NEAR(moved / n, 0.3, 0.03);
  EXPECT_EQ(m.truth.label, ideal_render.truth.label);  // a mixed pixel keeps its own truth
}

// ---- 3. range scale and bias ----------------------------------------------------------------

TEST(RealismTest, RangeScaleAndBiasActOnTheUnfoldedPath) {
  CellConfig c = DefaultCell();
  RenderOptions o = LowRes(4);
  o.noise = false;
  const Simulator ideal(c);
  c.simulation.range_error = {0.001, 0.001};  // 0.1 %, +1 mm
  const Simulator biased(c);
  int direct = 0, virtual_points = 0;
  for (double theta : {0.0, MirrorTilt(ideal)}) {
    const RenderedScan a = ideal.Render(theta, o), b = biased.Render(theta, o);
    ASSERT_EQ(a.truth.label, b.truth.label);  // which pixels return is the true path's matter
    for (Eigen::Index i = 0; i < a.scan.points.cols(); ++i) {
      if (a.truth.label[i] < 0) continue;
      const Vec3 p = a.scan.points.col(i), q = b.scan.points.col(i);
      EXPECT_NEAR(q.norm(), 1.001 * p.norm() + 0.001, 1e-12);
      EXPECT_LT((q.normalized() - p.normalized()).norm(), 1e-12);
      (a.truth.via_mirror[i] ? virtual_points : direct)++;
    }
  }
  EXPECT_GT(direct, 20000);
  EXPECT_GT(virtual_points, 5000);
}

// ---- 4. second-surface mirror ---------------------------------------------------------------

// Closed form of a second-surface reflection (glass of thickness t, index n, group index n_g)
// at incidence theta_i: Snell sin(theta_t) = sin(theta_i) / n; the reflected leg leaves the
// front face 2 t tan(theta_t) from the entry point, parallel to the first-surface reflection,
// after an optical path of 2 n_g t / cos(theta_t) in the glass.
struct GlassBounce {
  double lateral_m, glass_path_m;
};
GlassBounce SecondSurface(double theta_i, double t, double n, double n_g) {
  const double sin_t = std::sin(theta_i) / n, cos_t = std::sqrt(1.0 - sin_t * sin_t);
  return {2.0 * t * sin_t / cos_t, 2.0 * n_g * t / cos_t};
}

TEST(RealismTest, SecondSurfaceMirrorShiftsTheLegAndAddsTheGlassPath) {
  // Hand values at 45 degrees, n = 1.5, n_g = 1.53: sin(theta_t) = 0.4714045, cos = 0.8819171.
  const GlassBounce at45 = SecondSurface(M_PI / 4, 1.0, 1.5, 1.53);
  EXPECT_NEAR(at45.lateral_m, 1.0690450, 1e-7);
  EXPECT_NEAR(at45.glass_path_m, 3.4697139, 1e-7);

  CellConfig c = FlatCell();
  RenderOptions o = LowRes(4);
  o.noise = false;
  o.dropouts = false;
  const Simulator first(c);
  const double theta = MirrorTilt(first);
  const double t = 0.006;
  c.simulation.mirror_glass = {t, 1.5, 1.53, std::nullopt};
  const Simulator second(c);
  const RenderedScan a = first.Render(theta, o), b = second.Render(theta, o);
  const Vec3 n = first.true_mirrors()[0].normal;
  int count = 0;
  double excess_min = 1.0, excess_max = 0.0;
  for (Eigen::Index i = 0; i < a.scan.points.cols(); ++i) {
    if (!a.truth.via_mirror[i] || a.truth.label[i] != 0) continue;
    ASSERT_TRUE(b.truth.via_mirror[i] && b.truth.label[i] == 0) << i;
    const Ray ray = PixelRay(first, a.scan, i);
    const double cos_i = -n.dot(ray.d);
    const GlassBounce g = SecondSurface(std::acos(cos_i), t, 1.5, 1.53);
    // The floor leg starts g.lateral_m along e (the in-plane direction of the ray) and so meets
    // the floor lateral * e_z / d'_z earlier along d' = d - 2 (n.d) n.
    const Vec3 e = (ray.d + cos_i * n).normalized();
    const Vec3 d_out = ray.d - 2.0 * n.dot(ray.d) * n;
    const double excess = g.glass_path_m - g.lateral_m * e.z() / d_out.z();
    const double measured = b.scan.points.col(i).norm() - a.scan.points.col(i).norm();
    EXPECT_NEAR(measured, excess, 1e-9);
    excess_min = std::min(excess_min, measured);
    excess_max = std::max(excess_max, measured);
    ++count;
  }
  EXPECT_GT(count, 5000);
  // The excess depends on the angle of incidence: no plane offset explains all virtual points.
  EXPECT_GT(excess_max - excess_min, 0.001) << excess_min << " .. " << excess_max;
}

// ---- 5. bowed mirror ------------------------------------------------------------------------

TEST(RealismTest, BowedMirrorReflectsInTheTangentPlaneOfTheSagSurface) {
  // A mirror leaning back by 10 degrees (its normal 10 degrees up from horizontal), so that a
  // displacement along the normal moves the floor points it shows up or down (a vertical mirror
  // would move them sideways only).
  CellConfig c = FlatCell();
  const double lean = 10.0 * kDegToRad;
  c.mirrors[0].normal = Vec3(std::cos(lean), 0.0, -std::sin(lean));
  const double s_h = 0.003, s_w = 0.001;
  c.simulation.mirror_bow = {s_h, s_w};
  const Simulator sim(c);
  RenderOptions o = LowRes(2);
  o.noise = false;
  const RenderedScan r = sim.Render(MirrorTilt(sim), o);
  const geometry::MirrorRectangle& m = sim.true_mirrors()[0];
  const Vec3 u = m.u, v = m.v(), n = m.normal;
  const double hw = m.half_width, hh = m.half_height;
  // s(a, b) = s_w (1 - a^2 / hw^2) + s_h (1 - b^2 / hh^2) along n, and the surface normal
  // n - s_a u - s_b v.
  auto sag = [&](double a, double b) {
    return s_w * (1.0 - a * a / (hw * hw)) + s_h * (1.0 - b * b / (hh * hh));
  };
  const double h = c.sensor.height_m;
  double worst_tangent = 0.0, worst_flat = 0.0;
  int count = 0;
  for (Eigen::Index i = 0; i < r.scan.points.cols(); ++i) {
    if (!r.truth.via_mirror[i] || r.truth.label[i] != 0) continue;
    const Ray ray = PixelRay(sim, r.scan, i);
    const Vec3 V = ray.o + r.scan.points.col(i).norm() * ray.d;  // the virtual point in B
    // Where the ray meets the sag surface: bisection on n.(x - c) - s(a, b) around the plane.
    const double t0 = n.dot(m.center - ray.o) / n.dot(ray.d);
    double lo = t0 - 0.05, hi = t0 + 0.05;
    auto f = [&](double t) {
      const Vec3 q = ray.o + t * ray.d - m.center;
      return n.dot(q) - sag(q.dot(u), q.dot(v));
    };
    for (int it = 0; it < 200; ++it) {
      const double mid = 0.5 * (lo + hi);
      (f(mid) * f(lo) > 0.0 ? lo : hi) = mid;
    }
    const Vec3 q = ray.o + 0.5 * (lo + hi) * ray.d;
    const double a = (q - m.center).dot(u), b = (q - m.center).dot(v);
    const Vec3 n_local =
        (n + 2.0 * s_w * a / (hw * hw) * u + 2.0 * s_h * b / (hh * hh) * v).normalized();
    const geometry::Plane tangent{n_local, -n_local.dot(q)};  // n.x + d = 0
    worst_tangent = std::max(worst_tangent, std::abs(geometry::Reflect(tangent, V).z() - h));
    worst_flat = std::max(worst_flat, std::abs(geometry::Reflect(m.plane(), V).z() - h));
    ++count;
  }
  EXPECT_GT(count, 5000);
  EXPECT_LT(worst_tangent, 1e-8);
  EXPECT_GT(worst_flat, 0.001) << worst_tangent << " " << worst_flat;
}

// ---- 6. true tilt unit ----------------------------------------------------------------------

// Least-squares plane z = a x + b y + c through points (columns).
Vec3 FitHeightPlane(const std::vector<Vec3>& X) {
  Eigen::MatrixXd A(X.size(), 3);
  Eigen::VectorXd z(X.size());
  for (std::size_t k = 0; k < X.size(); ++k) {
    A.row(k) << X[k].x(), X[k].y(), 1.0;
    z[k] = X[k].z();
  }
  return A.colPivHouseholderQr().solve(z);
}

TEST(RealismTest, TrueTiltRadiusOffsetMovesNominalFloorPointsByDrOneMinusCos) {
  CellConfig c = FlatCell();
  c.tilt.true_radius_offset_m = 0.003;
  const Simulator sim(c);
  RenderOptions o = LowRes(8);
  o.noise = false;
  const geometry::TiltUnitModel nominal = c.tilt.Nominal();
  for (double theta_deg : {0.0, 20.0, -15.0, 35.0}) {
    const RenderedScan r = sim.Render(theta_deg * kDegToRad, o);
    const Mat4 Tt = sim.true_tilt().TBaseTilted(r.scan.tilt_rad);
    const Mat4 Tn = nominal.TBaseTilted(r.scan.tilt_rad);
    // H_S(theta, r) translates by -r (sin t, 0, 1 - cos t): the nominal r leaves every point
    // dr (sin t, 0, 1 - cos t) off, and on the floor that is dr (1 - cos t) in height.
    const double expected = 0.003 * (1.0 - std::cos(r.scan.tilt_rad));
    int n = 0;
    for (Eigen::Index i = 0; i < r.scan.points.cols(); ++i) {
      if (r.truth.label[i] != 0 || r.truth.via_mirror[i]) continue;
      const Vec3 p = r.scan.points.col(i);
      EXPECT_NEAR(Apply(Tt, p).z(), 2.1, 1e-9);
      EXPECT_NEAR(Apply(Tn, p).z() - 2.1, expected, 1e-9);
      ++n;
    }
    EXPECT_GT(n, 5000) << theta_deg;
  }
}

TEST(RealismTest, TrueTiltAxisAndZeroOffsetTipTheNominalFloorByTheFirstOrderAngles) {
  CellConfig c = FlatCell();
  const double beta = 0.3 * kDegToRad, gamma = 0.2 * kDegToRad, dphi = 0.1 * kDegToRad;
  c.tilt.true_axis_about_x_rad = beta;
  c.tilt.true_axis_about_z_rad = gamma;
  c.tilt.zero_offset_rad = dphi;
  c.tilt.true_radius_offset_m = 0.002;
  const Simulator sim(c);
  RenderOptions o = LowRes(4);
  o.noise = false;
  const geometry::TiltUnitModel nominal = c.tilt.Nominal();
  for (double theta_deg : {20.0, 40.0}) {
    const RenderedScan r = sim.Render(theta_deg * kDegToRad, o);
    const Mat4 Tt = sim.true_tilt().TBaseTilted(r.scan.tilt_rad);
    const Mat4 Tn = nominal.TBaseTilted(r.scan.tilt_rad);
    std::vector<Vec3> X_true, X_nominal;
    for (Eigen::Index i = 0; i < r.scan.points.cols(); ++i) {
      if (r.truth.label[i] != 0 || r.truth.via_mirror[i]) continue;
      X_true.push_back(Apply(Tt, Vec3(r.scan.points.col(i))));
      X_nominal.push_back(Apply(Tn, Vec3(r.scan.points.col(i))));
    }
    ASSERT_GT(X_true.size(), 10000u);
    const Vec3 fit_true = FitHeightPlane(X_true), fit_nominal = FitHeightPlane(X_nominal);
    EXPECT_LT(fit_true.head<2>().norm(), 1e-10);
    EXPECT_NEAR(fit_true.z(), 2.1, 1e-9);
    // R_true R_nom^T = exp([w]) with, to first order in the axis change da = (gamma, 0, -beta)
    // and the offset, w = sin(phi) da + (1 - cos phi) (a x da) + dphi a, a = (0, -1, 0):
    // w = (gamma sin phi + beta (1 - cos phi), -dphi, gamma (1 - cos phi) - beta sin phi).
    // The nominal floor is the true one turned by -w: z = w_y x - w_x y + c.
    const double phi = r.scan.tilt_rad + dphi;
    const double wx = gamma * std::sin(phi) + beta * (1.0 - std::cos(phi)), wy = -dphi;
    EXPECT_NEAR(fit_nominal.x(), wy, 0.02 * std::abs(wy)) << theta_deg;
    EXPECT_NEAR(fit_nominal.y(), -wx, 0.02 * std::abs(wx)) << theta_deg;
    // Exactly: the floor normal turned by R_nom R_true^T.
    const Vec3 nz = Tn.topLeftCorner<3, 3>() * Tt.topLeftCorner<3, 3>().transpose() * Vec3::UnitZ();
    EXPECT_NEAR(fit_nominal.x(), -nz.x() / nz.z(), 1e-9);
    EXPECT_NEAR(fit_nominal.y(), -nz.y() / nz.z(), 1e-9);
  }
}

// ---- 7. unorganised output ------------------------------------------------------------------

// Capture I/O of such scans: capture_io_test (CaptureRoundTrip.SimulatedUnorganisedScans).
TEST(RealismTest, UnorganisedScanIsTheOrganisedOnesFinitePoints) {
  CellConfig c = DefaultCell();
  const Simulator organised(c);
  c.simulation.unorganised = true;
  const Simulator unorganised(c);
  const double theta = MirrorTilt(organised);
  const RenderedScan a = organised.Render(theta, LowRes(4));
  const RenderedScan b = unorganised.Render(theta, LowRes(4));
  ASSERT_EQ(b.scan.height, 1);
  ASSERT_EQ(static_cast<std::size_t>(b.scan.width), a.scan.CountValid());
  ASSERT_EQ(b.scan.points.cols(), b.scan.width);
  ASSERT_EQ(b.truth.label.size(), static_cast<std::size_t>(b.scan.width));
  EXPECT_FALSE(b.scan.organised());
  Eigen::Index k = 0;
  int via = 0;
  for (Eigen::Index i = 0; i < a.scan.points.cols(); ++i) {
    if (!a.scan.points.col(i).allFinite()) continue;
    ASSERT_TRUE(BitwiseEqual(a.scan.points.col(i), b.scan.points.col(k))) << i;
    ASSERT_EQ(a.truth.label[i], b.truth.label[k]);
    ASSERT_EQ(a.truth.via_mirror[i], b.truth.via_mirror[k]);
    ASSERT_EQ(a.truth.mirror_index[i], b.truth.mirror_index[k]);
    via += b.truth.via_mirror[k];
    ++k;
  }
  EXPECT_EQ(k, b.scan.width);
  EXPECT_GT(via, 1000);
}

}  // namespace
}  // namespace mirrorcal::datasets
