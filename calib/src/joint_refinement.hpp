#pragma once
// Stages 5-6 of the constrained method: the joint refinement of (n, d, r). Not installed.
//
// Model: each virtual point v at tilt theta maps to X = H_m(n, d) H_S(theta, r) v, each point
// seen directly in a tilted view to X = H_S(theta, r) p, and X must lie on the tangent plane of
// its associated direct-scan sample. The refinement:
//  1. re-selects the points with the start plane: heights of the virtual points are now right to
//     millimetres, so floor and structure can be subsampled separately (the coarse pass had to
//     take heights from the nominal mirror);
//  2. alternates association and a Ceres solve (n on SphereManifold<3>, d, r; Huber loss) with
//     fixed pairs, for up to max_outer_iterations rounds. The gate starts at initial_gate_m and
//     shrinks to gate_residual_factor x 1.4826 x median |residual| (the MAD estimate of sigma),
//     never below min_gate_m and never growing, so that each round keeps the inliers of the
//     last and drops what the better estimate shows to be outliers. The rounds have converged
//     when the state moves less than convergence_step;
//  3. computes the covariance (nls.cpp: Ceres' (J^T J)^-1 around a cluster-robust meat);
//  4. checks r's observability: with one tilt angle, or too little seen directly in the tilted
//     views, r trades off against d (both move the virtual points along the view), the
//     normal equations are near-singular in that direction and r's std is large. r is then
//     held at its prior and (n, d) re-solved, rather than returning a radius that is noise.
// Guards: a lost overlap (kNoOverlap), a Ceres failure (kNoConvergence), a covariance that
// cannot be computed (kDegenerateGeometry). A result whose rounds or last Ceres solve used up
// their iteration limit is reported as kMaxIterations, never as kConverged.
#include "internal.hpp"

namespace mirrorcal::calib::internal {

/// Refines from `start` (the start search's plane, r at its prior) and fills the estimate,
/// covariance, residual figures, counts, iterations and termination of `out`; on failure
/// `out` is marked failed (success = false) with the estimate fields as far as they got.
/// `covariance_normal`, when given, receives the normal at which covariance_tangent's (dn1, dn2)
/// are taken (NormalTangentBasis): the final state's, before canonicalisation (either sign of
/// out->plane.n).
void RefineJoint(Scene& scene, const CalibrationProblem& problem, const geometry::Plane& start,
                 const CalibrationOptions& o, CalibrationSummary* out,
                 Vec3* covariance_normal = nullptr);

}  // namespace mirrorcal::calib::internal
