// Running a study: one capture per (pose, angle, repetition) group, calibrations, summary.
#include "study_internal.hpp"

namespace mirrorcal::studies {

using namespace internal;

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
  if (o.vary_boxes) {
    // The capture's own boxes (StudyOptions::vary_boxes): count and placement from its seed.
    const std::uint64_t span = static_cast<std::uint64_t>(o.max_boxes - o.min_boxes + 1);
    cell.boxes.count = o.min_boxes + static_cast<int>(Key(runs[0].capture_seed, Fnv1a("box count")) % span);
    cell.boxes.seed = Key(runs[0].capture_seed, Fnv1a("box placement"));
  }
  datasets::MirrorDisplacement disp;
  disp.rot_horizontal_rad = runs[0].angle_deg * kDegToRad;

  std::vector<StudyRecord> out(runs.size());
  for (std::size_t i = 0; i < runs.size(); ++i) {
    out[i].run = runs[i];
    out[i].n_points = Round(n_points, 1);
  }
  std::optional<datasets::SimulatedCalibration> sim;
  std::optional<calib::CalibrationProblem> problem;
  try {
    datasets::CellConfig displaced = cell;
    displaced.mirrors[0].displacement = disp;
    const std::vector<double> tilts = datasets::AutoReflectionTilts(
        displaced, datasets::SceneState::FromCell(displaced), o.reflection_tilts);
    datasets::RenderOptions ro;
    ro.decimation = o.decimation;
    ro.num_threads = o.render_threads;
    sim = datasets::SimulateCalibration(cell, disp, tilts, runs[0].capture_seed, ro);
    problem = calib::MakeCalibrationProblem(sim->cell, {sim->capture});
  } catch (const InputError& e) {
    Log(LogLevel::kWarning, "study: " + runs[0].id + ": " + e.what());
  }
  const double render_s = std::chrono::duration<double>(Clock::now() - t0).count();

  for (std::size_t i = 0; i < runs.size(); ++i) {
    StudyRecord& rec = out[i];
    const auto t1 = Clock::now();
    if (!problem) {
      rec.termination = geometry::Termination::kNoCapture;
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
      rec.termination = s.termination;
      rec.failure_reason = Clean(s.failure_reason);
      rec.rotation_deg = Round(err.rotation_rad * kRadToDeg, 6);
      rec.translation_mm = Round(err.translation_m * 1e3, 6);
      rec.normal_deg = Round(err.normal_angle_rad * kRadToDeg, 6);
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
  ThrowIfInvalid(o.Validate());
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
  std::mutex mu;
  int finished = 0;
  const int n_threads = std::max(1, std::min<int>(o.jobs, static_cast<int>(groups.size())));
  ParallelTasks(static_cast<int>(groups.size()), n_threads, [&](int g) {
    done[g] = ExecuteStudyGroup(cell, o, groups[g], n_points.at(groups[g][0].pose));
    std::lock_guard<std::mutex> lock(mu);
    finished += static_cast<int>(done[g].size());
    if (progress) progress(finished, total, groups[g][0].id);
  });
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
}  // namespace mirrorcal::studies
