// `mirrorcal calibrate`: estimates the mirror plane and the tilt radius from captures.
// Results go to stdout (a one-screen summary, or JSON with --json), logs to stderr. A failed
// calibration exits 1 with the reason and never creates or touches the output file; bad input
// exits 2 (main.cpp) naming the file and the field. A calibration the model check
// (calib::ModelMisfit, on by default) flags as a misfit is written, with model_check.verdict
// misfit, and exits 3: the estimate is not to be installed as if it fitted.
#include <cmath>
#include <iomanip>
#include <iostream>
#include <sstream>

#include "commands.hpp"
#include "mirrorcal/datasets/capture_io.hpp"
#include "mirrorcal/datasets/file_io.hpp"
#include "mirrorcal/datasets/cell.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/calib/calibration_file.hpp"
#include "mirrorcal/datasets/simulated_calibration.hpp"
#include "mirrorcal/calib/reaim.hpp"
#include "mirrorcal/calib/capture_problem.hpp"
#include "mirrorcal/geometry/limits.hpp"

namespace mirrorcal::apps {
namespace {


struct CalibrateArgs {
  std::string cell;
  std::vector<std::string> captures;
  std::string out;
  bool json = false;
  std::string method = "constrained";
  std::string selection = "static-surfaces";
  int mirror = 0;
  std::string sensor = "main";
  int threads = 1;
  std::uint64_t seed = 1;
  double max_residual_mm = 10.0;
  bool estimate_encoder_offset = false;
  bool model_check = true;      // --model-check (the default) / --no-model-check
};

void PrintHuman(const calib::CalibrationSummary& s, const calib::CalibrationProvenance& p,
                const std::string& out, std::size_t nan_dropped) {
  std::ostringstream os;
  os << std::fixed;
  os << "mirrorcal calibrate: " << (s.success ? "OK" : "FAILED") << " (" << s.termination
     << ")\n";
  if (nan_dropped > 0)
    os << "  input: " << nan_dropped
       << " NaN points dropped from unorganised clouds on load (docs/formats.md)\n";
  if (!s.success) {
    os << "  reason: " << s.failure_reason << "\n  output file not written\n";
    std::cout << os.str();
    return;
  }
  os << "  method " << calib::ToString(s.method) << ", points " << calib::ToString(s.selection)
     << ", " << p.captures.size() << " capture(s)\n"
     << std::setprecision(6) << "  mirror plane (base frame): n = (" << s.plane.n.x() << ", "
     << s.plane.n.y() << ", " << s.plane.n.z() << "), d = " << std::setprecision(5)
     << s.plane.d << " m\n"
     << std::setprecision(4) << "    normal std " << s.normal_std_rad * kRadToDeg
     << " deg, offset std " << s.offset_std_m * 1e3 << " mm\n";
  os << "  tilt radius r = " << s.tilt_radius_m * 1e3 << " mm";
  if (s.radius_estimated) {
    os << " (std " << s.radius_std_m * 1e3 << " mm)\n";
  } else {
    os << " (held at its prior: not observable from these scans)\n";
  }
  if (s.encoder_offset_estimated) {
    os << std::setprecision(4) << "  encoder zero offset " << s.encoder_offset_rad * kRadToDeg
       << " deg (std " << s.encoder_offset_std_rad * kRadToDeg << " deg)\n";
  }
  if (s.mirror_glass.enabled())
    os << std::setprecision(4) << "  second-surface glass (the cell's mirrors[i].glass) "
       << s.mirror_glass.thickness_m * 1e3 << " mm, n " << s.mirror_glass.refractive_index
       << ", n_g " << s.mirror_glass.group_index
       << ": the plane is its front face; virtual points are corrected before H_real_virtual\n";
  os << "  H_real_virtual =\n";
  for (int r = 0; r < 4; ++r) {
    os << "    [";
    for (int c = 0; c < 4; ++c) os << (c ? ", " : "") << std::setw(10) << std::setprecision(6)
                                   << s.H_real_virtual(r, c);
    os << "]\n";
  }
  os << std::setprecision(3) << "  residuals: rms " << s.residual_rms_m * 1e3 << " mm, median "
     << s.residual_median_m * 1e3 << " mm, p95 " << s.residual_p95_m * 1e3 << " mm\n"
     << "  inliers " << s.inliers << " (" << std::setprecision(1) << s.inlier_ratio * 100
     << "% of the virtual points), overlap " << s.overlap * 100 << "%, structure support "
     << s.structure_support * 100 << "%\n";
  if (s.misfit.computed) {
    const calib::ModelMisfit& m = s.misfit;
    auto term_of = [&](const std::string& name) -> const calib::MisfitTerm* {
      for (const calib::MisfitTerm& t : m.terms)
        if (t.name == name) return &t;
      return nullptr;
    };
    auto shift = [&](const calib::MisfitTerm& t) {
      std::ostringstream ss;
      ss << std::setprecision(3) << t.shift_rotation_deg << " deg / " << t.shift_translation_mm
         << " mm" << (t.shift_radius_mm > 0.0 ? " / r " : "");
      if (t.shift_radius_mm > 0.0) ss << t.shift_radius_mm << " mm";
      return ss.str();
    };
    if (m.flagged) {
      const calib::MisfitTerm* t = term_of(m.flagged_term);
      os << std::setprecision(3) << "  model check: THE MODEL DOES NOT FIT: " << m.flagged_term;
      if (t && t->std == 0.0) {
        // A share judged against a limit, not a z (free_space_in_front).
        os << " " << t->value << " " << t->unit
           << " of the judged virtual points in space the direct scan saw empty (limit "
           << m.max_free_space_in_front_percent << " %)";
      } else {
        if (t)
          os << " " << t->value << " +- " << t->std << " " << t->unit << " (z "
             << std::setprecision(1) << t->z() << "), which moves the calibration by "
             << shift(*t);
        os << std::setprecision(3) << " (limits: |z| > " << m.z_limit << " and more than "
           << m.min_rotation_deg << " deg / " << m.min_translation_mm << " mm / r "
           << m.min_radius_mm << " mm)";
      }
      os << "; the plane and its stds above do not hold (docs/accuracy.md, \"Model misfit\")\n";
    } else {
      const calib::MisfitTerm* t = term_of(m.worst);
      os << std::setprecision(1) << "  model check: fits (largest tested statistic " << m.worst
         << " at " << m.max_abs_z << " std";
      if (t && m.significant)
        os << ", significant but it moves the calibration by only " << shift(*t);
      os << "; jackknife over " << m.groups << " tiles)\n";
    }
  }
  os << std::setprecision(1) << "  iterations: ICP " << s.icp_iterations << ", joint solves " << s.outer_iterations
     << " (Ceres " << s.ceres_iterations << "), " << std::setprecision(2) << s.seconds << " s\n"
     << "  written: " << out << "\n";
  std::cout << os.str();
}

int RunCalibrate(const CalibrateArgs& a) {
  if (a.captures.empty()) throw InputError("<cli>", "--capture", "at least one capture is needed");
  // Every argument is checked before anything is loaded.
  if (!(a.max_residual_mm > 0.0)) throw InputError("<cli>", "--max-residual-mm", "must be > 0");
  if (a.threads < 1 || a.threads > kMaxThreads)
    throw InputError("<cli>", "--threads", "must be in [1, " + std::to_string(kMaxThreads) + "]");
  std::vector<NamedInput> inputs;
  for (const std::string& c : a.captures) inputs.push_back({"--capture", c});
  inputs.push_back({"--cell", a.cell});
  CheckOutputNotInput(a.out, "--out", inputs, OutputKind::kFile);
  const datasets::CellConfig cell = datasets::LoadCell(a.cell);
  calib::CalibrationProvenance prov;
  prov.mirrorcal_version = MIRRORCAL_VERSION;
  prov.created_utc = calib::UtcNow();
  prov.cell = a.cell;
  prov.mirror_index = a.mirror;
  prov.sensor_id = a.sensor;
  std::vector<datasets::Capture> captures;
  std::size_t nan_dropped = 0;
  for (const std::string& dir : a.captures) {
    captures.push_back(datasets::LoadCapture(dir));
    prov.captures.push_back(dir);
    prov.capture_hashes.push_back(datasets::HashCapture(dir));
    std::size_t dropped = 0;
    for (const datasets::Scan& scan : captures.back().scans) dropped += scan.nan_points_dropped;
    nan_dropped += dropped;
    Log(LogLevel::kInfo, "loaded " + dir + " (" + std::to_string(captures.back().scans.size()) +
                             " scans, " + prov.capture_hashes.back() +
                             (dropped > 0 ? ", " + std::to_string(dropped) +
                                                " NaN points of unorganised clouds dropped"
                                          : std::string()) +
                             ")");
  }
  const calib::CalibrationProblem problem =
      calib::MakeCalibrationProblem(cell, captures, a.mirror, a.sensor, a.captures.front());
  calib::CalibrationOptions o;
  o.method = calib::ParseMethod(a.method, "--method");
  o.selection = calib::ParseSelection(a.selection, "--selection");
  o.threads = a.threads;
  o.seed = a.seed;
  o.gates.max_residual_rms_m = a.max_residual_mm * 1e-3;
  o.estimate_encoder_offset = a.estimate_encoder_offset;
  o.misfit.enabled = a.model_check;
  calib::CalibrationSummary s = calib::Calibrate(problem, o);
  if (!s.success && s.termination == geometry::Termination::kNoOverlap &&
      o.method == calib::Method::kConstrained) {
    // A recorded capture cannot be re-taken here: when the data still hold a coarse mirror,
    // say at which tilts to take them again (calib/reaim.hpp).
    const calib::CoarseMirror coarse = calib::EstimateMirrorCoarsely(problem, o);
    const std::string advice =
        calib::ReaimAdvice(cell, datasets::SceneState::FromCell(cell), a.cell, coarse, {}, a.mirror);
    if (!advice.empty()) s.failure_reason += "; " + advice;
  }
  if (s.success) datasets::WriteFileAtomically(a.out, calib::CalibrationToYaml(s, prov));
  if (a.json) {
    std::cout << calib::CalibrationToJson(s, prov) << "\n";
  } else {
    PrintHuman(s, prov, a.out, nan_dropped);
  }
  if (!s.success) {
    std::cerr << "mirrorcal calibrate: failed (" << s.termination << "): " << s.failure_reason
              << "\n";
    return 1;
  }
  if (s.misfit.flagged) {
    // Written (to inspect, with model_check.verdict misfit) but not a success: a script that
    // installs on exit 0 must not install a calibration the model check says does not fit.
    std::cerr << "mirrorcal calibrate: the model does not fit (" << s.misfit.flagged_term
              << "): " << a.out << " written with model_check.verdict misfit; exit 3\n";
    return 3;
  }
  return 0;
}

}  // namespace

void RegisterCalibrate(CLI::App& app, int& exit_code) {
  auto* cmd = app.add_subcommand(
      "calibrate", "Estimate the mirror plane and tilt radius from direct and reflection scans");
  static CalibrateArgs args;
  cmd->add_option("--cell", args.cell, "Cell file (YAML, docs/cell.md)")->required();
  cmd->add_option("--capture", args.captures, "Capture directory (repeatable, docs/formats.md)")
      ->required();
  cmd->add_option("--out", args.out, "Calibration file to write (YAML, docs/formats.md)")
      ->required();
  cmd->add_flag("--json", args.json, "Print the result as JSON instead of the summary");
  cmd->add_option("--method", args.method, "constrained (default) or rigid (the paper's)");
  cmd->add_option("--selection", args.selection, "static-surfaces (default) or robot-only");
  cmd->add_option("--mirror", args.mirror, "Index of the mirror in the cell file");
  cmd->add_option("--sensor", args.sensor, "Sensor id of the scans to use");
  cmd->add_option("--threads", args.threads, "Solver threads (results do not depend on it)");
  cmd->add_option("--seed", args.seed, "Seed of the RANSAC initialisation");
  cmd->add_option("--max-residual-mm", args.max_residual_mm,
                  "Fail when the residual RMS exceeds this (mm)");
  cmd->add_flag("--estimate-encoder-offset", args.estimate_encoder_offset,
                "Also estimate the tilt encoder's zero offset (from the floor in the direct scan)");
  cmd->add_flag("--model-check,!--no-model-check", args.model_check,
                "Test the data for what the model leaves out (tilt axis, range bias, bow, glass, "
                "encoder offset; docs/accuracy.md, \"Model misfit\"), on by default: a "
                "model_check block in the file and the JSON; when the model does not fit, a "
                "warning and exit 3 (the file is written). --no-model-check skips it");
  cmd->callback([&exit_code] { exit_code = RunCalibrate(args); });
}

}  // namespace mirrorcal::apps
