#include "mirrorcal/datasets/scene_grid.hpp"

#include <algorithm>
#include <cstdio>

#include "hash.hpp"
#include "mirrorcal/geometry/error.hpp"

namespace mirrorcal::datasets {
namespace {

// Streams of the scene hash, one per kind of draw, so that adding a draw of one kind never
// shifts the others.
enum Stream : std::uint64_t { kMirror = 1, kBoxes = 2, kRobot = 3, kNoise = 4 };

}  // namespace

std::string SceneGridOptions::Validate() const {
  auto bad_angle = [](double v) { return !std::isfinite(v) || v < 0.0 || v > 0.5 * M_PI; };
  if (bad_angle(tip_max_rad)) return "tip_max_rad: must be in [0, pi/2]";
  if (bad_angle(yaw_max_rad)) return "yaw_max_rad: must be in [0, pi/2]";
  if (!std::isfinite(shift_max_m) || shift_max_m < 0.0 || shift_max_m > 1.0)
    return "shift_max_m: must be in [0, 1] m";
  if (!std::isfinite(in_plane_shift_max_m) || in_plane_shift_max_m < 0.0 ||
      in_plane_shift_max_m > 1.0)
    return "in_plane_shift_max_m: must be in [0, 1] m";
  if (min_boxes < 0 || max_boxes < min_boxes || max_boxes > 1000)
    return "min_boxes: need 0 <= min_boxes <= max_boxes <= 1000";
  for (int k = 0; k < kRobotJoints; ++k)
    if (!std::isfinite(joint_spread_rad[k]) || joint_spread_rad[k] < 0.0 ||
        joint_spread_rad[k] > 2.0 * M_PI)
      return "joint_spread_rad[" + std::to_string(k) + "]: must be in [0, 2 pi]";
  if (!std::isfinite(min_link_clearance_m) || min_link_clearance_m < -1.0 ||
      min_link_clearance_m > 1.0)
    return "min_link_clearance_m: must be in [-1, 1] m";
  return {};
}

std::vector<SceneSample> DrawScenes(const CellConfig& cell, const SceneGridOptions& o, int count,
                                    int first) {
  ThrowIfInvalid(o.Validate(), "<scene_grid>");
  if (count < 0 || first < 0) throw InputError("<scene_grid>", "count", "must be >= 0");
  if (cell.mirrors.empty()) throw InputError("<cell>", "mirrors", "the cell has no mirror");
  const geometry::MirrorRectangle nominal = NominalMirror(cell, 0);
  const Vec3 u = nominal.u, v = nominal.v(), n = nominal.normal;
  const auto& limits = CobottaJoints();
  std::vector<SceneSample> out;
  for (int i = first; i < first + count; ++i) {
    const std::uint64_t key = internal::HashCombine(internal::Mix64(o.seed ^ 0x5ce7e5ULL),
                                                    static_cast<std::uint64_t>(i));
    auto stream = [&](Stream s) {
      return [k = internal::HashCombine(key, s), c = std::uint64_t{0}](double lo,
                                                                       double hi) mutable {
        return lo + (hi - lo) * internal::UniformAt(k, c++);
      };
    };
    SceneSample s;
    s.index = i;
    auto mirror = stream(kMirror);
    s.displacement.rot_horizontal_rad = mirror(-o.tip_max_rad, o.tip_max_rad);
    s.displacement.rot_vertical_rad = mirror(-o.yaw_max_rad, o.yaw_max_rad);
    s.displacement.translation_m = mirror(-o.shift_max_m, o.shift_max_m) * n +
                                   mirror(-o.in_plane_shift_max_m, o.in_plane_shift_max_m) * u +
                                   mirror(-o.in_plane_shift_max_m, o.in_plane_shift_max_m) * v;
    auto boxes = stream(kBoxes);
    s.box_count = std::min(
        o.max_boxes, o.min_boxes + static_cast<int>(boxes(0.0, o.max_boxes - o.min_boxes + 1)));
    s.box_seed = internal::HashCombine(key, kBoxes);
    auto robot = stream(kRobot);
    constexpr int kAttempts = 100;
    for (const RobotConfig& rc : cell.robots) {
      std::vector<double> q(kRobotJoints);
      bool found = false;
      for (int attempt = 0; attempt < kAttempts && !found; ++attempt) {
        for (int k = 0; k < kRobotJoints; ++k)
          q[k] = std::clamp(rc.joints_rad[k] + robot(-o.joint_spread_rad[k], o.joint_spread_rad[k]),
                            limits[k].min_rad, limits[k].max_rad);
        found = LinkFloorClearance(rc, q) >= o.min_link_clearance_m;
      }
      if (!found)
        throw InputError("<scene_grid>", "joint_spread_rad",
                         "no pose of robot '" + rc.id + "' clears the floor in scene " +
                             std::to_string(i));
      s.joints_rad.push_back(q);
    }
    s.noise_seed = internal::HashCombine(key, kNoise);
    out.push_back(std::move(s));
  }
  return out;
}

CellConfig ApplyScene(const CellConfig& cell, const SceneSample& s) {
  if (cell.mirrors.empty()) throw InputError("<cell>", "mirrors", "the cell has no mirror");
  if (s.joints_rad.size() != cell.robots.size())
    throw InputError("<scene>", "joints_rad", "need one pose per robot of the cell");
  CellConfig c = cell;
  c.mirrors[0].displacement = s.displacement;
  for (std::size_t r = 0; r < c.robots.size(); ++r) {
    if (s.joints_rad[r].size() != static_cast<std::size_t>(kRobotJoints))
      throw InputError("<scene>", "joints_rad[" + std::to_string(r) + "]", "need six angles");
    std::copy(s.joints_rad[r].begin(), s.joints_rad[r].end(), c.robots[r].joints_rad.begin());
  }
  c.boxes.count = s.box_count;
  c.boxes.seed = s.box_seed;
  c.sensor.seed = s.noise_seed;
  return c;
}

SimulatedCalibration SimulateScene(const CellConfig& cell, const SceneSample& scene,
                                   const RenderOptions& render, int tilt_count) {
  const CellConfig c = ApplyScene(cell, scene);
  const std::vector<double> tilts = AutoReflectionTilts(c, SceneState::FromCell(c), tilt_count);
  return SimulateCalibration(c, scene.displacement, tilts, scene.noise_seed, render);
}

std::string Describe(const SceneSample& s) {
  char buf[256];
  const Vec3& t = s.displacement.translation_m;
  std::snprintf(buf, sizeof(buf),
                "scene %d: tip %+.2f deg, yaw %+.2f deg, shift (%+.1f, %+.1f, %+.1f) mm, "
                "%d boxes, joint1 %+.1f deg",
                s.index, s.displacement.rot_horizontal_rad * kRadToDeg,
                s.displacement.rot_vertical_rad * kRadToDeg, t.x() * 1e3, t.y() * 1e3,
                t.z() * 1e3, s.box_count,
                s.joints_rad.empty() ? 0.0 : s.joints_rad[0][0] * kRadToDeg);
  return buf;
}

}  // namespace mirrorcal::datasets
