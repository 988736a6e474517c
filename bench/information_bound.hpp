#pragma once
// The Cramér-Rao bound of a simulated calibration capture from ALL its data (benchmark only).
//
// Every virtual point whose real surface point the direct scan also sees contributes one
// point-to-plane residual e = m . (H_m(n, d) H_S(theta, r) v - X) against the true surface
// normal m at X; every point the tilted views see directly contributes e = m . (H_S p - X),
// which constrains r. Both views' range noise enters the residual's variance:
//   var e = (sigma(|v|) m . R d_v)^2 + (sigma(|X|) m . d_X)^2,
// with d_v the unit ray of the tilted view, R the rotation that maps it into real space, and
// d_X the direct view's ray to X (the simulator perturbs ranges along rays, SensorConfig::Sigma).
// The information is F = sum J^T J / var e with J = calib::PointToPlaneJacobian at the truth;
// its inverse bounds the covariance of any unbiased estimator that uses these data.
//
// The true normals come from a noise-free rendering of the same scene (same dropouts): the
// cross product of the organised direct scan's neighbours.
#include <Eigen/Core>

#include "mirrorcal/datasets/simulated_calibration.hpp"

namespace mirrorcal::bench {

struct InformationBound {
  int virtual_points = 0;        ///< virtual points that overlap the direct view
  int tilted_direct_points = 0;  ///< tilted-view points seen directly that overlap it
  Eigen::Matrix4d information = Eigen::Matrix4d::Zero();  ///< (dn1, dn2 [rad], d [m], r [m])
  bool ok = false;
  double normal_std_rad = 0.0;   ///< sqrt of the trace of the normal's 2x2 block of F^-1
  double rotation_std_rad = 0.0; ///< of H_m: twice the normal's (two reflections compose to a
                                 ///< rotation by twice the angle between their normals)
  double offset_std_m = 0.0;
  double radius_std_m = 0.0;
};

/// `noise_free` is the capture rendered without noise (same cell and tilts, organised scans,
/// direct scan first); `cell` gives the sensor model (intrinsics, Sigma) and the true tilt unit.
InformationBound ComputeInformationBound(const datasets::SimulatedCalibration& noise_free);

}  // namespace mirrorcal::bench
