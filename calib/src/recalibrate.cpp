#include "mirrorcal/calib/recalibrate.hpp"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <random>
#include <sstream>

#include "mirrorcal/calib/capture_problem.hpp"
#include "mirrorcal/calib/sensing_backend.hpp"
#include "mirrorcal/datasets/capture_io.hpp"
#include "mirrorcal/datasets/document.hpp"
#include "mirrorcal/datasets/file_io.hpp"
#include "mirrorcal/datasets/simulated_calibration.hpp"
#include "mirrorcal/datasets/simulator.hpp"
#include "mirrorcal/geometry/error.hpp"

namespace mirrorcal::calib {
namespace {

namespace fs = std::filesystem;
using datasets::JsonString;

constexpr const char* kCurrentName = "current.yaml";

std::string Num(double v, int precision = 6) {
  if (!std::isfinite(v)) return "null";
  std::ostringstream os;
  os << std::setprecision(precision) << v;
  return os.str();
}

std::string ReadBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path, "<file>", "cannot be read");
  std::ostringstream os;
  os << in.rdbuf();
  return os.str();
}

// "2026-12-17T14:33:00Z" -> "20261217T143300Z" (file-name safe).
std::string CompactUtc(const std::string& utc) {
  std::string out;
  for (char c : utc)
    if (c != '-' && c != ':') out += c;
  return out;
}

std::string Seq(int n) {
  std::ostringstream os;
  os << std::setw(6) << std::setfill('0') << n;
  return os.str();
}

// Parses "NNNNNN-<utc>-<tail>.yaml"; false for anything else (temporaries, stray files).
bool ParseEntryName(const std::string& name, int* seq, std::string* utc, std::string* tail) {
  if (name.size() < 12 || name[0] == '.' || name.substr(name.size() - 5) != ".yaml") return false;
  const std::string stem = name.substr(0, name.size() - 5);
  const auto a = stem.find('-');
  if (a != 6) return false;
  for (int i = 0; i < 6; ++i)
    if (!std::isdigit(static_cast<unsigned char>(stem[i]))) return false;
  const auto b = stem.find('-', a + 1);
  if (b == std::string::npos) return false;
  *seq = std::stoi(stem.substr(0, 6));
  *utc = stem.substr(a + 1, b - a - 1);
  *tail = stem.substr(b + 1);
  return true;
}

// The journal record and --json: one datasets::Document printed two ways (the project's one
// serialiser). Doc is a view of one of its objects (the Document's references stay valid while
// keys are added). Numbers are rounded to `precision` significant digits (the journal is read
// by people) and then printed in their shortest round-trip form.
struct Doc {
  datasets::Document* node;

  Doc& Str(const std::string& k, const std::string& v) {
    (*node)[k] = v;
    return *this;
  }
  Doc& Number(const std::string& k, double v, int precision = 6) {
    const std::string s = Num(v, precision);
    (*node)[k] = s == "null" ? v : std::stod(s);
    return *this;
  }
  Doc& Int(const std::string& k, long long v) {
    (*node)[k] = v;
    return *this;
  }
  Doc& Bool(const std::string& k, bool v) {
    (*node)[k] = v;
    return *this;
  }
  Doc Child(const std::string& k) { return Doc{&((*node)[k] = datasets::Document::Object())}; }
};

void AddScore(Doc d, const CalibrationScore& s) {
  d.Bool("ok", s.ok).Str("message", s.message);
  d.Number("residual_rms_mm", s.residual_rms_m * 1e3).Number("residual_median_mm", s.residual_median_m * 1e3);
  d.Number("residual_p95_mm", s.residual_p95_m * 1e3).Int("pairs", s.pairs);
  d.Int("virtual_selected", s.virtual_selected).Number("inlier_ratio", s.inlier_ratio);
  d.Int("structure_points", s.structure_points).Number("structure_support", s.structure_support);
  d.Bool("step_ok", s.step_ok).Number("step_normal_deg", s.step_normal_rad * kRadToDeg);
  d.Number("step_offset_mm", s.step_offset_m * 1e3);
}

void AddChange(Doc d, const CalibrationChange& c) {
  d.Number("normal_angle_deg", c.normal_angle_rad * kRadToDeg);
  d.Number("offset_mm", c.offset_m * 1e3).Number("radius_mm", c.radius_m * 1e3);
  d.Number("working_area_max_mm", c.working_area_max_m * 1e3);
  d.Number("working_area_rms_mm", c.working_area_rms_m * 1e3);
}

void AddJoints(Doc d, const std::vector<datasets::RobotJoints>& robots) {
  for (const datasets::RobotJoints& rj : robots) {
    datasets::Document& q = (*d.node)[rj.robot_id] = datasets::Document::Array();
    for (double v : rj.joints_rad) q.Append(datasets::Document(std::stod(Num(v * kRadToDeg, 8))));
  }
}

void AddPose(Doc d, const PoseChoice& p) {
  d.Str("source", p.source);
  AddJoints(d.Child("stored_joints_deg"), p.stored);
  AddJoints(d.Child("joints_deg"), p.used);
  if (p.measured) {
    Doc m = d.Child("stored_pose_mirror_view");
    m.Int("robot_points_direct", p.stored_points.direct);
    m.Int("robot_points_via_mirror", p.stored_points.reflect);
    m.Number("ratio", p.stored_ratio);
  }
  if (p.searched) {
    Doc s = d.Child("search");
    s.Str("termination", p.search_termination).Number("objective", p.search_objective);
    s.Int("evaluations", p.search_evaluations).Number("seconds", p.search_seconds, 4);
  }
  if (p.checked) {
    Doc m = d.Child("calibration_pose_mirror_view");
    m.Int("robot_points_direct", p.used_points.direct);
    m.Int("robot_points_via_mirror", p.used_points.reflect);
    m.Number("ratio", p.used_ratio);
  }
}

datasets::Document ResultDoc(const RecalibrateResult& r) {
  datasets::Document doc = datasets::Document::Object();
  Doc d{&doc};
  d.Str("schema", "mirrorcal-recalibrate").Int("schema_version", 1);
  d.Str("utc", r.utc).Str("outcome", ToString(r.outcome)).Int("gate", r.gate);
  // success: the night ended as planned (exit 0: unchanged or installed), as in every --json.
  d.Bool("success", ExitCode(r.outcome, r.gate) == 0);
  d.Int("exit_code", ExitCode(r.outcome, r.gate)).Str("reason", r.reason);
  d.Str("current_hash_before", r.current_hash_before).Str("current_hash_after", r.current_hash_after);
  d.Str("installed", r.installed_path);
  if (!r.pose.source.empty()) AddPose(d.Child("pose"), r.pose);
  if (r.drift_checked) AddScore(d.Child("drift_check"), r.drift);
  if (r.calibrated) {
    Doc c = d.Child("calibration");
    const CalibrationSummary& s = r.calibration;
    c.Bool("success", s.success).Str("termination", geometry::ToString(s.termination));
    c.Str("failure_reason", s.failure_reason);
    Doc pl = c.Child("plane");
    pl.Number("n_x", s.plane.n.x(), 12).Number("n_y", s.plane.n.y(), 12);
    pl.Number("n_z", s.plane.n.z(), 12).Number("d_m", s.plane.d, 12);
    c.Number("tilt_radius_mm", s.tilt_radius_m * 1e3).Bool("radius_estimated", s.radius_estimated);
    c.Number("residual_rms_mm", s.residual_rms_m * 1e3).Number("inlier_ratio", s.inlier_ratio);
    c.Number("structure_support", s.structure_support);
    c.Number("normal_std_deg", s.normal_std_rad * kRadToDeg).Number("offset_std_mm", s.offset_std_m * 1e3);
    c.Number("radius_std_mm", s.radius_std_m * 1e3).Number("seconds", s.seconds);
    AddChange(d.Child("change"), r.change);
  }
  if (r.verified) {
    Doc v = d.Child("verification");
    AddScore(v.Child("on_calibration_capture"), r.verify_calibration);
    AddScore(v.Child("on_verification_capture"), r.verify_independent);
    AddChange(v.Child("verification_pull"), r.verify_step);
  }
  if (r.truth_known) AddChange(d.Child("current_vs_truth"), r.current_vs_truth);
  Doc t = d.Child("timings_s");
  for (const StageTime& st : r.timings) t.Number(st.stage, st.seconds, 4);
  return doc;
}

// Max disagreement (rad) of the joint readbacks of `scans` with the first scan's, and a
// description of the worst one.
double JointDisagreement(const std::vector<const datasets::Scan*>& scans, std::string* worst) {
  double max_rad = 0.0;
  if (scans.empty()) return 0.0;
  const datasets::Scan& ref = *scans.front();
  for (std::size_t k = 1; k < scans.size(); ++k) {
    for (const datasets::RobotJoints& rj : scans[k]->robots) {
      const auto it = std::find_if(ref.robots.begin(), ref.robots.end(),
                                   [&](const datasets::RobotJoints& x) { return x.robot_id == rj.robot_id; });
      if (it == ref.robots.end() || it->joints_rad.size() != rj.joints_rad.size()) {
        *worst = "robot " + rj.robot_id + " reported differently across scans";
        return INFINITY;
      }
      for (std::size_t j = 0; j < rj.joints_rad.size(); ++j) {
        const double e = std::abs(rj.joints_rad[j] - it->joints_rad[j]);
        if (e > max_rad) {
          max_rad = e;
          std::ostringstream os;
          os << "robot " << rj.robot_id << " joint " << j + 1 << " differs by "
             << std::setprecision(3) << e * kRadToDeg << " deg between scans";
          *worst = os.str();
        }
      }
    }
  }
  return max_rad;
}

// "" when the capture is usable, else why not (kCaptureFailed).
std::string CheckCapture(const datasets::Capture& c, const datasets::CellConfig& cell,
                         const RecalibrateOptions& o) {
  if (c.scans.size() < 2) return "fewer than two scans (a direct and a reflection scan)";
  bool direct = false;
  for (std::size_t k = 0; k < c.scans.size(); ++k) {
    const datasets::Scan& s = c.scans[k];
    const std::size_t valid = s.CountValid();
    if (valid < static_cast<std::size_t>(o.min_valid_points)) {
      std::ostringstream os;
      os << "scan " << k << " (tilt " << std::setprecision(4) << s.tilt_rad * kRadToDeg
         << " deg) has " << valid << " finite points (need " << o.min_valid_points << ")";
      return os.str();
    }
    if (s.tilt_rad == 0.0 && !direct) {
      direct = true;
      std::vector<double> range;
      range.reserve(valid);
      for (Eigen::Index i = 0; i < s.points.cols(); ++i)
        if (s.points.col(i).allFinite()) range.push_back(s.points.col(i).norm());
      std::nth_element(range.begin(), range.begin() + range.size() / 2, range.end());
      const double median = range[range.size() / 2];
      if (median < cell.sensor.min_range_m || median > cell.sensor.max_range_m) {
        std::ostringstream os;
        os << "the direct scan's median range " << std::setprecision(4) << median
           << " m is outside the sensor's range [" << cell.sensor.min_range_m << ", "
           << cell.sensor.max_range_m << "] m (units not metres?)";
        return os.str();
      }
      // The calibration pose is one where the robot is seen: nothing else in the cell stands
      // above the height threshold (CellConfig::HeightThreshold). Without it only the floor and
      // the box tops remain, horizontal planes that a turn of the mirror about the vertical
      // and a shift along its normal leave in place: such a calibration can be confidently
      // wrong (measured: 0.3 deg off with a reported std of 0.02 deg).
      if (!cell.robots.empty()) {
        const double threshold = cell.HeightThreshold();
        int robot = 0;
        for (Eigen::Index i = 0; i < s.points.cols(); ++i)
          robot += s.points.col(i).allFinite() && cell.HeightAboveFloor(s.points.col(i)) > threshold;
        if (robot < o.min_robot_points) {
          std::ostringstream os;
          os << "the direct scan has " << robot << " points above the robot height threshold ("
             << threshold << " m; need " << o.min_robot_points
             << "): the robot is not at the calibration pose or not in the cell";
          return os.str();
        }
      }
    }
  }
  if (!direct) return "no direct scan (tilt 0)";
  return "";
}

// The cell as the pose search models it: the current calibration as mirror 0 (the nominal
// rectangle moved onto its plane), no displacement of any mirror, the robots at `pose`.
datasets::CellConfig ModelCell(const datasets::CellConfig& cell, const geometry::Plane& plane,
                               const datasets::SceneState& pose) {
  datasets::CellConfig m = cell;
  const geometry::MirrorRectangle rect = RectangleOnPlane(datasets::NominalMirror(cell, 0), plane);
  m.mirrors[0].center_m = rect.center;
  m.mirrors[0].normal = rect.normal;
  m.mirrors[0].width_axis = rect.u;
  for (datasets::MirrorConfig& mc : m.mirrors) mc.displacement = datasets::MirrorDisplacement{};
  for (std::size_t i = 0; i < m.robots.size() && i < pose.robots.size(); ++i)
    std::copy(pose.robots[i].joints_rad.begin(), pose.robots[i].joints_rad.end(), m.robots[i].joints_rad.begin());
  return m;
}

// The direct scan and the first reflection scan of a capture as the pose search's ScanPair.
ScanPair PairOf(const datasets::Capture& c, const std::vector<double>& joints) {
  ScanPair p;
  p.joints_rad = joints;
  bool direct = false, reflection = false;
  for (const datasets::Scan& s : c.scans) {
    if (s.tilt_rad == 0.0 && !direct) p.direct = s, direct = true;
    else if (s.tilt_rad != 0.0 && !reflection) p.reflection = s, reflection = true;
  }
  return p;
}

struct Clock {
  std::chrono::steady_clock::time_point t0 = std::chrono::steady_clock::now();
  double Lap() {
    const auto t = std::chrono::steady_clock::now();
    const double s = std::chrono::duration<double>(t - t0).count();
    t0 = t;
    return s;
  }
};

}  // namespace

// ---------------------------------------------------------------------------------------------

Points3 WorkingAreaPoints(const datasets::CellConfig& cell) {
  const Mat4 T_base_world = cell.T_world_base().inverse();
  const Vec2 lo = cell.boxes.region_min_m, hi = cell.boxes.region_max_m;
  Points3 P(3, 5 * 5 * 3);
  int k = 0;
  for (int i = 0; i < 5; ++i)
    for (int j = 0; j < 5; ++j)
      for (int h = 0; h < 3; ++h) {
        const Vec3 w(lo.x() + (hi.x() - lo.x()) * i / 4.0, lo.y() + (hi.y() - lo.y()) * j / 4.0,
                     0.25 * h);
        P.col(k++) = Apply(T_base_world, w);
      }
  return P;
}

CalibrationChange CompareCalibrations(const geometry::Plane& a_in, double radius_a_m,
                                      const geometry::Plane& b_in, double radius_b_m,
                                      const Points3& working_area) {
  const geometry::Plane a = a_in.Canonical(), b = b_in.Canonical();
  CalibrationChange c;
  c.normal_angle_rad = std::acos(std::clamp(a.n.dot(b.n), -1.0, 1.0));
  c.offset_m = std::abs(a.d - b.d);
  c.radius_m = radius_b_m - radius_a_m;
  const Mat4 E = geometry::ReflectionMatrix(b) * geometry::ReflectionMatrix(a);
  double sum2 = 0.0;
  for (Eigen::Index i = 0; i < working_area.cols(); ++i) {
    const Vec3 X = working_area.col(i);
    const double e = (Apply(E, X) - X).norm();
    c.working_area_max_m = std::max(c.working_area_max_m, e);
    sum2 += e * e;
  }
  if (working_area.cols() > 0) c.working_area_rms_m = std::sqrt(sum2 / working_area.cols());
  return c;
}

const char* ToString(CapturePurpose p) {
  switch (p) {
    case CapturePurpose::kDriftCheck: return "drift-check";
    case CapturePurpose::kCalibration: return "calibration";
    case CapturePurpose::kVerification: return "verification";
  }
  return "?";
}

const char* ToString(SimulatedFault f) {
  switch (f) {
    case SimulatedFault::kNone: return "none";
    case SimulatedFault::kMirrorCovered: return "mirror-covered";
    case SimulatedFault::kRobotMoved: return "robot-moved";
    case SimulatedFault::kRobotMovedSilent: return "robot-moved-silent";
    case SimulatedFault::kEmptyScan: return "empty-scan";
    case SimulatedFault::kNanScan: return "nan-scan";
    case SimulatedFault::kDropout50: return "dropout-50";
    case SimulatedFault::kMillimetres: return "millimetres";
    case SimulatedFault::kRobotAbsent: return "robot-absent";
    case SimulatedFault::kEncoderOffset: return "encoder-offset";
    case SimulatedFault::kMirrorViewBlocked: return "mirror-view-blocked";
  }
  return "?";
}

SimulatedFault ParseSimulatedFault(const std::string& s, const std::string& field) {
  for (SimulatedFault f :
       {SimulatedFault::kNone, SimulatedFault::kMirrorCovered, SimulatedFault::kRobotMoved,
        SimulatedFault::kRobotMovedSilent, SimulatedFault::kEmptyScan, SimulatedFault::kNanScan,
        SimulatedFault::kDropout50, SimulatedFault::kMillimetres, SimulatedFault::kRobotAbsent,
        SimulatedFault::kEncoderOffset, SimulatedFault::kMirrorViewBlocked})
    if (s == ToString(f)) return f;
  throw InputError("<cli>", field,
                   "unknown fault '" + s +
                       "' (none, mirror-covered, robot-moved, robot-moved-silent, empty-scan, "
                       "nan-scan, dropout-50, millimetres, robot-absent, encoder-offset, "
                       "mirror-view-blocked)");
}

std::string SimulatedBackendOptions::Validate() const {
  if (!std::isfinite(drift_deg) || std::abs(drift_deg) > 90.0) return "drift_deg: must be finite, |x| <= 90";
  if (!std::isfinite(drift_mm) || std::abs(drift_mm) > 1000.0) return "drift_mm: must be finite, |x| <= 1000";
  if (decimation < 1 || decimation > 64) return "decimation: must be in [1, 64]";
  if (!std::isfinite(robot_moved_deg) || std::abs(robot_moved_deg) > 90.0)
    return "robot_moved_deg: must be finite, |x| <= 90";
  if (!std::isfinite(encoder_offset_deg) || std::abs(encoder_offset_deg) > 28.0)
    return "encoder_offset_deg: must be finite, |x| <= 28";
  if (!std::isfinite(blocked_margin_m) || blocked_margin_m < 0.0 || blocked_margin_m > 1.0)
    return "blocked_margin_m: must be in [0, 1]";
  return "";
}

SimulatedCaptureBackend::SimulatedCaptureBackend(datasets::CellConfig cell,
                                                 SimulatedBackendOptions options)
    : true_cell_(std::move(cell)), options_(options) {
  ThrowIfInvalid(options_.Validate(), "<options>");
  datasets::ValidateCell(true_cell_, "<cell>");
  if (true_cell_.mirrors.empty()) throw InputError("<cell>", "mirrors", "the cell has no mirror");
  // The drift: a seeded direction, the given magnitudes, on top of the cell's displacement.
  std::mt19937_64 rng(options_.seed * 0x9E3779B97F4A7C15ULL + 17);
  std::uniform_real_distribution<double> uni(0.0, 1.0);
  const double phi = 2.0 * M_PI * uni(rng);
  const double z = 2.0 * uni(rng) - 1.0, az = 2.0 * M_PI * uni(rng);
  const Vec3 dir(std::sqrt(1 - z * z) * std::cos(az), std::sqrt(1 - z * z) * std::sin(az), z);
  datasets::MirrorDisplacement& d = true_cell_.mirrors[0].displacement;
  d.rot_horizontal_rad += options_.drift_deg * kDegToRad * std::cos(phi);
  d.rot_vertical_rad += options_.drift_deg * kDegToRad * std::sin(phi);
  d.translation_m += options_.drift_mm * 1e-3 * dir;
}

std::string SimulatedCaptureBackend::name() const {
  std::ostringstream os;
  os << "simulated (decimation " << options_.decimation << ", drift " << options_.drift_deg
     << " deg / " << options_.drift_mm << " mm, seed " << options_.seed << ", fault "
     << ToString(options_.fault) << ")";
  return os.str();
}

std::optional<geometry::Plane> SimulatedCaptureBackend::TruePlane() const {
  return datasets::TrueMirror(true_cell_, 0).plane().Canonical();
}

datasets::Capture SimulatedCaptureBackend::Capture(CapturePurpose purpose,
                                                   const std::vector<datasets::RobotJoints>& robots,
                                                   const std::vector<double>& tilts_rad) {
  datasets::CellConfig cell = true_cell_;
  for (const datasets::RobotJoints& rj : robots) {
    const auto it = std::find_if(cell.robots.begin(), cell.robots.end(),
                                 [&](const datasets::RobotConfig& c) { return c.id == rj.robot_id; });
    if (it == cell.robots.end())
      throw InputError("<simulated backend>", "robots", "the cell has no robot '" + rj.robot_id + "'");
    if (const std::string e = datasets::JointsWithinLimits(rj.joints_rad); !e.empty())
      throw InputError("<simulated backend>", "robots." + rj.robot_id, e);
    std::copy(rj.joints_rad.begin(), rj.joints_rad.end(), it->joints_rad.begin());
  }
  const int index = captures_++;
  cell.sensor.seed = options_.seed * 1000003ULL + static_cast<std::uint64_t>(index) * 7919ULL + 1;
  datasets::RenderOptions render;
  render.decimation = options_.decimation;
  const bool faulty = options_.fault != SimulatedFault::kNone &&
                      (!options_.fault_purpose || *options_.fault_purpose == purpose);
  const SimulatedFault fault = faulty ? options_.fault : SimulatedFault::kNone;
  if (fault == SimulatedFault::kRobotAbsent) cell.robots.clear();
  if (fault == SimulatedFault::kEncoderOffset)
    cell.tilt.zero_offset_rad += options_.encoder_offset_deg * kDegToRad;
  const datasets::SceneState state = datasets::SceneState::FromCell(cell);
  const bool moved = (fault == SimulatedFault::kRobotMoved || fault == SimulatedFault::kRobotMovedSilent) &&
                     !cell.robots.empty() && purpose != CapturePurpose::kDriftCheck;
  datasets::SceneState moved_state = state;
  if (moved) moved_state.robots[0].joints_rad[0] += options_.robot_moved_deg * kDegToRad;
  const datasets::Simulator sim(cell, state);
  std::unique_ptr<datasets::Simulator> sim_moved;
  if (moved) sim_moved = std::make_unique<datasets::Simulator>(cell, moved_state);

  datasets::Capture out;
  out.cell_name = cell.name;
  std::vector<double> all = {0.0};
  all.insert(all.end(), tilts_rad.begin(), tilts_rad.end());
  for (std::size_t k = 0; k < all.size(); ++k) {
    render.scan_index = k;
    // Robot moved: after the calibration capture's direct scan, and for the whole verification
    // capture (it stays where it went).
    const bool use_moved = moved && (purpose == CapturePurpose::kVerification || k > 0);
    datasets::RenderedScan rs = (use_moved ? *sim_moved : sim).Render(all[k], render);
    if (use_moved && fault == SimulatedFault::kRobotMovedSilent) rs.scan.robots = state.robots;
    Points3& P = rs.scan.points;
    if (fault == SimulatedFault::kMirrorViewBlocked && !true_cell_.robots.empty()) {
      // The blocked volume: robot 0's link capsules at the cell file's joints (the stored
      // pose), inflated. A return via the mirror whose real surface point lies inside is lost.
      const datasets::RobotConfig& robot = true_cell_.robots[0];
      const datasets::RobotFrames f =
          datasets::ForwardKinematics(robot, {robot.joints_rad.begin(), robot.joints_rad.end()},
                                      true_cell_.T_world_base().inverse());
      std::vector<geometry::Plane> planes;
      for (int m = 0; m < static_cast<int>(cell.mirrors.size()); ++m)
        planes.push_back(datasets::TrueMirror(cell, m).plane());
      const Points3 X = datasets::PointsToBase(rs.scan, rs.truth, cell.tilt.True(), planes);
      for (Eigen::Index i = 0; i < P.cols(); ++i) {
        if (!rs.truth.via_mirror[i] || !X.col(i).allFinite()) continue;
        for (int link = 1; link <= datasets::kRobotJoints; ++link) {
          const Vec3 a = f.T_base_link[link].block<3, 1>(0, 3);
          const Vec3 b = f.T_base_link[link + 1].block<3, 1>(0, 3);
          const Vec3 ab = b - a;
          const double t = std::clamp((X.col(i) - a).dot(ab) / std::max(ab.squaredNorm(), 1e-12), 0.0, 1.0);
          if ((X.col(i) - (a + t * ab)).norm() <= robot.link_radii_m[link - 1] + options_.blocked_margin_m) {
            P.col(i).setConstant(std::numeric_limits<double>::quiet_NaN());
            break;
          }
        }
      }
    }
    switch (fault) {
      case SimulatedFault::kMirrorCovered:
        for (Eigen::Index i = 0; i < P.cols(); ++i)
          if (rs.truth.via_mirror[i]) P.col(i).setConstant(std::numeric_limits<double>::quiet_NaN());
        break;
      case SimulatedFault::kEmptyScan:
        if (k > 0) {
          P.resize(3, 0);
          rs.scan.width = 0;
          rs.scan.height = 0;
        }
        break;
      case SimulatedFault::kNanScan:
        for (Eigen::Index i = 0; i < P.cols(); ++i)
          P.col(i).setConstant(i % 3 == 0 ? std::numeric_limits<double>::infinity()
                                          : std::numeric_limits<double>::quiet_NaN());
        break;
      case SimulatedFault::kDropout50: {
        std::mt19937_64 rng(options_.seed * 31 + index * 131 + k);
        for (Eigen::Index i = 0; i < P.cols(); ++i)
          if (rng() & 1ULL) P.col(i).setConstant(std::numeric_limits<double>::quiet_NaN());
        break;
      }
      case SimulatedFault::kMillimetres:
        P *= 1000.0;
        break;
      default:
        break;
    }
    out.scans.push_back(std::move(rs.scan));
  }
  return out;  // no truth: the job must not see it
}

RecordedCaptureBackend::RecordedCaptureBackend(std::string dir, double pose_tolerance_deg)
    : dir_(std::move(dir)), pose_tolerance_deg_(pose_tolerance_deg) {
  if (!(std::isfinite(pose_tolerance_deg_) && pose_tolerance_deg_ > 0.0))
    throw InputError("<options>", "pose_tolerance_deg", "must be finite and > 0");
}
std::string RecordedCaptureBackend::name() const { return "recorded " + dir_; }

namespace {
std::string JointsDeg(const std::vector<double>& q) {
  std::ostringstream os;
  os << std::fixed << std::setprecision(2) << "[";
  for (std::size_t k = 0; k < q.size(); ++k) os << (k ? ", " : "") << q[k] * kRadToDeg;
  os << "] deg";
  return os.str();
}
}  // namespace

datasets::Capture RecordedCaptureBackend::Capture(CapturePurpose purpose,
                                                  const std::vector<datasets::RobotJoints>& robots,
                                                  const std::vector<double>&) {
  const std::string base = ToString(purpose);
  std::vector<fs::path> candidates;
  std::error_code ec;
  const fs::path main_dir = fs::path(dir_) / base;
  if (fs::exists(main_dir, ec)) candidates.push_back(main_dir);
  std::vector<fs::path> others;
  for (const auto& e : fs::directory_iterator(dir_, ec)) {
    const std::string name = e.path().filename().string();
    if (e.is_directory(ec) && name.rfind(base + "-", 0) == 0) others.push_back(e.path());
  }
  std::sort(others.begin(), others.end());
  candidates.insert(candidates.end(), others.begin(), others.end());
  // A missing <purpose>/ with nothing else: the loader's own error names the directory.
  if (candidates.empty()) return datasets::LoadCapture(main_dir.string());
  const double tol = pose_tolerance_deg_ * kDegToRad;
  std::string seen;
  for (const fs::path& dir : candidates) {
    datasets::Capture c = datasets::LoadCapture(dir.string());
    if (c.scans.empty()) return c;  // the job's checks name what is missing
    const datasets::Scan& direct = c.scans.front();
    if (direct.robots.empty()) return c;  // no readbacks: the recording says nothing of the pose
    bool match = true;
    for (const datasets::RobotJoints& want : robots) {
      const auto it = std::find_if(direct.robots.begin(), direct.robots.end(),
                                   [&](const datasets::RobotJoints& x) { return x.robot_id == want.robot_id; });
      if (it == direct.robots.end() || it->joints_rad.size() != want.joints_rad.size()) {
        match = false;
        break;
      }
      for (std::size_t k = 0; k < want.joints_rad.size() && match; ++k)
        match = std::abs(it->joints_rad[k] - want.joints_rad[k]) <= tol;
      if (!match) {
        seen += (seen.empty() ? "" : "; ") + dir.filename().string() + "/ has " + want.robot_id +
                " at " + JointsDeg(it->joints_rad);
        break;
      }
    }
    if (match) return c;
  }
  std::string want;
  for (const datasets::RobotJoints& rj : robots)
    want += (want.empty() ? "" : ", ") + rj.robot_id + " " + JointsDeg(rj.joints_rad);
  throw InputError(main_dir.string(), "robots",
                   "no recorded capture at the requested pose (" + want + ", tolerance " +
                       Num(pose_tolerance_deg_, 3) + " deg): " + seen +
                       "; a recorded backend can only serve the poses it has on disk (record one "
                       "as " + base + "-<name>/)");
}

// ---------------------------------------------------------------------------------------------

StateDirectory::StateDirectory(std::string dir, FileWriter writer)
    : dir_(std::move(dir)), writer_(std::move(writer)) {
  if (!writer_) writer_ = datasets::WriteFileAtomically;
}
std::string StateDirectory::current_path() const { return (fs::path(dir_) / kCurrentName).string(); }
std::string StateDirectory::lock_path() const { return (fs::path(dir_) / "lock").string(); }
std::string StateDirectory::history_dir() const { return (fs::path(dir_) / "history").string(); }
std::string StateDirectory::journal_dir() const { return (fs::path(dir_) / "journal").string(); }

bool StateDirectory::HasCurrent() const {
  std::error_code ec;
  return fs::exists(current_path(), ec);
}

LoadedCalibration StateDirectory::LoadCurrent() const {
  std::error_code ec;
  if (!fs::is_regular_file(current_path(), ec))
    throw InputError(current_path(), "<file>", "missing or not a regular file");
  return LoadCalibrationFile(current_path());
}

std::string StateDirectory::CurrentBytes() const {
  return HasCurrent() ? ReadBytes(current_path()) : std::string();
}

std::vector<HistoryEntry> StateDirectory::History() const {
  std::vector<HistoryEntry> out;
  std::error_code ec;
  if (!fs::is_directory(history_dir(), ec)) return out;
  for (const auto& e : fs::directory_iterator(history_dir(), ec)) {
    HistoryEntry h;
    if (!e.is_regular_file() || !ParseEntryName(e.path().filename().string(), &h.seq, &h.utc, &h.reason))
      continue;
    h.path = e.path().string();
    out.push_back(h);
  }
  std::sort(out.begin(), out.end(), [](const auto& a, const auto& b) { return a.seq < b.seq; });
  const std::string cur = CurrentBytes();
  for (auto it = out.rbegin(); it != out.rend() && !cur.empty(); ++it) {
    if (ReadBytes(it->path) == cur) {
      it->current = true;
      break;
    }
  }
  return out;
}

std::vector<JournalEntry> StateDirectory::Journal() const {
  std::vector<JournalEntry> out;
  std::error_code ec;
  if (!fs::is_directory(journal_dir(), ec)) return out;
  for (const auto& e : fs::directory_iterator(journal_dir(), ec)) {
    JournalEntry j;
    if (!e.is_regular_file() || !ParseEntryName(e.path().filename().string(), &j.seq, &j.utc, &j.outcome))
      continue;
    j.path = e.path().string();
    j.text = ReadBytes(j.path);
    out.push_back(j);
  }
  std::sort(out.begin(), out.end(), [](const auto& a, const auto& b) { return a.seq < b.seq; });
  return out;
}

HistoryEntry StateDirectory::Find(const std::string& id, const std::string& field) const {
  const std::vector<HistoryEntry> h = History();
  auto cur = std::find_if(h.begin(), h.end(), [](const HistoryEntry& e) { return e.current; });
  if (id == "current") {
    if (cur == h.end()) throw InputError("<cli>", field, "no history entry matches current.yaml");
    return *cur;
  }
  if (id == "previous") {
    if (cur == h.end() || cur == h.begin())
      throw InputError("<cli>", field, "no calibration was installed before the current one");
    return *(cur - 1);
  }
  int seq = -1;
  try {
    std::size_t pos = 0;
    seq = std::stoi(id, &pos);
    if (pos != id.size()) seq = -1;
  } catch (const std::exception&) {
    seq = -1;
  }
  for (const HistoryEntry& e : h)
    if (e.seq == seq && seq >= 0) return e;
  throw InputError("<cli>", field,
                   "'" + id + "' is not a history entry of " + dir_ +
                       " (use a sequence number from `mirrorcal calibration history`, current or "
                       "previous)");
}

void StateDirectory::ProbeWritable() const {
  std::error_code ec;
  if (!fs::is_directory(dir_, ec)) throw InputError(dir_, "<state-dir>", "is not a directory");
  for (const std::string& sub : {history_dir(), journal_dir()}) {
    fs::create_directory(sub, ec);
    if (ec) throw InputError(sub, "<state-dir>", "cannot be created: " + ec.message());
  }
  const std::string probe = (fs::path(dir_) / ".write-probe").string();
  writer_(probe, "probe\n");
  fs::remove(probe, ec);
}

std::string StateDirectory::Install(const std::string& yaml, const std::string& reason,
                                    const std::string& utc) const {
  const std::vector<HistoryEntry> h = History();
  const int seq = h.empty() ? 1 : h.back().seq + 1;
  const std::string hist =
      (fs::path(history_dir()) / (Seq(seq) + "-" + CompactUtc(utc) + "-" + reason + ".yaml")).string();
  // History first: when the second write fails, current.yaml is the previous calibration,
  // intact, and the new history entry is removed again; when the job dies between the two, the
  // new one is only an extra history entry that is not marked current.
  writer_(hist, yaml);
  try {
    writer_(current_path(), yaml);
  } catch (...) {
    // Keep history/ as it was: the entry was never installed.
    std::error_code ec;
    fs::remove(hist, ec);
    throw;
  }
  return hist;
}

std::string StateDirectory::Record(const std::string& outcome, const std::string& utc,
                                   const std::string& yaml) const {
  const std::vector<JournalEntry> j = Journal();
  const int seq = j.empty() ? 1 : j.back().seq + 1;
  const std::string path =
      (fs::path(journal_dir()) / (Seq(seq) + "-" + CompactUtc(utc) + "-" + outcome + ".yaml")).string();
  writer_(path, yaml);
  return path;
}

int StateDirectory::RemoveStrayTemporaries() const {
  int n = 0;
  std::error_code ec;
  for (const std::string& d : {dir_, history_dir(), journal_dir()}) {
    if (!fs::is_directory(d, ec)) continue;
    for (const auto& e : fs::directory_iterator(d, ec)) {
      const std::string name = e.path().filename().string();
      if (name.size() > 1 && name[0] == '.' && name.find(".tmp-") != std::string::npos) {
        fs::remove(e.path(), ec);
        n += !ec;
      }
    }
  }
  return n;
}

StateLock::StateLock(const std::string& dir) {
  const std::string path = (fs::path(dir) / "lock").string();
  fd_ = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (fd_ < 0) fd_ = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);  // flock works read-only too
  if (fd_ < 0) throw InputError(path, "<lock>", std::string("cannot be opened: ") + std::strerror(errno));
  locked_ = ::flock(fd_, LOCK_EX | LOCK_NB) == 0;
}

StateLock::~StateLock() {
  if (fd_ >= 0) ::close(fd_);  // releases the lock
}

// ---------------------------------------------------------------------------------------------

std::string RecalibrateOptions::Validate() const {
  auto pos = [](double v) { return std::isfinite(v) && v > 0.0; };
  auto ratio = [](double v) { return std::isfinite(v) && v >= 0.0 && v <= 1.0; };
  if (!pos(drift_max_normal_deg)) return "drift_max_normal_deg: must be finite and > 0";
  if (!pos(drift_max_offset_mm)) return "drift_max_offset_mm: must be finite and > 0";
  if (!pos(drift_max_residual_mm)) return "drift_max_residual_mm: must be finite and > 0";
  if (!ratio(drift_min_inlier_ratio)) return "drift_min_inlier_ratio: must be in [0, 1]";
  if (!ratio(drift_min_structure_support)) return "drift_min_structure_support: must be in [0, 1]";
  if (!pos(max_joint_disagreement_deg)) return "max_joint_disagreement_deg: must be finite and > 0";
  if (!std::isfinite(max_encoder_offset_change_deg))
    return "max_encoder_offset_change_deg: must be finite (<= 0 disables the check)";
  if (min_valid_points < 1) return "min_valid_points: must be >= 1";
  if (min_robot_points < 0) return "min_robot_points: must be >= 0";
  if (!(std::isfinite(min_mirror_robot_ratio) && min_mirror_robot_ratio >= 0.0 &&
        min_mirror_robot_ratio <= 100.0))
    return "min_mirror_robot_ratio: must be in [0, 100] (0 disables the pose search)";
  if (const std::string e = pose_search.Validate(); !e.empty()) return NestedError("pose_search", e);
  if (pose_search_decimation < 1 || pose_search_decimation > 64)
    return "pose_search_decimation: must be in [1, 64]";
  if (!pos(max_residual_mm)) return "max_residual_mm: must be finite and > 0";
  if (!ratio(min_inlier_ratio)) return "min_inlier_ratio: must be in [0, 1]";
  if (!pos(max_normal_std_deg)) return "max_normal_std_deg: must be finite and > 0";
  if (!pos(max_offset_std_mm)) return "max_offset_std_mm: must be finite and > 0";
  if (!pos(max_radius_std_mm)) return "max_radius_std_mm: must be finite and > 0";
  if (!ratio(min_structure_support)) return "min_structure_support: must be in [0, 1]";
  if (!pos(max_change_deg)) return "max_change_deg: must be finite and > 0";
  if (!pos(max_change_mm)) return "max_change_mm: must be finite and > 0";
  if (!(std::isfinite(verify_max_residual_ratio) && verify_max_residual_ratio >= 1.0))
    return "verify_max_residual_ratio: must be finite and >= 1";
  if (!ratio(verify_min_support_ratio)) return "verify_min_support_ratio: must be in [0, 1]";
  if (!pos(verify_max_step_deg)) return "verify_max_step_deg: must be finite and > 0";
  if (!pos(verify_max_step_mm)) return "verify_max_step_mm: must be finite and > 0";
  if (!(std::isfinite(min_install_change_deg) && min_install_change_deg >= 0.0))
    return "min_install_change_deg: must be finite and >= 0";
  if (!(std::isfinite(min_install_change_mm) && min_install_change_mm >= 0.0))
    return "min_install_change_mm: must be finite and >= 0";
  if (const std::string e = calibration.Validate(); !e.empty()) return NestedError("calibration", e);
  if (const std::string e = score.Validate(); !e.empty()) return NestedError("score", e);
  if (const std::string e = reaim.Validate(); !e.empty()) return NestedError("reaim", e);
  return "";
}

const char* ToString(Outcome o) {
  switch (o) {
    case Outcome::kUnchanged: return "unchanged";
    case Outcome::kInstalled: return "installed";
    case Outcome::kCalibrationFailed: return "calibration-failed";
    case Outcome::kBadInput: return "bad-input";
    case Outcome::kCaptureFailed: return "capture-failed";
    case Outcome::kLocked: return "locked";
    case Outcome::kWriteFailed: return "write-failed";
    case Outcome::kRejected: return "rejected";
  }
  return "?";
}

int ExitCode(Outcome o, int gate) {
  switch (o) {
    case Outcome::kUnchanged: return 0;
    case Outcome::kInstalled: return 10;
    case Outcome::kCalibrationFailed: return 1;
    case Outcome::kBadInput: return 2;
    case Outcome::kCaptureFailed: return 4;
    case Outcome::kLocked: return 5;
    case Outcome::kWriteFailed: return 6;
    case Outcome::kRejected: return 20 + gate;
  }
  return 3;
}

std::string HashBytes(const std::string& bytes) {
  std::uint64_t h = 1469598103934665603ULL;
  for (unsigned char c : bytes) {
    h ^= c;
    h *= 1099511628211ULL;
  }
  std::ostringstream os;
  os << "fnv1a64:" << std::hex << std::setw(16) << std::setfill('0') << h;
  return os.str();
}

std::string RecalibrateResultToYaml(const RecalibrateResult& r) { return ResultDoc(r).Yaml(); }
std::string RecalibrateResultToJson(const RecalibrateResult& r) { return ResultDoc(r).Json(); }

namespace {

// The night, without the lock and the journal (RunRecalibration adds both).
void RunNight(const datasets::CellConfig& cell, const std::string& cell_source,
              const StateDirectory& state, CaptureBackend& backend, const RecalibrateOptions& o,
              RecalibrateResult& r) {
  Clock clock;
  auto lap = [&](const std::string& stage) {
    r.timings.push_back({stage, clock.Lap()});
    std::ostringstream os;
    os << "recalibrate: " << stage << " " << std::fixed << std::setprecision(3)
       << r.timings.back().seconds << " s";
    Log(LogLevel::kDebug, os.str());  // the CLI prints all of them in one line at the end
  };
  auto reject = [&](int gate, const std::string& why) {
    r.outcome = Outcome::kRejected;
    r.gate = gate;
    r.reason = "gate " + std::to_string(gate) + ": " + why;
  };

  // State: current.yaml (or --init), writable.
  std::optional<LoadedCalibration> current;
  try {
    if (o.init) {
      if (state.HasCurrent())
        throw InputError(state.current_path(), "<file>",
                         "exists: --init only starts an empty state directory (use rollback to "
                         "restore an earlier calibration)");
    } else {
      if (!state.HasCurrent())
        throw InputError(state.current_path(), "<file>",
                         "missing: run once with --init to calibrate from the cell's nominal model");
      current = state.LoadCurrent();
      // The job writes every calibration to history/ before current.yaml: a current.yaml that
      // matches no entry was edited or damaged outside the job (whatever the loader accepts).
      const auto history = state.History();
      if (std::none_of(history.begin(), history.end(), [](const HistoryEntry& h) { return h.current; }))
        throw InputError(state.current_path(), "<file>",
                         "matches no entry of history/ (edited or damaged outside the job): "
                         "restore one with `mirrorcal calibration rollback`");
    }
  } catch (const InputError& e) {
    r.outcome = Outcome::kBadInput;
    r.reason = e.what();
    return;
  }
  try {
    state.ProbeWritable();
  } catch (const InputError& e) {
    r.outcome = Outcome::kWriteFailed;
    r.reason = std::string("state directory not writable: ") + e.what();
    return;
  }
  lap("load");

  // The stored calibration pose: the joints current.yaml recorded (inputs.robot_joints), else
  // the cell file's.
  datasets::SceneState pose = datasets::SceneState::FromCell(cell);
  r.pose.source = "cell";
  if (current && !current->robot_joints.empty()) {
    for (std::size_t i = 0; i < current->robot_joints.size(); ++i) {
      const datasets::RobotJoints& rj = current->robot_joints[i];
      const std::string field = "inputs.robot_joints[" + std::to_string(i) + "]";
      const auto it = std::find_if(pose.robots.begin(), pose.robots.end(),
                                   [&](const datasets::RobotJoints& x) { return x.robot_id == rj.robot_id; });
      std::string why;
      if (it == pose.robots.end()) why = "robot '" + rj.robot_id + "' is not in the cell";
      else if (rj.joints_rad.size() != it->joints_rad.size()) why = "wrong number of joints";
      else why = datasets::JointsWithinLimits(rj.joints_rad);
      if (!why.empty()) {
        r.outcome = Outcome::kBadInput;
        r.reason = InputError(state.current_path(), field, why + " (the stored calibration pose)").what();
        return;
      }
      it->joints_rad = rj.joints_rad;
    }
    r.pose.source = "stored";
  }
  r.pose.stored = r.pose.used = pose.robots;
  std::vector<double> tilts;
  auto tilts_at = [&](const datasets::SceneState& at) -> bool {
    try {
      tilts = datasets::AutoReflectionTilts(cell, at, 3);
    } catch (const InputError& e) {
      r.outcome = Outcome::kBadInput;
      r.reason = e.what();
      return false;
    }
    if (tilts.size() < 2) {
      r.outcome = Outcome::kBadInput;
      r.reason = "the cell gives fewer than two reflection tilts at the calibration pose";
      return false;
    }
    if (tilts.size() < 3 || tilts[2] == tilts[1] || tilts[2] == tilts[0])
      tilts.resize(2), tilts.push_back(0.5 * (tilts[0] + tilts[1]));
    return true;
  };
  if (!tilts_at(pose)) return;
  const Points3 area = WorkingAreaPoints(cell);
  const double max_joint_rad = o.max_joint_disagreement_deg * kDegToRad;
  std::vector<const datasets::Scan*> night_scans;

  auto capture = [&](CapturePurpose purpose, const std::vector<double>& t,
                     datasets::Capture* out) -> bool {
    try {
      *out = backend.Capture(purpose, pose.robots, t);
    } catch (const InputError& e) {
      r.outcome = Outcome::kCaptureFailed;
      r.reason = std::string(ToString(purpose)) + " capture: " + e.what();
      return false;
    }
    if (const std::string why = CheckCapture(*out, cell, o); !why.empty()) {
      r.outcome = Outcome::kCaptureFailed;
      r.reason = std::string(ToString(purpose)) + " capture: " + why;
      return false;
    }
    return true;
  };
  auto problem_of = [&](const datasets::Capture& c, const char* name) {
    return MakeCalibrationProblem(cell, {c}, 0, "main", name);
  };

  // Gate 1, the tilt encoder: the floor in the direct scan against the current calibration's
  // encoder offset (RecalibrateOptions::max_encoder_offset_change_deg).
  auto encoder_ok = [&](const datasets::Capture& c, const char* name) -> bool {
    if (!(o.max_encoder_offset_change_deg > 0.0)) return true;
    const EncoderOffsetEstimate e = EstimateEncoderOffset(problem_of(c, name));
    if (!e.ok) return true;  // no floor to see: nothing to say (the other gates still apply)
    const double expected = current ? current->encoder_zero_offset_rad : 0.0;
    const double limit = std::max(o.max_encoder_offset_change_deg * kDegToRad, 5.0 * e.std_rad);
    if (std::abs(e.offset_rad - expected) <= limit) return true;
    std::ostringstream os;
    os << std::setprecision(3) << name << " capture: the floor in the direct scan says the tilt "
       << "unit's zero is off by " << e.offset_rad * kRadToDeg << " deg (std "
       << e.std_rad * kRadToDeg << ", " << e.floor_points << " floor points) against "
       << expected * kRadToDeg << " deg in the current calibration (limit " << limit * kRadToDeg
       << " deg): the tilt unit was re-homed or the sensor mount moved; home it again, or "
       << "recalibrate with the encoder offset estimated";
    reject(1, os.str());
    return false;
  };

  // Drift check.
  datasets::Capture drift_capture;
  if (current) {
    if (!capture(CapturePurpose::kDriftCheck, {tilts[0]}, &drift_capture)) return;
    lap("drift-check capture");
    std::vector<const datasets::Scan*> scans;
    for (const auto& s : drift_capture.scans) scans.push_back(&s);
    std::string worst;
    if (JointDisagreement(scans, &worst) > max_joint_rad) {
      reject(1, "drift-check capture: " + worst + " (the robot moved during the capture)");
      return;
    }
    if (!encoder_ok(drift_capture, "drift-check")) return;
    r.drift_checked = true;
    r.drift = ScoreCalibration(problem_of(drift_capture, "drift-check"), current->plane,
                               current->tilt_radius_m, o.calibration, o.score);
    lap("drift check");
    if (!r.drift.ok) {
      r.outcome = Outcome::kCaptureFailed;
      r.reason = "drift check: " + r.drift.message;
      return;
    }
    const CalibrationScore& d = r.drift;
    const bool within = d.step_ok && d.step_normal_rad <= o.drift_max_normal_deg * kDegToRad &&
                        d.step_offset_m <= o.drift_max_offset_mm * 1e-3 &&
                        d.residual_rms_m <= o.drift_max_residual_mm * 1e-3 &&
                        d.inlier_ratio >= o.drift_min_inlier_ratio &&
                        d.structure_support >= o.drift_min_structure_support;
    std::ostringstream os;
    os << std::setprecision(3) << "drift check: pull " << d.step_normal_rad * kRadToDeg
       << " deg / " << d.step_offset_m * 1e3 << " mm, rms " << d.residual_rms_m * 1e3
       << " mm, inliers " << d.inlier_ratio << ", structure support " << d.structure_support;
    if (within) {
      r.outcome = Outcome::kUnchanged;
      r.reason = os.str() + ": within tolerance";
      return;
    }
    Log(LogLevel::kInfo, "recalibrate: " + os.str() + ": beyond tolerance, recalibrating");
  }

  // Calibration capture and Calibrate at `pose` (the stored one first).
  datasets::Capture cal_capture;
  CalibrationProblem problem;
  geometry::Plane nominal_plane;
  double nominal_r = 0.0;
  // The night's calibration of cal_capture: the encoder check, the problem, and the current
  // calibration as the prior start (its plane carries the nominal rectangle, its r the axis).
  auto solve = [&](const char* what) -> bool {
    if (!encoder_ok(cal_capture, what)) return false;
    problem = problem_of(cal_capture, what);
    nominal_plane = problem.nominal_mirror.plane().Canonical();
    nominal_r = problem.nominal_tilt.radius();
    if (current) {
      problem.nominal_mirror = RectangleOnPlane(problem.nominal_mirror, current->plane);
      problem.nominal_tilt.axis_point = Vec3(0.0, 0.0, -current->tilt_radius_m);
    }
    r.calibrated = true;
    r.calibration = Calibrate(problem, o.calibration);
    lap(what);
    return true;
  };
  auto calibrate_at_pose = [&]() -> bool {
    night_scans.clear();
    if (!capture(CapturePurpose::kCalibration, {tilts[0], tilts[1]}, &cal_capture)) return false;
    lap("calibration capture");
    for (const auto& sc : cal_capture.scans) night_scans.push_back(&sc);
    std::string worst;
    if (JointDisagreement(night_scans, &worst) > max_joint_rad) {
      reject(1, "calibration capture: " + worst + " (the robot moved during the capture)");
      return false;
    }
    if (!solve("calibration")) return false;
    if (ShouldReaim(r.calibration, o.calibration, o.reaim)) {
      // The tilts missed the cell, or the free-space gate rejected the plane: aim them through a
      // coarse mirror from this capture, take the calibration capture again and calibrate that
      // (calib/reaim.hpp).
      const CoarseMirror coarse = EstimateMirrorCoarsely(problem, o.calibration, o.reaim);
      std::vector<double> reaimed;
      if (coarse.ok) {
        try {
          reaimed = ReaimedTilts(cell, pose, coarse.plane, o.reaim);
        } catch (const InputError&) {
          reaimed.clear();
        }
      }
      lap("coarse estimate");
      if (!reaimed.empty()) {
        Log(LogLevel::kInfo, "recalibrate: the calibration capture failed (" +
                                 r.calibration.failure_reason +
                                 "): re-aiming through a coarse mirror (" + coarse.message + ")");
        const std::size_t first_scans = cal_capture.scans.size();
        if (!capture(CapturePurpose::kCalibration, reaimed, &cal_capture)) return false;
        lap("re-aimed calibration capture");
        night_scans.resize(night_scans.size() - first_scans);
        for (const auto& s : cal_capture.scans) night_scans.push_back(&s);
        worst.clear();
        if (JointDisagreement(night_scans, &worst) > max_joint_rad) {
          reject(1, "re-aimed calibration capture: " + worst + " (the robot moved during the capture)");
          return false;
        }
        r.reaimed = true;
        if (!solve("re-aimed calibration")) return false;
      }
    }
    return true;
  };
  if (!calibrate_at_pose()) return;

  // The pose (issue 12, step 3): the calibration capture must show the robot through the
  // mirror, N_reflect / N_direct (CountRobotPoints) with the night's new calibration as the
  // mirror (the current one, or the nominal one, when Calibrate failed). Counted with the
  // current calibration instead, a mirror that moved 5 deg pre-reflects the robot's points
  // 0.35 m away and the count says "blocked" for a view that is fine (the first soak run with
  // the check did so, nights 93-99). Without the robot seen through the mirror only the floor
  // and the box tops constrain the plane and the estimate can be confidently wrong (measured
  // with the mirror-view-blocked fault and the check off: 0.45 deg / 34 mm off the truth
  // through every gate). Too little at the stored pose: the pose search picks new joints on
  // the cell model with that calibration as the mirror, and the night starts over there.
  const bool view_checked = !cell.robots.empty() && o.min_mirror_robot_ratio > 0.0;
  const int ri = o.pose_search.robot_index;
  const bool robot_ok = ri >= 0 && ri < static_cast<int>(pose.robots.size());
  // The night's best mirror: the new calibration, else the current one, else the nominal.
  auto night_plane = [&]() -> geometry::Plane {
    return r.calibration.success ? r.calibration.plane : current ? current->plane : nominal_plane;
  };
  auto count_view = [&](PointCount* n) -> double {
    const geometry::Plane plane = night_plane();
    *n = CountRobotPoints(PairOf(cal_capture, pose.robots[ri].joints_rad),
                          ModelCell(cell, plane, pose), o.pose_search.counting);
    return n->direct > 0 ? static_cast<double>(n->reflect) / n->direct : 0.0;
  };
  auto too_little = [&](const PointCount& n, double ratio) {
    std::ostringstream os;
    os << std::setprecision(3) << "calibration capture: at the " << r.pose.source
       << " pose the robot is seen through the mirror too little: " << n.reflect
       << " points against " << n.direct << " direct (ratio " << ratio << ", min "
       << o.min_mirror_robot_ratio << "): the mirror's view of the robot is blocked";
    return os.str();
  };
  if (view_checked && robot_ok) {
    r.pose.measured = r.pose.checked = true;
    r.pose.stored_ratio = r.pose.used_ratio = count_view(&r.pose.stored_points);
    r.pose.used_points = r.pose.stored_points;
    if (r.pose.stored_ratio < o.min_mirror_robot_ratio) {
      const std::string why = too_little(r.pose.stored_points, r.pose.stored_ratio);
      if (!o.search_pose) {
        r.outcome = Outcome::kCaptureFailed;
        r.reason = why + " (the pose search is off)";
        return;
      }
      Log(LogLevel::kInfo, "recalibrate: " + why + ": searching a new pose");
      PoseSearchResult found;
      const geometry::Plane plane = night_plane();
      const datasets::CellConfig model = ModelCell(cell, plane, pose);
      try {
        SimulatorBackendOptions mo;
        mo.decimation = o.pose_search_decimation;
        mo.keep_truth = false;
        mo.robot_index = ri;
        mo.num_threads = std::clamp(o.calibration.threads, 1, 64);
        SimulatorBackend model_backend(model, mo);
        found = RunModelSearch(model_backend, model, pose.robots[ri].joints_rad, o.pose_search);
      } catch (const InputError& e) {
        found.success = false;
        found.termination = e.what();
      }
      lap("pose search");
      r.pose.searched = true;
      r.pose.search_termination = found.termination;
      r.pose.search_objective = found.objective;
      r.pose.search_evaluations = found.objective_evaluations;
      r.pose.search_seconds = found.seconds;
      if (!found.success || found.joints_rad.size() != pose.robots[ri].joints_rad.size()) {
        r.outcome = Outcome::kCaptureFailed;
        r.reason = why + ", and the pose search found no pose (" + found.termination + ")";
        return;
      }
      pose.robots[ri].joints_rad = found.joints_rad;
      r.pose.source = "searched";
      r.pose.used = pose.robots;
      if (!tilts_at(pose)) return;
      if (!calibrate_at_pose()) return;
      r.pose.used_ratio = count_view(&r.pose.used_points);
      if (r.pose.used_ratio < o.min_mirror_robot_ratio) {
        r.outcome = Outcome::kCaptureFailed;
        r.reason = too_little(r.pose.used_points, r.pose.used_ratio);
        return;
      }
    }
  }
  const CalibrationSummary& s = r.calibration;
  r.change = current ? CompareCalibrations(current->plane, current->tilt_radius_m, s.plane,
                                           s.tilt_radius_m, area)
                     : CompareCalibrations(nominal_plane, nominal_r, s.plane, s.tilt_radius_m, area);
  if (!s.success) {
    if (s.termination == geometry::Termination::kResidualTooHigh) {
      reject(2, "calibration: " + s.failure_reason);
    } else {
      r.outcome = Outcome::kCalibrationFailed;
      r.reason = std::string("calibration failed (") + geometry::ToString(s.termination) +
                 "): " + s.failure_reason;
    }
    return;
  }
  std::ostringstream os;
  os << std::setprecision(3);
  if (s.residual_rms_m > o.max_residual_mm * 1e-3 || s.inlier_ratio < o.min_inlier_ratio) {
    os << "residual rms " << s.residual_rms_m * 1e3 << " mm (max " << o.max_residual_mm
       << "), inlier ratio " << s.inlier_ratio << " (min " << o.min_inlier_ratio << ")";
    return reject(2, os.str());
  }
  if (s.normal_std_rad > o.max_normal_std_deg * kDegToRad || s.offset_std_m > o.max_offset_std_mm * 1e-3 ||
      (s.radius_estimated && s.radius_std_m > o.max_radius_std_mm * 1e-3)) {
    os << "std of the normal " << s.normal_std_rad * kRadToDeg << " deg (max " << o.max_normal_std_deg
       << "), offset " << s.offset_std_m * 1e3 << " mm (max " << o.max_offset_std_mm << "), r "
       << s.radius_std_m * 1e3 << " mm (max " << o.max_radius_std_mm << ")";
    return reject(3, os.str());
  }
  if (o.reject_model_misfit && s.misfit.flagged) {
    os << "model check: the model does not fit (" << s.misfit.flagged_term;
    for (const MisfitTerm& t : s.misfit.terms) {
      if (t.name != s.misfit.flagged_term) continue;
      if (t.std == 0.0)  // a share judged against a limit, not a z (free_space_in_front)
        os << " " << t.value << " " << t.unit << ", limit "
           << s.misfit.max_free_space_in_front_percent << " %";
      else
        os << " at " << std::abs(s.misfit.flagged_z) << " std, " << t.value << " " << t.unit
           << ", moving the calibration by " << t.shift_rotation_deg << " deg / "
           << t.shift_translation_mm << " mm";
    }
    os << "): the estimate and its stds do not hold";
    return reject(3, os.str());
  }
  if (s.structure_support < o.min_structure_support) {
    os << "structure support " << s.structure_support << " (min " << o.min_structure_support << ")";
    return reject(4, os.str());
  }
  if (current && !o.accept_large_change &&
      (r.change.normal_angle_rad > o.max_change_deg * kDegToRad ||
       r.change.working_area_max_m > o.max_change_mm * 1e-3)) {
    os << "the mirror moved " << r.change.normal_angle_rad * kRadToDeg << " deg / "
       << r.change.working_area_max_m * 1e3 << " mm at the working area since the current "
       << "calibration (limits " << o.max_change_deg << " deg / " << o.max_change_mm
       << " mm): a finding to inspect; --accept-large-change installs it";
    return reject(5, os.str());
  }

  // Verification on an independent capture.
  datasets::Capture ver_capture;
  if (!capture(CapturePurpose::kVerification, {tilts[2]}, &ver_capture)) {
    const std::string why = r.reason;
    return reject(6, "verification capture unusable: " + why);
  }
  lap("verification capture");
  for (const auto& sc : ver_capture.scans) night_scans.push_back(&sc);
  {
    std::string worst;
    if (JointDisagreement(night_scans, &worst) > max_joint_rad) {
      reject(1, "verification capture: " + worst + " (the robot moved between the captures)");
      return;
    }
  }
  r.verified = true;
  r.verify_calibration = ScoreCalibration(problem_of(cal_capture, "calibration"), s.plane,
                                          s.tilt_radius_m, o.calibration, o.score);
  r.verify_independent = ScoreCalibration(problem_of(ver_capture, "verification"), s.plane,
                                          s.tilt_radius_m, o.calibration, o.score);
  lap("verification");
  const CalibrationScore& a = r.verify_calibration;
  const CalibrationScore& b = r.verify_independent;
  if (b.step_ok)
    r.verify_step = CompareCalibrations(s.plane, s.tilt_radius_m, b.step_plane, s.tilt_radius_m, area);
  const double rms_limit = std::max(o.verify_max_residual_ratio * a.residual_rms_m, a.residual_rms_m + 0.5e-3);
  if (!a.ok || !b.ok || !b.step_ok || b.residual_rms_m > rms_limit ||
      b.structure_support < o.verify_min_support_ratio * a.structure_support ||
      r.verify_step.normal_angle_rad > o.verify_max_step_deg * kDegToRad ||
      r.verify_step.working_area_max_m > o.verify_max_step_mm * 1e-3) {
    os << "the verification capture is not explained as well as the calibration capture: rms "
       << b.residual_rms_m * 1e3 << " vs " << a.residual_rms_m * 1e3 << " mm, structure support "
       << b.structure_support << " vs " << a.structure_support << ", its data pull the plane "
       << r.verify_step.normal_angle_rad * kRadToDeg << " deg / " << r.verify_step.working_area_max_m * 1e3
       << " mm (limits " << o.verify_max_step_deg << " deg / " << o.verify_max_step_mm << " mm)";
    if (!b.ok) os << "; " << b.message;
    return reject(6, os.str());
  }

  // Hysteresis: an estimate that agrees with the current calibration within the limits says
  // nothing new; replacing it would only exchange one noise draw for another.
  if (current && r.change.normal_angle_rad <= o.min_install_change_deg * kDegToRad &&
      r.change.working_area_max_m <= o.min_install_change_mm * 1e-3) {
    r.outcome = Outcome::kUnchanged;
    std::ostringstream keep;
    keep << std::setprecision(3) << "recalibrated, but the new estimate is within "
         << r.change.normal_angle_rad * kRadToDeg << " deg / " << r.change.working_area_max_m * 1e3
         << " mm of the current calibration (limits " << o.min_install_change_deg << " deg / "
         << o.min_install_change_mm << " mm): kept the current one";
    r.reason = keep.str();
    return;
  }

  // Install.
  CalibrationProvenance prov;
  prov.mirrorcal_version = MIRRORCAL_VERSION;
  prov.created_utc = r.utc;
  prov.cell = cell_source;
  prov.captures = {backend.name() + ": calibration capture"};
  prov.capture_hashes = {""};
  prov.robot_joints = pose.robots;  // becomes the stored calibration pose
  const std::string yaml = CalibrationToYaml(s, prov);
  try {
    r.installed_path = state.Install(yaml, current ? "recalibrated" : "initial", r.utc);
  } catch (const InputError& e) {
    r.outcome = Outcome::kWriteFailed;
    r.reason = std::string("install failed, the previous calibration stays current: ") + e.what();
    return;
  }
  lap("install");
  r.outcome = Outcome::kInstalled;
  std::ostringstream done;
  done << std::setprecision(3) << "installed " << fs::path(r.installed_path).filename().string()
       << ": the mirror moved " << r.change.normal_angle_rad * kRadToDeg << " deg / "
       << r.change.working_area_max_m * 1e3 << " mm at the working area";
  r.reason = done.str();
}

}  // namespace

RecalibrateResult RunRecalibration(const datasets::CellConfig& cell, const std::string& cell_source,
                                   const std::string& state_dir, CaptureBackend& backend,
                                   const RecalibrateOptions& o, const FileWriter& writer) {
  RecalibrateResult r;
  r.utc = UtcNow();
  if (const std::string e = o.Validate(); !e.empty()) {
    r.outcome = Outcome::kBadInput;
    r.reason = std::string("<options>: ") + e;
    return r;
  }
  const StateDirectory state(state_dir, writer);
  std::error_code ec;
  if (!fs::is_directory(state_dir, ec)) {
    r.outcome = Outcome::kBadInput;
    r.reason = state_dir + ": field '<state-dir>': is not a directory (create it first)";
    return r;
  }
  std::unique_ptr<StateLock> lock;
  try {
    lock = std::make_unique<StateLock>(state_dir);
  } catch (const InputError& e) {
    r.outcome = Outcome::kWriteFailed;
    r.reason = e.what();
    return r;
  }
  if (!lock->locked()) {
    r.outcome = Outcome::kLocked;
    r.reason = "another job holds " + state.lock_path();
    return r;
  }
  const int strays = state.RemoveStrayTemporaries();
  if (strays > 0)
    Log(LogLevel::kWarning, "recalibrate: removed " + std::to_string(strays) +
                                " temporary file(s) an interrupted run left in " + state_dir);
  try {
    r.current_hash_before = state.HasCurrent() ? HashBytes(state.CurrentBytes()) : "";
  } catch (const InputError& e) {
    r.outcome = Outcome::kBadInput;
    r.reason = e.what();
    return r;
  }
  RunNight(cell, cell_source, state, backend, o, r);
  try {
    r.current_hash_after = state.HasCurrent() ? HashBytes(state.CurrentBytes()) : "";
    if (const auto truth = backend.TruePlane(); truth && state.HasCurrent()) {
      const LoadedCalibration now = state.LoadCurrent();
      r.truth_known = true;
      r.current_vs_truth = CompareCalibrations(*truth, now.tilt_radius_m, now.plane,
                                               now.tilt_radius_m, WorkingAreaPoints(cell));
    }
  } catch (const InputError&) {
    // current.yaml unreadable: already the night's reason (kBadInput).
  }
  // The journal: every run the lock admitted and that can write (one record, written once).
  if (r.outcome != Outcome::kWriteFailed && fs::is_directory(state.journal_dir(), ec)) {
    try {
      r.journal_path = state.Record(ToString(r.outcome), r.utc, RecalibrateResultToYaml(r));
    } catch (const InputError& e) {
      if (r.outcome == Outcome::kUnchanged) {
        r.outcome = Outcome::kWriteFailed;
        r.reason = std::string("the check passed but cannot be recorded: ") + e.what();
      } else {
        Log(LogLevel::kWarning, std::string("recalibrate: journal not written: ") + e.what());
      }
    }
  }
  return r;
}

Outcome RollbackCalibration(const std::string& state_dir, const std::string& id,
                            std::string* message, const FileWriter& writer) {
  const StateDirectory state(state_dir, writer);
  std::error_code ec;
  if (!fs::is_directory(state_dir, ec)) {
    *message = state_dir + ": field '<state-dir>': is not a directory";
    return Outcome::kBadInput;
  }
  std::unique_ptr<StateLock> lock;
  try {
    lock = std::make_unique<StateLock>(state_dir);
  } catch (const InputError& e) {
    *message = e.what();
    return Outcome::kWriteFailed;
  }
  if (!lock->locked()) {
    *message = "another job holds " + state.lock_path();
    return Outcome::kLocked;
  }
  HistoryEntry target;
  std::string bytes;
  try {
    target = state.Find(id, "--to");
    LoadCalibrationFile(target.path);  // it must still be a valid calibration
    bytes = ReadBytes(target.path);
  } catch (const InputError& e) {
    *message = e.what();
    return Outcome::kBadInput;
  }
  RecalibrateResult r;
  r.utc = UtcNow();
  try {
    r.current_hash_before = state.HasCurrent() ? HashBytes(state.CurrentBytes()) : "";
    r.installed_path = state.Install(bytes, "rollback-to-" + Seq(target.seq), r.utc);
    r.current_hash_after = HashBytes(bytes);
    r.outcome = Outcome::kInstalled;
    r.reason = "rolled back to history entry " + Seq(target.seq);
    state.Record("rollback", r.utc, RecalibrateResultToYaml(r));
  } catch (const InputError& e) {
    *message = std::string("rollback failed, current.yaml unchanged unless it says otherwise: ") + e.what();
    return Outcome::kWriteFailed;
  }
  *message = r.reason + " (" + fs::path(r.installed_path).filename().string() + ")";
  return Outcome::kInstalled;
}

}  // namespace mirrorcal::calib
