#pragma once
// The Cramér-Rao bound of a simulated calibration capture from ALL its data (benchmark only).
//
// Every virtual point whose real surface point the direct scan also sees contributes one
// point-to-plane residual e = m . (H_m(n, d) H_S(theta, r) v - X) against the true surface
// normal m at X; every point the tilted views see directly contributes e = m . (H_S p - X),
// which constrains r. The range noise of both views enters the residual (the simulator perturbs
// ranges along rays, SensorConfig::Sigma): the tilted view's as a_i = sigma(|v|) m . R d_v, the
// direct view's as b_j = sigma(|X|) m . d_X, d_X the direct ray to the direct sample j whose
// pixel holds X.
//
// Two bounds (docs/accuracy.md, "Which bound"):
//  - `independent` (the first one): every residual independent, var e_i = a_i^2 + b_j^2,
//    F = sum_i J_i^T J_i / var e_i. That counts the noise of a direct sample once PER residual
//    that uses it, but when several tilted-view points land in one direct pixel they all see the
//    same b_j: the direct noise does not average over them.
//  - `surface_unknown` (the bound of the real problem): the surface is not known, only measured
//    by the direct scan. Its height along m in direct pixel j is a nuisance h_j, observed once by
//    the direct sample (variance b_j^2) and once by every tilted-view point i in the pixel
//    (e_i = J_i theta + h_j + noise a_i). Marginalising h_j (Schur complement):
//      F = sum_j [ sum_i J_i^T J_i / a_i^2 - g_j^T g_j / (1 / b_j^2 + sum_i 1 / a_i^2) ],
//      g_j = sum_i J_i / a_i^2.
//    With one residual per pixel this is the independent bound; with k residuals per pixel the
//    direct noise counts once per pixel, not k times. A smoother surface model (the quadric of
//    stage 7) cannot beat it for the four low-order parameters: a linear smoother whose weights
//    sum to one leaves the noise of the pixels' sum unchanged (measured: `dense.anchor`).
// The inverse bounds the covariance of any unbiased estimator that uses these data.
//
// The true normals come from a noise-free rendering of the same scene (same dropouts): the
// cross product of the organised direct scan's neighbours.
#include <Eigen/Core>

#include "mirrorcal/datasets/simulated_calibration.hpp"
#include "mirrorcal/geometry/mirror.hpp"

namespace mirrorcal::bench {

/// Standard deviations from one information matrix over (dn1, dn2 [rad], d [m], r [m]).
struct BoundStd {
  bool ok = false;
  Eigen::Matrix4d covariance = Eigen::Matrix4d::Zero();
  double normal_std_rad = 0.0;   ///< sqrt of the trace of the normal's 2x2 block
  double rotation_std_rad = 0.0; ///< of H_m: twice the normal's (two reflections compose to a
                                 ///< rotation by twice the angle between their normals)
  double offset_std_m = 0.0;
  double radius_std_m = 0.0;
};

struct InformationBound {
  int virtual_points = 0;        ///< virtual points that overlap the direct view
  int tilted_direct_points = 0;  ///< tilted-view points seen directly that overlap it
  int direct_pixels = 0;         ///< direct pixels holding at least one of those points
  double mean_points_per_pixel = 0.0;  ///< residuals per direct pixel, weighted by residuals
  Eigen::Matrix4d information = Eigen::Matrix4d::Zero();  ///< the surface_unknown one
  bool ok = false;
  // The surface-unknown bound (the reported one; see the file comment).
  double normal_std_rad = 0.0;
  double rotation_std_rad = 0.0;
  double offset_std_m = 0.0;
  double radius_std_m = 0.0;
  BoundStd independent;          ///< the first bound: every residual independent
  /// The covariance of the oracle below (unweighted least squares, as stage 7) under the true
  /// noise model, shared direct noise counted: what the oracle's Monte Carlo must show.
  BoundStd oracle_predicted;
  BoundStd oracle_predicted_direct;      ///< the same with noise on the direct scan only
  BoundStd oracle_predicted_reflection;  ///< ... on the reflection scans only
  BoundStd known_surface;  ///< the bound with the surface known: reflection noise only
};

/// `noise_free` is the capture rendered without noise (same cell and tilts, organised scans,
/// direct scan first); `cell` gives the sensor model (intrinsics, Sigma) and the true tilt unit.
InformationBound ComputeInformationBound(const datasets::SimulatedCalibration& noise_free);

/// The oracle estimator (a check of the bound): stage 7's point-to-plane Gauss-Newton with the
/// association, the normals and the surface fixed at the TRUTH (every overlapping tilted-view
/// point paired with the direct pixel that holds its true surface point, the true normal there),
/// one step from the truth (the residuals are linear in the noise). `noisy` must be a rendering
/// of the same scene with noise (same pixels: dropouts do not depend on the noise); the direct
/// scan's noise enters the residual only with `direct_noise`, the tilted scans' only with
/// `reflection_noise`. With `pca_half` > 0 the normals are instead those stage 7 estimates (PCA
/// of the noisy direct scan's (2 pca_half + 1)^2 window) and the plane passes through the noisy
/// direct point: the direct noise is then always in (`direct_noise` is ignored). Returns the estimate's error over (dn1, dn2, d, r).
struct OracleError {
  bool ok = false;
  Eigen::Vector4d delta = Eigen::Vector4d::Zero();
  double rotation_error_rad = 0.0;  ///< of H_m: 2 |(dn1, dn2)|
};
OracleError ComputeOracleError(const datasets::SimulatedCalibration& noise_free,
                               const datasets::SimulatedCalibration& noisy, bool direct_noise,
                               bool reflection_noise, int pca_half = 0);

/// The plane a capture whose RANGES depart from the truth (a range error) is consistent with,
/// and how well a plane fuses it. `truth` is the noise-free rendering of the ideal cell (true
/// points, true normals), `sensed` the noise-free rendering of the same scene with the range
/// error (same pixels). The effective plane and r are the oracle step above from the truth on
/// `sensed`: the (n, d, r) that put the sensed virtual points on the sensed direct surface in
/// the least-squares sense of stage 7 (true association and normals), to first order. For a
/// pure scale s it is (n, (1 + s) d) with r (1 + s): the sensed world is the true one scaled
/// about B's origin, and the reflection about (n, (1 + s) d) maps the scaled virtual cloud onto
/// the scaled direct one. Consistency: RMS over the virtual points of m . (X - q), X the sensed
/// virtual point mapped by a plane, q the sensed direct surface ("vs direct") or the true one
/// ("vs world"), for the true plane, the estimate and the effective plane.
struct FusionCheck {
  bool ok = false;
  geometry::Plane effective_plane;   ///< canonical, B
  double effective_radius_m = 0.0;
  int virtual_points = 0;
  double rms_vs_direct_true_m = 0.0, rms_vs_direct_estimate_m = 0.0, rms_vs_direct_effective_m = 0.0;
  double rms_vs_world_true_m = 0.0, rms_vs_world_estimate_m = 0.0, rms_vs_world_effective_m = 0.0;
};
FusionCheck ComputeFusionCheck(const datasets::SimulatedCalibration& truth,
                               const datasets::SimulatedCalibration& sensed,
                               const geometry::Plane& estimate, double estimate_radius_m);

}  // namespace mirrorcal::bench
