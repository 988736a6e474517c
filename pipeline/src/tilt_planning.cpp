#include "mirrorcal/pipeline/tilt_planning.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "mirrorcal/datasets/simulated_calibration.hpp"
#include "mirrorcal/geometry/error.hpp"

namespace mirrorcal::pipeline {

std::string TiltPlanningOptions::Validate() const {
  if (!(mirror_margin_m >= 0.0 && mirror_margin_m <= 0.5))
    return "mirror_margin_m: must be in [0, 0.5]";
  if (!(image_margin_px >= 0.0 && image_margin_px < 1e5)) return "image_margin_px: must be >= 0";
  if (!(min_obstacle_height_m >= 0.0 && min_obstacle_height_m <= 1.0))
    return "min_obstacle_height_m: must be in [0, 1]";
  if (!(robot_link_reach_m >= 0.0 && robot_link_reach_m <= 1.0))
    return "robot_link_reach_m: must be in [0, 1]";
  if (!(robot_link_thickness_m > 0.0 && robot_link_thickness_m <= 1.0))
    return "robot_link_thickness_m: must be in (0, 1]";
  if (coverage_samples < 1 || coverage_samples > 1000000)
    return "coverage_samples: must be in [1, 1000000]";
  if (!(merge_min_coverage_ratio > 0.0 && merge_min_coverage_ratio <= 1.0))
    return "merge_min_coverage_ratio: must be in (0, 1]";
  return "";
}

PlanningMirror MakePlanningMirror(const datasets::CellConfig& cell, int index,
                                  const geometry::Plane& plane) {
  if (index < 0 || index >= static_cast<int>(cell.mirrors.size()))
    throw InputError("<cell>", "mirrors", "no mirror " + std::to_string(index) + " (the cell has " +
                                              std::to_string(cell.mirrors.size()) + ")");
  if (!plane.n.allFinite() || !std::isfinite(plane.d) || std::abs(plane.n.norm() - 1.0) > 1e-6)
    throw InputError("<options>", "mirror", "must be a finite plane with a unit normal");
  PlanningMirror m;
  m.index = index;
  m.plane = plane;
  m.rectangle = datasets::MirrorOnPlane(cell, index, plane);
  return m;
}

geometry::TiltUnitModel PlanningTiltUnit(const datasets::CellConfig& cell, double tilt_radius_m,
                                         double encoder_zero_offset_rad) {
  if (!std::isfinite(tilt_radius_m) || tilt_radius_m < 0.0)
    throw InputError("<options>", "tilt_radius_m", "must be finite and >= 0");
  if (!std::isfinite(encoder_zero_offset_rad))
    throw InputError("<options>", "encoder_zero_offset_rad", "must be finite");
  geometry::TiltUnitModel t = cell.tilt.Nominal();
  t.axis_point = Vec3(0.0, 0.0, -tilt_radius_m);
  t.zero_offset_rad = encoder_zero_offset_rad;
  return t;
}

namespace {

// The commanded angle nearest to theta that is a multiple of the step and within the limits.
double QuantizeWithinLimits(const geometry::TiltUnitModel& tilt, double theta, bool* clamped) {
  double q = tilt.Quantize(theta);
  const double res = tilt.resolution_rad;
  const double hi = res > 0.0 ? std::floor(tilt.max_angle_rad / res + 1e-9) * res : tilt.max_angle_rad;
  const double lo = res > 0.0 ? std::ceil(tilt.min_angle_rad / res - 1e-9) * res : tilt.min_angle_rad;
  *clamped = false;
  if (q > hi) {
    q = hi;
    *clamped = true;
  } else if (q < lo) {
    q = lo;
    *clamped = true;
  }
  return q;
}

// What the sensor at one tilt sees through one mirror: the per-ray checks of the planner.
struct ViewChecker {
  ViewChecker(const datasets::CellConfig& cell, const geometry::TiltUnitModel& tilt,
              const PlanningMirror& mirror, double tilt_cmd_rad, const TiltPlanningOptions& o)
      : tilt_(tilt), mirror_(mirror), theta_(tilt_cmd_rad), options_(o) {
    T_base_tilted_ = tilt.TBaseTilted(tilt_cmd_rad);
    T_tilted_base_ = InverseOrthogonal(T_base_tilted_);
    fx_ = cell.sensor.fx();
    fy_ = cell.sensor.fy();
    w_ = cell.sensor.width_px;
    h_ = cell.sensor.height_px;
    min_range_ = cell.sensor.min_range_m;
    max_range_ = cell.sensor.max_range_m;
  }

  // Checks the virtual point X_tv (B); fills ray and pixel, returns "" or the reason.
  std::string Check(const Vec3& X_tv, geometry::MirrorRayCheck* ray, Vec2* pixel) const {
    *ray = geometry::CheckReflectionRay(tilt_, theta_, mirror_.rectangle, X_tv,
                                        -options_.mirror_margin_m);
    const Vec3 X_S = Apply(T_tilted_base_, X_tv);
    if (!(X_S.z() > 0.0)) return "behind the sensor at this tilt";
    *pixel = Vec2(fx_ * X_S.x() / X_S.z() + 0.5 * w_, fy_ * X_S.y() / X_S.z() + 0.5 * h_);
    const double m = options_.image_margin_px;
    if (!(pixel->x() >= m && pixel->x() <= w_ - m && pixel->y() >= m && pixel->y() <= h_ - m))
      return "outside the image at this tilt";
    if (!ray->hits) return "the ray misses the mirror rectangle (margin included)";
    if (ray->path_length_m < min_range_ || ray->path_length_m > max_range_)
      return "optical path outside the sensor's range";
    return "";
  }

  Vec3 OpticalCentre() const { return T_base_tilted_.topRightCorner<3, 1>(); }

 private:
  const geometry::TiltUnitModel& tilt_;
  const PlanningMirror& mirror_;
  double theta_;
  const TiltPlanningOptions& options_;
  Mat4 T_base_tilted_, T_tilted_base_;
  double fx_ = 0, fy_ = 0, w_ = 0, h_ = 0, min_range_ = 0, max_range_ = 0;
};

// The 2.5-D scene model of the direct scan (see the header): per floor cell, the top of the
// occluders (W z, metres; 0 = none), solid from the threshold up, and the top of what stands
// below the threshold (NaN = nothing seen), solid from the floor up.
struct BlockerModel {
  const datasets::BevGrid* grid = nullptr;
  std::vector<float> occluder_top;
  std::vector<float> ground_top;
  double threshold = 0.0;
  double max_top = 0.0;  // highest obstacle of either kind

  std::vector<float> ground_bottom;  // per cell: the solid spans [ground_bottom, ground_top]

  BlockerModel(const OcclusionDetection& d, const TiltPlanningOptions& o)
      : grid(&d.grid), threshold(d.height_threshold_m) {
    const double min_obstacle_height_m = o.min_obstacle_height_m;
    const datasets::BevGrid& g = d.grid;
    const std::size_t cells = static_cast<std::size_t>(g.width_px) * g.height_px;
    occluder_top.assign(cells, 0.0f);
    for (const OcclusionRegion& r : d.regions) {
      for (Eigen::Index i = 0; i < r.occluder_points_W.cols(); ++i) {
        const Vec3 X = r.occluder_points_W.col(i);
        const int c = static_cast<int>(std::floor((X.x() - g.origin_m.x()) / g.resolution_m));
        const int rr = g.height_px - 1 - static_cast<int>(std::floor((X.y() - g.origin_m.y()) / g.resolution_m));
        if (c < 0 || rr < 0 || c >= g.width_px || rr >= g.height_px) continue;
        float& t = occluder_top[static_cast<std::size_t>(rr) * g.width_px + c];
        t = std::max(t, static_cast<float>(X.z()));
        max_top = std::max(max_top, X.z());
      }
    }
    ground_top.assign(cells, std::numeric_limits<float>::quiet_NaN());
    ground_bottom.assign(cells, 0.0f);
    // Below-threshold cells near an occluder's footprint are taken for the robot's lower links
    // (the arm continues below the threshold): a layer of robot_link_thickness_m under their
    // top, not a column from the floor.
    cv::Mat near_robot = cv::Mat::zeros(g.height_px, g.width_px, CV_8U);
    for (std::size_t i = 0; i < cells; ++i)
      if (occluder_top[i] > 0.0f) near_robot.data[i] = 255;
    const int radius = static_cast<int>(std::ceil(o.robot_link_reach_m / g.resolution_m));
    if (radius > 0)
      cv::dilate(near_robot, near_robot,
                 cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * radius + 1, 2 * radius + 1)));
    if (d.below_threshold_top_m.size() == cells) {
      for (std::size_t i = 0; i < cells; ++i) {
        const float t = d.below_threshold_top_m[i];
        if (t >= min_obstacle_height_m) {
          ground_top[i] = t;
          if (near_robot.data[i])
            ground_bottom[i] = std::max(0.0f, t - static_cast<float>(o.robot_link_thickness_m));
          max_top = std::max(max_top, static_cast<double>(t));
        }
      }
    }
  }

  // True when the segment A -> B (W) passes through an obstacle. Only the part below max_top
  // can, so the segment is clipped to z in [0, max_top] and sampled at half a cell.
  bool Blocks(const Vec3& A, const Vec3& B) const {
    if (max_top <= 0.0) return false;
    const Vec3 d = B - A;
    double s0 = 0.0, s1 = 1.0;
    if (std::abs(d.z()) > 1e-12) {
      double sa = (0.0 - A.z()) / d.z(), sb = (max_top - A.z()) / d.z();
      if (sa > sb) std::swap(sa, sb);
      s0 = std::max(s0, sa);
      s1 = std::min(s1, sb);
    } else if (A.z() < 0.0 || A.z() > max_top) {
      return false;
    }
    if (!(s1 > s0)) return false;
    const datasets::BevGrid& g = *grid;
    const double len = d.norm() * (s1 - s0);
    const int steps = std::max(1, static_cast<int>(std::ceil(len / (0.5 * g.resolution_m))));
    for (int k = 0; k <= steps; ++k) {
      const Vec3 P = A + (s0 + (s1 - s0) * k / steps) * d;
      const int c = static_cast<int>(std::floor((P.x() - g.origin_m.x()) / g.resolution_m));
      const int r = g.height_px - 1 - static_cast<int>(std::floor((P.y() - g.origin_m.y()) / g.resolution_m));
      if (c < 0 || r < 0 || c >= g.width_px || r >= g.height_px) continue;
      const std::size_t i = static_cast<std::size_t>(r) * g.width_px + c;
      const float ot = occluder_top[i];
      if (ot > 0.0f && P.z() > threshold && P.z() <= ot) return true;
      const float gt = ground_top[i];
      if (gt > 0.0f && P.z() < gt && P.z() >= ground_bottom[i]) return true;  // NaN: false
    }
    return false;
  }
};

double Coverage(const datasets::CellConfig& cell, const geometry::TiltUnitModel& tilt,
                const PlanningMirror& mirror, double tilt_cmd_rad, const OcclusionDetection& det,
                int region, const TiltPlanningOptions& options, const BlockerModel* blockers) {
  const OcclusionRegion& reg = det.regions.at(static_cast<std::size_t>(region));
  if (reg.shadow_cells == 0) return 0.0;
  const datasets::BevGrid& g = det.grid;
  const std::size_t stride =
      std::max<std::size_t>(1, (reg.shadow_cells + options.coverage_samples - 1) /
                                   static_cast<std::size_t>(options.coverage_samples));
  const ViewChecker view(cell, tilt, mirror, tilt_cmd_rad, options);
  const Mat4 T_world_base = cell.T_world_base();
  const Mat4 T_base_world = InverseOrthogonal(T_world_base);
  const Vec3 C_W = Apply(T_world_base, view.OpticalCentre());
  std::size_t seen_in_shadow = 0, sampled = 0, k = 0;
  for (std::size_t i = 0; i < reg.shadow_mask.size(); ++i) {
    if (!reg.shadow_mask[i]) continue;
    if (k++ % stride) continue;
    ++sampled;
    const int c = static_cast<int>(i % static_cast<std::size_t>(g.width_px));
    const int r = static_cast<int>(i / static_cast<std::size_t>(g.width_px));
    const Vec2 xy = g.PixelCentre(c, r);
    const Vec3 F_W(xy.x(), xy.y(), 0.0);
    const Vec3 F_B = Apply(T_base_world, F_W);
    geometry::MirrorRayCheck ray;
    Vec2 px;
    if (!view.Check(geometry::VirtualTarget(mirror.plane, F_B), &ray, &px).empty()) continue;
    if (blockers) {
      const Vec3 M_W = Apply(T_world_base, ray.hit_point);
      if (blockers->Blocks(C_W, M_W) || blockers->Blocks(M_W, F_W)) continue;
    }
    ++seen_in_shadow;
  }
  return sampled ? static_cast<double>(seen_in_shadow) / static_cast<double>(sampled) : 0.0;
}

}  // namespace

MirrorAim CheckAimAtTilt(const datasets::CellConfig& cell, const geometry::TiltUnitModel& tilt,
                         const PlanningMirror& mirror, const Vec3& X_t_B, double tilt_cmd_rad,
                         const TiltPlanningOptions& options) {
  MirrorAim a;
  a.mirror_index = mirror.index;
  a.virtual_target_B = geometry::VirtualTarget(mirror.plane, X_t_B);
  a.tilt_exact_rad = std::numeric_limits<double>::quiet_NaN();
  a.tilt_cmd_rad = tilt.Quantize(tilt_cmd_rad);
  const ViewChecker view(cell, tilt, mirror, a.tilt_cmd_rad, options);
  a.reason = view.Check(a.virtual_target_B, &a.ray, &a.target_pixel);
  a.reachable = a.reason.empty();
  return a;
}

MirrorAim AimThroughMirror(const datasets::CellConfig& cell, const geometry::TiltUnitModel& tilt,
                           const PlanningMirror& mirror, const Vec3& X_t_B,
                           const TiltPlanningOptions& options) {
  ThrowIfInvalid(options.Validate());
  const Vec3 X_tv = geometry::VirtualTarget(mirror.plane, X_t_B);
  const std::optional<double> exact = geometry::AimTiltAngle(tilt, X_tv);
  if (!exact) {
    MirrorAim a;
    a.mirror_index = mirror.index;
    a.virtual_target_B = X_tv;
    a.tilt_exact_rad = std::numeric_limits<double>::quiet_NaN();
    a.reason = "no tilt puts the virtual target on the optical axis";
    return a;
  }
  bool clamped = false;
  const double q = QuantizeWithinLimits(tilt, *exact, &clamped);
  MirrorAim a = CheckAimAtTilt(cell, tilt, mirror, X_t_B, q, options);
  a.tilt_exact_rad = *exact;
  a.clamped = clamped;
  if (!a.reachable && clamped) {
    std::ostringstream os;
    os << "the exact tilt " << *exact * kRadToDeg << " deg lies outside the limits ["
       << tilt.min_angle_rad * kRadToDeg << ", " << tilt.max_angle_rad * kRadToDeg
       << "] deg, and at the limit the target is " << a.reason;
    a.reason = os.str();
  }
  return a;
}

double PredictCoverage(const datasets::CellConfig& cell, const geometry::TiltUnitModel& tilt,
                       const PlanningMirror& mirror, double tilt_cmd_rad,
                       const OcclusionDetection& detection, int region,
                       const TiltPlanningOptions& options) {
  ThrowIfInvalid(options.Validate());
  if (region < 0 || region >= static_cast<int>(detection.regions.size()))
    throw InputError("<options>", "region", "no region " + std::to_string(region));
  if (!options.model_blocking)
    return Coverage(cell, tilt, mirror, tilt_cmd_rad, detection, region, options, nullptr);
  const BlockerModel blockers(detection, options);
  return Coverage(cell, tilt, mirror, tilt_cmd_rad, detection, region, options, &blockers);
}

TiltPlan PlanTilts(const datasets::CellConfig& cell, const geometry::TiltUnitModel& tilt,
                   const std::vector<PlanningMirror>& mirrors, const OcclusionDetection& detection,
                   const TiltPlanningOptions& options) {
  ThrowIfInvalid(options.Validate());
  ThrowIfInvalid(tilt.Validate());
  if (mirrors.empty()) throw InputError("<options>", "mirrors", "no mirror to plan through");
  const BlockerModel blocker_model(detection, options);
  const BlockerModel* blockers = options.model_blocking ? &blocker_model : nullptr;
  auto coverage = [&](const PlanningMirror& m, double theta, int region) {
    return Coverage(cell, tilt, m, theta, detection, region, options, blockers);
  };

  TiltPlan plan;
  for (std::size_t k = 0; k < detection.regions.size(); ++k) {
    TargetPlan t;
    t.region = static_cast<int>(k);
    t.target_W = detection.regions[k].target_W;
    t.target_B = detection.regions[k].target_B;
    std::string reasons;
    for (std::size_t m = 0; m < mirrors.size(); ++m) {
      MirrorAim a = AimThroughMirror(cell, tilt, mirrors[m], t.target_B, options);
      if (a.reachable) {
        a.predicted_coverage = coverage(mirrors[m], a.tilt_cmd_rad, t.region);
        if (t.chosen < 0 || a.predicted_coverage > t.per_mirror[t.chosen].predicted_coverage)
          t.chosen = static_cast<int>(m);
      } else {
        reasons += (reasons.empty() ? "" : "; ") + std::string("mirror ") +
                   std::to_string(mirrors[m].index) + ": " + a.reason;
      }
      t.per_mirror.push_back(a);
    }
    t.reachable = t.chosen >= 0;
    if (!t.reachable) {
      t.reason = reasons;
      ++plan.unreachable;
    }
    plan.targets.push_back(std::move(t));
  }

  // Scans: greedily, each reachable target opens a scan at its own tilt, and later targets
  // through the same mirror join it when a tilt among {the scan's, the midpoint, theirs} keeps
  // every member visible with merge_min_coverage_ratio of its own coverage.
  for (std::size_t i = 0; i < plan.targets.size(); ++i) {
    TargetPlan& ti = plan.targets[i];
    if (!ti.reachable || ti.scan >= 0) continue;
    const MirrorAim& ai = ti.per_mirror[ti.chosen];
    const PlanningMirror& mirror = mirrors[ti.chosen];
    PlannedScan scan;
    scan.mirror_index = mirror.index;
    scan.tilt_cmd_rad = ai.tilt_cmd_rad;
    scan.targets = {static_cast<int>(i)};
    scan.predicted_coverage = {ai.predicted_coverage};
    ti.scan = static_cast<int>(plan.scans.size());
    for (std::size_t j = i + 1; options.merge_targets && j < plan.targets.size(); ++j) {
      TargetPlan& tj = plan.targets[j];
      if (!tj.reachable || tj.scan >= 0 || tj.chosen != ti.chosen) continue;
      const double theta_j = tj.per_mirror[tj.chosen].tilt_cmd_rad;
      bool unused = false;
      const double mid = QuantizeWithinLimits(tilt, 0.5 * (scan.tilt_cmd_rad + theta_j), &unused);
      for (const double theta : {scan.tilt_cmd_rad, mid, theta_j}) {
        std::vector<int> members = scan.targets;
        members.push_back(static_cast<int>(j));
        std::vector<double> cov;
        bool ok = true;
        for (const int m : members) {
          const TargetPlan& tm = plan.targets[m];
          const MirrorAim at = CheckAimAtTilt(cell, tilt, mirror, tm.target_B, theta, options);
          const double c = at.reachable ? coverage(mirror, theta, tm.region) : 0.0;
          if (!at.reachable ||
              c < options.merge_min_coverage_ratio * tm.per_mirror[tm.chosen].predicted_coverage) {
            ok = false;
            break;
          }
          cov.push_back(c);
        }
        if (!ok) continue;
        scan.tilt_cmd_rad = theta;
        scan.targets = members;
        scan.predicted_coverage = cov;
        tj.scan = ti.scan;
        break;
      }
    }
    plan.scans.push_back(std::move(scan));
  }
  return plan;
}

}  // namespace mirrorcal::pipeline
