#include "mirrorcal/calib/calibration_file.hpp"

#include <yaml-cpp/yaml.h>

#include <cmath>
#include <ctime>
#include <iomanip>
#include <sstream>

#include "yaml_number.hpp"
#include "mirrorcal/datasets/document.hpp"
#include "mirrorcal/datasets/file_io.hpp"
#include "mirrorcal/geometry/error.hpp"

namespace mirrorcal::calib {
std::string UtcNow() {
  const std::time_t t = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof(buf), "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

datasets::Document CalibrationToDocument(const calib::CalibrationSummary& s,
                                         const CalibrationProvenance& p) {
  using datasets::Document;
  Document doc = Document::Object();
  doc["schema"] = kCalibrationSchema;
  doc["schema_version"] = kCalibrationSchemaVersion;
  doc["mirrorcal_version"] = p.mirrorcal_version;
  doc["created_utc"] = p.created_utc;
  doc["success"] = s.success;
  doc["termination"] = geometry::ToString(s.termination);
  doc["failure_reason"] = s.failure_reason;
  Document& inputs = doc["inputs"];
  inputs["cell"] = p.cell;
  inputs["mirror_index"] = p.mirror_index;
  inputs["sensor_id"] = p.sensor_id;
  Document& captures = inputs["captures"] = Document::Array();
  for (std::size_t i = 0; i < p.captures.size(); ++i) {
    Document c = Document::Object();
    c["path"] = p.captures[i];
    c["hash"] = i < p.capture_hashes.size() ? p.capture_hashes[i] : std::string();
    captures.Append(std::move(c));
  }
  if (!p.robot_joints.empty()) {
    Document& robots = inputs["robot_joints"] = Document::Array();
    for (const datasets::RobotJoints& rj : p.robot_joints) {
      Document r = Document::Object();
      r["robot_id"] = rj.robot_id;
      Document& q = r["joints_rad"] = Document::Array();
      for (double v : rj.joints_rad) q.Append(Document(v));
      robots.Append(std::move(r));
    }
  }
  doc["method"] = calib::ToString(s.method);
  doc["point_selection"] = calib::ToString(s.selection);
  doc["weight_range_exponent"] = s.weight_range_exponent;

  if (s.success) {  // a failure has no estimate: the three blocks are left out
    Document& mirror = doc["mirror"];
    mirror["frame"] = "base";
    mirror["normal"] = Document::Vector(s.plane.n);
    mirror["offset_m"] = s.plane.d;
    mirror["H_real_virtual"] = Document::Matrix(s.H_real_virtual);
    // A second-surface mirror: the plane is the glass's front face, and the virtual points
    // were corrected for this glass (geometry::CorrectSecondSurface) before H_real_virtual.
    if (s.mirror_glass.enabled()) {
      Document& glass = mirror["glass"];
      glass["thickness_mm"] = s.mirror_glass.thickness_m * 1e3;
      glass["refractive_index"] = s.mirror_glass.refractive_index;
      glass["group_index"] = s.mirror_glass.group_index;
      glass["thickness_tolerance_mm"] = s.mirror_glass.ThicknessTolerance() * 1e3;
      // The thickness's std the uncertainty block includes (0: not propagated).
      glass["thickness_std_mm"] = s.glass_thickness_std_m * 1e3;
    }

    Document& tilt = doc["tilt_unit"];
    tilt["radius_m"] = s.tilt_radius_m;
    tilt["radius_estimated"] = s.radius_estimated;
    tilt["radius_observable"] = s.radius_observable;
    tilt["encoder_zero_offset_rad"] = s.encoder_offset_rad;
    tilt["encoder_zero_offset_estimated"] = s.encoder_offset_estimated;

    Document& u = doc["uncertainty"];
    u["normal_std_deg"] = s.normal_std_rad * kRadToDeg;
    u["offset_std_mm"] = s.offset_std_m * 1e3;
    u["radius_std_mm"] = s.radius_std_m * 1e3;
    u["encoder_zero_offset_std_rad"] = s.encoder_offset_std_rad;
    u["covariance_order"] = Document::Strings({"n_x", "n_y", "n_z", "d_m", "r_m"});
    u["covariance"] = Document::Matrix(s.covariance);
    u["covariance_tangent_order"] = Document::Strings({"dn1_rad", "dn2_rad", "d_m", "r_m"});
    u["covariance_tangent"] = Document::Matrix(s.covariance_tangent);
    if (s.glass_thickness_std_m > 0.0) {
      // d(n_x, n_y, n_z, d_m, r_m)/d(thickness_m): what the glass's thickness std contributes
      // to the covariance above (std^2 s s^T).
      u["glass_thickness_sensitivity_order"] =
          Document::Strings({"n_x", "n_y", "n_z", "d_m", "r_m"});
      u["glass_thickness_sensitivity"] = Document::Vector(s.glass_thickness_sensitivity);
    }
  }

  Document& q = doc["quality"];
  q["residual_rms_mm"] = s.residual_rms_m * 1e3;
  q["residual_median_mm"] = s.residual_median_m * 1e3;
  q["residual_p95_mm"] = s.residual_p95_m * 1e3;
  q["inliers"] = s.inliers;
  q["inlier_ratio"] = s.inlier_ratio;
  q["overlap"] = s.overlap;
  q["structure_support"] = s.structure_support;
  Document& pts = q["points"];
  pts["virtual_raw"] = s.points.virtual_raw;
  pts["virtual_selected"] = s.points.virtual_selected;
  pts["tilted_direct_raw"] = s.points.tilted_direct_raw;
  pts["tilted_direct_selected"] = s.points.tilted_direct_selected;
  pts["target"] = s.points.target;
  pts["ambiguous"] = s.points.ambiguous;

  // The model check (calibrate.hpp, ModelMisfit): written whenever it ran.
  if (s.misfit.computed) {
    const calib::ModelMisfit& m = s.misfit;
    Document& mm = doc["model_check"];
    mm["verdict"] = m.flagged ? "misfit" : "fits";
    if (m.flagged) {
      mm["flagged_by"] = m.flagged_term;
      mm["flagged_z"] = m.flagged_z;
    }
    mm["worst"] = m.worst;
    mm["max_abs_z"] = m.max_abs_z;
    mm["significant"] = m.significant;
    mm["z_limit"] = m.z_limit;
    mm["min_rotation_deg"] = m.min_rotation_deg;
    mm["min_translation_mm"] = m.min_translation_mm;
    mm["min_radius_mm"] = m.min_radius_mm;
    mm["max_free_space_in_front_percent"] = m.max_free_space_in_front_percent;
    mm["groups"] = m.groups;
    mm["seconds"] = m.seconds;
    Document& terms = mm["statistics"] = Document::Object();
    for (const calib::MisfitTerm& t : m.terms) {
      Document& term = terms[t.name];
      term["value"] = t.value;
      term["std"] = t.std;
      term["z"] = t.z();
      term["unit"] = t.unit;
      term["tested"] = t.tested;
      term["shift_rotation_deg"] = t.shift_rotation_deg;
      term["shift_translation_mm"] = t.shift_translation_mm;
      term["shift_radius_mm"] = t.shift_radius_mm;
      term["matters"] = t.matters;
    }
  }

  // Last, so that a file cut short lacks solver.seconds (LoadCalibrationFile checks it).
  Document& solver = doc["solver"];
  solver["termination"] = geometry::ToString(s.termination);
  solver["ransac_inliers"] = s.ransac_inliers;
  solver["icp_iterations"] = s.icp_iterations;
  solver["outer_iterations"] = s.outer_iterations;
  solver["ceres_iterations"] = s.ceres_iterations;
  solver["initial_cost"] = s.initial_cost;
  solver["final_cost"] = s.final_cost;
  solver["seconds"] = s.seconds;
  return doc;
}

std::string CalibrationToYaml(const calib::CalibrationSummary& s,
                              const CalibrationProvenance& p) {
  return CalibrationToDocument(s, p).Yaml();
}

std::string CalibrationToJson(const calib::CalibrationSummary& s,
                              const CalibrationProvenance& p) {
  return CalibrationToDocument(s, p).Json();
}

using internal::FiniteNumber;

LoadedCalibration LoadCalibrationFile(const std::string& path) {
  // A regular file of bounded size, every key once (datasets/file_io.hpp).
  const std::string text = datasets::ReadTextFile(path, "calibration file");
  datasets::CheckYamlKeys(text, path);
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::Exception& e) {
    throw InputError(path, "<yaml>", e.what());
  }
  if (!root.IsMap()) throw InputError(path, "<root>", "must be a YAML mapping");
  if (!root["schema"] || root["schema"].as<std::string>("") != kCalibrationSchema)
    throw InputError(path, "schema", std::string("expected '") + kCalibrationSchema + "'");
  if (!root["schema_version"] || root["schema_version"].as<int>(-1) != kCalibrationSchemaVersion)
    throw InputError(path, "schema_version",
                     "unsupported (this build reads version " +
                         std::to_string(kCalibrationSchemaVersion) + ")");
  LoadedCalibration out;
  out.method = root["method"].as<std::string>("");
  out.created_utc = root["created_utc"].as<std::string>("");
  const YAML::Node mirror = root["mirror"];
  if (!mirror || !mirror.IsMap()) throw InputError(path, "mirror", "missing");
  const YAML::Node n = mirror["normal"];
  if (!n || !n.IsSequence() || n.size() != 3)
    throw InputError(path, "mirror.normal", "must be a list of 3 numbers");
  Vec3 normal;
  for (int k = 0; k < 3; ++k)
    normal(k) = FiniteNumber(n[k], path, "mirror.normal[" + std::to_string(k) + "]");
  if (std::abs(normal.norm() - 1.0) > 1e-6) throw InputError(path, "mirror.normal", "must be unit");
  out.plane = geometry::Plane{normal, FiniteNumber(mirror["offset_m"], path, "mirror.offset_m")};
  const YAML::Node H = mirror["H_real_virtual"];
  if (!H || !H.IsSequence() || H.size() != 4)
    throw InputError(path, "mirror.H_real_virtual", "must be a 4x4 matrix");
  for (int r = 0; r < 4; ++r) {
    if (!H[r].IsSequence() || H[r].size() != 4)
      throw InputError(path, "mirror.H_real_virtual", "must be a 4x4 matrix");
    for (int c = 0; c < 4; ++c)
      out.H_real_virtual(r, c) = FiniteNumber(
          H[r][c], path, "mirror.H_real_virtual[" + std::to_string(r) + "][" + std::to_string(c) + "]");
  }
  if ((out.H_real_virtual - geometry::ReflectionMatrix(out.plane)).norm() > 1e-6)
    throw InputError(path, "mirror.H_real_virtual", "disagrees with mirror.normal/offset_m");
  if (const YAML::Node glass = mirror["glass"]) {
    if (!glass.IsMap()) throw InputError(path, "mirror.glass", "must be a mapping");
    out.mirror_glass.thickness_m =
        FiniteNumber(glass["thickness_mm"], path, "mirror.glass.thickness_mm") * 1e-3;
    out.mirror_glass.refractive_index =
        FiniteNumber(glass["refractive_index"], path, "mirror.glass.refractive_index");
    out.mirror_glass.group_index =
        FiniteNumber(glass["group_index"], path, "mirror.glass.group_index");
    if (glass["thickness_tolerance_mm"])
      out.mirror_glass.thickness_tolerance_m =
          FiniteNumber(glass["thickness_tolerance_mm"], path,
                       "mirror.glass.thickness_tolerance_mm") *
          1e-3;
    ThrowIfInvalid(NestedError("mirror.glass", out.mirror_glass.Validate()), path);
  }
  const YAML::Node tilt = root["tilt_unit"];
  if (!tilt || !tilt.IsMap()) throw InputError(path, "tilt_unit", "missing");
  out.tilt_radius_m = FiniteNumber(tilt["radius_m"], path, "tilt_unit.radius_m");
  if (!(out.tilt_radius_m >= 0.0 && out.tilt_radius_m < 1.0))
    throw InputError(path, "tilt_unit.radius_m", "must be in [0, 1) m");
  out.encoder_zero_offset_rad =
      FiniteNumber(tilt["encoder_zero_offset_rad"], path, "tilt_unit.encoder_zero_offset_rad");
  if (const YAML::Node inputs = root["inputs"]; inputs && inputs.IsMap()) {
    if (const YAML::Node mi = inputs["mirror_index"]) {
      const double v = FiniteNumber(mi, path, "inputs.mirror_index");
      if (!(v >= 0.0 && v <= 1000.0 && v == std::floor(v)))
        throw InputError(path, "inputs.mirror_index", "must be an integer in [0, 1000]");
      out.mirror_index = static_cast<int>(v);
    }
    if (const YAML::Node sid = inputs["sensor_id"]) {
      if (!sid.IsScalar()) throw InputError(path, "inputs.sensor_id", "must be a string");
      out.sensor_id = sid.as<std::string>();
    }
    if (const YAML::Node cell = inputs["cell"]) {
      if (!cell.IsScalar()) throw InputError(path, "inputs.cell", "must be a string");
      out.cell = cell.as<std::string>();
    }
    if (const YAML::Node robots = inputs["robot_joints"]) {
      if (!robots.IsSequence()) throw InputError(path, "inputs.robot_joints", "must be a list");
      for (std::size_t i = 0; i < robots.size(); ++i) {
        const std::string f = "inputs.robot_joints[" + std::to_string(i) + "]";
        const YAML::Node r = robots[i];
        if (!r.IsMap() || !r["robot_id"] || !r["robot_id"].IsScalar())
          throw InputError(path, f + ".robot_id", "missing or not a string");
        const YAML::Node q = r["joints_rad"];
        if (!q || !q.IsSequence() || q.size() < 1 || q.size() > 32)
          throw InputError(path, f + ".joints_rad", "must be a list of 1..32 numbers");
        datasets::RobotJoints rj;
        rj.robot_id = r["robot_id"].as<std::string>();
        for (std::size_t k = 0; k < q.size(); ++k) {
          const double v = FiniteNumber(q[k], path, f + ".joints_rad[" + std::to_string(k) + "]");
          if (std::abs(v) > 2.0 * M_PI)
            throw InputError(path, f + ".joints_rad[" + std::to_string(k) + "]", "must be within +-2 pi");
          rj.joints_rad.push_back(v);
        }
        out.robot_joints.push_back(std::move(rj));
      }
    }
  }
  // YAML has no end marker: a file cut at a line boundary is still a valid document. The last
  // key CalibrationToYaml writes must be there, so that a truncated file is refused.
  const YAML::Node solver = root["solver"];
  if (!solver || !solver.IsMap() || !solver["seconds"])
    throw InputError(path, "solver.seconds", "missing: the file is incomplete (truncated?)");
  FiniteNumber(solver["seconds"], path, "solver.seconds");
  return out;
}

}  // namespace mirrorcal::calib
