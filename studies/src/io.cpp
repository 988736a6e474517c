// Study files: results/poses/summary CSV, JSONL, config; reading, merging, tables.
#include "study_internal.hpp"

#include "mirrorcal/datasets/file_io.hpp"

namespace mirrorcal::studies {

using namespace internal;
using datasets::JsonString;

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
  datasets::WriteFileAtomically(path.string(), text);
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
  for (double v : q) parts.push_back(Fmt(v * kRadToDeg, 4));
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
    os << "{\"run_index\":" << u.index << ",\"run_id\":" << JsonString(u.id)
       << ",\"study\":" << JsonString(ToString(r.options.kind)) << ",\"pose\":" << JsonString(u.pose)
       << ",\"joints_deg\":" << JointsJson(u.joints_rad)
       << ",\"mirror_deg\":" << Fmt(u.angle_deg, 3) << ",\"method\":" << JsonString(u.method)
       << ",\"repetition\":" << u.repetition << ",\"study_seed\":" << r.options.seed
       << ",\"capture_seed\":" << u.capture_seed << ",\"run_seed\":" << u.run_seed
       << ",\"decimation\":" << r.options.decimation << ",\"n_points\":" << Fmt(x.n_points, 1)
       << ",\"success\":" << Bool(x.success)
       << ",\"termination\":" << JsonString(geometry::ToString(x.termination))
       << ",\"converged\":" << Bool(x.converged)
       << ",\"rotation_deg\":" << JsonNum(x.rotation_deg, 6)
       << ",\"translation_mm\":" << JsonNum(x.translation_mm, 6)
       << ",\"normal_deg\":" << JsonNum(x.normal_deg, 6)
       << ",\"offset_mm\":" << JsonNum(x.offset_mm, 6)
       << ",\"radius_mm\":" << JsonNum(x.radius_mm, 6)
       << ",\"radius_error_mm\":" << JsonNum(x.radius_error_mm, 6)
       << ",\"virtual_points\":" << x.virtual_points << ",\"inliers\":" << x.inliers
       << ",\"residual_rms_mm\":" << JsonNum(x.residual_rms_mm, 6)
       << ",\"failure_reason\":" << JsonString(x.failure_reason) << "}\n";
  }
  return os.str();
}

std::string PosesCsv(const StudyResult& r) {
  std::ostringstream os;
  os << kPosesHeader << "\n";
  for (const StudyPose& p : r.poses) {
    const calib::InformationPrediction& i = p.information;
    os << p.name << "," << p.source << "," << JointsDeg(p.joints_rad) << ","
       << Fmt(p.points.n_points, 1) << "," << p.points.direct << "," << p.points.reflect << ","
       << r.options.search_decimation << "," << i.overlap_points << "," << Fmt(i.log_det, 4) << ","
       << Fmt(i.invertible ? i.normal_std_rad * kRadToDeg : NAN, 6) << ","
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
  for (const auto& p : Split(s, ';')) q.push_back(ToD(p) * kDegToRad);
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
    p.information.normal_std_rad = ToD(c[9]) * kDegToRad;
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
    x.termination = geometry::ParseTermination(c[14], "termination", (d / "results.csv").string());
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
      q += (k ? " " : "") + Fmt(p.joints_rad[k] * kRadToDeg, 1);
    const std::string std_deg =
        p.information.invertible ? Fmt(p.information.normal_std_rad * kRadToDeg, 5) + "d" : "n/a";
    std::snprintf(buf, sizeof buf, "%-13s %-44s %9.0f %7d %7d %7d %9.2f %11s %8d %8d\n",
                  p.name.c_str(), q.c_str(), p.points.n_points, p.points.direct, p.points.reflect,
                  p.information.overlap_points, p.information.log_det, std_deg.c_str(),
                  p.captures_spent, p.model_evaluations);
    os << buf;
  }
  return os.str();
}
}  // namespace mirrorcal::studies
