#include "mirrorcal/geometry/glass.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "mirrorcal/geometry/mirror.hpp"

namespace mirrorcal::geometry {
namespace {

// Refraction of the unit direction w at an interface with unit normal m facing the incoming ray
// (m.w < 0), eta = n_from / n_to (Pharr et al., "Physically Based Rendering", Sec. 8.2).
Vec3 Refract(const Vec3& w, const Vec3& m, double eta) {
  const double cos1 = -m.dot(w);
  const double cos2 = std::sqrt(1.0 - eta * eta * (1.0 - cos1 * cos1));
  return eta * w + (eta * cos1 - cos2) * m;
}

struct Traced {
  Vec3 measured_virtual;  // where the sensor places the return: o + (optical path) u
  Vec3 real;              // the surface point the return came from
};

// A second-surface mirror traced interface by interface, independently of the closed form
// under test (and of the simulator's, datasets/src/simulator.cpp ReflectAtMirror): the front
// face front.n . x + front.d = 0 with the sensor on its positive side, the reflecting layer at
// signed distance -t behind it. The ray o + s u meets the front face, refracts, crosses to the
// layer, reflects, crosses back, refracts out and travels `exit_length` to the real surface.
// The optical path counts the glass group_index times.
Traced Trace(const Plane& front, const MirrorGlass& g, const Vec3& o, const Vec3& u,
             double exit_length) {
  const Vec3& n = front.n;
  const double s = -front.SignedDistance(o) / n.dot(u);
  const Vec3 p_front = o + s * u;
  const Vec3 in = Refract(u, n, 1.0 / g.refractive_index);
  const double a = -g.thickness_m / n.dot(in);  // to the plane n.x + d = -t
  const Vec3 p_back = p_front + a * in;
  const Vec3 up = in - 2.0 * n.dot(in) * n;
  const double b = g.thickness_m / n.dot(up);  // back to n.x + d = 0
  const Vec3 p_exit = p_back + b * up;
  const Vec3 out = Refract(up, -n, g.refractive_index);
  Traced t;
  t.real = p_exit + exit_length * out;
  t.measured_virtual = o + (s + g.group_index * (a + b) + exit_length) * u;
  return t;
}

// A random front face, an optical centre on its positive side, and a ray hitting it at an
// incidence angle of at most max_incidence_rad.
struct RandomSetup {
  Plane front;
  Vec3 o, u;
};
RandomSetup Random(std::mt19937_64& rng, double max_incidence_rad) {
  std::normal_distribution<double> gauss;
  std::uniform_real_distribution<double> uni(0.0, 1.0);
  RandomSetup r;
  r.front.n = Vec3(gauss(rng), gauss(rng), gauss(rng)).normalized();
  r.front.d = 4.0 * uni(rng) - 2.0;
  const Vec3 foot = -r.front.d * r.front.n;
  r.o = foot + (0.3 + 3.0 * uni(rng)) * r.front.n;
  const Vec3 e1 = r.front.n.unitOrthogonal(), e2 = r.front.n.cross(e1);
  const double incidence = max_incidence_rad * uni(rng), azimuth = 2.0 * M_PI * uni(rng);
  r.u = (-std::cos(incidence) * r.front.n +
         std::sin(incidence) * (std::cos(azimuth) * e1 + std::sin(azimuth) * e2))
            .normalized();
  return r;
}

TEST(SecondSurface, CorrectedVirtualPointReflectsToTheRealHit) {
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> uni(0.0, 1.0);
  for (int trial = 0; trial < 2000; ++trial) {
    const RandomSetup r = Random(rng, 89.0 * M_PI / 180.0);
    MirrorGlass g;
    g.thickness_m = 0.02 * uni(rng) + 1e-5;
    g.refractive_index = 1.0 + 1.5 * uni(rng);
    g.group_index = g.refractive_index + 0.1 * uni(rng);
    const Traced t = Trace(r.front, g, r.o, r.u, 0.1 + 3.0 * uni(rng));
    const Vec3 corrected = CorrectSecondSurface(r.o, t.measured_virtual, r.front.n, g);
    ASSERT_LT((Reflect(r.front, corrected) - t.real).norm(), 1e-9) << "trial " << trial;
    // Without the correction the first-surface model errs by |Delta| (millimetres here).
    if (g.thickness_m > 1e-3) {
      EXPECT_GT((Reflect(r.front, t.measured_virtual) - t.real).norm(), 1e-4);
    }
  }
}

TEST(SecondSurface, DependsOnTheNormalOnlyAndNotOnItsSignOrOffset) {
  std::mt19937_64 rng(12);
  const MirrorGlass g{0.004, 1.5, 1.52, std::nullopt};
  for (int trial = 0; trial < 200; ++trial) {
    const RandomSetup r = Random(rng, 80.0 * M_PI / 180.0);
    const Vec3 delta = SecondSurfaceOffset(r.u, r.front.n, g);
    EXPECT_LT((SecondSurfaceOffset(r.u, -r.front.n, g) - delta).norm(), 1e-15);
    // The same ray and normal against a face 0.5 m farther: the same offset, and it still maps
    // the traced virtual point to the real one.
    Plane farther = r.front;
    farther.d -= 0.5 * std::copysign(1.0, r.front.n.dot(r.o) + r.front.d);
    const Traced t = Trace(farther, g, r.o, r.u, 1.0);
    EXPECT_LT((Reflect(farther, t.measured_virtual + delta) - t.real).norm(), 1e-9);
  }
}

TEST(SecondSurface, ZeroThicknessIsTheIdentity) {
  std::mt19937_64 rng(13);
  const MirrorGlass first_surface{0.0, 1.5, 1.5, std::nullopt};
  for (int trial = 0; trial < 100; ++trial) {
    const RandomSetup r = Random(rng, 85.0 * M_PI / 180.0);
    const Vec3 p = r.o + 2.0 * r.u;
    EXPECT_EQ(CorrectSecondSurface(r.o, p, r.front.n, first_surface), p);
    EXPECT_EQ(SecondSurfaceOffset(r.u, r.front.n, first_surface), Vec3::Zero());
  }
  // The optical centre itself (no ray) is left alone.
  const MirrorGlass g{0.004, 1.5, 1.5, std::nullopt};
  EXPECT_EQ(CorrectSecondSurface(Vec3(1, 2, 3), Vec3(1, 2, 3), Vec3::UnitX(), g), Vec3(1, 2, 3));
}

TEST(SecondSurface, NormalIncidenceIsAPureRangeShift) {
  // cos_i = cos_t = 1: the ray is along -n, no sideways shift; the range reads 2 n_g t long.
  const MirrorGlass g{0.004, 1.5, 1.53, std::nullopt};
  const Vec3 u(0.0, 0.0, 1.0), n(0.0, 0.0, -1.0);
  const Vec3 delta = SecondSurfaceOffset(u, n, g);
  EXPECT_NEAR(delta.x(), 0.0, 1e-15);
  EXPECT_NEAR(delta.y(), 0.0, 1e-15);
  EXPECT_NEAR(delta.z(), -2.0 * 1.53 * 0.004, 1e-15);
}

TEST(SecondSurface, GrazingIncidenceStaysFiniteAndExact) {
  // cos_i -> 0: the refracted ray keeps cos_t = sqrt(1 - 1 / n^2) > 0 for n > 1, so the offset
  // is finite and the trace still agrees.
  const MirrorGlass g{0.004, 1.5, 1.5, std::nullopt};
  const Plane front{Vec3::UnitZ(), -1.0};  // z = 1; the optical centre above it
  const Vec3 o(0.0, 0.0, 1.5);
  for (const double cos_i : {1e-3, 1e-6, 1e-9}) {
    const Vec3 u = Vec3(std::sqrt(1.0 - cos_i * cos_i), 0.0, -cos_i);
    const Vec3 delta = SecondSurfaceOffset(u, front.n, g);
    ASSERT_TRUE(delta.allFinite());
    const double cos_t = std::sqrt(1.0 - (1.0 - cos_i * cos_i) / (1.5 * 1.5));
    // Along the face (1 / n - n_g) sin_i, along the normal n_g cos_i, times 2 t / cos_t.
    const double sin_i = std::sqrt(1.0 - cos_i * cos_i);
    EXPECT_NEAR(delta.norm(),
                2.0 * 0.004 / cos_t * std::hypot((1.0 / 1.5 - 1.5) * sin_i, 1.5 * cos_i), 1e-15);
    if (cos_i >= 1e-3) {  // the trace's front hit is 0.5 / cos_i away: rounding grows with it
      const Traced t = Trace(front, g, o, u, 0.5);
      EXPECT_LT((Reflect(front, t.measured_virtual + delta) - t.real).norm(), 1e-9) << cos_i;
    }
  }
}

TEST(SecondSurface, ValidateNamesTheField) {
  EXPECT_EQ(MirrorGlass{}.Validate(), "");
  EXPECT_EQ(MirrorGlass({-0.001, 1.5, 1.5, std::nullopt}).Validate().rfind("thickness_mm:", 0), 0u);
  EXPECT_EQ(MirrorGlass({0.004, 0.9, 1.5, std::nullopt}).Validate().rfind("refractive_index:", 0), 0u);
  EXPECT_EQ(MirrorGlass({0.004, 1.5, NAN, std::nullopt}).Validate().rfind("group_index:", 0), 0u);
}

// The thickness tolerance: the datasheet's when given, else EN 572-2's for float glass of the
// nominal thickness (+-0.2 mm to 6 mm, +-0.3 to 12, +-0.5 to 15, +-1 above); its std is the
// band read as uniform, tol / sqrt(3); a first-surface mirror has none.
TEST(SecondSurface, ThicknessToleranceDefaultsToEn572) {
  struct Case {
    double thickness_mm, tolerance_mm;
  };
  for (const Case& c : {Case{2, 0.2}, Case{4, 0.2}, Case{6, 0.2}, Case{8, 0.3}, Case{12, 0.3},
                        Case{15, 0.5}, Case{19, 1.0}, Case{25, 1.0}, Case{1, 0.2}}) {
    const MirrorGlass g{c.thickness_mm * 1e-3, 1.5, 1.5, std::nullopt};
    EXPECT_NEAR(g.ThicknessTolerance(), c.tolerance_mm * 1e-3, 1e-15) << c.thickness_mm;
    EXPECT_NEAR(g.ThicknessStd(), c.tolerance_mm * 1e-3 / std::sqrt(3.0), 1e-15);
  }
  EXPECT_NEAR(MirrorGlass({0.004, 1.5, 1.5, 0.05e-3}).ThicknessTolerance(), 0.05e-3, 1e-15);
  EXPECT_EQ(MirrorGlass({0.004, 1.5, 1.5, 0.0}).ThicknessStd(), 0.0);  // measured: exact
  EXPECT_EQ(MirrorGlass{}.ThicknessTolerance(), 0.0);                  // first-surface
  EXPECT_EQ(MirrorGlass({0.004, 1.5, 1.5, -1e-4}).Validate().rfind("thickness_tolerance_mm:", 0),
            0u);
  EXPECT_EQ(MirrorGlass({0.004, 1.5, 1.5, 0.02}).Validate().rfind("thickness_tolerance_mm:", 0),
            0u);
  EXPECT_EQ(MirrorGlass({0.004, 1.5, 1.5, NAN}).Validate().rfind("thickness_tolerance_mm:", 0),
            0u);
  EXPECT_EQ(MirrorGlass({0.004, 1.5, 1.5, 0.0003}).Validate(), "");
}

}  // namespace
}  // namespace mirrorcal::geometry
