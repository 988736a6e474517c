// `mirrorcal report`: a calibration report (docs/report.md). The numbers come from
// mirrorcal::calib (report.hpp) and pipeline::FuseToWorld; this file writes them as JSON and
// CSV, has tools/plot_report.py draw the figures (matplotlib), and writes the one-page HTML
// summary with the figures embedded. Exit 0 written, 1 written without figures (no matplotlib,
// or the plot script failed), 2 bad input.
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <iterator>
#include <map>
#include <random>
#include <sstream>

#include "commands.hpp"
#include "mirrorcal/calib/capture_problem.hpp"
#include "mirrorcal/calib/recalibrate.hpp"
#include "mirrorcal/calib/report.hpp"
#include "mirrorcal/calib/score.hpp"
#include "mirrorcal/datasets/capture_io.hpp"
#include "mirrorcal/datasets/file_io.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/tilt.hpp"
#include "mirrorcal/pipeline/fusion.hpp"

namespace mirrorcal::apps {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::ordered_json;  // keys in the order written (schema first)

// Every file the report writes (the output-directory rules check these, nothing else is
// touched, and --force overwrites only these).
const char* const kReportFiles[] = {
    "report.json",           "report.html",        "residuals.csv",
    "fused.csv",             "uncertainty.csv",    "residual_histogram.png",
    "residual_map.png",      "fused_top.png",      "fused_side.png",
    "uncertainty_map.png"};
const char* const kFigures[] = {"residual_histogram.png", "residual_map.png", "fused_top.png",
                                "fused_side.png", "uncertainty_map.png"};

// At most this many points per (view, source, tilt) in fused.csv: enough for a readable
// scatter plot, small enough to draw in a second.
constexpr std::size_t kMaxFusedPointsPerGroup = 25000;

std::string ReportScriptPath() {
  if (const char* env = std::getenv("MIRRORCAL_REPORT_SCRIPT")) return env;
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (ec) return "";
  return (exe.parent_path().parent_path() / MIRRORCAL_DATADIR_REL / "plot_report.py").string();
}

// The output rules, checked before anything is loaded: DIR is a directory or can be created,
// is not the capture, holds none of the inputs under a report file name, and, unless --force,
// holds none of the report's files yet.
void CheckOutputDir(const ReportRequest& r) {
  const fs::path out(r.out_dir);
  if (r.out_dir.empty()) throw InputError("<cli>", "--out", "must not be empty");
  std::error_code ec;
  if (fs::exists(out, ec) && !fs::is_directory(out, ec))
    throw InputError(r.out_dir, "--out", "exists and is not a directory");
  // The report writes its own file names into DIR (nothing else there is touched): DIR must not
  // be the capture or inside it, and no report file may be an input.
  CheckOutputNotInput(r.out_dir, "--out", {{"--capture", r.capture_dir}}, OutputKind::kFile);
  for (const char* name : kReportFiles) {
    const fs::path f = out / name;
    CheckOutputNotInput(f.string(), "--out", {{"--calibration", r.calibration}, {"--cell", r.cell}},
                        OutputKind::kFile);
    if (!r.force && fs::exists(f, ec))
      throw InputError(f.string(), "--out",
                       "a report is already there (use --force to overwrite its files)");
  }
}

double Deg(double rad) { return rad * kRadToDeg; }
double Mm(double m) { return m * 1e3; }
json Num(double v) { return std::isfinite(v) ? json(v) : json(nullptr); }

json ResidualsJson(const calib::ResidualReport& r) {
  json j;
  j["ok"] = r.ok;
  j["message"] = r.message;
  j["selected"] = r.selected;
  j["matched"] = r.matched;
  j["inlier_ratio"] = Num(r.inlier_ratio);
  j["mean_mm"] = Num(Mm(r.mean_m));
  j["rms_mm"] = Num(Mm(r.rms_m));
  j["median_abs_mm"] = Num(Mm(r.median_abs_m));
  j["p95_abs_mm"] = Num(Mm(r.p95_abs_m));
  j["per_tilt"] = json::array();
  for (const calib::TiltResiduals& t : r.tilts)
    j["per_tilt"].push_back({{"tilt_deg", Deg(t.tilt_rad)}, {"selected", t.selected},
                             {"matched", t.matched}, {"mean_mm", Num(Mm(t.mean_m))},
                             {"rms_mm", Num(Mm(t.rms_m))},
                             {"median_abs_mm", Num(Mm(t.median_abs_m))},
                             {"p95_abs_mm", Num(Mm(t.p95_abs_m))}});
  return j;
}

std::string Fixed(double v, int digits) {
  if (!std::isfinite(v)) return "n/a";
  std::ostringstream os;
  os << std::fixed << std::setprecision(digits) << v;
  return os.str();
}

std::string HtmlEscape(const std::string& s) {
  std::string o;
  for (char c : s) {
    switch (c) {
      case '&': o += "&amp;"; break;
      case '<': o += "&lt;"; break;
      case '>': o += "&gt;"; break;
      case '"': o += "&quot;"; break;
      default: o += c;
    }
  }
  return o;
}

std::string Base64(const std::string& in) {
  static const char* k = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  out.reserve((in.size() + 2) / 3 * 4);
  std::size_t i = 0;
  for (; i + 2 < in.size(); i += 3) {
    const unsigned v = (static_cast<unsigned char>(in[i]) << 16) |
                       (static_cast<unsigned char>(in[i + 1]) << 8) |
                       static_cast<unsigned char>(in[i + 2]);
    out += k[(v >> 18) & 63], out += k[(v >> 12) & 63], out += k[(v >> 6) & 63], out += k[v & 63];
  }
  if (i + 1 == in.size()) {
    const unsigned v = static_cast<unsigned char>(in[i]) << 16;
    out += k[(v >> 18) & 63], out += k[(v >> 12) & 63], out += "==";
  } else if (i + 2 == in.size()) {
    const unsigned v = (static_cast<unsigned char>(in[i]) << 16) |
                       (static_cast<unsigned char>(in[i + 1]) << 8);
    out += k[(v >> 18) & 63], out += k[(v >> 12) & 63], out += k[(v >> 6) & 63], out += '=';
  }
  return out;
}

std::string ReadBytes(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  std::ostringstream os;
  os << f.rdbuf();
  return os.str();
}

// The one-page summary: the figures embedded (base64), so that the page travels alone.
std::string SummaryHtml(const json& j, const fs::path& dir, const std::string& figures_note) {
  const json& c = j["calibration"];
  const json& res = j["residuals"]["calibrated"];
  const json& nom = j["residuals"]["nominal"];
  const json& ch = j["change_from_nominal"];
  const json& u = j["uncertainty"];
  auto num = [](const json& v, int digits) {
    return v.is_number() ? Fixed(v.get<double>(), digits) : std::string("n/a");
  };
  std::ostringstream h;
  h << "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\n"
    << "<title>mirrorcal calibration report</title>\n<style>\n"
    << "body{font-family:'DejaVu Sans',Arial,sans-serif;margin:16px 24px;color:#222;font-size:13px;"
    << "max-width:1240px}\n"
    << "h1{font-size:20px;margin:0 0 4px}h2{font-size:15px;margin:14px 0 6px}\n"
    << ".sub{color:#555;margin-bottom:10px}\n"
    << ".cols{display:flex;gap:18px;flex-wrap:wrap}\n"
    << "table{border-collapse:collapse}td,th{padding:2px 8px;text-align:left;border-bottom:1px solid #ddd}\n"
    << "th{background:#f0f0f0}td.n{text-align:right;font-variant-numeric:tabular-nums}\n"
    << ".ok{color:#1a7f37;font-weight:bold}.bad{color:#c62828;font-weight:bold}\n"
    << ".figs{display:grid;grid-template-columns:1fr 1fr;gap:10px;margin-top:8px}\n"
    << ".figs figure{margin:0}.figs figure.wide{grid-column:span 2}.figs img{width:100%;border:1px solid #ccc}\n"
    << ".verdict{padding:6px 10px;margin:6px 0;border-radius:4px;font-size:14px}"
    << ".verdict.ok{background:#e6f4ea}.verdict.bad{background:#fde7e7}\n"
    << "figcaption{color:#444;font-size:12px}.note{color:#c62828}\n"
    << "</style></head><body>\n";
  const std::string term = c["termination"].get<std::string>();
  const bool good = term == "converged" || term == "max_iterations";
  h << "<h1>mirrorcal calibration report</h1>\n<div class=\"sub\">calibration <code>"
    << HtmlEscape(j["inputs"]["calibration"].get<std::string>()) << "</code> (created "
    << HtmlEscape(c["created_utc"].get<std::string>()) << ", method "
    << HtmlEscape(c["method"].get<std::string>()) << ") on capture <code>"
    << HtmlEscape(j["inputs"]["capture"].get<std::string>()) << "</code>, cell <code>"
    << HtmlEscape(j["inputs"]["cell"].get<std::string>()) << "</code>; report "
    << HtmlEscape(j["created_utc"].get<std::string>()) << "</div>\n";
  const bool consistent = j["agreement"]["consistent"].get<bool>();
  h << "<div class=\"verdict " << (consistent ? "ok" : "bad") << "\">"
    << (consistent ? "This capture agrees with the calibration: "
                   : "This capture does NOT agree with the calibration: ")
    << HtmlEscape(j["agreement"]["reason"].get<std::string>()) << "</div>\n";
  h << "<div class=\"cols\"><div><h2>Calibration</h2><table>\n"
    << "<tr><th>termination</th><td class=\"" << (good ? "ok" : "bad") << "\">"
    << HtmlEscape(term.empty() ? "(not in the file)" : term) << "</td></tr>\n"
    << "<tr><th>mirror normal (B)</th><td>(" << num(c["normal"][0], 5) << ", "
    << num(c["normal"][1], 5) << ", " << num(c["normal"][2], 5) << ")</td></tr>\n"
    << "<tr><th>offset d</th><td class=\"n\">" << num(c["offset_mm"], 2) << " mm</td></tr>\n"
    << "<tr><th>tilt radius r</th><td class=\"n\">" << num(c["radius_mm"], 2) << " mm"
    << (c["radius_estimated"].get<bool>() ? "" : " (held)") << "</td></tr>\n"
    << "<tr><th>std normal / offset / r</th><td class=\"n\">" << num(c["normal_std_deg"], 4)
    << " deg / " << num(c["offset_std_mm"], 3) << " mm / " << num(c["radius_std_mm"], 3)
    << " mm</td></tr>\n"
    << "<tr><th>rms (solver)</th><td class=\"n\">" << num(c["residual_rms_mm"], 3)
    << " mm</td></tr>\n<tr><th>inliers (solver)</th><td class=\"n\">"
    << (c["inliers"].is_number() ? std::to_string(c["inliers"].get<int>()) : "n/a") << " ("
    << num(c["inlier_ratio_percent"], 1) << " %)</td></tr>\n"
    << "</table></div>\n";
  h << "<div><h2>Change from the nominal mirror</h2><table>\n"
    << "<tr><th>normal turned</th><td class=\"n\">" << num(ch["normal_deg"], 4) << " deg</td></tr>\n"
    << "<tr><th>offset moved</th><td class=\"n\">" << num(ch["offset_mm"], 2) << " mm</td></tr>\n"
    << "<tr><th>tilt radius</th><td class=\"n\">" << num(ch["radius_mm"], 2) << " mm</td></tr>\n"
    << "<tr><th>working area, max / rms</th><td class=\"n\">" << num(ch["working_area_max_mm"], 2)
    << " / " << num(ch["working_area_rms_mm"], 2) << " mm</td></tr>\n</table>\n"
    << "<h2>Uncertainty at the floor (1 sigma)</h2><table>\n";
  if (u["computed"].get<bool>()) {
    h << "<tr><th>max / median</th><td class=\"n\">" << num(u["max_mm"], 3) << " / "
      << num(u["median_mm"], 3) << " mm</td></tr>\n<tr><th>grid points seen</th><td class=\"n\">"
      << u["seen"].get<int>() << " of " << u["points"].get<int>() << "</td></tr>\n";
  } else {
    h << "<tr><td colspan=\"2\" class=\"note\">" << HtmlEscape(u["message"].get<std::string>())
      << "</td></tr>\n";
  }
  h << "</table></div>\n";
  h << "<div><h2>Residuals on this capture</h2><table>\n"
    << "<tr><th></th><th>calibrated</th><th>nominal</th></tr>\n";
  auto row = [&](const char* name, const char* key, int digits, const char* unit) {
    h << "<tr><th>" << name << "</th><td class=\"n\">" << num(res[key], digits) << unit
      << "</td><td class=\"n\">" << num(nom[key], digits) << unit << "</td></tr>\n";
  };
  row("rms", "rms_mm", 3, " mm");
  row("median |r|", "median_abs_mm", 3, " mm");
  row("p95 |r|", "p95_abs_mm", 3, " mm");
  row("mean (signed)", "mean_mm", 3, " mm");
  h << "<tr><th>paired</th><td class=\"n\">" << res["matched"].get<int>() << " / "
    << res["selected"].get<int>() << "</td><td class=\"n\">" << nom["matched"].get<int>() << " / "
    << nom["selected"].get<int>() << "</td></tr>\n";
  h << "</table><div class=\"sub\">virtual points within " << num(j["options"]["gate_mm"], 0)
    << " mm of the direct surface</div></div></div>\n";
  if (!figures_note.empty()) h << "<p class=\"note\">" << HtmlEscape(figures_note) << "</p>\n";
  struct Fig {
    const char* file;
    const char* caption;
    bool wide;  // two panels: the page's full width
  };
  const Fig figs[] = {
      {"residual_histogram.png", "Signed point-to-plane residuals of the virtual points, per tilt",
       true},
      {"residual_map.png", "Residuals on the bird's-eye map of the cell (W), over the direct scan",
       false},
      {"uncertainty_map.png",
       "How far a floor point seen through the mirror moves under 1 sigma of the calibration",
       false},
      {"fused_top.png", "Fused view from above: nominal mirror vs calibrated, over the direct scan",
       true},
      {"fused_side.png", "Fused view from the side (x_W vs height)", true}};
  h << "<div class=\"figs\">\n";
  for (const Fig& f : figs) {
    if (!fs::exists(dir / f.file)) continue;
    h << "<figure" << (f.wide ? " class=\"wide\"" : "") << "><img alt=\"" << f.file << "\" src=\"data:image/png;base64,"
      << Base64(ReadBytes(dir / f.file)) << "\"><figcaption>" << HtmlEscape(f.caption)
      << " (" << f.file << ")</figcaption></figure>\n";
  }
  h << "</div>\n</body></html>\n";
  return h.str();
}

}  // namespace

int RunReport(const ReportRequest& r) {
  // Every argument and the output directory first, before anything is loaded.
  if (r.calibration.empty()) throw InputError("<cli>", "--calibration", "must not be empty");
  if (!fs::is_regular_file(r.calibration))
    throw InputError(r.calibration, "--calibration", "no such file");
  if (r.capture_dir.empty() || !fs::is_directory(r.capture_dir))
    throw InputError(r.capture_dir, "--capture", "no such directory");
  std::string cell_path = r.cell;
  if (cell_path.empty()) {
    const fs::path beside = fs::path(r.capture_dir) / "cell.yaml";
    if (!fs::is_regular_file(beside))
      throw InputError("<cli>", "--cell",
                       "not given, and the capture has no cell.yaml: name the cell file");
    cell_path = beside.string();
  } else if (!fs::is_regular_file(cell_path)) {
    throw InputError(cell_path, "--cell", "no such file");
  }
  ThrowIfInvalid(r.options.Validate(), "<cli>");
  ReportRequest checked = r;
  checked.cell = cell_path;
  CheckOutputDir(checked);

  const calib::ReportCalibration cal = calib::LoadReportCalibration(r.calibration);
  const datasets::CellConfig cell = datasets::LoadCell(cell_path);
  const int mirror = cal.estimate.mirror_index;
  if (mirror >= static_cast<int>(cell.mirrors.size()))
    throw InputError(r.calibration, "inputs.mirror_index",
                     "the cell " + cell_path + " has no mirror " + std::to_string(mirror));
  const std::string sensor = cal.estimate.sensor_id.empty() ? cell.sensor.id : cal.estimate.sensor_id;
  const datasets::Capture capture = datasets::LoadCapture(r.capture_dir);
  const calib::CalibrationProblem problem =
      calib::MakeCalibrationProblem(cell, {capture}, mirror, sensor, r.capture_dir);

  const geometry::Plane plane = cal.estimate.plane.Canonical();
  const double radius = cal.estimate.tilt_radius_m;
  const geometry::MirrorRectangle nominal_rect = datasets::NominalMirror(cell, mirror);
  const geometry::Plane nominal =
      geometry::MakePlane(nominal_rect.normal, -nominal_rect.normal.dot(nominal_rect.center))
          .Canonical();
  const double nominal_radius = cell.tilt.r_m;

  const calib::ResidualReport res = calib::CalibrationResiduals(problem, plane, radius, r.options);
  const calib::ResidualReport res_nominal =
      calib::CalibrationResiduals(problem, nominal, nominal_radius, r.options);
  std::vector<double> tilts;
  for (const auto& s : problem.reflection_scans) tilts.push_back(s.tilt_rad);
  calib::FloorUncertainty unc;
  std::string unc_message;
  if (cal.has_covariance && cal.covariance.cwiseAbs().maxCoeff() > 0.0) {
    unc = calib::ComputeFloorUncertainty(cell, mirror, plane, radius, cal.covariance, tilts,
                                         r.options);
    if (unc.seen == 0) unc_message = "no floor point of the working area is seen through the mirror";
  } else {
    unc_message = "the calibration file has no covariance (uncertainty block)";
  }
  const calib::CalibrationChange change = calib::CompareCalibrations(
      nominal, nominal_radius, plane, radius, calib::WorkingAreaPoints(cell));

  fs::create_directories(r.out_dir);
  const fs::path dir(r.out_dir);
  const Mat4 T_world_base = cell.T_world_base();

  // residuals.csv: every pair, in W for the maps.
  {
    std::ostringstream os;
    os << "calibration,tilt_deg,via_mirror,x_w,y_w,z_w,residual_mm\n" << std::setprecision(7);
    for (const auto* rr : {&res, &res_nominal})
      for (const calib::ResidualPoint& p : rr->points) {
        const Vec3 w = Apply(T_world_base, p.x_base);
        os << (rr == &res ? "calibrated" : "nominal") << "," << Deg(p.tilt_rad) << ","
           << (p.via_mirror ? 1 : 0) << "," << w.x() << "," << w.y() << "," << w.z() << ","
           << Mm(p.residual_m) << "\n";
      }
    datasets::WriteFileAtomically((dir / "residuals.csv").string(), os.str());
  }
  // fused.csv: the direct scan and the virtual points unreflected with each mirror, thinned.
  {
    std::ostringstream os;
    os << "view,source,tilt_deg,x_w,y_w,z_w\n" << std::setprecision(6);
    for (int v = 0; v < 2; ++v) {
      const pipeline::FusedCloud f = pipeline::FuseToWorld(
          cell, capture, v == 0 ? nominal : plane, v == 0 ? nominal_radius : radius);
      // Groups: direct (all direct scans together), via mirror per scan.
      std::map<std::pair<int, int>, std::vector<Eigen::Index>> groups;
      for (Eigen::Index i = 0; i < f.points.cols(); ++i) {
        const pipeline::PointSource s = f.source[i];
        if (s == pipeline::PointSource::kDirect) groups[{0, -1}].push_back(i);
        if (s == pipeline::PointSource::kViaMirror) groups[{1, f.scan_index[i]}].push_back(i);
      }
      for (auto& [key, idx] : groups) {
        // A seeded random subset: a stride over an organised scan would draw moire patterns.
        if (idx.size() > kMaxFusedPointsPerGroup) {
          std::mt19937_64 rng(1);
          std::vector<Eigen::Index> keep;
          std::sample(idx.begin(), idx.end(), std::back_inserter(keep), kMaxFusedPointsPerGroup, rng);
          idx.swap(keep);
        }
        const double tilt = key.second >= 0 ? Deg(capture.scans[key.second].tilt_rad) : 0.0;
        for (const Eigen::Index i : idx) {
          const Vec3 p = f.points.col(i);
          os << (v == 0 ? "nominal" : "calibrated") << ","
             << (key.first == 0 ? "direct" : "via_mirror") << "," << tilt << "," << p.x() << ","
             << p.y() << "," << p.z() << "\n";
        }
      }
    }
    datasets::WriteFileAtomically((dir / "fused.csv").string(), os.str());
  }
  // uncertainty.csv: the map's grid.
  {
    std::ostringstream os;
    os << "x_w,y_w,sigma_mm,vertical_sigma_mm,tilt_deg\n" << std::setprecision(7);
    for (int row = 0; row < unc.rows; ++row)
      for (int col = 0; col < unc.cols; ++col) {
        const std::size_t k = static_cast<std::size_t>(row) * unc.cols + col;
        os << unc.x0_w + col * unc.step_m << "," << unc.y0_w + row * unc.step_m << ",";
        if (unc.tilt_index[k] < 0) {
          os << "nan,nan,nan\n";
        } else {
          os << Mm(unc.sigma_m[k]) << "," << Mm(unc.vertical_sigma_m[k]) << ","
             << Deg(tilts[unc.tilt_index[k]]) << "\n";
        }
      }
    datasets::WriteFileAtomically((dir / "uncertainty.csv").string(), os.str());
  }

  json j;
  j["schema"] = "mirrorcal-report";
  j["schema_version"] = 1;
  j["mirrorcal_version"] = MIRRORCAL_VERSION;
  j["created_utc"] = calib::UtcNow();
  j["inputs"] = {{"calibration", r.calibration}, {"capture", r.capture_dir}, {"cell", cell_path},
                 {"capture_hash", datasets::HashCapture(r.capture_dir)}, {"mirror_index", mirror},
                 {"sensor_id", sensor}};
  j["options"] = {{"gate_mm", Mm(r.options.gate_m)}, {"grid_step_mm", Mm(r.options.grid_step_m)},
                  {"area_margin_mm", Mm(r.options.area_margin_m)}};
  j["calibration"] = {
      {"method", cal.estimate.method},
      {"created_utc", cal.estimate.created_utc},
      {"termination", cal.termination},
      {"normal", {plane.n.x(), plane.n.y(), plane.n.z()}},
      {"offset_mm", Mm(plane.d)},
      {"radius_mm", Mm(radius)},
      {"radius_estimated", cal.radius_estimated},
      {"encoder_zero_offset_deg", Deg(cal.estimate.encoder_zero_offset_rad)},
      {"normal_std_deg", cal.has_covariance ? Num(Deg(cal.normal_std_rad)) : json(nullptr)},
      {"offset_std_mm", cal.has_covariance ? Num(Mm(cal.offset_std_m)) : json(nullptr)},
      {"radius_std_mm", cal.has_covariance ? Num(Mm(cal.radius_std_m)) : json(nullptr)},
      {"residual_rms_mm", cal.has_quality ? Num(Mm(cal.residual_rms_m)) : json(nullptr)},
      {"inliers", cal.has_quality ? json(cal.inliers) : json(nullptr)},
      {"inlier_ratio_percent", cal.has_quality ? Num(100.0 * cal.inlier_ratio) : json(nullptr)}};
  j["nominal"] = {{"normal", {nominal.n.x(), nominal.n.y(), nominal.n.z()}},
                  {"offset_mm", Mm(nominal.d)},
                  {"radius_mm", Mm(nominal_radius)}};
  j["change_from_nominal"] = {{"normal_deg", Deg(change.normal_angle_rad)},
                              {"offset_mm", Mm(change.offset_m)},
                              {"radius_mm", Mm(change.radius_m)},
                              {"working_area_max_mm", Mm(change.working_area_max_m)},
                              {"working_area_rms_mm", Mm(change.working_area_rms_m)}};
  j["residuals"] = {{"calibrated", ResidualsJson(res)}, {"nominal", ResidualsJson(res_nominal)}};
  // Does this capture agree with the calibration? Its residuals against what the solver reached
  // when it computed it (the file's quality block), else against the sensor's noise scale.
  {
    const double ref_m = cal.has_quality ? cal.residual_rms_m : 0.0015;
    const double limit_m = std::max(2.0 * ref_m, ref_m + 1e-3);
    std::ostringstream why;
    bool consistent = res.ok;
    why << std::fixed << std::setprecision(2);
    if (!res.ok) {
      why << res.message;
    } else if (res.rms_m > limit_m) {
      consistent = false;
      why << "residual rms " << Mm(res.rms_m) << " mm on this capture, against "
          << Mm(ref_m) << (cal.has_quality ? " mm when the calibration was computed" : " mm expected");
    } else if (res.inlier_ratio < 0.5) {
      consistent = false;
      why << "only " << 100.0 * res.inlier_ratio << " % of the virtual points pair with the direct scan";
    } else {
      why << "residual rms " << Mm(res.rms_m) << " mm (limit " << Mm(limit_m) << " mm), "
          << 100.0 * res.inlier_ratio << " % paired";
    }
    j["agreement"] = {{"consistent", consistent}, {"reason", why.str()},
                      {"rms_limit_mm", Mm(limit_m)}};
  }
  j["uncertainty"] = {{"computed", unc.seen > 0},
                      {"message", unc_message},
                      {"points", unc.rows * unc.cols},
                      {"seen", unc.seen},
                      {"max_mm", Num(Mm(unc.max_m))},
                      {"median_mm", Num(Mm(unc.median_m))},
                      {"grid", {{"x0_w", unc.x0_w}, {"y0_w", unc.y0_w}, {"step_m", unc.step_m},
                                {"cols", unc.cols}, {"rows", unc.rows}}}};
  {
    json mirror_w;
    const Vec3 c = Apply(T_world_base, datasets::NominalMirror(cell, mirror).center);
    const geometry::MirrorRectangle rc = calib::RectangleOnPlane(nominal_rect, plane);
    json corners = json::array();
    for (const auto& rect : {nominal_rect, rc}) {
      json cs = json::array();
      const Vec3 v = rect.normal.cross(rect.u);
      for (const auto& [a, b] : {std::pair{1, 1}, {1, -1}, {-1, -1}, {-1, 1}}) {
        const Vec3 p = Apply(T_world_base,
                             Vec3(rect.center + a * rect.half_width * rect.u + b * rect.half_height * v));
        cs.push_back({p.x(), p.y(), p.z()});
      }
      corners.push_back(cs);
    }
    j["mirror_w"] = {{"nominal_corners", corners[0]}, {"calibrated_corners", corners[1]},
                     {"nominal_center", {c.x(), c.y(), c.z()}}};
    j["working_area_w"] = {{"min", {cell.boxes.region_min_m.x(), cell.boxes.region_min_m.y()}},
                           {"max", {cell.boxes.region_max_m.x(), cell.boxes.region_max_m.y()}}};
  }
  datasets::WriteFileAtomically((dir / "report.json").string(), j.dump(2) + "\n");

  // The figures, drawn by tools/plot_report.py from the files above.
  int exit_code = 0;
  std::string figures_note;
  for (const char* f : kFigures) fs::remove(dir / f);  // never embed a stale figure
  if (r.figures) {
    const std::string script = ReportScriptPath();
    const std::string python = FindPlotPython(r.python);
    if (python.empty()) {
      figures_note = "Figures not drawn: no python3 that imports matplotlib (apt-get install "
                     "python3-matplotlib, or --python). The numbers are in report.json.";
      std::cerr << "mirrorcal report: " << figures_note << " Draw them later with: /usr/bin/python3 "
                << script << " " << r.out_dir << " (then run the report again for the page)\n";
      exit_code = 1;
    } else {
      std::cout << std::flush;
      const std::string cmd = "\"" + python + "\" \"" + script + "\" \"" + r.out_dir + "\"";
      if (std::system(cmd.c_str()) != 0) {
        figures_note = "Figures not drawn: the plot script failed (" + cmd + ").";
        std::cerr << "mirrorcal report: " << figures_note << "\n";
        exit_code = 1;
      }
    }
  } else {
    figures_note = "Figures not drawn (--no-figures).";
  }
  datasets::WriteFileAtomically((dir / "report.html").string(), SummaryHtml(j, dir, figures_note));

  std::ostringstream os;
  os << std::fixed << std::setprecision(3);
  os << "mirrorcal report: " << r.calibration << " on " << r.capture_dir << "\n"
     << "  termination " << (cal.termination.empty() ? "(not in the file)" : cal.termination)
     << ", change from nominal " << std::setprecision(4) << Deg(change.normal_angle_rad)
     << " deg / " << std::setprecision(2) << Mm(change.offset_m) << " mm (working area max "
     << Mm(change.working_area_max_m) << " mm)\n"
     << std::setprecision(3) << "  residuals (virtual points within " << Mm(r.options.gate_m)
     << " mm): calibrated rms " << Mm(res.rms_m) << " mm, " << res.matched << "/" << res.selected
     << " paired; nominal rms " << Mm(res_nominal.rms_m) << " mm, " << res_nominal.matched << "/"
     << res_nominal.selected << " paired\n";
  if (unc.seen > 0)
    os << "  1-sigma displacement of a floor point seen through the mirror: max " << Mm(unc.max_m)
       << " mm, median " << Mm(unc.median_m) << " mm (" << unc.seen << " of "
       << unc.rows * unc.cols << " grid points seen)\n";
  else
    os << "  uncertainty: " << unc_message << "\n";
  os << "  " << (j["agreement"]["consistent"].get<bool>() ? "agrees" : "DOES NOT AGREE") << ": "
     << j["agreement"]["reason"].get<std::string>() << "\n";
  os << "  written: " << (dir / "report.html").string() << " (and report.json, CSVs"
     << (exit_code == 0 && r.figures ? ", PNGs" : "") << ")\n";
  std::cout << os.str();
  return exit_code;
}

namespace {

struct ReportFlags {
  ReportRequest request;
  double gate_mm = calib::ReportOptions{}.gate_m * 1e3;
  double grid_mm = calib::ReportOptions{}.grid_step_m * 1e3;
  bool no_figures = false;
};

void AddReportOptions(CLI::App& app, ReportFlags& f) {
  ReportRequest& r = f.request;
  app.add_option("--calibration", r.calibration, "Calibration file (YAML)")->required();
  app.add_option("--capture", r.capture_dir, "Capture directory it came from, or a new one")
      ->required();
  app.add_option("--out", r.out_dir, "Report directory (created)")->required();
  app.add_option("--cell", r.cell, "Cell file (default: the capture's cell.yaml)");
  app.add_flag("--force", r.force, "Overwrite the report files of an earlier report in --out");
  app.add_option("--gate-mm", f.gate_mm, "Association gate of the residuals (mm)");
  app.add_option("--grid-mm", f.grid_mm, "Spacing of the uncertainty map (mm)");
  app.add_option("--python", r.python, "Python interpreter for the figures (must import matplotlib)");
  app.add_flag("--no-figures", f.no_figures, "Write the numbers and the page without figures");
}

ReportRequest Resolve(const ReportFlags& f) {
  ReportRequest r = f.request;
  if (!(f.gate_mm > 0.0 && std::isfinite(f.gate_mm)))
    throw InputError("<cli>", "--gate-mm", "must be finite and > 0");
  if (!(f.grid_mm > 0.0 && std::isfinite(f.grid_mm)))
    throw InputError("<cli>", "--grid-mm", "must be finite and > 0");
  r.options.gate_m = f.gate_mm * 1e-3;
  r.options.grid_step_m = f.grid_mm * 1e-3;
  r.figures = !f.no_figures;
  if (const std::string e = r.options.Validate(); !e.empty()) {
    const std::string flag = e.rfind("gate_m", 0) == 0 ? "--gate-mm" : "--grid-mm";
    throw InputError("<cli>", flag, e.substr(e.find(':') + 2));
  }
  return r;
}

}  // namespace

ReportRequest ParseReportArgs(const std::vector<std::string>& args) {
  CLI::App app{"mirrorcal report: residuals, fused views and uncertainty of a calibration",
               "report"};
  ReportFlags f;
  AddReportOptions(app, f);
  ParseSubcommandArgs(app, args);
  return Resolve(f);
}

int RunReportArgs(const std::vector<std::string>& args) { return RunReport(ParseReportArgs(args)); }

void RegisterReport(CLI::App& app, int& exit_code) {
  auto* cmd = app.add_subcommand(
      "report", "Calibration report: residuals, fused views, uncertainty map, HTML summary");
  static ReportFlags flags;
  AddReportOptions(*cmd, flags);
  cmd->callback([&exit_code] { exit_code = RunReport(Resolve(flags)); });
}

}  // namespace mirrorcal::apps
