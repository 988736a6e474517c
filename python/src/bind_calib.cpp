// calib/: the calibration options, problem and summary, Calibrate, the calibration file, and
// applying a calibration to points.

#include <cmath>
#include <optional>

#include "common.hpp"
#include "mirrorcal/calib/calibrate.hpp"
#include "mirrorcal/calib/calibration_file.hpp"
#include "mirrorcal/calib/capture_problem.hpp"
#include "mirrorcal/datasets/capture_io.hpp"
#include "mirrorcal/datasets/file_io.hpp"
#include "mirrorcal/geometry/termination.hpp"

namespace mirrorcal::python {

namespace {

using namespace calib;

const char* AnchorName(SurfaceAnchor a) {
  switch (a) {
    case SurfaceAnchor::kPoint: return "point";
    case SurfaceAnchor::kMean: return "mean";
    case SurfaceAnchor::kQuadric: return "quadric";
  }
  return "quadric";
}
SurfaceAnchor ParseAnchor(const std::string& s) {
  if (s == "point") return SurfaceAnchor::kPoint;
  if (s == "mean") return SurfaceAnchor::kMean;
  if (s == "quadric") return SurfaceAnchor::kQuadric;
  throw InputError("<options>", "dense.anchor", "'" + s + "' (expected point, mean or quadric)");
}
const char* SurfaceFitName(SurfaceFit f) {
  return f == SurfaceFit::kPca ? "pca" : "inverse-depth";
}
SurfaceFit ParseSurfaceFit(const std::string& s) {
  if (s == "pca") return SurfaceFit::kPca;
  if (s == "inverse-depth") return SurfaceFit::kInverseDepth;
  throw InputError("<options>", "dense.surface_fit", "'" + s + "' (expected pca or inverse-depth)");
}

// The tilt unit a calibration describes: the paper's H_S with the calibrated radius and the
// encoder zero offset (physical = commanded + offset), continuous angles (the commanded angles
// a capture records are already on the unit's steps).
geometry::TiltUnitModel CalibratedTilt(double radius_m, double offset_rad) {
  geometry::TiltUnitModel t = geometry::TiltUnitModel::Paper(radius_m);
  t.zero_offset_rad = offset_rad;
  return t;
}

// Real points from points seen at commanded tilt theta: through the mirror (virtual points,
// paper Sec. III-C) X_B = H_m H_S(theta + offset, r) x; directly, X_B = H_S(theta + offset, r) x.
Mat4 TBaseScan(const geometry::Plane& plane, double r, double offset, double theta, bool via_mirror) {
  const Mat4 T_base_tilted = CalibratedTilt(r, offset).TBaseTilted(theta);
  return via_mirror ? Mat4(geometry::ReflectionMatrix(plane) * T_base_tilted) : T_base_tilted;
}

// A calibration applied to points seen at commanded tilt theta: T_base_scan x, and for a
// second-surface mirror seen through, each x first corrected for the glass in S(theta) with the
// front face's normal rotated into it, n_S = R_base_tilted^T n_B (as pipeline::FuseCapture does).
py::array ApplyPoints(const geometry::Plane& plane, double r, double offset,
                      const geometry::MirrorGlass& glass, const PointsArray& points, double theta,
                      bool via_mirror, std::optional<py::array> out) {
  const Mat4 T = TBaseScan(plane, r, offset, theta, via_mirror);
  if (!via_mirror || !glass.enabled()) return TransformPoints(T, points, out);
  const Mat3 R_base_tilted = CalibratedTilt(r, offset).TBaseTilted(theta).topLeftCorner<3, 3>();
  const py::array corrected = CorrectSecondSurfacePoints(
      points, R_base_tilted.transpose() * plane.n, glass, Vec3::Zero());
  return TransformPoints(T, PointsArray::ensure(corrected), out);
}


std::vector<datasets::Capture> CapturesArg(py::handle captures, std::vector<std::string>* dirs) {
  // A Capture, a capture directory, or a list of either.
  std::vector<datasets::Capture> out;
  auto one = [&](py::handle h) {
    if (py::isinstance<py::str>(h) || py::hasattr(h, "__fspath__")) {
      const std::string dir = py::str(py::module_::import("os").attr("fspath")(h));
      out.push_back(datasets::LoadCapture(dir));
      if (dirs) dirs->push_back(dir);
    } else {
      out.push_back(h.cast<datasets::Capture>());
    }
  };
  if (py::isinstance<py::list>(captures) || py::isinstance<py::tuple>(captures)) {
    for (auto h : captures) one(h);
  } else {
    one(captures);
  }
  return out;
}

}  // namespace

void BindCalib(py::module_& m) {
  // ---- options (calib/options.hpp; units in each field's name or doc) ----
  OptionsClass<SelectionOptions>(m, "SelectionOptions", "Stages 1-2: split and point selection")
      .field("split_margin_m", &SelectionOptions::split_margin_m, "ambiguous band at the mirror edges (m)")
      .field("max_range_m", &SelectionOptions::max_range_m, "ignore returns farther (m)")
      .field("max_target_points", &SelectionOptions::max_target_points, "")
      .field("max_source_points", &SelectionOptions::max_source_points, "")
      .field("max_structure_points", &SelectionOptions::max_structure_points, "")
      .field("coarse_budget_divisor", &SelectionOptions::coarse_budget_divisor, "")
      .field("floor_band_m", &SelectionOptions::floor_band_m, "|height| below counts as floor (m)")
      .field("normal_neighbours", &SelectionOptions::normal_neighbours, "")
      .field("normal_radius_m", &SelectionOptions::normal_radius_m, "(m)")
      .field("max_normal_spread_m", &SelectionOptions::max_normal_spread_m, "(m)")
      .validate().finish();
  OptionsClass<RansacInitOptions>(m, "RansacInitOptions", "Stage 3: FPFH + 1-point RANSAC")
      .field("enabled", &RansacInitOptions::enabled, "")
      .field("fpfh_voxel_m", &RansacInitOptions::fpfh_voxel_m, "(m)")
      .field("fpfh_radius_m", &RansacInitOptions::fpfh_radius_m, "(m)")
      .field("min_mutual_matches", &RansacInitOptions::min_mutual_matches, "")
      .field("iterations", &RansacInitOptions::iterations, "")
      .field("inlier_m", &RansacInitOptions::inlier_m, "(m)")
      .field("max_displacement_rad", &RansacInitOptions::max_displacement_rad, "(rad)")
      .field("max_shift_m", &RansacInitOptions::max_shift_m, "(m)")
      .validate().finish();
  OptionsClass<IcpOptions>(m, "IcpOptions", "Stage 4: the reflection ICP")
      .field("max_iterations", &IcpOptions::max_iterations, "")
      .field("initial_gate_m", &IcpOptions::initial_gate_m, "(m)")
      .field("min_gate_m", &IcpOptions::min_gate_m, "(m)")
      .field("gate_residual_factor", &IcpOptions::gate_residual_factor, "")
      .field("huber_m", &IcpOptions::huber_m, "(m)")
      .field("max_normal_angle_rad", &IcpOptions::max_normal_angle_rad, "(rad)")
      .field("convergence_rotation_rad", &IcpOptions::convergence_rotation_rad, "(rad)")
      .field("convergence_offset_m", &IcpOptions::convergence_offset_m, "(m)")
      .validate().finish();
  OptionsClass<StartSearchOptions::Grid>(m, "StartSearchGrid", "A (turn, shift) grid of planes")
      .field("turn_step_deg", &StartSearchOptions::Grid::turn_step_deg, "(deg)")
      .field("turns", &StartSearchOptions::Grid::turns, "")
      .field("shift_step_m", &StartSearchOptions::Grid::shift_step_m, "(m)")
      .field("shifts", &StartSearchOptions::Grid::shifts, "")
      .field("radius_m", &StartSearchOptions::Grid::radius_m, "(m)")
      .validate().finish();
  OptionsClass<StartSearchOptions>(m, "StartSearchOptions", "Stage 4: starts and probes")
      .field("nominal_start", &StartSearchOptions::nominal_start, "")
      .field("support_radius_m", &StartSearchOptions::support_radius_m, "(m)")
      .field("gate_widening_factor", &StartSearchOptions::gate_widening_factor, "")
      .field("gate_attempts", &StartSearchOptions::gate_attempts, "")
      .field("tip_scan_samples", &StartSearchOptions::tip_scan_samples, "")
      .field("probe_rounds", &StartSearchOptions::probe_rounds, "")
      .field("probe_shifts_m", &StartSearchOptions::probe_shifts_m, "(m; a list: assign, not append)")
      .field("probe_turns_deg", &StartSearchOptions::probe_turns_deg, "(deg; a list: assign)")
      .field("turn_scan_below_support", &StartSearchOptions::turn_scan_below_support, "")
      .field("turn_scan_min_structure", &StartSearchOptions::turn_scan_min_structure, "")
      .field("turn_scan_samples", &StartSearchOptions::turn_scan_samples, "")
      .field("coarse_grid", &StartSearchOptions::coarse_grid, "")
      .field("fine_grid", &StartSearchOptions::fine_grid, "")
      .validate().finish();
  OptionsClass<NlsOptions>(m, "NlsOptions", "Stages 5-6: the joint Ceres solve")
      .field("initial_gate_m", &NlsOptions::initial_gate_m, "(m)")
      .field("min_gate_m", &NlsOptions::min_gate_m, "(m)")
      .field("gate_residual_factor", &NlsOptions::gate_residual_factor, "")
      .field("huber_m", &NlsOptions::huber_m, "(m)")
      .field("max_normal_angle_rad", &NlsOptions::max_normal_angle_rad, "(rad)")
      .field("tangential_gate_factor", &NlsOptions::tangential_gate_factor, "")
      .field("max_outer_iterations", &NlsOptions::max_outer_iterations, "")
      .field("convergence_step", &NlsOptions::convergence_step, "(rad + m)")
      .field("dense_handover_step", &NlsOptions::dense_handover_step,
             "(rad + m) the rounds end below it when stage 7 follows")
      .field("ceres_max_iterations", &NlsOptions::ceres_max_iterations, "")
      .field("ceres_function_tolerance", &NlsOptions::ceres_function_tolerance, "")
      .field("ceres_parameter_tolerance", &NlsOptions::ceres_parameter_tolerance, "")
      .field("radius_max_std_m", &NlsOptions::radius_max_std_m, "(m)")
      .validate().finish();
  OptionsClass<DenseOptions>(m, "DenseOptions", "Stage 7: the dense refinement")
      .field("enabled", &DenseOptions::enabled, "")
      .field("rounds", &DenseOptions::rounds, "")
      .field("iterations", &DenseOptions::iterations, "")
      .field("gate_residual_factor", &DenseOptions::gate_residual_factor, "")
      .field("min_gate_m", &DenseOptions::min_gate_m, "(m)")
      .field("normal_half_bins", &DenseOptions::normal_half_bins, "")
      .field("min_normal_points", &DenseOptions::min_normal_points, "")
      .field("step_half_bins", &DenseOptions::step_half_bins, "")
      .field("step_jump_m", &DenseOptions::step_jump_m, "(m)")
      .property("anchor", [](const DenseOptions& o) { return std::string(AnchorName(o.anchor)); },
                [](DenseOptions& o, const std::string& s) { o.anchor = ParseAnchor(s); },
                "'point', 'mean' or 'quadric'")
      .property("surface_fit",
                [](const DenseOptions& o) { return std::string(SurfaceFitName(o.surface_fit)); },
                [](DenseOptions& o, const std::string& s) { o.surface_fit = ParseSurfaceFit(s); },
                "'inverse-depth' or 'pca'")
      .field("jacobian_half_bins", &DenseOptions::jacobian_half_bins, "")
      .field("tangential_gate_factor", &DenseOptions::tangential_gate_factor, "")
      .field("tilted_direct_stride", &DenseOptions::tilted_direct_stride, "")
      .field("cluster_tile_bins", &DenseOptions::cluster_tile_bins, "")
      .field("weight_range_exponent", &DenseOptions::weight_range_exponent,
             "p of the pairs' weights 1 / var, sigma(L) ~ (L / 2 m)^p: 2 quadratic, 1 linear sensor, "
             "0 unweighted; None (the default): the problem's range_noise_exponent")
      .field("weight_direct_share", &DenseOptions::weight_direct_share,
             "share of the direct point's range variance the residual takes")
      .validate().finish();
  OptionsClass<MisfitOptions>(m, "MisfitOptions",
                              "The model check (on by default): significance and size")
      .field("enabled", &MisfitOptions::enabled, "")
      .field("z_limit", &MisfitOptions::z_limit, "")
      .field("min_rotation_deg", &MisfitOptions::min_rotation_deg, "")
      .field("min_translation_mm", &MisfitOptions::min_translation_mm, "")
      .field("min_radius_mm", &MisfitOptions::min_radius_mm, "")
      .field("max_free_space_in_front_percent", &MisfitOptions::max_free_space_in_front_percent,
             "free_space_in_front above this share (%) flags a misfit")
      .field("tile_bins", &MisfitOptions::tile_bins, "")
      .field("min_groups", &MisfitOptions::min_groups, "")
      .field("glass_refractive_index", &MisfitOptions::glass_refractive_index, "")
      .field("glass_group_index", &MisfitOptions::glass_group_index, "")
      .validate().finish();
  OptionsClass<RigidOptions>(m, "RigidOptions", "method='rigid': the paper's method")
      .field("voxel_m", &RigidOptions::voxel_m, "(m)")
      .field("normal_radius_m", &RigidOptions::normal_radius_m, "(m)")
      .field("normal_max_neighbours", &RigidOptions::normal_max_neighbours, "")
      .field("fpfh_radius_m", &RigidOptions::fpfh_radius_m, "(m)")
      .field("min_mutual_matches", &RigidOptions::min_mutual_matches, "")
      .field("ransac_iterations", &RigidOptions::ransac_iterations, "")
      .field("ransac_confidence", &RigidOptions::ransac_confidence, "")
      .field("ransac_inlier_m", &RigidOptions::ransac_inlier_m, "(m)")
      .field("ransac_edge_similarity", &RigidOptions::ransac_edge_similarity, "")
      .field("icp_max_correspondence_m", &RigidOptions::icp_max_correspondence_m, "(m)")
      .field("icp_max_iterations", &RigidOptions::icp_max_iterations, "")
      .field("evaluation_distance_m", &RigidOptions::evaluation_distance_m, "(m)")
      .field("min_fitness", &RigidOptions::min_fitness, "")
      .field("max_projection_rotation_rad", &RigidOptions::max_projection_rotation_rad, "(rad)")
      .field("max_projection_translation_m", &RigidOptions::max_projection_translation_m, "(m)")
      .validate().finish();
  OptionsClass<GateOptions>(m, "GateOptions", "Acceptance gates")
      .field("min_overlap_points", &GateOptions::min_overlap_points, "")
      .field("max_residual_rms_m", &GateOptions::max_residual_rms_m, "(m)")
      .field("min_inlier_ratio", &GateOptions::min_inlier_ratio, "")
      .field("min_structure_support", &GateOptions::min_structure_support, "")
      .field("max_free_space_contradiction", &GateOptions::max_free_space_contradiction, "")
      .field("free_space_gate_m", &GateOptions::free_space_gate_m, "(m)")
      .validate().finish();
  OptionsClass<CalibrationOptions>(
      m, "CalibrationOptions",
      "Options of calibrate(): CalibrationOptions(method='rigid', nls={'huber_m': 0.003}); "
      "nested options are live references (opts.nls.huber_m = 0.003 sets it).")
      .property("method", [](const CalibrationOptions& o) { return std::string(ToString(o.method)); },
                [](CalibrationOptions& o, const std::string& s) { o.method = ParseMethod(s, "method"); },
                "'constrained' (default) or 'rigid' (the paper's)")
      .property("selection",
                [](const CalibrationOptions& o) { return std::string(ToString(o.selection)); },
                [](CalibrationOptions& o, const std::string& s) {
                  o.selection = ParseSelection(s, "selection");
                },
                "'static-surfaces' (default) or 'robot-only' (the paper's)")
      .field("estimate_radius", &CalibrationOptions::estimate_radius, "")
      .field("use_direct_in_tilted", &CalibrationOptions::use_direct_in_tilted, "")
      .field("estimate_encoder_offset", &CalibrationOptions::estimate_encoder_offset, "")
      .field("select", &CalibrationOptions::select, "")
      .field("ransac", &CalibrationOptions::ransac, "")
      .field("icp", &CalibrationOptions::icp, "")
      .field("start", &CalibrationOptions::start, "")
      .field("nls", &CalibrationOptions::nls, "")
      .field("dense", &CalibrationOptions::dense, "")
      .field("misfit", &CalibrationOptions::misfit, "")
      .field("rigid", &CalibrationOptions::rigid, "")
      .field("gates", &CalibrationOptions::gates, "")
      .field("threads", &CalibrationOptions::threads, "worker threads; results do not depend on it")
      .field("seed", &CalibrationOptions::seed, "RANSAC's random draws")
      .validate().finish();

  // ---- the problem ----
  py::class_<CalibrationProblem::TiltedScan>(m, "TiltedScan")
      .def(py::init([](double tilt_rad, const PointsArray& points) {
             return CalibrationProblem::TiltedScan{tilt_rad, Points3(MapPoints(points, "points_tilted"))};
           }),
           py::arg("tilt_rad"), py::arg("points_tilted"), "copies the (N, 3) points in")
      .def_readwrite("tilt_rad", &CalibrationProblem::TiltedScan::tilt_rad)
      .def_property_readonly("points_tilted", [](py::object self) {
        return PointsView(self.cast<CalibrationProblem::TiltedScan&>().points_tilted, self);
      });
  py::class_<CalibrationProblem>(
      m, "CalibrationProblem",
      "The inputs of calibrate(): the direct scan in B, the reflection scans in S(theta), the "
      "nominal mirror and tilt unit, the floor and the height threshold. The problem owns its "
      "points (one copy of each array); its point properties are views (no copy).")
      .def(py::init([](const PointsArray& direct, py::iterable reflection_scans,
                       const geometry::MirrorRectangle& mirror, py::object nominal_tilt,
                       double floor_z_base_m, double height_threshold_m) {
             CalibrationProblem p;
             p.direct_points_base = MapPoints(direct, "direct_points_base");
             int k = 0;
             for (auto item : reflection_scans) {
               if (py::isinstance<CalibrationProblem::TiltedScan>(item)) {
                 p.reflection_scans.push_back(item.cast<CalibrationProblem::TiltedScan>());
               } else {
                 auto pair = item.cast<py::tuple>();
                 if (pair.size() != 2)
                   throw InputError("<array>", "reflection_scans[" + std::to_string(k) + "]",
                                    "expected (tilt_rad, points) or a TiltedScan");
                 p.reflection_scans.push_back(
                     {pair[0].cast<double>(),
                      Points3(MapPoints(pair[1].cast<PointsArray>(),
                                        "reflection_scans[" + std::to_string(k) + "]"))});
               }
               ++k;
             }
             p.nominal_mirror = mirror;
             // A TiltUnitModel, or the radius (m) of the paper's unit.
             p.nominal_tilt = py::isinstance<geometry::TiltUnitModel>(nominal_tilt)
                                  ? nominal_tilt.cast<geometry::TiltUnitModel>()
                                  : geometry::TiltUnitModel::Paper(nominal_tilt.cast<double>());
             p.floor_z_base_m = floor_z_base_m;
             p.height_threshold_m = height_threshold_m;
             return p;
           }),
           py::arg("direct_points_base"), py::arg("reflection_scans"), py::arg("nominal_mirror"),
           py::arg("nominal_tilt"), py::arg("floor_z_base_m"),
           py::arg("height_threshold_m") = std::nan(""),
           "reflection_scans: list of (tilt_rad, (N, 3) points in S(tilt)) or TiltedScan; "
           "nominal_tilt: a TiltUnitModel or the radius r (m)")
      .def_property_readonly("direct_points_base", [](py::object self) {
        return PointsView(self.cast<CalibrationProblem&>().direct_points_base, self);
      })
      .def_readwrite("reflection_scans", &CalibrationProblem::reflection_scans, "(a copied list)")
      .def_readwrite("nominal_mirror", &CalibrationProblem::nominal_mirror)
      .def_readwrite("nominal_tilt", &CalibrationProblem::nominal_tilt)
      .def_readwrite("floor_z_base_m", &CalibrationProblem::floor_z_base_m)
      .def_readwrite("height_threshold_m", &CalibrationProblem::height_threshold_m)
      .def_readwrite("range_noise_exponent", &CalibrationProblem::range_noise_exponent,
                     "p of the sensor's range noise sigma ~ L^p (the cell's "
                     "sensor.range_noise_exponent, else its noise model's): stage 7's weights")
      .def("validate", &CalibrationProblem::Validate, py::arg("robot_only") = false);
  m.def(
      "make_problem",
      [](const datasets::CellConfig& cell, py::object captures, int mirror_index,
         const std::string& sensor_id) {
        std::vector<std::string> dirs;
        const auto caps = CapturesArg(captures, &dirs);
        py::gil_scoped_release release;
        return MakeCalibrationProblem(cell, caps, mirror_index, sensor_id,
                                      dirs.empty() ? "<captures>" : dirs.front());
      },
      py::arg("cell"), py::arg("captures"), py::arg("mirror_index") = 0,
      py::arg("sensor_id") = "main",
      "The problem from captures (Capture objects or directories, one or a list): tilt-0 scans "
      "are direct, the others reflection scans; mirror, tilt unit, floor and threshold from the cell.");

  // ---- the summary ----
  py::class_<PointCounts>(m, "PointCounts")
      .def_readonly("virtual_raw", &PointCounts::virtual_raw)
      .def_readonly("tilted_direct_raw", &PointCounts::tilted_direct_raw)
      .def_readonly("ambiguous", &PointCounts::ambiguous)
      .def_readonly("virtual_selected", &PointCounts::virtual_selected)
      .def_readonly("tilted_direct_selected", &PointCounts::tilted_direct_selected)
      .def_readonly("target", &PointCounts::target)
      .def_readonly("dense_virtual", &PointCounts::dense_virtual)
      .def_readonly("dense_tilted_direct", &PointCounts::dense_tilted_direct);
  py::class_<MisfitTerm>(m, "MisfitTerm")
      .def_readonly("name", &MisfitTerm::name)
      .def_readonly("unit", &MisfitTerm::unit)
      .def_readonly("value", &MisfitTerm::value)
      .def_readonly("std", &MisfitTerm::std)
      .def_readonly("tested", &MisfitTerm::tested)
      .def_readonly("shift_rotation_deg", &MisfitTerm::shift_rotation_deg)
      .def_readonly("shift_translation_mm", &MisfitTerm::shift_translation_mm)
      .def_readonly("shift_radius_mm", &MisfitTerm::shift_radius_mm)
      .def_readonly("matters", &MisfitTerm::matters)
      .def_property_readonly("z", &MisfitTerm::z);
  py::class_<ModelMisfit>(m, "ModelMisfit")
      .def_readonly("computed", &ModelMisfit::computed)
      .def_readonly("terms", &ModelMisfit::terms)
      .def_readonly("max_abs_z", &ModelMisfit::max_abs_z)
      .def_readonly("worst", &ModelMisfit::worst)
      .def_readonly("significant", &ModelMisfit::significant)
      .def_readonly("flagged", &ModelMisfit::flagged)
      .def_readonly("flagged_term", &ModelMisfit::flagged_term)
      .def_readonly("flagged_z", &ModelMisfit::flagged_z)
      .def_readonly("seconds", &ModelMisfit::seconds)
      .def_readonly("groups", &ModelMisfit::groups);

  using S = CalibrationSummary;
  py::class_<S>(m, "CalibrationSummary",
                "The result of calibrate(): success, termination, the plane and H_m, r, the "
                "covariance and standard deviations, residuals, counts, solver bookkeeping. "
                "Matrices are small copies.")
      .def_readonly("success", &S::success)
      .def_readonly("failure_reason", &S::failure_reason)
      .def_property_readonly("method", [](const S& s) { return std::string(ToString(s.method)); })
      .def_property_readonly("selection", [](const S& s) { return std::string(ToString(s.selection)); })
      .def_readonly("weight_range_exponent", &S::weight_range_exponent,
                    "the exponent p stage 7 weighted its pairs by")
      .def_property_readonly("termination",
                             [](const S& s) { return std::string(geometry::ToString(s.termination)); },
                             "'converged', 'max_iterations', 'no_overlap', ...")
      .def_property_readonly("converged",
                             [](const S& s) { return s.termination == geometry::Termination::kConverged; },
                             "the rounds reached a fixed point (termination == 'converged')")
      .def_readonly("plane", &S::plane, "estimated mirror plane in B (canonical)")
      .def_readonly("H_real_virtual", &S::H_real_virtual)
      .def_readonly("tilt_radius_m", &S::tilt_radius_m)
      .def_readonly("radius_estimated", &S::radius_estimated)
      .def_readonly("radius_observable", &S::radius_observable)
      .def_readonly("covariance_tangent", &S::covariance_tangent,
                    "4x4 over (dn1, dn2 [rad], d [m], r [m])")
      .def_readonly("covariance", &S::covariance, "5x5 over (n_x, n_y, n_z, d, r)")
      .def_readonly("normal_std_rad", &S::normal_std_rad)
      .def_readonly("offset_std_m", &S::offset_std_m)
      .def_readonly("radius_std_m", &S::radius_std_m)
      .def_readonly("residual_rms_m", &S::residual_rms_m)
      .def_readonly("residual_median_m", &S::residual_median_m)
      .def_readonly("residual_p95_m", &S::residual_p95_m)
      .def_readonly("inliers", &S::inliers)
      .def_readonly("inlier_ratio", &S::inlier_ratio)
      .def_readonly("overlap", &S::overlap)
      .def_readonly("structure_support", &S::structure_support)
      .def_readonly("points", &S::points)
      .def_readonly("ransac_inliers", &S::ransac_inliers)
      .def_readonly("icp_iterations", &S::icp_iterations)
      .def_readonly("outer_iterations", &S::outer_iterations)
      .def_readonly("ceres_iterations", &S::ceres_iterations)
      .def_readonly("dense_iterations", &S::dense_iterations)
      .def_readonly("initial_cost", &S::initial_cost)
      .def_readonly("final_cost", &S::final_cost)
      .def_readonly("seconds", &S::seconds)
      .def_readonly("initial_plane", &S::initial_plane)
      .def_readonly("encoder_offset_estimated", &S::encoder_offset_estimated)
      .def_readonly("encoder_offset_rad", &S::encoder_offset_rad)
      .def_readonly("encoder_offset_std_rad", &S::encoder_offset_std_rad)
      .def_readonly("misfit", &S::misfit)
      .def_readonly("mirror_glass", &S::mirror_glass,
                    "the glass the virtual points were corrected for (MirrorGlass; "
                    "thickness 0: first-surface)")
      .def_readonly("glass_thickness_std_m", &S::glass_thickness_std_m,
                    "the thickness std the covariance includes (m)")
      .def_readonly("glass_thickness_sensitivity", &S::glass_thickness_sensitivity,
                    "d(n_x, n_y, n_z, d, r)/dt per metre of thickness")
      .def(
          "to_json",
          [](const S& s, const std::string& cell, std::vector<std::string> captures, int mirror_index,
             const std::string& sensor_id) {
            CalibrationProvenance p;
            p.mirrorcal_version = MIRRORCAL_VERSION;
            p.created_utc = UtcNow();
            p.cell = cell;
            p.captures = std::move(captures);
            p.mirror_index = mirror_index;
            p.sensor_id = sensor_id;
            return CalibrationToJson(s, p);
          },
          py::arg("cell") = "", py::arg("captures") = std::vector<std::string>{},
          py::arg("mirror_index") = 0, py::arg("sensor_id") = "main",
          "The calibration as the JSON of `mirrorcal calibrate --json`")
      .def("T_base_virtual",
           [](const S& s, double theta) {
             return TBaseScan(s.plane, s.tilt_radius_m, s.encoder_offset_rad, theta, true);
           },
           py::arg("tilt_rad"), "H_m H_S(theta + offset, r): virtual points at tilt theta to B (improper)")
      .def("__repr__", [](const S& s) {
        return "CalibrationSummary(success=" + std::string(s.success ? "True" : "False") +
               ", termination='" + geometry::ToString(s.termination) + "', plane=n[" +
               std::to_string(s.plane.n.x()) + ", " + std::to_string(s.plane.n.y()) + ", " +
               std::to_string(s.plane.n.z()) + "] d=" + std::to_string(s.plane.d) +
               ", tilt_radius_m=" + std::to_string(s.tilt_radius_m) + ")";
      });

  m.def("_calibrate", &Calibrate, py::arg("problem"), py::arg("options"),
        py::call_guard<py::gil_scoped_release>());
  // ---- the calibration file ----
  py::class_<LoadedCalibration>(m, "Calibration",
                                "A calibration file read back (load_calibration): what applying "
                                "a calibration needs")
      .def_readonly("method", &LoadedCalibration::method)
      .def_readonly("plane", &LoadedCalibration::plane)
      .def_readonly("H_real_virtual", &LoadedCalibration::H_real_virtual)
      .def_readonly("tilt_radius_m", &LoadedCalibration::tilt_radius_m)
      .def_readonly("encoder_zero_offset_rad", &LoadedCalibration::encoder_zero_offset_rad)
      .def_readonly("created_utc", &LoadedCalibration::created_utc)
      .def_readonly("mirror_index", &LoadedCalibration::mirror_index)
      .def_readonly("sensor_id", &LoadedCalibration::sensor_id)
      .def_readonly("mirror_glass", &LoadedCalibration::mirror_glass,
                    "mirror.glass (MirrorGlass; thickness 0: first-surface): correct the points "
                    "seen through the mirror with correct_second_surface before T_base_virtual")
      .def("T_base_virtual",
           [](const LoadedCalibration& c, double theta) {
             return TBaseScan(c.plane, c.tilt_radius_m, c.encoder_zero_offset_rad, theta, true);
           },
           py::arg("tilt_rad"),
           "H_m H_S(theta + offset, r): virtual points seen at commanded tilt theta to B; "
           "improper (det -1)")
      .def("T_base_tilted",
           [](const LoadedCalibration& c, double theta) {
             return TBaseScan(c.plane, c.tilt_radius_m, c.encoder_zero_offset_rad, theta, false);
           },
           py::arg("tilt_rad"), "H_S(theta + offset, r): points seen directly at tilt theta to B")
      .def("__repr__", [](const LoadedCalibration& c) {
        return "Calibration(method='" + c.method + "', plane=n[" + std::to_string(c.plane.n.x()) +
               ", " + std::to_string(c.plane.n.y()) + ", " + std::to_string(c.plane.n.z()) +
               "] d=" + std::to_string(c.plane.d) + ", tilt_radius_m=" +
               std::to_string(c.tilt_radius_m) + ")";
      });
  m.def("load_calibration", &LoadCalibrationFile, py::arg("path"),
        "Reads and validates a calibration file (docs/formats.md); InputError naming file and field.");
  m.def(
      "save_calibration",
      [](const S& s, const std::string& path, const std::string& cell,
         std::vector<std::string> captures, int mirror_index, const std::string& sensor_id) {
        if (!s.success)
          throw InputError("<summary>", "success",
                           "only a successful calibration is written (" +
                               std::string(geometry::ToString(s.termination)) + ": " +
                               s.failure_reason + ")");
        // The output must not be one of the inputs (checked before anything is computed).
        for (const std::string& c : captures)
          if (c == path) throw InputError(path, "path", "is an input capture");
        if (!cell.empty() && cell == path) throw InputError(path, "path", "is the input cell file");
        CalibrationProvenance p;
        p.mirrorcal_version = MIRRORCAL_VERSION;
        p.created_utc = UtcNow();
        p.cell = cell.empty() ? "<python>" : cell;
        for (const std::string& dir : captures) p.capture_hashes.push_back(datasets::HashCapture(dir));
        p.captures = std::move(captures);
        p.mirror_index = mirror_index;
        p.sensor_id = sensor_id;
        datasets::WriteFileAtomically(path, CalibrationToYaml(s, p));
      },
      py::arg("summary"), py::arg("path"), py::arg("cell") = "",
      py::arg("captures") = std::vector<std::string>{}, py::arg("mirror_index") = 0,
      py::arg("sensor_id") = "main",
      "Writes a successful calibration as YAML (atomically); captures = the capture directories "
      "it came from (hashed into the file).");

  // ---- applying a calibration ----
  const char* apply_doc =
      "Maps an (N, 3) array of points seen at commanded tilt `tilt_rad` (frame S(theta), m) to "
      "the base frame B: through the mirror (default) X = H_m H_S(theta + offset, r) x, the "
      "paper's Sec. III-C; with via_mirror=False, X = H_S(theta + offset, r) x. No copy of a "
      "float64 C-contiguous input; written into `out` when given (may be `points`: in place). For a "
      "second-surface mirror (the calibration's mirror_glass) the points through the mirror are "
      "first corrected for the glass (correct_second_surface, at the plane's normal in S(theta)).";
  m.def(
      "apply_calibration",
      [](const LoadedCalibration& c, const PointsArray& points, double tilt_rad, bool via_mirror,
         std::optional<py::array> out) {
        return ApplyPoints(c.plane, c.tilt_radius_m, c.encoder_zero_offset_rad, c.mirror_glass,
                           points, tilt_rad, via_mirror, out);
      },
      py::arg("calibration"), py::arg("points"), py::arg("tilt_rad"), py::arg("via_mirror") = true,
      py::arg("out") = py::none(), apply_doc);
  m.def(
      "apply_calibration",
      [](const S& s, const PointsArray& points, double tilt_rad, bool via_mirror,
         std::optional<py::array> out) {
        if (!s.success)
          throw InputError("<summary>", "success", "the calibration failed: nothing to apply");
        return ApplyPoints(s.plane, s.tilt_radius_m, s.encoder_offset_rad, s.mirror_glass, points,
                           tilt_rad, via_mirror, out);
      },
      py::arg("calibration"), py::arg("points"), py::arg("tilt_rad"), py::arg("via_mirror") = true,
      py::arg("out") = py::none());
}

}  // namespace mirrorcal::python
