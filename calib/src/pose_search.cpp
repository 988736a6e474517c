#include "mirrorcal/calib/pose_search.hpp"

#include <nlopt.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <exception>
#include <limits>
#include <optional>

#include <Eigen/Eigenvalues>

#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/manifold.hpp"
#include "mirrorcal/solvers/cloud.hpp"
#include "mirrorcal/solvers/kdtree.hpp"

namespace mirrorcal::calib {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

std::string ValidateJointList(const std::vector<int>& joints) {
  if (joints.empty()) return "joints: at least one joint must be searched";
  for (std::size_t i = 0; i < joints.size(); ++i) {
    if (joints[i] < 1 || joints[i] > datasets::kRobotJoints)
      return "joints: joint numbers are 1-based, in [1, 6]";
    for (std::size_t k = 0; k < i; ++k)
      if (joints[k] == joints[i]) return "joints: joint " + std::to_string(joints[i]) + " twice";
  }
  return "";
}

void CheckCellIndices(const datasets::CellConfig& cell, int robot_index, int mirror_index) {
  if (robot_index < 0 || robot_index >= static_cast<int>(cell.robots.size()))
    throw InputError("<options>", "robot_index",
                     "the cell has " + std::to_string(cell.robots.size()) + " robot(s)");
  if (mirror_index < 0 || mirror_index >= static_cast<int>(cell.mirrors.size()))
    throw InputError("<options>", "counting.mirror_index",
                     "the cell has " + std::to_string(cell.mirrors.size()) + " mirror(s)");
}

void CheckInitialJoints(const std::vector<double>& q) {
  const std::string lim = datasets::JointsWithinLimits(q);
  if (!lim.empty()) throw InputError("<options>", "initial_joints", lim);
}

double Seconds(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// N_points

std::string PointCountOptions::Validate() const {
  if (!std::isfinite(alpha) || alpha < 0.0) return "alpha: must be finite and >= 0";
  if (height_threshold_override_m &&
      (!std::isfinite(*height_threshold_override_m) || *height_threshold_override_m < 0.0))
    return "height_threshold_override_m: must be finite and >= 0";
  if (!std::isfinite(mirror_margin_m) || mirror_margin_m < 0.0)
    return "mirror_margin_m: must be finite and >= 0";
  if (mirror_index < 0) return "mirror_index: must be >= 0";
  return "";
}

double EffectiveHeightThreshold(const datasets::CellConfig& cell, const PointCountOptions& options) {
  return options.height_threshold_override_m ? *options.height_threshold_override_m
                                             : cell.HeightThreshold();
}

PointMasks RobotPointMasks(const ScanPair& pair, const datasets::CellConfig& cell,
                           const PointCountOptions& options) {
  ThrowIfInvalid(options.Validate());
  if (options.mirror_index >= static_cast<int>(cell.mirrors.size()))
    throw InputError("<options>", "mirror_index",
                     "the cell has " + std::to_string(cell.mirrors.size()) + " mirror(s)");
  const geometry::TiltUnitModel tilt = cell.tilt.Nominal();
  const geometry::MirrorRectangle mirror = datasets::NominalMirror(cell, options.mirror_index);
  const Mat4 H_real_virtual = geometry::ReflectionMatrix(mirror.plane());
  const double thr = EffectiveHeightThreshold(cell, options);

  PointMasks masks;
  const Points3& D = pair.direct.points;
  masks.direct.assign(D.cols(), false);
  const Mat4 T0 = tilt.TBaseTilted(pair.direct.tilt_rad);
  for (Eigen::Index i = 0; i < D.cols(); ++i) {
    if (!D.col(i).allFinite()) continue;
    const Vec3 X = Apply(T0, Vec3(D.col(i)));
    masks.direct[i] = cell.HeightAboveFloor(X) > thr;
  }

  const Points3& R = pair.reflection.points;
  masks.reflect.assign(R.cols(), false);
  const Mat4 T = tilt.TBaseTilted(pair.reflection.tilt_rad);
  const Vec3 C = T.topRightCorner<3, 1>();  // optical centre of S(theta) in B
  const geometry::RayClassifier via_mirror(mirror, C, options.mirror_margin_m);
  const Mat4 H_T = H_real_virtual * T;
  for (Eigen::Index i = 0; i < R.cols(); ++i) {
    if (!R.col(i).allFinite()) continue;
    const Vec3 p = R.col(i);
    const Vec3 X_v = Apply(T, p);
    // Counted only when seen through the mirror rectangle shrunk by the margin.
    if (via_mirror(X_v) != geometry::RayPath::kViaMirror) continue;
    const Vec3 X = Apply(H_T, p);
    masks.reflect[i] = cell.HeightAboveFloor(X) > thr;
  }
  return masks;
}

PointCount CountRobotPoints(const ScanPair& pair, const datasets::CellConfig& cell,
                            const PointCountOptions& options) {
  const PointMasks m = RobotPointMasks(pair, cell, options);
  PointCount c;
  c.direct = static_cast<int>(std::count(m.direct.begin(), m.direct.end(), true));
  c.reflect = static_cast<int>(std::count(m.reflect.begin(), m.reflect.end(), true));
  c.n_points = c.direct + options.alpha * c.reflect;
  return c;
}

// ---------------------------------------------------------------------------------------------
// Predicted information

std::string InformationOptions::Validate() const {
  if (std::string e = NestedError("counting", counting.Validate()); !e.empty()) return e;
  if (!std::isfinite(overlap_distance_m) || overlap_distance_m <= 0.0)
    return "overlap_distance_m: must be > 0";
  if (normal_neighbours < 3) return "normal_neighbours: must be >= 3";
  if (!std::isfinite(max_planarity) || max_planarity <= 0.0 || max_planarity > 1.0)
    return "max_planarity: must be in (0, 1]";
  return "";
}

Eigen::Matrix<double, 1, 4> PointToPlaneJacobian(const geometry::Plane& plane, double theta_rad,
                                                 double r_m, const Vec3& v_tilted,
                                                 const Vec3& target_normal) {
  const Vec3& n = plane.n;
  const Vec3 Y = Apply(geometry::TiltTransform(theta_rad, r_m), v_tilted);
  const double s = n.dot(Y) + plane.d;
  const Mat3 dX_dn = -2.0 * (s * Mat3::Identity() + n * Y.transpose());
  const Eigen::Matrix<double, 3, 2> dX_dtangent = dX_dn * geometry::SpherePlusJacobian(n);
  const Vec3 dX_dd = -2.0 * n;
  const Vec3 dY_dr(-std::sin(theta_rad), 0.0, std::cos(theta_rad) - 1.0);
  const Vec3 dX_dr = dY_dr - 2.0 * n * n.dot(dY_dr);
  Eigen::Matrix<double, 1, 4> J;
  J.head<2>() = target_normal.transpose() * dX_dtangent;
  J(2) = target_normal.dot(dX_dd);
  J(3) = target_normal.dot(dX_dr);
  return J;
}

InformationPrediction PredictInformation(const ScanPair& pair, const datasets::CellConfig& cell,
                                         const InformationOptions& options) {
  ThrowIfInvalid(options.Validate());
  const PointMasks masks = RobotPointMasks(pair, cell, options.counting);
  const geometry::TiltUnitModel tilt = cell.tilt.Nominal();
  const geometry::Plane plane =
      datasets::NominalMirror(cell, options.counting.mirror_index).plane();
  const Mat4 T0 = tilt.TBaseTilted(pair.direct.tilt_rad);

  // Direct robot points (the target surface) in B with PCA normals.
  std::vector<int> direct_idx;
  for (std::size_t i = 0; i < masks.direct.size(); ++i)
    if (masks.direct[i]) direct_idx.push_back(static_cast<int>(i));
  InformationPrediction out;
  out.log_det = -kInf;
  if (static_cast<int>(direct_idx.size()) < options.normal_neighbours) return out;
  Points3 D(3, static_cast<Eigen::Index>(direct_idx.size()));
  for (std::size_t i = 0; i < direct_idx.size(); ++i)
    D.col(i) = Apply(T0, Vec3(pair.direct.points.col(direct_idx[i])));
  const solvers::KdTree tree(D);
  std::vector<double> planarity;
  const Points3 normals =
      solvers::EstimateNormals(D, tree, options.normal_neighbours, Vec3::Zero(), &planarity);

  const double theta = pair.reflection.tilt_rad;
  const double r = tilt.radius();
  const Mat4 H_T = geometry::ReflectionMatrix(plane) * tilt.TBaseTilted(theta);
  // A noiseless sensor would give infinite information; 0.1 mm keeps the prediction finite.
  constexpr double kMinSigma = 1e-4;
  Eigen::Matrix4d F = Eigen::Matrix4d::Zero();
  for (std::size_t i = 0; i < masks.reflect.size(); ++i) {
    if (!masks.reflect[i]) continue;
    const Vec3 v = pair.reflection.points.col(static_cast<Eigen::Index>(i));
    const Vec3 X = Apply(H_T, v);
    const int j = tree.NearestWithin(X, options.overlap_distance_m, nullptr);
    if (j < 0) continue;
    const Vec3 m = normals.col(j);
    if (!m.allFinite() || planarity[j] > options.max_planarity) continue;
    // The simulator (and the sensor) reports the point at the optical path length L: |v| = L.
    const double sigma = std::max(cell.sensor.Sigma(v.norm()), kMinSigma);
    const Eigen::Matrix<double, 1, 4> J = PointToPlaneJacobian(plane, theta, r, v, m);
    F.noalias() += J.transpose() * J / (sigma * sigma);
    ++out.overlap_points;
  }
  if (options.scale_to_full_resolution)
    F *= static_cast<double>(pair.pixel_stride) * static_cast<double>(pair.pixel_stride);
  out.information = F;
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix4d> es(F);
  const Eigen::Vector4d ev = es.eigenvalues();
  out.min_eigenvalue = std::max(ev(0), 0.0);
  if (ev(0) > 1e-12 * std::max(ev(3), 1e-300)) {
    out.invertible = true;
    out.log_det = ev.array().log().sum();
    out.covariance = es.eigenvectors() * ev.cwiseInverse().asDiagonal() *
                     es.eigenvectors().transpose();
    out.normal_std_rad = std::sqrt(out.covariance(0, 0) + out.covariance(1, 1));
    out.offset_std_m = std::sqrt(out.covariance(2, 2));
    out.radius_std_m = std::sqrt(out.covariance(3, 3));
  }
  return out;
}

// ---------------------------------------------------------------------------------------------
// Constraints

double FloorClearance(const datasets::CellConfig& cell, int robot_index,
                      const std::vector<double>& joints_rad) {
  MIRRORCAL_CHECK(robot_index >= 0 && robot_index < static_cast<int>(cell.robots.size()),
                  "robot_index " << robot_index << " out of range");
  return datasets::LinkFloorClearance(cell.robots[robot_index], joints_rad);
}

// ---------------------------------------------------------------------------------------------
// Algorithm 1

std::string Algorithm1Options::Validate() const {
  std::string e = ValidateJointList(joints);
  if (!e.empty()) return e;
  if (samples_per_joint < 1) return "samples_per_joint: must be >= 1";
  e = NestedError("counting", counting.Validate());
  if (!e.empty()) return e;
  if (!std::isfinite(floor_margin_m)) return "floor_margin_m: must be finite";
  if (robot_index < 0) return "robot_index: must be >= 0";
  return NestedError("information", information.Validate());
}

PoseSearchResult RunAlgorithm1(SensingBackend& backend, const datasets::CellConfig& cell,
                               const std::vector<double>& initial_joints,
                               const Algorithm1Options& options) {
  const auto t0 = std::chrono::steady_clock::now();
  ThrowIfInvalid(options.Validate());
  CheckCellIndices(cell, options.robot_index, options.counting.mirror_index);
  CheckInitialJoints(initial_joints);
  const int captures0 = backend.captures_spent();

  PoseSearchResult res;
  std::vector<double> q = initial_joints;
  std::optional<ScanPair> pair_at_q;  // the scan pair of the current pose, once sensed
  PointCount count_at_q;
  const int n = options.samples_per_joint;
  for (int joint : options.joints) {
    const int k = joint - 1;
    const datasets::JointSpec& spec = datasets::CobottaJoints()[k];
    double best_value = -kInf;
    double best_angle = q[k];
    for (int i = 0; i < n; ++i) {
      const double a = n == 1 ? 0.5 * (spec.min_rad + spec.max_rad)
                       : i == n - 1
                           ? spec.max_rad
                           : spec.min_rad + i * (spec.max_rad - spec.min_rad) / (n - 1);
      PoseTrial trial;
      trial.joints_rad = q;
      trial.joints_rad[k] = a;
      ++res.objective_evaluations;
      if (options.skip_floor_collisions &&
          FloorClearance(cell, options.robot_index, trial.joints_rad) < options.floor_margin_m) {
        trial.objective = -kInf;
        res.trials.push_back(std::move(trial));
        continue;
      }
      ScanPair pair = backend.Sense(trial.joints_rad);
      trial.sensed = true;
      trial.points = CountRobotPoints(pair, cell, options.counting);
      trial.objective = trial.points.n_points;
      if (trial.objective > best_value) {  // ties keep the first angle
        best_value = trial.objective;
        best_angle = a;
        pair_at_q = std::move(pair);
        count_at_q = trial.points;
      }
      res.trials.push_back(std::move(trial));
    }
    if (best_value > -kInf) q[k] = best_angle;  // else every grid pose hit the floor: keep q
  }

  res.joints_rad = q;
  res.captures_spent = backend.captures_spent() - captures0;
  res.floor_clearance_m = FloorClearance(cell, options.robot_index, q);
  if (!pair_at_q) {
    res.termination = "no_feasible_pose";
  } else {
    res.success = true;
    res.termination = "grid_done";
    res.points = count_at_q;
    res.objective = count_at_q.n_points;
    if (options.predict_information) {
      InformationOptions io = options.information;
      io.counting = options.counting;
      res.information = PredictInformation(*pair_at_q, cell, io);
    }
  }
  res.seconds = Seconds(t0);
  return res;
}

// ---------------------------------------------------------------------------------------------
// Model-based search

const char* ToString(SearchCriterion c) {
  switch (c) {
    case SearchCriterion::kPoints: return "points";
    case SearchCriterion::kLogDetInformation: return "logdet";
    case SearchCriterion::kMinEigenvalue: return "min_eigenvalue";
  }
  return "?";
}

namespace {

std::optional<nlopt_algorithm> AlgorithmFromName(const std::string& name) {
  if (name.empty()) return std::nullopt;
  const nlopt_algorithm a = nlopt_algorithm_from_string(name.c_str());
  if (static_cast<int>(a) < 0) return std::nullopt;
  return a;
}

bool IsGlobal(const std::string& name) { return name.rfind("GN_", 0) == 0; }
bool IsLocalDerivativeFree(const std::string& name) { return name.rfind("LN_", 0) == 0; }

struct SearchContext {
  SensingBackend* model = nullptr;
  const datasets::CellConfig* cell = nullptr;
  const ModelSearchOptions* options = nullptr;
  std::vector<double> base_joints;
  PoseSearchResult* result = nullptr;
  double best = -kInf;
  std::optional<InformationPrediction> best_information;
  std::optional<ScanPair> best_pair;
  std::exception_ptr error;
  nlopt_opt running = nullptr;
};

// Feasible poses score >= 0 (N_points >= 0; log det (F + I) >= 0; lambda_min >= 0); infeasible
// ones score below -1, lower the deeper the violation, so the search is pushed back.
double Evaluate(SearchContext& ctx, const double* x) {
  const ModelSearchOptions& o = *ctx.options;
  PoseTrial trial;
  trial.joints_rad = ctx.base_joints;
  for (std::size_t i = 0; i < o.joints.size(); ++i) {
    const datasets::JointSpec& spec = datasets::CobottaJoints()[o.joints[i] - 1];
    trial.joints_rad[o.joints[i] - 1] = std::clamp(x[i], spec.min_rad, spec.max_rad);
  }
  ++ctx.result->objective_evaluations;
  const double clearance = FloorClearance(*ctx.cell, o.robot_index, trial.joints_rad);
  if (clearance < o.floor_margin_m) {
    trial.objective = -2.0 - 100.0 * (o.floor_margin_m - clearance);
    ctx.result->trials.push_back(trial);
    return trial.objective;
  }
  ScanPair pair = ctx.model->Sense(trial.joints_rad);
  trial.sensed = true;
  trial.points = CountRobotPoints(pair, *ctx.cell, o.counting);
  std::optional<InformationPrediction> info;
  if (trial.points.reflect == 0) {
    trial.objective = -1.0;  // the mirror does not see the robot
  } else if (o.criterion == SearchCriterion::kPoints) {
    trial.objective = trial.points.n_points;
  } else {
    InformationOptions io = o.information;
    io.counting = o.counting;
    info = PredictInformation(pair, *ctx.cell, io);
    // log det (F + I): a 1 rad / 1 m prior keeps the criterion finite for unobserved directions.
    const Eigen::Vector4d ev =
        Eigen::SelfAdjointEigenSolver<Eigen::Matrix4d>(info->information).eigenvalues();
    trial.objective = o.criterion == SearchCriterion::kLogDetInformation
                          ? (ev.array().max(0.0) + 1.0).log().sum()
                          : std::max(ev(0), 0.0);
  }
  if (trial.objective > ctx.best) {
    ctx.best = trial.objective;
    ctx.best_information = info;
    ctx.best_pair = std::move(pair);
    ctx.result->joints_rad = trial.joints_rad;
    ctx.result->points = trial.points;
    ctx.result->objective = trial.objective;
  }
  ctx.result->trials.push_back(std::move(trial));
  return ctx.result->trials.back().objective;
}

double NloptObjective(unsigned n, const double* x, double* grad, void* data) {
  auto& ctx = *static_cast<SearchContext*>(data);
  if (grad) std::fill(grad, grad + n, 0.0);  // derivative-free algorithms only
  try {
    return Evaluate(ctx, x);
  } catch (...) {
    ctx.error = std::current_exception();
    nlopt_force_stop(ctx.running);
    return -kInf;
  }
}

std::string RunStage(SearchContext& ctx, nlopt_algorithm algorithm, int max_evals,
                     const std::vector<double>& lower, const std::vector<double>& upper,
                     std::vector<double>& x, double initial_step) {
  const unsigned dim = static_cast<unsigned>(x.size());
  nlopt_opt opt = nlopt_create(algorithm, dim);
  MIRRORCAL_CHECK(opt != nullptr, "nlopt_create failed");
  ctx.running = opt;
  nlopt_set_lower_bounds(opt, lower.data());
  nlopt_set_upper_bounds(opt, upper.data());
  nlopt_set_max_objective(opt, NloptObjective, &ctx);
  nlopt_set_maxeval(opt, max_evals);
  if (initial_step > 0.0) {
    nlopt_set_initial_step1(opt, initial_step);
    nlopt_set_xtol_abs1(opt, 1e-4);  // 0.006 deg: far below any visible change of the counts
  }
  double f = 0.0;
  const nlopt_result r = nlopt_optimize(opt, x.data(), &f);
  nlopt_destroy(opt);
  ctx.running = nullptr;
  if (ctx.error) std::rethrow_exception(ctx.error);
  return nlopt_result_to_string(r);
}

}  // namespace

std::string ModelSearchOptions::Validate() const {
  std::string e = ValidateJointList(joints);
  if (!e.empty()) return e;
  if (!AlgorithmFromName(global_algorithm) || !IsGlobal(global_algorithm))
    return "global_algorithm: '" + global_algorithm + "' is not an NLopt GN_* algorithm";
  if (!local_algorithm.empty() &&
      (!AlgorithmFromName(local_algorithm) || !IsLocalDerivativeFree(local_algorithm)))
    return "local_algorithm: '" + local_algorithm + "' is not an NLopt LN_* algorithm";
  if (max_evaluations < 2) return "max_evaluations: must be >= 2";
  if (!std::isfinite(local_fraction) || local_fraction < 0.0 || local_fraction >= 1.0)
    return "local_fraction: must be in [0, 1)";
  if (!std::isfinite(local_initial_step_rad) || local_initial_step_rad <= 0.0)
    return "local_initial_step_rad: must be > 0";
  if (!std::isfinite(floor_margin_m)) return "floor_margin_m: must be finite";
  if (robot_index < 0) return "robot_index: must be >= 0";
  e = NestedError("counting", counting.Validate());
  if (!e.empty()) return e;
  return NestedError("information", information.Validate());
}

PoseSearchResult RunModelSearch(SensingBackend& model, const datasets::CellConfig& cell,
                                const std::vector<double>& initial_joints,
                                const ModelSearchOptions& options) {
  const auto t0 = std::chrono::steady_clock::now();
  ThrowIfInvalid(options.Validate());
  CheckCellIndices(cell, options.robot_index, options.counting.mirror_index);
  CheckInitialJoints(initial_joints);
  const int evals0 = model.captures_spent();

  PoseSearchResult res;
  SearchContext ctx;
  ctx.model = &model;
  ctx.cell = &cell;
  ctx.options = &options;
  ctx.base_joints = initial_joints;
  ctx.result = &res;

  std::vector<double> lower, upper, x;
  for (int j : options.joints) {
    const datasets::JointSpec& spec = datasets::CobottaJoints()[j - 1];
    lower.push_back(spec.min_rad);
    upper.push_back(spec.max_rad);
    x.push_back(initial_joints[j - 1]);
  }
  nlopt_srand(options.seed);
  const int local_evals =
      options.local_algorithm.empty()
          ? 0
          : static_cast<int>(std::floor(options.local_fraction * options.max_evaluations));
  const int global_evals = options.max_evaluations - local_evals;
  res.termination = "global " + RunStage(ctx, *AlgorithmFromName(options.global_algorithm),
                                         global_evals, lower, upper, x, 0.0);
  if (local_evals > 0 && ctx.best >= 0.0) {
    // Polish from the best pose seen (the global stage's x is its last evaluation for some
    // algorithms).
    for (std::size_t i = 0; i < options.joints.size(); ++i)
      x[i] = res.joints_rad[options.joints[i] - 1];
    res.termination += ", local " + RunStage(ctx, *AlgorithmFromName(options.local_algorithm),
                                             local_evals, lower, upper, x,
                                             options.local_initial_step_rad);
  }
  res.model_evaluations = model.captures_spent() - evals0;
  res.captures_spent = 0;  // the digital twin spends no real capture
  if (ctx.best < 0.0 || !ctx.best_pair) {
    res.success = false;
    res.termination += ", no_feasible_pose";
    if (res.joints_rad.empty()) res.joints_rad = initial_joints;
  } else {
    res.success = true;
    if (ctx.best_information) {
      res.information = *ctx.best_information;
    } else {
      InformationOptions io = options.information;
      io.counting = options.counting;
      res.information = PredictInformation(*ctx.best_pair, cell, io);
    }
  }
  res.floor_clearance_m = FloorClearance(cell, options.robot_index, res.joints_rad);
  res.seconds = Seconds(t0);
  return res;
}

}  // namespace mirrorcal::calib
