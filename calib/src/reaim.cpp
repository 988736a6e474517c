// The re-aim: a coarse mirror from a capture the calibration could not use, and a second capture
// at the tilts aimed through it (reaim.hpp explains why).
#include "mirrorcal/calib/reaim.hpp"

#include <algorithm>
#include <cmath>
#include <memory>
#include <iomanip>
#include <sstream>

#include "internal.hpp"
#include "mirrorcal/calib/capture_problem.hpp"
#include "mirrorcal/datasets/simulated_calibration.hpp"
#include "mirrorcal/datasets/simulator.hpp"
#include "mirrorcal/solvers/kdtree.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/tilt.hpp"

namespace mirrorcal::calib {
namespace {

// The coarse grid: tips of +-kTips x 0.5 deg, shifts of +-kShifts x 1 cm, about 2000 points:
// the initialisation range the calibration is built for (+-15 deg, +-50 mm) with a margin.
// Wider grids find spurious planes: at -23.5 deg and +40 cm a mirror tipped the other way maps
// twice as many of the points seen through a +15 deg mirror onto the floor plane as the true
// one does (most of them are not the floor), from beyond the mirror.
constexpr int kTips = 40;
constexpr double kTipStepRad = 0.5 * M_PI / 180.0;
constexpr int kShifts = 10;
constexpr double kShiftStepM = 0.01;
constexpr std::size_t kCoarseSamples = 2000;
// A reflected floor point counts within this of the floor: the grid's own error (half a step
// of 0.5 deg is ~1.5 cm at 3.5 m of optical path) and the range noise.
constexpr double kFloorBandM = 0.03;
// The tilt scan of ReaimedTilts: every 0.5 deg, rays of a 40 x 32 grid of the image.
constexpr double kScanStepRad = 0.5 * M_PI / 180.0;
constexpr int kPredictCols = 40, kPredictRows = 32;
// The overlap scan of ReaimedTilts: every kPlanStepRad, over mirrors turned by +-kPlanYawRad
// about the vertical and shifted by +-kPlanShiftM about the coarse one (its uncertainty), at the
// tilts whose image holds at least kPlanMinMirrorShare of the coarse mirror.
constexpr double kPlanStepRad = 1.0 * M_PI / 180.0;
constexpr double kPlanYawRad = 5.0 * M_PI / 180.0;
constexpr double kPlanShiftM = 0.05;
constexpr double kPlanMinMirrorShare = 0.05;

// Calls ray(C, dir) for the rays of a kPredictCols x kPredictRows grid of the image at
// `tilt_cmd_rad` (nominal tilt unit; C the optical centre, dir unit, frame B).
template <typename Ray>
void ForEachPredictRay(const datasets::CellConfig& cell, double tilt_cmd_rad, Ray&& ray) {
  const datasets::SensorConfig& sensor = cell.sensor;
  const Mat4 T = cell.tilt.Nominal().TBaseTilted(tilt_cmd_rad);
  const Vec3 C = T.topRightCorner<3, 1>();
  const Mat3 R = T.topLeftCorner<3, 3>();
  const double fx = sensor.fx(), fy = sensor.fy();
  const double w = sensor.width_px, h = sensor.height_px;
  for (int j = 0; j < kPredictRows; ++j)
    for (int i = 0; i < kPredictCols; ++i) {
      const double u = (i + 0.5) * w / kPredictCols, v = (j + 0.5) * h / kPredictRows;
      ray(C, Vec3((R * Vec3((u - 0.5 * w) / fx, (v - 0.5 * h) / fy, 1.0)).normalized()));
    }
}

// Share of the grid's rays at `tilt_cmd_rad` that meet `mirror`.
double PredictedMirrorPixels(const datasets::CellConfig& cell,
                             const geometry::MirrorRectangle& mirror, double tilt_cmd_rad) {
  int hit = 0;
  ForEachPredictRay(cell, tilt_cmd_rad, [&](const Vec3& C, const Vec3& dir) {
    hit += mirror.IntersectRay(C, dir).has_value();
  });
  return double(hit) / (kPredictCols * kPredictRows);
}

}  // namespace

std::string ReaimOptions::Validate() const {
  if (!(coarse_min_points >= 10 && coarse_min_points <= 1000))
    return "coarse_min_points: must be in [10, 1000]";
  if (!(coarse_min_support >= 0.0 && coarse_min_support <= 1.0))
    return "coarse_min_support: must be in [0, 1]";
  if (!(tilt_count >= 1 && tilt_count <= 20)) return "tilt_count: must be in [1, 20]";
  if (!(tilt_spacing_rad >= 0.0 && tilt_spacing_rad <= 0.5))
    return "tilt_spacing_rad: must be in [0, 0.5] (radians)";
  return "";
}

CoarseMirror EstimateMirrorCoarsely(const CalibrationProblem& problem,
                                    const CalibrationOptions& options, const ReaimOptions& reaim) {
  ThrowIfInvalid(options.Validate(), "<options>");
  ThrowIfInvalid(reaim.Validate(), "<options>");
  ThrowIfInvalid(problem.Validate(), "<input>");
  internal::StageTimer timer("coarse estimate for the re-aim");
  CoarseMirror out;
  const geometry::Plane nominal = problem.nominal_mirror.plane().Canonical();
  out.plane = nominal;
  // The points seen through the nominal rectangle (stage 1's split), in B with the nominal r.
  // Of a mirror tipped far up they are mostly the floor beyond what the direct scan sees, so
  // the direct surface cannot score them; the floor plane, which the cell knows, can: under
  // the right mirror the reflected floor points lie on it. A turn about the mirror's vertical
  // axis maps the floor onto itself and is not seen; the aim does not need it (the tilt turns
  // about the horizontal axis, and a sideways turn of the view is nothing a tilt corrects).
  CalibrationOptions o = options;
  o.method = Method::kRigid;  // the split alone, without the normals' reference clouds
  const internal::Scene scene = internal::SplitScans(problem, o);
  const double r0 = problem.nominal_tilt.radius();
  std::size_t total = 0;
  for (const internal::SplitScan& sc : scene.scans) total += sc.virtual_points.cols();
  if (total < static_cast<std::size_t>(reaim.coarse_min_points)) {
    out.message = "only " + std::to_string(total) + " points seen through the mirror";
    return out;
  }
  const std::size_t stride = std::max<std::size_t>(1, total / kCoarseSamples);
  std::vector<Vec3> V;
  for (const internal::SplitScan& sc : scene.scans) {
    const Mat4 T_base_tilted = geometry::TiltTransform(sc.tilt_rad, r0);
    for (Eigen::Index i = 0; i < sc.virtual_points.cols(); i += static_cast<Eigen::Index>(stride))
      V.push_back(Apply(T_base_tilted, Vec3(sc.virtual_points.col(i))));
  }
  // Grid over the tip about the nominal rectangle's horizontal axis u through its centre and
  // the shift along the tipped normal, scored by the points H_m maps within kFloorBand of the
  // floor; ties go to the cell nearest the nominal plane.
  const Vec3 axis = problem.nominal_mirror.u.normalized();
  const Vec3 pivot = nominal.Project(problem.nominal_mirror.center);
  auto plane_at = [&](int t, int k) {
    const Vec3 n = Eigen::AngleAxisd(t * kTipStepRad, axis) * nominal.n;
    return geometry::Plane{n, -n.dot(pivot) + k * kShiftStepM};
  };
  int best = -1, best_t = 0, best_k = 0;
  for (int t = -kTips; t <= kTips; ++t)
    for (int k = -kShifts; k <= kShifts; ++k) {
      const Mat4 H = geometry::ReflectionMatrix(plane_at(t, k));
      int score = 0;
      for (const Vec3& v : V) score += std::abs(problem.HeightAboveFloor(Apply(H, v))) < kFloorBandM;
      if (score > best || (score == best && std::abs(t) + std::abs(k) < std::abs(best_t) + std::abs(best_k)))
        best = score, best_t = t, best_k = k;
    }
  const geometry::Plane coarse = plane_at(best_t, best_k);
  out.plane = coarse.Canonical();
  out.support = best;
  out.structure = static_cast<int>(V.size());
  const double share = double(best) / V.size();
  out.ok = best >= reaim.coarse_min_points && share >= reaim.coarse_min_support;
  std::ostringstream os;
  os << std::setprecision(3) << best << " of " << V.size() << " points seen through the mirror ("
     << share * 100 << " %) reflect onto the floor within " << kFloorBandM * 1e2
     << " cm with the mirror tipped " << best_t * kTipStepRad * kRadToDeg << " deg and shifted "
     << best_k * kShiftStepM * 1e3 << " mm from nominal";
  out.message = (out.ok ? "" : "too little support: ") + os.str();
  Log(LogLevel::kDebug, "re-aim: coarse mirror: " + out.message);
  return out;
}

double PredictedFloorReturns(const datasets::CellConfig& cell,
                             const geometry::MirrorRectangle& mirror, double tilt_cmd_rad) {
  const datasets::SensorConfig& sensor = cell.sensor;
  const geometry::Plane floor = cell.FloorPlane();
  const double fx = sensor.fx(), fy = sensor.fy();
  const double w = sensor.width_px, h = sensor.height_px;
  const double sin_grazing = std::sin(sensor.min_grazing_rad);
  int seen = 0;
  ForEachPredictRay(cell, tilt_cmd_rad, [&](const Vec3& C, const Vec3& dir) {
    const auto s1 = mirror.IntersectRay(C, dir);
    if (!s1) return;
    const Vec3 M = C + *s1 * dir;
    const Vec3 n = mirror.normal;
    const Vec3 out = dir - 2.0 * dir.dot(n) * n;  // the reflected ray
    const double along = floor.n.dot(out);
    if (!(along < 0.0)) return;                   // away from the floor
    const double s2 = -(floor.n.dot(M) + floor.d) / along;
    if (!(s2 > 0.0) || *s1 + s2 > sensor.max_range_m) return;
    if (-along < sin_grazing) return;             // grazing: no return
    // The floor point must be where the direct scan (tilt 0, frame B) sees it too.
    const Vec3 X = M + s2 * out;
    if (!(X.z() > 0.0) || X.norm() > sensor.max_range_m || X.norm() < sensor.min_range_m) return;
    if (std::abs(X.x() / X.z() * fx) > 0.5 * w || std::abs(X.y() / X.z() * fy) > 0.5 * h) return;
    if (std::abs(floor.n.dot(X.normalized())) < sin_grazing) return;
    ++seen;
  });
  return double(seen) / (kPredictCols * kPredictRows);
}

datasets::MirrorDisplacement DisplacementOntoPlane(const datasets::CellConfig& cell,
                                                   int mirror_index,
                                                   const geometry::Plane& plane) {
  if (mirror_index < 0 || mirror_index >= static_cast<int>(cell.mirrors.size()))
    throw InputError("<calibration>", "mirror_index",
                     "out of range (" + std::to_string(mirror_index) + ")");
  if (!(plane.n.allFinite() && std::isfinite(plane.d) && std::abs(plane.n.norm() - 1.0) < 1e-6))
    throw InputError("<calibration>", "mirror plane", "must be finite with a unit normal");
  const geometry::MirrorRectangle nominal = datasets::NominalMirror(cell, mirror_index);
  geometry::Plane target = plane;
  if (target.n.dot(nominal.normal) < 0.0) target.n = -target.n, target.d = -target.d;
  const Vec3 u = nominal.u, v = nominal.v(), n0 = nominal.normal;
  // DisplacedMirror turns the normal by R = R_v(beta) R_u(alpha); two Gauss-Newton unknowns,
  // started at the normal's components along v and u.
  auto turned = [&](double a, double b) {
    return Vec3(Eigen::AngleAxisd(b, v) * (Eigen::AngleAxisd(a, u) * n0));
  };
  double a = std::asin(std::clamp(-target.n.dot(v), -1.0, 1.0));
  double b = std::asin(std::clamp(target.n.dot(u), -1.0, 1.0));
  for (int it = 0; it < 20; ++it) {
    const Vec3 r = turned(a, b) - target.n;
    constexpr double h = 1e-7;
    Eigen::Matrix<double, 3, 2> J;
    J.col(0) = (turned(a + h, b) - turned(a, b)) / h;
    J.col(1) = (turned(a, b + h) - turned(a, b)) / h;
    const Eigen::Vector2d step = (J.transpose() * J).ldlt().solve(-J.transpose() * r);
    a += step(0), b += step(1);
    if (step.norm() < 1e-12) break;
  }
  datasets::MirrorDisplacement d;
  d.rot_horizontal_rad = a;
  d.rot_vertical_rad = b;
  // The centre moved along the turned normal onto the plane.
  const Vec3 n = turned(a, b);
  d.translation_m = -(target.n.dot(nominal.center) + target.d) / target.n.dot(n) * n;
  return d;
}

namespace {

// The predicted overlap's renderings: every kOverlapDecimation-th pixel, noise-free (the
// grazing and range dropouts on: they are what the +15 deg corners lose), and a reflected point
// counts as seen directly when a point of the direct rendering lies within kOverlapRadiusM
// (about the rendering's sample spacing at 2.5 m).
constexpr int kOverlapDecimation = 8;
constexpr double kOverlapRadiusM = 0.03;

// One hypothesis of the mirror: the simulator of the cell's scene with the mirror on it and the
// direct rendering's tree.
struct OverlapModel {
  std::unique_ptr<datasets::Simulator> sim;
  std::unique_ptr<solvers::KdTree> direct;
  geometry::Plane plane;
  std::vector<geometry::Plane> mirror_planes;  // of every mirror of the scene, for PointsToBase
};

datasets::RenderOptions OverlapRender() {
  datasets::RenderOptions r;
  r.decimation = kOverlapDecimation;
  r.noise = false;
  r.num_threads = 2;
  return r;
}

OverlapModel MakeOverlapModel(const datasets::CellConfig& cell, const datasets::SceneState& state,
                              const geometry::Plane& plane, int mirror_index) {
  OverlapModel m;
  datasets::SceneState s = state;
  s.mirror_displacements.at(static_cast<std::size_t>(mirror_index)) =
      DisplacementOntoPlane(cell, mirror_index, plane);
  m.sim = std::make_unique<datasets::Simulator>(cell, s);
  m.plane = m.sim->true_mirrors().at(static_cast<std::size_t>(mirror_index)).plane();
  for (const auto& rect : m.sim->true_mirrors()) m.mirror_planes.push_back(rect.plane());
  const datasets::RenderedScan d = m.sim->Render(0.0, OverlapRender());
  Points3 D = datasets::PointsToBase(d.scan, d.truth, cell.tilt.Nominal(), m.mirror_planes);
  for (Eigen::Index i = 0; i < D.cols(); ++i)  // the direct view only
    if (d.truth.via_mirror[static_cast<std::size_t>(i)]) D.col(i).setConstant(NAN);
  m.direct = std::make_unique<solvers::KdTree>(D);
  return m;
}

// Reflected pixels of the rendering at `tilt_cmd_rad` whose surface point the direct rendering
// sees too (within kOverlapRadiusM).
int PredictedOverlapPixels(const datasets::CellConfig& cell, const OverlapModel& m,
                           int mirror_index, double tilt_cmd_rad) {
  const datasets::RenderedScan r = m.sim->Render(tilt_cmd_rad, OverlapRender());
  const Points3 X = datasets::PointsToBase(r.scan, r.truth, cell.tilt.Nominal(), m.mirror_planes);
  int seen = 0;
  for (Eigen::Index i = 0; i < X.cols(); ++i) {
    const std::size_t p = static_cast<std::size_t>(i);
    if (!r.truth.via_mirror[p] || r.truth.mirror_index[p] != mirror_index) continue;
    if (!X.col(i).allFinite()) continue;
    seen += m.direct->NearestWithin(Vec3(X.col(i)), kOverlapRadiusM, nullptr) >= 0;
  }
  return seen;
}

}  // namespace

double PredictedOverlap(const datasets::CellConfig& cell, const datasets::SceneState& state,
                        const geometry::Plane& plane, double tilt_cmd_rad, int mirror_index) {
  const OverlapModel m = MakeOverlapModel(cell, state, plane, mirror_index);
  const datasets::RenderOptions r = OverlapRender();
  const double pixels = double(cell.sensor.width_px / r.decimation) *
                        double(cell.sensor.height_px / r.decimation);
  return PredictedOverlapPixels(cell, m, mirror_index, tilt_cmd_rad) / pixels;
}

std::vector<double> ReaimedTilts(const datasets::CellConfig& cell,
                                 const datasets::SceneState& state, const geometry::Plane& plane,
                                 const ReaimOptions& reaim, int mirror_index) {
  ThrowIfInvalid(reaim.Validate(), "<options>");
  const geometry::TiltUnitModel tilt = cell.tilt.Nominal();
  // The tilt range in steps of kPlanStepRad, each tilt scored by the pixels of a rendering of
  // the cell's scene (its robot in `state`, its boxes) that see, through the mirror on `plane`,
  // a surface the direct rendering sees too: the overlap the calibration needs. The floor alone
  // (PredictedFloorReturns) does not see it: with the mirror tipped up by 15 deg, no tilt sees
  // floor the direct scan sees (0 % of the pixels, at the true mirror of the +15/+5 corner) and
  // what overlaps is the robot's and the boxes' sides. The coarse plane's yaw is unknown (the
  // floor does not show it) and its shift is off by up to 10 cm: the score is summed over
  // mirrors turned by -kPlanYawRad, 0, +kPlanYawRad about the vertical and shifted by
  // -kPlanShiftM, 0, +kPlanShiftM, so that the tilts chosen see the overlap under all of them.
  std::vector<OverlapModel> models;
  const geometry::MirrorRectangle on_plane = datasets::MirrorOnPlane(cell, mirror_index, plane);
  for (const double yaw : {-kPlanYawRad, 0.0, kPlanYawRad})
    for (const double shift : {-kPlanShiftM, 0.0, kPlanShiftM}) {
      const Vec3 n = Eigen::AngleAxisd(yaw, on_plane.v()) * on_plane.normal;
      models.push_back(MakeOverlapModel(
          cell, state, geometry::Plane{n, -n.dot(on_plane.center) + shift}, mirror_index));
    }
  auto score = [&](double t) {
    double sum = 0.0;
    for (const OverlapModel& m : models)
      sum += PredictedOverlapPixels(cell, m, mirror_index, tilt.Quantize(t));
    return sum;
  };
  // Only tilts that see the mirror at all (its rectangle in a coarse ray grid) are rendered.
  auto sees_mirror = [&](double t) {
    return PredictedMirrorPixels(cell, on_plane, tilt.Quantize(t)) >= kPlanMinMirrorShare;
  };
  double best_t = 0.0, best = -1.0;
  for (double t = tilt.min_angle_rad; t <= tilt.max_angle_rad; t += kPlanStepRad) {
    if (!sees_mirror(t)) continue;
    const double sc = score(t);
    if (sc > best) best = sc, best_t = t;
  }
  if (!(best > 0.0))
    throw InputError("<calibration>", "mirror",
                     "no tilt sees, through the coarse mirror, anything the direct scan sees");
  auto inside = [&](double t) { return t >= tilt.min_angle_rad && t <= tilt.max_angle_rad; };
  const double up = best_t + reaim.tilt_spacing_rad, down = best_t - reaim.tilt_spacing_rad;
  const double dir = !inside(down) || (inside(up) && score(up) >= score(down)) ? 1.0 : -1.0;
  std::vector<double> out;
  for (int k = 0; k < reaim.tilt_count; ++k) {
    double q = tilt.Quantize(std::clamp(best_t + dir * k * reaim.tilt_spacing_rad,
                                        tilt.min_angle_rad, tilt.max_angle_rad));
    if (q > tilt.max_angle_rad) q -= tilt.resolution_rad;
    if (q < tilt.min_angle_rad) q += tilt.resolution_rad;
    out.push_back(q);
  }
  std::ostringstream os;
  os << std::setprecision(3) << "re-aim: tilt " << best_t * kRadToDeg << " deg sees "
     << best / models.size() << " pixels (of a 1/" << kOverlapDecimation
     << " rendering, mean over " << models.size()
     << " mirrors about the coarse one) that the direct view sees too";
  Log(LogLevel::kDebug, os.str());
  return out;
}

namespace {

std::string Degrees(const std::vector<double>& tilts_rad) {
  std::ostringstream os;
  os << std::fixed << std::setprecision(3);
  for (std::size_t i = 0; i < tilts_rad.size(); ++i)
    os << (i ? ", " : "") << tilts_rad[i] * kRadToDeg;
  return os.str();
}

}  // namespace

bool ShouldReaim(const CalibrationSummary& first, const CalibrationOptions& options,
                 const ReaimOptions& reaim) {
  if (first.success || !reaim.enabled) return false;
  // A first capture with no overlap, or one whose plane the free-space gate rejected (a capture
  // aimed through the nominal mirror at a mirror far from it; +15 deg tip, -5 deg yaw, seed 2:
  // a right plane, 0.021 deg off, judged 35.1 % contradicted, limit 35 %).
  const bool free_space_rejected =
      first.termination == geometry::Termination::kNoConvergence &&
      first.free_space_contradiction > options.gates.max_free_space_contradiction;
  return first.termination == geometry::Termination::kNoOverlap || free_space_rejected;
}

ReaimedCalibration CalibrateWithReaim(const datasets::CellConfig& cell,
                                      const datasets::SceneState& state,
                                      const std::vector<double>& first_tilts_rad,
                                      const CaptureAtTilts& capture,
                                      const CalibrationOptions& options,
                                      const ReaimOptions& reaim) {
  ThrowIfInvalid(reaim.Validate(), "<options>");
  ReaimedCalibration out;
  out.first_tilts_rad = first_tilts_rad;
  out.capture = capture(first_tilts_rad);
  const CalibrationProblem first = MakeCalibrationProblem(cell, {out.capture});
  out.first = Calibrate(first, options);
  out.summary = out.first;
  if (!ShouldReaim(out.first, options, reaim)) return out;
  out.coarse = EstimateMirrorCoarsely(first, options, reaim);
  if (!out.coarse.ok) {
    out.summary.failure_reason += "; no re-aim: the coarse estimate failed (" +
                                  out.coarse.message + ")";
    return out;
  }
  try {
    out.reaimed_tilts_rad = ReaimedTilts(cell, state, out.coarse.plane, reaim);
  } catch (const InputError& e) {
    out.summary.failure_reason += std::string("; no re-aim: ") + e.what();
    return out;
  }
  Log(LogLevel::kInfo, "re-aim: the first capture (tilts " + Degrees(first_tilts_rad) +
                           " deg) failed: " + out.first.failure_reason +
                           "; capturing again at " + Degrees(out.reaimed_tilts_rad) +
                           " deg, aimed through the coarse mirror (" + out.coarse.message + ")");
  out.capture = capture(out.reaimed_tilts_rad);
  out.reaimed = true;
  // The second calibration starts from the coarse mirror: the split at the rectangle moved
  // onto it and the start search from it (the yaw it cannot see, a few degrees, is well inside
  // the start search's basin); every gate is the calibration's own.
  CalibrationProblem second = MakeCalibrationProblem(cell, {out.capture});
  second.nominal_mirror = datasets::MirrorOnPlane(cell, 0, out.coarse.plane);
  out.summary = Calibrate(second, options);
  if (!out.summary.success && out.summary.termination == geometry::Termination::kNoOverlap) {
    // Few points came back even so (a mirror tipped up sends most rays beyond the sensor's
    // range, whatever the tilt): the initialisation on every selected point instead of a
    // quarter of them, so that its ICP keeps gates.min_overlap_points pairs.
    CalibrationOptions full = options;
    full.select.coarse_budget_divisor = 1;
    out.full_budget = true;
    out.summary = Calibrate(second, full);
  }
  if (!out.summary.success)
    out.summary.failure_reason += " (after a re-aim to " + Degrees(out.reaimed_tilts_rad) +
                                  " deg; the first capture: " + out.first.failure_reason + ")";
  return out;
}

std::string ReaimAdvice(const datasets::CellConfig& cell, const datasets::SceneState& state,
                        const std::string& cell_path, const CoarseMirror& coarse,
                        const ReaimOptions& reaim, int mirror_index) {
  if (!coarse.ok) return "";
  std::vector<double> tilts;
  try {
    tilts = ReaimedTilts(cell, state, coarse.plane, reaim, mirror_index);
  } catch (const InputError&) {
    return "";
  }
  std::ostringstream os;
  os << std::setprecision(9) << "the mirror is far from its nominal pose (a coarse estimate: "
     << coarse.message << "): re-take the reflection scans at " << Degrees(tilts)
     << " deg (the tilts predicted to overlap the direct view most through that mirror; `mirrorcal plan-tilts "
     << "--cell " << cell_path << " --mirror-index " << mirror_index << " --mirror-plane "
     << coarse.plane.n.x() << "," << coarse.plane.n.y() << "," << coarse.plane.n.z() << ","
     << coarse.plane.d << "` aims at the target through it) and calibrate those";
  return os.str();
}

}  // namespace mirrorcal::calib
