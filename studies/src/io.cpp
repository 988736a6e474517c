// Study files: results/poses/summary CSV, JSONL, config; reading, merging, tables.
#include "study_internal.hpp"

#include <cctype>
#include <cerrno>
#include <limits>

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

// Checked number parsing for the study files: the whole text must be the number (no leading
// space, no trailing characters), integers must fit their type, and a double must be finite
// unless the column may hold nan/inf (the error metrics of a failed run, the information of a
// singular pose: written as "nan", "inf", "-inf" by %f). InputError(source, field) otherwise.
[[noreturn]] void BadNumber(const std::string& source, const std::string& field,
                            const std::string& text, const std::string& expected,
                            const std::string& where) {
  throw InputError(source, field, "'" + text + "' is not " + expected + where);
}

bool StartsLikeANumber(const std::string& s) {
  return !s.empty() && !std::isspace(static_cast<unsigned char>(s[0]));
}

enum class Finite { kRequired, kNotRequired };

double ParseDouble(const std::string& s, Finite finite, const std::string& source,
                   const std::string& field, const std::string& where = "") {
  const char* expected = finite == Finite::kRequired ? "a finite number" : "a number";
  if (!StartsLikeANumber(s)) BadNumber(source, field, s, expected, where);
  char* end = nullptr;
  errno = 0;
  const double v = std::strtod(s.c_str(), &end);
  // ERANGE on underflow still gives the nearest double; only overflow makes it infinite.
  if (end != s.c_str() + s.size() || (errno == ERANGE && std::isinf(v)) ||
      (finite == Finite::kRequired && !std::isfinite(v)))
    BadNumber(source, field, s, expected, where);
  return v;
}

int ParseInt(const std::string& s, const std::string& source, const std::string& field,
             const std::string& where = "") {
  if (!StartsLikeANumber(s)) BadNumber(source, field, s, "an integer", where);
  char* end = nullptr;
  errno = 0;
  const long long v = std::strtoll(s.c_str(), &end, 10);
  if (end != s.c_str() + s.size() || errno == ERANGE || v < std::numeric_limits<int>::min() ||
      v > std::numeric_limits<int>::max())
    BadNumber(source, field, s, "an integer in the range of int", where);
  return static_cast<int>(v);
}

std::uint64_t ParseSeed(const std::string& s, const std::string& source, const std::string& field,
                        const std::string& where = "") {
  // strtoull accepts a sign and wraps "-1" to 2^64 - 1: digits only.
  if (s.empty() || s.find_first_not_of("0123456789") != std::string::npos)
    BadNumber(source, field, s, "an unsigned 64-bit integer", where);
  errno = 0;
  const unsigned long long v = std::strtoull(s.c_str(), nullptr, 10);
  if (errno == ERANGE) BadNumber(source, field, s, "an unsigned 64-bit integer", where);
  return v;
}

bool ParseBool(const std::string& s, const std::string& source, const std::string& field,
               const std::string& where = "") {
  if (s == "true") return true;
  if (s == "false") return false;
  BadNumber(source, field, s, "true or false", where);
}

// CSV reading: our own files (no quoting), header checked.
struct Table {
  std::filesystem::path path;
  std::vector<std::string> header;
  std::vector<std::vector<std::string>> rows;
  std::vector<int> lines;  ///< file line of each row (the header is line 1)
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
    t.lines.push_back(n);
  }
  return t;
}

// One row of a Table, its cells parsed checked. Errors name the file (source), the row and the
// column (field "row 3:rotation_deg", rows 1-based below the header) and the line.
class Row {
 public:
  Row(const Table& t, std::size_t r) : t_(t), r_(r) {}
  const std::string& Text(std::size_t col) const { return t_.rows[r_][col]; }
  double Number(std::size_t col) const {
    return ParseDouble(Text(col), Finite::kRequired, Source(), Field(col), Where());
  }
  double NumberOrNonFinite(std::size_t col) const {
    return ParseDouble(Text(col), Finite::kNotRequired, Source(), Field(col), Where());
  }
  int Int(std::size_t col) const { return ParseInt(Text(col), Source(), Field(col), Where()); }
  std::uint64_t Seed(std::size_t col) const {
    return ParseSeed(Text(col), Source(), Field(col), Where());
  }
  bool Bool(std::size_t col) const { return ParseBool(Text(col), Source(), Field(col), Where()); }
  // "j1;j2;..." in degrees (JointsDeg) -> radians.
  std::vector<double> JointsRad(std::size_t col) const {
    std::vector<double> q;
    for (const auto& p : Split(Text(col), ';'))
      q.push_back(ParseDouble(p, Finite::kRequired, Source(), Field(col), Where()) * kDegToRad);
    return q;
  }
  std::string Source() const { return t_.path.string(); }
  std::string Field(std::size_t col) const {
    return "row " + std::to_string(r_ + 1) + ":" + t_.header[col];
  }

 private:
  std::string Where() const { return " (line " + std::to_string(t_.lines[r_]) + ")"; }

  const Table& t_;
  std::size_t r_;
};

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
  auto geti = [&](const std::string& k) { return ParseInt(get(k), source, k); };
  auto getd = [&](const std::string& k) {
    return ParseDouble(get(k), Finite::kRequired, source, k);
  };
  StudyOptions o;
  o.kind = ParseStudyKind(get("study"), "study");
  o.seed = ParseSeed(get("seed"), source, "seed");
  o.runs = geti("runs");
  o.decimation = geti("decimation");
  o.search_decimation = geti("search_decimation");
  o.reflection_tilts = geti("reflection_tilts");
  o.methods = Split(get("methods"), ',');
  o.random_poses = geti("random_poses");
  o.searches = Split(get("searches"), ',');
  o.poses = Split(get("poses"), ',');
  o.min_reflect_points = geti("min_reflect_points");
  o.floor_margin_m = getd("floor_margin_m");
  o.max_pose_attempts = geti("max_pose_attempts");
  o.alg1_samples = geti("alg1_samples");
  o.nlopt_max_evaluations = geti("nlopt_max_evaluations");
  o.counting.alpha = getd("alpha");
  // "cell": the cell's own height threshold (no override).
  if (get("height_threshold_override_m") != "cell")
    o.counting.height_threshold_override_m = getd("height_threshold_override_m");
  o.counting.mirror_margin_m = getd("mirror_margin_m");
  // Studies written before the option had the cell's boxes in every capture.
  if (kv.count("vary_boxes")) {
    o.vary_boxes = geti("vary_boxes") != 0;
    o.min_boxes = geti("min_boxes");
    o.max_boxes = geti("max_boxes");
  } else {
    o.vary_boxes = false;
  }
  o.displacement_deg = getd("displacement_deg");
  o.angles_deg.clear();
  for (const auto& a : Split(get("angles_deg"), ','))
    o.angles_deg.push_back(ParseDouble(a, Finite::kRequired, source, "angles_deg"));
  o.converge_rotation_deg = getd("converge_rotation_deg");
  o.converge_translation_mm = getd("converge_translation_mm");
  *cell = get("cell");
  *cell_hash = get("cell_hash");
  ThrowIfInvalid(o.Validate(), source);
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
    const std::string source = (d / "shard.txt").string();
    std::istringstream is(ReadText(d / "shard.txt"));
    std::string line;
    while (std::getline(is, line)) {
      if (line.rfind("planned_runs=", 0) == 0)
        r.planned_runs = ParseInt(line.substr(13), source, "planned_runs");
      if (line.rfind("shard=", 0) == 0) {
        const std::vector<std::string> kn = Split(line.substr(6), '/');
        if (kn.size() != 2) throw InputError(source, "shard", "malformed");
        r.options.shard_index = ParseInt(kn[0], source, "shard");
        r.options.shard_count = ParseInt(kn[1], source, "shard");
      }
    }
  }
  const Table poses = ReadCsv(d / "poses.csv", kPosesHeader);
  for (std::size_t i = 0; i < poses.rows.size(); ++i) {
    const Row c(poses, i);
    StudyPose p;
    p.name = c.Text(0);
    p.source = c.Text(1);
    p.joints_rad = c.JointsRad(2);
    p.points.n_points = c.Number(3);
    p.points.direct = c.Int(4);
    p.points.reflect = c.Int(5);
    c.Int(6);  // search_decimation: a copy of the configuration's
    p.information.overlap_points = c.Int(7);
    p.information.log_det = c.NumberOrNonFinite(8);  // -inf when singular
    const double normal_std_deg = c.NumberOrNonFinite(9);  // nan when not invertible
    p.information.invertible = std::isfinite(normal_std_deg);
    p.information.normal_std_rad = normal_std_deg * kDegToRad;
    p.information.offset_std_m = c.NumberOrNonFinite(10) * 1e-3;
    p.information.radius_std_m = c.NumberOrNonFinite(11) * 1e-3;
    p.floor_clearance_m = c.NumberOrNonFinite(12) * 1e-3;  // inf for an arm with no link
    p.captures_spent = c.Int(13);
    p.model_evaluations = c.Int(14);
    p.attempts = c.Int(15);
    r.poses.push_back(p);
  }
  const Table res = ReadCsv(d / "results.csv", kResultsHeader);
  for (std::size_t i = 0; i < res.rows.size(); ++i) {
    const Row c(res, i);
    StudyRecord x;
    x.run.index = c.Int(0);
    x.run.id = c.Text(1);
    x.run.pose = c.Text(3);
    x.run.joints_rad = c.JointsRad(4);
    x.run.angle_deg = c.Number(5);
    x.run.method = c.Text(6);
    x.run.repetition = c.Int(7);
    c.Seed(8);  // study_seed, decimation: copies of the configuration's
    x.run.capture_seed = c.Seed(9);
    x.run.run_seed = c.Seed(10);
    c.Int(11);
    x.n_points = c.Number(12);
    x.success = c.Bool(13);
    x.termination = geometry::ParseTermination(c.Text(14), c.Field(14), c.Source());
    x.converged = c.Bool(15);
    // The error metrics of a failed run may be nan.
    x.rotation_deg = c.NumberOrNonFinite(16);
    x.translation_mm = c.NumberOrNonFinite(17);
    x.normal_deg = c.NumberOrNonFinite(18);
    x.offset_mm = c.NumberOrNonFinite(19);
    x.radius_mm = c.NumberOrNonFinite(20);
    x.radius_error_mm = c.NumberOrNonFinite(21);
    x.virtual_points = c.Int(22);
    x.inliers = c.Int(23);
    x.residual_rms_mm = c.NumberOrNonFinite(24);
    x.failure_reason = c.Text(25);
    r.records.push_back(x);
  }
  // Wall times, when present.
  std::error_code ec;
  if (fs::exists(d / "timings.csv", ec)) {
    const std::string source = (d / "timings.csv").string();
    std::map<int, double> run_s;
    std::map<std::string, double> pose_s;
    std::istringstream is(ReadText(d / "timings.csv"));
    std::string line;
    for (int n = 1; std::getline(is, line); ++n) {
      const auto c = Split(line, ',');
      if (c.size() != 3) continue;
      // Rows 1-based below the header "kind,name,seconds", as in Row.
      const std::string row = "row " + std::to_string(n - 1) + ":";
      const std::string where = " (line " + std::to_string(n) + ")";
      const std::string field = row + "seconds";
      if (c[0] == "run")
        run_s[ParseInt(c[1], source, row + "name", where)] =
            ParseDouble(c[2], Finite::kRequired, source, field, where);
      if (c[0] == "pose") pose_s[c[1]] = ParseDouble(c[2], Finite::kRequired, source, field, where);
      if (c[0] == "study") r.seconds = ParseDouble(c[2], Finite::kRequired, source, field, where);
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
