#pragma once
// Synthetic-cell calibration cases shared by calibrate_test and honesty_test.
#include <cmath>
#include <sstream>
#include <string>

#include "mirrorcal/calib/calibrate.hpp"
#include "synthetic_scene.hpp"

namespace mirrorcal::calib::test_cases {

// Everything a failing assertion should show about a run.
inline std::string Describe(const CalibrationSummary& s) {
  std::ostringstream os;
  os << "[" << s.termination << "] " << s.failure_reason << " | points: virtual "
     << s.points.virtual_raw << " -> " << s.points.virtual_selected << ", tilted-direct "
     << s.points.tilted_direct_raw << " -> " << s.points.tilted_direct_selected << ", target "
     << s.points.target << ", ambiguous " << s.points.ambiguous << " | ransac inliers "
     << s.ransac_inliers << ", icp it " << s.icp_iterations << ", outer " << s.outer_iterations
     << ", inliers " << s.inliers << " (" << s.inlier_ratio << "), rms " << s.residual_rms_m * 1e3
     << " mm, r " << s.tilt_radius_m * 1e3 << " mm, std: normal " << s.normal_std_rad * kRadToDeg
     << " deg, d " << s.offset_std_m * 1e3 << " mm, r " << s.radius_std_m * 1e3 << " mm, corr(d,r) "
     << s.covariance_tangent(2, 3) / std::sqrt(s.covariance_tangent(2, 2) * s.covariance_tangent(3, 3));
  return os.str();
}

struct Case {
  double horiz_deg, vert_deg, shift_m, true_r, sigma_m;
  double sigma_direct_m = -1.0;  ///< noise of the direct scan; -1: same as sigma_m
};

inline CalibrationSummary RunCase(const Case& c, CalibrationOptions o, test::SyntheticCell* cell_out = nullptr,
                       int n_tilts = 2, std::uint64_t noise_seed = 7) {
  test::SyntheticCell cell = test::MakeSyntheticCell();
  const geometry::MirrorRectangle nominal = cell.true_mirror;
  cell.true_mirror = test::Displace(nominal, c.horiz_deg, c.vert_deg, c.shift_m);
  cell.true_r = c.true_r;
  std::vector<double> tilts = {45 * kDegToRad, 56 * kDegToRad};
  tilts.resize(n_tilts);
  CalibrationProblem pb = test::MakeProblem(cell, tilts, c.sigma_m, noise_seed, c.sigma_direct_m);
  pb.nominal_mirror = nominal;
  if (cell_out) *cell_out = cell;
  return Calibrate(pb, o);
}

}  // namespace mirrorcal::calib::test_cases
