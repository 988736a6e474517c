#include "mirrorcal/datasets/simulator.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstring>
#include <limits>
#include <sstream>
#include <thread>

#include "hash.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/parallel.hpp"
#include "mirrorcal/geometry/limits.hpp"

namespace mirrorcal::datasets {

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
// Pixels are ray-cast in square tiles; each tile first culls the primitives against the cone
// of its rays (see BuildTileLists), so the per-ray work is the floor plus the few primitives
// that can actually be in view of that tile.
constexpr int kTile = 16;
// Key of the mixed-pixel random stream, combined with a scan's key so that it is independent of
// the noise and dropout streams (which use the scan's key itself).
constexpr std::uint64_t kMixedPixelStream = 0x6d69786564ULL;  // "mixed"

// Scene primitives, all in the base frame B.
struct Capsule {
  Vec3 a, b;
  double r;
};
struct OrientedBox {
  Vec3 c;
  Mat3 R;  // columns: box axes in B
  Vec3 h;  // half extents
};
enum class Kind { kCapsule, kBox, kMirror };
struct Primitive {
  Kind kind;
  int index;           // into capsules / boxes / mirrors
  std::int32_t label;  // truth label (mirrors: unused)
  Vec3 sphere_c;       // bounding sphere for culling
  double sphere_r;
};

struct Hit {
  double t = kInf;
  Vec3 n = Vec3::Zero();  // unit surface normal (either orientation)
  std::int32_t label = -1;
  int mirror = -1;  // >= 0: the ray ended on this mirror
  bool mirror_front = false;
};

// Capsule-ray intersection: the infinite-cylinder quadratic restricted to the segment, then
// the end spheres (I. Quilez, "capsule intersection", the standard closed form).
inline void IntersectCapsule(const Capsule& c, const Vec3& o, const Vec3& d, std::int32_t label,
                             Hit& hit) {
  const Vec3 ba = c.b - c.a, oa = o - c.a;
  const double baba = ba.dot(ba), bard = ba.dot(d), baoa = ba.dot(oa), rdoa = d.dot(oa),
               oaoa = oa.dot(oa);
  const double A = baba - bard * bard;
  double B = baba * rdoa - baoa * bard;
  double C = baba * oaoa - baoa * baoa - c.r * c.r * baba;
  double h = B * B - A * C;
  if (h < 0.0) return;
  double t = (-B - std::sqrt(h)) / A;
  const double y = baoa + t * bard;
  if (y > 0.0 && y < baba) {
    if (t > 1e-9 && t < hit.t) {
      const Vec3 p = o + t * d;
      hit.t = t;
      hit.n = (p - c.a - ba * (y / baba)) / c.r;
      hit.label = label;
      hit.mirror = -1;
    }
    return;
  }
  const Vec3 oc = (y <= 0.0) ? oa : Vec3(o - c.b);
  B = d.dot(oc);
  C = oc.dot(oc) - c.r * c.r;
  h = B * B - C;
  if (h <= 0.0) return;
  t = -B - std::sqrt(h);
  if (t > 1e-9 && t < hit.t) {
    hit.t = t;
    hit.n = (oc + t * d) / c.r;
    hit.label = label;
    hit.mirror = -1;
  }
}

// Slab test in the box frame.
inline void IntersectBox(const OrientedBox& b, const Vec3& o, const Vec3& d, std::int32_t label,
                         Hit& hit) {
  const Vec3 ol = b.R.transpose() * (o - b.c);
  const Vec3 dl = b.R.transpose() * d;
  double tn = -kInf, tf = kInf;
  int axis = 0;
  for (int i = 0; i < 3; ++i) {
    if (std::abs(dl[i]) < 1e-15) {
      if (std::abs(ol[i]) > b.h[i]) return;
      continue;
    }
    const double inv = 1.0 / dl[i];
    double t0 = (-b.h[i] - ol[i]) * inv, t1 = (b.h[i] - ol[i]) * inv;
    if (t0 > t1) std::swap(t0, t1);
    if (t0 > tn) {
      tn = t0;
      axis = i;
    }
    tf = std::min(tf, t1);
    if (tn > tf) return;
  }
  if (tn > 1e-9 && tn < hit.t) {
    hit.t = tn;
    hit.n = b.R.col(axis);
    hit.label = label;
    hit.mirror = -1;
  }
}

inline void IntersectMirror(const geometry::MirrorRectangle& m, const Vec3& v_axis, int index,
                            const Vec3& o, const Vec3& d, Hit& hit) {
  const double denom = m.normal.dot(d);
  if (std::abs(denom) < 1e-15) return;
  const double t = m.normal.dot(m.center - o) / denom;
  if (!(t > 1e-9) || t >= hit.t) return;
  const Vec3 q = o + t * d - m.center;
  if (std::abs(q.dot(m.u)) > m.half_width || std::abs(q.dot(v_axis)) > m.half_height) return;
  hit.t = t;
  hit.n = m.normal;
  hit.label = -1;
  hit.mirror = index;
  hit.mirror_front = denom < 0.0;
}

// A cone of rays (apex, unit axis, half angle < pi/2) for tile culling.
struct Cone {
  Vec3 apex, axis;
  double cos_half, sin_half;
};

// True when a sphere can intersect the cone: the angle between the axis and the direction to
// the centre is at most half + asin(r / dist), compared through cosines (no acos per test).
inline bool SphereInCone(const Vec3& c, double r, const Cone& cone) {
  const Vec3 w = c - cone.apex;
  const double dist2 = w.squaredNorm();
  if (dist2 <= r * r) return true;
  const double dist = std::sqrt(dist2);
  const double sin_b = r / dist, cos_b = std::sqrt(1.0 - sin_b * sin_b);
  // half + beta >= pi/2 would need the general case; include conservatively.
  const double cos_sum = cone.cos_half * cos_b - cone.sin_half * sin_b;
  if (cos_sum <= 0.0) return true;
  return w.dot(cone.axis) >= cos_sum * dist;
}

// The bounce of the ray o + t d off mirror m, whose plane it meets at t_plane from the reflecting
// side: where the reflected leg starts, its direction, and the optical path from o to there.
struct Bounce {
  Vec3 origin, direction;
  double path;
};

// Fixed-point iterations of the ray-surface intersection of a bowed mirror (see ReflectAtMirror);
// each shrinks the error by about the surface slope times tan(incidence), < 0.1.
constexpr int kBowIterations = 20;

// Ideal: the first-surface reflection d' = d - 2 (n.d) n at the plane. With the cell's
// SimulationConfig (docs/cell.md, "simulation"):
//  - mirror_bow: the surface is the plane displaced along n by
//    s(a, b) = s_w (1 - a^2 / hw^2) + s_h (1 - b^2 / hh^2) (a, b along u, v from the centre).
//    The hit solves n.(o + t d - c) = s(a(t), b(t)) by fixed-point iteration from the plane's t;
//    the local normal is (n - s_a u - s_b v) normalised (the cross product of the surface
//    tangents u + s_a n and v + s_b n), and the reflection is about it. The outline test stays
//    the plane's.
//  - mirror_glass: a slab of thickness t_g and index n_glass in front of the reflecting layer,
//    its front face at the (bowed) surface. Snell: sin(theta_t) = sin(theta_i) / n_glass; the
//    refracted direction is eta d + (eta cos_i - cos_t) n (eta = 1 / n_glass, Pharr et al.,
//    "Physically Based Rendering", Sec. 8.2), whose tangential part eta (d + cos_i n) carries
//    the ray t_g tan(theta_t) sideways on each of its two crossings of length t_g / cos_t.
//    The leg leaves the front face 2 t_g tan(theta_t) from the entry point, parallel to the
//    first-surface reflection; the optical path in the glass counts group_index times.
inline Bounce ReflectAtMirror(const geometry::MirrorRectangle& m, const Vec3& v_axis,
                              const SimulationConfig& sim, const Vec3& o, const Vec3& d,
                              double t_plane) {
  Vec3 n = m.normal;
  double t = t_plane;
  const SimulationConfig::MirrorBow& bow = sim.mirror_bow;
  if (bow.sagitta_height_m != 0.0 || bow.sagitta_width_m != 0.0) {
    // s(a, b) = s0 - ka a^2 - kb b^2.
    const double s0 = bow.sagitta_width_m + bow.sagitta_height_m;
    const double ka = bow.sagitta_width_m / (m.half_width * m.half_width);
    const double kb = bow.sagitta_height_m / (m.half_height * m.half_height);
    const double nd = m.normal.dot(d), nc = m.normal.dot(m.center - o);
    for (int it = 0; it < kBowIterations; ++it) {
      const Vec3 q = o + t * d - m.center;
      const double a = q.dot(m.u), b = q.dot(v_axis);
      const double t_next = (nc + s0 - ka * a * a - kb * b * b) / nd;
      const bool converged = std::abs(t_next - t) < 1e-13;
      t = t_next;
      if (converged) break;
    }
    const Vec3 q = o + t * d - m.center;
    n = (m.normal + 2.0 * ka * q.dot(m.u) * m.u + 2.0 * kb * q.dot(v_axis) * v_axis).normalized();
  }
  Bounce out{o + t * d, d - 2.0 * n.dot(d) * n, t};
  const SimulationConfig::MirrorGlass& glass = sim.mirror_glass;
  if (glass.thickness_m > 0.0) {
    const double cos_i = -n.dot(d);
    const double eta = 1.0 / glass.refractive_index;
    const double cos_t = std::sqrt(1.0 - eta * eta * (1.0 - cos_i * cos_i));
    const double crossing = glass.thickness_m / cos_t;
    out.origin += (2.0 * crossing * eta) * (d + cos_i * n);
    out.path += 2.0 * glass.group_index * crossing;
  }
  return out;
}

// The mixed-pixel post-pass over an organised image (docs/cell.md, "simulation.mixed_pixels"):
// a return whose range differs from a 4-neighbour's by more than jump_m becomes, with
// probability p, a point on its own ray at a range uniform between its own and that
// neighbour's (the neighbour with the largest jump; the first in the order left, right, up,
// down on ties). Ranges are those before the pass, so the result does not depend on the order.
// Random numbers: the counter-based stream of (key, pixel), as for noise and dropouts.
void MixEdgePixels(const SimulationConfig::MixedPixels& mp, std::uint64_t key, int W, int H,
                   Points3& points) {
  const std::size_t N = static_cast<std::size_t>(W) * H;
  std::vector<double> range(N);
  for (std::size_t i = 0; i < N; ++i)
    range[i] = points.col(i).allFinite() ? points.col(i).norm() : kNaN;
  const std::uint64_t stream = internal::HashCombine(key, kMixedPixelStream);
  for (int v = 0; v < H; ++v) {
    for (int u = 0; u < W; ++u) {
      const std::size_t i = static_cast<std::size_t>(v) * W + u;
      if (!std::isfinite(range[i])) continue;
      double jump = 0.0;
      std::size_t j_max = i;
      auto consider = [&](std::size_t j) {
        const double diff = std::abs(range[j] - range[i]);  // NaN neighbours compare false
        if (diff > jump) jump = diff, j_max = j;
      };
      if (u > 0) consider(i - 1);
      if (u + 1 < W) consider(i + 1);
      if (v > 0) consider(i - W);
      if (v + 1 < H) consider(i + W);
      if (!(jump > mp.jump_m)) continue;
      if (internal::SplitMixUniform(stream, 2 * i) >= mp.probability) continue;
      const double w = internal::SplitMixUniform(stream, 2 * i + 1);
      points.col(i) *= (range[i] + w * (range[j_max] - range[i])) / range[i];
    }
  }
}

// Keeps only the finite points, in image order (width = their number, height = 1), and the
// truth entries alike.
void CompactScan(RenderedScan& r) {
  const Eigen::Index n = r.scan.points.cols();
  Eigen::Index kept = 0;
  for (Eigen::Index i = 0; i < n; ++i) {
    if (!r.scan.points.col(i).allFinite()) continue;
    r.scan.points.col(kept) = r.scan.points.col(i);
    r.truth.label[kept] = r.truth.label[i];
    r.truth.via_mirror[kept] = r.truth.via_mirror[i];
    r.truth.mirror_index[kept] = r.truth.mirror_index[i];
    ++kept;
  }
  r.scan.points.conservativeResize(3, kept);
  const auto k = static_cast<std::size_t>(kept);
  r.truth.label.resize(k);
  r.truth.via_mirror.resize(k);
  r.truth.mirror_index.resize(k);
  r.scan.width = static_cast<int>(kept);
  r.scan.height = 1;
}

struct SensorView {
  SensorConfig sensor;  // with the decimated resolution
  Mat4 T_base_sensor;
  int sensor_index;
  double theta_q;  // quantised commanded tilt (for the hash)
};

}  // namespace

// ---------------------------------------------------------------------------------------------

std::string RenderOptions::Validate() const {
  if (decimation < 1 || decimation > 256) return "decimation: must be in [1, 256]";
  if (num_threads < 0 || num_threads > kMaxThreads) return "num_threads: must be in [0, 256]";
  return {};
}

std::int32_t RobotLabel(int robot, int part) { return 1 + 7 * robot + part; }
std::int32_t BoxLabel(int num_robots, int box) { return 1 + 7 * num_robots + box; }

std::vector<TruthLabel> CellTruthLabels(const CellConfig& cell, int num_boxes) {
  std::vector<TruthLabel> out;
  out.push_back({0, "floor"});
  const int R = static_cast<int>(cell.robots.size());
  for (int r = 0; r < R; ++r) {
    out.push_back({RobotLabel(r, 0), cell.robots[r].id + "/base"});
    for (int k = 1; k <= kRobotJoints; ++k)
      out.push_back({RobotLabel(r, k), cell.robots[r].id + "/link" + std::to_string(k)});
  }
  for (int i = 0; i < num_boxes; ++i) out.push_back({BoxLabel(R, i), "box" + std::to_string(i)});
  return out;
}

SceneState SceneState::FromCell(const CellConfig& cell) {
  SceneState s;
  for (const MirrorConfig& m : cell.mirrors) s.mirror_displacements.push_back(m.displacement);
  for (const RobotConfig& r : cell.robots)
    s.robots.push_back({r.id, std::vector<double>(r.joints_rad.begin(), r.joints_rad.end())});
  s.boxes = PlaceBoxes(cell);
  return s;
}

// The floor z_W = 0 in B. Straight down it is z_B = z (the fast path, as it always was);
// otherwise the general plane (CellConfig::FloorPlane).
struct Floor {
  bool straight_down = true;
  double z = 0.0;
  geometry::Plane plane;
};

struct Simulator::Impl {
  CellConfig cell;
  SceneState state;
  geometry::TiltUnitModel tilt_true;
  std::vector<geometry::MirrorRectangle> mirrors;
  std::vector<Vec3> mirror_v;  // cached v axes
  std::vector<RobotFrames> frames;
  std::vector<Capsule> capsules;
  std::vector<OrientedBox> boxes;
  std::vector<Primitive> prims;  // capsules, boxes and mirrors (not the floor)
  Floor floor;
  // Glass or bow on: reflected legs leave the ideal cone of the tile (shifted, turned), so
  // their culling is skipped.
  bool exact_mirrors = false;

  void Build();
  RenderedScan RenderView(const SensorView& view, const RenderOptions& opt,
                          std::uint64_t scan_index) const;
  void RenderTileRow(const SensorView& view, const RenderOptions& opt, std::uint64_t key,
                     int tile_row, RenderedScan& out) const;
};

void Simulator::Impl::Build() {
  const Mat4 T_base_world = InverseOrthogonal(cell.T_world_base());
  floor.straight_down = !cell.mounting_T_world_base;
  floor.z = cell.sensor.height_m;
  floor.plane = cell.FloorPlane();
  tilt_true = cell.tilt.True();
  for (std::size_t k = 0; k < cell.mirrors.size(); ++k) {
    mirrors.push_back(DisplacedMirror(cell.mirrors[k], state.mirror_displacements[k]));
    mirror_v.push_back(mirrors.back().v());
  }
  for (std::size_t r = 0; r < cell.robots.size(); ++r) {
    const RobotConfig& rc = cell.robots[r];
    frames.push_back(ForwardKinematics(rc, state.robots[r].joints_rad, T_base_world));
    const RobotFrames& f = frames.back();
    const Mat4& T0 = f.T_base_link[0];
    OrientedBox base;
    base.R = T0.topLeftCorner<3, 3>();
    base.h = 0.5 * rc.base_box_size_m;
    base.c = Apply(T0, Vec3(0.0, 0.0, base.h.z()));
    prims.push_back(
        {Kind::kBox, static_cast<int>(boxes.size()), RobotLabel(r, 0), base.c, base.h.norm()});
    boxes.push_back(base);
    for (int k = 1; k <= kRobotJoints; ++k) {
      Capsule c{f.T_base_link[k].topRightCorner<3, 1>(),
                f.T_base_link[k + 1].topRightCorner<3, 1>(), rc.link_radii_m[k - 1]};
      prims.push_back({Kind::kCapsule, static_cast<int>(capsules.size()), RobotLabel(r, k),
                       0.5 * (c.a + c.b), 0.5 * (c.b - c.a).norm() + c.r});
      capsules.push_back(c);
    }
  }
  const int R = static_cast<int>(cell.robots.size());
  for (std::size_t i = 0; i < state.boxes.size(); ++i) {
    const BoxPlacement& p = state.boxes[i];
    const Mat4 T_world_box =
        MakeTransform(Eigen::AngleAxisd(p.yaw_rad, Vec3::UnitZ()).toRotationMatrix(),
                      Vec3(p.center_xy_m.x(), p.center_xy_m.y(), 0.5 * p.size_m.z()));
    const Mat4 T = T_base_world * T_world_box;
    OrientedBox b{T.topRightCorner<3, 1>(), T.topLeftCorner<3, 3>(), 0.5 * p.size_m};
    prims.push_back({Kind::kBox, static_cast<int>(boxes.size()), BoxLabel(R, static_cast<int>(i)),
                     b.c, b.h.norm()});
    boxes.push_back(b);
  }
  // A bowed surface stands off its plane by at most |s_h| + |s_w|.
  const SimulationConfig::MirrorBow& bow = cell.simulation.mirror_bow;
  const double bow_margin = std::abs(bow.sagitta_height_m) + std::abs(bow.sagitta_width_m);
  for (std::size_t k = 0; k < mirrors.size(); ++k) {
    const auto& m = mirrors[k];
    double radius = std::hypot(m.half_width, m.half_height);
    if (bow_margin > 0.0) radius += bow_margin;
    prims.push_back({Kind::kMirror, static_cast<int>(k), -1, m.center, radius});
  }
  exact_mirrors = cell.simulation.mirror_glass.thickness_m > 0.0 || bow_margin > 0.0;
}

namespace {

// Casts against the floor and a list of primitives.
inline void Cast(const Vec3& o, const Vec3& d, const Floor& floor, const std::vector<int>& list,
                 const std::vector<Primitive>& prims, const std::vector<Capsule>& capsules,
                 const std::vector<OrientedBox>& boxes,
                 const std::vector<geometry::MirrorRectangle>& mirrors,
                 const std::vector<Vec3>& mirror_v, Hit& hit) {
  if (floor.straight_down) {
    if (d.z() > 1e-12) {
      const double t = (floor.z - o.z()) / d.z();
      if (t > 1e-9 && t < hit.t) {
        hit.t = t;
        hit.n = Vec3(0.0, 0.0, -1.0);
        hit.label = 0;
        hit.mirror = -1;
      }
    }
  } else {
    // Any mount: the ray o + t d meets n.x + d = 0 at t = (n.o + d) / (-n.d), travelling
    // toward the floor (against its upward normal).
    const double toward = -floor.plane.n.dot(d);
    if (toward > 1e-12) {
      const double t = (floor.plane.n.dot(o) + floor.plane.d) / toward;
      if (t > 1e-9 && t < hit.t) {
        hit.t = t;
        hit.n = floor.plane.n;
        hit.label = 0;
        hit.mirror = -1;
      }
    }
  }
  for (int i : list) {
    const Primitive& p = prims[i];
    // Per-ray bounding-sphere rejection before the exact test.
    const Vec3 w = p.sphere_c - o;
    const double b = w.dot(d);
    if (b + p.sphere_r < 0.0 || w.squaredNorm() - b * b > p.sphere_r * p.sphere_r) continue;
    if (b - p.sphere_r > hit.t) continue;
    switch (p.kind) {
      case Kind::kCapsule:
        IntersectCapsule(capsules[p.index], o, d, p.label, hit);
        break;
      case Kind::kBox:
        IntersectBox(boxes[p.index], o, d, p.label, hit);
        break;
      case Kind::kMirror:
        IntersectMirror(mirrors[p.index], mirror_v[p.index], p.index, o, d, hit);
        break;
    }
  }
}

}  // namespace

void Simulator::Impl::RenderTileRow(const SensorView& view, const RenderOptions& opt,
                                    std::uint64_t key, int tile_row, RenderedScan& out) const {
  const SensorConfig& s = view.sensor;
  const int W = s.width_px, H = s.height_px;
  const double fx = s.fx(), fy = s.fy(), cx = 0.5 * W, cy = 0.5 * H;
  const Mat3 R = view.T_base_sensor.topLeftCorner<3, 3>();
  const Vec3 o = view.T_base_sensor.topRightCorner<3, 1>();
  const double sin_graze = std::sin(s.min_grazing_rad);
  const SimulationConfig& real = cell.simulation;
  const SimulationConfig::GrazingReturns& grazing = real.grazing_returns;
  const SimulationConfig::RangeError& range_error = real.range_error;
  const double sin_floor = std::sin(grazing.floor_rad);
  auto dir_s = [&](double u, double v) {
    return Vec3((u + 0.5 - cx) / fx, (v + 0.5 - cy) / fy, 1.0).normalized();
  };
  const int v0 = tile_row * kTile, v1 = std::min(H, v0 + kTile);
  std::vector<double> xs(W);
  for (int u = 0; u < W; ++u) xs[u] = (u + 0.5 - cx) / fx;
  std::vector<int> list1;
  std::vector<std::vector<int>> list2(mirrors.size());
  auto ShadePixel = [&](int u, int v, Eigen::Index idx) -> bool {
    const double y = (v + 0.5 - cy) / fy;
    const double x = xs[u];
    const Vec3 ds = Vec3(x, y, 1.0) * (1.0 / std::sqrt(x * x + y * y + 1.0));
    const Vec3 d = R * ds;
    Hit hit;
    Cast(o, d, floor, list1, prims, capsules, boxes, mirrors, mirror_v, hit);
    double L = hit.t;
    Vec3 d_leg = d;
    int via = -1;
    if (hit.mirror >= 0) {
      if (!hit.mirror_front) return false;  // back of a mirror: no return
      const int k = hit.mirror;
      const Bounce b = ReflectAtMirror(mirrors[k], mirror_v[k], real, o, d, hit.t);
      d_leg = b.direction;
      Hit hit2;
      Cast(b.origin, d_leg, floor, list2[k], prims, capsules, boxes, mirrors, mirror_v, hit2);
      if (hit2.mirror >= 0 || !std::isfinite(hit2.t)) return false;  // one bounce only
      L = b.path + hit2.t;
      hit = hit2;
      via = k;
    }
    if (!std::isfinite(L) || hit.label < 0) return false;
    const std::uint64_t ctr = 2 * static_cast<std::uint64_t>(idx);
    // Sine of the angle between the ray and the surface plane: |d . n|.
    const double sin_alpha = std::abs(d_leg.dot(hit.n));
    if (opt.dropouts) {
      if (sin_alpha < (grazing.enabled ? sin_floor : sin_graze)) return false;
      if (L < s.min_range_m || L > s.max_range_m) return false;
      if (via >= 0) {
        const double rho = cell.mirrors[via].reflectance;
        if (internal::SplitMixUniform(key, ctr) < 1.0 - rho * rho) return false;
      }
    }
    double range = L;
    if (range_error.scale != 0.0 || range_error.bias_m != 0.0)
      range = (1.0 + range_error.scale) * L + range_error.bias_m;
    if (opt.noise && s.sigma_2m_m > 0.0) {
      double sigma = s.Sigma(L);
      if (grazing.enabled) sigma *= std::min(1.0 / sin_alpha, grazing.max_noise_factor);
      range += sigma * internal::NormalQuantile(internal::SplitMixUniform(key, ctr + 1));
    }
    out.scan.points.col(idx) = range * ds;
    out.truth.label[idx] = hit.label;
    out.truth.via_mirror[idx] = via >= 0 ? 1 : 0;
    out.truth.mirror_index[idx] = static_cast<std::int16_t>(via);
    return true;
  };
  for (int u0 = 0; u0 < W; u0 += kTile) {
    const int u1 = std::min(W, u0 + kTile);
    // Cone of the tile's rays: axis through the tile centre, half angle to the farthest corner
    // (pixel-centre rays), widened slightly for safety.
    const Vec3 axis = R * dir_s(0.5 * (u0 + u1 - 1), 0.5 * (v0 + v1 - 1));
    double half = 0.0;
    for (double u : {double(u0), double(u1 - 1)})
      for (double v : {double(v0), double(v1 - 1)})
        half = std::max(half, std::acos(std::clamp(axis.dot(R * dir_s(u, v)), -1.0, 1.0)));
    half = std::min(half * 1.05 + 1e-4, 0.5 * M_PI);
    const Cone cone1{o, axis, std::cos(half), std::sin(half)};
    list1.clear();
    for (int i = 0; i < static_cast<int>(prims.size()); ++i)
      if (SphereInCone(prims[i].sphere_c, prims[i].sphere_r, cone1)) list1.push_back(i);
    // For each mirror in view, the reflected rays form the cone mirrored in its plane, with the
    // virtual optical centre as apex.
    for (std::size_t k = 0; k < mirrors.size(); ++k) {
      list2[k].clear();
      const bool in_view =
          std::find_if(list1.begin(), list1.end(), [&](int i) {
            return prims[i].kind == Kind::kMirror && prims[i].index == static_cast<int>(k);
          }) != list1.end();
      if (!in_view) continue;
      if (exact_mirrors) {
        for (int i = 0; i < static_cast<int>(prims.size()); ++i)
          if (!(prims[i].kind == Kind::kMirror && prims[i].index == static_cast<int>(k)))
            list2[k].push_back(i);
        continue;
      }
      const geometry::Plane pl = mirrors[k].plane();
      const Cone cone2{geometry::Reflect(pl, o), axis - 2.0 * pl.n.dot(axis) * pl.n, cone1.cos_half,
                       cone1.sin_half};
      for (int i = 0; i < static_cast<int>(prims.size()); ++i) {
        if (prims[i].kind == Kind::kMirror && prims[i].index == static_cast<int>(k)) continue;
        if (SphereInCone(prims[i].sphere_c, prims[i].sphere_r, cone2)) list2[k].push_back(i);
      }
    }
    for (int v = v0; v < v1; ++v) {
      for (int u = u0; u < u1; ++u) {
        // 64-bit: W * H may exceed 2^31 - 1 (the cell caps it at kMaxSensorPixels, but the
        // index type must not be what limits it).
        const Eigen::Index idx = static_cast<Eigen::Index>(v) * W + u;
        // Every pixel is written exactly once (hit or miss), so the output needs no prior fill.
        if (!ShadePixel(u, v, idx)) {
          out.scan.points.col(idx).setConstant(kNaN);
          out.truth.label[idx] = -1;
          out.truth.via_mirror[idx] = 0;
          out.truth.mirror_index[idx] = -1;
        }
      }
    }
  }
}

RenderedScan Simulator::Impl::RenderView(const SensorView& view, const RenderOptions& opt,
                                         std::uint64_t scan_index) const {
  const int W = view.sensor.width_px, H = view.sensor.height_px;
  RenderedScan out;
  out.scan.sensor_id = view.sensor.id;
  out.scan.tilt_rad = view.theta_q;
  out.scan.width = W;
  out.scan.height = H;
  out.scan.points.resize(3, static_cast<Eigen::Index>(W) * H);  // filled by RenderTileRow
  for (const RobotJoints& r : state.robots) out.scan.robots.push_back(r);
  out.truth.label.resize(static_cast<std::size_t>(W) * H);
  out.truth.via_mirror.resize(static_cast<std::size_t>(W) * H);
  out.truth.mirror_index.resize(static_cast<std::size_t>(W) * H);

  std::uint64_t theta_bits = 0;
  static_assert(sizeof(theta_bits) == sizeof(view.theta_q));
  std::memcpy(&theta_bits, &view.theta_q, sizeof(theta_bits));
  std::uint64_t key = internal::HashCombine(view.sensor.seed, scan_index);
  key = internal::HashCombine(key, static_cast<std::uint64_t>(view.sensor_index));
  key = internal::HashCombine(key, theta_bits);

  const int tile_rows = (H + kTile - 1) / kTile;
  int threads = opt.num_threads == 0 ? static_cast<int>(std::thread::hardware_concurrency())
                                     : opt.num_threads;
  threads = std::clamp(threads, 1, tile_rows);
  // Rows are handed out dynamically; each pixel's result depends only on its own hash, so the
  // output is identical for any thread count and schedule.
  ParallelTasks(tile_rows, threads, [&](int row) { RenderTileRow(view, opt, key, row, out); });
  const SimulationConfig& real = cell.simulation;
  if (real.mixed_pixels.probability > 0.0)
    MixEdgePixels(real.mixed_pixels, key, W, H, out.scan.points);
  if (real.unorganised) CompactScan(out);
  return out;
}

// ---------------------------------------------------------------------------------------------

Simulator::Simulator(CellConfig cell, SceneState state) : impl_(std::make_unique<Impl>()) {
  ValidateCell(cell, "<cell>");
  const std::string src = "<scene_state>";
  if (state.mirror_displacements.size() != cell.mirrors.size())
    throw InputError(src, "mirror_displacements", "need one per mirror of the cell");
  if (state.robots.size() != cell.robots.size())
    throw InputError(src, "robots", "need one entry per robot of the cell");
  for (std::size_t r = 0; r < state.robots.size(); ++r) {
    const std::string f = "robots[" + std::to_string(r) + "]";
    if (state.robots[r].robot_id != cell.robots[r].id)
      throw InputError(src, f + ".robot_id",
                       "must match the cell's robot '" + cell.robots[r].id + "'");
    const std::string lim = JointsWithinLimits(state.robots[r].joints_rad);
    if (!lim.empty()) throw InputError(src, f + ".joints_rad", lim);
  }
  for (std::size_t i = 0; i < state.boxes.size(); ++i) {
    const BoxPlacement& b = state.boxes[i];
    if (!b.size_m.allFinite() || !(b.size_m.array() > 0.0).all() || !b.center_xy_m.allFinite() ||
        !std::isfinite(b.yaw_rad))
      throw InputError(src, "boxes[" + std::to_string(i) + "]", "must be finite, positive size");
  }
  impl_->cell = std::move(cell);
  impl_->state = std::move(state);
  impl_->Build();
}

Simulator::Simulator(CellConfig cell) : Simulator(cell, SceneState::FromCell(cell)) {}
Simulator::~Simulator() = default;
Simulator::Simulator(Simulator&&) noexcept = default;
Simulator& Simulator::operator=(Simulator&&) noexcept = default;

namespace {
SensorConfig Decimated(SensorConfig s, int decimation) {
  s.width_px = std::max(1, s.width_px / decimation);
  s.height_px = std::max(1, s.height_px / decimation);
  return s;
}
}  // namespace

RenderedScan Simulator::Render(double theta_cmd_rad, const RenderOptions& opt) const {
  ThrowIfInvalid(opt.Validate());
  const double theta_q = impl_->tilt_true.Quantize(theta_cmd_rad);
  if (!std::isfinite(theta_q) || theta_q < impl_->tilt_true.min_angle_rad - 1e-12 ||
      theta_q > impl_->tilt_true.max_angle_rad + 1e-12)
    throw InputError("<options>", "theta_cmd_rad", "outside the tilt limits");
  SensorView view{Decimated(impl_->cell.sensor, opt.decimation),
                  impl_->tilt_true.TBaseTilted(theta_q), 0, theta_q};
  return impl_->RenderView(view, opt, opt.scan_index);
}

RenderedScan Simulator::RenderSecondSensor(const RenderOptions& opt) const {
  ThrowIfInvalid(opt.Validate());
  if (!impl_->cell.second_sensor)
    throw InputError("<cell>", "second_sensor", "the cell has no second sensor");
  SensorView view{Decimated(impl_->cell.second_sensor->sensor, opt.decimation),
                  impl_->cell.second_sensor->T_base_sensor, 1, 0.0};
  return impl_->RenderView(view, opt, opt.scan_index);
}

Capture Simulator::RenderCapture(const std::vector<double>& tilts, const RenderOptions& opt) const {
  Capture cap;
  cap.cell_name = impl_->cell.name;
  for (std::size_t i = 0; i < tilts.size(); ++i) {
    RenderOptions o = opt;
    o.scan_index = opt.scan_index + i;
    RenderedScan r = Render(tilts[i], o);
    cap.scans.push_back(std::move(r.scan));
    cap.truth.push_back(std::move(r.truth));
  }
  return cap;
}

const CellConfig& Simulator::cell() const { return impl_->cell; }
const SceneState& Simulator::state() const { return impl_->state; }
const geometry::TiltUnitModel& Simulator::true_tilt() const { return impl_->tilt_true; }
const std::vector<geometry::MirrorRectangle>& Simulator::true_mirrors() const {
  return impl_->mirrors;
}
const std::vector<RobotFrames>& Simulator::robot_frames() const { return impl_->frames; }

Points3 PointsToBase(const Scan& scan, const ScanTruth& truth, const geometry::TiltUnitModel& tilt,
                     const std::vector<geometry::Plane>& mirrors) {
  const Eigen::Index n = scan.points.cols();
  MIRRORCAL_CHECK(truth.via_mirror.size() == static_cast<std::size_t>(n) &&
                      truth.mirror_index.size() == static_cast<std::size_t>(n),
                  "truth is not index-aligned with the scan");
  const Mat4 T = tilt.TBaseTilted(scan.tilt_rad);
  std::vector<Mat4> HT;
  for (const geometry::Plane& p : mirrors) HT.push_back(geometry::ReflectionMatrix(p) * T);
  Points3 out(3, n);
  for (Eigen::Index i = 0; i < n; ++i) {
    const Vec3 p = scan.points.col(i);
    if (!p.allFinite()) {
      out.col(i).setConstant(kNaN);
      continue;
    }
    if (truth.via_mirror[i]) {
      const int k = truth.mirror_index[i];
      MIRRORCAL_CHECK(k >= 0 && k < static_cast<int>(HT.size()), "mirror index " << k);
      out.col(i) = Apply(HT[k], p);
    } else {
      out.col(i) = Apply(T, p);
    }
  }
  return out;
}

}  // namespace mirrorcal::datasets
