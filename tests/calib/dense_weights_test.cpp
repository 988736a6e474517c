// Stage 7's weights (calib/src/dense_refinement.cpp, RangeNoiseWeight): 1 / the variance of a
// pair's residual under the simulator's range-noise model, checked against a Monte Carlo of that
// model (datasets::SensorConfig::Sigma, the noise along the rays).
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <random>

#include "dense_refinement.hpp"
#include "mirrorcal/calib/options.hpp"
#include "mirrorcal/datasets/cell.hpp"

namespace mirrorcal::calib::internal {
namespace {

// The residual m . (R v + t - q) of a virtual point v (tilted frame, |v| its optical path) and a
// direct point q (B), both perturbed along their rays by the sensor's range noise (the direct
// one's variance scaled by `direct_share`, the tangent plane's share of it): its variance over
// `draws` draws, in units of sigma_2m^2.
double MonteCarloVariance(const datasets::SensorConfig& sensor, const Vec3& v, const Mat3& R,
                          const Vec3& m, const Vec3& q, double direct_share, int draws,
                          unsigned seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> unit(0.0, 1.0);
  const Vec3 u = v.normalized(), d = q.normalized();
  const double sv = sensor.Sigma(v.norm()), sq = std::sqrt(direct_share) * sensor.Sigma(q.norm());
  double sum = 0.0, sum2 = 0.0;
  for (int i = 0; i < draws; ++i) {
    const Vec3 v_noisy = v + sv * unit(rng) * u;
    const Vec3 q_noisy = q + sq * unit(rng) * d;
    const double e = m.dot(R * v_noisy - q_noisy) - m.dot(R * v - q);
    sum += e, sum2 += e * e;
  }
  const double mean = sum / draws;
  return (sum2 / draws - mean * mean) / (sensor.sigma_2m_m * sensor.sigma_2m_m);
}

TEST(DenseWeights, AreTheInverseVarianceOfTheResidualUnderTheRangeNoise) {
  // Random geometries: a reflection path of 2.5-4.5 m, a direct point at 1.5-3 m, any normal
  // facing both rays, any rotation; the quadratic model (p = 2) and the linear one (p = 1).
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> uniform(-1.0, 1.0);
  using datasets::NoiseModel;
  for (const auto& [model, exponent] :
       {std::pair{NoiseModel::kQuadratic, 2.0}, std::pair{NoiseModel::kLinear, 1.0}}) {
    datasets::SensorConfig sensor;
    sensor.noise_model = model;
    sensor.sigma_2m_m = 0.0013;
    DenseOptions o;
    o.weight_range_exponent = exponent;
    o.weight_direct_share = 0.25;
    for (int trial = 0; trial < 6; ++trial) {
      const Mat3 R = Eigen::AngleAxisd(M_PI * uniform(rng),
                                       Vec3(uniform(rng), uniform(rng), uniform(rng)).normalized())
                         .toRotationMatrix();
      auto ray = [&] { return Vec3(0.3 * uniform(rng), 0.3 * uniform(rng), 1.0).normalized(); };
      const Vec3 v = (3.5 + uniform(rng)) * ray();
      const Vec3 q = (2.25 + 0.75 * uniform(rng)) * ray();
      const Vec3 m = (Vec3(0, 0, -1) + 0.6 * Vec3(uniform(rng), uniform(rng), 0)).normalized();
      const double predicted = 1.0 / RangeNoiseWeight(v, R, m, q, o);
      const double observed = MonteCarloVariance(sensor, v, R, m, q, 0.25, 200000, 100 + trial);
      EXPECT_NEAR(observed / predicted, 1.0, 0.02) << "exponent " << exponent << " trial " << trial;
    }
  }
}

TEST(DenseWeights, LongerPathsWeighLessAndExponentZeroIsUnweighted) {
  DenseOptions o;
  const Mat3 I = Mat3::Identity();
  const Vec3 m(0.0, 0.0, -1.0), q(0.0, 0.0, 2.0);
  // Straight down at 2 m (s = 1 for both points): 1 / (1 + share).
  const double share = o.weight_direct_share;
  EXPECT_DOUBLE_EQ(RangeNoiseWeight(Vec3(0, 0, 2.0), I, m, q, o), 1.0 / (1.0 + share));
  // Twice the path: 16x the reflection term's variance under the quadratic model.
  EXPECT_DOUBLE_EQ(RangeNoiseWeight(Vec3(0, 0, 4.0), I, m, q, o), 1.0 / (16.0 + share));
  o.weight_range_exponent = 0.0;
  EXPECT_EQ(RangeNoiseWeight(Vec3(0, 0, 4.0), I, m, q, o), 1.0);
}

TEST(DenseWeights, OptionsValidateNamesTheField) {
  CalibrationOptions o;
  EXPECT_EQ(o.Validate(), "");
  for (const double bad : {-1.0, 5.0, std::nan("")}) {
    CalibrationOptions c;
    c.dense.weight_range_exponent = bad;
    EXPECT_EQ(c.Validate().rfind("dense.weight_range_exponent", 0), 0u) << bad;
    CalibrationOptions s;
    s.dense.weight_direct_share = bad;
    EXPECT_EQ(s.Validate().rfind("dense.weight_direct_share", 0), 0u) << bad;
  }
}

}  // namespace
}  // namespace mirrorcal::calib::internal
