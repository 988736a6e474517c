// Pose-selection and mirror-angle studies (study.hpp, docs/studies.md).
#include "mirrorcal/datasets/random.hpp"
#include "mirrorcal/pipeline/study.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <optional>
#include <sstream>
#include <thread>

#include "mirrorcal/datasets/simulator.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/metrics.hpp"
#include "mirrorcal/pipeline/capture_problem.hpp"
#include "mirrorcal/pipeline/eval_set.hpp"
#include "mirrorcal/pipeline/sensing_backend.hpp"

namespace mirrorcal::pipeline {
namespace {

constexpr double kDeg = M_PI / 180.0;
constexpr const char* kOpt = "<options>";

// Counter-based hashing (SplitMix64 finaliser, Steele, Lea, Flood 2014) over FNV-1a of names:
// a run's seeds are pure functions of the study seed and the run's parameters.
using datasets::Mix64;
std::uint64_t Key(std::uint64_t a, std::uint64_t b) { return datasets::HashCombine(a, b); }
std::uint64_t Fnv1a(const std::string& s) {
  std::uint64_t h = 0xcbf29ce484222325ULL;
  for (unsigned char c : s) {
    h ^= c;
    h *= 0x100000001b3ULL;
  }
  return h;
}
// Joints and angles enter the hash quantised (micro-radians, milli-degrees), so a pose read
// back from its printed form hashes the same.
std::uint64_t Quantised(double v, double scale) {
  return static_cast<std::uint64_t>(static_cast<std::int64_t>(std::llround(v * scale)));
}

std::string Fmt(double v, int decimals) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", decimals, v);
  return buf;
}
std::string Exact(double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}
// Rounds to what Fmt(v, decimals) prints, so that records survive a write/read unchanged.
double Round(double v, int decimals) {
  if (!std::isfinite(v)) return v;
  return std::strtod(Fmt(v, decimals).c_str(), nullptr);
}

std::string Join(const std::vector<std::string>& v, char sep) {
  std::string s;
  for (std::size_t i = 0; i < v.size(); ++i) s += (i ? std::string(1, sep) : "") + v[i];
  return s;
}
std::vector<std::string> Split(const std::string& s, char sep) {
  std::vector<std::string> out;
  if (s.empty()) return out;
  std::string cur;
  for (char c : s) {
    if (c == sep) {
      out.push_back(cur);
      cur.clear();
    } else {
      cur += c;
    }
  }
  out.push_back(cur);
  return out;
}
std::string JointsDeg(const std::vector<double>& q) {
  std::vector<std::string> parts;
  for (double v : q) parts.push_back(Fmt(v / kDeg, 4));
  return Join(parts, ';');
}
std::string AngleTag(double deg) { return (deg >= 0 ? "+" : "") + Fmt(deg, 3); }
// Termination strings go into CSV cells unquoted.
std::string Clean(std::string s) {
  for (char& c : s)
    if (c == ',' || c == '\n' || c == '"' || c == '\r' || c == '\\') c = ';';
  return s;
}

std::vector<double> StudyAngles(const StudyOptions& o) {
  if (o.kind == StudyKind::kPoses) return {o.displacement_deg};
  return o.angles_deg;
}

// ---------------------------------------------------------------------------------------------
// Poses

// N_points and the predicted information of a pose in the cell, from a fresh backend (so the
// value does not depend on what was sensed before).
void MeasurePose(const datasets::CellConfig& cell, const StudyOptions& o, StudyPose& pose) {
  SimulatorBackendOptions so;
  so.decimation = o.search_decimation;
  so.num_threads = o.render_threads;
  SimulatorBackend backend(cell, so);
  const ScanPair pair = backend.Sense(pose.joints_rad);
  pose.points = CountRobotPoints(pair, cell, o.counting);
  InformationOptions io;
  io.counting = o.counting;
  pose.information = PredictInformation(pair, cell, io);
  pose.floor_clearance_m = FloorClearance(cell, 0, pose.joints_rad);
}

datasets::CellConfig DisplacedCell(const datasets::CellConfig& cell, double angle_deg) {
  datasets::CellConfig c = cell;
  c.mirrors.at(0).displacement = datasets::MirrorDisplacement{};
  c.mirrors.at(0).displacement.rot_horizontal_rad = angle_deg * kDeg;
  return c;
}

double Median(std::vector<double> v) {
  if (v.empty()) return std::nan("");
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

}  // namespace

// ---------------------------------------------------------------------------------------------

const char* ToString(StudyKind k) { return k == StudyKind::kPoses ? "poses" : "mirror-angle"; }

StudyKind ParseStudyKind(const std::string& s, const std::string& field) {
  if (s == "poses") return StudyKind::kPoses;
  if (s == "mirror-angle") return StudyKind::kMirrorAngle;
  throw InputError(kOpt, field, "'" + s + "' is not a study (poses, mirror-angle)");
}

StudyMethod ParseStudyMethod(const std::string& name, const std::string& field) {
  if (name == "rigid") return {name, calib::Method::kRigid, calib::PointSelection::kRobotOnly};
  if (name == "constrained-robot")
    return {name, calib::Method::kConstrained, calib::PointSelection::kRobotOnly};
  if (name == "constrained")
    return {name, calib::Method::kConstrained, calib::PointSelection::kStaticSurfaces};
  throw InputError(kOpt, field,
                   "'" + name + "' is not a method (rigid, constrained-robot, constrained)");
}

bool IsSearchPoseName(const std::string& n) {
  return n == "alg1" || n == "nlopt-points" || n == "nlopt-info";
}

std::vector<std::string> StudyOptions::EffectivePoses() const {
  if (!poses.empty()) return poses;
  if (kind == StudyKind::kMirrorAngle) return {"pose4", "alg1"};
  std::vector<std::string> out;
  for (int k = 1; k <= random_poses; ++k) out.push_back("pose" + std::to_string(k));
  for (const auto& s : searches) out.push_back(s);
  return out;
}

void StudyOptions::Validate() const {
  auto require = [](bool ok, const char* field, const std::string& why) {
    if (!ok) throw InputError(kOpt, field, why);
  };
  require(runs >= 1 && runs <= 100000, "runs", "must be in [1, 100000]");
  require(decimation >= 1 && decimation <= 64, "decimation", "must be in [1, 64]");
  require(search_decimation >= 1 && search_decimation <= 64, "search_decimation",
          "must be in [1, 64]");
  require(reflection_tilts >= 1 && reflection_tilts <= 8, "reflection_tilts", "must be in [1, 8]");
  require(!methods.empty(), "methods", "must name at least one method");
  for (std::size_t i = 0; i < methods.size(); ++i) {
    ParseStudyMethod(methods[i], "methods");
    for (std::size_t j = 0; j < i; ++j)
      require(methods[i] != methods[j], "methods", "'" + methods[i] + "' is listed twice");
  }
  require(random_poses >= 0 && random_poses <= 100, "random_poses", "must be in [0, 100]");
  for (const auto& s : searches)
    require(IsSearchPoseName(s), "searches", "'" + s + "' is not alg1, nlopt-points, nlopt-info");
  const std::vector<std::string> eff = EffectivePoses();
  require(!eff.empty(), "poses", "no pose to study");
  for (std::size_t i = 0; i < eff.size(); ++i) {
    const std::string& p = eff[i];
    bool ok = IsSearchPoseName(p);
    if (!ok && p.rfind("pose", 0) == 0 && p.size() > 4 &&
        p.find_first_not_of("0123456789", 4) == std::string::npos) {
      const int k = std::atoi(p.c_str() + 4);
      ok = k >= 1 && k <= random_poses;
    }
    require(ok, "poses",
            "'" + p + "' is not pose1..pose" + std::to_string(random_poses) +
                ", alg1, nlopt-points or nlopt-info");
    for (std::size_t j = 0; j < i; ++j)
      require(eff[j] != p, "poses", "'" + p + "' is listed twice");
  }
  require(min_reflect_points >= 1, "min_reflect_points", "must be >= 1");
  require(std::isfinite(floor_margin_m) && floor_margin_m >= 0.0, "floor_margin_m", "must be >= 0");
  require(max_pose_attempts >= 1, "max_pose_attempts", "must be >= 1");
  require(alg1_samples >= 2 && alg1_samples <= 1000, "alg1_samples", "must be in [2, 1000]");
  require(nlopt_max_evaluations >= 2, "nlopt_max_evaluations", "must be >= 2");
  const std::string c = counting.Validate();
  require(c.empty(), "counting", c);
  require(std::isfinite(displacement_deg) && std::abs(displacement_deg) <= 30.0, "displacement_deg",
          "must be in [-30, 30] degrees");
  require(!angles_deg.empty(), "angles_deg", "must hold at least one angle");
  for (std::size_t i = 0; i < angles_deg.size(); ++i) {
    require(std::isfinite(angles_deg[i]) && std::abs(angles_deg[i]) <= 30.0, "angles_deg",
            "every angle must be in [-30, 30] degrees");
    for (std::size_t j = 0; j < i; ++j)
      require(std::abs(angles_deg[i] - angles_deg[j]) >= 5e-4, "angles_deg",
              "angle " + Fmt(angles_deg[i], 3) + " is listed twice");
  }
  require(std::isfinite(converge_rotation_deg) && converge_rotation_deg > 0.0,
          "converge_rotation_deg", "must be > 0");
  require(std::isfinite(converge_translation_mm) && converge_translation_mm > 0.0,
          "converge_translation_mm", "must be > 0");
  require(shard_count >= 1, "shard_count", "must be >= 1");
  require(shard_index >= 1 && shard_index <= shard_count, "shard_index",
          "must be in [1, shard_count]");
  require(jobs >= 1 && jobs <= 256, "jobs", "must be in [1, 256]");
  require(render_threads >= 1 && render_threads <= 256, "render_threads", "must be in [1, 256]");
}

std::string StudyOptions::ConfigText() const {
  std::vector<std::string> angles;
  for (double a : angles_deg) angles.push_back(Exact(a));
  std::ostringstream os;
  os << "study=" << ToString(kind) << "\n"
     << "seed=" << seed << "\n"
     << "runs=" << runs << "\n"
     << "decimation=" << decimation << "\n"
     << "search_decimation=" << search_decimation << "\n"
     << "reflection_tilts=" << reflection_tilts << "\n"
     << "methods=" << Join(methods, ',') << "\n"
     << "random_poses=" << random_poses << "\n"
     << "searches=" << Join(searches, ',') << "\n"
     << "poses=" << Join(poses, ',') << "\n"
     << "min_reflect_points=" << min_reflect_points << "\n"
     << "floor_margin_m=" << Exact(floor_margin_m) << "\n"
     << "max_pose_attempts=" << max_pose_attempts << "\n"
     << "alg1_samples=" << alg1_samples << "\n"
     << "nlopt_max_evaluations=" << nlopt_max_evaluations << "\n"
     << "alpha=" << Exact(counting.alpha) << "\n"
     << "height_threshold_m=" << Exact(counting.height_threshold_m) << "\n"
     << "mirror_margin_m=" << Exact(counting.mirror_margin_m) << "\n"
     << "displacement_deg=" << Exact(displacement_deg) << "\n"
     << "angles_deg=" << Join(angles, ',') << "\n"
     << "converge_rotation_deg=" << Exact(converge_rotation_deg) << "\n"
     << "converge_translation_mm=" << Exact(converge_translation_mm) << "\n";
  return os.str();
}

// ---------------------------------------------------------------------------------------------

std::vector<StudyPose> ResolveStudyPoses(const datasets::CellConfig& cell_in, const StudyOptions& o,
                                         const StudyProgress& progress) {
  o.Validate();
  if (cell_in.robots.empty()) throw InputError("<cell>", "robots", "the cell has no robot");
  if (cell_in.mirrors.empty()) throw InputError("<cell>", "mirrors", "the cell has no mirror");
  // "The cell" the poses are found in: the mirror displaced as in the poses study (Algorithm 1
  // senses it); the searches on the digital twin use the nominal cell.
  const datasets::CellConfig cell = DisplacedCell(cell_in, o.displacement_deg);
  const datasets::CellConfig twin = DisplacedCell(cell_in, 0.0);
  const std::vector<std::string> wanted = o.EffectivePoses();
  const bool need_random = std::any_of(wanted.begin(), wanted.end(),
                                       [](const std::string& n) { return !IsSearchPoseName(n); });
  using Clock = std::chrono::steady_clock;
  std::map<std::string, StudyPose> found;

  if (need_random) {
    const std::vector<datasets::BoxPlacement> boxes = datasets::PlaceBoxes(cell);
    std::vector<StudyPose> random;
    for (int k = 0; k < o.random_poses; ++k) {
      const auto t0 = Clock::now();
      StudyPose pose;
      pose.source = "random";
      bool ok = false;
      for (int a = 0; a < o.max_pose_attempts && !ok; ++a) {
        const std::uint64_t s =
            Key(Key(Key(o.seed, Fnv1a("random-pose")), static_cast<std::uint64_t>(k)),
                static_cast<std::uint64_t>(a));
        pose.attempts = a + 1;
        // Uniform within the limits, clear of the floor, the boxes and the base.
        const auto q = RandomArmPose(cell, boxes, s, 0, o.floor_margin_m, 1000);
        if (!q || FloorClearance(cell, 0, *q) < o.floor_margin_m) continue;
        pose.joints_rad = *q;
        try {
          MeasurePose(cell, o, pose);
        } catch (const InputError&) {
          continue;  // no reflection tilt reaches the arm
        }
        ok = pose.points.reflect >= o.min_reflect_points;
      }
      if (!ok)
        throw InputError(kOpt, "max_pose_attempts",
                         "no random pose visible through the mirror (N_reflect >= " +
                             std::to_string(o.min_reflect_points) + ") in " +
                             std::to_string(o.max_pose_attempts) + " attempts");
      pose.seconds = std::chrono::duration<double>(Clock::now() - t0).count();
      random.push_back(pose);
      if (progress) progress(-1, 0, "random pose " + std::to_string(k + 1));
    }
    // Pose 1..N in ascending N_points (ties: draw order), as the paper's figure reads.
    std::stable_sort(random.begin(), random.end(), [](const StudyPose& a, const StudyPose& b) {
      return a.points.n_points < b.points.n_points;
    });
    for (std::size_t k = 0; k < random.size(); ++k) {
      random[k].name = "pose" + std::to_string(k + 1);
      found[random[k].name] = random[k];
    }
  }

  const std::vector<double> q0(cell.robots[0].joints_rad.begin(), cell.robots[0].joints_rad.end());
  for (const std::string& name : wanted) {
    if (!IsSearchPoseName(name)) continue;
    const auto t0 = Clock::now();
    SimulatorBackendOptions so;
    so.decimation = o.search_decimation;
    so.num_threads = o.render_threads;
    PoseSearchResult res;
    if (name == "alg1") {
      SimulatorBackend backend(cell, so);
      Algorithm1Options ao;
      ao.samples_per_joint = o.alg1_samples;
      ao.counting = o.counting;
      ao.floor_margin_m = o.floor_margin_m;
      ao.predict_information = false;
      res = RunAlgorithm1(backend, cell, q0, ao);
    } else {
      SimulatorBackend backend(twin, so);
      ModelSearchOptions mo;
      mo.criterion =
          name == "nlopt-points" ? SearchCriterion::kPoints : SearchCriterion::kLogDetInformation;
      mo.max_evaluations = o.nlopt_max_evaluations;
      mo.seed = o.seed;
      mo.counting = o.counting;
      mo.information.counting = o.counting;
      mo.floor_margin_m = o.floor_margin_m;
      res = RunModelSearch(backend, twin, q0, mo);
    }
    if (!res.success)
      throw InputError(kOpt, "poses", name + ": the pose search failed (" + res.termination + ")");
    StudyPose pose;
    pose.name = name;
    pose.source = name;
    pose.joints_rad = res.joints_rad;
    pose.captures_spent = res.captures_spent;
    pose.model_evaluations = res.model_evaluations;
    MeasurePose(cell, o, pose);
    pose.seconds = std::chrono::duration<double>(Clock::now() - t0).count();
    found[name] = pose;
    if (progress) progress(-1, 0, "search " + name);
  }

  std::vector<StudyPose> out;
  for (const std::string& name : wanted) out.push_back(found.at(name));
  return out;
}

std::vector<StudyRun> PlanStudyRuns(const StudyOptions& o, const std::vector<StudyPose>& poses) {
  std::vector<StudyRun> plan;
  int group = 0;
  for (const StudyPose& pose : poses) {
    std::uint64_t pose_key = Fnv1a("pose");
    for (double q : pose.joints_rad) pose_key = Key(pose_key, Quantised(q, 1e6));
    for (double angle : StudyAngles(o)) {
      for (int rep = 0; rep < o.runs; ++rep, ++group) {
        const std::uint64_t capture_seed =
            Key(Key(Key(o.seed, pose_key), Quantised(angle, 1e3)), static_cast<std::uint64_t>(rep));
        for (const std::string& m : o.methods) {
          StudyRun r;
          r.index = static_cast<int>(plan.size());
          r.group = group;
          r.pose = pose.name;
          r.joints_rad = pose.joints_rad;
          r.angle_deg = angle;
          r.method = m;
          r.repetition = rep;
          r.capture_seed = capture_seed;
          r.run_seed = Key(capture_seed, Fnv1a(m));
          r.id = pose.name + "/" + AngleTag(angle) + "/" + m + "/r" + std::to_string(rep);
          plan.push_back(r);
        }
      }
    }
  }
  return plan;
}

bool InShard(const StudyRun& run, int shard_index, int shard_count) {
  MIRRORCAL_CHECK(shard_count >= 1 && shard_index >= 1 && shard_index <= shard_count,
                  "bad shard " << shard_index << "/" << shard_count);
  return run.group % shard_count == shard_index - 1;
}

std::vector<StudyRecord> ExecuteStudyGroup(const datasets::CellConfig& cell_in,
                                           const StudyOptions& o, const std::vector<StudyRun>& runs,
                                           double n_points) {
  MIRRORCAL_CHECK(!runs.empty(), "empty group");
  for (const StudyRun& r : runs)
    MIRRORCAL_CHECK(r.group == runs[0].group && r.capture_seed == runs[0].capture_seed,
                    "runs of different capture groups");
  using Clock = std::chrono::steady_clock;
  const auto t0 = Clock::now();
  datasets::CellConfig cell = cell_in;
  cell.mirrors.at(0).displacement = datasets::MirrorDisplacement{};
  for (int k = 0; k < datasets::kRobotJoints; ++k)
    cell.robots.at(0).joints_rad[k] = runs[0].joints_rad.at(k);
  datasets::MirrorDisplacement disp;
  disp.rot_horizontal_rad = runs[0].angle_deg * kDeg;

  std::vector<StudyRecord> out(runs.size());
  for (std::size_t i = 0; i < runs.size(); ++i) {
    out[i].run = runs[i];
    out[i].n_points = Round(n_points, 1);
  }
  std::optional<SimulatedCalibration> sim;
  std::optional<calib::CalibrationProblem> problem;
  std::string setup_failure;
  try {
    datasets::CellConfig displaced = cell;
    displaced.mirrors[0].displacement = disp;
    const std::vector<double> tilts = AutoReflectionTilts(
        displaced, datasets::SceneState::FromCell(displaced), o.reflection_tilts);
    datasets::RenderOptions ro;
    ro.decimation = o.decimation;
    ro.num_threads = o.render_threads;
    sim = SimulateCalibration(cell, disp, tilts, runs[0].capture_seed, ro);
    problem = MakeCalibrationProblem(sim->cell, {sim->capture});
  } catch (const InputError& e) {
    setup_failure = "no_capture";
    Log(LogLevel::kWarning, "study: " + runs[0].id + ": " + e.what());
  }
  const double render_s = std::chrono::duration<double>(Clock::now() - t0).count();

  for (std::size_t i = 0; i < runs.size(); ++i) {
    StudyRecord& rec = out[i];
    const auto t1 = Clock::now();
    if (!problem) {
      rec.termination = setup_failure;
    } else {
      const StudyMethod m = ParseStudyMethod(runs[i].method);
      calib::CalibrationOptions co;
      co.method = m.method;
      co.selection = m.selection;
      co.seed = runs[i].run_seed;
      co.threads = 1;
      const calib::CalibrationSummary s = calib::Calibrate(*problem, co);
      const geometry::MirrorError err = geometry::ComputeMirrorError(s.plane, sim->true_plane);
      rec.success = s.success;
      rec.termination =
          Clean(s.termination.empty() ? (s.success ? "converged" : "failed") : s.termination);
      rec.failure_reason = Clean(s.failure_reason);
      rec.rotation_deg = Round(err.rotation_rad / kDeg, 6);
      rec.translation_mm = Round(err.translation_m * 1e3, 6);
      rec.normal_deg = Round(err.normal_angle_rad / kDeg, 6);
      rec.offset_mm = Round(err.offset_m * 1e3, 6);
      rec.radius_mm = Round(s.tilt_radius_m * 1e3, 6);
      rec.radius_error_mm = Round((s.tilt_radius_m - sim->true_radius_m) * 1e3, 6);
      rec.virtual_points = s.points.virtual_selected;
      rec.inliers = s.inliers;
      rec.residual_rms_mm = Round(s.residual_rms_m * 1e3, 6);
      rec.converged = rec.success && rec.rotation_deg < o.converge_rotation_deg &&
                      rec.translation_mm < o.converge_translation_mm;
    }
    // The shared render is charged to the group's runs in equal parts.
    rec.seconds = std::chrono::duration<double>(Clock::now() - t1).count() +
                  render_s / static_cast<double>(runs.size());
  }
  return out;
}

StudyResult RunStudy(const datasets::CellConfig& cell, const StudyOptions& o,
                     const StudyProgress& progress) {
  o.Validate();
  const auto t0 = std::chrono::steady_clock::now();
  StudyResult result;
  result.options = o;
  result.cell_name = cell.name;
  {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%016llx",
                  static_cast<unsigned long long>(Fnv1a(datasets::CellToYaml(cell))));
    result.cell_hash = buf;
  }
  result.poses = ResolveStudyPoses(cell, o, progress);
  const std::vector<StudyRun> plan = PlanStudyRuns(o, result.poses);
  result.planned_runs = static_cast<int>(plan.size());
  std::map<std::string, double> n_points;
  for (const StudyPose& p : result.poses) n_points[p.name] = p.points.n_points;

  std::vector<std::vector<StudyRun>> groups;
  for (const StudyRun& r : plan) {
    if (!InShard(r, o.shard_index, o.shard_count)) continue;
    if (groups.empty() || groups.back()[0].group != r.group) groups.emplace_back();
    groups.back().push_back(r);
  }
  int total = 0;
  for (const auto& g : groups) total += static_cast<int>(g.size());

  std::vector<std::vector<StudyRecord>> done(groups.size());
  std::atomic<std::size_t> next{0};
  std::mutex mu;
  int finished = 0;
  std::exception_ptr error;
  auto worker = [&] {
    for (;;) {
      const std::size_t g = next.fetch_add(1);
      if (g >= groups.size()) return;
      {
        std::lock_guard<std::mutex> lock(mu);
        if (error) return;
      }
      try {
        done[g] = ExecuteStudyGroup(cell, o, groups[g], n_points.at(groups[g][0].pose));
        std::lock_guard<std::mutex> lock(mu);
        finished += static_cast<int>(done[g].size());
        if (progress) progress(finished, total, groups[g][0].id);
      } catch (...) {
        std::lock_guard<std::mutex> lock(mu);
        if (!error) error = std::current_exception();
        return;
      }
    }
  };
  const int n_threads = std::max(1, std::min<int>(o.jobs, static_cast<int>(groups.size())));
  std::vector<std::thread> threads;
  for (int t = 1; t < n_threads; ++t) threads.emplace_back(worker);
  worker();
  for (auto& t : threads) t.join();
  if (error) std::rethrow_exception(error);
  for (auto& g : done)
    for (auto& r : g) result.records.push_back(std::move(r));
  std::sort(result.records.begin(), result.records.end(),
            [](const StudyRecord& a, const StudyRecord& b) { return a.run.index < b.run.index; });
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return result;
}

std::vector<StudySummaryRow> SummarizeStudy(const StudyResult& result) {
  const StudyOptions& o = result.options;
  std::vector<StudySummaryRow> rows;
  for (const StudyPose& pose : result.poses) {
    for (double angle : StudyAngles(o)) {
      for (const std::string& m : o.methods) {
        StudySummaryRow row;
        row.pose = pose.name;
        row.angle_deg = angle;
        row.method = m;
        row.n_points = Round(pose.points.n_points, 1);
        std::vector<double> rot, tr;
        for (const StudyRecord& r : result.records) {
          if (r.run.pose != pose.name || r.run.method != m ||
              std::abs(r.run.angle_deg - angle) > 5e-4)
            continue;
          ++row.runs;
          if (r.converged) ++row.converged;
          if (!r.success) continue;
          ++row.successes;
          rot.push_back(r.rotation_deg);
          tr.push_back(r.translation_mm);
        }
        if (row.runs == 0) continue;
        row.convergence_rate = static_cast<double>(row.converged) / row.runs;
        auto mean = [](const std::vector<double>& v) {
          if (v.empty()) return std::nan("");
          double s = 0.0;
          for (double x : v) s += x;
          return s / static_cast<double>(v.size());
        };
        auto max = [](const std::vector<double>& v) {
          return v.empty() ? std::nan("") : *std::max_element(v.begin(), v.end());
        };
        row.rotation_mean_deg = mean(rot);
        row.rotation_median_deg = Median(rot);
        row.rotation_max_deg = max(rot);
        row.translation_mean_mm = mean(tr);
        row.translation_median_mm = Median(tr);
        row.translation_max_mm = max(tr);
        rows.push_back(row);
      }
    }
  }
  return rows;
}

// ---------------------------------------------------------------------------------------------
// Files

namespace {

const char* kResultsHeader =
    "run_index,run_id,study,pose,joints_deg,mirror_deg,method,repetition,study_seed,capture_seed,"
    "run_seed,decimation,n_points,success,termination,converged,rotation_deg,translation_mm,"
    "normal_deg,offset_mm,radius_mm,radius_error_mm,virtual_points,inliers,residual_rms_mm,"
    "failure_reason";
const char* kPosesHeader =
    "pose,source,joints_deg,n_points,n_direct,n_reflect,search_decimation,overlap_points,"
    "log_det_information,predicted_normal_std_deg,predicted_offset_std_mm,"
    "predicted_radius_std_mm,floor_clearance_mm,captures_spent,model_evaluations,attempts";
const char* kSummaryHeader =
    "study,pose,mirror_deg,method,n_points,runs,successes,converged,convergence_rate,"
    "rotation_mean_deg,rotation_median_deg,rotation_max_deg,translation_mean_mm,"
    "translation_median_mm,translation_max_mm";

std::string Bool(bool b) { return b ? "true" : "false"; }

void WriteFile(const std::filesystem::path& path, const std::string& text) {
  const std::filesystem::path tmp = path.string() + ".tmp";
  {
    std::ofstream f(tmp, std::ios::binary);
    f << text;
    if (!f) throw InputError(path.string(), "<file>", "cannot write");
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) throw InputError(path.string(), "<file>", "cannot write: " + ec.message());
}

std::string ReadText(const std::filesystem::path& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw InputError(path.string(), "<file>", "cannot read");
  std::ostringstream os;
  os << f.rdbuf();
  return os.str();
}

std::string JsonNum(double v, int decimals) { return std::isfinite(v) ? Fmt(v, decimals) : "null"; }

std::string JointsJson(const std::vector<double>& q) {
  std::vector<std::string> parts;
  for (double v : q) parts.push_back(Fmt(v / kDeg, 4));
  return "[" + Join(parts, ',') + "]";
}

std::string ResultsCsv(const StudyResult& r) {
  std::ostringstream os;
  os << kResultsHeader << "\n";
  for (const StudyRecord& x : r.records) {
    const StudyRun& u = x.run;
    os << u.index << "," << u.id << "," << ToString(r.options.kind) << "," << u.pose << ","
       << JointsDeg(u.joints_rad) << "," << Fmt(u.angle_deg, 3) << "," << u.method << ","
       << u.repetition << "," << r.options.seed << "," << u.capture_seed << "," << u.run_seed << ","
       << r.options.decimation << "," << Fmt(x.n_points, 1) << "," << Bool(x.success) << ","
       << x.termination << "," << Bool(x.converged) << "," << Fmt(x.rotation_deg, 6) << ","
       << Fmt(x.translation_mm, 6) << "," << Fmt(x.normal_deg, 6) << "," << Fmt(x.offset_mm, 6)
       << "," << Fmt(x.radius_mm, 6) << "," << Fmt(x.radius_error_mm, 6) << "," << x.virtual_points
       << "," << x.inliers << "," << Fmt(x.residual_rms_mm, 6) << "," << x.failure_reason << "\n";
  }
  return os.str();
}

std::string ResultsJsonl(const StudyResult& r) {
  std::ostringstream os;
  for (const StudyRecord& x : r.records) {
    const StudyRun& u = x.run;
    os << "{\"run_index\":" << u.index << ",\"run_id\":\"" << u.id << "\",\"study\":\""
       << ToString(r.options.kind) << "\",\"pose\":\"" << u.pose
       << "\",\"joints_deg\":" << JointsJson(u.joints_rad)
       << ",\"mirror_deg\":" << Fmt(u.angle_deg, 3) << ",\"method\":\"" << u.method
       << "\",\"repetition\":" << u.repetition << ",\"study_seed\":" << r.options.seed
       << ",\"capture_seed\":" << u.capture_seed << ",\"run_seed\":" << u.run_seed
       << ",\"decimation\":" << r.options.decimation << ",\"n_points\":" << Fmt(x.n_points, 1)
       << ",\"success\":" << Bool(x.success) << ",\"termination\":\"" << x.termination
       << "\",\"converged\":" << Bool(x.converged)
       << ",\"rotation_deg\":" << JsonNum(x.rotation_deg, 6)
       << ",\"translation_mm\":" << JsonNum(x.translation_mm, 6)
       << ",\"normal_deg\":" << JsonNum(x.normal_deg, 6)
       << ",\"offset_mm\":" << JsonNum(x.offset_mm, 6)
       << ",\"radius_mm\":" << JsonNum(x.radius_mm, 6)
       << ",\"radius_error_mm\":" << JsonNum(x.radius_error_mm, 6)
       << ",\"virtual_points\":" << x.virtual_points << ",\"inliers\":" << x.inliers
       << ",\"residual_rms_mm\":" << JsonNum(x.residual_rms_mm, 6) << ",\"failure_reason\":\""
       << x.failure_reason << "\"}\n";
  }
  return os.str();
}

std::string PosesCsv(const StudyResult& r) {
  std::ostringstream os;
  os << kPosesHeader << "\n";
  for (const StudyPose& p : r.poses) {
    const InformationPrediction& i = p.information;
    os << p.name << "," << p.source << "," << JointsDeg(p.joints_rad) << ","
       << Fmt(p.points.n_points, 1) << "," << p.points.direct << "," << p.points.reflect << ","
       << r.options.search_decimation << "," << i.overlap_points << "," << Fmt(i.log_det, 4) << ","
       << Fmt(i.invertible ? i.normal_std_rad / kDeg : NAN, 6) << ","
       << Fmt(i.invertible ? i.offset_std_m * 1e3 : NAN, 6) << ","
       << Fmt(i.invertible ? i.radius_std_m * 1e3 : NAN, 6) << ","
       << Fmt(p.floor_clearance_m * 1e3, 1) << "," << p.captures_spent << "," << p.model_evaluations
       << "," << p.attempts << "\n";
  }
  return os.str();
}

std::string SummaryCsv(const StudyResult& r) {
  std::ostringstream os;
  os << kSummaryHeader << "\n";
  for (const StudySummaryRow& s : SummarizeStudy(r)) {
    os << ToString(r.options.kind) << "," << s.pose << "," << Fmt(s.angle_deg, 3) << "," << s.method
       << "," << Fmt(s.n_points, 1) << "," << s.runs << "," << s.successes << "," << s.converged
       << "," << Fmt(s.convergence_rate, 3) << "," << Fmt(s.rotation_mean_deg, 6) << ","
       << Fmt(s.rotation_median_deg, 6) << "," << Fmt(s.rotation_max_deg, 6) << ","
       << Fmt(s.translation_mean_mm, 6) << "," << Fmt(s.translation_median_mm, 6) << ","
       << Fmt(s.translation_max_mm, 6) << "\n";
  }
  return os.str();
}

std::string ConfigFile(const StudyResult& r) {
  return r.options.ConfigText() + "cell=" + r.cell_name + "\ncell_hash=" + r.cell_hash + "\n";
}

std::string TimingsCsv(const StudyResult& r) {
  std::ostringstream os;
  os << "kind,name,seconds\n";
  for (const StudyPose& p : r.poses) os << "pose," << p.name << "," << Fmt(p.seconds, 3) << "\n";
  for (const StudyRecord& x : r.records)
    os << "run," << x.run.index << "," << Fmt(x.seconds, 3) << "\n";
  os << "study,total," << Fmt(r.seconds, 3) << "\n";
  return os.str();
}

// CSV reading: our own files (no quoting), header checked.
struct Table {
  std::filesystem::path path;
  std::vector<std::string> header;
  std::vector<std::vector<std::string>> rows;
};
Table ReadCsv(const std::filesystem::path& path, const std::string& expected_header) {
  Table t;
  t.path = path;
  std::istringstream is(ReadText(path));
  std::string line;
  if (!std::getline(is, line) || line != expected_header)
    throw InputError(path.string(), "header", "not a mirrorcal study table of this version");
  t.header = Split(line, ',');
  int n = 1;
  while (std::getline(is, line)) {
    ++n;
    if (line.empty()) continue;
    auto cells = Split(line, ',');
    if (cells.size() != t.header.size())
      throw InputError(path.string(), "line " + std::to_string(n),
                       "has " + std::to_string(cells.size()) + " cells, expected " +
                           std::to_string(t.header.size()));
    t.rows.push_back(std::move(cells));
  }
  return t;
}
double ToD(const std::string& s) { return std::strtod(s.c_str(), nullptr); }
std::vector<double> JointsFromDeg(const std::string& s) {
  std::vector<double> q;
  for (const auto& p : Split(s, ';')) q.push_back(ToD(p) * kDeg);
  return q;
}

StudyOptions ParseConfig(const std::string& text, const std::string& source, std::string* cell,
                         std::string* cell_hash) {
  std::map<std::string, std::string> kv;
  std::istringstream is(text);
  std::string line;
  while (std::getline(is, line)) {
    const auto eq = line.find('=');
    if (eq == std::string::npos) continue;
    kv[line.substr(0, eq)] = line.substr(eq + 1);
  }
  auto get = [&](const std::string& k) {
    auto it = kv.find(k);
    if (it == kv.end()) throw InputError(source, k, "missing");
    return it->second;
  };
  auto geti = [&](const std::string& k) { return std::atoi(get(k).c_str()); };
  StudyOptions o;
  o.kind = ParseStudyKind(get("study"), "study");
  o.seed = std::strtoull(get("seed").c_str(), nullptr, 10);
  o.runs = geti("runs");
  o.decimation = geti("decimation");
  o.search_decimation = geti("search_decimation");
  o.reflection_tilts = geti("reflection_tilts");
  o.methods = Split(get("methods"), ',');
  o.random_poses = geti("random_poses");
  o.searches = Split(get("searches"), ',');
  o.poses = Split(get("poses"), ',');
  o.min_reflect_points = geti("min_reflect_points");
  o.floor_margin_m = ToD(get("floor_margin_m"));
  o.max_pose_attempts = geti("max_pose_attempts");
  o.alg1_samples = geti("alg1_samples");
  o.nlopt_max_evaluations = geti("nlopt_max_evaluations");
  o.counting.alpha = ToD(get("alpha"));
  o.counting.height_threshold_m = ToD(get("height_threshold_m"));
  o.counting.mirror_margin_m = ToD(get("mirror_margin_m"));
  o.displacement_deg = ToD(get("displacement_deg"));
  o.angles_deg.clear();
  for (const auto& a : Split(get("angles_deg"), ',')) o.angles_deg.push_back(ToD(a));
  o.converge_rotation_deg = ToD(get("converge_rotation_deg"));
  o.converge_translation_mm = ToD(get("converge_translation_mm"));
  *cell = get("cell");
  *cell_hash = get("cell_hash");
  try {
    o.Validate();
  } catch (const InputError& e) {
    throw InputError(source, e.field(), e.what());
  }
  return o;
}

}  // namespace

void WriteStudy(const StudyResult& r, const std::string& dir) {
  namespace fs = std::filesystem;
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw InputError(dir, "<dir>", "cannot create: " + ec.message());
  const fs::path d(dir);
  WriteFile(d / "config.txt", ConfigFile(r));
  WriteFile(d / "poses.csv", PosesCsv(r));
  WriteFile(d / "results.csv", ResultsCsv(r));
  WriteFile(d / "results.jsonl", ResultsJsonl(r));
  WriteFile(d / "summary.csv", SummaryCsv(r));
  WriteFile(d / "timings.csv", TimingsCsv(r));
  std::ostringstream shard;
  shard << "shard=" << r.options.shard_index << "/" << r.options.shard_count << "\n"
        << "runs=" << r.records.size() << "\n"
        << "planned_runs=" << r.planned_runs << "\n";
  WriteFile(d / "shard.txt", shard.str());
}

StudyResult ReadStudy(const std::string& dir) {
  namespace fs = std::filesystem;
  const fs::path d(dir);
  StudyResult r;
  r.options = ParseConfig(ReadText(d / "config.txt"), (d / "config.txt").string(), &r.cell_name,
                          &r.cell_hash);
  {
    std::istringstream is(ReadText(d / "shard.txt"));
    std::string line;
    while (std::getline(is, line)) {
      if (line.rfind("planned_runs=", 0) == 0) r.planned_runs = std::atoi(line.c_str() + 13);
      if (line.rfind("shard=", 0) == 0 &&
          std::sscanf(line.c_str() + 6, "%d/%d", &r.options.shard_index, &r.options.shard_count) !=
              2)
        throw InputError((d / "shard.txt").string(), "shard", "malformed");
    }
  }
  const Table poses = ReadCsv(d / "poses.csv", kPosesHeader);
  for (const auto& c : poses.rows) {
    StudyPose p;
    p.name = c[0];
    p.source = c[1];
    p.joints_rad = JointsFromDeg(c[2]);
    p.points.n_points = ToD(c[3]);
    p.points.direct = std::atoi(c[4].c_str());
    p.points.reflect = std::atoi(c[5].c_str());
    p.information.overlap_points = std::atoi(c[7].c_str());
    p.information.log_det = ToD(c[8]);
    p.information.invertible = std::isfinite(ToD(c[9]));
    p.information.normal_std_rad = ToD(c[9]) * kDeg;
    p.information.offset_std_m = ToD(c[10]) * 1e-3;
    p.information.radius_std_m = ToD(c[11]) * 1e-3;
    p.floor_clearance_m = ToD(c[12]) * 1e-3;
    p.captures_spent = std::atoi(c[13].c_str());
    p.model_evaluations = std::atoi(c[14].c_str());
    p.attempts = std::atoi(c[15].c_str());
    r.poses.push_back(p);
  }
  const Table res = ReadCsv(d / "results.csv", kResultsHeader);
  for (const auto& c : res.rows) {
    StudyRecord x;
    x.run.index = std::atoi(c[0].c_str());
    x.run.id = c[1];
    x.run.pose = c[3];
    x.run.joints_rad = JointsFromDeg(c[4]);
    x.run.angle_deg = ToD(c[5]);
    x.run.method = c[6];
    x.run.repetition = std::atoi(c[7].c_str());
    x.run.capture_seed = std::strtoull(c[9].c_str(), nullptr, 10);
    x.run.run_seed = std::strtoull(c[10].c_str(), nullptr, 10);
    x.n_points = ToD(c[12]);
    x.success = c[13] == "true";
    x.termination = c[14];
    x.converged = c[15] == "true";
    x.rotation_deg = ToD(c[16]);
    x.translation_mm = ToD(c[17]);
    x.normal_deg = ToD(c[18]);
    x.offset_mm = ToD(c[19]);
    x.radius_mm = ToD(c[20]);
    x.radius_error_mm = ToD(c[21]);
    x.virtual_points = std::atoi(c[22].c_str());
    x.inliers = std::atoi(c[23].c_str());
    x.residual_rms_mm = ToD(c[24]);
    x.failure_reason = c[25];
    r.records.push_back(x);
  }
  // Wall times, when present.
  std::error_code ec;
  if (fs::exists(d / "timings.csv", ec)) {
    std::map<int, double> run_s;
    std::map<std::string, double> pose_s;
    std::istringstream is(ReadText(d / "timings.csv"));
    std::string line;
    while (std::getline(is, line)) {
      const auto c = Split(line, ',');
      if (c.size() != 3) continue;
      if (c[0] == "run") run_s[std::atoi(c[1].c_str())] = ToD(c[2]);
      if (c[0] == "pose") pose_s[c[1]] = ToD(c[2]);
      if (c[0] == "study") r.seconds = ToD(c[2]);
    }
    for (auto& x : r.records)
      if (run_s.count(x.run.index)) x.seconds = run_s[x.run.index];
    for (auto& p : r.poses)
      if (pose_s.count(p.name)) p.seconds = pose_s[p.name];
  }
  return r;
}

StudyResult MergeStudies(const std::vector<std::string>& shard_dirs, const std::string& out_dir) {
  namespace fs = std::filesystem;
  if (shard_dirs.empty()) throw InputError("<merge>", "shards", "no shard directory given");
  StudyResult merged;
  std::string config0, poses0;
  std::map<int, std::string> seen;  // run index -> shard directory
  double seconds = 0.0;
  for (std::size_t i = 0; i < shard_dirs.size(); ++i) {
    const fs::path d(shard_dirs[i]);
    const std::string config = ReadText(d / "config.txt");
    const std::string poses = ReadText(d / "poses.csv");
    StudyResult s = ReadStudy(shard_dirs[i]);
    if (i == 0) {
      config0 = config;
      poses0 = poses;
      merged = s;
      merged.records.clear();
    } else if (config != config0) {
      throw InputError((d / "config.txt").string(), "<config>",
                       "differs from " + shard_dirs[0] + ": not shards of one study");
    } else if (poses != poses0) {
      throw InputError((d / "poses.csv").string(), "<poses>",
                       "differs from " + shard_dirs[0] + ": the shards found different poses");
    }
    for (auto& x : s.records) {
      auto [it, inserted] = seen.emplace(x.run.index, shard_dirs[i]);
      if (!inserted)
        throw InputError(shard_dirs[i], "run " + std::to_string(x.run.index),
                         "also in " + it->second + " (overlapping shards)");
      merged.records.push_back(std::move(x));
    }
    seconds += s.seconds;
  }
  std::sort(merged.records.begin(), merged.records.end(),
            [](const StudyRecord& a, const StudyRecord& b) { return a.run.index < b.run.index; });
  for (int k = 0; k < merged.planned_runs; ++k)
    if (!seen.count(k))
      throw InputError("<merge>", "run " + std::to_string(k),
                       "missing: no shard holds it (" + std::to_string(seen.size()) + " of " +
                           std::to_string(merged.planned_runs) + " runs present)");
  if (static_cast<int>(merged.records.size()) != merged.planned_runs)
    throw InputError("<merge>", "runs", "more runs than planned");
  merged.options.shard_index = 1;
  merged.options.shard_count = 1;
  merged.seconds = seconds;  // summed over shards
  WriteStudy(merged, out_dir);
  return merged;
}

std::string FormatSummaryTable(const StudyResult& r) {
  std::ostringstream os;
  char buf[512];
  std::snprintf(buf, sizeof buf, "%-13s %7s %-18s %9s %4s %4s %4s  %-26s  %-26s\n", "pose",
                "mirror", "method", "N_points", "runs", "ok", "conv", "rotation deg mean/med/max",
                "translation mm mean/med/max");
  os << buf;
  for (const StudySummaryRow& s : SummarizeStudy(r)) {
    std::snprintf(buf, sizeof buf,
                  "%-13s %7.2f %-18s %9.0f %4d %4d %4d  %8.4f %8.4f %8.4f  %8.3f %8.3f %8.3f\n",
                  s.pose.c_str(), s.angle_deg, s.method.c_str(), s.n_points, s.runs, s.successes,
                  s.converged, s.rotation_mean_deg, s.rotation_median_deg, s.rotation_max_deg,
                  s.translation_mean_mm, s.translation_median_mm, s.translation_max_mm);
    os << buf;
  }
  return os.str();
}

std::string FormatPoseTable(const StudyResult& r) {
  std::ostringstream os;
  char buf[512];
  std::snprintf(buf, sizeof buf, "%-13s %-44s %9s %7s %7s %7s %9s %11s %8s %8s\n", "pose",
                "joints (deg)", "N_points", "direct", "reflect", "overlap", "log det",
                "pred. n std", "captures", "model ev");
  os << buf;
  for (const StudyPose& p : r.poses) {
    std::string q;
    for (std::size_t k = 0; k < p.joints_rad.size(); ++k)
      q += (k ? " " : "") + Fmt(p.joints_rad[k] / kDeg, 1);
    const std::string std_deg =
        p.information.invertible ? Fmt(p.information.normal_std_rad / kDeg, 5) + "d" : "n/a";
    std::snprintf(buf, sizeof buf, "%-13s %-44s %9.0f %7d %7d %7d %9.2f %11s %8d %8d\n",
                  p.name.c_str(), q.c_str(), p.points.n_points, p.points.direct, p.points.reflect,
                  p.information.overlap_points, p.information.log_det, std_deg.c_str(),
                  p.captures_spent, p.model_evaluations);
    os << buf;
  }
  return os.str();
}

}  // namespace mirrorcal::pipeline
