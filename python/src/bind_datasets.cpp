// datasets/: captures (in memory and on disk), cell files, the simulator.

#include <optional>

#include "common.hpp"
#include "mirrorcal/datasets/capture_io.hpp"
#include "mirrorcal/datasets/cell.hpp"
#include "mirrorcal/datasets/simulated_calibration.hpp"
#include "mirrorcal/datasets/simulator.hpp"

namespace mirrorcal::python {

namespace {

using datasets::Capture;
using datasets::CellConfig;
using datasets::Scan;
using datasets::ScanTruth;

datasets::PcdPrecision ParsePrecision(const std::string& s) {
  if (s == "float32") return datasets::PcdPrecision::kFloat32;
  if (s == "float64") return datasets::PcdPrecision::kFloat64;
  throw InputError("<options>", "precision", "'" + s + "' (expected float32 or float64)");
}

void SetScanPoints(Scan& s, const PointsArray& a) {
  // The scan owns its points: one copy of the array. A new point count makes the scan an
  // unorganised cloud (width N, height 1); the same count keeps its width and height.
  const Eigen::Map<const Points3> P = MapPoints(a, "points");
  if (P.cols() != static_cast<Eigen::Index>(s.width) * s.height) {
    s.width = static_cast<int>(P.cols());
    s.height = 1;
  }
  s.points = P;
}

template <class T>
void SetVector(std::vector<T>& v, const py::array_t<T, py::array::c_style | py::array::forcecast>& a,
               const char* field) {
  v = ToVector<T>(a, field);
}

}  // namespace

void BindDatasets(py::module_& m) {
  // ---- captures ----
  py::class_<datasets::RobotJoints>(m, "RobotJoints", "Joint angles of one robot at a scan")
      .def(py::init([](std::string id, std::vector<double> joints) {
             return datasets::RobotJoints{std::move(id), std::move(joints)};
           }),
           py::arg("robot_id"), py::arg("joints_rad"))
      .def_readwrite("robot_id", &datasets::RobotJoints::robot_id)
      .def_readwrite("joints_rad", &datasets::RobotJoints::joints_rad, "radians (a list, copied)");

  py::class_<Scan>(m, "Scan",
                   "One exposure at one commanded tilt. `points` is an (N, 3) float64 view of the "
                   "scan's own memory (frame S(tilt), metres; no copy; writing to it changes the "
                   "scan); assigning an array copies it in.")
      .def(py::init([](const PointsArray& points, double tilt_rad, std::optional<int> width,
                       std::optional<int> height, std::string sensor_id, double timestamp_s,
                       std::vector<datasets::RobotJoints> robots) {
             Scan s;
             s.points = MapPoints(points, "points");
             s.width = width.value_or(static_cast<int>(s.points.cols()));
             s.height = height.value_or(1);
             if (static_cast<Eigen::Index>(s.width) * s.height != s.points.cols())
               throw InputError("<array>", "width",
                                "width x height must equal the number of points (" +
                                    std::to_string(s.points.cols()) + ")");
             s.tilt_rad = tilt_rad;
             s.sensor_id = std::move(sensor_id);
             s.timestamp_s = timestamp_s;
             s.robots = std::move(robots);
             return s;
           }),
           py::arg("points"), py::arg("tilt_rad") = 0.0, py::arg("width") = py::none(),
           py::arg("height") = py::none(), py::arg("sensor_id") = "main",
           py::arg("timestamp_s") = 0.0, py::arg("robots") = std::vector<datasets::RobotJoints>{},
           "Copies `points` (N, 3) into the scan; width/height default to an unorganised cloud.")
      .def_property(
          "points", [](py::object self) { return PointsView(self.cast<Scan&>().points, self); },
          &SetScanPoints)
      .def_readwrite("sensor_id", &Scan::sensor_id)
      .def_readwrite("tilt_rad", &Scan::tilt_rad, "commanded tilt (radians); 0 = direct")
      .def_readwrite("timestamp_s", &Scan::timestamp_s)
      .def_readwrite("robots", &Scan::robots, "list of RobotJoints (copied)")
      .def_readonly("width", &Scan::width)
      .def_readonly("height", &Scan::height)
      .def_property_readonly("organised", &Scan::organised)
      .def("count_valid", &Scan::CountValid, "number of finite points")
      .def("__len__", [](const Scan& s) { return s.points.cols(); })
      .def("__repr__", [](const Scan& s) {
        return "Scan(sensor_id='" + s.sensor_id + "', tilt_rad=" + std::to_string(s.tilt_rad) +
               ", width=" + std::to_string(s.width) + ", height=" + std::to_string(s.height) + ")";
      });

  py::class_<ScanTruth>(m, "ScanTruth",
                        "Per-point simulator truth, index-aligned with Scan.points; the arrays "
                        "are views of the truth's own memory (no copy).")
      .def(py::init<>())
      .def_property(
          "label", [](py::object self) { return VectorView(self.cast<ScanTruth&>().label, self); },
          [](ScanTruth& t, const py::array_t<std::int32_t, py::array::c_style | py::array::forcecast>& a) {
            SetVector(t.label, a, "label");
          },
          "int32: -1 no return, 0 floor, 1.. the cell's label table")
      .def_property(
          "via_mirror",
          [](py::object self) { return VectorView(self.cast<ScanTruth&>().via_mirror, self); },
          [](ScanTruth& t, const py::array_t<std::uint8_t, py::array::c_style | py::array::forcecast>& a) {
            SetVector(t.via_mirror, a, "via_mirror");
          },
          "uint8: 1 where the point is virtual (seen through a mirror)")
      .def_property(
          "mirror_index",
          [](py::object self) { return VectorView(self.cast<ScanTruth&>().mirror_index, self); },
          [](ScanTruth& t, const py::array_t<std::int16_t, py::array::c_style | py::array::forcecast>& a) {
            SetVector(t.mirror_index, a, "mirror_index");
          },
          "int16: the mirror bounced off, -1 for none");

  py::bind_vector<std::vector<Scan>>(m, "ScanList",
                                     "The scans of a capture (items are references into it: do "
                                     "not keep one across an append or removal).");
  py::bind_vector<std::vector<ScanTruth>>(m, "ScanTruthList");
  // Plain lists are accepted wherever a ScanList / ScanTruthList is expected (copied in).
  py::implicitly_convertible<py::iterable, std::vector<Scan>>();
  py::implicitly_convertible<py::iterable, std::vector<ScanTruth>>();

  py::class_<Capture>(m, "Capture", "The scans of one static scene (docs/formats.md)")
      .def(py::init([](std::vector<Scan> scans, std::string cell_name) {
             Capture c;
             c.scans = std::move(scans);
             c.cell_name = std::move(cell_name);
             return c;
           }),
           py::arg("scans") = std::vector<Scan>{}, py::arg("cell_name") = "",
           "scans: a list of Scan (copied in)")
      .def_readwrite("cell_name", &Capture::cell_name)
      .def_readwrite("scans", &Capture::scans, "ScanList (in place: capture.scans.append(s))")
      .def_readwrite("truth", &Capture::truth, "ScanTruthList (empty for real captures)")
      .def("__len__", [](const Capture& c) { return c.scans.size(); })
      .def(
          "__getitem__",
          [](Capture& c, py::ssize_t i) -> Scan& {
            const auto n = static_cast<py::ssize_t>(c.scans.size());
            if (i < 0) i += n;
            if (i < 0 || i >= n) throw py::index_error("scan index out of range");
            return c.scans[static_cast<std::size_t>(i)];
          },
          py::return_value_policy::reference_internal)
      .def("__repr__", [](const Capture& c) {
        return "Capture(cell_name='" + c.cell_name + "', scans=" + std::to_string(c.scans.size()) +
               ", truth=" + std::to_string(c.truth.size()) + ")";
      });

  m.def(
      "load_capture",
      [](const std::string& dir, bool load_truth, double max_median_range_m) {
        datasets::LoadOptions o;
        o.load_truth = load_truth;
        o.max_median_range_m = max_median_range_m;
        py::gil_scoped_release release;
        return datasets::LoadCapture(dir, o);
      },
      py::arg("dir"), py::arg("load_truth") = false, py::arg("max_median_range_m") = 50.0,
      "Loads a capture directory (capture.yaml + clouds). InputError naming the file and field.");
  m.def(
      "save_capture",
      [](const Capture& c, const std::string& dir, bool overwrite, const std::string& precision,
         bool write_truth, double max_median_range_m) {
        datasets::SaveOptions o;
        o.overwrite = overwrite;
        o.precision = ParsePrecision(precision);
        o.write_truth = write_truth;
        o.max_median_range_m = max_median_range_m;
        py::gil_scoped_release release;
        datasets::SaveCapture(c, dir, o);
      },
      py::arg("capture"), py::arg("dir"), py::arg("overwrite") = false,
      py::arg("precision") = "float32", py::arg("write_truth") = true,
      py::arg("max_median_range_m") = 50.0,
      "Writes a capture directory atomically; precision 'float32' or 'float64' (exact round trip).");
  m.def("hash_capture", &datasets::HashCapture, py::arg("dir"),
        py::call_guard<py::gil_scoped_release>());
  m.def(
      "read_cloud",
      [](const std::string& path) {
        int w = 0, h = 0;
        Points3 P = datasets::ReadCloud(path, &w, &h);
        return py::make_tuple(PointsToArray(std::move(P)), w, h);
      },
      py::arg("path"),
      "Reads a PCD or PLY cloud: (points (N, 3) float64 without a copy, width, height).");
  m.def(
      "write_pcd",
      [](const std::string& path, const PointsArray& points, std::optional<int> width, int height,
         const std::string& precision) {
        // WritePcdBinary takes a Points3: one copy of the array.
        const Points3 P = MapPoints(points, "points");
        datasets::WritePcdBinary(path, P, width.value_or(static_cast<int>(P.cols())), height,
                                 ParsePrecision(precision));
      },
      py::arg("path"), py::arg("points"), py::arg("width") = py::none(), py::arg("height") = 1,
      py::arg("precision") = "float32");

  // ---- cells ----
  py::class_<datasets::MirrorDisplacement>(
      m, "MirrorDisplacement",
      "A rigid displacement of a mirror about its centre: rotation about its horizontal axis u, "
      "then its vertical axis v (radians), then a translation (m, base frame).")
      .def(py::init([](double h, double v, const Vec3& t) {
             return datasets::MirrorDisplacement{h, v, t};
           }),
           py::arg("rot_horizontal_rad") = 0.0, py::arg("rot_vertical_rad") = 0.0,
           py::arg("translation_m") = Vec3(Vec3::Zero()))
      .def_readwrite("rot_horizontal_rad", &datasets::MirrorDisplacement::rot_horizontal_rad)
      .def_readwrite("rot_vertical_rad", &datasets::MirrorDisplacement::rot_vertical_rad)
      .def_readwrite("translation_m", &datasets::MirrorDisplacement::translation_m);

  // The cell is bound by its file and a few derived properties only, so that the binding
  // survives changes to CellConfig's fields: load it from a file, read what calibration needs.
  py::class_<CellConfig>(m, "Cell",
                         "A cell file (docs/cell.md). Load it with load_cell / parse_cell / "
                         "default_cell; to_yaml() gives its whole content.")
      .def_readwrite("name", &CellConfig::name)
      .def_property_readonly("height_threshold_m", &CellConfig::HeightThreshold,
                             "the paper's robot height threshold above the floor (m)")
      .def_property_readonly("floor_plane", &CellConfig::FloorPlane, "the floor as a Plane in B")
      .def_property_readonly("T_world_base", &CellConfig::T_world_base)
      .def_property_readonly("num_mirrors", [](const CellConfig& c) { return c.mirrors.size(); })
      .def_property_readonly("num_robots", [](const CellConfig& c) { return c.robots.size(); })
      .def_property_readonly("nominal_tilt", [](const CellConfig& c) { return c.tilt.Nominal(); },
                             "the nominal tilt unit (TiltUnitModel) calibration starts from")
      .def("nominal_mirror", &datasets::NominalMirror, py::arg("index") = 0,
           "the mirror as designed (MirrorRectangle in B)")
      .def(
          "mirror_glass",
          [](const CellConfig& c, int index) {
            if (index < 0 || index >= static_cast<int>(c.mirrors.size()))
              throw InputError("<cell>", "mirrors", "no mirror " + std::to_string(index));
            return c.mirrors[index].glass.value_or(geometry::MirrorGlass{});
          },
          py::arg("index") = 0,
          "mirrors[index].glass (MirrorGlass; thickness 0 when the cell gives none: first-surface)")
      .def("to_yaml", [](const CellConfig& c) { return datasets::CellToYaml(c); })
      .def("copy", [](const CellConfig& c) { return CellConfig(c); })
      .def("__repr__", [](const CellConfig& c) {
        return "Cell(name='" + c.name + "', mirrors=" + std::to_string(c.mirrors.size()) +
               ", robots=" + std::to_string(c.robots.size()) + ")";
      });
  m.def("default_cell", &datasets::DefaultCell, "the built-in default cell");
  m.def("load_cell", &datasets::LoadCell, py::arg("path"));
  m.def("parse_cell", &datasets::ParseCell, py::arg("yaml"), py::arg("source") = "<string>");
  m.def("save_cell", &datasets::SaveCell, py::arg("cell"), py::arg("path"));

  // ---- the simulator ----
  py::class_<datasets::BoxPlacement>(m, "BoxPlacement", "A box on the floor, in W")
      .def(py::init<>())
      .def_readwrite("size_m", &datasets::BoxPlacement::size_m)
      .def_readwrite("center_xy_m", &datasets::BoxPlacement::center_xy_m)
      .def_readwrite("yaw_rad", &datasets::BoxPlacement::yaw_rad);
  py::class_<datasets::SceneState>(m, "SceneState",
                                   "The scene during a capture (lists are copied on access: "
                                   "assign a modified list back)")
      .def(py::init<>())
      .def_static("from_cell", &datasets::SceneState::FromCell, py::arg("cell"))
      .def_readwrite("mirror_displacements", &datasets::SceneState::mirror_displacements)
      .def_readwrite("robots", &datasets::SceneState::robots)
      .def_readwrite("boxes", &datasets::SceneState::boxes);

  OptionsClass<datasets::RenderOptions>(m, "RenderOptions", "Options of one rendering")
      .field("decimation", &datasets::RenderOptions::decimation,
             "render every n-th pixel in both directions (1 = full resolution)")
      .field("noise", &datasets::RenderOptions::noise, "range noise along the ray")
      .field("dropouts", &datasets::RenderOptions::dropouts, "grazing/range/mirror dropouts")
      .field("num_threads", &datasets::RenderOptions::num_threads, "0 = hardware concurrency")
      .field("scan_index", &datasets::RenderOptions::scan_index, "mixed into the per-pixel hash")
      .validate()
      .finish();

  py::class_<datasets::RenderedScan>(m, "RenderedScan")
      .def_readwrite("scan", &datasets::RenderedScan::scan)
      .def_readwrite("truth", &datasets::RenderedScan::truth);

  py::class_<datasets::Simulator>(m, "Simulator",
                                  "Ray-cast depth sensing of a simulated cell with one mirror bounce")
      .def(py::init<CellConfig>(), py::arg("cell"))
      .def(py::init<CellConfig, datasets::SceneState>(), py::arg("cell"), py::arg("state"))
      .def("render", &datasets::Simulator::Render, py::arg("tilt_rad"),
           py::arg("options") = datasets::RenderOptions{}, py::call_guard<py::gil_scoped_release>(),
           "One scan of the main sensor at a commanded tilt, with its truth")
      .def("render_capture", &datasets::Simulator::RenderCapture, py::arg("tilts_rad"),
           py::arg("options") = datasets::RenderOptions{}, py::call_guard<py::gil_scoped_release>(),
           "One scan per tilt, as a Capture with truth")
      .def_property_readonly("cell", &datasets::Simulator::cell)
      .def_property_readonly("state", &datasets::Simulator::state)
      .def_property_readonly("true_tilt", &datasets::Simulator::true_tilt)
      .def_property_readonly("true_mirrors", &datasets::Simulator::true_mirrors,
                             "the true mirrors (list of MirrorRectangle, base frame)");

  py::class_<datasets::SimulatedCalibration>(m, "SimulatedCalibration",
                                             "A simulated calibration capture and its truth")
      .def_readwrite("cell", &datasets::SimulatedCalibration::cell)
      .def_readwrite("capture", &datasets::SimulatedCalibration::capture)
      .def_readwrite("true_plane", &datasets::SimulatedCalibration::true_plane)
      .def_readwrite("true_radius_m", &datasets::SimulatedCalibration::true_radius_m);
  m.def(
      "simulate_calibration",
      [](const CellConfig& cell, const datasets::MirrorDisplacement& displacement,
         std::vector<double> tilts_rad, std::uint64_t seed, const datasets::RenderOptions& render) {
        return datasets::SimulateCalibration(cell, displacement, std::move(tilts_rad), seed, render);
      },
      py::arg("cell"), py::arg("displacement") = datasets::MirrorDisplacement{},
      py::arg("tilts_rad") = std::vector<double>{}, py::arg("seed") = 1,
      py::arg("render") = datasets::RenderOptions{}, py::call_guard<py::gil_scoped_release>(),
      "A direct and reflection scans of the cell with mirror 0 displaced; empty tilts_rad = the "
      "'auto' tilts aimed at the occluded target.");
  // The overload aimed through the nominal mirror (the other aims through a given plane).
  using AutoTilts = std::vector<double> (*)(const datasets::CellConfig&, const datasets::SceneState&,
                                            int, double, int);
  m.def("auto_reflection_tilts", static_cast<AutoTilts>(&datasets::AutoReflectionTilts),
        py::arg("cell"), py::arg("state"),
        py::arg("count") = 2, py::arg("spacing_rad") = 6.0 * kDegToRad, py::arg("mirror_index") = 0);
  m.def(
      "points_to_base",
      [](const Scan& scan, const ScanTruth& truth, const geometry::TiltUnitModel& tilt,
         const std::vector<geometry::Plane>& mirrors) {
        return PointsToArray(datasets::PointsToBase(scan, truth, tilt, mirrors));
      },
      py::arg("scan"), py::arg("truth"), py::arg("tilt"), py::arg("mirrors"),
      "A simulated scan in the base frame, virtual points reflected by their mirror (truth)");
}

}  // namespace mirrorcal::python
