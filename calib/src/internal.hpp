#pragma once
// Internal pieces of the calibration pipeline, shared by calibrate.cpp, select.cpp, nls.cpp and
// rigid.cpp. Not installed.
#include <memory>
#include <vector>

#include "mirrorcal/calib/calibrate.hpp"
#include "mirrorcal/calib/cost.hpp"
#include "mirrorcal/solvers/kdtree.hpp"

namespace mirrorcal::calib::internal {

/// One downsampled source cloud from a tilted scan, in its own frame S(theta).
struct Source {
  double tilt_rad = 0.0;
  bool via_mirror = true;
  Points3 points;    ///< S(theta)
  Points3 normals;   ///< S(theta), oriented toward the sensor; NaN where unknown
};

struct State;

/// Stages 1-2: everything the estimators need, downsampled and with normals.
struct Prepared {
  Points3 target;          ///< direct scan, frame B
  Points3 target_normals;
  std::vector<LocalSurface> surfaces;  ///< tangent plane of the direct surface at each target point
  std::unique_ptr<solvers::KdTree> tree;
  std::vector<Source> sources;  ///< virtual ones and tilted-direct ones
  PointCounts counts;
  int threads = 1;              ///< for the association loops (results do not depend on it)
};

/// Splits, downsamples, selects and computes normals. Throws nothing; empty clouds are
/// reported through counts (the caller turns them into a failed summary).
/// `estimate` (optional) replaces the nominal mirror and radius for the floor/structure split.
Prepared Prepare(const CalibrationProblem& problem, const CalibrationOptions& options,
                 const State* estimate = nullptr);

/// Current estimate of the joint model.
struct State {
  geometry::Plane plane;
  double r = 0.06;
};

/// Maps a source cloud to real space with the state: H_m H_S v (virtual) or H_S p (direct).
Mat4 SourceToReal(const Source& s, const State& state);

/// The virtual sources of all tilts stacked into one cloud: T_left * H_S(theta, r) v for each
/// source point (frame B when T_left = I). `normals`, if given, receives the normals rotated
/// alike.
Points3 StackVirtual(const Prepared& prep, double r, const Mat4& T_left,
                     Points3* normals = nullptr);

/// A point-to-plane pair for the joint solve.
struct Pair {
  int source = 0;     ///< index into Prepared::sources
  Vec3 p;             ///< source point in S(theta)
  int target = 0;     ///< index into Prepared::target / surfaces
};

/// Associates every source point with the target under `state` (gate, normal test).
std::vector<Pair> AssociateAll(const Prepared& prep, const State& state, double gate_m,
                               double max_normal_angle_rad, int* matched_virtual,
                               int* total_virtual);

/// Point-to-surface residual of a pair under a state (metres).
double Residual(const Prepared& prep, const Pair& pair, const State& state);

struct NlsResult {
  State state;
  bool usable = false;
  std::string message;
  int iterations = 0;
  double initial_cost = 0.0;
  double final_cost = 0.0;
};

/// Stage 5: one Ceres solve over (n on SphereManifold<3>, d, r) with fixed pairs.
NlsResult SolveJoint(const Prepared& prep, const std::vector<Pair>& pairs, const State& init,
                     bool estimate_radius, const CalibrationOptions& options);

struct Covariance {
  bool ok = false;
  Eigen::Matrix4d tangent = Eigen::Matrix4d::Zero();      // (dn1, dn2, d, r)
  Eigen::Matrix<double, 5, 5> ambient = Eigen::Matrix<double, 5, 5>::Zero();  // (n, d, r)
};

/// Stage 6: covariance of (n, d, r) at `state` from the pairs' Jacobians, scaled by the robust
/// residual variance sigma2 (m^2). r's rows are zero when it is held.
Covariance ComputeCovariance(const Prepared& prep, const std::vector<Pair>& pairs,
                             const State& state, bool estimate_radius, double sigma2,
                             const CalibrationOptions& options);

}  // namespace mirrorcal::calib::internal

namespace mirrorcal::calib::internal {

/// Stage 3 result.
struct InitResult {
  bool ok = false;
  std::string message;
  geometry::Plane plane;
  int inliers = 0;
};

/// Stage 3: FPFH matches between the virtual cloud pre-reflected with the nominal mirror and
/// the direct cloud, then 1-point reflection RANSAC (ransac_init.cpp).
InitResult RansacInitialise(const Prepared& prep, const CalibrationProblem& problem,
                            const CalibrationOptions& options);

/// The paper's method (rigid.cpp): fills plane, H, residual figures of `out`.
void CalibrateRigid(const Prepared& prep, const CalibrationProblem& problem,
                    const CalibrationOptions& options, CalibrationSummary* out);

}  // namespace mirrorcal::calib::internal
