#pragma once
// Internal pieces of the calibration pipeline, shared by the stages (select.cpp, ransac_init.cpp,
// start_search.cpp, joint_refinement.cpp, nls.cpp, gates.cpp, rigid.cpp) and calibrate.cpp.
// Not installed.
#include <chrono>
#include <ctime>
#include <memory>
#include <sstream>
#include <vector>

#include "mirrorcal/calib/calibrate.hpp"
#include "cost.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/solvers/kdtree.hpp"
#include "mirrorcal/solvers/projective_index.hpp"

namespace mirrorcal::calib::internal {

// The direct sensor loses returns below ~30 degrees grazing (docs/cell.md); surfaces seen
// flatter than this from the origin cannot be matched in the direct scan.
constexpr double kMinDirectViewAngleRad = 25.0 * M_PI / 180.0;

// Logs the wall time of a stage at debug level when it goes out of scope, with the CPU time over
// it of the process (all threads) and of the calling thread. On a machine shared with other jobs
// the CPU times are the steadier measure of a stage's cost; on idle cores its wall time is about
// the larger of the calling thread's CPU and the process's CPU over the threads (the calling
// thread's share above that is serial work).
class StageTimer {
 public:
  explicit StageTimer(const char* name)
      : name_(name),
        t0_(std::chrono::steady_clock::now()),
        cpu0_(CpuMs(CLOCK_PROCESS_CPUTIME_ID)),
        thread0_(CpuMs(CLOCK_THREAD_CPUTIME_ID)) {}
  ~StageTimer() {
    const double ms =
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0_).count();
    std::ostringstream os;
    os << "calibrate: " << name_ << " " << ms << " ms (CPU "
       << CpuMs(CLOCK_PROCESS_CPUTIME_ID) - cpu0_ << " ms, this thread "
       << CpuMs(CLOCK_THREAD_CPUTIME_ID) - thread0_ << " ms)";
    Log(LogLevel::kDebug, os.str());
  }

 private:
  static double CpuMs(clockid_t clock) {
    timespec ts{};
    clock_gettime(clock, &ts);
    return 1e3 * static_cast<double>(ts.tv_sec) + 1e-6 * static_cast<double>(ts.tv_nsec);
  }
  const char* name_;
  std::chrono::steady_clock::time_point t0_;
  double cpu0_, thread0_;
};


/// One downsampled source cloud from a tilted scan, in its own frame S(theta).
struct Source {
  double tilt_rad = 0.0;
  bool via_mirror = true;
  Points3 points;    ///< S(theta)
  Points3 normals;   ///< S(theta), oriented toward the sensor; NaN where unknown
};

struct State;

/// The direct scan's samples the virtual points are matched against (frame B).
struct TargetSamples {
  Points3 points;
  Points3 normals;
  std::vector<LocalSurface> surfaces;  ///< tangent plane of the direct surface at each point
  /// Per sample: its distance to the nearest other sample (m) on the structure above the floor;
  /// +inf on the floor, whose plane extrapolates exactly past the edge of what was sampled.
  /// Empty when the options' nls.tangential_gate_factor is 0 (nothing reads it then).
  std::vector<double> spacing;
  std::shared_ptr<const solvers::KdTree> tree;
};

/// One reflection scan split at the nominal mirror rectangle (stage 1), frame S(theta).
struct SplitScan {
  double tilt_rad = 0.0;
  Points3 virtual_points;  ///< rays through the rectangle shrunk by the margin
  Points3 direct_points;   ///< rays clear of the rectangle grown by the margin
  /// Voxel-decimated copies the normals are computed against (null when empty / unused).
  std::shared_ptr<const solvers::KdTree> virtual_reference, direct_reference;
};

/// What does not depend on the estimate, computed once per calibration and shared by both
/// selection passes: the split, the normals' reference clouds and the target samples.
struct Scene {
  const Points3* direct = nullptr;  ///< the problem's direct scan, frame B (not owned)
  std::shared_ptr<const solvers::KdTree> direct_reference;
  std::vector<SplitScan> scans;
  int ambiguous = 0;
  /// Budgets of the target samples (floor, structure), from the options given to SplitScans:
  /// the coarse pass shares the full-budget target (only its sources are thinned).
  Eigen::Index target_floor_budget = 0, target_structure_budget = 0;
  /// Target samples per selection ([0] static surfaces, [1] robot only), filled on first use.
  std::shared_ptr<const TargetSamples> target[2];
  /// The full direct scan's projective index, built on first use (stage 7, the free-space gate)
  /// and shared between them: DirectIndex().
  std::shared_ptr<const solvers::ProjectiveIndex> direct_index;
};

/// The scene's direct_index, built (with `threads`, the same index for any count) if not yet.
const std::shared_ptr<const solvers::ProjectiveIndex>& DirectIndex(
    Scene& scene, const CalibrationProblem& problem, int threads);

/// Stage 1: the split and the reference clouds (select.cpp).
Scene SplitScans(const CalibrationProblem& problem, const CalibrationOptions& options);

/// Stages 1-2: everything the estimators need, downsampled and with normals.
struct Prepared {
  std::shared_ptr<const TargetSamples> target_samples;
  std::vector<Source> sources;  ///< virtual ones and tilted-direct ones
  PointCounts counts;
  int threads = 1;              ///< for the association loops (results do not depend on it)

  const Points3& target() const { return target_samples->points; }
  const Points3& target_normals() const { return target_samples->normals; }
  const LocalSurface& surface(int i) const { return target_samples->surfaces[i]; }
  const solvers::KdTree& tree() const { return *target_samples->tree; }
};

/// Stage 2: selects, subsamples and computes normals of the scene's clouds for `options`
/// (selection and source budgets). The target samples are cached in `scene` per selection. `estimate` (optional) replaces the nominal mirror for
/// the floor/structure split of the virtual points. Throws nothing; empty clouds are reported
/// through counts (the caller turns them into a failed summary).
Prepared Prepare(Scene& scene, const CalibrationProblem& problem, const CalibrationOptions& options,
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

/// Associates every source point with the target under `state` (gate, normal test). With
/// tangential_factor > 0 a pair is also dropped when its source point lies farther from the
/// target sample along the sample's tangent plane than tangential_factor x the sample's spacing
/// (NlsOptions::tangential_gate_factor explains why). `matched_virtual` counts the virtual
/// points within the gate, before the tangential test.
std::vector<Pair> AssociateAll(const Prepared& prep, const State& state, double gate_m,
                               double max_normal_angle_rad, int* matched_virtual,
                               int* total_virtual, double tangential_factor = 0.0);

/// Point-to-surface residual of a pair under a state (metres).
double Residual(const Prepared& prep, const Pair& pair, const State& state);

struct NlsResult {
  State state;
  bool usable = false;      ///< Ceres' IsSolutionUsable: converged or stopped at its limit
  bool converged = false;   ///< Ceres' CONVERGENCE (a tolerance was met)
  std::string message;
  int iterations = 0;
  double initial_cost = 0.0;
  double final_cost = 0.0;
};

/// Stage 5: one Ceres solve over (n on SphereManifold<3>, d, r) with fixed pairs.
NlsResult SolveJoint(const Prepared& prep, const std::vector<Pair>& pairs, const State& init,
                     bool estimate_radius, const NlsOptions& options, int threads);

struct Covariance {
  bool ok = false;
  Eigen::Matrix4d tangent = Eigen::Matrix4d::Zero();      // (dn1, dn2 [rad], d, r)
  Eigen::Matrix<double, 5, 5> ambient = Eigen::Matrix<double, 5, 5>::Zero();  // (n, d, r)
};

/// Stage 6: covariance of (n, d, r) at `state`: Ceres' (J^T J)^-1, corrected by a
/// cluster-robust (sandwich) estimate of the residuals' covariance with one cluster per target
/// sample (nls.cpp). Tangent coordinates of the normal are in radians. r's rows are zero when
/// it is held. `threads` evaluate the Jacobian's rows (the result does not depend on it).
Covariance ComputeCovariance(const Prepared& prep, const std::vector<Pair>& pairs,
                             const State& state, bool estimate_radius, const NlsOptions& options,
                             int threads = 1);

/// The orthonormal basis (3 x 2) of the tangent plane at the unit normal `n` in which
/// Covariance::tangent's (dn1, dn2) are expressed (Ceres' SphereManifold at n, in radians):
/// a small turn dn of the normal has tangent coordinates B^T dn.
Eigen::Matrix<double, 3, 2> NormalTangentBasis(const Vec3& n);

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

/// The paper's robot points (rigid.cpp, step 1), frame B: the direct points and the virtual
/// points pre-reflected with the nominal mirror, H_nominal H_S(theta, r0) v, whose heights
/// above the floor exceed problem.height_threshold_m (finite, within max_range_m).
struct RobotPoints {
  Points3 direct;
  Points3 virtual_pre;
};
RobotPoints SelectRobotPoints(const Scene& scene, const CalibrationProblem& problem,
                              const CalibrationOptions& options);

/// The paper's method (rigid.cpp) on the split scans: fills the point counts, plane, residual
/// figures and termination of `out`, and applies its own acceptance gates.
void CalibrateRigid(const Scene& scene, const CalibrationProblem& problem,
                    const CalibrationOptions& options, CalibrationSummary* out);

/// `raw`'s reflection scans with every point whose ray from the tilted optical centre crosses
/// raw.nominal_mirror (no margin: the split's shrunk rectangle is inside it) corrected for
/// `glass` (raw.mirror_glass, or another thickness of it) at the front face's normal
/// `normal_base` (frame B), written into `out`'s scans. `out` is a copy of raw (its scans of
/// the same sizes) or raw itself: each point is read before it is written. The offset
/// (geometry::SecondSurfaceOffset) is a vector in its ray's frame, so it is applied in S(theta)
/// with the normal rotated into it: n_S = R_base_tilted^T n_B (the rotation does not depend on
/// the radius, so raw's nominal radius serves).
void CorrectForGlass(const CalibrationProblem& raw, const geometry::MirrorGlass& glass,
                     const Vec3& normal_base, CalibrationProblem* out);

/// The problem as seen under a calibration (plane, tilt radius), which ScoreCalibration and the
/// report's residuals evaluate (score.cpp): the problem validated and the plane and radius
/// finite (InputError otherwise), the nominal mirror moved onto the plane (RectangleOnPlane, so
/// that the split follows the calibrated mirror), the tilt axis at z_B = -radius, and, for a
/// second-surface mirror (mirror_glass enabled), the returns through the glass corrected at the
/// plane's normal (CorrectForGlass), as Calibrate matched them.
CalibrationProblem ProblemUnderCalibration(const CalibrationProblem& problem,
                                           const geometry::Plane& plane, double radius_m);

}  // namespace mirrorcal::calib::internal
