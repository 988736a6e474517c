// MakeCalibrationProblem on captures as drivers deliver them: organised (NaN where no return) and
// unorganised (finite points only, CellConfig::simulation.unorganised).
#include <gtest/gtest.h>

#include "mirrorcal/calib/capture_problem.hpp"
#include "mirrorcal/datasets/simulated_calibration.hpp"
#include "mirrorcal/geometry/metrics.hpp"

namespace mirrorcal::calib {
namespace {

// The finite columns of P, in order.
Points3 FiniteColumns(const Points3& P) {
  Points3 out(3, P.cols());
  Eigen::Index n = 0;
  for (Eigen::Index i = 0; i < P.cols(); ++i)
    if (P.col(i).allFinite()) out.col(n++) = P.col(i);
  out.conservativeResize(3, n);
  return out;
}

TEST(CaptureProblemTest, UnorganisedScansGiveTheSameProblemWithoutNaNAndCalibrate) {
  datasets::CellConfig cell = datasets::DefaultCell();
  datasets::MirrorDisplacement d;
  d.rot_horizontal_rad = 2.0 * kDegToRad;
  d.rot_vertical_rad = -1.0 * kDegToRad;
  d.translation_m = 0.008 * cell.mirrors[0].normal;
  datasets::RenderOptions ro;
  ro.decimation = 4;
  const datasets::SimulatedCalibration organised =
      datasets::SimulateCalibration(cell, d, {}, 3, ro);
  cell.simulation.unorganised = true;
  const datasets::SimulatedCalibration unorganised =
      datasets::SimulateCalibration(cell, d, {}, 3, ro);
  for (const datasets::Scan& s : unorganised.capture.scans) {
    EXPECT_EQ(s.height, 1);
    EXPECT_EQ(s.CountValid(), static_cast<std::size_t>(s.width));
  }

  const CalibrationProblem a = MakeCalibrationProblem(cell, {organised.capture});
  const CalibrationProblem b = MakeCalibrationProblem(cell, {unorganised.capture});
  EXPECT_TRUE(b.direct_points_base.allFinite());
  EXPECT_EQ(b.direct_points_base, FiniteColumns(a.direct_points_base));
  ASSERT_EQ(b.reflection_scans.size(), a.reflection_scans.size());
  for (std::size_t k = 0; k < a.reflection_scans.size(); ++k) {
    EXPECT_EQ(b.reflection_scans[k].tilt_rad, a.reflection_scans[k].tilt_rad);
    EXPECT_EQ(b.reflection_scans[k].points_tilted,
              FiniteColumns(a.reflection_scans[k].points_tilted));
  }

  // And it calibrates (at this resolution: 0.001 deg, 1.2 mm from the truth, as the organised
  // problem does).
  const CalibrationSummary s = Calibrate(b);
  ASSERT_TRUE(s.success) << s.failure_reason;
  const geometry::MirrorError e = geometry::ComputeMirrorError(s.plane, unorganised.true_plane);
  EXPECT_LT(e.rotation_rad, 0.1 * kDegToRad);
  EXPECT_LT(e.translation_m, 0.003);
}

// The sensor's range-noise exponent reaches stage 7's weights: a linear-noise twin gives the
// problem p = 1 (its noise model), the summary says what stage 7 used, and an option overrides it.
// Decimation 2: at 4, stage 7 pairs too little to beat the rounds and its estimate is not kept.
TEST(CaptureProblemTest, StageSevenWeightsFollowTheCellsRangeNoiseExponent) {
  datasets::CellConfig cell = datasets::DefaultCell();
  cell.sensor.noise_model = datasets::NoiseModel::kLinear;
  cell.sensor.sigma_2m_m = 0.0015;
  datasets::MirrorDisplacement d;
  d.rot_horizontal_rad = -1.5 * kDegToRad;
  d.rot_vertical_rad = 1.0 * kDegToRad;
  d.translation_m = -0.006 * cell.mirrors[0].normal;
  datasets::RenderOptions ro;
  ro.decimation = 2;
  const datasets::SimulatedCalibration sim = datasets::SimulateCalibration(cell, d, {}, 5, ro);
  const CalibrationProblem linear = MakeCalibrationProblem(cell, {sim.capture});
  EXPECT_EQ(linear.range_noise_exponent, 1.0);
  cell.sensor.range_noise_exponent = 0.0;  // a datasheet's flat noise: wins over the model
  EXPECT_EQ(MakeCalibrationProblem(cell, {sim.capture}).range_noise_exponent, 0.0);

  const CalibrationSummary own = Calibrate(linear);
  ASSERT_TRUE(own.success) << own.failure_reason;
  EXPECT_EQ(own.weight_range_exponent, 1.0);
  const geometry::MirrorError e = geometry::ComputeMirrorError(own.plane, sim.true_plane);
  EXPECT_LT(e.rotation_rad, 0.02 * kDegToRad);  // 0.0028 deg, 0.15 mm measured
  EXPECT_LT(e.translation_m, 0.001);
  // The option overrides the sensor's exponent, and the weights change the estimate.
  CalibrationOptions o;
  o.dense.weight_range_exponent = 2.0;
  const CalibrationSummary quadratic = Calibrate(linear, o);
  ASSERT_TRUE(quadratic.success) << quadratic.failure_reason;
  EXPECT_EQ(quadratic.weight_range_exponent, 2.0);
  EXPECT_NE(quadratic.plane.n, own.plane.n);
  // The problem's exponent is checked (it is not only copied from a validated cell).
  CalibrationProblem bad = linear;
  bad.range_noise_exponent = -1.0;
  EXPECT_EQ(bad.Validate().rfind("range_noise_exponent", 0), 0u);
}

}  // namespace
}  // namespace mirrorcal::calib
