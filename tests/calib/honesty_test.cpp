// Monte Carlo check that the reported uncertainty is honest (heavy: many calibrations; release
// only, see tests/CMakeLists.txt).
#include <gtest/gtest.h>

#include <cmath>
#include <iostream>
#include <vector>

#include "calibrate_cases.hpp"
#include "mirrorcal/geometry/metrics.hpp"

namespace mirrorcal::calib {
namespace {

using test_cases::Case;
using test_cases::Describe;
using test_cases::RunCase;

TEST(Calibrate, ReportedStdMatchesTheSpreadOverNoiseSeeds) {
  // The uncertainty is honest when the reported std agrees with the spread of the estimate over
  // independent noise draws. Same mirror, 8 noise seeds. The normal's figure is the RMS angle to
  // the mean normal (what normal_std_rad reports: Ceres' sphere tangent is twice the angle, a
  // factor of 2 this test once caught); d and r use the sample std. With 8 seeds the observed
  // std is itself uncertain by ~25 %, hence the factor-2 band of the acceptance protocol.
  constexpr int kSeeds = 8;
  std::vector<Vec3> normals;
  std::vector<double> d, r, rep_n, rep_d, rep_r;
  for (int seed = 1; seed <= kSeeds; ++seed) {
    const CalibrationSummary s =
        RunCase({-4.0, 2.5, -0.015, 0.058, 0.002, 0.001}, {}, nullptr, 2, seed);
    ASSERT_TRUE(s.success) << Describe(s);
    ASSERT_TRUE(s.radius_estimated) << Describe(s);
    normals.push_back(s.plane.n);
    d.push_back(s.plane.d);
    r.push_back(s.tilt_radius_m);
    rep_n.push_back(s.normal_std_rad);
    rep_d.push_back(s.offset_std_m);
    rep_r.push_back(s.radius_std_m);
  }
  auto mean = [](const std::vector<double>& v) {
    double m = 0.0;
    for (double x : v) m += x;
    return m / v.size();
  };
  auto sample_std = [&](const std::vector<double>& v) {
    const double m = mean(v);
    double ss = 0.0;
    for (double x : v) ss += (x - m) * (x - m);
    return std::sqrt(ss / (v.size() - 1));
  };
  Vec3 n_mean = Vec3::Zero();
  for (const Vec3& n : normals) n_mean += n;
  n_mean.normalize();
  double ss = 0.0;
  for (const Vec3& n : normals) ss += std::pow(std::acos(std::min(1.0, n.dot(n_mean))), 2);
  const double obs_n = std::sqrt(ss / (kSeeds - 1));
  const double ratio_n = mean(rep_n) / obs_n;
  const double ratio_d = mean(rep_d) / sample_std(d);
  const double ratio_r = mean(rep_r) / sample_std(r);
  const std::string msg = "ratios reported/observed: normal " + std::to_string(ratio_n) +
                          ", offset " + std::to_string(ratio_d) + ", radius " +
                          std::to_string(ratio_r);
  EXPECT_GT(ratio_n, 0.5) << msg;
  EXPECT_LT(ratio_n, 2.0) << msg;
  EXPECT_GT(ratio_d, 0.5) << msg;
  EXPECT_LT(ratio_d, 2.0) << msg;
  EXPECT_GT(ratio_r, 0.5) << msg;
  EXPECT_LT(ratio_r, 2.0) << msg;
  std::cout << msg << "\n";
}

}  // namespace
}  // namespace mirrorcal::calib
