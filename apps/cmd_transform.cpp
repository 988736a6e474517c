// `mirrorcal transform`: the transforms a calibration defines at one tilt, for users who apply
// it themselves (ROS/TF, their own code; docs/apply.md). Prints
//   T_base_virtual(theta) = H_m H_S(phi, r),   phi = theta + encoder zero offset,
// which maps a point of the tilted sensor frame S(theta) seen through the mirror to where it
// really is in B (Eq. (1) of the paper). It contains the reflection H_m, so det = -1: it is not a
// rigid motion, no rotation or quaternion represents it, and TF cannot carry it. What TF can
// carry is its proper part T_base_tilted(theta) = H_S(phi, r) (translation + quaternion), and the
// mirror plane (n, d) is printed separately, to be applied as a reflection after the TF lookup.
// Numbers are printed in the shortest form that reads back as the same double.
#include <cmath>
#include <iostream>
#include <sstream>

#include <Eigen/Geometry>

#include "commands.hpp"
#include "mirrorcal/calib/calibration_file.hpp"
#include "mirrorcal/datasets/document.hpp"
#include "mirrorcal/datasets/file_io.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/glass.hpp"
#include "mirrorcal/geometry/mirror.hpp"
#include "mirrorcal/geometry/tilt.hpp"

namespace mirrorcal::apps {

namespace {

const char* const kCli = "<cli>";

// The shortest form that reads back as the same double (datasets::ShortestNumber), without "-0".
std::string Num(double v) { return datasets::ShortestNumber(v == 0.0 ? 0.0 : v); }

struct TransformFlags {
  std::string calibration;
  double tilt_deg = std::nan("");
  int mirror = -1;  // -1: whichever mirror the calibration is for
  bool json = false;
};

void AddTransformOptions(CLI::App& cmd, TransformFlags& f) {
  cmd.add_option("--calibration", f.calibration, "Calibration file (YAML, docs/formats.md)")
      ->required();
  cmd.add_option("--tilt-deg", f.tilt_deg, "Commanded tilt angle theta (degrees)")->required();
  cmd.add_option("--mirror", f.mirror,
                 "Cell mirror index; must be the one the calibration is for (inputs.mirror_index)");
  cmd.add_flag("--json", f.json, "Print the transforms as JSON");
}

// The pieces printed: all in B, SI units.
struct Transforms {
  double theta_rad = 0.0, phi_rad = 0.0;
  Mat4 T_base_virtual, T_base_tilted, H_real_virtual;
  double det = 0.0;
  Eigen::Quaterniond q_base_tilted;  // w >= 0
  geometry::Plane plane;
  double radius_m = 0.0;
  int mirror_index = 0;
  geometry::MirrorGlass glass;  // a second-surface mirror's glass (disabled: first-surface)
};

Transforms Compute(const calib::LoadedCalibration& c, double theta_rad) {
  Transforms t;
  t.theta_rad = theta_rad;
  t.phi_rad = theta_rad + c.encoder_zero_offset_rad;
  t.plane = c.plane;
  t.radius_m = c.tilt_radius_m;
  t.mirror_index = c.mirror_index;
  t.glass = c.mirror_glass;
  t.H_real_virtual = geometry::ReflectionMatrix(c.plane);
  t.T_base_tilted = geometry::TiltTransform(t.phi_rad, c.tilt_radius_m);
  t.T_base_virtual = t.H_real_virtual * t.T_base_tilted;
  t.det = t.T_base_virtual.topLeftCorner<3, 3>().determinant();
  t.q_base_tilted = Eigen::Quaterniond(Mat3(t.T_base_tilted.topLeftCorner<3, 3>())).normalized();
  if (t.q_base_tilted.w() < 0) t.q_base_tilted.coeffs() *= -1.0;
  return t;
}

std::string Row(const double* v, int n) {
  std::string s = "[";
  for (int i = 0; i < n; ++i) s += (i ? ", " : "") + Num(v[i]);
  return s + "]";
}

std::string MatrixJson(const Mat4& m) {
  std::string s = "[";
  for (int r = 0; r < 4; ++r) {
    const double row[4] = {m(r, 0), m(r, 1), m(r, 2), m(r, 3)};
    s += (r ? ", " : "") + Row(row, 4);
  }
  return s + "]";
}

std::string MatrixText(const Mat4& m) {
  std::string s;
  for (int r = 0; r < 4; ++r) {
    const double row[4] = {m(r, 0), m(r, 1), m(r, 2), m(r, 3)};
    s += "    " + Row(row, 4) + "\n";
  }
  return s;
}

std::string Print(const Transforms& t, const std::string& path, bool json) {
  const Vec3 tr = t.T_base_tilted.topRightCorner<3, 1>();
  const double trans[3] = {tr.x(), tr.y(), tr.z()};
  const double q[4] = {t.q_base_tilted.x(), t.q_base_tilted.y(), t.q_base_tilted.z(),
                       t.q_base_tilted.w()};
  const double n[3] = {t.plane.n.x(), t.plane.n.y(), t.plane.n.z()};
  std::ostringstream os;
  if (json) {
    os << "{\"command\": \"transform\", \"success\": true, \"calibration\": " << datasets::JsonString(path)
       << ", \"mirror_index\": " << t.mirror_index
       << ", \"tilt_deg\": " << Num(t.theta_rad * kRadToDeg)
       << ", \"physical_tilt_rad\": " << Num(t.phi_rad)
       << ", \"tilt_radius_m\": " << Num(t.radius_m)
       << ", \"T_base_virtual\": {\"matrix\": " << MatrixJson(t.T_base_virtual)
       << ", \"determinant\": " << Num(t.det)
       << ", \"proper\": false, \"quaternion\": null}"
       << ", \"T_base_tilted\": {\"matrix\": " << MatrixJson(t.T_base_tilted)
       << ", \"translation_m\": " << Row(trans, 3) << ", \"quaternion_xyzw\": " << Row(q, 4)
       << "}, \"mirror\": {\"frame\": \"base\", \"normal\": " << Row(n, 3)
       << ", \"offset_m\": " << Num(t.plane.d)
       << ", \"H_real_virtual\": " << MatrixJson(t.H_real_virtual) << ", \"glass\": ";
    if (t.glass.enabled())
      os << "{\"thickness_m\": " << Num(t.glass.thickness_m)
         << ", \"refractive_index\": " << Num(t.glass.refractive_index)
         << ", \"group_index\": " << Num(t.glass.group_index)
         << ", \"correct_first\": \"geometry::CorrectSecondSurface\"}";
    else
      os << "null";
    os << "}}\n";
    return os.str();
  }
  os << "mirrorcal transform: " << path << ", mirror " << t.mirror_index << ", commanded tilt "
     << Num(t.theta_rad * kRadToDeg) << " deg\n  (physical tilt theta + encoder offset = "
     << Num(t.phi_rad * kRadToDeg) << " deg, tilt radius r = "
     << Num(t.radius_m) << " m)\n\n"
     << "T_base_virtual(theta) = H_m H_S(theta, r): maps a point of the tilted sensor frame seen\n"
     << "through the mirror to the real point in the base frame B:\n"
     << MatrixText(t.T_base_virtual) << "  determinant " << Num(t.det)
     << ": IMPROPER (it contains a reflection).\n"
     << "  It is not a rigid motion: no rotation and no quaternion represent it, and it cannot be\n"
     << "  published as a TF transform.\n\n"
     << "T_base_tilted(theta) = H_S(theta, r): the proper part, publishable as TF (parent base,\n"
     << "child the tilted sensor frame):\n"
     << MatrixText(t.T_base_tilted) << "  translation (m) " << Row(trans, 3)
     << "\n  quaternion q_xyzw " << Row(q, 4) << "\n\n"
     << "mirror plane in B (n.x + d = 0; apply as a reflection after the TF lookup):\n"
     << "  n " << Row(n, 3) << "\n  d " << Num(t.plane.d) << " m\n"
     << "  H_real_virtual = H_m (T_base_virtual = H_m T_base_tilted):\n"
     << MatrixText(t.H_real_virtual);
  if (t.glass.enabled())
    os << "\nsecond-surface mirror: glass " << Num(t.glass.thickness_m * 1e3) << " mm, n "
       << Num(t.glass.refractive_index) << ", n_g " << Num(t.glass.group_index)
       << " (mirror.glass).\n"
       << "  The plane is the glass's front face. Correct each point seen through the mirror for\n"
       << "  the glass first (geometry::CorrectSecondSurface in S(theta), the normal rotated into\n"
       << "  it; docs/apply.md); uncorrected, a point lands ~2 t n_g cos_i / cos_t too deep ("
       << Num(std::round(2.0 * t.glass.thickness_m * t.glass.group_index * 1e4) / 10.0)
       << " mm\n  at normal incidence).\n";
  return os.str();
}

int Run(const TransformFlags& f) {
  if (!std::isfinite(f.tilt_deg) || std::abs(f.tilt_deg) > 90.0)
    throw InputError(kCli, "--tilt-deg", "must be a finite angle within [-90, 90] degrees");
  if (f.mirror < -1) throw InputError(kCli, "--mirror", "must be >= 0");
  const calib::LoadedCalibration c = calib::LoadCalibrationFile(f.calibration);
  if (f.mirror >= 0 && f.mirror != c.mirror_index)
    throw InputError(f.calibration, "inputs.mirror_index",
                     "the calibration is for mirror " + std::to_string(c.mirror_index) +
                         ", not --mirror " + std::to_string(f.mirror));
  std::cout << Print(Compute(c, f.tilt_deg * kDegToRad), f.calibration, f.json);
  return 0;
}

}  // namespace

int RunTransformArgs(const std::vector<std::string>& args) {
  CLI::App app{"transform"};
  TransformFlags f;
  AddTransformOptions(app, f);
  ParseSubcommandArgs(app, args);
  return Run(f);
}

void RegisterTransform(CLI::App& app, int& exit_code) {
  auto* cmd = app.add_subcommand(
      "transform", "Print a calibration's transforms at a tilt (4x4, TF-publishable part, plane)");
  static TransformFlags flags;
  AddTransformOptions(*cmd, flags);
  cmd->callback([&exit_code] { exit_code = Run(flags); });
}

}  // namespace mirrorcal::apps
