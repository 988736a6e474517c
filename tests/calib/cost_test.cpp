// The Ceres cost functors' automatic Jacobians against central differences, and their values
// against the geometry module's H_m H_S (the model of Eq. (2) of the paper).
#include "cost.hpp"

#include <gtest/gtest.h>

#include <random>

#include "mirrorcal/geometry/mirror.hpp"
#include "mirrorcal/geometry/tilt.hpp"

namespace mirrorcal::calib {
namespace {

struct Sample {
  Vec3 v, q, nq, n;
  double theta, d, r;
};

Sample RandomSample(std::mt19937_64& rng) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Sample s;
  s.v = Vec3(u(rng), u(rng), 2.0 + u(rng));
  s.q = Vec3(u(rng), u(rng), 2.0 + u(rng));
  s.nq = Vec3(u(rng), u(rng), u(rng)).normalized();
  s.n = Vec3(1.0 + 0.2 * u(rng), 0.2 * u(rng), 0.2 * u(rng)).normalized();
  s.theta = 0.9 * u(rng);
  s.d = 1.2 + 0.1 * u(rng);
  s.r = 0.06 + 0.01 * u(rng);
  return s;
}

TEST(VirtualPointCost, ValueMatchesGeometryModel) {
  std::mt19937_64 rng(61);
  for (int i = 0; i < 100; ++i) {
    const Sample s = RandomSample(rng);
    std::unique_ptr<ceres::CostFunction> cost(
        VirtualPointCost::Create(s.v, s.theta, LocalSurface{s.q, s.nq}));
    const double* params[] = {s.n.data(), &s.d, &s.r};
    double e = 0.0;
    ASSERT_TRUE(cost->Evaluate(params, &e, nullptr));
    const Vec3 real = Apply(geometry::ReflectionMatrix(geometry::Plane{s.n, s.d}) *
                                geometry::TiltTransform(s.theta, s.r),
                            s.v);
    EXPECT_NEAR(e, s.nq.dot(real - s.q), 1e-12);
  }
}

TEST(VirtualPointCost, AutomaticJacobianMatchesCentralDifferences) {
  std::mt19937_64 rng(62);
  const double h = 1e-6;
  for (int i = 0; i < 100; ++i) {
    const Sample s = RandomSample(rng);
    std::unique_ptr<ceres::CostFunction> cost(
        VirtualPointCost::Create(s.v, s.theta, LocalSurface{s.q, s.nq}));
    Vec3 n = s.n;
    double d = s.d, r = s.r;
    const double* params[] = {n.data(), &d, &r};
    double e = 0.0, Jn[3], Jd[1], Jr[1];
    double* jac[] = {Jn, Jd, Jr};
    ASSERT_TRUE(cost->Evaluate(params, &e, jac));
    auto eval = [&](const Vec3& nn, double dd, double rr) {
      const double* p[] = {nn.data(), &dd, &rr};
      double out = 0.0;
      cost->Evaluate(p, &out, nullptr);
      return out;
    };
    for (int k = 0; k < 3; ++k) {
      Vec3 np = n, nm = n;
      np(k) += h;
      nm(k) -= h;
      EXPECT_NEAR(Jn[k], (eval(np, d, r) - eval(nm, d, r)) / (2 * h), 1e-6);
    }
    EXPECT_NEAR(Jd[0], (eval(n, d + h, r) - eval(n, d - h, r)) / (2 * h), 1e-6);
    EXPECT_NEAR(Jr[0], (eval(n, d, r + h) - eval(n, d, r - h)) / (2 * h), 1e-6);
  }
}

TEST(TiltedDirectPointCost, ValueAndJacobian) {
  std::mt19937_64 rng(63);
  const double h = 1e-6;
  for (int i = 0; i < 100; ++i) {
    const Sample s = RandomSample(rng);
    std::unique_ptr<ceres::CostFunction> cost(
        TiltedDirectPointCost::Create(s.v, s.theta, LocalSurface{s.q, s.nq}));
    double r = s.r, e = 0.0, Jr[1];
    const double* params[] = {&r};
    double* jac[] = {Jr};
    ASSERT_TRUE(cost->Evaluate(params, &e, jac));
    EXPECT_NEAR(e, s.nq.dot(Apply(geometry::TiltTransform(s.theta, s.r), s.v) - s.q), 1e-12);
    auto eval = [&](double rr) {
      const double* p[] = {&rr};
      double out = 0.0;
      cost->Evaluate(p, &out, nullptr);
      return out;
    };
    EXPECT_NEAR(Jr[0], (eval(r + h) - eval(r - h)) / (2 * h), 1e-7);
    // Analytically: d(H_S p)/dr = (-sin t, 0, -(1 - cos t)).
    EXPECT_NEAR(Jr[0], s.nq.dot(Vec3(-std::sin(s.theta), 0.0, -(1.0 - std::cos(s.theta)))), 1e-12);
  }
}

}  // namespace
}  // namespace mirrorcal::calib
