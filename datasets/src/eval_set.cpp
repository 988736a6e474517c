#include "mirrorcal/datasets/random.hpp"
#include "mirrorcal/datasets/eval_set.hpp"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "mirrorcal/datasets/capture_io.hpp"
#include "mirrorcal/datasets/file_io.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/datasets/simulated_calibration.hpp"
#include "mirrorcal/geometry/limits.hpp"

namespace mirrorcal::datasets {

namespace fs = std::filesystem;

namespace {


// Counter-based randomness (SplitMix64 finaliser, Steele, Lea, Flood 2014): every draw is a pure
// function of (seed, stream ids, counter), independent of the standard library.
using datasets::Mix64;
std::uint64_t Key(std::uint64_t a, std::uint64_t b) { return datasets::HashCombine(a, b); }
std::uint64_t Key(std::uint64_t a, std::uint64_t b, std::uint64_t c) { return Key(Key(a, b), c); }
std::uint64_t Key(std::uint64_t a, std::uint64_t b, std::uint64_t c, std::uint64_t d) {
  return Key(Key(a, b, c), d);
}

class Rng {
 public:
  explicit Rng(std::uint64_t key) : key_(key) {}
  double Uniform() { return (static_cast<double>(Key(key_, counter_++) >> 11) + 0.5) * 0x1.0p-53; }
  double Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform(); }
  int Int(int lo, int hi) {  // inclusive
    return std::min(hi, lo + static_cast<int>(std::floor(Uniform() * (hi - lo + 1))));
  }

 private:
  std::uint64_t key_;
  std::uint64_t counter_ = 0;
};

double WrapPi(double a) { return std::remainder(a, 2.0 * M_PI); }

// Distance from a point to an oriented box (0 inside).
double PointBoxDistance(const Vec3& p, const Vec3& c, const Mat3& R, const Vec3& h) {
  const Vec3 q = (R.transpose() * (p - c)).cwiseAbs() - h;
  return q.cwiseMax(0.0).norm();
}

struct WorldBox {
  Vec3 c;
  Mat3 R;
  Vec3 h;
};

WorldBox ToWorldBox(const datasets::BoxPlacement& b) {
  return {Vec3(b.center_xy_m.x(), b.center_xy_m.y(), 0.5 * b.size_m.z()),
          Eigen::AngleAxisd(b.yaw_rad, Vec3::UnitZ()).toRotationMatrix(), 0.5 * b.size_m};
}

// Capsules of links 2..6 in W: (start, end, radius).
struct Link {
  Vec3 a, b;
  double r;
};
std::vector<Link> ArmLinks(const datasets::CellConfig& cell, int robot,
                           const std::vector<double>& joints_rad) {
  const datasets::RobotConfig& rc = cell.robots[robot];
  const datasets::RobotFrames f =
      datasets::ForwardKinematics(rc, joints_rad, InverseOrthogonal(cell.T_world_base()));
  std::vector<Link> out;
  for (int k = 1; k <= datasets::kRobotJoints; ++k)
    out.push_back({f.T_world_link[k].topRightCorner<3, 1>(),
                   f.T_world_link[k + 1].topRightCorner<3, 1>(), rc.link_radii_m[k - 1]});
  return out;  // index 0 = link 1
}

std::string Fixed(int value, int width) {
  std::ostringstream os;
  os.width(width);
  os.fill('0');
  os << value;
  return os.str();
}

void EmitVec(YAML::Emitter& e, const Eigen::VectorXd& v) {
  e << YAML::Flow << YAML::BeginSeq;
  for (Eigen::Index i = 0; i < v.size(); ++i) e << v[i];
  e << YAML::EndSeq;
}
void EmitDeg(YAML::Emitter& e, const std::vector<double>& rad) {
  e << YAML::Flow << YAML::BeginSeq;
  for (double a : rad) e << a * kRadToDeg;
  e << YAML::EndSeq;
}

void CreateDirectories(const fs::path& dir) {
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw InputError(dir.string(), "<dir>", "cannot create: " + ec.message());
}

// Pose search: does the arm, seen from the sensor centre, project onto a box top? A cheap
// necessary-ish test run before rendering (the render decides).
bool MayOccludeABox(const std::vector<Link>& links, const std::vector<WorldBox>& boxes,
                    const Vec3& C) {
  for (const WorldBox& b : boxes) {
    const double top = 2.0 * b.h.z();
    for (std::size_t k = 1; k < links.size(); ++k) {
      for (int s = 0; s <= 8; ++s) {
        const Vec3 p = links[k].a + (links[k].b - links[k].a) * (s / 8.0);
        if (p.z() <= top || p.z() >= C.z()) continue;
        const double f = (C.z() - top) / (C.z() - p.z());
        const Vec3 q = C + (p - C) * f;
        const Vec3 l = b.R.transpose() * (q - b.c);
        const double grow = links[k].r * f;
        if (std::abs(l.x()) <= b.h.x() + grow && std::abs(l.y()) <= b.h.y() + grow) return true;
      }
    }
  }
  return false;
}

datasets::ScanTruth RenderTruth(const datasets::Simulator& sim, int decimation, int threads) {
  datasets::RenderOptions o;
  o.decimation = decimation;
  o.noise = false;
  o.num_threads = threads;
  return sim.Render(0.0, o).truth;
}

double MaxOf(const std::vector<double>& v) {
  return v.empty() ? 0.0 : *std::max_element(v.begin(), v.end());
}

// Frame times: fixed (2021-10-01 UTC), so files are reproducible; 2 s per frame, reflection
// scan k at +0.25 (k + 1) s.
double FrameStamp(int scene_index, int frame_index) {
  return 1633046400.0 + 1000.0 * scene_index + 2.0 * frame_index;
}
// Scan indices (the sensor's noise streams): 16 per frame, 0 direct, 1.. reflections, 15 second.
std::uint64_t FrameScan0(int frame_index) { return static_cast<std::uint64_t>(frame_index) * 16; }

}  // namespace

// ---------------------------------------------------------------------------------------------

std::string EvalSetOptions::Validate() const {
  if (!(scenes >= 1 && scenes <= 1000)) return "scenes: must be in [1, 1000]";
  if (!(frames >= 1 && frames <= 1000)) return "frames: must be in [1, 1000]";
  if (!(decimation >= 1 && decimation <= 256)) return "decimation: must be in [1, 256]";
  if (!(easy_min_boxes >= 1 && easy_min_boxes <= easy_max_boxes))
    return "easy_min_boxes: need 1 <= easy_min_boxes <= easy_max_boxes";
  if (!(hard_min_boxes >= 1 && hard_min_boxes <= hard_max_boxes))
    return "hard_min_boxes: need 1 <= hard_min_boxes <= hard_max_boxes";
  if (!(hard_max_boxes <= 100)) return "hard_max_boxes: must be <= 100";
  if (!(min_hidden_fraction > 0.0 && min_hidden_fraction <= 1.0))
    return "min_hidden_fraction: must be in (0, 1]";
  if (!(std::isfinite(reach_radius_m) && reach_radius_m > 0.0))
    return "reach_radius_m: must be positive";
  if (!(search_decimation >= 1 && search_decimation <= 256))
    return "search_decimation: must be in [1, 256]";
  if (!(max_pose_attempts >= 1)) return "max_pose_attempts: must be >= 1";
  if (!(std::isfinite(clearance_m) && clearance_m >= 0.0 && clearance_m < 0.5))
    return "clearance_m: must be in [0, 0.5) m";
  if (!(reflection_tilts >= 1 && reflection_tilts <= 10))
    return "reflection_tilts: must be in [1, 10]";
  if (!(std::isfinite(bev_resolution_m) && bev_resolution_m >= 1e-4 && bev_resolution_m <= 0.1))
    return "bev_resolution_m: must be in [0.0001, 0.1] m";
  if (!(num_threads >= 0 && num_threads <= kMaxThreads)) return "num_threads: must be in [0, 256]";
  return "";
}

Vec2 BevGrid::PixelCentre(int col, int row) const {
  return Vec2(origin_m.x() + (col + 0.5) * resolution_m,
              origin_m.y() + (height_px - row - 0.5) * resolution_m);
}

BevGrid MakeBevGrid(const datasets::BoxesConfig& boxes, double res) {
  MIRRORCAL_CHECK(res > 0.0, "resolution must be positive");
  const double margin = 0.5 * boxes.size_max_m.head<2>().norm() + res;
  BevGrid g;
  g.resolution_m = res;
  const Vec2 lo = boxes.region_min_m.array() - margin, hi = boxes.region_max_m.array() + margin;
  g.origin_m = (lo / res).array().floor() * res;
  g.width_px = static_cast<int>(std::ceil((hi.x() - g.origin_m.x()) / res - 1e-9));
  g.height_px = static_cast<int>(std::ceil((hi.y() - g.origin_m.y()) / res - 1e-9));
  return g;
}

std::vector<std::uint8_t> RasterizeBoxBev(const BevGrid& g, const datasets::BoxPlacement& box) {
  std::vector<std::uint8_t> img(static_cast<std::size_t>(g.width_px) * g.height_px, 0);
  const double c = std::cos(box.yaw_rad), s = std::sin(box.yaw_rad);
  const double hx = 0.5 * box.size_m.x(), hy = 0.5 * box.size_m.y();
  for (int r = 0; r < g.height_px; ++r) {
    for (int col = 0; col < g.width_px; ++col) {
      const Vec2 d = g.PixelCentre(col, r) - box.center_xy_m;
      const double lx = c * d.x() + s * d.y(), ly = -s * d.x() + c * d.y();  // Rz(-yaw) d
      if (std::abs(lx) <= hx && std::abs(ly) <= hy)
        img[static_cast<std::size_t>(r) * g.width_px + col] = 255;
    }
  }
  return img;
}

void WritePgm(const std::string& path, int width, int height,
              const std::vector<std::uint8_t>& data, const std::string& comment) {
  MIRRORCAL_CHECK(width > 0 && height > 0 &&
                      data.size() == static_cast<std::size_t>(width) * height,
                  "PGM size mismatch");
  std::ostringstream os;
  os << "P5\n";
  if (!comment.empty()) os << "# " << comment << "\n";
  os << width << " " << height << "\n255\n";
  os.write(reinterpret_cast<const char*>(data.data()), static_cast<std::streamsize>(data.size()));
  WriteFileAtomically(path, os.str());
}

std::vector<std::uint8_t> ReadPgm(const std::string& path, int* width, int* height) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path, "<file>", "cannot open");
  std::string magic;
  in >> magic;
  if (magic != "P5") throw InputError(path, "magic", "not a binary PGM (P5)");
  auto next_int = [&](const char* field) {
    in >> std::ws;
    while (in.peek() == '#') {
      std::string line;
      std::getline(in, line);
      in >> std::ws;
    }
    int v = -1;
    if (!(in >> v) || v <= 0) throw InputError(path, field, "missing or not positive");
    return v;
  };
  const int w = next_int("width"), h = next_int("height"), maxval = next_int("maxval");
  if (maxval != 255) throw InputError(path, "maxval", "only 8-bit PGM (maxval 255) is read");
  in.get();  // the single whitespace after maxval
  std::vector<std::uint8_t> data(static_cast<std::size_t>(w) * h);
  in.read(reinterpret_cast<char*>(data.data()), static_cast<std::streamsize>(data.size()));
  if (in.gcount() != static_cast<std::streamsize>(data.size()))
    throw InputError(path, "data", "truncated");
  if (width) *width = w;
  if (height) *height = h;
  return data;
}

datasets::SecondSensorConfig DefaultEvalSecondSensor(const datasets::CellConfig& cell) {
  datasets::SecondSensorConfig s;
  s.sensor = cell.sensor;
  s.sensor.id = cell.sensor.id == "aux" ? "aux2" : "aux";
  s.sensor.seed = cell.sensor.seed + 1;
  // Optical centre 1.5 m to the +x side, 1.5 m above the floor; looks at the floor point under
  // the main sensor. Image y points as far "down" (+z_B) as the optical axis allows.
  const double H = cell.sensor.height_m;
  Vec3 o(1.5, 0.0, H - 1.5);
  Vec3 target(0.0, 0.0, H);
  Vec3 down = Vec3::UnitZ();
  if (cell.mounting_T_world_base) {
    // Any mount: the same placement in W (1.5 m along x_W from the optical centre, 1.5 m above
    // the floor, looking at the floor point under it), expressed in B.
    const Mat4 T_base_world = InverseOrthogonal(cell.T_world_base());
    const Vec3 c = cell.T_world_base().topRightCorner<3, 1>();
    o = Apply(T_base_world, Vec3(c.x() + 1.5, c.y(), 1.5));
    target = Apply(T_base_world, Vec3(c.x(), c.y(), 0.0));
    down = -T_base_world.topLeftCorner<3, 3>().col(2);
  }
  const Vec3 z = (target - o).normalized();
  const Vec3 y = (down - down.dot(z) * z).normalized();
  const Vec3 x = y.cross(z);
  Mat3 R;
  R << x, y, z;
  s.T_base_sensor = MakeTransform(R, o);
  return s;
}

bool ArmPoseIsFree(const datasets::CellConfig& cell,
                   const std::vector<datasets::BoxPlacement>& boxes, int robot,
                   const std::vector<double>& joints_rad, double clearance_m) {
  MIRRORCAL_CHECK(robot >= 0 && robot < static_cast<int>(cell.robots.size()),
                  "no robot " << robot);
  if (joints_rad.size() != datasets::kRobotJoints || !datasets::JointsWithinLimits(joints_rad).empty())
    return false;
  const std::vector<Link> links = ArmLinks(cell, robot, joints_rad);
  std::vector<WorldBox> obstacles;
  for (const auto& b : boxes) obstacles.push_back(ToWorldBox(b));
  const datasets::RobotConfig& rc = cell.robots[robot];
  const Mat3 R_base = Eigen::AngleAxisd(rc.base_yaw_rad, Vec3::UnitZ()).toRotationMatrix();
  obstacles.push_back({rc.base_position_m + R_base * Vec3(0.0, 0.0, 0.5 * rc.base_box_size_m.z()),
                       R_base, 0.5 * rc.base_box_size_m});
  const double floor_z = 0.0;  // the floor is z_W = 0
  for (std::size_t k = 1; k < links.size(); ++k) {  // links 2..6; link 1 stands on the base
    const Link& l = links[k];
    if (std::min(l.a.z(), l.b.z()) - l.r < floor_z + clearance_m) return false;
    const int samples = std::max(2, static_cast<int>(std::ceil((l.b - l.a).norm() / 0.01)));
    for (int s = 0; s <= samples; ++s) {
      const Vec3 p = l.a + (l.b - l.a) * (static_cast<double>(s) / samples);
      for (const WorldBox& b : obstacles)
        if (PointBoxDistance(p, b.c, b.R, b.h) < l.r + clearance_m) return false;
    }
  }
  return true;
}

namespace {

std::vector<double> DrawJoints(Rng& rng, std::optional<double> bearing_rad) {
  const auto& spec = datasets::CobottaJoints();
  std::vector<double> q(datasets::kRobotJoints);
  for (int k = 0; k < datasets::kRobotJoints; ++k)
    q[k] = rng.Uniform(spec[k].min_rad, spec[k].max_rad);
  if (bearing_rad) {
    // Joint 1 within +-30 deg of the bearing: positive joints 2 and 3 lean the arm toward +x of
    // the joint-1 frame, so this puts it above the chosen box.
    q[0] = std::clamp(WrapPi(*bearing_rad + rng.Uniform(-30.0, 30.0) * kDegToRad), spec[0].min_rad,
                      spec[0].max_rad);
  }
  return q;
}

}  // namespace

std::optional<std::vector<double>> RandomArmPose(const datasets::CellConfig& cell,
                                                 const std::vector<datasets::BoxPlacement>& boxes,
                                                 std::uint64_t seed, int robot,
                                                 double clearance_m, int max_attempts) {
  Rng rng(Key(seed, 0x6a6f696e74ULL, static_cast<std::uint64_t>(robot)));
  for (int a = 0; a < max_attempts; ++a) {
    std::vector<double> q = DrawJoints(rng, std::nullopt);
    if (ArmPoseIsFree(cell, boxes, robot, q, clearance_m)) return q;
  }
  return std::nullopt;
}

std::vector<double> HiddenBoxFractions(const datasets::ScanTruth& with_arm,
                                       const datasets::ScanTruth& without_arm, int num_robots,
                                       int num_boxes) {
  MIRRORCAL_CHECK(with_arm.label.size() == without_arm.label.size(), "truth sizes differ");
  std::vector<double> visible(num_boxes, 0.0), hidden(num_boxes, 0.0);
  const std::int32_t link_lo = datasets::RobotLabel(0, 1), link_hi = datasets::RobotLabel(0, 6);
  for (std::size_t i = 0; i < without_arm.label.size(); ++i) {
    const int b = without_arm.label[i] - datasets::BoxLabel(0, 0);
    if (without_arm.label[i] < datasets::BoxLabel(0, 0) || b >= num_boxes) continue;
    visible[b] += 1.0;
    const std::int32_t l = with_arm.label[i];
    if (l >= link_lo && l <= link_hi && num_robots > 0) hidden[b] += 1.0;
  }
  std::vector<double> out(num_boxes, 0.0);
  for (int b = 0; b < num_boxes; ++b) out[b] = visible[b] > 0.0 ? hidden[b] / visible[b] : 0.0;
  return out;
}

// ---------------------------------------------------------------------------------------------

namespace {

std::string IndexYaml(const EvalSetOptions& o, const EvalSetSummary& s, bool complete) {
  YAML::Emitter e;
  e.SetDoublePrecision(17);
  e << YAML::BeginMap;
  e << YAML::Key << "format" << YAML::Value << "mirrorcal-eval-set";
  e << YAML::Key << "version" << YAML::Value << 1;
  e << YAML::Key << "complete" << YAML::Value << complete;
  e << YAML::Key << "generator" << YAML::Value << "mirrorcal::datasets::GenerateEvalSet";
  e << YAML::Key << "parameters" << YAML::Value << YAML::BeginMap;
  e << YAML::Key << "seed" << YAML::Value << o.seed;
  e << YAML::Key << "scenes" << YAML::Value << o.scenes;
  e << YAML::Key << "frames" << YAML::Value << o.frames;
  e << YAML::Key << "decimation" << YAML::Value << o.decimation;
  e << YAML::Key << "noise" << YAML::Value << o.noise;
  e << YAML::Key << "easy_boxes" << YAML::Value << YAML::Flow << YAML::BeginSeq << o.easy_min_boxes
    << o.easy_max_boxes << YAML::EndSeq;
  e << YAML::Key << "hard_boxes" << YAML::Value << YAML::Flow << YAML::BeginSeq << o.hard_min_boxes
    << o.hard_max_boxes << YAML::EndSeq;
  e << YAML::Key << "min_hidden_fraction" << YAML::Value << o.min_hidden_fraction;
  e << YAML::Key << "reach_radius_m" << YAML::Value << o.reach_radius_m;
  e << YAML::Key << "search_decimation" << YAML::Value << o.search_decimation;
  e << YAML::Key << "max_pose_attempts" << YAML::Value << o.max_pose_attempts;
  e << YAML::Key << "clearance_m" << YAML::Value << o.clearance_m;
  e << YAML::Key << "reflection_tilts" << YAML::Value << o.reflection_tilts;
  e << YAML::Key << "bev_resolution_m" << YAML::Value << o.bev_resolution_m;
  e << YAML::EndMap;
  e << YAML::Key << "second_sensor" << YAML::Value
    << (s.default_second_sensor ? "default (DefaultEvalSecondSensor: the cell has none)"
                                : "from the cell");
  e << YAML::Key << "bev" << YAML::Value << YAML::BeginMap;
  e << YAML::Key << "frame" << YAML::Value << "world";
  e << YAML::Key << "resolution_m" << YAML::Value << s.grid.resolution_m;
  e << YAML::Key << "origin_m" << YAML::Value;
  EmitVec(e, s.grid.origin_m);
  e << YAML::Key << "width_px" << YAML::Value << s.grid.width_px;
  e << YAML::Key << "height_px" << YAML::Value << s.grid.height_px;
  e << YAML::EndMap;
  e << YAML::Key << "scenes" << YAML::Value << YAML::BeginSeq;
  for (const EvalScene& sc : s.scenes) {
    e << YAML::BeginMap;
    e << YAML::Key << "dir" << YAML::Value << sc.dir;
    e << YAML::Key << "difficulty" << YAML::Value << (sc.hard ? "hard" : "easy");
    e << YAML::Key << "num_boxes" << YAML::Value << static_cast<int>(sc.boxes.size());
    e << YAML::Key << "box_seed" << YAML::Value << sc.cell.boxes.seed;
    e << YAML::Key << "sensor_seed" << YAML::Value << sc.cell.sensor.seed;
    e << YAML::Key << "cell" << YAML::Value << sc.dir + "/cell.yaml";
    e << YAML::Key << "boxes" << YAML::Value << sc.dir + "/boxes.yaml";
    e << YAML::Key << "frames" << YAML::Value << YAML::BeginSeq;
    for (const EvalFrame& f : sc.frames) {
      e << YAML::BeginMap;
      e << YAML::Key << "dir" << YAML::Value << f.dir;
      e << YAML::Key << "hash" << YAML::Value << f.hash;
      e << YAML::Key << "joints_deg" << YAML::Value;
      EmitDeg(e, f.joints_rad);
      e << YAML::Key << "reflection_tilts_deg" << YAML::Value;
      EmitDeg(e, f.reflection_tilts_rad);
      e << YAML::Key << "occluded_boxes" << YAML::Value << YAML::Flow << f.occluded_boxes;
      e << YAML::Key << "hidden_fraction" << YAML::Value << YAML::Flow << f.hidden_fraction;
      e << YAML::Key << "pose_attempts" << YAML::Value << f.pose_attempts;
      e << YAML::EndMap;
    }
    e << YAML::EndSeq << YAML::EndMap;
  }
  e << YAML::EndSeq << YAML::EndMap;
  return std::string(e.c_str()) + "\n";
}

std::string BoxesYaml(const EvalScene& sc, int scene_index, const BevGrid& g) {
  YAML::Emitter e;
  e.SetDoublePrecision(17);
  const int R = static_cast<int>(sc.cell.robots.size());
  e << YAML::BeginMap;
  e << YAML::Key << "format" << YAML::Value << "mirrorcal-eval-boxes";
  e << YAML::Key << "version" << YAML::Value << 1;
  e << YAML::Key << "scene" << YAML::Value << scene_index;
  e << YAML::Key << "difficulty" << YAML::Value << (sc.hard ? "hard" : "easy");
  e << YAML::Key << "frame" << YAML::Value << "world";
  e << YAML::Key << "units" << YAML::Value << "m";
  e << YAML::Key << "bev" << YAML::Value << YAML::BeginMap;
  e << YAML::Key << "resolution_m" << YAML::Value << g.resolution_m;
  e << YAML::Key << "origin_m" << YAML::Value;
  EmitVec(e, g.origin_m);
  e << YAML::Key << "width_px" << YAML::Value << g.width_px;
  e << YAML::Key << "height_px" << YAML::Value << g.height_px;
  e << YAML::Key << "instances" << YAML::Value << "bev_instances.pgm";
  e << YAML::EndMap;
  e << YAML::Key << "boxes" << YAML::Value << YAML::BeginSeq;
  for (std::size_t i = 0; i < sc.boxes.size(); ++i) {
    const datasets::BoxPlacement& b = sc.boxes[i];
    e << YAML::BeginMap;
    e << YAML::Key << "id" << YAML::Value << "box" + std::to_string(i);
    e << YAML::Key << "label" << YAML::Value << datasets::BoxLabel(R, static_cast<int>(i));
    e << YAML::Key << "size_m" << YAML::Value;
    EmitVec(e, b.size_m);
    e << YAML::Key << "center_m" << YAML::Value;
    EmitVec(e, Vec3(b.center_xy_m.x(), b.center_xy_m.y(), 0.5 * b.size_m.z()));
    e << YAML::Key << "yaw_deg" << YAML::Value << b.yaw_rad * kRadToDeg;
    e << YAML::Key << "mask" << YAML::Value << "masks/box_" + Fixed(static_cast<int>(i), 2) + ".pgm";
    e << YAML::Key << "mask_pixels" << YAML::Value << sc.mask_pixels[i];
    e << YAML::EndMap;
  }
  e << YAML::EndSeq << YAML::EndMap;
  return std::string(e.c_str()) + "\n";
}

void PrepareDirectory(const std::string& dir, bool overwrite) {
  std::error_code ec;
  if (fs::exists(dir, ec) && !fs::is_empty(dir, ec)) {
    if (!overwrite)
      throw InputError(dir, "<dir>", "exists and is not empty (use overwrite / --overwrite)");
    if (!fs::exists(fs::path(dir) / "eval_set.yaml", ec))
      throw InputError(dir, "<dir>", "holds no eval_set.yaml: refusing to replace it");
    fs::remove_all(dir, ec);
    if (ec) throw InputError(dir, "<dir>", "cannot remove: " + ec.message());
  }
  fs::create_directories(dir, ec);
  if (ec) throw InputError(dir, "<dir>", "cannot create: " + ec.message());
}

}  // namespace

datasets::SceneState EvalFrameState(const EvalScene& scene, const EvalFrame& frame) {
  datasets::SceneState state = datasets::SceneState::FromCell(scene.cell);
  state.boxes = scene.boxes;
  if (!state.robots.empty() && !frame.joints_rad.empty()) state.robots[0].joints_rad = frame.joints_rad;
  return state;
}

datasets::RenderedScan RenderEvalReflection(const EvalScene& scene, const EvalFrame& frame,
                                            int scene_index, int frame_index, int k,
                                            double tilt_rad, const EvalSetOptions& o) {
  MIRRORCAL_CHECK(k >= 0 && k < 14, "reflection scan " << k << " out of the frame's 14 streams");
  const datasets::Simulator sim(scene.cell, EvalFrameState(scene, frame));
  datasets::RenderOptions rr;
  rr.decimation = o.decimation;
  rr.noise = o.noise;
  rr.num_threads = o.num_threads;
  rr.scan_index = FrameScan0(frame_index) + 1 + static_cast<std::uint64_t>(k);
  datasets::RenderedScan r = sim.Render(tilt_rad, rr);
  r.scan.timestamp_s = FrameStamp(scene_index, frame_index) + 0.25 * (k + 1);
  return r;
}

EvalSetSummary GenerateEvalSet(const datasets::CellConfig& cell_in, const std::string& dir,
                               const EvalSetOptions& o) {
  ThrowIfInvalid(o.Validate());
  datasets::ValidateCell(cell_in, "<cell>");
  if (cell_in.robots.empty()) throw InputError("<cell>", "robots", "the eval set needs a robot");
  // The occlusion test compares the truth of the arm scene and the arm-free scene pixel by pixel.
  if (cell_in.simulation.unorganised)
    throw InputError("<cell>", "simulation.unorganised",
                     "the eval set compares organised scans pixel by pixel; switch it off");
  PrepareDirectory(dir, o.overwrite);

  EvalSetSummary summary;
  datasets::CellConfig base = cell_in;
  if (!base.second_sensor) {
    base.second_sensor = DefaultEvalSecondSensor(base);
    summary.default_second_sensor = true;
    Log(LogLevel::kInfo, "eval set: the cell has no second sensor; using the default one (id '" +
                             base.second_sensor->sensor.id + "', 1.5 m beside the cell on +x)");
  }
  summary.grid = MakeBevGrid(base.boxes, o.bev_resolution_m);
  WriteFileAtomically((fs::path(dir) / "eval_set.yaml").string(), IndexYaml(o, summary, false));

  const int easy = (o.scenes + 1) / 2;
  const Vec3 C_world = base.T_world_base().topRightCorner<3, 1>();
  const int R = static_cast<int>(base.robots.size());
  const int search_dec = std::max(o.decimation, o.search_decimation);

  for (int si = 0; si < o.scenes; ++si) {
    EvalScene sc;
    sc.hard = si >= easy;
    sc.dir = "scene_" + Fixed(si, 2);
    sc.cell = base;
    Rng scene_rng(Key(o.seed, 1, static_cast<std::uint64_t>(si)));
    const int want = sc.hard ? scene_rng.Int(o.hard_min_boxes, o.hard_max_boxes)
                             : scene_rng.Int(o.easy_min_boxes, o.easy_max_boxes);
    sc.cell.boxes.count = want;
    sc.cell.sensor.seed = Key(o.seed, 2, static_cast<std::uint64_t>(si)) >> 1;
    sc.cell.second_sensor->sensor.seed = Key(o.seed, 3, static_cast<std::uint64_t>(si)) >> 1;
    // Box arrangement: retry placement seeds until all boxes fit and one is within reach.
    bool placed = false;
    for (std::uint64_t attempt = 0; attempt < 1000 && !placed; ++attempt) {
      sc.cell.boxes.seed = Key(o.seed, 4, static_cast<std::uint64_t>(si), attempt) >> 1;
      sc.boxes = datasets::PlaceBoxes(sc.cell);
      if (static_cast<int>(sc.boxes.size()) != want) continue;
      const Vec2 base_xy = sc.cell.robots[0].base_position_m.head<2>();
      for (const auto& b : sc.boxes) placed = placed || (b.center_xy_m - base_xy).norm() <= o.reach_radius_m;
    }
    if (!placed)
      throw InputError("<options>", sc.hard ? "hard_max_boxes" : "easy_max_boxes",
                       "cannot place " + std::to_string(want) + " boxes in the cell's box region");
    const int B = static_cast<int>(sc.boxes.size());
    const fs::path scene_dir = fs::path(dir) / sc.dir;
    CreateDirectories(scene_dir / "masks");
    datasets::SaveCell(sc.cell, (scene_dir / "cell.yaml").string());

    // Ground-truth BEV masks.
    const BevGrid& g = summary.grid;
    std::vector<std::uint8_t> instances(static_cast<std::size_t>(g.width_px) * g.height_px, 0);
    for (int b = 0; b < B; ++b) {
      const std::vector<std::uint8_t> m = RasterizeBoxBev(g, sc.boxes[b]);
      std::size_t count = 0;
      for (std::size_t i = 0; i < m.size(); ++i) {
        if (!m[i]) continue;
        ++count;
        instances[i] = static_cast<std::uint8_t>(b + 1);
      }
      sc.mask_pixels.push_back(count);
      WritePgm((scene_dir / "masks" / ("box_" + Fixed(b, 2) + ".pgm")).string(), g.width_px,
               g.height_px, m, "mirrorcal BEV mask of box" + std::to_string(b) + ", see boxes.yaml");
    }
    WritePgm((scene_dir / "bev_instances.pgm").string(), g.width_px, g.height_px, instances,
             "mirrorcal BEV instances: 0 free, i + 1 = box i");
    WriteFileAtomically((scene_dir / "boxes.yaml").string(), BoxesYaml(sc, si, g));

    // Arm-free references for the occlusion test (box i has label BoxLabel(0, i) there).
    datasets::CellConfig free_cell = sc.cell;
    free_cell.robots.clear();
    datasets::SceneState free_state = datasets::SceneState::FromCell(free_cell);
    free_state.boxes = sc.boxes;
    const datasets::Simulator free_sim(free_cell, free_state);
    const datasets::ScanTruth free_coarse = RenderTruth(free_sim, search_dec, o.num_threads);
    const datasets::ScanTruth free_final =
        search_dec == o.decimation ? free_coarse : RenderTruth(free_sim, o.decimation, o.num_threads);

    std::vector<WorldBox> world_boxes;
    for (const auto& b : sc.boxes) world_boxes.push_back(ToWorldBox(b));
    const datasets::BoxesConfig& region = sc.cell.boxes;
    const Vec2 lo = region.region_min_m.array() - 0.1, hi = region.region_max_m.array() + 0.1;
    const datasets::RobotConfig& rc = sc.cell.robots[0];

    for (int fi = 0; fi < o.frames; ++fi) {
      EvalFrame fr;
      fr.dir = sc.dir + "/frame_" + Fixed(fi, 3);
      Rng rng(Key(o.seed, 5, static_cast<std::uint64_t>(si), static_cast<std::uint64_t>(fi)));
      datasets::SceneState state = datasets::SceneState::FromCell(sc.cell);
      state.boxes = sc.boxes;
      datasets::RenderOptions ro;
      ro.decimation = o.decimation;
      ro.noise = o.noise;
      ro.num_threads = o.num_threads;
      const std::uint64_t scan0 = FrameScan0(fi);
      std::optional<datasets::RenderedScan> direct;
      int n_collide = 0, n_region = 0, n_project = 0, n_coarse = 0, n_final = 0;
      for (fr.pose_attempts = 1; fr.pose_attempts <= o.max_pose_attempts; ++fr.pose_attempts) {
        const auto& target = sc.boxes[rng.Int(0, B - 1)];
        const Vec2 d = target.center_xy_m - rc.base_position_m.head<2>();
        std::vector<double> q = DrawJoints(rng, std::atan2(d.y(), d.x()) - rc.base_yaw_rad);
        if (!ArmPoseIsFree(sc.cell, sc.boxes, 0, q, o.clearance_m)) {
          ++n_collide;
          continue;
        }
        const std::vector<Link> links = ArmLinks(sc.cell, 0, q);
        const Vec2 flange = links.back().b.head<2>();
        if ((flange.array() < lo.array()).any() || (flange.array() > hi.array()).any()) {
          ++n_region;
          continue;
        }
        if (!MayOccludeABox(links, world_boxes, C_world)) {
          ++n_project;
          continue;
        }
        state.robots[0].joints_rad = q;
        const datasets::Simulator sim(sc.cell, state);
        if (search_dec != o.decimation) {
          const datasets::ScanTruth coarse = RenderTruth(sim, search_dec, o.num_threads);
          if (MaxOf(HiddenBoxFractions(coarse, free_coarse, R, B)) < o.min_hidden_fraction) {
            ++n_coarse;
            continue;
          }
        }
        datasets::RenderOptions rd = ro;
        rd.scan_index = scan0;
        datasets::RenderedScan scan = sim.Render(0.0, rd);
        fr.hidden_fraction = HiddenBoxFractions(scan.truth, free_final, R, B);
        if (MaxOf(fr.hidden_fraction) < o.min_hidden_fraction) {
          ++n_final;
          continue;
        }
        fr.joints_rad = q;
        direct = std::move(scan);
        break;
      }
      if (!direct)
        throw InputError("<options>", "max_pose_attempts",
                         "no arm pose occluding a box found for " + fr.dir + " in " +
                             std::to_string(o.max_pose_attempts) + " attempts (rejected: " +
                             std::to_string(n_collide) + " collide or leave the limits, " +
                             std::to_string(n_region) + " outside the box region, " +
                             std::to_string(n_project) + " not above a box, " +
                             std::to_string(n_coarse + n_final) + " hide too little)");
      for (int b = 0; b < B; ++b)
        if (fr.hidden_fraction[b] >= o.min_hidden_fraction) fr.occluded_boxes.push_back(b);

      fr.reflection_tilts_rad = AutoReflectionTilts(sc.cell, state, o.reflection_tilts);
      datasets::Capture cap;
      cap.cell_name = sc.cell.name;
      auto add = [&](datasets::RenderedScan r, double stamp) {
        r.scan.timestamp_s = stamp;
        cap.scans.push_back(std::move(r.scan));
        cap.truth.push_back(std::move(r.truth));
      };
      const double t0 = FrameStamp(si, fi);
      add(std::move(*direct), t0);
      for (std::size_t k = 0; k < fr.reflection_tilts_rad.size(); ++k) {
        datasets::RenderedScan r = RenderEvalReflection(sc, fr, si, fi, static_cast<int>(k),
                                                        fr.reflection_tilts_rad[k], o);
        const double stamp = r.scan.timestamp_s;
        add(std::move(r), stamp);
      }
      const datasets::Simulator sim(sc.cell, state);
      datasets::RenderOptions r2 = ro;
      r2.scan_index = scan0 + 15;
      add(sim.RenderSecondSensor(r2), t0);
      for (const auto& s : cap.scans) summary.total_points += s.CountValid();

      const std::string frame_dir = (fs::path(dir) / fr.dir).string();
      datasets::SaveCapture(cap, frame_dir);
      fr.hash = datasets::HashCapture(frame_dir);
      sc.frames.push_back(std::move(fr));
    }
    int attempts = 0;
    for (const auto& f : sc.frames) attempts += f.pose_attempts;
    Log(LogLevel::kInfo, "eval set: " + sc.dir + " (" + (sc.hard ? "hard" : "easy") + ", " +
                             std::to_string(B) + " boxes): " + std::to_string(sc.frames.size()) +
                             " frames, " + std::to_string(attempts) + " candidate poses");
    summary.scenes.push_back(std::move(sc));
  }
  WriteFileAtomically((fs::path(dir) / "eval_set.yaml").string(), IndexYaml(o, summary, true));
  return summary;
}

}  // namespace mirrorcal::datasets
