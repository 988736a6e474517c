#include "mirrorcal/geometry/manifold.hpp"

#include <gtest/gtest.h>

#include "test_util.hpp"

namespace mirrorcal::geometry {
namespace {

TEST(SphereManifold, PlusZeroIsIdentity) {
  std::mt19937_64 rng(21);
  for (int i = 0; i < 200; ++i) {
    const Vec3 x = test::RandomUnit(rng);
    EXPECT_LT((SpherePlus(x, Vec2::Zero()) - x).norm(), 1e-15);
  }
  // Edge cases at and near the poles where the Householder vector changes sign.
  for (const Vec3& x : {Vec3(0, 0, 1), Vec3(0, 0, -1), Vec3(1e-9, 0, 1).normalized(),
                        Vec3(1, 0, 0), Vec3(0, 1, -1e-14).normalized()}) {
    EXPECT_LT((SpherePlus(x, Vec2::Zero()) - x).norm(), 1e-15);
  }
}

TEST(SphereManifold, MinusInvertsPlusAndMovesByTheGeodesicAngle) {
  std::mt19937_64 rng(22);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int i = 0; i < 500; ++i) {
    const Vec3 x = test::RandomUnit(rng);
    const Vec2 delta(u(rng), u(rng));
    const Vec3 y = SpherePlus(x, delta);
    EXPECT_NEAR(y.norm(), 1.0, 1e-14);
    EXPECT_NEAR(std::acos(std::clamp(x.dot(y), -1.0, 1.0)), delta.norm(), 1e-7);
    EXPECT_LT((SphereMinus(y, x) - delta).norm(), 1e-9);
    // Plus(x, Minus(y, x)) = y for arbitrary y.
    const Vec3 z = test::RandomUnit(rng);
    if (x.dot(z) > -0.999) {
      EXPECT_LT((SpherePlus(x, SphereMinus(z, x)) - z).norm(), 1e-9);
    }
  }
  const Vec3 pole(0, 0, 1);
  EXPECT_LT(SphereMinus(pole, pole).norm(), 1e-15);
}

TEST(SphereManifold, JacobianIsAnOrthonormalTangentBasis) {
  std::mt19937_64 rng(23);
  const double h = 1e-6;
  for (int i = 0; i < 100; ++i) {
    const Vec3 x = test::RandomUnit(rng);
    const Eigen::Matrix<double, 3, 2> J = SpherePlusJacobian(x);
    EXPECT_LT((J.transpose() * J - Eigen::Matrix2d::Identity()).norm(), 1e-12);
    EXPECT_LT((J.transpose() * x).norm(), 1e-12);
    for (int k = 0; k < 2; ++k) {
      const Vec2 e = Vec2::Unit(k) * h;
      const Vec3 num = (SpherePlus(x, e) - SpherePlus(x, -e)) / (2 * h);
      EXPECT_LT((num - J.col(k)).norm(), 1e-8);
    }
  }
}

TEST(PlaneManifold, PlusMinusRoundTrip) {
  std::mt19937_64 rng(24);
  std::uniform_real_distribution<double> u(-0.5, 0.5);
  for (int i = 0; i < 200; ++i) {
    const Plane x = test::RandomPlane(rng);
    const Vec3 delta(u(rng), u(rng), u(rng));
    const Plane y = PlanePlus(x, delta);
    EXPECT_LT((PlaneMinus(y, x) - delta).norm(), 1e-9);
    EXPECT_LT(PlaneMinus(x, x).norm(), 1e-15);
  }
}

}  // namespace
}  // namespace mirrorcal::geometry
