// Stage 7's tangent planes (calib/src/dense_refinement.cpp): the one-pass fit against the
// separate loops it replaced (calib/src/dense_planes_reference.hpp), bit for bit, for any
// thread count.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "dense_planes_reference.hpp"
#include "dense_refinement.hpp"

namespace mirrorcal::calib::internal {
namespace {

using reference::Plane;
using reference::ReferencePlane;

// An organised scan of a tilted floor, a box in front of it (range steps of decimetres), a
// bump (curvature) and holes, with range noise along the rays.
Points3 MakeScan(int width, int height, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0.0, 0.002);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  Points3 P(3, width * height);
  for (int v = 0; v < height; ++v)
    for (int u = 0; u < width; ++u) {
      const Vec3 ray = Vec3((u - width / 2) * 0.004, (v - height / 2) * 0.004, 1.0).normalized();
      // Plane n . x = 2.5 with n tilted; the box x in [-0.1, 0.15], y in [-0.05, 0.1] at 1.8 m.
      const Vec3 n = Vec3(0.2, -0.3, 1.0).normalized();
      double t = 2.5 / n.dot(ray);
      const Vec3 x = t * ray;
      if (x.x() / x.z() > -0.06 && x.x() / x.z() < 0.08 && x.y() / x.z() > -0.03 &&
          x.y() / x.z() < 0.05)
        t = 1.8 / ray.z();
      const double bump = std::hypot(x.x() / x.z() + 0.15, x.y() / x.z() - 0.1);
      if (bump < 0.06) t -= 0.08 * std::cos(bump / 0.06 * M_PI / 2);
      t += noise(rng);
      const Eigen::Index i = static_cast<Eigen::Index>(v) * width + u;
      P.col(i) = uniform(rng) < 0.02 ? Vec3::Constant(std::nan("")) : Vec3(t * ray);
    }
  return P;
}

std::vector<Plane> OnePass(const Points3& P, const DenseOptions& o, int threads) {
  DenseTarget target(P, threads);
  std::vector<int> points;
  for (Eigen::Index j = 0; j < P.cols(); ++j)
    if (P.col(j).allFinite()) {
      target.slot[j] = static_cast<int>(points.size());
      points.push_back(static_cast<int>(j));
    }
  // Two calls, as the dense rounds make them (the second continues the slots).
  const std::size_t half = points.size() / 2;
  ComputeTangentPlanes(target, {points.begin(), points.begin() + half}, o, threads);
  ComputeTangentPlanes(target, {points.begin() + half, points.end()}, o, threads);
  std::vector<Plane> out(points.size());
  for (std::size_t s = 0; s < points.size(); ++s) {
    out[s].usable = target.usable[s] != 0;
    if (!out[s].usable) continue;
    out[s].normal = target.normal[s];
    out[s].jacobian_normal = target.jacobian_normal[s];
    out[s].spacing = target.spacing[s];
    out[s].offset = target.plane_offset[s];
  }
  return out;
}

void ExpectSameBits(const std::vector<Plane>& a, const std::vector<Plane>& b, int* usable) {
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t s = 0; s < a.size(); ++s) {
    ASSERT_EQ(a[s].usable, b[s].usable) << "slot " << s;
    if (!a[s].usable) continue;
    ++*usable;
    ASSERT_EQ(a[s].normal, b[s].normal) << "slot " << s;
    ASSERT_EQ(a[s].jacobian_normal, b[s].jacobian_normal) << "slot " << s;
    ASSERT_EQ(a[s].spacing, b[s].spacing) << "slot " << s;
    ASSERT_EQ(a[s].offset, b[s].offset) << "slot " << s;
  }
}

TEST(DenseTangentPlanes, OnePassEqualsTheSeparateLoopsBitForBit) {
  const Points3 P = MakeScan(160, 120, 7);
  struct Variant {
    int inner, step, jac;
    SurfaceAnchor anchor;
  };
  for (const Variant v : {Variant{2, 2, 4, SurfaceAnchor::kQuadric},  // the defaults
                          Variant{2, 2, 0, SurfaceAnchor::kQuadric},
                          Variant{1, 3, 2, SurfaceAnchor::kMean},
                          Variant{3, 1, 5, SurfaceAnchor::kPoint},
                          Variant{2, 2, 1, SurfaceAnchor::kQuadric}}) {
    DenseOptions o;
    ASSERT_EQ(o.surface_fit, SurfaceFit::kInverseDepth);
    o.normal_half_bins = v.inner, o.step_half_bins = v.step, o.jacobian_half_bins = v.jac;
    o.anchor = v.anchor;
    SCOPED_TRACE(testing::Message() << "inner " << v.inner << " step " << v.step << " jacobian "
                                    << v.jac);
    DenseTarget target(P, 1);
    std::vector<Plane> reference;
    for (Eigen::Index j = 0; j < P.cols(); ++j)
      if (P.col(j).allFinite()) reference.push_back(ReferencePlane(target, static_cast<int>(j), o));
    int usable = 0;
    ExpectSameBits(reference, OnePass(P, o, 1), &usable);
    // Enough of both kinds: planes kept, and windows dropped at the box's and the holes' edges.
    EXPECT_GT(usable, static_cast<int>(reference.size()) / 2);
    EXPECT_LT(usable, static_cast<int>(reference.size()) - 200);
    int usable2 = 0;
    ExpectSameBits(reference, OnePass(P, o, 2), &usable2);
  }
}

TEST(DenseTangentPlanes, SlotsMustBeTheNextOnes) {
  const Points3 P = MakeScan(40, 30, 1);
  DenseTarget target(P, 1);
  target.slot[5] = 1;  // the next slot is 0
  EXPECT_ANY_THROW(ComputeTangentPlanes(target, {5}, DenseOptions{}, 1));
}

}  // namespace
}  // namespace mirrorcal::calib::internal
