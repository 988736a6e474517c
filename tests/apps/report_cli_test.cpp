// `mirrorcal report` end to end through mirrorcal_cli (apps/cmd_report.cpp) on a simulated
// capture with a displaced mirror: the report of the calibration, of the nominal mirror and of a
// deliberately wrong calibration (the residuals in report.json tell them apart), the
// uncertainty figures against a Monte Carlo over the file's covariance, bad inputs named, the
// output directory rules, and the page rendered by headless Chromium (skipped when absent).
#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iostream>
#include <random>
#include <sstream>

#include "commands.hpp"
#include "mirrorcal/calib/calibration_file.hpp"
#include "mirrorcal/calib/capture_problem.hpp"
#include "mirrorcal/calib/report.hpp"
#include "mirrorcal/datasets/capture_io.hpp"
#include "mirrorcal/datasets/file_io.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/tilt.hpp"

namespace mirrorcal::apps {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

fs::path Dir() {
  static const fs::path d = [] {
    const fs::path p = fs::path(MIRRORCAL_TEST_TMP_DIR) / ("report_cli-" + std::to_string(::getpid()));
    fs::remove_all(p);
    fs::create_directories(p);
    return p;
  }();
  return d;
}

json ReadJson(const fs::path& p) {
  std::ifstream f(p);
  return json::parse(f);
}

// The calibration summary written with its provenance, with the plane optionally turned about
// the vertical by `turn_deg` and shifted along its normal by `shift_mm` (a wrong calibration).
void WriteCalibration(calib::CalibrationSummary s, const fs::path& path, double turn_deg = 0.0,
                      double shift_mm = 0.0) {
  const Mat3 R = Eigen::AngleAxisd(turn_deg * kDegToRad, Vec3::UnitY()).toRotationMatrix();
  s.plane = geometry::Plane{R * s.plane.n, s.plane.d + shift_mm * 1e-3}.Canonical();
  s.H_real_virtual = geometry::ReflectionMatrix(s.plane);
  calib::CalibrationProvenance p;
  p.mirrorcal_version = "test";
  p.created_utc = "2026-12-17T00:00:00Z";
  p.cell = (Dir() / "capture" / "cell.yaml").string();
  datasets::WriteFileAtomically(path.string(), calib::CalibrationToYaml(s, p));
}

class ReportCli : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    const fs::path cap = Dir() / "capture";
    // The mirror displaced by 1.5 deg / -1 deg and 8 mm, so that the nominal mirror is
    // visibly wrong; decimation 2 keeps the test short.
    const SimulateRequest sim = ParseSimulateArgs(
        {"--out", cap.string(), "--seed", "3", "--mirror-rot-h-deg", "1.5", "--mirror-rot-v-deg",
         "-1", "--mirror-shift-mm=8,0,0", "--tilts", "auto", "--decimation", "2"});
    ASSERT_EQ(RunSimulate(sim), 0);
    const datasets::CellConfig cell = datasets::LoadCell((cap / "cell.yaml").string());
    const calib::CalibrationProblem problem =
        calib::MakeCalibrationProblem(cell, {datasets::LoadCapture(cap.string())});
    summary_ = new calib::CalibrationSummary(calib::Calibrate(problem));
    ASSERT_TRUE(summary_->success) << summary_->failure_reason;
    WriteCalibration(*summary_, Dir() / "good.yaml");
    WriteCalibration(*summary_, Dir() / "wrong.yaml", 0.4, 6.0);
  }
  static void TearDownTestSuite() { delete summary_; }

  static int Report(const std::string& calibration, const fs::path& out,
                    std::vector<std::string> extra = {}) {
    std::vector<std::string> args = {"--calibration", calibration, "--capture",
                                     (Dir() / "capture").string(), "--out", out.string()};
    args.insert(args.end(), extra.begin(), extra.end());
    return RunReport(ParseReportArgs(args));
  }

  static calib::CalibrationSummary* summary_;
};
calib::CalibrationSummary* ReportCli::summary_ = nullptr;

// The figures are real images: most pixels not white, many distinct colours (python + matplotlib
// decode them; the page itself is checked the same way after Chromium renders it).
bool ImagesAreNonTrivial(const std::vector<fs::path>& pngs, std::string* log) {
  const std::string python = FindPlotPython();
  if (python.empty()) {
    *log = "no python3 with matplotlib";
    return false;
  }
  std::ostringstream cmd;
  cmd << "\"" << python << "\" -c '"
      << "import sys, matplotlib.image as mi, numpy as np\n"
      << "for p in sys.argv[1:]:\n"
      << "  a = mi.imread(p)[..., :3]\n"
      << "  ink = (a.min(axis=2) < 0.9).mean()\n"
      << "  colours = len(np.unique((a * 31).astype(int).reshape(-1, 3), axis=0))\n"
      << "  print(p, a.shape, \"ink %.3f colours %d\" % (ink, colours))\n"
      << "  assert a.shape[0] > 300 and a.shape[1] > 400, a.shape\n"
      << "  assert ink > 0.03 and colours > 40, (ink, colours)\n"
      << "'";
  for (const fs::path& p : pngs) cmd << " \"" << p.string() << "\"";
  cmd << " > \"" << (Dir() / "images.log").string() << "\" 2>&1";
  const int rc = std::system(cmd.str().c_str());
  std::ifstream f(Dir() / "images.log");
  std::ostringstream os;
  os << f.rdbuf();
  *log = os.str();
  return rc == 0;
}

TEST_F(ReportCli, GoodNominalAndWrongCalibrationsAreToldApartByTheirResiduals) {
  ASSERT_EQ(Report((Dir() / "good.yaml").string(), Dir() / "good"), 0);
  ASSERT_EQ(Report((Dir() / "wrong.yaml").string(), Dir() / "wrong"), 0);
  const json good = ReadJson(Dir() / "good" / "report.json");
  const json wrong = ReadJson(Dir() / "wrong" / "report.json");
  const json& g = good["residuals"]["calibrated"];
  const json& n = good["residuals"]["nominal"];
  const json& w = wrong["residuals"]["calibrated"];
  const double g_rms = g["rms_mm"], n_rms = n["rms_mm"], w_rms = w["rms_mm"];
  std::cout << "rms: calibrated " << g_rms << " mm (" << g["matched"] << "/" << g["selected"]
            << "), nominal " << n_rms << " mm (" << n["matched"] << "), wrong " << w_rms
            << " mm (" << w["matched"] << "), wrong mean " << w["mean_mm"] << " mm\n";
  EXPECT_TRUE(g["ok"].get<bool>());
  EXPECT_TRUE(good["agreement"]["consistent"].get<bool>()) << good["agreement"]["reason"];
  EXPECT_FALSE(wrong["agreement"]["consistent"].get<bool>()) << wrong["agreement"]["reason"];
  // The calibration explains the capture at the sensor's noise (1 mm at 2 m).
  EXPECT_LT(g_rms, 3.0);
  EXPECT_GT(g["inlier_ratio"].get<double>(), 0.8);
  // The wrong one and the nominal one do not: several times the rms, or most pairs lost.
  EXPECT_GT(w_rms, 2.5 * g_rms);
  EXPECT_GT(n_rms, 2.5 * g_rms);
  EXPECT_GT(std::abs(w["mean_mm"].get<double>()), 3.0 * std::abs(g["mean_mm"].get<double>()));
  // Per tilt, every tilt of the good calibration is fine and every tilt of the wrong one worse.
  ASSERT_EQ(g["per_tilt"].size(), w["per_tilt"].size());
  ASSERT_GE(g["per_tilt"].size(), 1u);
  for (std::size_t k = 0; k < g["per_tilt"].size(); ++k)
    EXPECT_GT(w["per_tilt"][k]["rms_mm"].get<double>(), 2.0 * g["per_tilt"][k]["rms_mm"].get<double>());
  // The change from nominal is the displacement the simulator applied (about 1.8 deg, mm-scale).
  EXPECT_GT(good["change_from_nominal"]["normal_deg"].get<double>(), 1.0);
  const std::string term = good["calibration"]["termination"];
  EXPECT_TRUE(term == "converged" || term == "max_iterations") << term;
}

TEST_F(ReportCli, UncertaintyFiguresMatchMonteCarloOverTheFileCovariance) {
  const fs::path out = Dir() / "unc";
  ASSERT_EQ(Report((Dir() / "good.yaml").string(), out, {"--grid-mm", "100", "--no-figures"}), 0);
  const json j = ReadJson(out / "report.json");
  const json& u = j["uncertainty"];
  ASSERT_TRUE(u["computed"].get<bool>()) << u["message"];
  const calib::ReportCalibration cal = calib::LoadReportCalibration((Dir() / "good.yaml").string());
  ASSERT_TRUE(cal.has_covariance);
  const geometry::Plane plane = cal.estimate.plane.Canonical();
  const double r = cal.estimate.tilt_radius_m;
  // Independent Monte Carlo at every grid point the report lists (uncertainty.csv).
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, 5, 5>> eig(cal.covariance);
  const Eigen::Matrix<double, 5, 5> S =
      eig.eigenvectors() * eig.eigenvalues().cwiseMax(0.0).cwiseSqrt().asDiagonal();
  const datasets::CellConfig cell = datasets::LoadCell((Dir() / "capture" / "cell.yaml").string());
  const Mat4 T_base_world = cell.T_world_base().inverse();
  std::ifstream csv(out / "uncertainty.csv");
  std::string line;
  std::getline(csv, line);
  std::mt19937_64 rng(3);
  std::normal_distribution<double> gauss;
  std::vector<double> mc, reported;
  while (std::getline(csv, line)) {
    std::stringstream ss(line);
    std::string f[5];
    for (auto& x : f) std::getline(ss, x, ',');
    if (f[2] == "nan") continue;
    const Vec3 X = Apply(T_base_world, Vec3(std::stod(f[0]), std::stod(f[1]), 0.0));
    const double theta = std::stod(f[4]) * kDegToRad;
    const Vec3 v = Apply(Mat4(geometry::TiltTransform(theta, r).inverse()), geometry::Reflect(plane, X));
    double sum2 = 0.0;
    const int draws = 2000;
    for (int k = 0; k < draws; ++k) {
      Eigen::Matrix<double, 5, 1> z;
      for (int i = 0; i < 5; ++i) z(i) = gauss(rng);
      const Eigen::Matrix<double, 5, 1> dp = S * z;
      const geometry::Plane p2{(plane.n + dp.head<3>()).normalized(), plane.d + dp(3)};
      sum2 += (geometry::Reflect(p2, Apply(geometry::TiltTransform(theta, r + dp(4)), v)) - X)
                  .squaredNorm();
    }
    mc.push_back(std::sqrt(sum2 / draws) * 1e3);
    reported.push_back(std::stod(f[2]));
    EXPECT_NEAR(reported.back(), mc.back(), 0.10 * mc.back()) << line;
  }
  ASSERT_EQ(static_cast<int>(mc.size()), u["seen"].get<int>());
  ASSERT_GT(mc.size(), 10u);
  const double mc_max = *std::max_element(mc.begin(), mc.end());
  std::nth_element(mc.begin(), mc.begin() + mc.size() / 2, mc.end());
  std::cout << "uncertainty: max " << u["max_mm"] << " mm (Monte Carlo " << mc_max
            << "), median " << u["median_mm"] << " mm (Monte Carlo " << mc[mc.size() / 2]
            << "), " << mc.size() << " grid points\n";
  EXPECT_NEAR(u["max_mm"].get<double>(), mc_max, 0.10 * mc_max);
  EXPECT_NEAR(u["median_mm"].get<double>(), mc[mc.size() / 2], 0.10 * mc[mc.size() / 2]);
}

void ExpectInputError(const std::function<void()>& f, const std::string& a, const std::string& b) {
  try {
    f();
    ADD_FAILURE() << "no error (expected " << a << ", " << b << ")";
  } catch (const InputError& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find(a), std::string::npos) << msg;
    EXPECT_NE(msg.find(b), std::string::npos) << msg;
  }
}

TEST_F(ReportCli, BadInputsAreNamedAndTheOutputDirectoryRulesHold) {
  const std::string good = (Dir() / "good.yaml").string();
  const std::string cap = (Dir() / "capture").string();
  const fs::path out = Dir() / "rules";
  auto run = [&](std::vector<std::string> args) { return RunReport(ParseReportArgs(args)); };
  ExpectInputError([&] { run({"--calibration", "nope.yaml", "--capture", cap, "--out", out.string()}); },
                   "nope.yaml", "--calibration");
  ExpectInputError([&] { run({"--calibration", good, "--capture", "no_capture", "--out", out.string()}); },
                   "no_capture", "--capture");
  ExpectInputError([&] { run({"--calibration", good, "--capture", cap, "--out", out.string(),
                              "--cell", "no_cell.yaml"}); },
                   "no_cell.yaml", "--cell");
  ExpectInputError([&] { run({"--calibration", good, "--capture", cap, "--out", out.string(),
                              "--gate-mm", "-3"}); },
                   "--gate-mm", "> 0");
  ExpectInputError([&] { run({"--calibration", good, "--capture", cap}); }, "<args>", "--out");
  // A calibration file that is not one: named by file and field.
  datasets::WriteFileAtomically((Dir() / "bad.yaml").string(), "schema: something-else\n");
  ExpectInputError([&] { run({"--calibration", (Dir() / "bad.yaml").string(), "--capture", cap,
                              "--out", out.string()}); },
                   "bad.yaml", "schema");
  // --out: not the capture, not a file, never over an input, an earlier report only with --force.
  ExpectInputError([&] { run({"--calibration", good, "--capture", cap, "--out", cap}); }, "--out",
                   "is the input --capture");
  ExpectInputError([&] { run({"--calibration", good, "--capture", cap, "--out", good}); }, "--out",
                   "not a directory");
  fs::create_directories(out);
  fs::copy_file(good, out / "report.json", fs::copy_options::overwrite_existing);
  ExpectInputError([&] { run({"--calibration", (out / "report.json").string(), "--capture", cap,
                              "--out", out.string(), "--force"}); },
                   "report.json", "is the input --calibration");
  fs::remove(out / "report.json");
  std::ofstream(out / "notes.txt") << "the user's own file\n";
  EXPECT_EQ(run({"--calibration", good, "--capture", cap, "--out", out.string(), "--no-figures"}), 0);
  const auto stamp = fs::last_write_time(out / "report.json");
  ExpectInputError([&] { run({"--calibration", good, "--capture", cap, "--out", out.string()}); },
                   "report.json", "--force");
  EXPECT_EQ(fs::last_write_time(out / "report.json"), stamp);
  EXPECT_EQ(run({"--calibration", good, "--capture", cap, "--out", out.string(), "--force",
                 "--no-figures"}), 0);
  EXPECT_TRUE(fs::exists(out / "notes.txt")) << "--force touches only the report's own files";
}

// Without matplotlib (here: an interpreter that does not exist) the numbers and the page are
// still written, the page says why it has no figures, and the exit code is 1.
TEST_F(ReportCli, WithoutMatplotlibTheNumbersAndThePageAreWrittenAndTheExitCodeSaysSo) {
  const fs::path out = Dir() / "nomatplotlib";
  EXPECT_EQ(Report((Dir() / "good.yaml").string(), out, {"--python", "/nonexistent/python3"}), 1);
  EXPECT_TRUE(fs::exists(out / "report.json"));
  EXPECT_FALSE(fs::exists(out / "residual_histogram.png"));
  std::ifstream html(out / "report.html");
  std::ostringstream page;
  page << html.rdbuf();
  EXPECT_NE(page.str().find("Figures not drawn: no python3 that imports matplotlib"), std::string::npos);
}

TEST_F(ReportCli, FiguresAndThePageRender) {
  const fs::path out = Dir() / "render";
  const int rc = Report((Dir() / "good.yaml").string(), out);
  if (FindPlotPython().empty()) {
    EXPECT_EQ(rc, 1) << "no matplotlib: the figures cannot be drawn, and the exit code says so";
    GTEST_SKIP() << "no python3 with matplotlib: figures not drawn (apt-get install python3-matplotlib)";
  }
  ASSERT_EQ(rc, 0);
  std::vector<fs::path> pngs;
  for (const char* f : {"residual_histogram.png", "residual_map.png", "fused_top.png",
                        "fused_side.png", "uncertainty_map.png"}) {
    ASSERT_TRUE(fs::exists(out / f)) << f;
    pngs.push_back(out / f);
  }
  std::string log;
  EXPECT_TRUE(ImagesAreNonTrivial(pngs, &log)) << log;
  // The page embeds every figure.
  std::ifstream html(out / "report.html");
  std::ostringstream page;
  page << html.rdbuf();
  std::size_t embedded = 0;
  for (std::size_t p = page.str().find("data:image/png;base64,"); p != std::string::npos;
       p = page.str().find("data:image/png;base64,", p + 1))
    ++embedded;
  EXPECT_EQ(embedded, 5u);
  // Headless Chromium renders it.
  std::string chromium;
  for (const char* c : {"/usr/bin/chromium", "/usr/bin/chromium-browser", "/usr/bin/google-chrome"})
    if (fs::exists(c)) chromium = c;
  if (chromium.empty()) GTEST_SKIP() << "no Chromium (apt-get install chromium): page not rendered";
  const fs::path shot = out / "page.png";
  const std::string cmd = "\"" + chromium + "\" --headless --no-sandbox --disable-gpu " +
                          "--hide-scrollbars --window-size=1280,1900 --screenshot=\"" +
                          shot.string() + "\" \"file://" + fs::absolute(out / "report.html").string() +
                          "\" > \"" + (out / "chromium.log").string() + "\" 2>&1";
  ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
  ASSERT_TRUE(fs::exists(shot));
  EXPECT_TRUE(ImagesAreNonTrivial({shot}, &log)) << log;
  std::cout << log;
}

}  // namespace
}  // namespace mirrorcal::apps
