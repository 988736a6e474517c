#include "mirrorcal/calib/calibration_file.hpp"

#include <yaml-cpp/yaml.h>

#include <cmath>
#include <ctime>
#include <iomanip>
#include <sstream>

#include "mirrorcal/datasets/file_io.hpp"
#include "mirrorcal/geometry/error.hpp"

namespace mirrorcal::calib {
namespace {

using datasets::JsonString;

// Every numeric value written with full double precision (round trip exact).
std::string Num(double v) {
  if (!std::isfinite(v)) return "null";
  std::ostringstream os;
  os << std::setprecision(17) << v;
  return os.str();
}

template <typename Matrix>
std::string JsonMatrix(const Matrix& M) {
  std::ostringstream os;
  os << "[";
  for (Eigen::Index r = 0; r < M.rows(); ++r) {
    os << (r ? ", " : "") << "[";
    for (Eigen::Index c = 0; c < M.cols(); ++c) os << (c ? ", " : "") << Num(M(r, c));
    os << "]";
  }
  os << "]";
  return os.str();
}

template <typename Matrix>
void EmitMatrix(YAML::Emitter& out, const Matrix& M) {
  out << YAML::BeginSeq;
  for (Eigen::Index r = 0; r < M.rows(); ++r) {
    out << YAML::Flow << YAML::BeginSeq;
    for (Eigen::Index c = 0; c < M.cols(); ++c) out << M(r, c);
    out << YAML::EndSeq;
  }
  out << YAML::EndSeq;
}

}  // namespace

std::string UtcNow() {
  const std::time_t t = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof(buf), "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

std::string CalibrationToYaml(const calib::CalibrationSummary& s,
                              const CalibrationProvenance& p) {
  YAML::Emitter out;
  out.SetDoublePrecision(17);
  out << YAML::BeginMap;
  out << YAML::Key << "schema" << YAML::Value << kCalibrationSchema;
  out << YAML::Key << "schema_version" << YAML::Value << kCalibrationSchemaVersion;
  out << YAML::Key << "mirrorcal_version" << YAML::Value << p.mirrorcal_version;
  out << YAML::Key << "created_utc" << YAML::Value << p.created_utc;
  out << YAML::Key << "inputs" << YAML::Value << YAML::BeginMap;
  out << YAML::Key << "cell" << YAML::Value << p.cell;
  out << YAML::Key << "mirror_index" << YAML::Value << p.mirror_index;
  out << YAML::Key << "sensor_id" << YAML::Value << p.sensor_id;
  out << YAML::Key << "captures" << YAML::Value << YAML::BeginSeq;
  for (std::size_t i = 0; i < p.captures.size(); ++i) {
    out << YAML::BeginMap << YAML::Key << "path" << YAML::Value << p.captures[i];
    out << YAML::Key << "hash" << YAML::Value
        << (i < p.capture_hashes.size() ? p.capture_hashes[i] : std::string());
    out << YAML::EndMap;
  }
  out << YAML::EndSeq << YAML::EndMap;
  out << YAML::Key << "method" << YAML::Value << calib::ToString(s.method);
  out << YAML::Key << "point_selection" << YAML::Value << calib::ToString(s.selection);

  out << YAML::Key << "mirror" << YAML::Value << YAML::BeginMap;
  out << YAML::Key << "frame" << YAML::Value << "base";
  out << YAML::Key << "normal" << YAML::Value << YAML::Flow << YAML::BeginSeq << s.plane.n.x()
      << s.plane.n.y() << s.plane.n.z() << YAML::EndSeq;
  out << YAML::Key << "offset_m" << YAML::Value << s.plane.d;
  out << YAML::Key << "H_real_virtual" << YAML::Value;
  EmitMatrix(out, s.H_real_virtual);
  out << YAML::EndMap;

  out << YAML::Key << "tilt_unit" << YAML::Value << YAML::BeginMap;
  out << YAML::Key << "radius_m" << YAML::Value << s.tilt_radius_m;
  out << YAML::Key << "radius_estimated" << YAML::Value << s.radius_estimated;
  out << YAML::Key << "radius_observable" << YAML::Value << s.radius_observable;
  out << YAML::Key << "encoder_zero_offset_rad" << YAML::Value << s.encoder_offset_rad;
  out << YAML::Key << "encoder_zero_offset_estimated" << YAML::Value << s.encoder_offset_estimated;
  out << YAML::EndMap;

  out << YAML::Key << "uncertainty" << YAML::Value << YAML::BeginMap;
  out << YAML::Key << "normal_std_deg" << YAML::Value << s.normal_std_rad * kRadToDeg;
  out << YAML::Key << "offset_std_mm" << YAML::Value << s.offset_std_m * 1e3;
  out << YAML::Key << "radius_std_mm" << YAML::Value << s.radius_std_m * 1e3;
  out << YAML::Key << "encoder_zero_offset_std_rad" << YAML::Value << s.encoder_offset_std_rad;
  out << YAML::Key << "covariance_order" << YAML::Value << YAML::Flow << YAML::BeginSeq << "n_x"
      << "n_y" << "n_z" << "d_m" << "r_m" << YAML::EndSeq;
  out << YAML::Key << "covariance" << YAML::Value;
  EmitMatrix(out, s.covariance);
  out << YAML::Key << "covariance_tangent_order" << YAML::Value << YAML::Flow << YAML::BeginSeq
      << "dn1_rad" << "dn2_rad" << "d_m" << "r_m" << YAML::EndSeq;
  out << YAML::Key << "covariance_tangent" << YAML::Value;
  EmitMatrix(out, s.covariance_tangent);
  out << YAML::EndMap;

  out << YAML::Key << "quality" << YAML::Value << YAML::BeginMap;
  out << YAML::Key << "residual_rms_mm" << YAML::Value << s.residual_rms_m * 1e3;
  out << YAML::Key << "residual_median_mm" << YAML::Value << s.residual_median_m * 1e3;
  out << YAML::Key << "residual_p95_mm" << YAML::Value << s.residual_p95_m * 1e3;
  out << YAML::Key << "inliers" << YAML::Value << s.inliers;
  out << YAML::Key << "inlier_ratio" << YAML::Value << s.inlier_ratio;
  out << YAML::Key << "overlap" << YAML::Value << s.overlap;
  out << YAML::Key << "structure_support" << YAML::Value << s.structure_support;
  out << YAML::Key << "points" << YAML::Value << YAML::BeginMap;
  out << YAML::Key << "virtual_raw" << YAML::Value << s.points.virtual_raw;
  out << YAML::Key << "virtual_selected" << YAML::Value << s.points.virtual_selected;
  out << YAML::Key << "tilted_direct_raw" << YAML::Value << s.points.tilted_direct_raw;
  out << YAML::Key << "tilted_direct_selected" << YAML::Value << s.points.tilted_direct_selected;
  out << YAML::Key << "target" << YAML::Value << s.points.target;
  out << YAML::Key << "ambiguous" << YAML::Value << s.points.ambiguous;
  out << YAML::EndMap << YAML::EndMap;

  // The model check (calibrate.hpp, ModelMisfit): written whenever it ran.
  if (s.misfit.computed) {
    const calib::ModelMisfit& m = s.misfit;
    out << YAML::Key << "model_misfit" << YAML::Value << YAML::BeginMap;
    out << YAML::Key << "flagged" << YAML::Value << m.flagged;
    out << YAML::Key << "significant" << YAML::Value << m.significant;
    out << YAML::Key << "max_abs_z" << YAML::Value << m.max_abs_z;
    out << YAML::Key << "worst" << YAML::Value << m.worst;
    out << YAML::Key << "normal_shift_deg" << YAML::Value << m.normal_shift_rad * kRadToDeg;
    out << YAML::Key << "offset_shift_mm" << YAML::Value << m.offset_shift_m * 1e3;
    out << YAML::Key << "terms" << YAML::Value << YAML::BeginMap;
    for (const calib::MisfitTerm& t : m.terms) {
      out << YAML::Key << t.name << YAML::Value << YAML::Flow << YAML::BeginMap;
      out << YAML::Key << "value" << YAML::Value << t.value << YAML::Key << "std" << YAML::Value
          << t.std << YAML::Key << "unit" << YAML::Value << t.unit;
      out << YAML::EndMap;
    }
    out << YAML::EndMap << YAML::EndMap;
  }

  out << YAML::Key << "solver" << YAML::Value << YAML::BeginMap;
  out << YAML::Key << "termination" << YAML::Value << geometry::ToString(s.termination);
  out << YAML::Key << "ransac_inliers" << YAML::Value << s.ransac_inliers;
  out << YAML::Key << "icp_iterations" << YAML::Value << s.icp_iterations;
  out << YAML::Key << "outer_iterations" << YAML::Value << s.outer_iterations;
  out << YAML::Key << "ceres_iterations" << YAML::Value << s.ceres_iterations;
  out << YAML::Key << "initial_cost" << YAML::Value << s.initial_cost;
  out << YAML::Key << "final_cost" << YAML::Value << s.final_cost;
  out << YAML::Key << "seconds" << YAML::Value << s.seconds;
  out << YAML::EndMap;
  out << YAML::EndMap;
  return std::string(out.c_str()) + "\n";
}

std::string CalibrationToJson(const calib::CalibrationSummary& s,
                              const CalibrationProvenance& p) {
  std::ostringstream os;
  os << "{\"schema\": " << JsonString(kCalibrationSchema)
     << ", \"schema_version\": " << kCalibrationSchemaVersion
     << ", \"mirrorcal_version\": " << JsonString(p.mirrorcal_version)
     << ", \"created_utc\": " << JsonString(p.created_utc)
     << ", \"success\": " << (s.success ? "true" : "false")
     << ", \"termination\": " << JsonString(geometry::ToString(s.termination))
     << ", \"failure_reason\": " << JsonString(s.failure_reason)
     << ", \"method\": " << JsonString(calib::ToString(s.method))
     << ", \"point_selection\": " << JsonString(calib::ToString(s.selection))
     << ", \"inputs\": {\"cell\": " << JsonString(p.cell)
     << ", \"mirror_index\": " << p.mirror_index << ", \"sensor_id\": " << JsonString(p.sensor_id)
     << ", \"captures\": [";
  for (std::size_t i = 0; i < p.captures.size(); ++i) {
    os << (i ? ", " : "") << "{\"path\": " << JsonString(p.captures[i]) << ", \"hash\": "
       << JsonString(i < p.capture_hashes.size() ? p.capture_hashes[i] : "") << "}";
  }
  os << "]}";
  if (s.success) {
    os << ", \"mirror\": {\"frame\": \"base\", \"normal\": [" << Num(s.plane.n.x()) << ", "
       << Num(s.plane.n.y()) << ", " << Num(s.plane.n.z()) << "]"
       << ", \"offset_m\": " << Num(s.plane.d)
       << ", \"H_real_virtual\": " << JsonMatrix(s.H_real_virtual) << "}"
       << ", \"tilt_unit\": {\"radius_m\": " << Num(s.tilt_radius_m)
       << ", \"radius_estimated\": " << (s.radius_estimated ? "true" : "false")
       << ", \"radius_observable\": " << (s.radius_observable ? "true" : "false")
       << ", \"encoder_zero_offset_rad\": " << Num(s.encoder_offset_rad)
       << ", \"encoder_zero_offset_estimated\": " << (s.encoder_offset_estimated ? "true" : "false")
       << ", \"encoder_zero_offset_std_rad\": " << Num(s.encoder_offset_std_rad) << "}"
       << ", \"uncertainty\": {\"normal_std_deg\": " << Num(s.normal_std_rad * kRadToDeg)
       << ", \"offset_std_mm\": " << Num(s.offset_std_m * 1e3)
       << ", \"radius_std_mm\": " << Num(s.radius_std_m * 1e3)
       << ", \"encoder_zero_offset_std_rad\": " << Num(s.encoder_offset_std_rad)
       << ", \"covariance_order\": [\"n_x\", \"n_y\", \"n_z\", \"d_m\", \"r_m\"]"
       << ", \"covariance\": " << JsonMatrix(s.covariance)
       << ", \"covariance_tangent_order\": [\"dn1_rad\", \"dn2_rad\", \"d_m\", \"r_m\"]"
       << ", \"covariance_tangent\": " << JsonMatrix(s.covariance_tangent) << "}";
  }
  os << ", \"quality\": {\"residual_rms_mm\": " << Num(s.residual_rms_m * 1e3)
     << ", \"residual_median_mm\": " << Num(s.residual_median_m * 1e3)
     << ", \"residual_p95_mm\": " << Num(s.residual_p95_m * 1e3)
     << ", \"inliers\": " << s.inliers << ", \"inlier_ratio\": " << Num(s.inlier_ratio)
     << ", \"overlap\": " << Num(s.overlap)
     << ", \"structure_support\": " << Num(s.structure_support)
     << ", \"points\": {\"virtual_raw\": " << s.points.virtual_raw
     << ", \"virtual_selected\": " << s.points.virtual_selected
     << ", \"tilted_direct_raw\": " << s.points.tilted_direct_raw
     << ", \"tilted_direct_selected\": " << s.points.tilted_direct_selected
     << ", \"target\": " << s.points.target << ", \"ambiguous\": " << s.points.ambiguous << "}}";
  if (s.misfit.computed) {
    const calib::ModelMisfit& m = s.misfit;
    os << ", \"model_misfit\": {\"flagged\": " << (m.flagged ? "true" : "false")
       << ", \"significant\": " << (m.significant ? "true" : "false")
       << ", \"max_abs_z\": " << Num(m.max_abs_z) << ", \"worst\": " << JsonString(m.worst)
       << ", \"normal_shift_deg\": " << Num(m.normal_shift_rad * kRadToDeg)
       << ", \"offset_shift_mm\": " << Num(m.offset_shift_m * 1e3) << ", \"terms\": {";
    for (std::size_t i = 0; i < m.terms.size(); ++i)
      os << (i ? ", " : "") << JsonString(m.terms[i].name) << ": {\"value\": "
         << Num(m.terms[i].value) << ", \"std\": " << Num(m.terms[i].std)
         << ", \"unit\": " << JsonString(m.terms[i].unit) << "}";
    os << "}}";
  }
  os
     << ", \"solver\": {\"termination\": " << JsonString(geometry::ToString(s.termination))
     << ", \"ransac_inliers\": " << s.ransac_inliers
     << ", \"icp_iterations\": " << s.icp_iterations
     << ", \"outer_iterations\": " << s.outer_iterations
     << ", \"ceres_iterations\": " << s.ceres_iterations
     << ", \"initial_cost\": " << Num(s.initial_cost) << ", \"final_cost\": " << Num(s.final_cost)
     << ", \"seconds\": " << Num(s.seconds) << "}}";
  return os.str();
}

namespace {

double FiniteNumber(const YAML::Node& node, const std::string& path, const std::string& field) {
  if (!node || !node.IsScalar()) throw InputError(path, field, "missing or not a number");
  double v = 0.0;
  try {
    v = node.as<double>();
  } catch (const YAML::Exception&) {
    throw InputError(path, field, "not a number");
  }
  if (!std::isfinite(v)) throw InputError(path, field, "must be finite");
  return v;
}

}  // namespace

LoadedCalibration LoadCalibrationFile(const std::string& path) {
  YAML::Node root;
  try {
    root = YAML::LoadFile(path);
  } catch (const YAML::BadFile&) {
    throw InputError(path, "<file>", "cannot be read");
  } catch (const YAML::Exception& e) {
    throw InputError(path, "<yaml>", e.what());
  }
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
