// Study plans: options, the poses studied, the runs and their seeds, shards (study.hpp).
#include "study_internal.hpp"
#include "mirrorcal/geometry/limits.hpp"

namespace mirrorcal::studies {

using namespace internal;

// ---------------------------------------------------------------------------------------------

const char* ToString(StudyKind k) { return k == StudyKind::kPoses ? "poses" : "mirror-angle"; }

StudyKind ParseStudyKind(const std::string& s, const std::string& field) {
  if (s == "poses") return StudyKind::kPoses;
  if (s == "mirror-angle") return StudyKind::kMirrorAngle;
  throw InputError(kOpt, field, "'" + s + "' is not a study (poses, mirror-angle)");
}

namespace {
std::optional<StudyMethod> FindStudyMethod(const std::string& name) {
  if (name == "rigid")
    return StudyMethod{name, calib::Method::kRigid, calib::PointSelection::kRobotOnly};
  if (name == "constrained-robot")
    return StudyMethod{name, calib::Method::kConstrained, calib::PointSelection::kRobotOnly};
  if (name == "constrained")
    return StudyMethod{name, calib::Method::kConstrained, calib::PointSelection::kStaticSurfaces};
  return std::nullopt;
}
std::string NotAMethod(const std::string& name) {
  return "'" + name + "' is not a method (rigid, constrained-robot, constrained)";
}
}  // namespace

StudyMethod ParseStudyMethod(const std::string& name, const std::string& field) {
  if (const std::optional<StudyMethod> m = FindStudyMethod(name)) return *m;
  throw InputError(kOpt, field, NotAMethod(name));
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

std::string StudyOptions::Validate() const {
  if (!(runs >= 1 && runs <= 100000)) return "runs: must be in [1, 100000]";
  if (!(decimation >= 1 && decimation <= 64)) return "decimation: must be in [1, 64]";
  if (!(search_decimation >= 1 && search_decimation <= 64))
    return "search_decimation: must be in [1, 64]";
  if (!(reflection_tilts >= 1 && reflection_tilts <= 8)) return "reflection_tilts: must be in [1, 8]";
  if (methods.empty()) return "methods: must name at least one method";
  for (std::size_t i = 0; i < methods.size(); ++i) {
    if (!FindStudyMethod(methods[i])) return "methods: " + NotAMethod(methods[i]);
    for (std::size_t j = 0; j < i; ++j)
      if (methods[i] == methods[j]) return "methods: '" + methods[i] + "' is listed twice";
  }
  if (!(random_poses >= 0 && random_poses <= 100)) return "random_poses: must be in [0, 100]";
  for (const auto& s : searches)
    if (!IsSearchPoseName(s)) return "searches: '" + s + "' is not alg1, nlopt-points, nlopt-info";
  const std::vector<std::string> eff = EffectivePoses();
  if (eff.empty()) return "poses: no pose to study";
  for (std::size_t i = 0; i < eff.size(); ++i) {
    const std::string& p = eff[i];
    bool ok = IsSearchPoseName(p);
    if (!ok && p.rfind("pose", 0) == 0 && p.size() > 4 &&
        p.find_first_not_of("0123456789", 4) == std::string::npos) {
      const int k = std::atoi(p.c_str() + 4);
      ok = k >= 1 && k <= random_poses;
    }
    if (!ok)
      return "poses: '" + p + "' is not pose1..pose" + std::to_string(random_poses) +
             ", alg1, nlopt-points or nlopt-info";
    for (std::size_t j = 0; j < i; ++j)
      if (eff[j] == p) return "poses: '" + p + "' is listed twice";
  }
  if (!(min_boxes >= 0 && min_boxes <= 20)) return "min_boxes: must be in [0, 20]";
  if (!(max_boxes >= min_boxes && max_boxes <= 20))
    return "max_boxes: must be in [min_boxes, 20]";
  if (!(min_reflect_points >= 1)) return "min_reflect_points: must be >= 1";
  if (!(std::isfinite(floor_margin_m) && floor_margin_m >= 0.0)) return "floor_margin_m: must be >= 0";
  if (!(max_pose_attempts >= 1)) return "max_pose_attempts: must be >= 1";
  if (!(alg1_samples >= 2 && alg1_samples <= 1000)) return "alg1_samples: must be in [2, 1000]";
  if (!(nlopt_max_evaluations >= 2)) return "nlopt_max_evaluations: must be >= 2";
  if (std::string e = NestedError("counting", counting.Validate()); !e.empty()) return e;
  if (!(std::isfinite(displacement_deg) && std::abs(displacement_deg) <= 30.0))
    return "displacement_deg: must be in [-30, 30] degrees";
  if (angles_deg.empty()) return "angles_deg: must hold at least one angle";
  for (std::size_t i = 0; i < angles_deg.size(); ++i) {
    if (!(std::isfinite(angles_deg[i]) && std::abs(angles_deg[i]) <= 30.0))
      return "angles_deg: every angle must be in [-30, 30] degrees";
    for (std::size_t j = 0; j < i; ++j)
      if (!(std::abs(angles_deg[i] - angles_deg[j]) >= 5e-4))
        return "angles_deg: angle " + Fmt(angles_deg[i], 3) + " is listed twice";
  }
  if (!(std::isfinite(converge_rotation_deg) && converge_rotation_deg > 0.0))
    return "converge_rotation_deg: must be > 0";
  if (!(std::isfinite(converge_translation_mm) && converge_translation_mm > 0.0))
    return "converge_translation_mm: must be > 0";
  if (!(shard_count >= 1)) return "shard_count: must be >= 1";
  if (!(shard_index >= 1 && shard_index <= shard_count))
    return "shard_index: must be in [1, shard_count]";
  if (!(jobs >= 1 && jobs <= 256)) return "jobs: must be in [1, 256]";
  if (!(render_threads >= 1 && render_threads <= kMaxThreads)) return "render_threads: must be in [1, 256]";
  return "";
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
     << "height_threshold_override_m="
     << (counting.height_threshold_override_m ? Exact(*counting.height_threshold_override_m)
                                              : std::string("cell"))
     << "\n"
     << "mirror_margin_m=" << Exact(counting.mirror_margin_m) << "\n"
     << "vary_boxes=" << (vary_boxes ? 1 : 0) << "\n"
     << "min_boxes=" << min_boxes << "\n"
     << "max_boxes=" << max_boxes << "\n"
     << "displacement_deg=" << Exact(displacement_deg) << "\n"
     << "angles_deg=" << Join(angles, ',') << "\n"
     << "converge_rotation_deg=" << Exact(converge_rotation_deg) << "\n"
     << "converge_translation_mm=" << Exact(converge_translation_mm) << "\n";
  return os.str();
}

// ---------------------------------------------------------------------------------------------

std::vector<StudyPose> ResolveStudyPoses(const datasets::CellConfig& cell_in, const StudyOptions& o,
                                         const StudyProgress& progress) {
  ThrowIfInvalid(o.Validate());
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
        const auto q = datasets::RandomArmPose(cell, boxes, s, 0, o.floor_margin_m, 1000);
        if (!q || calib::FloorClearance(cell, 0, *q) < o.floor_margin_m) continue;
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
    calib::SimulatorBackendOptions so;
    so.decimation = o.search_decimation;
    so.num_threads = o.render_threads;
    calib::PoseSearchResult res;
    if (name == "alg1") {
      calib::SimulatorBackend backend(cell, so);
      calib::Algorithm1Options ao;
      ao.samples_per_joint = o.alg1_samples;
      ao.counting = o.counting;
      ao.floor_margin_m = o.floor_margin_m;
      ao.predict_information = false;
      res = calib::RunAlgorithm1(backend, cell, q0, ao);
    } else {
      calib::SimulatorBackend backend(twin, so);
      calib::ModelSearchOptions mo;
      mo.criterion =
          name == "nlopt-points" ? calib::SearchCriterion::kPoints : calib::SearchCriterion::kLogDetInformation;
      mo.max_evaluations = o.nlopt_max_evaluations;
      mo.seed = o.seed;
      mo.counting = o.counting;
      mo.information.counting = o.counting;
      mo.floor_margin_m = o.floor_margin_m;
      res = calib::RunModelSearch(backend, twin, q0, mo);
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
}  // namespace mirrorcal::studies
