// `mirrorcal study`: the paper's calibration studies on the simulator (docs/studies.md).
//   poses         Pose 1-5 (random) and the searched poses: N_points and calibration error
//   mirror-angle  error and convergence rate against the true mirror angle
//   table1        the paper's Table I: BEV box detection mAP and target coverage per strategy
//   merge         join the directories of --shard K/N runs into one result
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <sstream>

#include "commands.hpp"
#include "mirrorcal/geometry/error.hpp"

#ifndef MIRRORCAL_PYTHON
#define MIRRORCAL_PYTHON ""
#endif

namespace mirrorcal::apps {
namespace {

constexpr const char* kCli = "<cli>";

struct StudyFlags {
  std::string cell;
  std::string out;
  std::uint64_t seed = 1;
  int runs = 10;
  int decimation = 2;
  int search_decimation = 4;
  int tilts = 2;
  std::vector<std::string> methods;
  std::vector<std::string> poses;
  std::vector<std::string> searches;
  int random_poses = 5;
  int alg1_n = 10;
  int max_evals = 200;
  int min_reflect = 20;
  bool fixed_boxes = false;
  int min_boxes = 0;
  int max_boxes = 6;
  double displacement_deg = 2.0;
  std::vector<double> angles_deg;
  double range_deg = 5.0;
  double step_deg = 1.0;
  double converge_deg = 0.5;
  double converge_mm = 10.0;
  std::string shard = "1/1";
  int jobs = 1;
  bool quick = false;
  bool plot = false;
  std::string python;
  bool no_progress = false;
  bool verbose = false;
  std::vector<std::string> shard_dirs;
};

struct Table1Flags {
  int scenes = 8;
  int frames = 50;
  int decimation = 4;
  bool no_noise = false;
  double displacement_deg = 2.0;
  std::vector<double> sweep_deg;
  int calibration_decimation = 2;
  int threads = 2;
  std::string eval_sets;
  bool keep_eval_sets = false;
  std::string mask = "rectangle";
  std::string tilts_from = "planner";
  bool scan_per_target = false;
  double coverage_res_mm = 0.0;
};

// The flags every study shares: figures, interpreter, progress, warnings.
void AddOutputFlags(CLI::App* c, StudyFlags& f, const char* verbose_help) {
  c->add_flag("--plot", f.plot, "Render the figures with tools/plot_study.py");
  c->add_option("--python", f.python, "Python interpreter for --plot (must import matplotlib)");
  c->add_flag("--no-progress", f.no_progress, "No progress line on stderr");
  c->add_flag("--verbose", f.verbose, verbose_help);
}

void AddTable1Options(CLI::App* c, StudyFlags& f, Table1Flags& t) {
  c->add_option("--cell", f.cell, "Cell file (default: the built-in default cell)");
  c->add_option("--out", f.out, "Output directory (table1.csv, COCO files, figures)")->required();
  c->add_option("--seed", f.seed, "Eval-set seed [1]");
  c->add_option("--scenes", t.scenes, "Scenes per eval set (first half easy, rest hard) [8]");
  c->add_option("--frames", t.frames, "Frames per scene [50]");
  c->add_option("--decimation", t.decimation,
                "Eval-set render decimation [4] (1 = full 1280 x 1024, ~1 s a frame)");
  c->add_flag("--no-noise", t.no_noise, "No range noise in the eval sets");
  c->add_option("--displacement-deg", t.displacement_deg,
                "The fifth column: true mirror rotated about its horizontal axis, fused with the "
                "nominal plane (and recalibrated) (deg) [2]; 0 = none");
  c->add_option("--sweep-deg", t.sweep_deg,
                "More displacements for the mAP@75-vs-displacement figure (deg), comma-separated")
      ->delimiter(',');
  c->add_option("--calibration-decimation", t.calibration_decimation,
                "Render decimation of the recalibration captures [2]");
  c->add_option("--coverage-res-mm", t.coverage_res_mm,
                "BEV cell size of the coverage measurement (mm) [0 = 5 mm x --decimation]");
  c->add_option("--mask", t.mask,
                "Detection masks: rectangle (the fitted footprint) or region (the segmented "
                "pixels) [rectangle]");
  c->add_option("--tilts-from", t.tilts_from,
                "Reflection tilts: planner (occlusion detection and tilt planning from the direct "
                "scan, scans re-rendered) or oracle (the eval set's, aimed from the true joints) "
                "[planner]");
  c->add_flag("--scan-per-target", t.scan_per_target,
              "Planner: one reflection scan per occlusion target (e.g. two robots: two tilts), "
              "never one merged scan for several");
  c->add_option("--shard", f.shard, "Run the K-th of N deterministic slices of the frames: K/N [1/1]");
  c->add_option("--jobs", f.jobs, "Frames evaluated concurrently (results do not change) [1]");
  c->add_option("--threads", t.threads, "Simulator threads per render [2]");
  c->add_option("--eval-sets", t.eval_sets, "Where the eval sets are generated [OUT/eval_sets]");
  c->add_flag("--keep-eval-sets", t.keep_eval_sets, "Keep the generated eval sets (default: deleted)");
  c->add_flag("--quick", f.quick, "Smoke size: --scenes 2 --frames 4; explicit flags win");
  AddOutputFlags(c, f, "Print the warnings (default: count them)");
}

const std::map<std::string, std::string>& FlagOfTable1Field() {
  static const std::map<std::string, std::string> m = {
      {"scenes", "--scenes"},
      {"frames", "--frames"},
      {"decimation", "--decimation"},
      {"displacement_deg", "--displacement-deg"},
      {"sweep_deg", "--sweep-deg"},
      {"calibration_decimation", "--calibration-decimation"},
      {"shard_index", "--shard"},
      {"shard_count", "--shard"},
      {"jobs", "--jobs"},
      {"render_threads", "--threads"},
      {"coverage_resolution_m", "--coverage-res-mm"},
  };
  return m;
}

void AddRunOptions(CLI::App* c, StudyFlags& f, bool angles) {
  c->add_option("--cell", f.cell, "Cell file (default: the built-in default cell)");
  c->add_option("--out", f.out, "Output directory (results.csv, summary.csv, figures)")->required();
  c->add_option("--seed", f.seed, "Study seed: every run's seeds are hashes of it and the run");
  c->add_option("--runs", f.runs, "Repetitions (sensor-noise seeds) per pose/angle/method [10]");
  c->add_option("--decimation", f.decimation,
                "Calibration captures render every n-th pixel [2] (1 = full, ~2 s per run)");
  c->add_option("--search-decimation", f.search_decimation,
                "Decimation of N_points and the pose searches [4]");
  c->add_option("--reflection-tilts", f.tilts, "Reflection scans per capture [2]");
  c->add_option("--methods", f.methods,
                "rigid, constrained-robot, constrained [rigid,constrained-robot]")
      ->delimiter(',');
  c->add_option("--poses", f.poses,
                angles ? "Poses swept [pose4,alg1]" : "Poses studied [pose1..pose5 + searches]")
      ->delimiter(',');
  c->add_option("--searches", f.searches,
                "Poses study: searched poses after the random ones [alg1,nlopt-points,nlopt-info]")
      ->delimiter(',');
  c->add_option("--random-poses", f.random_poses, "Number of random poses (Pose 1..N) [5]");
  c->add_option("--alg1-n", f.alg1_n, "Algorithm 1: angles per joint [10]");
  c->add_option("--max-evals", f.max_evals, "nlopt-points/nlopt-info: objective evaluations [200]");
  c->add_option("--min-reflect", f.min_reflect,
                "Random poses need this many reflected robot points [20]");
  c->add_option("--displacement-deg", f.displacement_deg,
                "True mirror rotation about its horizontal axis in the poses study and the "
                "searches (deg) [2]");
  c->add_flag("--fixed-boxes", f.fixed_boxes,
              "The cell's boxes in every capture (default: each capture draws its own count "
              "and placement)");
  c->add_option("--min-boxes", f.min_boxes, "Fewest boxes of a capture's scene [0]");
  c->add_option("--max-boxes", f.max_boxes, "Most boxes of a capture's scene [6]");
  if (angles) {
    c->add_option("--angles-deg", f.angles_deg, "Explicit mirror angles (deg), comma-separated")
        ->delimiter(',');
    c->add_option("--range", f.range_deg, "Sweep -R..+R degrees [5] (the paper: 5; wider: 15)");
    c->add_option("--step", f.step_deg, "Sweep step (deg) [1]");
  }
  c->add_option("--converge-deg", f.converge_deg, "Converged: rotation error below (deg) [0.5]");
  c->add_option("--converge-mm", f.converge_mm, "... and translation error below (mm) [10]");
  c->add_option("--shard", f.shard, "Run the K-th of N deterministic slices: K/N [1/1]");
  c->add_option("--jobs", f.jobs, "Captures calibrated concurrently (results do not change) [1]");
  c->add_flag("--quick", f.quick,
              "Smoke size: --runs 2 --decimation 4 --alg1-n 5 --max-evals 40 (and --step 2); "
              "explicit flags win");
  AddOutputFlags(c, f, "Print the calibrations' warnings (default: count them)");
}

// Validate() names option fields; the CLI names the flags.
const std::map<std::string, std::string>& FlagOfField() {
  static const std::map<std::string, std::string> m = {
      {"runs", "--runs"},
      {"decimation", "--decimation"},
      {"search_decimation", "--search-decimation"},
      {"reflection_tilts", "--reflection-tilts"},
      {"methods", "--methods"},
      {"random_poses", "--random-poses"},
      {"searches", "--searches"},
      {"poses", "--poses"},
      {"min_reflect_points", "--min-reflect"},
      {"min_boxes", "--min-boxes"},
      {"max_boxes", "--max-boxes"},
      {"alg1_samples", "--alg1-n"},
      {"nlopt_max_evaluations", "--max-evals"},
      {"displacement_deg", "--displacement-deg"},
      {"angles_deg", "--angles-deg"},
      {"converge_rotation_deg", "--converge-deg"},
      {"converge_translation_mm", "--converge-mm"},
      {"shard_index", "--shard"},
      {"shard_count", "--shard"},
      {"jobs", "--jobs"},
  };
  return m;
}

std::string MessageOf(const InputError& e) {
  // "<source>: field '<field>': message" -> "message"
  const std::string w = e.what();
  const std::string key = "': ";
  const auto at = w.find(key);
  return at == std::string::npos ? w : w.substr(at + key.size());
}

// "--shard K/N" into (K, N), 1 <= K <= N.
void ParseShard(const std::string& shard, int* k, int* n) {
  char extra = 0;
  if (std::sscanf(shard.c_str(), "%d/%d%c", k, n, &extra) != 2 || *n < 1 || *k < 1 || *k > *n)
    throw InputError(kCli, "--shard", "'" + shard + "' is not K/N with 1 <= K <= N");
}

// Validates study options, naming the flag that sets the offending field (flag_of_field) rather
// than the options struct's field.
template <class Options>
void ValidateAsFlags(const Options& o, const std::map<std::string, std::string>& flag_of_field) {
  try {
    ThrowIfInvalid(o.Validate());
  } catch (const InputError& e) {
    const auto it = flag_of_field.find(e.field());
    throw InputError(kCli, it == flag_of_field.end() ? e.field() : it->second, MessageOf(e));
  }
}

StudyRequest ResolveTable1(CLI::App& sub, const StudyFlags& f, const Table1Flags& t) {
  StudyRequest r;
  r.action = StudyRequest::Action::kRun;
  r.table1 = true;
  r.plot = f.plot;
  r.python = f.python;
  r.progress = !f.no_progress;
  r.verbose = f.verbose;
  CheckOutputNotInput(f.out, "--out", {{"--cell", f.cell}}, OutputKind::kDirectory);
  r.out_dir = f.out;
  auto given = [&sub](const char* flag) { return sub.count(flag) > 0; };
  studies::Table1Options& o = r.table1_options;
  o.seed = f.seed;
  o.scenes = f.quick && !given("--scenes") ? 2 : t.scenes;
  o.frames = f.quick && !given("--frames") ? 4 : t.frames;
  o.decimation = t.decimation;
  o.noise = !t.no_noise;
  o.displacement_deg = t.displacement_deg;
  o.sweep_deg = t.sweep_deg;
  o.calibration_decimation = t.calibration_decimation;
  o.jobs = f.jobs;
  o.render_threads = t.threads;
  o.eval_set_root = t.eval_sets;
  o.keep_eval_sets = t.keep_eval_sets;
  o.coverage_resolution_m = t.coverage_res_mm * 1e-3;
  if (t.mask == "rectangle")
    o.detector.mask = pipeline::BoxMaskMode::kRectangle;
  else if (t.mask == "region")
    o.detector.mask = pipeline::BoxMaskMode::kRegion;
  else
    throw InputError(kCli, "--mask", "'" + t.mask + "' is not rectangle or region");
  if (t.tilts_from == "planner")
    o.tilts = studies::Table1Tilts::kPlanner;
  else if (t.tilts_from == "oracle")
    o.tilts = studies::Table1Tilts::kOracle;
  else
    throw InputError(kCli, "--tilts-from", "'" + t.tilts_from + "' is not planner or oracle");
  if (t.scan_per_target && o.tilts != studies::Table1Tilts::kPlanner)
    throw InputError(kCli, "--scan-per-target", "only with --tilts-from planner");
  o.planning.merge_targets = !t.scan_per_target;
  ParseShard(f.shard, &o.shard_index, &o.shard_count);
  ValidateAsFlags(o, FlagOfTable1Field());
  r.cell_source = f.cell.empty() ? "<built-in default>" : f.cell;
  r.cell = f.cell.empty() ? datasets::DefaultCell() : datasets::LoadCell(f.cell);
  return r;
}

StudyRequest Resolve(const std::string& action, CLI::App& sub, const StudyFlags& f) {
  StudyRequest r;
  r.plot = f.plot;
  r.python = f.python;
  r.progress = !f.no_progress;
  r.verbose = f.verbose;
  {
    std::vector<NamedInput> inputs = {{"--cell", f.cell}};
    for (const std::string& d : f.shard_dirs) inputs.push_back({"SHARD_DIR", d});
    CheckOutputNotInput(f.out, "--out", inputs, OutputKind::kDirectory);
  }
  r.out_dir = f.out;
  if (action == "merge") {
    r.action = StudyRequest::Action::kMerge;
    r.shard_dirs = f.shard_dirs;
    if (r.shard_dirs.empty()) throw InputError(kCli, "SHARD_DIR", "give at least one directory");
    return r;
  }
  r.action = StudyRequest::Action::kRun;
  studies::StudyOptions& o = r.options;
  o.kind = studies::ParseStudyKind(action, "<subcommand>");
  auto given = [&sub](const char* flag) { return sub.count(flag) > 0; };
  auto pick = [&](const char* flag, auto value, auto quick_value) {
    return f.quick && !given(flag) ? quick_value : value;
  };
  o.seed = f.seed;
  o.runs = pick("--runs", f.runs, 2);
  o.decimation = pick("--decimation", f.decimation, 4);
  o.search_decimation = f.search_decimation;
  o.reflection_tilts = f.tilts;
  if (!f.methods.empty()) o.methods = f.methods;
  o.poses = f.poses;
  if (given("--searches")) o.searches = f.searches;
  o.random_poses = f.random_poses;
  o.alg1_samples = pick("--alg1-n", f.alg1_n, 5);
  o.nlopt_max_evaluations = pick("--max-evals", f.max_evals, 40);
  o.min_reflect_points = f.min_reflect;
  o.vary_boxes = !f.fixed_boxes;
  o.min_boxes = f.min_boxes;
  o.max_boxes = f.max_boxes;
  o.displacement_deg = f.displacement_deg;
  o.converge_rotation_deg = f.converge_deg;
  o.converge_translation_mm = f.converge_mm;
  o.jobs = f.jobs;
  if (o.kind == studies::StudyKind::kMirrorAngle) {
    if (given("--angles-deg")) {
      if (given("--range") || given("--step"))
        throw InputError(kCli, "--angles-deg", "give either --angles-deg or --range/--step");
      o.angles_deg = f.angles_deg;
    } else {
      const double step = pick("--step", f.step_deg, 2.0);
      if (!std::isfinite(f.range_deg) || f.range_deg < 0.0 || f.range_deg > 30.0)
        throw InputError(kCli, "--range", "must be in [0, 30] degrees");
      if (!std::isfinite(step) || step <= 0.0)
        throw InputError(kCli, "--step", "must be > 0 degrees");
      o.angles_deg.clear();
      const int n = static_cast<int>(std::floor(f.range_deg / step + 1e-9));
      for (int k = -n; k <= n; ++k) o.angles_deg.push_back(k * step);
    }
  }
  ParseShard(f.shard, &o.shard_index, &o.shard_count);
  ValidateAsFlags(o, FlagOfField());
  r.cell_source = f.cell.empty() ? "<built-in default>" : f.cell;
  r.cell = f.cell.empty() ? datasets::DefaultCell() : datasets::LoadCell(f.cell);
  return r;
}

std::string Clock(double s) {
  if (!std::isfinite(s) || s < 0) return "--:--";
  const long t = std::lround(s);
  char buf[32];
  if (t >= 3600)
    std::snprintf(buf, sizeof buf, "%ld:%02ld:%02ld", t / 3600, (t / 60) % 60, t % 60);
  else
    std::snprintf(buf, sizeof buf, "%ld:%02ld", t / 60, t % 60);
  return buf;
}

bool Imports(const std::string& python) {
  if (python.empty()) return false;
  const std::string cmd = "\"" + python + "\" -c \"import matplotlib\" >/dev/null 2>&1";
  return std::system(cmd.c_str()) == 0;
}

void ReportFigures(const StudyRequest& r, const std::string& dir, int& exit_code) {
  const std::string script = PlotScriptPath();
  const std::string python = FindPlotPython(r.python);
  if (!r.plot) {
    std::cout << "figures: " << (python.empty() ? "/usr/bin/python3" : python) << " " << script
              << " " << dir << "\n";
    return;
  }
  if (python.empty()) {
    std::cerr << "mirrorcal: no python3 that imports matplotlib (try apt-get install "
                 "python3-matplotlib, or --python); render later with: /usr/bin/python3 "
              << script << " " << dir << "\n";
    exit_code = 1;
    return;
  }
  const std::string cmd = "\"" + python + "\" \"" + script + "\" \"" + dir + "\"";
  if (std::system(cmd.c_str()) != 0) {
    std::cerr << "mirrorcal: plotting failed: " << cmd << "\n";
    exit_code = 1;
  }
}

bool IsTable1Dir(const std::string& dir) {
  std::ifstream f(std::filesystem::path(dir) / "config.txt");
  std::string first;
  return f && std::getline(f, first) && first == "study=table1";
}

int RunTable1Request(const StudyRequest& r) {
  int exit_code = 0;
  const bool tty = r.progress && isatty(STDERR_FILENO);
  static std::atomic<int> warnings{0};
  if (!r.verbose) {
    SetLogSink([](LogLevel level, const std::string& msg) {
      if (level == LogLevel::kWarning) ++warnings;
      if (level == LogLevel::kError) std::cerr << "\n[error] " << msg << "\n";
    });
  }
  const studies::Table1Options& o = r.table1_options;
  std::cout << "study table1: cell '" << r.cell.name << "' (" << r.cell_source << "), seed " << o.seed << ", "
            << o.scenes << " scenes x " << o.frames << " frames, decimation " << o.decimation << ", mirror at";
  for (double d : o.Displacements()) std::cout << " " << d;
  std::cout << " deg, shard " << o.shard_index << "/" << o.shard_count << ", " << o.jobs << " job(s)\n";
  const auto t0 = std::chrono::steady_clock::now();
  auto elapsed = [t0] {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  };
  studies::Table1Progress progress;
  if (tty) {
    progress = [&](int done, int total, const std::string& what) {
      if (done < 0) {
        std::cerr << "\r\033[K[table1] " << what << " (" << Clock(elapsed()) << ")" << std::flush;
        return;
      }
      std::cerr << "\r\033[K[table1] frames " << done << "/" << total << ", elapsed " << Clock(elapsed()) << "  "
                << what << std::flush;
      if (done == total) std::cerr << "\n";
    };
  }
  const studies::Table1Result res = studies::RunTable1(r.cell, o, r.out_dir, progress);
  studies::WriteTable1(res, r.out_dir);
  std::cout << "\n";
  if (static_cast<int>(res.frames.size()) == res.planned_frames) {
    std::cout << studies::FormatTable1(studies::SummarizeTable1(res));
    std::cout << studies::FormatTable1Tilts(res);
  } else {
    std::cout << "shard " << o.shard_index << "/" << o.shard_count << ": " << res.frames.size() << " of "
              << res.planned_frames << " frames; `mirrorcal study merge --out DIR SHARD_DIR...` scores them\n";
  }
  for (const auto& c : res.calibrations)
    std::cout << "recalibration at " << c.displacement_deg << " deg: " << (c.success ? "ok" : "FAILED")
              << ", rotational error " << c.rotation_deg << " deg (nominal plane: " << c.nominal_rotation_deg
              << " deg)\n";
  std::cout << res.frames.size() << " frames, " << Clock(res.seconds) << " wall time; written to " << r.out_dir
            << "\n";
  if (warnings > 0) std::cout << warnings << " warnings not shown (--verbose shows them)\n";
  std::cout << std::flush;  // before the plot script writes to the same stdout
  if (o.shard_count == 1) ReportFigures(r, r.out_dir, exit_code);
  return exit_code;
}

}  // namespace

std::string PlotScriptPath() {
  if (const char* env = std::getenv("MIRRORCAL_PLOT_SCRIPT")) return env;
  // Beside the running binary's prefix: <prefix>/bin/mirrorcal -> <prefix>/share/mirrorcal, and
  // in the build tree <build>/apps/mirrorcal (or <build>/tests/...) -> <build>/share/mirrorcal.
  std::error_code ec;
  const std::filesystem::path exe = std::filesystem::read_symlink("/proc/self/exe", ec);
  if (ec) return "";
  return (exe.parent_path().parent_path() / MIRRORCAL_DATADIR_REL / "plot_study.py").string();
}

std::string FindPlotPython(const std::string& preferred) {
  if (!preferred.empty()) return Imports(preferred) ? preferred : "";
  std::vector<std::string> candidates;
  if (const char* env = std::getenv("MIRRORCAL_PYTHON")) candidates.push_back(env);
  candidates.push_back(MIRRORCAL_PYTHON);
  candidates.push_back("/usr/bin/python3");
  candidates.push_back("python3");
  for (const auto& c : candidates)
    if (Imports(c)) return c;
  return "";
}

StudyRequest ParseStudyArgs(const std::vector<std::string>& args) {
  CLI::App app{"mirrorcal study: the paper's calibration studies on the simulator", "study"};
  app.require_subcommand(1);
  StudyFlags f;
  CLI::App* poses = app.add_subcommand("poses", "Pose study: Pose 1-5 and the searched poses");
  CLI::App* angle = app.add_subcommand("mirror-angle", "Error versus true mirror angle");
  CLI::App* table1 = app.add_subcommand(
      "table1", "The paper's Table I: BEV box detection mAP and target coverage per strategy");
  CLI::App* merge = app.add_subcommand("merge", "Join --shard K/N result directories");
  AddRunOptions(poses, f, false);
  AddRunOptions(angle, f, true);
  Table1Flags t1;
  AddTable1Options(table1, f, t1);
  merge->add_option("--out", f.out, "Merged output directory")->required();
  merge->add_option("shard_dirs", f.shard_dirs, "Shard result directories")->required();
  merge->add_flag("--plot", f.plot, "Render the figures with tools/plot_study.py");
  merge->add_option("--python", f.python, "Python interpreter for --plot");
  std::vector<std::string> reversed(args.rbegin(), args.rend());  // CLI11 consumes from the back
  try {
    app.parse(reversed);
  } catch (const CLI::CallForHelp& e) {
    StudyRequest r;
    r.action = StudyRequest::Action::kHelp;
    std::ostringstream out, err;
    app.exit(e, out, err);
    r.help_text = out.str();
    return r;
  } catch (const CLI::ParseError& e) {
    throw InputError(kCli, "<args>", e.what());
  }
  if (table1->parsed()) return ResolveTable1(*table1, f, t1);
  CLI::App* sub = poses->parsed() ? poses : angle->parsed() ? angle : merge;
  return Resolve(sub->get_name(), *sub, f);
}

int RunStudyRequest(const StudyRequest& r) {
  if (r.action == StudyRequest::Action::kHelp) {
    std::cout << r.help_text;
    return 0;
  }
  int exit_code = 0;
  if (r.action == StudyRequest::Action::kMerge && IsTable1Dir(r.shard_dirs.at(0))) {
    const studies::Table1Result m = studies::MergeTable1(r.shard_dirs, r.out_dir);
    std::cout << "merged " << r.shard_dirs.size() << " shards, " << m.frames.size() << " frames into "
              << r.out_dir << "\n\n"
              << studies::FormatTable1(studies::SummarizeTable1(m)) << std::flush;
    ReportFigures(r, r.out_dir, exit_code);
    return exit_code;
  }
  if (r.action == StudyRequest::Action::kRun && r.table1) return RunTable1Request(r);
  if (r.action == StudyRequest::Action::kMerge) {
    const studies::StudyResult m = studies::MergeStudies(r.shard_dirs, r.out_dir);
    std::cout << "merged " << r.shard_dirs.size() << " shards, " << m.records.size()
              << " runs into " << r.out_dir << "\n\n"
              << studies::FormatSummaryTable(m);
    ReportFigures(r, r.out_dir, exit_code);
    return exit_code;
  }
  const bool tty = r.progress && isatty(STDERR_FILENO);
  // Hundreds of calibrations repeat the same warnings ("tilt radius unobservable"): count them
  // unless --verbose; errors still print.
  static std::atomic<int> warnings{0};
  if (!r.verbose) {
    SetLogSink([](LogLevel level, const std::string& msg) {
      if (level == LogLevel::kWarning) ++warnings;
      if (level == LogLevel::kError) std::cerr << "\n[error] " << msg << "\n";
    });
  }
  const auto t0 = std::chrono::steady_clock::now();
  auto elapsed = [t0] {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  };
  double runs_t0 = 0.0;  // when the runs started (after the poses were found)
  studies::StudyProgress progress;
  if (tty) {
    progress = [&](int done, int total, const std::string& what) {
      if (done < 0) {
        runs_t0 = elapsed();
        std::cerr << "\r\033[K[study] poses: " << what << " found (" << Clock(elapsed()) << ")"
                  << std::flush;
        return;
      }
      const double rate = (elapsed() - runs_t0) / std::max(1, done);
      std::cerr << "\r\033[K[study] runs " << done << "/" << total << " ("
                << (100 * done / std::max(1, total)) << "%), elapsed " << Clock(elapsed())
                << ", ETA " << Clock(rate * (total - done)) << "  " << what << std::flush;
      if (done == total) std::cerr << "\n";
    };
  }
  const studies::StudyOptions& o = r.options;
  std::cout << "study " << studies::ToString(o.kind) << ": cell '" << r.cell.name << "' ("
            << r.cell_source << "), seed " << o.seed << ", " << o.runs << " runs, decimation "
            << o.decimation << " (search " << o.search_decimation << "), shard " << o.shard_index
            << "/" << o.shard_count << ", " << o.jobs << " job(s)\n";
  const studies::StudyResult res = studies::RunStudy(r.cell, o, progress);
  if (tty && res.records.empty()) std::cerr << "\n";
  studies::WriteStudy(res, r.out_dir);
  int failed = 0;
  for (const auto& x : res.records) failed += x.success ? 0 : 1;
  std::cout << "\nposes (N_points at decimation " << o.search_decimation << "):\n"
            << studies::FormatPoseTable(res) << "\n"
            << studies::FormatSummaryTable(res) << "\n"
            << res.records.size() << " of " << res.planned_runs << " planned runs (" << failed
            << " failed), " << Clock(res.seconds) << " wall time; written to " << r.out_dir << "\n";
  if (warnings > 0)
    std::cout << warnings << " calibration warnings not shown (--verbose shows them)\n";
  if (o.shard_count == 1) ReportFigures(r, r.out_dir, exit_code);
  return exit_code;
}

void RegisterStudy(CLI::App& app, int& exit_code) {
  auto* cmd = app.add_subcommand(
      "study", "Studies: `study poses|mirror-angle|table1|merge ...` (see study --help)");
  cmd->prefix_command();
  cmd->set_help_flag();  // `study --help` goes to ParseStudyArgs, which lists the subcommands
  cmd->callback([cmd, &exit_code] {
    std::vector<std::string> args = cmd->remaining();
    exit_code = RunStudyRequest(ParseStudyArgs(args));
  });
}

}  // namespace mirrorcal::apps
