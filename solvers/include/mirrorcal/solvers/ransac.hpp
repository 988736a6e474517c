#pragma once
/// @file ransac.hpp
/// RANSAC initialisers from putative (e.g. FPFH) correspondences.
///
///  - ReflectionRansac estimates a pure reflection (a mirror plane) directly from virtual points
///    (mirror images, in the base frame, NOT pre-reflected) and real points. One correspondence
///    fixes a reflection (geometry::PlaneFromCorrespondence), so hypotheses are 1-point.
///  - RigidRansac is the paper's initialisation (Open3D's RANSAC on FPFH): a 6-DOF rigid motion
///    between a source cloud (the virtual cloud pre-reflected with a nominal mirror) and a target,
///    from 3-point hypotheses. Its result composed with the nominal reflection must be projected
///    back to a pure reflection (geometry::NearestReflection).
///
/// Both score a hypothesis by the number of source points whose image lands within
/// `inlier_threshold_m` of the target cloud (a fixed seeded subset first, then the best few on
/// all points), and stop early when the correspondence inlier ratio w of the best hypothesis
/// makes another all-inlier sample unlikely: k >= log(1 - confidence) / log(1 - w^s), s the
/// sample size. Deterministic for a given seed.

#include <cstdint>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "mirrorcal/geometry/mirror.hpp"
#include "mirrorcal/geometry/types.hpp"
#include "mirrorcal/solvers/rigid_icp.hpp"

namespace mirrorcal::solvers {

/// (source/virtual column, target column) pairs, e.g. from MatchFeatures.
using Correspondences = std::vector<std::pair<int, int>>;

struct ReflectionRansacOptions {
  std::uint64_t seed = 1;            ///< seeds std::mt19937_64
  int max_iterations = 2000;         ///< hypotheses drawn at most (>= 1)
  double confidence = 0.999;         ///< early-termination probability, in (0, 1]; 1 disables
  double inlier_threshold_m = 0.02;  ///< metres, > 0: reflected virtual point to target cloud
  /// Prior mirror plane (e.g. the nominal mirror from the cell file); hypotheses far from it are
  /// rejected before scoring.
  geometry::Plane prior = geometry::Plane{Vec3::UnitX(), 1.2};
  double max_normal_deviation_rad = 0.6;  ///< radians, in (0, pi]; vs the prior normal
  double max_offset_deviation_m = 0.3;    ///< metres, > 0; |d - d_prior| after canonicalising
  int scoring_subset_size = 1000;   ///< virtual points scored per hypothesis (>= 1)
  int rescore_top_k = 5;            ///< best hypotheses rescored on all virtual points (>= 1)
  int refine_iterations = 3;        ///< closed-form refits on inlier correspondences (>= 0)

  /// "" or "<field>: <reason>" for the first field out of range (geometry/error.hpp).
  std::string Validate() const;
};

struct ReflectionRansacResult {
  bool success = false;
  std::string failure_reason;  ///< empty on success
  geometry::Plane plane;       ///< canonical (d >= 0); meaningful only on success
  /// Virtual points (all finite ones) whose reflection lies within the threshold of the target.
  int inlier_count = 0;
  double inlier_ratio = 0.0;   ///< inlier_count / finite virtual points
  /// Correspondences consistent with `plane` (|H v - p| < threshold) and their share.
  int correspondence_inliers = 0;
  double correspondence_inlier_ratio = 0.0;
  /// RMS of |H v - p| over the inlier correspondences (metres).
  double correspondence_rms_m = 0.0;
  int iterations = 0;           ///< hypotheses drawn
  int rejected_by_prior = 0;    ///< hypotheses outside the prior's normal/offset bounds
  int degenerate_samples = 0;   ///< samples with v == p (no plane)
};

/// 1-point RANSAC for a mirror plane, then a closed-form least-squares refit.
/// @param virtual_points 3 x N virtual (mirror-image) points in the base frame.
/// @param target_points 3 x M real points in the base frame.
/// @param correspondences (virtual column, target column); indices out of range throw
///        InputError("<input>", "correspondences", ...).
/// Refit: min over (n, d) of sum |H_m v_i - p_i|^2. With w_i = v_i - p_i and the midpoints
/// m_i = (v_i + p_i) / 2, H_m v - p = w - 2 (n.v + d) n and the cost per pair is exactly
/// |w|^2 - (n.w)^2 + 4 (n.m + d)^2. Hence d = -n.mean(m) and n is the unit eigenvector of the
/// smallest eigenvalue of 4 C_m - W, with C_m = sum (m_i - mean m)(m_i - mean m)^T the
/// midpoint scatter and W = sum w_i w_i^T.
ReflectionRansacResult ReflectionRansac(const Points3& virtual_points,
                                        const Points3& target_points,
                                        const Correspondences& correspondences,
                                        const ReflectionRansacOptions& options);

/// The closed-form refit above on explicit pairs (v_i, p_i) (columns). std::nullopt when fewer
/// than 3 pairs or the smallest eigenvalue is not unique enough to define a normal.
std::optional<geometry::Plane> FitReflection(const Points3& virtual_points,
                                             const Points3& real_points);

struct RigidRansacOptions {
  std::uint64_t seed = 1;            ///< seeds std::mt19937_64
  int max_iterations = 100000;       ///< hypotheses drawn at most (>= 1)
  double confidence = 0.999;         ///< early-termination probability, in (0, 1]; 1 disables
  double inlier_threshold_m = 0.02;  ///< metres, > 0
  /// Open3D's CorrespondenceCheckerBasedOnEdgeLength: every edge of the sample must satisfy
  /// |e_src| > s |e_tgt| and |e_tgt| > s |e_src|; in (0, 1], 0 disables.
  double edge_length_similarity = 0.9;
  double min_sample_edge_m = 0.01;   ///< metres, >= 0: reject near-degenerate samples
  int scoring_subset_size = 1000;    ///< source points scored per hypothesis (>= 1)
  int rescore_top_k = 5;             ///< best hypotheses rescored on all source points (>= 1)

  /// "" or "<field>: <reason>" for the first field out of range (geometry/error.hpp).
  std::string Validate() const;
};

struct RigidRansacResult {
  bool success = false;
  std::string failure_reason;
  Mat4 T_target_source = Mat4::Identity();  ///< meaningful only on success
  int inlier_count = 0;         ///< source points within the threshold of the target cloud
  double inlier_ratio = 0.0;    ///< inlier_count / finite source points
  int correspondence_inliers = 0;
  double correspondence_inlier_ratio = 0.0;
  double correspondence_rms_m = 0.0;
  int iterations = 0;
  int rejected_by_checker = 0;  ///< samples rejected by the edge-length / degeneracy checks
};

/// 3-point RANSAC (Umeyama without scale on each sample, then a least-squares refit on the
/// inlier correspondences) for T_target_source.
RigidRansacResult RigidRansac(const Points3& source_points, const Points3& target_points,
                              const Correspondences& correspondences,
                              const RigidRansacOptions& options);

}  // namespace mirrorcal::solvers
