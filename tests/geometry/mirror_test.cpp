#include "mirrorcal/geometry/mirror.hpp"

#include <gtest/gtest.h>

#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/metrics.hpp"
#include "test_util.hpp"

namespace mirrorcal::geometry {
namespace {

constexpr int kTrials = 200;

TEST(ReflectionMatrix, IsInvolutionWithDeterminantMinusOne) {
  std::mt19937_64 rng(1);
  for (int i = 0; i < kTrials; ++i) {
    const Mat4 H = ReflectionMatrix(test::RandomPlane(rng));
    EXPECT_LT((H * H - Mat4::Identity()).norm(), 1e-12);
    EXPECT_NEAR((H.topLeftCorner<3, 3>().determinant()), -1.0, 1e-12);
    EXPECT_LT((H.topLeftCorner<3, 3>().transpose() * H.topLeftCorner<3, 3>() - Mat3::Identity())
                  .norm(),
              1e-12);
  }
}

TEST(ReflectionMatrix, FixesPointsOfItsPlaneAndMapsToMirrorImage) {
  std::mt19937_64 rng(2);
  for (int i = 0; i < kTrials; ++i) {
    const Plane plane = test::RandomPlane(rng);
    const Mat4 H = ReflectionMatrix(plane);
    const Vec3 on = plane.Project(test::RandomPoint(rng));
    EXPECT_LT((Apply(H, on) - on).norm(), 1e-12);
    // A point at signed distance s maps to the point at -s along the normal: the mirror image.
    const Vec3 p = test::RandomPoint(rng);
    const Vec3 q = Apply(H, p);
    EXPECT_NEAR(plane.SignedDistance(q), -plane.SignedDistance(p), 1e-12);
    EXPECT_LT((plane.Project(q) - plane.Project(p)).norm(), 1e-12);
    EXPECT_LT((Reflect(plane, p) - q).norm(), 1e-12);
  }
}

TEST(ReflectionMatrix, MatchesThePaperWithTheTypoCorrected) {
  // n = (a, b, c); entry (row 1, col 3) is -2ac, not the printed -2ac - 2ad.
  const Plane plane = MakePlane(Vec3(0.3, -0.5, 0.8), 0.7);
  const double a = plane.n.x(), b = plane.n.y(), c = plane.n.z(), d = plane.d;
  Mat4 expected;
  expected << 1 - 2 * a * a, -2 * a * b, -2 * a * c, -2 * a * d,  //
      -2 * a * b, 1 - 2 * b * b, -2 * b * c, -2 * b * d,          //
      -2 * a * c, -2 * b * c, 1 - 2 * c * c, -2 * c * d,          //
      0, 0, 0, 1;
  EXPECT_LT((ReflectionMatrix(plane) - expected).norm(), 1e-15);
  EXPECT_GT(std::abs(ReflectionMatrix(plane)(0, 2) - (-2 * a * c - 2 * a * d)), 0.1);
}

TEST(ReflectionMatrix, DefaultCellMirror) {
  // Plane x = -1.2 m in B: a point 0.3 m in front of the mirror appears 0.3 m behind it.
  const Plane mirror{Vec3::UnitX(), 1.2};
  EXPECT_LT((Reflect(mirror, Vec3(-0.9, 0.1, 2.1)) - Vec3(-1.5, 0.1, 2.1)).norm(), 1e-15);
}

TEST(Plane, CanonicalKeepsSensorOnPositiveSide) {
  const Plane p{-Vec3::UnitX(), -1.2};
  const Plane c = p.Canonical();
  EXPECT_GE(c.d, 0.0);
  EXPECT_GT(c.SignedDistance(Vec3::Zero()), 0.0);
  EXPECT_LT((ReflectionMatrix(p) - ReflectionMatrix(c)).norm(), 1e-15);
}

TEST(Plane, MakePlaneRejectsZeroNormal) {
  EXPECT_THROW(MakePlane(Vec3::Zero(), 1.0), LogicError);
  EXPECT_THROW(MakePlane(Vec3(std::nan(""), 0, 1), 1.0), LogicError);
}

TEST(PlaneThroughPoints, RecoversPlaneAndRejectsCollinear) {
  std::mt19937_64 rng(3);
  for (int i = 0; i < kTrials; ++i) {
    const Plane plane = test::RandomPlane(rng);
    const Vec3 p0 = plane.Project(test::RandomPoint(rng));
    const Vec3 p1 = plane.Project(test::RandomPoint(rng));
    const Vec3 p2 = plane.Project(test::RandomPoint(rng));
    const auto est = PlaneThroughPoints(p0, p1, p2);
    ASSERT_TRUE(est.has_value());
    EXPECT_LT(ComputeMirrorError(*est, plane).normal_angle_rad, 1e-6);
    EXPECT_LT(ComputeMirrorError(*est, plane).offset_m, 1e-6);
  }
  EXPECT_FALSE(PlaneThroughPoints(Vec3(0, 0, 0), Vec3(1, 1, 1), Vec3(2, 2, 2)).has_value());
  EXPECT_FALSE(PlaneThroughPoints(Vec3(1, 2, 3), Vec3(1, 2, 3), Vec3(0, 0, 1)).has_value());
}

TEST(PlaneFromCorrespondence, OnePointFixesTheReflection) {
  std::mt19937_64 rng(4);
  for (int i = 0; i < kTrials; ++i) {
    const Plane plane = test::RandomPlane(rng).Canonical();
    const Vec3 v = test::RandomPoint(rng);
    const Vec3 p = Reflect(plane, v);
    if ((v - p).norm() < 1e-3) continue;
    const auto est = PlaneFromCorrespondence(v, p);
    ASSERT_TRUE(est.has_value());
    EXPECT_LT((ReflectionMatrix(*est) - ReflectionMatrix(plane)).norm(), 1e-9);
  }
  // A point on the mirror is its own image: no hypothesis.
  EXPECT_FALSE(PlaneFromCorrespondence(Vec3(1, 2, 3), Vec3(1, 2, 3)).has_value());
}

TEST(NearestReflection, RecoversPlaneFromPerturbedReflection) {
  std::mt19937_64 rng(5);
  for (int i = 0; i < kTrials; ++i) {
    const Plane plane = test::RandomPlane(rng).Canonical();
    const Mat4 H = ReflectionMatrix(plane);
    // Exact reflection: exact recovery and zero residual.
    const auto exact = NearestReflection(H);
    ASSERT_TRUE(exact.has_value());
    EXPECT_LT((ReflectionMatrix(exact->plane) - H).norm(), 1e-9);
    EXPECT_LT(exact->rotation_residual, 1e-9);
    EXPECT_LT(exact->translation_residual, 1e-9);
    // A small rigid perturbation composed with it (what ICP on a pre-reflected cloud returns):
    // the projected plane stays within the size of the perturbation.
    const double eps = 1e-4;
    const Mat4 dT = MakeTransform(test::RandomRotation(rng, eps), eps * test::RandomUnit(rng));
    const auto approx = NearestReflection(dT * H);
    ASSERT_TRUE(approx.has_value());
    const MirrorError e = ComputeMirrorError(approx->plane, plane);
    EXPECT_LT(e.normal_angle_rad, 2 * eps);
    EXPECT_LT(e.offset_m, 2 * eps * (1.0 + std::abs(plane.d)));
    EXPECT_GT(approx->rotation_residual + approx->translation_residual, 0.0);
  }
}

TEST(NearestReflection, RejectsProperMotion) {
  EXPECT_FALSE(NearestReflection(Mat4::Identity()).has_value());
  Mat4 bad = ReflectionMatrix(Plane{Vec3::UnitX(), 1.0});
  bad(0, 0) = std::nan("");
  EXPECT_FALSE(NearestReflection(bad).has_value());
}

TEST(MirrorRectangle, RayIntersection) {
  MirrorRectangle m;
  m.center = Vec3(-1.2, 0.0, 1.1);
  m.normal = Vec3::UnitX();
  m.u = Vec3::UnitY();
  m.half_width = 0.45;
  m.half_height = 0.6;
  const auto s = m.IntersectRay(Vec3::Zero(), Vec3(-1.2, 0.0, 1.1).normalized());
  ASSERT_TRUE(s.has_value());
  EXPECT_NEAR(*s, Vec3(-1.2, 0.0, 1.1).norm(), 1e-12);
  EXPECT_FALSE(m.IntersectRay(Vec3::Zero(), Vec3(-1.2, 0.0, 2.0).normalized()).has_value());
  EXPECT_TRUE(m.IntersectRay(Vec3::Zero(), Vec3(-1.2, 0.0, 1.75).normalized(), 0.1).has_value());
  EXPECT_FALSE(m.IntersectRay(Vec3::Zero(), Vec3(1.0, 0.0, 0.0)).has_value());
}

// The classifier against its definition: a point went via the mirror when the segment from the
// origin to it crosses the rectangle shrunk by the margin; directly when it misses the grown
// one; in between it is ambiguous. Random rays around the default cell's mirror.
TEST(ClassifyRay, MatchesTheSegmentCrossingDefinition) {
  MirrorRectangle m;
  m.center = Vec3(-1.2, 0.0, 1.1);
  m.normal = Vec3(1.0, 0.0, 0.05).normalized();
  m.u = Vec3::UnitY();
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const double margin = 0.06;
  int counts[3] = {0, 0, 0};
  for (int trial = 0; trial < 20000; ++trial) {
    const Vec3 origin(0.05 * u(rng), 0.05 * u(rng), 0.05 * u(rng));
    const Vec3 point(-1.2 - 1.5 * u(rng), 1.2 * u(rng), 1.1 + 1.4 * u(rng));
    const Vec3 dir = (point - origin).normalized();
    const double len = (point - origin).norm();
    const auto outer = m.IntersectRay(origin, dir, margin);
    const auto inner = m.IntersectRay(origin, dir, -margin);
    RayPath expected = RayPath::kDirect;
    if (outer && *outer < len) expected = (inner && *inner < len) ? RayPath::kViaMirror : RayPath::kAmbiguous;
    const RayPath got = ClassifyRay(m, origin, point, margin);
    ASSERT_EQ(got, expected) << "trial " << trial;
    EXPECT_EQ(RayClassifier(m, origin, margin)(point), got);
    ++counts[static_cast<int>(got)];
    // Without a margin nothing is ambiguous, and the shrunk/grown tests coincide.
    EXPECT_NE(ClassifyRay(m, origin, point), RayPath::kAmbiguous);
  }
  // Each outcome occurs in the sample (the test would be vacuous otherwise).
  EXPECT_GT(counts[static_cast<int>(RayPath::kDirect)], 1000);
  EXPECT_GT(counts[static_cast<int>(RayPath::kViaMirror)], 1000);
  EXPECT_GT(counts[static_cast<int>(RayPath::kAmbiguous)], 100);
}

TEST(ClassifyRay, EdgeCases) {
  MirrorRectangle m;
  m.center = Vec3(-1.2, 0.0, 1.1);
  m.normal = Vec3::UnitX();
  m.u = Vec3::UnitY();
  const Vec3 behind = Vec3(-2.0, 0.0, 1.8);  // through the mirror centre region, beyond the plane
  EXPECT_EQ(ClassifyRay(m, Vec3::Zero(), behind), RayPath::kViaMirror);
  // The same ray ending before the mirror: seen directly.
  EXPECT_EQ(ClassifyRay(m, Vec3::Zero(), 0.5 * behind), RayPath::kDirect);
  // Away from the mirror, parallel to its plane, and a point at the origin.
  EXPECT_EQ(ClassifyRay(m, Vec3::Zero(), Vec3(2.0, 0.0, 1.0)), RayPath::kDirect);
  EXPECT_EQ(ClassifyRay(m, Vec3::Zero(), Vec3(0.0, 1.0, 1.0)), RayPath::kDirect);
  EXPECT_EQ(ClassifyRay(m, Vec3::Zero(), Vec3::Zero()), RayPath::kDirect);
  EXPECT_THROW(ClassifyRay(m, Vec3::Zero(), behind, -0.01), LogicError);
}

}  // namespace
}  // namespace mirrorcal::geometry
