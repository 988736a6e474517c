// ReflectionRansac, RigidRansac and RigidIcp against synthetic ground truth.
#include "mirrorcal/solvers/ransac.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>
#include <string>

#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/metrics.hpp"
#include "mirrorcal/solvers/features.hpp"
#include "mirrorcal/solvers/reflection_icp.hpp"
#include "mirrorcal/solvers/rigid_icp.hpp"
#include "scene.hpp"

namespace mirrorcal::solvers {
namespace {


// The nominal mirror of the default cell and a true mirror 12 deg and 50 mm away from it.
geometry::Plane PriorPlane() { return geometry::Plane{Vec3::UnitX(), 1.2}; }
geometry::Plane TruePlane() {
  const Vec3 n = Eigen::AngleAxisd(12.0 * kDegToRad, Vec3(0.3, 1.0, 0.4).normalized()) * Vec3::UnitX();
  return geometry::Plane{n, 1.25}.Canonical();
}

double RotationError(const Mat4& E) { return geometry::RotationAngle(E.topLeftCorner<3, 3>()); }
double TranslationError(const Mat4& E) { return E.topRightCorner<3, 1>().norm(); }

// Ground-truth pairs (i, i) for a share `inlier_share`, the rest random wrong matches.
Correspondences Contaminated(int n, int count, double inlier_share, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_int_distribution<int> u(0, n - 1);
  std::uniform_real_distribution<double> coin(0.0, 1.0);
  Correspondences c;
  for (int k = 0; k < count; ++k) {
    const int i = u(rng);
    c.emplace_back(i, coin(rng) < inlier_share ? i : u(rng));
  }
  return c;
}

class MirrorSceneTest : public ::testing::Test {
 protected:
  void SetUp() override {
    scene_ = test::MakeCellScene(0.02, 11);  // ~9k points
    real_ = test::AddNoise(scene_.points, 0.001, 12);
    H_true_ = geometry::ReflectionMatrix(TruePlane());
    virtual_ = test::AddNoise(Apply(H_true_, scene_.points), 0.001, 13);
    options_.prior = PriorPlane();
  }
  test::Scene scene_;
  Points3 real_, virtual_;
  Mat4 H_true_;
  ReflectionRansacOptions options_;
};

TEST_F(MirrorSceneTest, OnePointHypothesisIsExactOnNoiselessData) {
  const Points3 v = Apply(H_true_, scene_.points);
  ReflectionRansacOptions o = options_;
  o.refine_iterations = 0;
  for (int i : {0, 1234, 5000}) {
    const auto r = ReflectionRansac(v, scene_.points, {{i, i}}, o);
    ASSERT_TRUE(r.success) << r.failure_reason;
    const auto e = geometry::ComputeMirrorError(r.plane, TruePlane());
    EXPECT_LT(e.normal_angle_rad, 1e-9);
    EXPECT_LT(e.offset_m, 1e-9);
    EXPECT_EQ(r.inlier_count, v.cols());
  }
}

TEST_F(MirrorSceneTest, RecoversPlaneFromHeavilyContaminatedCorrespondences) {
  const int n = static_cast<int>(real_.cols());
  for (double share : {0.3, 0.1}) {  // 70 % and 90 % outliers
    const Correspondences c = Contaminated(n, 2000, share, 21);
    const auto r = ReflectionRansac(virtual_, real_, c, options_);
    ASSERT_TRUE(r.success) << r.failure_reason;
    const auto e = geometry::ComputeMirrorError(r.plane, TruePlane());
    EXPECT_LT(e.normal_angle_rad, 1.0 * kDegToRad) << share;
    EXPECT_LT(e.offset_m, 0.010) << share;
    EXPECT_LT(e.translation_m, 0.010) << share;
    EXPECT_GT(r.inlier_ratio, 0.9);
    EXPECT_NEAR(r.correspondence_inlier_ratio, share, 0.05);
    EXPECT_LT(r.iterations, options_.max_iterations);  // stopped on confidence
  }
}

TEST_F(MirrorSceneTest, FpfhOnPreReflectedCloudThenReflectionRansac) {
  // The pipeline: pre-reflect the virtual cloud with the prior mirror (a rigid motion of the
  // real scene), describe both with FPFH, match, and run the 1-point RANSAC on the raw virtual
  // points.
  const Mat4 H_prior = geometry::ReflectionMatrix(PriorPlane());
  const Mat3 L = H_prior.topLeftCorner<3, 3>() * H_true_.topLeftCorner<3, 3>();
  FpfhOptions fo;
  fo.radius_m = 0.10;
  const Features fv = ComputeFpfh(Apply(H_prior, virtual_), L * scene_.normals, fo);
  const Features fr = ComputeFpfh(real_, scene_.normals, fo);
  const Correspondences c = MatchFeatures(fv, fr, true);
  ASSERT_GT(c.size(), 100u);
  const auto r = ReflectionRansac(virtual_, real_, c, options_);
  ASSERT_TRUE(r.success) << r.failure_reason;
  const auto e = geometry::ComputeMirrorError(r.plane, TruePlane());
  EXPECT_LT(e.normal_angle_rad, 1.0 * kDegToRad);
  EXPECT_LT(e.offset_m, 0.010);
  EXPECT_LT(e.translation_m, 0.010);
}

TEST_F(MirrorSceneTest, PriorRejectsFarHypotheses) {
  ReflectionRansacOptions o = options_;
  o.prior = geometry::Plane{Vec3::UnitY(), 1.2};  // 90 deg off the truth
  const Correspondences c = Contaminated(static_cast<int>(real_.cols()), 200, 1.0, 3);
  const auto r = ReflectionRansac(virtual_, real_, c, o);
  EXPECT_FALSE(r.success);
  EXPECT_FALSE(r.failure_reason.empty());
  EXPECT_EQ(r.rejected_by_prior, r.iterations);
}

TEST_F(MirrorSceneTest, DeterministicForASeed) {
  const Correspondences c = Contaminated(static_cast<int>(real_.cols()), 1000, 0.2, 4);
  const auto a = ReflectionRansac(virtual_, real_, c, options_);
  const auto b = ReflectionRansac(virtual_, real_, c, options_);
  ASSERT_TRUE(a.success);
  EXPECT_EQ(a.plane.n, b.plane.n);
  EXPECT_EQ(a.plane.d, b.plane.d);
  EXPECT_EQ(a.iterations, b.iterations);
  EXPECT_EQ(a.inlier_count, b.inlier_count);
}

TEST(FitReflection, ClosedFormMatchesTruthAndNeedsThreePairs) {
  const geometry::Plane truth = TruePlane();
  const Points3 p = test::MakeCellScene(0.1, 1).points;
  const Points3 v = Apply(geometry::ReflectionMatrix(truth), p);
  const auto fit = FitReflection(v, p);
  ASSERT_TRUE(fit.has_value());
  EXPECT_LT(geometry::ComputeMirrorError(*fit, truth).translation_m, 1e-9);
  EXPECT_FALSE(FitReflection(v.leftCols(2), p.leftCols(2)).has_value());
}

TEST(ReflectionRansac, FailurePathsReportAReason) {
  const Points3 p = test::MakeCellScene(0.1, 1).points;
  const Points3 v = Apply(geometry::ReflectionMatrix(TruePlane()), p);
  ReflectionRansacOptions o;
  for (const auto& r : {ReflectionRansac(v, p, {}, o), ReflectionRansac(Points3(3, 0), p, {}, o),
                        ReflectionRansac(v, Points3(3, 0), {}, o)}) {
    EXPECT_FALSE(r.success);
    EXPECT_FALSE(r.failure_reason.empty());
  }
  // v == p: no plane from any sample.
  const auto same = ReflectionRansac(p, p, {{0, 0}, {1, 1}}, o);
  EXPECT_FALSE(same.success);
  EXPECT_GT(same.degenerate_samples, 0);
  EXPECT_THROW(ReflectionRansac(v, p, {{0, static_cast<int>(p.cols())}}, o), InputError);
  o.inlier_threshold_m = -1.0;
  EXPECT_THROW(ReflectionRansac(v, p, {{0, 0}}, o), InputError);
}

class RigidTest : public ::testing::Test {
 protected:
  void SetUp() override {
    scene_ = test::MakeCellScene(0.025, 17);
    const Mat3 R = Eigen::AngleAxisd(25.0 * kDegToRad, Vec3(0.2, 0.5, 1.0).normalized()).toRotationMatrix();
    T_true_ = MakeTransform(R, Vec3(0.12, -0.08, 0.05));  // T_target_source
    const Mat4 T_source_target = InverseOrthogonal(T_true_);
    source_ = Apply(T_source_target, scene_.points);
    source_normals_ = T_source_target.topLeftCorner<3, 3>() * scene_.normals;
  }
  test::Scene scene_;
  Mat4 T_true_;
  Points3 source_, source_normals_;
};

TEST_F(RigidTest, RansacThenIcpRecoversTransformOnNoiselessData) {
  const FpfhOptions fo;
  const Correspondences c = MatchFeatures(ComputeFpfh(source_, source_normals_, fo),
                                          ComputeFpfh(scene_.points, scene_.normals, fo), true);
  RigidRansacOptions ro;
  const auto r = RigidRansac(source_, scene_.points, c, ro);
  ASSERT_TRUE(r.success) << r.failure_reason;
  EXPECT_GT(r.inlier_ratio, 0.5);
  const auto icp = RigidIcp(source_, scene_.points, scene_.normals, r.T_target_source,
                            RigidIcpOptions{});
  ASSERT_TRUE(icp.converged) << icp.message;
  const Mat4 E = InverseOrthogonal(icp.T_target_source) * T_true_;
  EXPECT_LT(RotationError(E), 0.1 * kDegToRad);
  EXPECT_LT(TranslationError(E), 0.001);
  EXPECT_LT(icp.final_rms_m, 1e-6);
  EXPECT_GT(icp.inlier_count, 0.9 * source_.cols());

  // Same seed, same answer, bit for bit.
  const auto r2 = RigidRansac(source_, scene_.points, c, ro);
  const auto icp2 = RigidIcp(source_, scene_.points, scene_.normals, r2.T_target_source,
                             RigidIcpOptions{});
  EXPECT_EQ(r.T_target_source, r2.T_target_source);
  EXPECT_EQ(icp.T_target_source, icp2.T_target_source);
  EXPECT_EQ(icp.iterations, icp2.iterations);
}

TEST_F(RigidTest, RansacToleratesOutliers) {
  const Correspondences c = Contaminated(static_cast<int>(source_.cols()), 3000, 0.3, 31);
  const auto r = RigidRansac(source_, scene_.points, c, RigidRansacOptions{});
  ASSERT_TRUE(r.success) << r.failure_reason;
  const Mat4 E = InverseOrthogonal(r.T_target_source) * T_true_;
  EXPECT_LT(RotationError(E), 0.1 * kDegToRad);
  EXPECT_LT(TranslationError(E), 0.001);
  EXPECT_NEAR(r.correspondence_inlier_ratio, 0.3, 0.05);
}

TEST_F(RigidTest, IcpWithNoiseAndOutliersFromPerturbedStart) {
  Points3 src = test::AddNoise(source_, 0.001, 41);
  std::mt19937_64 rng(42);
  std::uniform_real_distribution<double> u(-0.02, 0.02);
  for (Eigen::Index i = 0; i < src.cols(); i += 10) src.col(i) += Vec3(u(rng), u(rng), u(rng));
  const Mat4 T0 =
      MakeTransform(Eigen::AngleAxisd(2.0 * kDegToRad, Vec3(1, 1, 0).normalized()).toRotationMatrix(),
                    Vec3(0.015, -0.01, 0.01)) * T_true_;
  for (RobustKernel k : {RobustKernel::kHuber, RobustKernel::kTukey}) {
    RigidIcpOptions o;
    o.kernel = k;
    o.kernel_scale_m = k == RobustKernel::kHuber ? 0.002 : 0.05;
    const auto icp = RigidIcp(src, scene_.points, scene_.normals, T0, o);
    ASSERT_NE(icp.termination, geometry::Termination::kDegenerateGeometry) << icp.message;
    const Mat4 E = InverseOrthogonal(icp.T_target_source) * T_true_;
    EXPECT_LT(RotationError(E), 0.05 * kDegToRad);
    EXPECT_LT(TranslationError(E), 0.001);
    EXPECT_GT(icp.initial_rms_m, icp.final_rms_m);
  }
}

TEST(RigidIcp, FailurePathsKeepTheInitialGuess) {
  const test::Scene s = test::MakeCellScene(0.1, 1);
  const Mat4 T0 = MakeTransform(Mat3::Identity(), Vec3(0.5, 0, 0));
  const auto empty = RigidIcp(Points3(3, 0), s.points, s.normals, T0, RigidIcpOptions{});
  EXPECT_FALSE(empty.converged);
  EXPECT_EQ(empty.termination, geometry::Termination::kInvalidInput);
  EXPECT_EQ(empty.T_target_source, T0);
  EXPECT_FALSE(empty.message.empty());
  // Too far for the gate: no correspondences.
  const Mat4 far = MakeTransform(Mat3::Identity(), Vec3(10, 0, 0));
  const auto none = RigidIcp(s.points, s.points, s.normals, far, RigidIcpOptions{});
  EXPECT_FALSE(none.converged);
  EXPECT_EQ(none.termination, geometry::Termination::kTooFewCorrespondences);
  EXPECT_EQ(none.T_target_source, far);
  // A single plane leaves the problem rank deficient.
  Points3 plane(3, 100), normals(3, 100);
  for (int i = 0; i < 100; ++i) {
    plane.col(i) = Vec3(0.01 * (i % 10), 0.01 * (i / 10), 2.0);
    normals.col(i) = -Vec3::UnitZ();
  }
  const auto deg = RigidIcp(plane, plane, normals, Mat4::Identity(), RigidIcpOptions{});
  EXPECT_FALSE(deg.converged);
  EXPECT_EQ(deg.termination, geometry::Termination::kDegenerateGeometry);
}

// Validate() returns "<field>: <reason>" (geometry/error.hpp); the solvers throw it as
// InputError("<options>", field).
template <typename Solve>
void ExpectRejected(const std::string& error, const std::string& field, Solve solve) {
  EXPECT_EQ(error.rfind(field + ": ", 0), 0u) << error;
  try {
    solve();
    ADD_FAILURE() << field << ": no InputError";
  } catch (const InputError& e) {
    EXPECT_EQ(e.source(), "<options>");
    EXPECT_EQ(e.field(), field);
  }
}

TEST(SolverOptions, ValidateNamesTheFieldOutOfRange) {
  const test::Scene s = test::MakeCellScene(0.1, 1);
  EXPECT_EQ(RigidIcpOptions{}.Validate(), "");
  EXPECT_EQ(ReflectionRansacOptions{}.Validate(), "");
  EXPECT_EQ(RigidRansacOptions{}.Validate(), "");

  RigidIcpOptions icp;
  icp.gate_shrink_factor = 0.0;
  ExpectRejected(icp.Validate(), "gate_shrink_factor",
                 [&] { RigidIcp(s.points, s.points, s.normals, Mat4::Identity(), icp); });
  icp = RigidIcpOptions{};
  icp.min_correspondences = 5;
  EXPECT_EQ(icp.Validate().rfind("min_correspondences: ", 0), 0u);

  ReflectionRansacOptions rr;
  rr.confidence = 1.5;  // the checks shared with RigidRansacOptions
  ExpectRejected(rr.Validate(), "confidence", [&] { ReflectionRansac(s.points, s.points, {}, rr); });
  rr = ReflectionRansacOptions{};
  rr.prior.n = Vec3(0.0, 0.0, 2.0);
  ExpectRejected(rr.Validate(), "prior", [&] { ReflectionRansac(s.points, s.points, {}, rr); });
  rr = ReflectionRansacOptions{};
  rr.refine_iterations = -1;
  EXPECT_EQ(rr.Validate().rfind("refine_iterations: ", 0), 0u);

  RigidRansacOptions gr;
  gr.min_sample_edge_m = std::nan("");
  ExpectRejected(gr.Validate(), "min_sample_edge_m", [&] { RigidRansac(s.points, s.points, {}, gr); });
  gr = RigidRansacOptions{};
  gr.max_iterations = 0;
  ExpectRejected(gr.Validate(), "max_iterations", [&] { RigidRansac(s.points, s.points, {}, gr); });
}

TEST(RigidRansac, FailurePathsReportAReason) {
  const Points3 p = test::MakeCellScene(0.1, 1).points;
  RigidRansacOptions o;
  for (const auto& r : {RigidRansac(p, p, {}, o), RigidRansac(p, p, {{0, 0}, {1, 1}}, o),
                        RigidRansac(Points3(3, 0), p, {}, o)}) {
    EXPECT_FALSE(r.success);
    EXPECT_FALSE(r.failure_reason.empty());
    EXPECT_EQ(r.inlier_count, 0);
  }
  // All three pairs at one point: every sample is degenerate.
  o.max_iterations = 50;
  const auto deg = RigidRansac(p, p, {{0, 0}, {0, 0}, {0, 0}}, o);
  EXPECT_FALSE(deg.success);
  EXPECT_EQ(deg.rejected_by_checker, deg.iterations);
}

// Invalid options are a caller's error, rejected like RigidIcp's and the RANSACs' (InputError
// naming the field), not a numerical failure in the summary.
TEST(ReflectionIcp, InvalidOptionsThrowInputError) {
  const test::Scene s = test::MakeCellScene(0.1, 1);
  const KdTree tree(s.points);
  ReflectionIcpOptions o;
  o.max_iterations = 0;
  try {
    ReflectionIcp(s.points, Points3(), tree, s.normals, geometry::Plane{Vec3::UnitX(), 1.2}, o);
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_EQ(e.source(), "<options>");
    EXPECT_EQ(e.field(), "max_iterations");
  }
}

}  // namespace
}  // namespace mirrorcal::solvers
