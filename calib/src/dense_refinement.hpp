#pragma once
// Stage 7 of the constrained method: the dense refinement (DenseOptions). Not installed.
//
// The association rounds (joint_refinement.hpp) solve over a few tens of thousands of
// subsampled points: enough to find the minimum, not to use what the capture holds. Here every
// point of every tilted scan is paired, under the rounds' estimate, with the point of the full
// direct scan seen in its direction, and the same model is solved again with fixed pairs:
//   virtual point v at tilt theta:  e = m . (H_m(n, d) H_S(theta, r) v - q),
//   tilted-direct point p:          e = m . (H_S(theta, r) p - q),
// q the direct point, m the normal of its neighbourhood in the direct scan. Choosing q by
// direction rather than by 3-D distance keeps its range noise independent of the paired
// point's, so each residual carries the noise of both views and the sandwich covariance sees
// it (a 3-D nearest neighbour in a noisy cloud is chosen partly by its noise: the residuals
// shrink and the reported std with them).
// Each point is paired in two steps (the ray-foot association): with the direct point q0 seen in
// its own direction, then with the direct point seen in the direction of the FOOT of its ray on
// q0's tangent plane, F = x - (e0 / m0 . u) u (u the point's ray direction in B, e0 its residual
// against q0's plane). The range noise moves x along u, and F is invariant to that motion: the
// partner, its tangent plane and the gates (the tangential one is measured at F) do not depend
// on the point's own noise, as in the oracle that pairs each point with the pixel holding its
// true surface point (docs/accuracy.md, "The pairs chosen by the noise"). Direct points that
// border a hole of the direct scan (an empty bin next to theirs) are not paired: a surface the
// direct view did not sample (a box face seen near grazing from above) pairs, by direction, with
// the sample across the hole (the floor in front of the face), one-sidedly.
// Gauss-Newton with the analytic Jacobian of calib::PointToPlaneJacobian (tangent coordinates
// of geometry::SpherePlus, radians), each residual weighted by 1 / its predicted variance under
// the sensor's range-noise model (RangeNoiseWeight: the reflection paths are longer than the
// direct ones, their noise larger) times its Huber weight as in the rounds; the normal equations
// are summed over fixed-size chunks in a fixed order, so the result does not depend on the
// thread count. The covariance is the cluster-robust sandwich of stage 6 with the same weights
// (bread sum w J^T J, meat the tiles' sums of w e J), clustered by tiles of the direct image.
#include <memory>

#include "internal.hpp"
#include "mirrorcal/solvers/cloud.hpp"
#include "mirrorcal/solvers/projective_index.hpp"

namespace mirrorcal::calib::internal {

/// The full direct scan indexed for the dense association, with the tangent planes of its
/// points computed on first use (kept across the calls of one calibration). Memory is touched
/// only for the points that are reached: fresh pages are expensive.
struct DenseTarget {
  /// `threads` build the index (the result does not depend on it).
  explicit DenseTarget(const Points3& direct_points_base, int threads = 1);
  /// On an index already built of the full direct scan (Scene::direct_index), shared.
  explicit DenseTarget(std::shared_ptr<const solvers::ProjectiveIndex> shared_index);
  std::shared_ptr<const solvers::ProjectiveIndex> index_owner;
  const solvers::ProjectiveIndex& index;
  /// Per direct point: kNotComputed, or the slot of its tangent plane below.
  std::vector<int> slot;
  static constexpr int kNotComputed = -1;
  std::vector<Eigen::Vector3f> normal;  ///< per slot
  /// Per slot: the normal of the Gauss-Newton Jacobian (DenseOptions::jacobian_half_bins).
  std::vector<Eigen::Vector3f> jacobian_normal;
  std::vector<float> spacing;           ///< per slot (m)
  /// Per slot: the tangent plane's offset m . x (DenseOptions::anchor: through q itself, the
  /// window's mean, or the fitted surface at q's ray).
  std::vector<double> plane_offset;
  std::vector<signed char> usable;      ///< per slot: 1 usable, 0 not (a step nearby, ...)
  /// Per slot: 1 when a bin next to the point's own (+-1) holds no direct point: the point
  /// borders a hole of the direct scan (RefineDense does not pair it; see there).
  std::vector<signed char> borders_hole;
};

// The tangent planes (DenseOptions::surface_fit, anchor, jacobian_half_bins) of direct points
// `points`, whose slots must be the next ones (target.slot[points[i]] == normal.size() + i):
// the per-slot vectors grow to hold them. The result does not depend on `threads`.
void ComputeTangentPlanes(DenseTarget& target, const std::vector<int>& points,
                          const DenseOptions& o, int threads);

// A pair, packed for the solver's passes (no scattered reads): the point in its tilted frame,
// the tangent plane's normal m and m . q (q the direct point).
struct DensePair {
  Eigen::Vector3f v;
  Eigen::Vector3f m;
  Eigen::Vector3f m_jacobian;  // the Jacobian's normal (DenseOptions::jacobian_half_bins)
  double mq;
  // 1 / the residual's predicted variance under the range-noise model, in units of sigma_2m^2
  // (DenseOptions::weight_range_exponent; 1 when unweighted)
  float weight;
  int target;  // column of the full direct scan (the covariance's clusters)
  short scan;  // index into scene.scans
  bool via;    // virtual point (else seen directly in the tilted view)
};

// What the model needs of one scan under a state, computed once per evaluation pass.
struct ScanModel {
  Mat4 H_S;       // T_base_tilted(theta, r)
  Mat4 HH;        // H_m H_S
  Vec3 dY_dr;     // d(H_S v)/dr
};

struct Model {
  geometry::Plane plane;
  double r = 0.0;                 // the tilt radius of the H_S below (m)
  Eigen::Matrix<double, 3, 2> B;  // tangent basis of the normal (SpherePlus)
  std::vector<ScanModel> scans;
};

/// The model's per-scan transforms under `state`.
Model MakeModel(const Scene& scene, const State& state);

/// Residual e = m . (X - q) of a pair and its Jacobian over (dn1, dn2, dd, dr): X = Y - 2 (n.Y + d) n
/// with Y = H_S v (a virtual point) or X = Y (a point seen directly in the tilted view).
double Evaluate(const Model& model, const DensePair& p, Eigen::Matrix<double, 1, 4>* J);

/// The Gauss-Newton Jacobian's normal of direct point j (DenseOptions::jacobian_half_bins):
/// the inverse-depth plane over the wider window, points across a range step left out;
/// `fallback` when it cannot be fitted. Used by the PCA surface fit and as the reference of the
/// one-pass fit (dense_planes_reference.hpp).
Vec3 JacobianNormal(const DenseTarget& t, int j, const DenseOptions& o, const Vec3& fallback);

/// A pair's weight (DenseOptions::weight_range_exponent, weight_direct_share): 1 / the
/// predicted variance of its residual m . (X - q) in units of sigma_2m^2, from the range noise
/// of the tilted-view point v (its frame; R_base_tilted the rotation of the transform that maps
/// it to B, H_m H_S or H_S) and of the direct point q (B). 1 when the exponent is 0.
double RangeNoiseWeight(const Vec3& v_tilted, const Mat3& R_base_tilted, const Vec3& m,
                        const Vec3& q_base, const DenseOptions& o);

/// Huber's weight of residual e with threshold k (1 inside, k / |e| outside).
double HuberWeight(double e, double k);

struct DenseResult {
  bool ok = false;
  std::string message;
  State state;
  Covariance covariance;
  solvers::RobustStats stats;  ///< |residual| of the final pairs under the final state
  int virtual_pairs = 0;
  int tilted_direct_pairs = 0;
  int iterations = 0;          ///< Gauss-Newton iterations over all rounds
  ModelMisfit misfit;          ///< the model check on the final pairs (model_misfit.hpp)
};

/// Stage 7 from `start` with the pair gate `gate_m` (m). r is held at start.r unless
/// estimate_radius.
DenseResult RefineDense(const Scene& scene, DenseTarget& target, const CalibrationProblem& problem,
                        const State& start, double gate_m, bool estimate_radius,
                        const CalibrationOptions& o);

}  // namespace mirrorcal::calib::internal
