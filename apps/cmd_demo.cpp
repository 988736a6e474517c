// `mirrorcal demo`: the main job on the embedded simulated cell (the digital twin).
// The mirror has been knocked out of place by a few degrees; the cell is captured (one direct and
// two reflection scans), the mirror plane and tilt radius are calibrated from the nominal model,
// and the errors before and after are printed against the simulator's truth. Writes the capture,
// the calibration file and before/after fused clouds (PLY) into --out (alias --out-dir).
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <iomanip>
#include <iostream>

#include "commands.hpp"
#include "mirrorcal/datasets/capture_io.hpp"
#include "mirrorcal/datasets/file_io.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/metrics.hpp"
#include "mirrorcal/calib/calibration_file.hpp"
#include "mirrorcal/datasets/simulated_calibration.hpp"
#include "mirrorcal/calib/reaim.hpp"
#include "mirrorcal/calib/capture_problem.hpp"
#include "mirrorcal/pipeline/fusion.hpp"

namespace mirrorcal::apps {
namespace {


struct DemoArgs {
  std::string out_dir = "demo-out";
  double rot_h_deg = 2.5;
  double rot_v_deg = -1.5;
  std::string shift_mm;  // "dx,dy,dz" in B (as `simulate`); empty: 12 mm along the normal
  std::uint64_t seed = 1;
};

// Mean and 95th percentile of |z| in W of the points seen via the mirror that the truth says are
// on the floor: how far the fused floor is from where it really is.
std::pair<double, double> FloorError(const pipeline::FusedCloud& cloud,
                                     const datasets::Capture& capture) {
  std::vector<double> z;
  for (std::size_t i = 0; i < cloud.source.size(); ++i) {
    if (cloud.source[i] != pipeline::PointSource::kViaMirror) continue;
    const auto& truth = capture.truth[cloud.scan_index[i]];
    if (truth.label[cloud.point_index[i]] != 0) continue;
    z.push_back(std::abs(cloud.points(2, i)));
  }
  if (z.empty()) return {NAN, NAN};
  double sum = 0.0;
  for (double v : z) sum += v;
  std::sort(z.begin(), z.end());
  return {sum / z.size(), z[static_cast<std::size_t>(0.95 * (z.size() - 1))]};
}

void Row(const char* name, double before, double after, const char* unit) {
  std::cout << "  " << std::left << std::setw(34) << name << std::right << std::setw(12)
            << before << std::setw(12) << after << "  " << unit << "\n";
}

int RunDemo(const DemoArgs& a) {
  namespace fs = std::filesystem;
  fs::create_directories(a.out_dir);
  const datasets::CellConfig cell = datasets::DefaultCell();
  datasets::MirrorDisplacement disp;
  disp.rot_horizontal_rad = a.rot_h_deg * kDegToRad;
  disp.rot_vertical_rad = a.rot_v_deg * kDegToRad;
  if (!std::isfinite(a.rot_h_deg) || std::abs(a.rot_h_deg) > 45.0)
    throw InputError("<cli>", "--mirror-rot-h-deg", "must be within +-45 degrees");
  if (!std::isfinite(a.rot_v_deg) || std::abs(a.rot_v_deg) > 45.0)
    throw InputError("<cli>", "--mirror-rot-v-deg", "must be within +-45 degrees");
  disp.translation_m = 12e-3 * cell.mirrors[0].normal;
  if (!a.shift_mm.empty()) {
    const std::vector<double> t = ParseNumberList(a.shift_mm, "--mirror-shift-mm");
    if (t.size() != 3) throw InputError("<cli>", "--mirror-shift-mm", "need exactly 3 values dx,dy,dz");
    for (double v : t)
      if (std::abs(v) > 500.0) throw InputError("<cli>", "--mirror-shift-mm", "must be within +-500 mm");
    disp.translation_m = Vec3(t[0], t[1], t[2]) * 1e-3;
  }

  std::cout << std::fixed << std::setprecision(3)
            << "mirrorcal demo: unattended mirror recalibration on the simulated cell\n"
            << "  cell: default (sensor 2.1 m above the floor, tilt radius 0.06 m, mirror 0.9 x "
               "1.2 m at x = -1.2 m, COBOTTA arm, 4 boxes)\n"
            << "  the mirror was displaced by " << a.rot_h_deg << " deg about its horizontal axis, "
            << a.rot_v_deg << " deg about its vertical axis and shifted by ("
            << disp.translation_m.x() * 1e3 << ", " << disp.translation_m.y() * 1e3 << ", "
            << disp.translation_m.z() * 1e3 << ") mm; nobody knows by how much\n";

  // 1. Capture: one direct and two reflection scans aimed at the area under the arm, and
  // 2. calibrate from the nominal model. When the mirror is so far off that the tilts aimed
  // with the nominal mirror miss the cell (no overlap), the tilts are re-aimed through a coarse
  // estimate from that capture and the capture is taken again (calib/reaim.hpp).
  datasets::CellConfig displaced = cell;
  displaced.mirrors[0].displacement = disp;
  const datasets::SceneState state = datasets::SceneState::FromCell(displaced);
  datasets::SimulatedCalibration sim;
  const calib::ReaimedCalibration rc = calib::CalibrateWithReaim(
      cell, state, datasets::AutoReflectionTilts(cell, state),
      [&](const std::vector<double>& tilts) {
        sim = datasets::SimulateCalibration(cell, disp, tilts, a.seed);
        return sim.capture;
      });
  if (rc.reaimed) {
    std::cout << "  the first capture (tilts";
    for (double t : rc.first_tilts_rad) std::cout << " " << std::setprecision(2) << t * kRadToDeg;
    std::cout << " deg) failed: " << rc.first.failure_reason << "\n  re-aimed through a coarse "
              << "estimate of the mirror (" << rc.coarse.message << ")\n";
  }
  const std::string capture_dir = (fs::path(a.out_dir) / "capture").string();
  datasets::SaveOptions save;
  save.overwrite = true;
  datasets::SaveCapture(sim.capture, capture_dir, save);
  const std::string cell_path = (fs::path(a.out_dir) / "cell.yaml").string();
  datasets::SaveCell(cell, cell_path);  // the nominal cell: what the calibration starts from
  std::cout << "  captured " << sim.capture.scans.size() << " scans at tilts";
  for (const auto& s : sim.capture.scans) std::cout << " " << std::setprecision(2) << s.tilt_rad * kRadToDeg;
  std::cout << " deg -> " << capture_dir << "\n";

  const calib::CalibrationProblem problem = calib::MakeCalibrationProblem(cell, {sim.capture});
  const calib::CalibrationSummary& s = rc.summary;
  if (!s.success) {
    std::cout << "  calibration FAILED (" << s.termination << "): " << s.failure_reason << "\n";
    return 1;
  }
  calib::CalibrationProvenance prov;
  prov.mirrorcal_version = MIRRORCAL_VERSION;
  prov.created_utc = calib::UtcNow();
  prov.cell = cell_path;
  prov.captures = {capture_dir};
  prov.capture_hashes = {datasets::HashCapture(capture_dir)};
  const std::string calib_path = (fs::path(a.out_dir) / "calibration.yaml").string();
  datasets::WriteFileAtomically(calib_path, calib::CalibrationToYaml(s, prov));

  // 3. Errors against the simulator's truth, before (nominal) and after.
  const geometry::Plane nominal = problem.nominal_mirror.plane().Canonical();
  const geometry::MirrorError e0 = geometry::ComputeMirrorError(nominal, sim.true_plane);
  const geometry::MirrorError e1 = geometry::ComputeMirrorError(s.plane, sim.true_plane);
  const double r0 = problem.nominal_tilt.radius();
  std::cout << "\n  error against the simulator's truth        before       after\n"
            << std::setprecision(4);
  Row("rotational error of H_m", e0.rotation_rad * kRadToDeg, e1.rotation_rad * kRadToDeg, "deg");
  Row("translational error of H_m", e0.translation_m * 1e3, e1.translation_m * 1e3, "mm");
  Row("mirror normal angle", e0.normal_angle_rad * kRadToDeg, e1.normal_angle_rad * kRadToDeg, "deg");
  Row("mirror offset", e0.offset_m * 1e3, e1.offset_m * 1e3, "mm");
  Row("tilt radius r", std::abs(r0 - sim.true_radius_m) * 1e3,
      std::abs(s.tilt_radius_m - sim.true_radius_m) * 1e3, "mm");
  std::cout << std::setprecision(4) << "  reported std after: normal " << s.normal_std_rad * kRadToDeg
            << " deg, offset " << s.offset_std_m * 1e3 << " mm, r " << s.radius_std_m * 1e3
            << " mm; residual rms " << std::setprecision(2) << s.residual_rms_m * 1e3 << " mm, "
            << s.inliers << " inliers, " << s.seconds << " s\n";

  // 4. Fused clouds: what the cell looks like with the nominal and with the calibrated mirror.
  const pipeline::FusedCloud before = pipeline::FuseToWorld(cell, sim.capture, nominal, r0);
  const pipeline::FusedCloud after =
      pipeline::FuseToWorld(cell, sim.capture, s.plane, s.tilt_radius_m);
  const std::string ply0 = (fs::path(a.out_dir) / "fused_before.ply").string();
  const std::string ply1 = (fs::path(a.out_dir) / "fused_after.ply").string();
  pipeline::WriteFusedPly(ply0, before);
  pipeline::WriteFusedPly(ply1, after);
  const auto f0 = FloorError(before, sim.capture);
  const auto f1 = FloorError(after, sim.capture);
  std::cout << std::setprecision(2)
            << "\n  floor seen through the mirror, height error in the fused cloud (world z):\n"
            << "    before: mean " << f0.first * 1e3 << " mm, p95 " << f0.second * 1e3 << " mm\n"
            << "    after:  mean " << f1.first * 1e3 << " mm, p95 " << f1.second * 1e3
            << " mm (sensor noise at ~3.4 m: "
            << cell.sensor.Sigma(3.4) * 1e3 << " mm)\n"
            << "\n  wrote " << calib_path << "\n        " << ply0 << " (nominal mirror)\n        "
            << ply1 << " (calibrated; open both in CloudCompare or MeshLab)\n";
  return 0;
}

}  // namespace

void RegisterDemo(CLI::App& app, int& exit_code) {
  auto* cmd = app.add_subcommand("demo", "Run the main job on the simulated cell");
  static DemoArgs args;
  cmd->add_option("--out,--out-dir", args.out_dir, "Directory for the demo's outputs");
  cmd->add_option("--mirror-rot-h-deg", args.rot_h_deg, "Displacement about the horizontal axis");
  cmd->add_option("--mirror-rot-v-deg", args.rot_v_deg, "Displacement about the vertical axis");
  cmd->add_option("--mirror-shift-mm", args.shift_mm,
                  "True mirror translation in B, \"dx,dy,dz\" (mm, as `simulate`; default 12 mm "
                  "along the mirror normal)");
  cmd->add_option("--seed", args.seed, "Sensor noise seed");
  cmd->callback([&exit_code] { exit_code = RunDemo(args); });
}

}  // namespace mirrorcal::apps
