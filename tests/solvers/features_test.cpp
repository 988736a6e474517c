// FPFH and feature matching: invariance to rigid motion, non-invariance to reflection, invalid
// inputs, and matching against brute force.
#include "mirrorcal/solvers/features.hpp"

#include <gtest/gtest.h>

#include <limits>
#include <random>

#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/mirror.hpp"
#include "scene.hpp"

namespace mirrorcal::solvers {
namespace {

// Fraction of source columns whose feature-space match lies within `radius` of the true
// corresponding point (source column i corresponds to target column i).
double MatchRate(const std::vector<std::pair<int, int>>& matches, const Points3& target,
                 double radius, Eigen::Index n) {
  int good = 0;
  for (const auto& [i, j] : matches)
    if ((target.col(i) - target.col(j)).norm() < radius) ++good;
  return static_cast<double>(good) / n;
}

class FpfhTest : public ::testing::Test {
 protected:
  void SetUp() override {
    scene_ = test::MakeCellScene(0.03, 7);
    scene_.points = test::AddNoise(scene_.points, 0.001, 8);
  }
  test::Scene scene_;
};

TEST_F(FpfhTest, InvariantToRigidMotion) {
  const Mat3 R = Eigen::AngleAxisd(0.7, Vec3(1, 2, 3).normalized()).toRotationMatrix();
  const Mat4 T = MakeTransform(R, Vec3(0.3, -1.0, 0.5));
  const FpfhOptions opt;
  std::vector<bool> valid;
  const Features f = ComputeFpfh(scene_.points, scene_.normals, opt, &valid);
  const Features g = ComputeFpfh(Apply(T, scene_.points), R * scene_.normals, opt);
  int close = 0;
  for (Eigen::Index i = 0; i < f.cols(); ++i) {
    ASSERT_TRUE(valid[i]);
    if ((f.col(i) - g.col(i)).norm() < 1e-3f * f.col(i).norm()) ++close;
  }
  // Float rounding can move a neighbour across the radius boundary for a few points.
  EXPECT_GT(close, 0.98 * f.cols());
}

// PCL's pair features (Rusu 2009): with the Darboux frame u = n_s, v = d x u, w = u x v,
// theta = atan2(w.n_t, u.n_t), alpha = v.n_t, phi = u.d / |d|. An improper map R gives
// (Ra) x (Rb) = -R (a x b), so v flips while w = u x v does not: theta and phi are unchanged and
// alpha changes sign. FPFH stores [theta | alpha | phi] in 3 x 11 bins, so a mirror image has
// its alpha sub-histogram reversed.
Features UnmirrorAlpha(Features f) {
  for (Eigen::Index i = 0; i < f.cols(); ++i) f.col(i).segment<11>(11).reverseInPlace();
  return f;
}

TEST(Fpfh, ReflectionReversesTheAlphaSubHistogram) {
  // A chiral surface (random overlapping bumps), moved rigidly and mirrored.
  test::Scene s = test::MakeBumpyScene(0.012, 3);
  s.points = test::AddNoise(s.points, 0.0005, 4);
  const Mat3 R = Eigen::AngleAxisd(0.4, Vec3(0, 0, 1)).toRotationMatrix();
  const Mat4 T = MakeTransform(R, Vec3(0.1, 0.2, 0.0));
  const Mat4 H = geometry::ReflectionMatrix(geometry::Plane{Vec3(1, 0.2, 0.1).normalized(), 1.2});
  FpfhOptions opt;
  opt.radius_m = 0.06;
  const Features f = ComputeFpfh(s.points, s.normals, opt);
  const Features fr = ComputeFpfh(Apply(T, s.points), R * s.normals, opt);
  const Features fm = ComputeFpfh(Apply(H, s.points), H.topLeftCorner<3, 3>() * s.normals, opt);
  const Eigen::Index n = f.cols();
  const Features fu = UnmirrorAlpha(fm);
  int changed = 0, restored = 0;
  for (Eigen::Index i = 0; i < n; ++i) {
    if ((f.col(i) - fm.col(i)).norm() > 0.02f * f.col(i).norm()) ++changed;
    if ((f.col(i) - fu.col(i)).norm() < 1e-3f * f.col(i).norm()) ++restored;
  }
  // Matching: the rigid copy matches (almost) perfectly, the mirror image loses matches, and
  // un-mirroring alpha restores them. The loss is moderate because smooth surfaces are
  // mirror-symmetric to second order, so most alpha histograms are nearly symmetric.
  const double rigid = MatchRate(MatchFeatures(fr, f, false), s.points, 0.03, n);
  const double mirror = MatchRate(MatchFeatures(fm, f, false), s.points, 0.03, n);
  const double unmirrored = MatchRate(MatchFeatures(fu, f, false), s.points, 0.03, n);
  EXPECT_GT(changed, 0.05 * n);
  EXPECT_GT(restored, 0.98 * n);  // float rounding at the radius and bin boundaries aside
  EXPECT_GT(rigid, 0.95);
  EXPECT_LT(mirror, rigid - 0.1) << "rigid " << rigid << " mirror " << mirror;
  EXPECT_GT(unmirrored, 0.95);
}

TEST_F(FpfhTest, IndependentOfThreadCount) {
  FpfhOptions one, two;
  two.threads = 2;
  const Features a = ComputeFpfh(scene_.points, scene_.normals, one);
  const Features b = ComputeFpfh(scene_.points, scene_.normals, two);
  EXPECT_TRUE((a.array() == b.array()).all());
}

// Open3D's definition (Rusu et al. 2009, Eq. 4): the point's own SPFH added to PCL's weighted
// neighbour sum. Each 11-bin sub-histogram then sums to 200, the added part is a histogram
// summing to 100 per sub-histogram, and the result stays invariant to rigid motion and
// independent of the thread count.
TEST_F(FpfhTest, OwnSpfhAddsThePointsSimpleHistogram) {
  FpfhOptions pcl_def, own;
  own.own_spfh = true;
  std::vector<bool> valid;
  const Features a = ComputeFpfh(scene_.points, scene_.normals, pcl_def, &valid);
  const Features b = ComputeFpfh(scene_.points, scene_.normals, own);
  int checked = 0, differ = 0;
  for (Eigen::Index i = 0; i < a.cols(); ++i) {
    if (!valid[i]) continue;
    ++checked;
    for (int k = 0; k < 3; ++k) {
      EXPECT_NEAR(a.col(i).segment<11>(11 * k).sum(), 100.0f, 1e-2f);
      EXPECT_NEAR(b.col(i).segment<11>(11 * k).sum(), 200.0f, 2e-2f);
      const Eigen::Matrix<float, 11, 1> own_part = (b.col(i) - a.col(i)).segment<11>(11 * k);
      EXPECT_GE(own_part.minCoeff(), -1e-4f);
    }
    differ += (b.col(i) - 2.0f * a.col(i)).norm() > 1e-2f * a.col(i).norm();
  }
  EXPECT_GT(checked, 100);
  EXPECT_GT(differ, checked / 2);  // not merely the PCL histogram doubled
  const Mat3 R = Eigen::AngleAxisd(0.7, Vec3(1, 2, 3).normalized()).toRotationMatrix();
  const Features moved = ComputeFpfh(Apply(MakeTransform(R, Vec3(0.3, -1.0, 0.5)), scene_.points),
                                     R * scene_.normals, own);
  int close = 0;
  for (Eigen::Index i = 0; i < b.cols(); ++i)
    close += (b.col(i) - moved.col(i)).norm() < 1e-3f * b.col(i).norm();
  EXPECT_GT(close, 0.98 * b.cols());
  FpfhOptions own2 = own;
  own2.threads = 2;
  EXPECT_TRUE((ComputeFpfh(scene_.points, scene_.normals, own2).array() == b.array()).all());
}

TEST(Fpfh, InvalidPointsAreZeroedAndFlagged) {
  test::Scene s = test::MakeCellScene(0.05, 3);
  const Eigen::Index n = s.points.cols();
  s.points.conservativeResize(3, n + 3);
  s.normals.conservativeResize(3, n + 3);
  s.points.col(n) = Vec3(50, 50, 50);  // isolated: no neighbour within the radius
  s.normals.col(n) = Vec3::UnitZ();
  s.points.col(n + 1) = s.points.col(0);
  s.normals.col(n + 1).setConstant(std::numeric_limits<double>::quiet_NaN());
  s.points.col(n + 2).setConstant(std::numeric_limits<double>::infinity());
  s.normals.col(n + 2) = Vec3::UnitZ();
  std::vector<bool> valid;
  const Features f = ComputeFpfh(s.points, s.normals, FpfhOptions{}, &valid);
  ASSERT_EQ(valid.size(), static_cast<std::size_t>(n + 3));
  EXPECT_TRUE(f.allFinite());
  for (int k = 0; k < 3; ++k) {
    EXPECT_FALSE(valid[n + k]) << k;
    EXPECT_EQ(f.col(n + k).cwiseAbs().maxCoeff(), 0.0f) << k;
  }
  EXPECT_TRUE(valid[0]);
  // Zeroed columns never take part in matching.
  for (const auto& [i, j] : MatchFeatures(f, f, false)) {
    EXPECT_LT(i, n);
    EXPECT_LT(j, n);
  }
}

TEST(Fpfh, OptionsValidateNamesTheField) {
  EXPECT_EQ(FpfhOptions{}.Validate(), "");
  FpfhOptions o;
  o.radius_m = 0.0;
  EXPECT_EQ(o.Validate().rfind("radius_m: ", 0), 0u) << o.Validate();
  // ComputeFpfh, the API boundary, turns it into InputError("<options>", field).
  try {
    ComputeFpfh(Points3::Zero(3, 1), Points3::Zero(3, 1), o);
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_EQ(e.source(), "<options>");
    EXPECT_EQ(e.field(), "radius_m");
  }
  o = FpfhOptions{};
  o.threads = 0;
  EXPECT_EQ(o.Validate().rfind("threads: ", 0), 0u) << o.Validate();
  EXPECT_THROW(ComputeFpfh(Points3(3, 2), Points3(3, 1), FpfhOptions{}), LogicError);
  EXPECT_EQ(ComputeFpfh(Points3(3, 0), Points3(3, 0), FpfhOptions{}).cols(), 0);
}

TEST(MatchFeatures, AgreesWithBruteForce) {
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<float> u(0.0f, 10.0f);
  Features s(33, 300), t(33, 400);
  for (Eigen::Index i = 0; i < s.size(); ++i) s.data()[i] = u(rng);
  for (Eigen::Index i = 0; i < t.size(); ++i) t.data()[i] = u(rng);
  s.col(17).setZero();  // invalid columns are skipped
  t.col(3).setZero();
  auto brute = [](const Features& a, const Features& b, Eigen::Index i) {
    int best = -1;
    float bd = std::numeric_limits<float>::max();
    for (Eigen::Index j = 0; j < b.cols(); ++j) {
      if (b.col(j).isZero()) continue;
      const float d = (a.col(i) - b.col(j)).squaredNorm();
      if (d < bd) bd = d, best = static_cast<int>(j);
    }
    return best;
  };
  const auto all = MatchFeatures(s, t, false);
  ASSERT_EQ(all.size(), 299u);
  for (const auto& [i, j] : all) {
    EXPECT_NE(i, 17);
    EXPECT_EQ(j, brute(s, t, i)) << i;
  }
  const auto mutual = MatchFeatures(s, t, true);
  EXPECT_LT(mutual.size(), all.size());
  EXPECT_FALSE(mutual.empty());
  for (const auto& [i, j] : mutual) {
    EXPECT_EQ(j, brute(s, t, i));
    EXPECT_EQ(i, brute(t, s, j));
  }
  EXPECT_EQ(MatchFeatures(s, t, true), mutual);  // deterministic
  EXPECT_TRUE(MatchFeatures(Features(33, 0), t, true).empty());
}

TEST(MatchFeatures, TheSameMatchesOnAnyNumberOfThreads) {
  // Enough columns (1200) for the queries to be split between two threads.
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<float> u(0.0f, 1.0f);
  Features s(33, 1200), t(33, 1100);
  for (Eigen::Index i = 0; i < s.size(); ++i) s.data()[i] = u(rng);
  for (Eigen::Index i = 0; i < t.size(); ++i) t.data()[i] = u(rng);
  s.col(600).setZero();
  for (const bool mutual : {false, true}) {
    const auto one = MatchFeatures(s, t, mutual, 1);
    ASSERT_FALSE(one.empty());
    EXPECT_EQ(MatchFeatures(s, t, mutual, 2), one) << mutual;
    EXPECT_EQ(MatchFeatures(s, t, mutual, 3), one) << mutual;
  }
  EXPECT_EQ(MatchFeatures(s, t, false, 2).size(), 1199u);
}

}  // namespace
}  // namespace mirrorcal::solvers
