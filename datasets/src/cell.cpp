#include "mirrorcal/datasets/cell.hpp"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <fstream>
#include <set>
#include <sstream>

#include "hash.hpp"
#include "mirrorcal/datasets/file_io.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/frames.hpp"
#include "mirrorcal/geometry/limits.hpp"

namespace mirrorcal::datasets {

namespace {


// ---------------------------------------------------------------------------------------------
// YAML reading with field paths. A Fields object wraps one mapping: every accessor marks its
// key as used, and Finish() rejects whatever is left (typos must not be silently ignored).

class Fields {
 public:
  Fields(const YAML::Node& node, std::string path, const std::string& source)
      : node_(node), path_(std::move(path)), source_(source) {
    if (!node_.IsMap()) Fail("", "must be a mapping");
    // yaml-cpp keeps both copies of a repeated key and node[key] returns the first: a second
    // value would be silently ignored.
    std::set<std::string> seen;
    for (const auto& kv : node_) {
      const std::string key = kv.first.as<std::string>();
      if (!seen.insert(key).second) Fail(key, "duplicate key");
    }
  }

  std::string Path(const std::string& key) const { return path_.empty() ? key : path_ + "." + key; }
  [[noreturn]] void Fail(const std::string& key, const std::string& msg) const {
    throw InputError(source_, key.empty() ? (path_.empty() ? "<root>" : path_) : Path(key), msg);
  }
  const std::string& source() const { return source_; }

  bool Has(const std::string& key) const { return static_cast<bool>(node_[key]); }

  YAML::Node Get(const std::string& key) {
    used_.insert(key);
    const YAML::Node n = node_[key];
    if (!n || n.IsNull()) Fail(key, "missing required key");
    return n;
  }

  double Number(const std::string& key) { return ToNumber(Get(key), Path(key)); }
  double Number(const std::string& key, double fallback) {
    return Has(key) ? Number(key) : (used_.insert(key), fallback);
  }
  double NonNegative(const std::string& key) {
    const double v = Number(key);
    if (v < 0.0) Fail(key, "must not be negative");
    return v;
  }
  double Positive(const std::string& key) {
    const double v = Number(key);
    if (!(v > 0.0)) Fail(key, "must be positive");
    return v;
  }
  std::uint64_t Seed(const std::string& key) {
    return Scalar<std::uint64_t>(key, "must be a non-negative integer");
  }
  int Int(const std::string& key) { return Scalar<int>(key, "must be an integer"); }
  bool Bool(const std::string& key) { return Scalar<bool>(key, "must be true or false"); }
  bool Bool(const std::string& key, bool fallback) {
    return Has(key) ? Bool(key) : (used_.insert(key), fallback);
  }
  std::string String(const std::string& key) {
    const YAML::Node n = Get(key);
    if (!n.IsScalar()) Fail(key, "must be a string");
    return n.as<std::string>();
  }
  std::string String(const std::string& key, const std::string& fallback) {
    return Has(key) ? String(key) : (used_.insert(key), fallback);
  }
  Eigen::VectorXd Vector(const std::string& key, int size) {
    const YAML::Node n = Get(key);
    if (!n.IsSequence() || static_cast<int>(n.size()) != size)
      Fail(key, "must be a list of " + std::to_string(size) + " numbers");
    Eigen::VectorXd v(size);
    for (int i = 0; i < size; ++i) v[i] = ToNumber(n[i], Path(key) + "[" + std::to_string(i) + "]");
    return v;
  }
  Vec3 Vector3(const std::string& key) { return Vector(key, 3); }
  Vec2 Vector2(const std::string& key) { return Vector(key, 2); }

  void Finish() const {
    for (const auto& kv : node_) {
      const std::string key = kv.first.as<std::string>();
      if (!used_.count(key)) Fail(key, "unknown key");
    }
  }

 private:
  // The key's value as T (yaml-cpp's conversion), else `what`.
  template <class T>
  T Scalar(const std::string& key, const char* what) {
    const YAML::Node n = Get(key);
    try {
      return n.as<T>();
    } catch (const YAML::Exception&) {
      Fail(key, what);
    }
  }
  double ToNumber(const YAML::Node& n, const std::string& field) const {
    if (!n.IsScalar()) throw InputError(source_, field, "must be a number");
    double v = 0.0;
    try {
      v = n.as<double>();
    } catch (const YAML::Exception&) {
      throw InputError(source_, field, "must be a number, got '" + n.as<std::string>() + "'");
    }
    if (!std::isfinite(v)) throw InputError(source_, field, "must be finite");
    return v;
  }

  YAML::Node node_;
  std::string path_;
  std::string source_;
  std::set<std::string> used_;
};

std::string Indexed(const std::string& name, std::size_t i) {
  return name + "[" + std::to_string(i) + "]";
}

// Range checks shared by the parser and ValidateCell (which sees in-memory configs too).
void Require(bool ok, const std::string& source, const std::string& field, const std::string& msg) {
  if (!ok) throw InputError(source, field, msg);
}

// The simulator's per-sensor keys (noise, dropouts, seed). Each is optional; absent, the
// SensorConfig default stays. They are read from `sensor:` (the older layout, still accepted)
// or from `simulation:` (main sensor); `*present` collects the keys found.
void ParseSensorSimulationKeys(Fields& f, SensorConfig* s, std::set<std::string>* present) {
  if (f.Has("noise_model")) {
    present->insert("noise_model");
    const std::string model = f.String("noise_model");
    if (model == "quadratic")
      s->noise_model = NoiseModel::kQuadratic;
    else if (model == "linear")
      s->noise_model = NoiseModel::kLinear;
    else
      f.Fail("noise_model", "must be 'quadratic' or 'linear', got '" + model + "'");
  }
  if (f.Has("sigma_2m_mm")) {
    present->insert("sigma_2m_mm");
    s->sigma_2m_m = f.NonNegative("sigma_2m_mm") * 1e-3;
    if (!(s->sigma_2m_m < 0.1)) f.Fail("sigma_2m_mm", "must be in [0, 100) mm");
  }
  if (f.Has("min_grazing_deg")) {
    present->insert("min_grazing_deg");
    s->min_grazing_rad = f.NonNegative("min_grazing_deg") * kDegToRad;
    if (!(s->min_grazing_rad < M_PI / 2)) f.Fail("min_grazing_deg", "must be in [0, 90) degrees");
  }
  if (f.Has("seed")) {
    present->insert("seed");
    s->seed = f.Seed("seed");
  }
}

Mat3 RotationRpy(const Vec3& rpy_rad);

// sensor.mounting: T_world_base from position_m and exactly one of rpy_deg / rotation.
Mat4 ParseMounting(Fields& f) {
  const Vec3 t = f.Vector3("position_m");
  const bool rpy = f.Has("rpy_deg"), rows = f.Has("rotation");
  if (rpy == rows) f.Fail(rpy ? "rotation" : "rpy_deg", "give exactly one of rpy_deg and rotation");
  Mat3 R;
  if (rpy) {
    R = RotationRpy(f.Vector3("rpy_deg") * kDegToRad);
  } else {
    const YAML::Node n = f.Get("rotation");
    if (!n.IsSequence() || n.size() != 3) f.Fail("rotation", "must be 3 rows of 3 numbers");
    for (int i = 0; i < 3; ++i) {
      const std::string row = f.Path("rotation") + "[" + std::to_string(i) + "]";
      if (!n[i].IsSequence() || n[i].size() != 3)
        throw InputError(f.source(), row, "must be a list of 3 numbers");
      for (int j = 0; j < 3; ++j) {
        const std::string field = row + "[" + std::to_string(j) + "]";
        double v = 0.0;
        try {
          v = n[i][j].as<double>();
        } catch (const YAML::Exception&) {
          throw InputError(f.source(), field, "must be a number");
        }
        if (!std::isfinite(v)) throw InputError(f.source(), field, "must be finite");
        R(i, j) = v;
      }
    }
    // Typed matrices carry 3 or 4 decimals: accept them within 1e-3 and use the nearest
    // rotation (polar decomposition by SVD), so that T_world_base is exactly rigid.
    if ((R.transpose() * R - Mat3::Identity()).norm() > 1e-3 || R.determinant() <= 0.0)
      f.Fail("rotation", "must be a rotation matrix (orthonormal rows within 1e-3, det +1)");
    // (A rotation to rounding, as CellToYaml writes, is kept as it is: exact round trip.)
    if ((R.transpose() * R - Mat3::Identity()).norm() > 1e-12) {
      const Eigen::JacobiSVD<Mat3> svd(R, Eigen::ComputeFullU | Eigen::ComputeFullV);
      R = svd.matrixU() * svd.matrixV().transpose();
    }
  }
  f.Finish();
  return MakeTransform(R, t);
}

// `present` (may be null) collects the simulator keys found (ParseSensorSimulationKeys).
SensorConfig ParseSensor(Fields& f, bool main_sensor, std::set<std::string>* present,
                         std::optional<Mat4>* mounting) {
  SensorConfig s;
  s.id = f.String("id");
  {
    const YAML::Node n = f.Get("resolution_px");
    if (!n.IsSequence() || n.size() != 2) f.Fail("resolution_px", "must be [width, height]");
    try {
      s.width_px = n[0].as<int>();
      s.height_px = n[1].as<int>();
    } catch (const YAML::Exception&) {
      f.Fail("resolution_px", "must be two integers");
    }
    if (s.width_px < 1 || s.height_px < 1) f.Fail("resolution_px", "must be positive");
  }
  const Vec2 fov = f.Vector2("fov_deg") * kDegToRad;
  s.hfov_rad = fov.x();
  s.vfov_rad = fov.y();
  if (main_sensor) {
    if (f.Has("mounting")) {
      Fields m(f.Get("mounting"), f.Path("mounting"), f.source());
      *mounting = ParseMounting(m);
      const double z = (**mounting)(2, 3);
      if (!(z > 0.0))
        throw InputError(f.source(), f.Path("mounting.position_m[2]"),
                         "the optical centre must be above the floor (z_W > 0)");
      if (f.Has("height_m") && std::abs(f.Number("height_m") - z) > 1e-6)
        f.Fail("height_m", "must equal mounting.position_m[2] (or leave height_m out)");
      s.height_m = z;
    } else {
      s.height_m = f.Positive("height_m");
    }
  }
  const Vec2 range = f.Vector2("range_m");
  s.min_range_m = range.x();
  s.max_range_m = range.y();
  if (f.Has("range_noise_exponent")) {
    s.range_noise_exponent = f.NonNegative("range_noise_exponent");
    if (!(*s.range_noise_exponent <= 4.0))
      f.Fail("range_noise_exponent", "must be in [0, 4] (sigma ~ L^p: 2 quadratic, 1 linear)");
  }
  std::set<std::string> found;
  ParseSensorSimulationKeys(f, &s, &found);
  if (present) *present = found;
  return s;
}

MirrorDisplacement ParseDisplacement(Fields& f) {
  MirrorDisplacement d;
  d.rot_horizontal_rad = f.Number("rot_horizontal_deg") * kDegToRad;
  d.rot_vertical_rad = f.Number("rot_vertical_deg") * kDegToRad;
  d.translation_m = f.Vector3("translation_mm") * 1e-3;
  f.Finish();
  return d;
}

// mirrors[i].glass: the datasheet's glass (thickness required, indices default 1.5, the
// thickness tolerance EN 572-2's when absent: geometry::MirrorGlass::ThicknessTolerance).
geometry::MirrorGlass ParseMirrorGlass(Fields& f) {
  geometry::MirrorGlass g;
  g.thickness_m = f.Number("thickness_mm") * 1e-3;
  g.refractive_index = f.Number("refractive_index", g.refractive_index);
  g.group_index = f.Number("group_index", g.group_index);
  if (f.Has("thickness_tolerance_mm"))
    g.thickness_tolerance_m = f.Number("thickness_tolerance_mm") * 1e-3;
  f.Finish();
  return g;
}

MirrorConfig ParseMirror(Fields& f) {
  MirrorConfig m;
  m.id = f.String("id");
  m.center_m = f.Vector3("center_m");
  m.normal = f.Vector3("normal");
  m.width_axis = f.Vector3("width_axis");
  const Vec2 size = f.Vector2("size_m");
  m.width_m = size.x();
  m.height_m = size.y();
  m.reflectance = f.Number("reflectance", m.reflectance);  // simulator only: optional
  if (f.Has("displacement")) {
    Fields d(f.Get("displacement"), f.Path("displacement"), f.source());
    m.displacement = ParseDisplacement(d);
  }
  if (f.Has("glass")) {
    Fields g(f.Get("glass"), f.Path("glass"), f.source());
    m.glass = ParseMirrorGlass(g);
  }
  f.Finish();
  return m;
}

RobotConfig ParseRobot(Fields& f) {
  RobotConfig r;
  r.id = f.String("id");
  r.base_position_m = f.Vector3("base_position_m");
  r.base_yaw_rad = f.Number("base_yaw_deg") * kDegToRad;
  const Eigen::VectorXd q = f.Vector("joints_deg", kRobotJoints) * kDegToRad;
  for (int k = 0; k < kRobotJoints; ++k) r.joints_rad[k] = q[k];
  if (f.Has("link_radii_m")) {
    const Eigen::VectorXd rad = f.Vector("link_radii_m", kRobotJoints);
    for (int k = 0; k < kRobotJoints; ++k) r.link_radii_m[k] = rad[k];
  }
  if (f.Has("base_box_size_m")) r.base_box_size_m = f.Vector3("base_box_size_m");
  f.Finish();
  return r;
}

BoxesConfig ParseBoxes(Fields& f) {
  BoxesConfig b;
  b.count = f.Int("count");
  b.size_min_m = f.Vector3("size_min_m");
  b.size_max_m = f.Vector3("size_max_m");
  b.region_min_m = f.Vector2("region_min_m");
  b.region_max_m = f.Vector2("region_max_m");
  b.min_gap_m = f.Number("min_gap_m");
  b.seed = f.Seed("seed");
  f.Finish();
  return b;
}

// The numeric keys of the `simulation` block, in file order: sub-block, key, the factor from the
// file's unit to SI and back, and the field. One table for the parser and the emitter.
struct SimulationKey {
  const char* block;
  const char* key;
  double to_si, from_si;
  double* field;
};
std::vector<SimulationKey> SimulationKeys(SimulationConfig& c) {
  return {
      {"grazing_returns", "floor_deg", kDegToRad, kRadToDeg, &c.grazing_returns.floor_rad},
      {"grazing_returns", "max_noise_factor", 1.0, 1.0, &c.grazing_returns.max_noise_factor},
      {"mixed_pixels", "probability", 1.0, 1.0, &c.mixed_pixels.probability},
      {"mixed_pixels", "jump_mm", 1e-3, 1e3, &c.mixed_pixels.jump_m},
      {"range_error", "scale_percent", 1e-2, 1e2, &c.range_error.scale},
      {"range_error", "bias_mm", 1e-3, 1e3, &c.range_error.bias_m},
      {"mirror_glass", "thickness_mm", 1e-3, 1e3, &c.mirror_glass.thickness_m},
      {"mirror_glass", "refractive_index", 1.0, 1.0, &c.mirror_glass.refractive_index},
      {"mirror_glass", "group_index", 1.0, 1.0, &c.mirror_glass.group_index},
      {"mirror_bow", "sagitta_height_mm", 1e-3, 1e3, &c.mirror_bow.sagitta_height_m},
      {"mirror_bow", "sagitta_width_mm", 1e-3, 1e3, &c.mirror_bow.sagitta_width_m},
  };
}
constexpr const char* kSimulationBlocks[] = {"grazing_returns", "mixed_pixels", "range_error",
                                             "mirror_glass", "mirror_bow"};

// Every sub-block and every key optional, defaults from the struct, except
// grazing_returns.enabled (a block that sets a floor but forgets to switch it on would otherwise
// be silently ideal).
// The main sensor's simulator keys (seed, noise_model, sigma_2m_mm, min_grazing_deg) may sit at
// the top of the block; they go to *sensor, and a key also given under `sensor:` (the older
// layout) is refused, as one of the two values would be silently dropped.
SimulationConfig ParseSimulation(Fields& f, SensorConfig* sensor,
                                 const std::set<std::string>& in_sensor) {
  std::set<std::string> here;
  ParseSensorSimulationKeys(f, sensor, &here);
  for (const std::string& k : here)
    if (in_sensor.count(k))
      f.Fail(k, "given twice: also as sensor." + k +
                    " (the older layout); keep only simulation." + k);
  SimulationConfig c;
  const std::vector<SimulationKey> keys = SimulationKeys(c);
  for (const char* block : kSimulationBlocks) {
    if (!f.Has(block)) continue;
    Fields g(f.Get(block), f.Path(block), f.source());
    if (std::string(block) == "grazing_returns") c.grazing_returns.enabled = g.Bool("enabled");
    for (const SimulationKey& k : keys)
      if (std::string(k.block) == block && g.Has(k.key)) *k.field = g.Number(k.key) * k.to_si;
    g.Finish();
  }
  c.unorganised = f.Bool("unorganised", c.unorganised);
  f.Finish();
  return c;
}

Mat3 RotationRpy(const Vec3& rpy_rad) {
  // Fixed-axis roll (x), pitch (y), yaw (z): R = Rz(yaw) Ry(pitch) Rx(roll).
  return (Eigen::AngleAxisd(rpy_rad.z(), Vec3::UnitZ()) *
          Eigen::AngleAxisd(rpy_rad.y(), Vec3::UnitY()) *
          Eigen::AngleAxisd(rpy_rad.x(), Vec3::UnitX()))
      .toRotationMatrix();
}

Vec3 RpyFromRotation(const Mat3& R) {
  // Inverse of RotationRpy (ZYX Euler angles), pitch in [-pi/2, pi/2].
  const double pitch = std::asin(std::clamp(-R(2, 0), -1.0, 1.0));
  const double roll = std::atan2(R(2, 1), R(2, 2));
  const double yaw = std::atan2(R(1, 0), R(0, 0));
  return Vec3(roll, pitch, yaw);
}

void ValidateSensor(const SensorConfig& s, const std::string& src, const std::string& p,
                    bool with_height) {
  Require(!s.id.empty(), src, p + ".id", "must not be empty");
  Require(s.width_px >= 1 && s.height_px >= 1, src, p + ".resolution_px", "must be positive");
  Require(static_cast<std::int64_t>(s.width_px) * s.height_px <= kMaxSensorPixels, src,
          p + ".resolution_px",
          "width * height must be at most " + std::to_string(kMaxSensorPixels) +
              " pixels (a rendered scan takes 31 bytes per pixel)");
  Require(std::isfinite(s.hfov_rad) && s.hfov_rad > 0.0 && s.hfov_rad < M_PI &&
              std::isfinite(s.vfov_rad) && s.vfov_rad > 0.0 && s.vfov_rad < M_PI,
          src, p + ".fov_deg", "must be in (0, 180) degrees");
  if (with_height)
    Require(std::isfinite(s.height_m) && s.height_m > 0.0, src, p + ".height_m",
            "must be positive");
  Require(std::isfinite(s.min_range_m) && std::isfinite(s.max_range_m) && s.min_range_m >= 0.0 &&
              s.min_range_m < s.max_range_m,
          src, p + ".range_m", "need 0 <= min < max");
  Require(std::isfinite(s.sigma_2m_m) && s.sigma_2m_m >= 0.0 && s.sigma_2m_m < 0.1, src,
          p + ".sigma_2m_mm", "must be in [0, 100) mm");
  if (s.range_noise_exponent)
    Require(std::isfinite(*s.range_noise_exponent) && *s.range_noise_exponent >= 0.0 &&
                *s.range_noise_exponent <= 4.0,
            src, p + ".range_noise_exponent", "must be in [0, 4]");
  Require(
      std::isfinite(s.min_grazing_rad) && s.min_grazing_rad >= 0.0 && s.min_grazing_rad < M_PI / 2,
      src, p + ".min_grazing_deg", "must be in [0, 90) degrees");
}

bool IsUnit(const Vec3& v) { return v.allFinite() && std::abs(v.norm() - 1.0) < 1e-6; }

}  // namespace

// ---------------------------------------------------------------------------------------------

double SensorConfig::fx() const { return 0.5 * width_px / std::tan(0.5 * hfov_rad); }
double SensorConfig::fy() const { return 0.5 * height_px / std::tan(0.5 * vfov_rad); }

double SensorConfig::Sigma(double range_m) const {
  const double x = range_m / 2.0;
  return noise_model == NoiseModel::kQuadratic ? sigma_2m_m * x * x : sigma_2m_m * x;
}

double SensorConfig::RangeNoiseExponent() const {
  if (range_noise_exponent) return *range_noise_exponent;
  return noise_model == NoiseModel::kQuadratic ? 2.0 : 1.0;
}

geometry::TiltUnitModel TiltConfig::Nominal() const {
  geometry::TiltUnitModel m = geometry::TiltUnitModel::Paper(r_m);
  m.resolution_rad = resolution_rad;
  m.min_angle_rad = min_angle_rad;
  m.max_angle_rad = max_angle_rad;
  return m;
}

geometry::TiltUnitModel TiltConfig::True() const {
  geometry::TiltUnitModel m = Nominal();
  m.zero_offset_rad = zero_offset_rad;
  // Only touched when set, so that the ideal unit stays bit for bit Nominal()'s.
  if (true_radius_offset_m != 0.0) m.axis_point = Vec3(0.0, 0.0, -(r_m + true_radius_offset_m));
  if (true_axis_about_x_rad != 0.0 || true_axis_about_z_rad != 0.0) {
    m.axis_direction = (Eigen::AngleAxisd(true_axis_about_z_rad, Vec3::UnitZ()) *
                        Eigen::AngleAxisd(true_axis_about_x_rad, Vec3::UnitX())) *
                       (-Vec3::UnitY());
  }
  return m;
}

bool SimulationConfig::IsDefault() const {
  SimulationConfig self = *this, ideal;
  const std::vector<SimulationKey> a = SimulationKeys(self), b = SimulationKeys(ideal);
  for (std::size_t i = 0; i < a.size(); ++i)
    if (*a[i].field != *b[i].field) return false;
  return grazing_returns.enabled == ideal.grazing_returns.enabled &&
         unorganised == ideal.unorganised;
}

std::string SimulationConfig::Validate() const {
  auto in = [](double v, double lo, double hi) { return std::isfinite(v) && v >= lo && v <= hi; };
  const auto& g = grazing_returns;
  if (!in(g.floor_rad, 0.0, M_PI / 2) || g.floor_rad == M_PI / 2)
    return "grazing_returns.floor_deg: must be in [0, 90) degrees";
  if (!in(g.max_noise_factor, 1.0, 1000.0))
    return "grazing_returns.max_noise_factor: must be in [1, 1000]";
  if (!in(mixed_pixels.probability, 0.0, 1.0)) return "mixed_pixels.probability: must be in [0, 1]";
  if (!in(mixed_pixels.jump_m, 0.0, 10.0) || mixed_pixels.jump_m == 0.0)
    return "mixed_pixels.jump_mm: must be in (0, 10000] mm";
  if (!in(range_error.scale, -0.1, 0.1)) return "range_error.scale_percent: must be within +-10 %";
  if (!in(range_error.bias_m, -0.1, 0.1)) return "range_error.bias_mm: must be within +-100 mm";
  if (std::string e = NestedError("mirror_glass", mirror_glass.Validate()); !e.empty()) return e;
  if (!in(mirror_bow.sagitta_height_m, -0.02, 0.02))
    return "mirror_bow.sagitta_height_mm: must be within +-20 mm";
  if (!in(mirror_bow.sagitta_width_m, -0.02, 0.02))
    return "mirror_bow.sagitta_width_mm: must be within +-20 mm";
  return "";
}

Mat4 CellConfig::T_world_base() const {
  return mounting_T_world_base ? *mounting_T_world_base
                               : geometry::DefaultWorldFromBase(sensor.height_m);
}

double CellConfig::HeightAboveFloor(const Vec3& X) const {
  if (!mounting_T_world_base) return sensor.height_m - X.z();  // the straight-down mount
  const Mat4& T = *mounting_T_world_base;
  // z_W = row 2 of T_world_base applied to X.
  return T(2, 0) * X.x() + T(2, 1) * X.y() + T(2, 2) * X.z() + T(2, 3);
}

double CellConfig::DefaultHeightThreshold() const {
  double tallest = 0.0;
  if (boxes.count > 0) tallest = boxes.size_max_m.z();
  for (const RobotConfig& r : robots) tallest = std::max(tallest, r.base_box_size_m.z());
  return tallest + kHeightThresholdMarginM;
}

double CellConfig::HeightThreshold() const {
  return height_threshold_m ? *height_threshold_m : DefaultHeightThreshold();
}

geometry::Plane CellConfig::FloorPlane() const {
  if (!mounting_T_world_base) return geometry::Plane{Vec3(0.0, 0.0, -1.0), sensor.height_m};
  // z_W(X) = r_2 . X + t_z with r_2 the third row of R_world_base (a unit vector): the floor
  // z_W = 0 is the plane n = r_2, d = t_z > 0 (the optical centre, on the + side).
  const Mat4& T = *mounting_T_world_base;
  return geometry::Plane{Vec3(T(2, 0), T(2, 1), T(2, 2)), T(2, 3)};
}

// COBOTTA kinematics. The brief listed the joint offsets as 0 / 0.180 / 0.165 /
// (-0.012, 0.020, -0.345) / (0, -0.020, 0.5225) / (0, -0.0445, 0.042) m. The public COBOTTA
// model (denso_robot_descriptions / the WRS CobottaArm definition) has joint 4 at
// (-0.012, 0.020, 0.088) and joint 5 at (0, -0.020, 0.0895) from their parents. The literal
// z values -0.345 and 0.5225 sum to 0.1775 = 0.088 + 0.0895, i.e. they describe the same
// total forearm length split at the wrong place, and a joint 4 0.345 m *below* joint 3 is not
// the arm (its reach would put the wrist under the floor). We implement the URDF values; the
// axes (z, y, y, z, y, z) and limits (+-150, -60..100, 18..140, +-170, -95..135, +-170 deg)
// are as given, and agree with the URDF.
const std::array<JointSpec, kRobotJoints>& CobottaJoints() {
  static const std::array<JointSpec, kRobotJoints> kJoints = {{
      {Vec3(0.0, 0.0, 0.0), Vec3::UnitZ(), -150.0 * kDegToRad, 150.0 * kDegToRad},
      {Vec3(0.0, 0.0, 0.180), Vec3::UnitY(), -60.0 * kDegToRad, 100.0 * kDegToRad},
      {Vec3(0.0, 0.0, 0.165), Vec3::UnitY(), 18.0 * kDegToRad, 140.0 * kDegToRad},
      {Vec3(-0.012, 0.020, 0.088), Vec3::UnitZ(), -170.0 * kDegToRad, 170.0 * kDegToRad},
      {Vec3(0.0, -0.020, 0.0895), Vec3::UnitY(), -95.0 * kDegToRad, 135.0 * kDegToRad},
      {Vec3(0.0, -0.0445, 0.042), Vec3::UnitZ(), -170.0 * kDegToRad, 170.0 * kDegToRad},
  }};
  return kJoints;
}

// Flange plate plus a short tool stub beyond joint 6 (not part of the URDF joint list).
Vec3 CobottaFlangeOffset() { return Vec3(0.0, 0.0, 0.05); }

RobotFrames ForwardKinematics(const RobotConfig& robot, const std::vector<double>& q,
                              const Mat4& T_base_world) {
  MIRRORCAL_CHECK(q.size() == static_cast<std::size_t>(kRobotJoints),
                  "ForwardKinematics needs 6 joint angles, got " << q.size());
  RobotFrames out;
  Mat4 T = MakeTransform(Eigen::AngleAxisd(robot.base_yaw_rad, Vec3::UnitZ()).toRotationMatrix(),
                         robot.base_position_m);
  out.T_world_link.push_back(T);
  const auto& joints = CobottaJoints();
  for (int k = 0; k < kRobotJoints; ++k) {
    T = T * MakeTransform(Eigen::AngleAxisd(q[k], joints[k].axis).toRotationMatrix(),
                          joints[k].offset_m);
    out.T_world_link.push_back(T);
  }
  out.T_world_link.push_back(T * MakeTransform(Mat3::Identity(), CobottaFlangeOffset()));
  for (const Mat4& Tw : out.T_world_link) out.T_base_link.push_back(T_base_world * Tw);
  return out;
}

std::string JointsWithinLimits(const std::vector<double>& q) {
  if (q.size() != static_cast<std::size_t>(kRobotJoints)) return "joints: need 6 angles";
  const auto& joints = CobottaJoints();
  for (int k = 0; k < kRobotJoints; ++k) {
    if (!std::isfinite(q[k]) || q[k] < joints[k].min_rad - 1e-12 ||
        q[k] > joints[k].max_rad + 1e-12) {
      std::ostringstream os;
      os << "joints[" << k << "]: " << q[k] * kRadToDeg << " deg outside [" << joints[k].min_rad * kRadToDeg
         << ", " << joints[k].max_rad * kRadToDeg << "] deg";
      return os.str();
    }
  }
  return {};
}

double LinkFloorClearance(const RobotConfig& robot, const std::vector<double>& joints_rad) {
  // W is the frame the clearance is measured in: any T_base_world gives the same T_world_link.
  const RobotFrames f = ForwardKinematics(robot, joints_rad, Mat4::Identity());
  double clearance = std::numeric_limits<double>::infinity();
  // Frames: 0 base, 1..6 joints, 7 flange; link k (radius link_radii_m[k-1]) spans k and k+1.
  for (int k = 2; k <= kRobotJoints; ++k) {
    const double z = std::min(f.T_world_link[k](2, 3), f.T_world_link[k + 1](2, 3));
    clearance = std::min(clearance, z - robot.link_radii_m[k - 1]);
  }
  return clearance;
}

geometry::MirrorRectangle DisplacedMirror(const MirrorConfig& m, const MirrorDisplacement& d) {
  geometry::MirrorRectangle rect;
  rect.center = m.center_m;
  rect.normal = m.normal.normalized();
  // Gram-Schmidt so that u is exactly in-plane even for slightly inconsistent input.
  rect.u = (m.width_axis - m.width_axis.dot(rect.normal) * rect.normal).normalized();
  rect.half_width = 0.5 * m.width_m;
  rect.half_height = 0.5 * m.height_m;
  const Vec3 v = rect.v();
  const Mat3 R =
      (Eigen::AngleAxisd(d.rot_vertical_rad, v) * Eigen::AngleAxisd(d.rot_horizontal_rad, rect.u))
          .toRotationMatrix();
  rect.normal = R * rect.normal;
  rect.u = R * rect.u;
  rect.center += d.translation_m;
  return rect;
}

geometry::MirrorRectangle NominalMirror(const CellConfig& cell, int index) {
  MIRRORCAL_CHECK(index >= 0 && index < static_cast<int>(cell.mirrors.size()),
                  "mirror index " << index << " out of range");
  return DisplacedMirror(cell.mirrors[index], MirrorDisplacement{});
}

geometry::MirrorRectangle TrueMirror(const CellConfig& cell, int index) {
  MIRRORCAL_CHECK(index >= 0 && index < static_cast<int>(cell.mirrors.size()),
                  "mirror index " << index << " out of range");
  return DisplacedMirror(cell.mirrors[index], cell.mirrors[index].displacement);
}

std::vector<BoxPlacement> PlaceBoxes(const CellConfig& cell) {
  const BoxesConfig& b = cell.boxes;
  std::vector<BoxPlacement> boxes;
  // Footprints are kept apart by their circumscribed circles (conservative, simple).
  struct Disc {
    Vec2 c;
    double r;
  };
  std::vector<Disc> taken;
  for (const RobotConfig& r : cell.robots)
    taken.push_back({r.base_position_m.head<2>(), 0.5 * r.base_box_size_m.head<2>().norm()});
  std::uint64_t counter = 0;
  const std::uint64_t key = internal::Mix64(b.seed ^ 0xb0c5b0c5ULL);
  auto uniform = [&](double lo, double hi) {
    return lo + (hi - lo) * internal::UniformAt(key, counter++);
  };
  const int kAttemptsPerBox = 200;
  for (int i = 0; i < b.count; ++i) {
    for (int attempt = 0; attempt < kAttemptsPerBox; ++attempt) {
      BoxPlacement p;
      for (int a = 0; a < 3; ++a) p.size_m[a] = uniform(b.size_min_m[a], b.size_max_m[a]);
      p.yaw_rad = uniform(-M_PI, M_PI);
      const double rad = 0.5 * p.size_m.head<2>().norm();
      p.center_xy_m = Vec2(uniform(b.region_min_m.x(), b.region_max_m.x()),
                           uniform(b.region_min_m.y(), b.region_max_m.y()));
      bool free = true;
      for (const Disc& d : taken)
        free = free && (p.center_xy_m - d.c).norm() >= d.r + rad + b.min_gap_m;
      if (!free) continue;
      taken.push_back({p.center_xy_m, rad});
      boxes.push_back(p);
      break;
    }
  }
  return boxes;
}

// ---------------------------------------------------------------------------------------------

void ValidateCell(const CellConfig& c, const std::string& src) {
  Require(!c.name.empty(), src, "name", "must not be empty");
  ValidateSensor(c.sensor, src, "sensor", true);
  if (c.mounting_T_world_base) {
    const Mat4& T = *c.mounting_T_world_base;
    const Mat3 R = T.topLeftCorner<3, 3>();
    Require(T.allFinite() && (R.transpose() * R - Mat3::Identity()).norm() < 1e-9 &&
                R.determinant() > 0.0 && T.row(3) == Eigen::RowVector4d(0.0, 0.0, 0.0, 1.0),
            src, "sensor.mounting", "must be a rigid motion (rotation and translation)");
    Require(T(2, 3) > 0.0, src, "sensor.mounting.position_m",
            "the optical centre must be above the floor (z_W > 0)");
    Require(std::abs(c.sensor.height_m - T(2, 3)) <= 1e-6, src, "sensor.height_m",
            "must equal sensor.mounting.position_m[2]");
  }
  const TiltConfig& t = c.tilt;
  Require(std::isfinite(t.r_m) && t.r_m >= 0.0 && t.r_m < 1.0, src, "tilt.r_m",
          "must be in [0, 1) m");
  Require(std::isfinite(t.min_angle_rad) && std::isfinite(t.max_angle_rad) &&
              t.min_angle_rad < t.max_angle_rad && t.min_angle_rad >= -M_PI &&
              t.max_angle_rad <= M_PI,
          src, "tilt.tilt_limits_deg", "need -180 <= min < max <= 180");
  Require(std::isfinite(t.resolution_rad) && t.resolution_rad >= 0.0 && t.resolution_rad <= 0.1,
          src, "tilt.resolution_deg", "must be in [0, 5.7] degrees");
  Require(std::isfinite(t.zero_offset_rad) && std::abs(t.zero_offset_rad) <= 0.5, src,
          "tilt.encoder_zero_offset_deg", "must be within +-28 degrees");
  Require(std::isfinite(t.true_radius_offset_m) && std::abs(t.true_radius_offset_m) <= 0.1 &&
              t.r_m + t.true_radius_offset_m >= 0.0,
          src, "tilt.true_radius_offset_mm", "must be within +-100 mm and keep r_m + offset >= 0");
  Require(std::isfinite(t.true_axis_about_x_rad) && std::abs(t.true_axis_about_x_rad) <= 0.1, src,
          "tilt.true_axis_about_x_deg", "must be within +-5.7 degrees");
  Require(std::isfinite(t.true_axis_about_z_rad) && std::abs(t.true_axis_about_z_rad) <= 0.1, src,
          "tilt.true_axis_about_z_deg", "must be within +-5.7 degrees");
  Require(!c.mirrors.empty(), src, "mirrors", "need at least one mirror");
  std::set<std::string> ids;
  for (std::size_t i = 0; i < c.mirrors.size(); ++i) {
    const MirrorConfig& m = c.mirrors[i];
    const std::string p = Indexed("mirrors", i);
    Require(!m.id.empty() && ids.insert(m.id).second, src, p + ".id", "must be unique, non-empty");
    Require(m.center_m.allFinite(), src, p + ".center_m", "must be finite");
    Require(IsUnit(m.normal), src, p + ".normal", "must be a unit vector");
    Require(IsUnit(m.width_axis) && std::abs(m.width_axis.dot(m.normal)) < 1e-6, src,
            p + ".width_axis", "must be a unit vector normal to 'normal'");
    Require(std::isfinite(m.width_m) && std::isfinite(m.height_m) && m.width_m > 0.0 &&
                m.height_m > 0.0,
            src, p + ".size_m", "width and height must be positive");
    Require(std::isfinite(m.reflectance) && m.reflectance > 0.0 && m.reflectance <= 1.0, src,
            p + ".reflectance", "must be in (0, 1]");
    Require(m.normal.dot(-m.center_m) > 0.0, src, p + ".normal",
            "must face the sensor (the base-frame origin on the reflecting side)");
    const MirrorDisplacement& d = m.displacement;
    Require(std::isfinite(d.rot_horizontal_rad) && std::abs(d.rot_horizontal_rad) < M_PI / 4, src,
            p + ".displacement.rot_horizontal_deg", "must be within +-45 degrees");
    Require(std::isfinite(d.rot_vertical_rad) && std::abs(d.rot_vertical_rad) < M_PI / 4, src,
            p + ".displacement.rot_vertical_deg", "must be within +-45 degrees");
    Require(d.translation_m.allFinite() && d.translation_m.norm() < 1.0, src,
            p + ".displacement.translation_mm", "must be finite and below 1000 mm");
    if (m.glass) ThrowIfInvalid(NestedError(p + ".glass", m.glass->Validate()), src);
  }
  ids.clear();
  for (std::size_t i = 0; i < c.robots.size(); ++i) {
    const RobotConfig& r = c.robots[i];
    const std::string p = Indexed("robots", i);
    Require(!r.id.empty() && ids.insert(r.id).second, src, p + ".id", "must be unique, non-empty");
    Require(r.base_position_m.allFinite(), src, p + ".base_position_m", "must be finite");
    Require(std::isfinite(r.base_yaw_rad), src, p + ".base_yaw_deg", "must be finite");
    const std::string lim = JointsWithinLimits({r.joints_rad.begin(), r.joints_rad.end()});
    Require(lim.empty(), src, p + ".joints_deg", lim);
    for (int k = 0; k < kRobotJoints; ++k)
      Require(
          std::isfinite(r.link_radii_m[k]) && r.link_radii_m[k] > 0.0 && r.link_radii_m[k] < 0.5,
          src, p + ".link_radii_m[" + std::to_string(k) + "]", "must be in (0, 0.5) m");
    Require(r.base_box_size_m.allFinite() && (r.base_box_size_m.array() > 0.0).all(), src,
            p + ".base_box_size_m", "must be positive");
  }
  const BoxesConfig& b = c.boxes;
  Require(b.count >= 0 && b.count <= 1000, src, "boxes.count", "must be in [0, 1000]");
  Require(b.size_min_m.allFinite() && (b.size_min_m.array() > 0.0).all(), src, "boxes.size_min_m",
          "must be positive");
  Require(b.size_max_m.allFinite() && (b.size_max_m.array() >= b.size_min_m.array()).all(), src,
          "boxes.size_max_m", "must be >= size_min_m");
  Require(b.region_min_m.allFinite(), src, "boxes.region_min_m", "must be finite");
  Require(b.region_max_m.allFinite() && (b.region_max_m.array() > b.region_min_m.array()).all(),
          src, "boxes.region_max_m", "must be > region_min_m");
  Require(std::isfinite(b.min_gap_m) && b.min_gap_m >= 0.0, src, "boxes.min_gap_m",
          "must not be negative");
  ThrowIfInvalid(NestedError("simulation", c.simulation.Validate()), src);
  // The bowed surface's slope 2 |s| / half size (at the rim) must stay small: the ray-surface
  // intersection is a fixed-point iteration that converges at the rate of the slope.
  const SimulationConfig::MirrorBow& bow = c.simulation.mirror_bow;
  for (std::size_t i = 0; i < c.mirrors.size(); ++i) {
    const double slope = 2.0 * std::abs(bow.sagitta_height_m) / (0.5 * c.mirrors[i].height_m) +
                         2.0 * std::abs(bow.sagitta_width_m) / (0.5 * c.mirrors[i].width_m);
    Require(slope <= 0.05, src, "simulation.mirror_bow",
            "too steep for " + Indexed("mirrors", i) +
                ": 4 |sagitta_height| / height + 4 |sagitta_width| / width must be <= 0.05");
  }
  // The threshold must lie between the floor and the sensor, or the robot-only selection keeps
  // the floor (<= 0) or nothing (>= the sensor height).
  if (c.height_threshold_m)
    Require(std::isfinite(*c.height_threshold_m) && *c.height_threshold_m > 0.0 &&
                *c.height_threshold_m < c.sensor.height_m,
            src, "height_threshold_m", "must be in (0, sensor.height_m) m");
  else
    Require(c.DefaultHeightThreshold() < c.sensor.height_m, src, "height_threshold_m",
            "the default (tallest box or robot base box + margin) reaches the sensor height: "
            "set height_threshold_m");
  if (c.second_sensor) {
    ValidateSensor(c.second_sensor->sensor, src, "second_sensor", false);
    const Mat4& T = c.second_sensor->T_base_sensor;
    Require(T.allFinite() &&
                (T.topLeftCorner<3, 3>().transpose() * T.topLeftCorner<3, 3>() - Mat3::Identity())
                        .norm() < 1e-6 &&
                T.topLeftCorner<3, 3>().determinant() > 0.0,
            src, "second_sensor.rpy_deg", "must give a rotation");
    Require(c.second_sensor->sensor.id != c.sensor.id, src, "second_sensor.id",
            "must differ from sensor.id");
  }
}

CellConfig ParseCell(const std::string& yaml, const std::string& source) {
  CheckYamlKeys(yaml, source);  // duplicate and non-scalar keys
  YAML::Node root;
  try {
    root = YAML::Load(yaml);
  } catch (const YAML::Exception& e) {
    throw InputError(source, "<root>", std::string("YAML syntax error: ") + e.what());
  }
  Fields top(root, "", source);
  CellConfig c;
  std::set<std::string> sensor_sim_keys;  // simulator keys found under sensor: (older layout)
  c.name = top.String("name");
  {
    Fields f(top.Get("sensor"), "sensor", source);
    c.sensor = ParseSensor(f, true, &sensor_sim_keys, &c.mounting_T_world_base);
    f.Finish();
  }
  {
    Fields f(top.Get("tilt"), "tilt", source);
    c.tilt.r_m = f.NonNegative("r_m");
    const Vec2 lim = f.Vector2("tilt_limits_deg") * kDegToRad;
    c.tilt.min_angle_rad = lim.x();
    c.tilt.max_angle_rad = lim.y();
    c.tilt.resolution_rad = f.NonNegative("resolution_deg") * kDegToRad;
    c.tilt.zero_offset_rad = f.Number("encoder_zero_offset_deg", 0.0) * kDegToRad;
    c.tilt.true_radius_offset_m = f.Number("true_radius_offset_mm", 0.0) * 1e-3;
    c.tilt.true_axis_about_x_rad = f.Number("true_axis_about_x_deg", 0.0) * kDegToRad;
    c.tilt.true_axis_about_z_rad = f.Number("true_axis_about_z_deg", 0.0) * kDegToRad;
    f.Finish();
  }
  {
    const YAML::Node list = top.Get("mirrors");
    if (!list.IsSequence()) top.Fail("mirrors", "must be a list");
    for (std::size_t i = 0; i < list.size(); ++i) {
      Fields f(list[i], Indexed("mirrors", i), source);
      c.mirrors.push_back(ParseMirror(f));
    }
  }
  {
    const YAML::Node list = top.Get("robots");
    if (!list.IsSequence()) top.Fail("robots", "must be a list");
    for (std::size_t i = 0; i < list.size(); ++i) {
      Fields f(list[i], Indexed("robots", i), source);
      c.robots.push_back(ParseRobot(f));
    }
  }
  if (top.Has("boxes")) {
    Fields f(top.Get("boxes"), "boxes", source);
    c.boxes = ParseBoxes(f);
  }
  if (top.Has("height_threshold_m")) c.height_threshold_m = top.Positive("height_threshold_m");
  if (top.Has("second_sensor")) {
    Fields f(top.Get("second_sensor"), "second_sensor", source);
    SecondSensorConfig s;
    s.sensor = ParseSensor(f, false, nullptr, nullptr);
    s.T_base_sensor =
        MakeTransform(RotationRpy(f.Vector3("rpy_deg") * kDegToRad), f.Vector3("position_m"));
    f.Finish();
    c.second_sensor = s;
  }
  if (top.Has("simulation")) {
    Fields f(top.Get("simulation"), "simulation", source);
    c.simulation = ParseSimulation(f, &c.sensor, sensor_sim_keys);
  }
  top.Finish();
  ValidateCell(c, source);
  return c;
}

CellConfig LoadCell(const std::string& path) {
  // A regular file of bounded size (a FIFO or /dev/zero is refused, not read).
  return ParseCell(ReadTextFile(path, "cell file"), path);
}

namespace {

void EmitVector(YAML::Emitter& e, const Eigen::VectorXd& v) {
  e << YAML::Flow << YAML::BeginSeq;
  for (Eigen::Index i = 0; i < v.size(); ++i) e << v[i];
  e << YAML::EndSeq;
}

void EmitSensor(YAML::Emitter& e, const SensorConfig& s, bool with_height) {
  e << YAML::Key << "id" << YAML::Value << s.id;
  e << YAML::Key << "resolution_px" << YAML::Value << YAML::Flow << YAML::BeginSeq << s.width_px
    << s.height_px << YAML::EndSeq;
  e << YAML::Key << "fov_deg" << YAML::Value;
  EmitVector(e, Vec2(s.hfov_rad, s.vfov_rad) * kRadToDeg);
  if (with_height) e << YAML::Key << "height_m" << YAML::Value << s.height_m;
  e << YAML::Key << "range_m" << YAML::Value;
  EmitVector(e, Vec2(s.min_range_m, s.max_range_m));
  // Only when set: the text (and the studies' cell hash) of a cell without it stays as it was.
  if (s.range_noise_exponent)
    e << YAML::Key << "range_noise_exponent" << YAML::Value << *s.range_noise_exponent;
  e << YAML::Key << "noise_model" << YAML::Value
    << (s.noise_model == NoiseModel::kQuadratic ? "quadratic" : "linear");
  e << YAML::Key << "sigma_2m_mm" << YAML::Value << s.sigma_2m_m * 1e3;
  e << YAML::Key << "min_grazing_deg" << YAML::Value << s.min_grazing_rad * kRadToDeg;
  e << YAML::Key << "seed" << YAML::Value << s.seed;
}

void EmitSimulation(YAML::Emitter& e, SimulationConfig s) {
  e << YAML::Key << "simulation" << YAML::Value << YAML::BeginMap;
  const std::vector<SimulationKey> keys = SimulationKeys(s);
  for (const char* block : kSimulationBlocks) {
    e << YAML::Key << block << YAML::Value << YAML::BeginMap;
    if (std::string(block) == "grazing_returns")
      e << YAML::Key << "enabled" << YAML::Value << s.grazing_returns.enabled;
    for (const SimulationKey& k : keys)
      if (std::string(k.block) == block)
        e << YAML::Key << k.key << YAML::Value << *k.field * k.from_si;
    e << YAML::EndMap;
  }
  e << YAML::Key << "unorganised" << YAML::Value << s.unorganised;
  e << YAML::EndMap;
}

}  // namespace

std::string CellToYaml(const CellConfig& c) {
  YAML::Emitter e;
  e.SetDoublePrecision(17);
  e << YAML::BeginMap;
  e << YAML::Key << "name" << YAML::Value << c.name;
  e << YAML::Key << "sensor" << YAML::Value << YAML::BeginMap;
  EmitSensor(e, c.sensor, true);
  if (c.mounting_T_world_base) {  // only when set: a straight-down cell's text is unchanged
    const Mat4& T = *c.mounting_T_world_base;
    e << YAML::Key << "mounting" << YAML::Value << YAML::BeginMap;
    e << YAML::Key << "position_m" << YAML::Value;
    EmitVector(e, T.topRightCorner<3, 1>());
    e << YAML::Key << "rotation" << YAML::Value << YAML::BeginSeq;
    for (int i = 0; i < 3; ++i) EmitVector(e, T.block<1, 3>(i, 0).transpose());
    e << YAML::EndSeq << YAML::EndMap;
  }
  e << YAML::EndMap;
  e << YAML::Key << "tilt" << YAML::Value << YAML::BeginMap;
  e << YAML::Key << "r_m" << YAML::Value << c.tilt.r_m;
  e << YAML::Key << "tilt_limits_deg" << YAML::Value;
  EmitVector(e, Vec2(c.tilt.min_angle_rad, c.tilt.max_angle_rad) * kRadToDeg);
  e << YAML::Key << "resolution_deg" << YAML::Value << c.tilt.resolution_rad * kRadToDeg;
  e << YAML::Key << "encoder_zero_offset_deg" << YAML::Value << c.tilt.zero_offset_rad * kRadToDeg;
  // The true unit's axis deviations only when set: the text (and the studies' cell hash) of a
  // cell without them stays what it was.
  if (c.tilt.true_radius_offset_m != 0.0 || c.tilt.true_axis_about_x_rad != 0.0 ||
      c.tilt.true_axis_about_z_rad != 0.0) {
    e << YAML::Key << "true_radius_offset_mm" << YAML::Value << c.tilt.true_radius_offset_m * 1e3;
    e << YAML::Key << "true_axis_about_x_deg" << YAML::Value
      << c.tilt.true_axis_about_x_rad * kRadToDeg;
    e << YAML::Key << "true_axis_about_z_deg" << YAML::Value
      << c.tilt.true_axis_about_z_rad * kRadToDeg;
  }
  e << YAML::EndMap;
  e << YAML::Key << "mirrors" << YAML::Value << YAML::BeginSeq;
  for (const MirrorConfig& m : c.mirrors) {
    e << YAML::BeginMap;
    e << YAML::Key << "id" << YAML::Value << m.id;
    e << YAML::Key << "center_m" << YAML::Value;
    EmitVector(e, m.center_m);
    e << YAML::Key << "normal" << YAML::Value;
    EmitVector(e, m.normal);
    e << YAML::Key << "width_axis" << YAML::Value;
    EmitVector(e, m.width_axis);
    e << YAML::Key << "size_m" << YAML::Value;
    EmitVector(e, Vec2(m.width_m, m.height_m));
    e << YAML::Key << "reflectance" << YAML::Value << m.reflectance;
    e << YAML::Key << "displacement" << YAML::Value << YAML::BeginMap;
    e << YAML::Key << "rot_horizontal_deg" << YAML::Value
      << m.displacement.rot_horizontal_rad * kRadToDeg;
    e << YAML::Key << "rot_vertical_deg" << YAML::Value << m.displacement.rot_vertical_rad * kRadToDeg;
    e << YAML::Key << "translation_mm" << YAML::Value;
    EmitVector(e, m.displacement.translation_m * 1e3);
    e << YAML::EndMap;
    if (m.glass) {
      e << YAML::Key << "glass" << YAML::Value << YAML::BeginMap;
      e << YAML::Key << "thickness_mm" << YAML::Value << m.glass->thickness_m * 1e3;
      e << YAML::Key << "refractive_index" << YAML::Value << m.glass->refractive_index;
      e << YAML::Key << "group_index" << YAML::Value << m.glass->group_index;
      if (m.glass->thickness_tolerance_m)
        e << YAML::Key << "thickness_tolerance_mm" << YAML::Value
          << *m.glass->thickness_tolerance_m * 1e3;
      e << YAML::EndMap;
    }
    e << YAML::EndMap;
  }
  e << YAML::EndSeq;
  e << YAML::Key << "robots" << YAML::Value << YAML::BeginSeq;
  for (const RobotConfig& r : c.robots) {
    e << YAML::BeginMap;
    e << YAML::Key << "id" << YAML::Value << r.id;
    e << YAML::Key << "base_position_m" << YAML::Value;
    EmitVector(e, r.base_position_m);
    e << YAML::Key << "base_yaw_deg" << YAML::Value << r.base_yaw_rad * kRadToDeg;
    e << YAML::Key << "joints_deg" << YAML::Value;
    EmitVector(
        e, Eigen::Map<const Eigen::Matrix<double, kRobotJoints, 1>>(r.joints_rad.data()) * kRadToDeg);
    e << YAML::Key << "link_radii_m" << YAML::Value;
    EmitVector(e, Eigen::Map<const Eigen::Matrix<double, kRobotJoints, 1>>(r.link_radii_m.data()));
    e << YAML::Key << "base_box_size_m" << YAML::Value;
    EmitVector(e, r.base_box_size_m);
    e << YAML::EndMap;
  }
  e << YAML::EndSeq;
  const BoxesConfig& b = c.boxes;
  e << YAML::Key << "boxes" << YAML::Value << YAML::BeginMap;
  e << YAML::Key << "count" << YAML::Value << b.count;
  e << YAML::Key << "size_min_m" << YAML::Value;
  EmitVector(e, b.size_min_m);
  e << YAML::Key << "size_max_m" << YAML::Value;
  EmitVector(e, b.size_max_m);
  e << YAML::Key << "region_min_m" << YAML::Value;
  EmitVector(e, b.region_min_m);
  e << YAML::Key << "region_max_m" << YAML::Value;
  EmitVector(e, b.region_max_m);
  e << YAML::Key << "min_gap_m" << YAML::Value << b.min_gap_m;
  e << YAML::Key << "seed" << YAML::Value << b.seed;
  e << YAML::EndMap;
  // Only when set: an unset threshold follows the boxes and robots it is derived from.
  if (c.height_threshold_m)
    e << YAML::Key << "height_threshold_m" << YAML::Value << *c.height_threshold_m;
  if (c.second_sensor) {
    e << YAML::Key << "second_sensor" << YAML::Value << YAML::BeginMap;
    EmitSensor(e, c.second_sensor->sensor, false);
    e << YAML::Key << "position_m" << YAML::Value;
    EmitVector(e, c.second_sensor->T_base_sensor.topRightCorner<3, 1>());
    e << YAML::Key << "rpy_deg" << YAML::Value;
    EmitVector(e, RpyFromRotation(c.second_sensor->T_base_sensor.topLeftCorner<3, 3>()) * kRadToDeg);
    e << YAML::EndMap;
  }
  if (!c.simulation.IsDefault()) EmitSimulation(e, c.simulation);  // else: text as before
  e << YAML::EndMap;
  return std::string(e.c_str()) + "\n";
}

void SaveCell(const CellConfig& cell, const std::string& path) {
  WriteFileAtomically(path, CellToYaml(cell));
}

CellConfig DefaultCell() {
  CellConfig c;
  c.name = "default";
  c.mirrors.push_back(MirrorConfig{});
  RobotConfig r;
  r.joints_rad = {0.0, 20.0 * kDegToRad, 100.0 * kDegToRad, 0.0, 60.0 * kDegToRad, 0.0};
  c.robots.push_back(r);
  c.boxes.count = 4;
  return c;
}

}  // namespace mirrorcal::datasets
