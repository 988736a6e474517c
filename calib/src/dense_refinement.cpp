// Stage 7: the dense refinement (dense_refinement.hpp).
#include "dense_refinement.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <array>
#include <cmath>
#if defined(__GNUC__) && defined(__x86_64__)
#include <immintrin.h>
#define MIRRORCAL_WINDOW_TERMS_AVX 1
#endif

#include "model_misfit.hpp"

#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/manifold.hpp"
#include "mirrorcal/geometry/parallel.hpp"

namespace mirrorcal::calib::internal {
namespace {

// Points per chunk of the parallel loops: each chunk's sums are kept apart and added in chunk
// order, so the floating-point result is the same for any thread count.
constexpr std::size_t kChunk = 8192;

// A candidate of the association: a tilted-scan point and the direct point in its direction.
struct Candidate {
  int point;   // column of the scan's virtual_points / direct_points
  int target;  // column of the full direct scan
};


// Per task: a window's points and the per-point terms of the inverse-depth fits (reused
// from one direct point to the next).
struct SurfaceScratch {
  // A window's points, [0, n) of buffers at least as large as any window so far.
  std::vector<double> x = std::vector<double>(256), y = x, z = x;
  std::vector<signed char> ring = std::vector<signed char>(256);  // max(|da|, |db|): its bin ring
  Eigen::ArrayXd range, depth, a, b, inv_depth, a_z, b_z;
  std::vector<int> inner, jac;  // the window points each fit takes, in window order
  void Grow() {
    const std::size_t n = 2 * x.size();
    x.resize(n), y.resize(n), z.resize(n), ring.resize(n);
  }
};

#ifdef MIRRORCAL_WINDOW_TERMS_AVX
// The window's per-point terms four at a time (ComputeSurfaceInverseDepth), for CPUs with AVX:
// the same IEEE operations in the same order as the SSE2 array expressions they replace (no
// FMA: "avx" does not enable it, and -std=c++17 keeps GCC from contracting), so the same bits;
// a division and a square root cost about as much per 4-wide packet as per 2-wide one.
__attribute__((target("avx"))) void WindowTermsAvx(const double* x, const double* y,
                                                   const double* z, Eigen::Index n,
                                                   const Vec3& d, const Vec3& t1, const Vec3& t2,
                                                   double scale, double* range, double* depth,
                                                   double* a, double* b, double* inv_depth,
                                                   double* a_z, double* b_z) {
  const __m256d dx = _mm256_set1_pd(d.x()), dy = _mm256_set1_pd(d.y()), dz = _mm256_set1_pd(d.z());
  const __m256d ux = _mm256_set1_pd(t1.x()), uy = _mm256_set1_pd(t1.y()), uz = _mm256_set1_pd(t1.z());
  const __m256d vx = _mm256_set1_pd(t2.x()), vy = _mm256_set1_pd(t2.y()), vz = _mm256_set1_pd(t2.z());
  const __m256d s = _mm256_set1_pd(scale), one = _mm256_set1_pd(1.0);
  Eigen::Index i = 0;
  for (; i + 4 <= n; i += 4) {
    const __m256d X = _mm256_loadu_pd(x + i), Y = _mm256_loadu_pd(y + i), Z = _mm256_loadu_pd(z + i);
    const __m256d r = _mm256_sqrt_pd(_mm256_add_pd(
        _mm256_add_pd(_mm256_mul_pd(X, X), _mm256_mul_pd(Y, Y)), _mm256_mul_pd(Z, Z)));
    const __m256d zz = _mm256_add_pd(
        _mm256_add_pd(_mm256_mul_pd(X, dx), _mm256_mul_pd(Y, dy)), _mm256_mul_pd(Z, dz));
    const __m256d A = _mm256_div_pd(
        _mm256_mul_pd(s, _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(X, ux), _mm256_mul_pd(Y, uy)),
                                       _mm256_mul_pd(Z, uz))),
        zz);
    const __m256d B = _mm256_div_pd(
        _mm256_mul_pd(s, _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(X, vx), _mm256_mul_pd(Y, vy)),
                                       _mm256_mul_pd(Z, vz))),
        zz);
    _mm256_storeu_pd(range + i, r);
    _mm256_storeu_pd(depth + i, zz);
    _mm256_storeu_pd(a + i, A);
    _mm256_storeu_pd(b + i, B);
    _mm256_storeu_pd(inv_depth + i, _mm256_div_pd(one, zz));
    _mm256_storeu_pd(a_z + i, _mm256_div_pd(A, zz));
    _mm256_storeu_pd(b_z + i, _mm256_div_pd(B, zz));
  }
  for (; i < n; ++i) {
    const double X = x[i], Y = y[i], Z = z[i];
    range[i] = std::sqrt((X * X + Y * Y) + Z * Z);
    depth[i] = (X * d.x() + Y * d.y()) + Z * d.z();
    a[i] = (scale * ((X * t1.x() + Y * t1.y()) + Z * t1.z())) / depth[i];
    b[i] = (scale * ((X * t2.x() + Y * t2.y()) + Z * t2.z())) / depth[i];
    inv_depth[i] = 1.0 / depth[i];
    a_z[i] = a[i] / depth[i];
    b_z[i] = b[i] / depth[i];
  }
}

// Decided at load time; __builtin_cpu_init first, since this initialiser may run before
// libgcc's own constructor has filled in the CPU's features.
const bool kWindowTermsAvx = [] {
  __builtin_cpu_init();
  return __builtin_cpu_supports("avx") != 0;
}();
#endif

// SurfaceFit::kInverseDepth: 1 / z = c0 + c1 a + c2 b (+ c3 a^2 + c4 a b + c5 b^2) over the
// +-normal_half_bins window, z the depth along q's ray and (a, b) the exact direction
// coordinates of each point (the direct sensor is at the origin of its frame,
// ProjectiveIndex). Directions in milliradians for conditioning (a window spans a few).
// After the step test (+-step_half_bins), one pass over the wider window serves this fit and
// the Jacobian's (JacobianNormal, +-jacobian_half_bins): each point's z, a, b are computed once
// and every sum is accumulated in the window's bin order, as separate passes over the smaller
// windows would, so the result is the same to the bit as the separate loops'.
void ComputeSurfaceInverseDepth(DenseTarget& t, int j, const DenseOptions& o,
                                SurfaceScratch* scratch) {
  constexpr double kScale = 1e3;
  using Vec6 = Eigen::Matrix<double, 6, 1>;
  // The coefficients (3 or 6 terms) without a heap allocation per direct point.
  using VecUpTo6 = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, 6, 1>;
  const int slot = t.slot[j];
  const Points3& P = t.index.points();
  const Vec3 q = P.col(j);
  const double range = q.norm();
  const double lo = std::max(0.0, range - o.step_jump_m), hi = range + o.step_jump_m;
  const double lo2 = lo * lo, hi2 = hi * hi;
  const int inner = o.normal_half_bins, jac = o.jacobian_half_bins;
  const int outer = std::max({o.step_half_bins, inner, jac});
  const Vec3 d = q / range;
  const Vec3 t1 = d.unitOrthogonal(), t2 = d.cross(t1);
  // The step test first (squared ranges only): most windows that fail it are left at that.
  bool step = false;
  t.index.ForEachInWindow(j, o.step_half_bins, [&](int k, int, int) {
    const double r2 = P.col(k).squaredNorm();
    if (r2 < lo2 || r2 > hi2) step = true;
  });
  if (step) {
    t.usable[slot] = 0;
    return;
  }
  // The window's points in bin order, then each point's range, depth and direction
  // coordinates for all of them at once (Eigen's packet sqrt and division are IEEE-exact, and
  // the dot products are summed left to right as Vec3::dot sums them), then the sums.
  SurfaceScratch& w_ = *scratch;
  // Gathered through raw pointers into buffers kept at least as large as any window so far
  // (push_back stores each vector's end back to memory, four per point).
  Eigen::Index n_window = 0;
  double *wx = w_.x.data(), *wy = w_.y.data(), *wz = w_.z.data();
  signed char* wring = w_.ring.data();
  const double* p_data = P.data();  // column k at 3 k
  t.index.ForEachInWindow(j, outer, [&](int k, int da, int db) {
    if (static_cast<std::size_t>(n_window) == w_.x.size()) {
      w_.Grow();
      wx = w_.x.data(), wy = w_.y.data(), wz = w_.z.data(), wring = w_.ring.data();
    }
    const double* pk = p_data + 3 * static_cast<std::ptrdiff_t>(k);
    wx[n_window] = pk[0], wy[n_window] = pk[1], wz[n_window] = pk[2];
    wring[n_window] = static_cast<signed char>(std::max(std::abs(da), std::abs(db)));
    ++n_window;
  });
  using Map = Eigen::Map<const Eigen::ArrayXd>;
  const Map X(w_.x.data(), n_window), Y(w_.y.data(), n_window), Z(w_.z.data(), n_window);
#ifdef MIRRORCAL_WINDOW_TERMS_AVX
  if (kWindowTermsAvx) {
    for (Eigen::ArrayXd* v : {&w_.range, &w_.depth, &w_.a, &w_.b, &w_.inv_depth, &w_.a_z, &w_.b_z})
      v->resize(n_window);
    WindowTermsAvx(w_.x.data(), w_.y.data(), w_.z.data(), n_window, d, t1, t2, kScale,
                   w_.range.data(), w_.depth.data(), w_.a.data(), w_.b.data(),
                   w_.inv_depth.data(), w_.a_z.data(), w_.b_z.data());
  } else
#endif
  {
    w_.range = ((X * X + Y * Y) + Z * Z).sqrt();
    w_.depth = (X * d.x() + Y * d.y()) + Z * d.z();
    w_.a = (kScale * ((X * t1.x() + Y * t1.y()) + Z * t1.z())) / w_.depth;
    w_.b = (kScale * ((X * t2.x() + Y * t2.y()) + Z * t2.z())) / w_.depth;
    w_.inv_depth = 1.0 / w_.depth;
    w_.a_z = w_.a / w_.depth;
    w_.b_z = w_.b / w_.depth;
  }
  // Which points enter which sums, in window order: the inner window's (the centred sum and
  // count take every inner point, the fit only those in front of the sensor) and the
  // Jacobian's window's, which leaves out points across a range step.
  int count = 0;
  double sx = 0.0, sy = 0.0, sz = 0.0;
  w_.inner.clear(), w_.jac.clear();
  for (Eigen::Index i = 0; i < n_window; ++i) {
    const int ring = wring[i];
    const bool in_inner = ring <= inner;
    const bool in_jac =
        jac > 0 && ring <= jac && !(std::abs(w_.range(i) - range) > o.step_jump_m);
    if (in_inner) {
      sx += X(i) - q.x(), sy += Y(i) - q.y(), sz += Z(i) - q.z();  // centred on q
      ++count;
    }
    if ((!in_inner && !in_jac) || !(w_.depth(i) > 0.0)) continue;
    if (in_inner) w_.inner.push_back(static_cast<int>(i));
    if (in_jac) w_.jac.push_back(static_cast<int>(i));
  }
  // The sums in plain scalars (Eigen's small temporaries here cost store-forwarding stalls):
  // the upper triangles of row row^T, element (i, k) the sum of row_i row_k in window order as
  // `A += row * row.transpose()` accumulates it, and the lower ones equal (products commute).
  // Each sum is a chain of its own, so they are taken in groups of nine, one pass over the
  // points per group: all 36 at once do not fit the registers and spill to the stack.
  const int jac_count = static_cast<int>(w_.jac.size());
  double up[21] = {};  // 6 x 6, row-major upper triangle
  double rhs[6] = {};
  double up_jac[6] = {};  // 3 x 3: 00 01 02 11 12 22
  double rhs_jac[3] = {};
  const double *wa = w_.a.data(), *wb = w_.b.data(), *wdepth = w_.depth.data();
  const double *wiz = w_.inv_depth.data(), *waz = w_.a_z.data(), *wbz = w_.b_z.data();
  // Over a set of window points, the sums of (1, a, b, aa, ab, bb) (the plane's 3 x 3 normal
  // matrix, upper triangle, and the first row of the quadric's 6 x 6; products with the leading
  // 1 are the factors themselves) and of the right-hand side (1/z, a/z, b/z), each accumulated in
  // window order.
  auto first_moments = [&](const std::vector<int>& set, double* u, double* r) {
    double u0 = 0, u1 = 0, u2 = 0, u3 = 0, u4 = 0, u5 = 0, r0 = 0, r1 = 0, r2 = 0;
    for (const int i : set) {
      const double a = wa[i], b = wb[i];
      u0 += 1.0, u1 += a, u2 += b;  // 1 x = x exactly
      u3 += a * a, u4 += a * b, u5 += b * b;
      r0 += wiz[i], r1 += waz[i], r2 += wbz[i];
    }
    u[0] = u0, u[1] = u1, u[2] = u2, u[3] = u3, u[4] = u4, u[5] = u5;
    r[0] = r0, r[1] = r1, r[2] = r2;
  };
  first_moments(w_.jac, up_jac, rhs_jac);
  // row = (1, a, b, aa, ab, bb).
  first_moments(w_.inner, up, rhs);
  {
    double u6 = 0, u7 = 0, u8 = 0, u9 = 0, u10 = 0, u11 = 0, u12 = 0, u13 = 0, u14 = 0;
    for (const int i : w_.inner) {
      const double a = wa[i], b = wb[i];
      const double aa = a * a, ab = a * b, bb = b * b;
      u6 += aa, u7 += a * b, u8 += a * aa, u9 += a * ab, u10 += a * bb;
      u11 += bb, u12 += b * aa, u13 += b * ab, u14 += b * bb;
    }
    up[6] = u6, up[7] = u7, up[8] = u8, up[9] = u9, up[10] = u10;
    up[11] = u11, up[12] = u12, up[13] = u13, up[14] = u14;
  }
  {
    double u15 = 0, u16 = 0, u17 = 0, u18 = 0, u19 = 0, u20 = 0, r3 = 0, r4 = 0, r5 = 0;
    for (const int i : w_.inner) {
      const double a = wa[i], b = wb[i], z = wdepth[i];
      const double aa = a * a, ab = a * b, bb = b * b;
      u15 += aa * aa, u16 += aa * ab, u17 += aa * bb;
      u18 += ab * ab, u19 += ab * bb;
      u20 += bb * bb;
      r3 += aa / z, r4 += ab / z, r5 += bb / z;
    }
    up[15] = u15, up[16] = u16, up[17] = u17, up[18] = u18, up[19] = u19, up[20] = u20;
    rhs[3] = r3, rhs[4] = r4, rhs[5] = r5;
  }
  const Vec3 sum(sx, sy, sz);
  Eigen::Matrix<double, 6, 6> A;
  {
    int e = 0;
    for (int r = 0; r < 6; ++r)
      for (int c = r; c < 6; ++c) A(r, c) = A(c, r) = up[e++];
  }
  const Eigen::Map<const Vec6> rhs_v(rhs);
  Mat3 A_jac;
  A_jac << up_jac[0], up_jac[1], up_jac[2],  //
      up_jac[1], up_jac[3], up_jac[4],       //
      up_jac[2], up_jac[4], up_jac[5];
  const Vec3 rhs_jac_v(rhs_jac[0], rhs_jac[1], rhs_jac[2]);
  if (count < o.min_normal_points) {
    t.usable[slot] = 0;
    return;
  }
  const Vec3 mean = sum / count;
  const bool curved = count >= 9;
  // Fixed-size factorisations: the same LDLT steps as at a runtime size, to the bit
  // (DenseTangentPlanes.OnePassEqualsTheSeparateLoopsBitForBit), without its loop overhead
  // (bench_dense_planes: 5 % of the planes' time).
  VecUpTo6 c;
  bool solved = false;
  if (curved) {
    const Eigen::LDLT<Eigen::Matrix<double, 6, 6>> ldlt(A);
    c = ldlt.solve(rhs_v);
    solved = ldlt.info() == Eigen::Success && ldlt.isPositive();
  } else {
    const Eigen::LDLT<Mat3> ldlt(A.topLeftCorner<3, 3>());
    c = ldlt.solve(rhs_v.head<3>());
    solved = ldlt.info() == Eigen::Success && ldlt.isPositive();
  }
  const Vec3 w = c(0) * d + kScale * (c(1) * t1 + c(2) * t2);
  if (!solved || !c.allFinite() || !(c(0) > 0.0) || !(w.norm() > 0.0)) {
    t.usable[slot] = 0;
    return;
  }
  const Vec3 n = -w.normalized();  // w . q > 0: -w points toward the sensor
  // The Jacobian's normal (JacobianNormal's fit), else the residual's own.
  Vec3 n_jac = n;
  if (jac > 0 && jac_count >= o.min_normal_points) {
    const Eigen::LDLT<Mat3> ldlt_jac(A_jac);
    const Vec3 cj = ldlt_jac.solve(rhs_jac_v);
    if (ldlt_jac.info() == Eigen::Success && ldlt_jac.isPositive() && cj.allFinite() &&
        cj(0) > 0.0)
      n_jac = -(cj(0) * d + kScale * (cj(1) * t1 + cj(2) * t2)).normalized();
  }
  t.normal[slot] = n.cast<float>();
  t.jacobian_normal[slot] = n_jac.cast<float>();
  t.spacing[slot] = static_cast<float>(t.index.Spacing(j));
  double offset = n.dot(q);
  if (o.anchor == SurfaceAnchor::kMean) offset = n.dot(q + mean);
  else if (o.anchor == SurfaceAnchor::kQuadric && curved) offset = -1.0 / w.norm();
  t.plane_offset[slot] = offset;
  t.usable[slot] = 1;
}

// The tangent plane of direct point j from its neighbourhood, or not usable (a range step
// within +-step_half_bins bins, fewer than min_normal_points within +-normal_half_bins). One pass
// over the larger window: the step test on squared ranges, the PCA sums on the inner one; then
// the fit of DenseOptions::surface_fit.
void ComputeSurface(DenseTarget& t, int j, const DenseOptions& o, SurfaceScratch* scratch) {
  if (o.surface_fit == SurfaceFit::kInverseDepth) {
    ComputeSurfaceInverseDepth(t, j, o, scratch);
    return;
  }
  const int slot = t.slot[j];
  const Points3& P = t.index.points();
  const Vec3 q = P.col(j);
  const double range = q.norm();
  const double lo = std::max(0.0, range - o.step_jump_m), hi = range + o.step_jump_m;
  const double lo2 = lo * lo, hi2 = hi * hi;
  const int inner = o.normal_half_bins, outer = std::max(o.step_half_bins, inner);
  bool step = false;
  int count = 0;
  Vec3 sum = Vec3::Zero();
  Mat3 sum2 = Mat3::Zero();
  t.index.ForEachInWindow(j, outer, [&](int k, int da, int db) {
    const Vec3 p = P.col(k);
    const double r2 = p.squaredNorm();
    if (std::abs(da) <= o.step_half_bins && std::abs(db) <= o.step_half_bins &&
        (r2 < lo2 || r2 > hi2))
      step = true;
    if (std::abs(da) <= inner && std::abs(db) <= inner) {
      const Vec3 d = p - q;  // centred on q for conditioning
      sum += d;
      sum2.noalias() += d * d.transpose();
      ++count;
    }
  });
  if (step || count < o.min_normal_points) {
    t.usable[slot] = 0;
    return;
  }
  const Vec3 mean = sum / count;
  const Mat3 C = sum2 / count - mean * mean.transpose();
  Eigen::SelfAdjointEigenSolver<Mat3> eig;
  eig.computeDirect(C);
  Vec3 n = eig.eigenvectors().col(0).normalized();
  if (!n.allFinite()) {
    t.usable[slot] = 0;
    return;
  }
  if (n.dot(q) > 0.0) n = -n;  // toward the sensor at the origin
  t.normal[slot] = n.cast<float>();
  t.jacobian_normal[slot] = JacobianNormal(t, j, o, n).cast<float>();
  t.spacing[slot] = static_cast<float>(t.index.Spacing(j));
  double offset = n.dot(q);
  if (o.anchor == SurfaceAnchor::kMean) {
    offset = n.dot(q + mean);
  } else if (o.anchor == SurfaceAnchor::kQuadric && count >= 9) {
    // Height over the PCA plane through q, h = a + b x + c y + d x^2 + e x y + f y^2 in the
    // tangent frame (millimetres, for conditioning): a is the fitted surface at q's foot. With
    // fewer than 9 points in the window the plane through q is kept.
    const Vec3 t1 = eig.eigenvectors().col(2).normalized(), t2 = n.cross(t1);
    Eigen::Matrix<double, 6, 6> A = Eigen::Matrix<double, 6, 6>::Zero();
    Eigen::Matrix<double, 6, 1> b = Eigen::Matrix<double, 6, 1>::Zero();
    t.index.ForEachInWindow(j, inner, [&](int k, int, int) {
      const Vec3 d = (P.col(k) - q) * 1e3;
      const double x = d.dot(t1), y = d.dot(t2), h = d.dot(n);
      const Eigen::Matrix<double, 6, 1> row(1.0, x, y, x * x, x * y, y * y);
      A.noalias() += row * row.transpose();
      b.noalias() += h * row;
    });
    const Eigen::LDLT<Eigen::Matrix<double, 6, 6>> ldlt(A);
    if (ldlt.info() == Eigen::Success && ldlt.isPositive()) {
      const double a = ldlt.solve(b)(0) * 1e-3;
      if (std::isfinite(a)) offset += a;
    }
  }
  t.plane_offset[slot] = offset;
  t.usable[slot] = 1;
}


}  // namespace

// The Jacobian's normal of direct point j (DenseOptions::jacobian_half_bins): the plane
// 1 / z = c0 + c1 a + c2 b fitted over the wider window (SurfaceFit::kInverseDepth), points with
// a range more than step_jump_m from q's left out. Falls back to `fallback`.
Vec3 JacobianNormal(const DenseTarget& t, int j, const DenseOptions& o, const Vec3& fallback) {
  if (o.jacobian_half_bins <= 0) return fallback;
  constexpr double kScale = 1e3;
  const Points3& P = t.index.points();
  const Vec3 q = P.col(j);
  const double range = q.norm();
  const Vec3 d = q / range;
  const Vec3 t1 = d.unitOrthogonal(), t2 = d.cross(t1);
  Mat3 A = Mat3::Zero();
  Vec3 rhs = Vec3::Zero();
  int count = 0;
  t.index.ForEachInWindow(j, o.jacobian_half_bins, [&](int k, int, int) {
    const Vec3 p = P.col(k);
    if (std::abs(p.norm() - range) > o.step_jump_m) return;
    const double z = p.dot(d);
    if (!(z > 0.0)) return;
    const Vec3 row(1.0, kScale * p.dot(t1) / z, kScale * p.dot(t2) / z);
    A.noalias() += row * row.transpose();
    rhs += row / z;
    ++count;
  });
  if (count < o.min_normal_points) return fallback;
  const Eigen::LDLT<Mat3> ldlt(A);
  const Vec3 c = ldlt.solve(rhs);
  if (ldlt.info() != Eigen::Success || !ldlt.isPositive() || !c.allFinite() || !(c(0) > 0.0))
    return fallback;
  const Vec3 w = c(0) * d + kScale * (c(1) * t1 + c(2) * t2);
  return -w.normalized();
}

Model MakeModel(const Scene& scene, const State& state) {
  Model m;
  m.plane = state.plane;
  m.r = state.r;
  m.B = geometry::SpherePlusJacobian(state.plane.n);
  const Mat4 H_m = geometry::ReflectionMatrix(state.plane);
  for (const SplitScan& s : scene.scans) {
    ScanModel sm;
    sm.H_S = geometry::TiltTransform(s.tilt_rad, state.r);
    sm.HH = H_m * sm.H_S;
    sm.dY_dr = Vec3(-std::sin(s.tilt_rad), 0.0, std::cos(s.tilt_rad) - 1.0);
    m.scans.push_back(sm);
  }
  return m;
}

// Residual and its Jacobian over (dn1, dn2, dd, dr): X = Y - 2 (n.Y + d) n with Y = H_S v,
// dX/dn = -2 ((n.Y + d) I + n Y^T), dX/dd = -2 n, dX/dr = (I - 2 n n^T) dY/dr
// (calib::PointToPlaneJacobian); a tilted-direct point depends on r only.
double Evaluate(const Model& model, const DensePair& p, Eigen::Matrix<double, 1, 4>* J) {
  const ScanModel& sm = model.scans[p.scan];
  const Vec3 Y = Apply(sm.H_S, Vec3(p.v.cast<double>()));
  const Vec3 m = p.m.cast<double>();
  // The Jacobian's normal is the wider window's (DenseOptions::jacobian_half_bins): the
  // residual is against the local plane, its change under a step is what re-pairing leaves.
  const Vec3 mj = p.m_jacobian.cast<double>();
  if (!p.via) {
    if (J) {
      J->setZero();
      (*J)(3) = mj.dot(sm.dY_dr);
    }
    return m.dot(Y) - p.mq;
  }
  const Vec3& n = model.plane.n;
  const double sd = n.dot(Y) + model.plane.d;
  const Vec3 X = Y - 2.0 * sd * n;
  if (J) {
    // m^T dX/dn = -2 (sd m^T + (m.n) Y^T)
    const Eigen::RowVector3d mdn = -2.0 * (sd * mj.transpose() + mj.dot(n) * Y.transpose());
    J->head<2>() = mdn * model.B;
    (*J)(2) = -2.0 * mj.dot(n);
    (*J)(3) = mj.dot(sm.dY_dr - 2.0 * n * n.dot(sm.dY_dr));
  }
  return m.dot(X) - p.mq;
}

// var e = (s(|v|) m . u)^2 + share (s(|q|) m . d)^2 with s(L) = (L / 2 m)^p, the range noise in
// units of sigma_2m (sigma_2m cancels: the Gauss-Newton step and the sandwich are invariant to
// the weights' scale). |v| in the tilted frame is the point's range, for a virtual point its
// optical path via the mirror; the range noise moves it along its ray, u = R v / |v| in B, and
// the direct point along d = q / |q| (B's origin is the direct view's optical centre). To first
// order the residual m . (X - q) moves by the two noises' components along m.
double RangeNoiseWeight(const Vec3& v_tilted, const Mat3& R_base_tilted, const Vec3& m,
                        const Vec3& q_base, const DenseOptions& o) {
  // Calibrate sets it from the problem's sensor when unset; a direct caller gets the default.
  // (Not value_or: its argument, a whole default problem, would be built on every call of this
  // per-pair function.)
  const double p = o.weight_range_exponent ? *o.weight_range_exponent
                                           : CalibrationProblem{}.range_noise_exponent;
  if (p == 0.0) return 1.0;
  const double L_v = v_tilted.norm(), L_q = q_base.norm();
  const double s_v = std::pow(0.5 * L_v, p) * std::abs(m.dot(R_base_tilted * v_tilted)) / L_v;
  const double s_q = std::pow(0.5 * L_q, p) * std::abs(m.dot(q_base)) / L_q;
  const double var = s_v * s_v + o.weight_direct_share * s_q * s_q;
  // Both rays exactly in the tangent plane (or a point at the optical centre): the pair says
  // nothing the noise model can weigh; it is left out rather than given an infinite weight.
  return var > 0.0 && std::isfinite(var) ? 1.0 / var : 0.0;
}

double HuberWeight(double e, double k) { return std::abs(e) <= k ? 1.0 : k / std::abs(e); }

const std::shared_ptr<const solvers::ProjectiveIndex>& DirectIndex(
    Scene& scene, const CalibrationProblem& problem, int threads) {
  if (!scene.direct_index) {
    StageTimer timer("dense: index");
    scene.direct_index =
        std::make_shared<const solvers::ProjectiveIndex>(problem.direct_points_base, 0.0, threads);
  }
  return scene.direct_index;
}

DenseTarget::DenseTarget(const Points3& direct_points_base, int threads)
    : DenseTarget(std::make_shared<const solvers::ProjectiveIndex>(direct_points_base, 0.0,
                                                                   threads)) {}

DenseTarget::DenseTarget(std::shared_ptr<const solvers::ProjectiveIndex> shared_index)
    : index_owner(std::move(shared_index)),
      index(*index_owner),
      slot(static_cast<std::size_t>(index_owner->points().cols()), kNotComputed) {}

void ComputeTangentPlanes(DenseTarget& target, const std::vector<int>& points,
                          const DenseOptions& o, int threads) {
  const std::size_t first_slot = target.normal.size();
  for (std::size_t i = 0; i < points.size(); ++i)
    MIRRORCAL_CHECK(target.slot[static_cast<std::size_t>(points[i])] ==
                        static_cast<int>(first_slot + i),
                    "direct point " << points[i] << " is not at slot " << first_slot + i);
  const std::size_t n_slots = first_slot + points.size();
  target.normal.resize(n_slots);
  target.jacobian_normal.resize(n_slots);
  target.spacing.resize(n_slots);
  target.plane_offset.resize(n_slots);
  target.usable.resize(n_slots);
  // Tasks of kPlaneChunk planes handed out as threads come free (the cost of a plane varies with
  // its window's fill); each slot is written by one task, so the thread count changes nothing.
  constexpr int kPlaneChunk = 2048;
  const int n = static_cast<int>(points.size());
  ParallelTasks((n + kPlaneChunk - 1) / kPlaneChunk, threads, [&](int chunk) {
    const int end = std::min(n, (chunk + 1) * kPlaneChunk);
    SurfaceScratch scratch;
    for (int i = chunk * kPlaneChunk; i < end; ++i) ComputeSurface(target, points[i], o, &scratch);
  });
}

namespace {

// Rays that meet a tangent plane at less than ~6 deg (|m . u| below this) have no usable foot on
// it: they keep the partner seen in their own direction (RefineDense's ray-foot association).
constexpr double kMinRayPlaneCos = 0.1;

// The foot of the ray through x (direction u) on the plane m . X = offset: x - (e / m . u) u with
// e = m . x - offset, the point the ray reaches the plane at; x itself when the ray is nearly
// parallel to it.
Vec3 RayFoot(const Vec3& x, const Vec3& u, const Vec3& m, double offset) {
  const double mu = m.dot(u);
  if (std::abs(mu) < kMinRayPlaneCos) return x;
  return x - ((m.dot(x) - offset) / mu) * u;
}

// DenseTarget::borders_hole of the direct points `points` (slots already assigned): whether a bin
// within +-1 of the point's own holds no direct point. The index's bins hold about one point each
// (ProjectiveIndex), so an empty bin next to a point is a direction the direct view returned
// nothing for: a dropout (a face seen near grazing, a surface out of range) or the image's border.
// A tilted-view point of the unsampled surface finds, by direction, the sample next to the hole,
// with a residual of one sign (grid scene 25, noise-free: ~200 points of box faces 1.5-4 mm above
// the floor, each paired with the floor sample in front of the face's base, its residual its
// height; they carried the scene's 0.0021 deg bias, which the test takes to 0.0001 deg).
void MarkHoleBorders(DenseTarget& t, const std::vector<int>& points, int threads) {
  t.borders_hole.resize(t.normal.size(), 0);
  constexpr int kTask = 2048;
  const int n = static_cast<int>(points.size());
  ParallelTasks((n + kTask - 1) / kTask, threads, [&](int task) {
    const int end = std::min(n, (task + 1) * kTask);
    for (int i = task * kTask; i < end; ++i) {
      const int j = points[static_cast<std::size_t>(i)];
      std::array<bool, 9> occupied{};
      t.index.ForEachInWindow(j, 1, [&](int, int da, int db) {
        occupied[static_cast<std::size_t>((db + 1) * 3 + da + 1)] = true;
      });
      const bool hole = std::find(occupied.begin(), occupied.end(), false) != occupied.end();
      t.borders_hole[static_cast<std::size_t>(t.slot[static_cast<std::size_t>(j)])] = hole ? 1 : 0;
    }
  });
}

}  // namespace

DenseResult RefineDense(const Scene& scene, DenseTarget& target, const CalibrationProblem& problem,
                        const State& start, double gate_m, bool estimate_radius,
                        const CalibrationOptions& o) {
  const DenseOptions& dense = o.dense;
  const Points3& D = target.index.points();
  DenseResult out;
  out.state = start;
  const double sin_view = std::sin(kMinDirectViewAngleRad);
  const double huber = o.nls.huber_m;
  const bool with_direct = o.use_direct_in_tilted && estimate_radius;

  // The work is cut into tasks of at most kChunk points of one cloud; every per-task result is
  // kept apart and combined in task order, so nothing depends on the thread count.
  struct Task {
    int scan;
    bool via;
    Eigen::Index begin, end;
  };
  std::vector<Task> tasks;
  for (int k = 0; k < static_cast<int>(scene.scans.size()); ++k)
    for (const bool via : {true, false}) {
      if (!via && !with_direct) continue;
      const Points3& P = via ? scene.scans[k].virtual_points : scene.scans[k].direct_points;
      for (Eigen::Index b = 0; b < P.cols(); b += static_cast<Eigen::Index>(kChunk))
        tasks.push_back({k, via, b, std::min(P.cols(), b + static_cast<Eigen::Index>(kChunk))});
    }
  const int n_tasks = static_cast<int>(tasks.size());
  std::vector<std::vector<Candidate>> candidates(n_tasks);
  std::vector<std::vector<DensePair>> pairs(n_tasks);

  // Association of every tilted-scan point under `state`: candidates by direction, then the
  // tangent planes of the direct points they reached (each computed once), then the tests.
  // A task's cloud (the scan's virtual points or its directly seen ones) and the transform that
  // maps it to B under `model` (H_m H_S or H_S).
  auto points_of = [&](const Task& task) -> const Points3& {
    const SplitScan& s = scene.scans[task.scan];
    return task.via ? s.virtual_points : s.direct_points;
  };
  auto transform_of = [](const Model& model, const Task& task) -> const Mat4& {
    return task.via ? model.scans[task.scan].HH : model.scans[task.scan].H_S;
  };
  auto associate = [&](const State& state) {
    const Model model = MakeModel(scene, state);
    ParallelTasks(n_tasks, o.threads, [&](int ti) {
      const Task& task = tasks[ti];
      const Points3& P = points_of(task);
      const Mat4& T = transform_of(model, task);
      const Eigen::Index stride = task.via ? 1 : dense.tilted_direct_stride;
      std::vector<Candidate>& mine = candidates[ti];
      mine.clear();
      mine.reserve(static_cast<std::size_t>((task.end - task.begin) / stride + 1));
      for (Eigen::Index i = task.begin; i < task.end; ++i) {
        if (i % stride != 0) continue;
        const Vec3 x = Apply(T, Vec3(P.col(i)));
        const int j = target.index.NearestInDirection(x);
        if (j < 0 || (D.col(j) - x).squaredNorm() > 4.0 * gate_m * gate_m) continue;
        mine.push_back({static_cast<int>(i), j});
      }
    });
    // Tangent planes of the direct points reached for the first time: slots in index order,
    // then computed in parallel (ComputeTangentPlanes), and their hole test.
    auto compute_new_planes = [&]() {
      const std::size_t first_slot = target.normal.size();
      constexpr int kQueued = -2;
      for (const auto& c : candidates)
        for (const Candidate& cand : c)
          if (target.slot[cand.target] == DenseTarget::kNotComputed) target.slot[cand.target] = kQueued;
      std::vector<int> todo;
      for (std::size_t j = 0; j < target.slot.size(); ++j)
        if (target.slot[j] == kQueued) {
          target.slot[j] = static_cast<int>(first_slot + todo.size());
          todo.push_back(static_cast<int>(j));
        }
      StageTimer planes_timer("dense: tangent planes");
      ComputeTangentPlanes(target, todo, dense, o.threads);
      MarkHoleBorders(target, todo, o.threads);
    };
    compute_new_planes();
    // The ray-foot association (dense_refinement.hpp): each candidate moves to the direct point
    // seen in the direction of its ray's foot on its first partner's tangent plane. The floor's
    // pairs too: left with the partner in their own direction (which saves the ~40 % more
    // tangent planes the feet reach) the first 20 grid scenes x 4 seeds gave a per-scene median
    // error / bound of 1.47 instead of 1.32 (docs/accuracy.md).
    ParallelTasks(n_tasks, o.threads, [&](int ti) {
      const Task& task = tasks[ti];
      const Points3& P = points_of(task);
      const Mat4& T = transform_of(model, task);
      for (Candidate& cand : candidates[ti]) {
        const int slot = target.slot[cand.target];
        if (!target.usable[slot]) continue;
        const Vec3 v = P.col(cand.point);
        const Vec3 u = T.topLeftCorner<3, 3>() * v / v.norm();
        const Vec3 m = target.normal[slot].cast<double>();
        if (std::abs(m.dot(u)) < kMinRayPlaneCos) continue;
        const int j = target.index.NearestInDirection(
            RayFoot(Apply(T, v), u, m, target.plane_offset[slot]));
        if (j >= 0) cand.target = j;
      }
    });
    compute_new_planes();
    ParallelTasks(n_tasks, o.threads, [&](int ti) {
      const Task& task = tasks[ti];
      const Points3& P = points_of(task);
      const Mat4& T = transform_of(model, task);
      std::vector<DensePair>& kept = pairs[ti];
      kept.clear();
      kept.reserve(candidates[ti].size());
      for (const Candidate& cand : candidates[ti]) {
        const int slot = target.slot[cand.target];
        if (!target.usable[slot] || target.borders_hole[slot]) continue;
        const Vec3 v = P.col(cand.point);
        const Vec3 x = Apply(T, v);
        const Vec3 m = target.normal[slot].cast<double>();
        const Vec3 q = D.col(cand.target);
        // Only surfaces the direct sensor sees at a non-grazing angle (as AssociateAll).
        if (m.dot(-x) < sin_view * x.norm()) continue;
        const Vec3 w = x - q;
        const double along = m.dot(w);
        if (std::abs(along) > gate_m) continue;
        // The tangential distance at the ray's foot, which the point's range noise does not
        // move (at x it would: on a surface seen obliquely the test then cut the noise of the
        // residual itself, at ~|e| tan(incidence) < 0.75 spacing, one-sidedly for a point off its
        // sample's centre).
        if (std::abs(problem.HeightAboveFloor(q)) >= o.select.floor_band_m) {
          const double max_t = dense.tangential_gate_factor * target.spacing[slot];
          const Vec3 u = T.topLeftCorner<3, 3>() * v / v.norm();
          const Vec3 wf = RayFoot(x, u, m, target.plane_offset[slot]) - q;
          const double along_f = m.dot(wf);
          if (wf.squaredNorm() - along_f * along_f > max_t * max_t) continue;
        }
        const double weight = RangeNoiseWeight(v, T.topLeftCorner<3, 3>(), m, q, dense);
        kept.push_back(DensePair{v.cast<float>(), m.cast<float>(), target.jacobian_normal[slot],
                                 target.plane_offset[slot], static_cast<float>(weight),
                                 cand.target, static_cast<short>(task.scan), task.via});
      }
    });
  };

  struct Normal {
    Eigen::Matrix4d A = Eigen::Matrix4d::Zero();
    Eigen::Vector4d b = Eigen::Vector4d::Zero();
  };
  const int k = estimate_radius ? 4 : 3;
  State state = start;
  for (int round = 0; round < dense.rounds; ++round) {
    {
      StageTimer timer("dense: association");
      associate(state);
    }
    std::size_t total = 0;
    for (const auto& p : pairs) total += p.size();
    if (total == 0) {
      out.message = "no point of the tilted scans lies on the direct surface";
      return out;
    }
    for (int it = 0; it < dense.iterations; ++it) {
      const Model model = MakeModel(scene, state);
      std::vector<Normal> part(n_tasks);
      ParallelTasks(n_tasks, o.threads, [&](int ti) {
        Eigen::Matrix<double, 1, 4> J;
        for (const DensePair& p : pairs[ti]) {
          const double e = Evaluate(model, p, &J);
          const double w = p.weight * HuberWeight(e, huber);
          part[ti].A.noalias() += w * J.transpose() * J;
          part[ti].b.noalias() += w * e * J.transpose();
        }
      });
      Normal sum;
      for (const Normal& n : part) sum.A += n.A, sum.b += n.b;
      const Eigen::MatrixXd A = sum.A.topLeftCorner(k, k);
      const Eigen::LDLT<Eigen::MatrixXd> ldlt(A);
      if (ldlt.info() != Eigen::Success || !ldlt.isPositive()) {
        out.message = "the dense normal equations are singular";
        return out;
      }
      const Eigen::VectorXd delta = ldlt.solve(-sum.b.head(k));
      if (!delta.allFinite()) {
        out.message = "the dense step is not finite";
        return out;
      }
      state.plane = geometry::PlanePlus(state.plane, delta.head<3>());
      if (estimate_radius) state.r += delta(3);
      ++out.iterations;
    }
  }

  // Residuals, bread and meat at the final state, robustified as Ceres does for stage 6
  // (sqrt of the Huber weight scales the residual and its row). Clusters: tiles of the direct
  // scan's image. Pairs that share a direct point share its noise, and neighbouring pairs share
  // more (overlapping neighbourhoods give the tangent planes), so the sandwich sums the scores
  // of a tile before squaring them: any correlation within a tile is then counted.
  StageTimer timer("dense: covariance");
  const Model model = MakeModel(scene, state);
  std::vector<double> res;
  std::vector<Eigen::Vector4d> tile_score;
  Eigen::Matrix4d JtJ = Eigen::Matrix4d::Zero();
  Eigen::Matrix<double, 1, 4> J;
  for (const auto& task_pairs : pairs)
    for (const DensePair& p : task_pairs) {
      const double e = Evaluate(model, p, &J);
      const double sw = std::sqrt(p.weight * HuberWeight(e, huber));
      res.push_back(std::abs(e));
      const int tile = target.index.Tile(p.target, dense.cluster_tile_bins);
      if (tile >= static_cast<int>(tile_score.size()))
        tile_score.resize(static_cast<std::size_t>(tile) + 1, Eigen::Vector4d::Zero());
      tile_score[tile] += (sw * e) * (sw * J).transpose();
      JtJ.noalias() += (sw * J).transpose() * (sw * J);
      ++(p.via ? out.virtual_pairs : out.tilted_direct_pairs);
    }
  Eigen::Matrix4d meat = Eigen::Matrix4d::Zero();
  for (const Eigen::Vector4d& g : tile_score) meat.noalias() += g * g.transpose();
  const Eigen::MatrixXd bread_k = JtJ.topLeftCorner(k, k);
  const Eigen::LDLT<Eigen::MatrixXd> ldlt(bread_k);
  if (ldlt.info() != Eigen::Success || !ldlt.isPositive()) {
    out.message = "the dense information matrix is singular";
    return out;
  }
  const Eigen::MatrixXd bread = ldlt.solve(Eigen::MatrixXd::Identity(k, k));
  const Eigen::MatrixXd sandwich = bread * meat.topLeftCorner(k, k) * bread;
  Covariance& cov = out.covariance;
  cov.tangent.topLeftCorner(k, k) = sandwich;
  Eigen::MatrixXd P = Eigen::MatrixXd::Zero(k + 1, k);
  P.topLeftCorner<3, 2>() = geometry::SpherePlusJacobian(state.plane.n);
  P.bottomRightCorner(k - 2, k - 2).setIdentity();
  cov.ambient.topLeftCorner(k + 1, k + 1) = P * sandwich * P.transpose();
  cov.ok = cov.tangent.allFinite() && cov.ambient.allFinite();

  out.stats = solvers::ComputeStats(std::move(res));
  if (o.misfit.enabled) {
    StageTimer misfit_timer("dense: model misfit");
    out.misfit = CheckModelMisfit(scene, problem, model, pairs, target, k, huber, o);
  }
  out.state = state;
  out.ok = true;
  return out;
}

}  // namespace mirrorcal::calib::internal
