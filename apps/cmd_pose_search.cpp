// `mirrorcal pose-search`: choose the robot pose used as the calibration target.
//   alg1          the paper's Algorithm 1 (coordinate-wise grid, spends captures on the cell; here
//                 the simulator or recorded captures stand in for the cell)
//   nlopt-points  NLopt global + local search on the digital twin, maximising N_points
//   nlopt-info    the same, maximising the predicted information about (n, d, r)
#include <chrono>
#include <cmath>
#include <iomanip>
#include <iostream>
#include <limits>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include "commands.hpp"
#include "mirrorcal/datasets/cell.hpp"
#include "mirrorcal/datasets/file_io.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/calib/pose_search.hpp"
#include "mirrorcal/calib/sensing_backend.hpp"

namespace mirrorcal::apps {
namespace {


struct PoseSearchArgs {
  std::string cell_path;
  std::string method = "alg1";
  std::vector<int> joints = {2, 3};
  int n = 10;
  double alpha = 2.0;
  /// Explicit override of the cell's height threshold (mm); NaN: the cell's.
  double height_threshold_mm = std::numeric_limits<double>::quiet_NaN();
  int decimation = 4;
  int max_evals = 200;
  std::uint64_t seed = 1;
  std::string criterion = "logdet";
  std::string global_algorithm = "GN_DIRECT_L";
  std::string local_algorithm = "LN_BOBYQA";
  std::string recorded_dir;
  bool json = false;
};

std::string Num(double v, int precision = 4) {
  if (!std::isfinite(v)) return "null";
  std::ostringstream os;
  os << std::setprecision(precision) << std::fixed << v;
  return os.str();
}

std::string JointsDeg(const std::vector<double>& q, int precision = 2) {
  std::ostringstream os;
  os << "[";
  for (std::size_t k = 0; k < q.size(); ++k) os << (k ? ", " : "") << Num(q[k] * kRadToDeg, precision);
  os << "]";
  return os.str();
}

int Run(const PoseSearchArgs& a) {
  const datasets::CellConfig cell =
      a.cell_path.empty() ? datasets::DefaultCell() : datasets::LoadCell(a.cell_path);
  if (cell.robots.empty()) throw InputError(a.cell_path, "robots", "the cell has no robot");
  const std::vector<double> q0(cell.robots[0].joints_rad.begin(),
                               cell.robots[0].joints_rad.end());
  calib::PointCountOptions counting;
  counting.alpha = a.alpha;
  if (!std::isnan(a.height_threshold_mm))
    counting.height_threshold_override_m = a.height_threshold_mm * 1e-3;

  calib::SimulatorBackendOptions so;
  so.decimation = a.decimation;
  std::unique_ptr<calib::SensingBackend> backend;
  if (!a.recorded_dir.empty()) {
    if (a.method != "alg1")
      throw InputError("<cli>", "--recorded", "recorded captures serve --method alg1 only");
    backend = std::make_unique<calib::RecordedBackend>(a.recorded_dir);
  } else {
    backend = std::make_unique<calib::SimulatorBackend>(cell, so);
  }

  calib::PoseSearchResult res;
  if (a.method == "alg1") {
    calib::Algorithm1Options o;
    o.joints = a.joints;
    o.samples_per_joint = a.n;
    o.counting = counting;
    res = calib::RunAlgorithm1(*backend, cell, q0, o);
  } else if (a.method == "nlopt-points" || a.method == "nlopt-info") {
    calib::ModelSearchOptions o;
    o.joints = a.joints;
    o.max_evaluations = a.max_evals;
    o.seed = a.seed;
    o.counting = counting;
    o.global_algorithm = a.global_algorithm;
    o.local_algorithm = a.local_algorithm == "none" ? "" : a.local_algorithm;
    if (a.method == "nlopt-points") {
      o.criterion = calib::SearchCriterion::kPoints;
    } else if (a.criterion == "logdet") {
      o.criterion = calib::SearchCriterion::kLogDetInformation;
    } else if (a.criterion == "min-eig") {
      o.criterion = calib::SearchCriterion::kMinEigenvalue;
    } else {
      throw InputError("<cli>", "--criterion", "must be logdet or min-eig");
    }
    res = calib::RunModelSearch(*backend, cell, q0, o);
  } else {
    throw InputError("<cli>", "--method", "must be alg1, nlopt-points or nlopt-info");
  }

  const calib::InformationPrediction& info = res.information;
  if (a.json) {
    std::cout << PoseSearchJson(a.method, cell.name, backend->name(), res);
  } else {
    std::cout << "pose search: method " << a.method << ", cell '" << cell.name << "', backend "
              << backend->name() << "\n"
              << "  searched joints:";
    for (int j : a.joints) std::cout << " " << j;
    std::cout << " (alpha " << a.alpha << ", height threshold "
              << calib::EffectiveHeightThreshold(cell, counting) * 1e3 << " mm, "
              << (counting.height_threshold_override_m ? "--height-threshold-mm override"
                                                       : "the cell's")
              << ")\n"
              << "  result: " << (res.success ? "ok" : "FAILED") << " (" << res.termination
              << ")\n"
              << "  chosen joints (deg): " << JointsDeg(res.joints_rad) << "\n"
              << "  N_points = " << Num(res.points.n_points, 0) << " (N_direct "
              << res.points.direct << ", N_reflect " << res.points.reflect << ")\n"
              << "  criterion value: " << Num(res.objective, 3) << "\n"
              << "  floor clearance: " << Num(res.floor_clearance_m * 1e3, 1) << " mm\n";
    if (info.invertible) {
      std::cout << "  predicted std (full resolution, " << info.overlap_points
                << " overlap points): normal " << Num(info.normal_std_rad * kRadToDeg, 5)
                << " deg, d " << Num(info.offset_std_m * 1e3, 4) << " mm, r "
                << Num(info.radius_std_m * 1e3, 4) << " mm\n";
    } else {
      std::cout << "  predicted std: not available (" << info.overlap_points
                << " overlap points; information singular)\n";
    }
    std::cout << "  captures spent: " << res.captures_spent << "\n"
              << "  model evaluations: " << res.model_evaluations << " (objective evaluations "
              << res.objective_evaluations << ")\n"
              << "  wall time: " << Num(res.seconds, 2) << " s\n";
  }
  return res.success ? 0 : 1;
}

}  // namespace

std::string PoseSearchJson(const std::string& method, const std::string& cell_name,
                           const std::string& backend_name, const calib::PoseSearchResult& res) {
  const calib::InformationPrediction& info = res.information;
  std::ostringstream os;
  os << "{\n"
     << "  \"method\": " << datasets::JsonString(method) << ",\n"
     << "  \"cell\": " << datasets::JsonString(cell_name) << ",\n"
     << "  \"backend\": " << datasets::JsonString(backend_name) << ",\n"
     << "  \"success\": " << (res.success ? "true" : "false") << ",\n"
     << "  \"termination\": " << datasets::JsonString(res.termination) << ",\n"
     << "  \"joints_deg\": " << JointsDeg(res.joints_rad, 4) << ",\n"
     << "  \"n_points\": " << Num(res.points.n_points, 1) << ",\n"
     << "  \"n_direct\": " << res.points.direct << ",\n"
     << "  \"n_reflect\": " << res.points.reflect << ",\n"
     << "  \"objective\": " << Num(res.objective, 6) << ",\n"
     << "  \"floor_clearance_mm\": " << Num(res.floor_clearance_m * 1e3, 1) << ",\n"
     << "  \"overlap_points\": " << info.overlap_points << ",\n"
     << "  \"predicted_normal_std_deg\": "
     << (info.invertible ? Num(info.normal_std_rad * kRadToDeg, 6) : "null") << ",\n"
     << "  \"predicted_offset_std_mm\": "
     << (info.invertible ? Num(info.offset_std_m * 1e3, 6) : "null") << ",\n"
     << "  \"predicted_radius_std_mm\": "
     << (info.invertible ? Num(info.radius_std_m * 1e3, 6) : "null") << ",\n"
     << "  \"captures_spent\": " << res.captures_spent << ",\n"
     << "  \"model_evaluations\": " << res.model_evaluations << ",\n"
     << "  \"objective_evaluations\": " << res.objective_evaluations << ",\n"
     << "  \"seconds\": " << Num(res.seconds, 3) << "\n"
     << "}\n";
  return os.str();
}

void RegisterPoseSearch(CLI::App& app, int& exit_code) {
  auto* cmd = app.add_subcommand("pose-search", "Choose the robot pose used as calibration target");
  static PoseSearchArgs args;
  cmd->add_option("--cell", args.cell_path, "Cell file (default: the built-in default cell)");
  cmd->add_option("--method", args.method, "alg1 | nlopt-points | nlopt-info")
      ->check(CLI::IsMember({"alg1", "nlopt-points", "nlopt-info"}));
  cmd->add_option("--joints", args.joints, "Searched joints, 1-based, in order (paper: 2,3)")
      ->delimiter(',');
  cmd->add_option("--n", args.n, "alg1: angles per joint, evenly across its limits (paper: 10)");
  cmd->add_option("--alpha", args.alpha, "Weight of reflected points in N_points (paper: 2)");
  cmd->add_option("--height-threshold-mm", args.height_threshold_mm,
                  "Override of the cell's height threshold (mm above the floor; default: the "
                  "cell's height_threshold_m, docs/cell.md)");
  cmd->add_option("--decimation", args.decimation, "Simulator pixel decimation");
  cmd->add_option("--max-evals", args.max_evals, "nlopt: objective evaluations (global + local)");
  cmd->add_option("--seed", args.seed, "nlopt: random seed (stochastic algorithms)");
  cmd->add_option("--criterion", args.criterion, "nlopt-info: logdet | min-eig");
  cmd->add_option("--global", args.global_algorithm, "nlopt: global algorithm (GN_DIRECT_L, ...)");
  cmd->add_option("--local", args.local_algorithm, "nlopt: local polish (LN_BOBYQA, ..., none)");
  cmd->add_option("--recorded", args.recorded_dir,
                  "alg1: directory of recorded captures with poses.yaml instead of the simulator");
  cmd->add_flag("--json", args.json, "Print the result as JSON");
  cmd->callback([&exit_code] { exit_code = Run(args); });
}

}  // namespace mirrorcal::apps
