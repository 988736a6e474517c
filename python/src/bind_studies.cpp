// studies/: run a study and read its results as numpy arrays; read and write study directories.

#include <memory>

#include "common.hpp"
#include "mirrorcal/studies/study.hpp"

namespace mirrorcal::python {

namespace {

using namespace studies;
using namespace pybind11::literals;

// A column of numbers as a 1-D numpy array (filled in place, no Python objects per row).
template <class T, class Row, class Get>
py::array Column(const std::vector<Row>& rows, Get get) {
  py::array_t<T> a(static_cast<py::ssize_t>(rows.size()));
  auto v = a.template mutable_unchecked<1>();
  for (std::size_t i = 0; i < rows.size(); ++i) v(static_cast<py::ssize_t>(i)) = static_cast<T>(get(rows[i]));
  return a;
}
// A column of strings as a numpy unicode array.
template <class Row, class Get>
py::array StrColumn(const std::vector<Row>& rows, Get get) {
  py::list l;
  for (const Row& r : rows) l.append(py::str(get(r)));
  return py::module_::import("numpy").attr("array")(l, "dtype"_a = "U");
}

py::dict RecordsArrays(const StudyResult& r) {
  const auto& x = r.records;
  py::dict d;
  d["run_index"] = Column<std::int64_t>(x, [](const StudyRecord& s) { return s.run.index; });
  d["group"] = Column<std::int64_t>(x, [](const StudyRecord& s) { return s.run.group; });
  d["run_id"] = StrColumn(x, [](const StudyRecord& s) { return s.run.id; });
  d["pose"] = StrColumn(x, [](const StudyRecord& s) { return s.run.pose; });
  d["mirror_deg"] = Column<double>(x, [](const StudyRecord& s) { return s.run.angle_deg; });
  d["method"] = StrColumn(x, [](const StudyRecord& s) { return s.run.method; });
  d["repetition"] = Column<std::int64_t>(x, [](const StudyRecord& s) { return s.run.repetition; });
  d["capture_seed"] = Column<std::uint64_t>(x, [](const StudyRecord& s) { return s.run.capture_seed; });
  d["run_seed"] = Column<std::uint64_t>(x, [](const StudyRecord& s) { return s.run.run_seed; });
  d["n_points"] = Column<double>(x, [](const StudyRecord& s) { return s.n_points; });
  d["success"] = Column<bool>(x, [](const StudyRecord& s) { return s.success; });
  d["termination"] = StrColumn(x, [](const StudyRecord& s) { return geometry::ToString(s.termination); });
  d["converged"] = Column<bool>(x, [](const StudyRecord& s) { return s.converged; });
  d["rotation_deg"] = Column<double>(x, [](const StudyRecord& s) { return s.rotation_deg; });
  d["translation_mm"] = Column<double>(x, [](const StudyRecord& s) { return s.translation_mm; });
  d["normal_deg"] = Column<double>(x, [](const StudyRecord& s) { return s.normal_deg; });
  d["offset_mm"] = Column<double>(x, [](const StudyRecord& s) { return s.offset_mm; });
  d["radius_mm"] = Column<double>(x, [](const StudyRecord& s) { return s.radius_mm; });
  d["radius_error_mm"] = Column<double>(x, [](const StudyRecord& s) { return s.radius_error_mm; });
  d["virtual_points"] = Column<std::int64_t>(x, [](const StudyRecord& s) { return s.virtual_points; });
  d["inliers"] = Column<std::int64_t>(x, [](const StudyRecord& s) { return s.inliers; });
  d["residual_rms_mm"] = Column<double>(x, [](const StudyRecord& s) { return s.residual_rms_mm; });
  d["seconds"] = Column<double>(x, [](const StudyRecord& s) { return s.seconds; });
  d["failure_reason"] = StrColumn(x, [](const StudyRecord& s) { return s.failure_reason; });
  return d;
}

py::dict SummaryArrays(const StudyResult& r) {
  const std::vector<StudySummaryRow> x = SummarizeStudy(r);
  py::dict d;
  d["pose"] = StrColumn(x, [](const StudySummaryRow& s) { return s.pose; });
  d["mirror_deg"] = Column<double>(x, [](const StudySummaryRow& s) { return s.angle_deg; });
  d["method"] = StrColumn(x, [](const StudySummaryRow& s) { return s.method; });
  d["n_points"] = Column<double>(x, [](const StudySummaryRow& s) { return s.n_points; });
  d["runs"] = Column<std::int64_t>(x, [](const StudySummaryRow& s) { return s.runs; });
  d["successes"] = Column<std::int64_t>(x, [](const StudySummaryRow& s) { return s.successes; });
  d["converged"] = Column<std::int64_t>(x, [](const StudySummaryRow& s) { return s.converged; });
  d["convergence_rate"] = Column<double>(x, [](const StudySummaryRow& s) { return s.convergence_rate; });
  d["rotation_mean_deg"] = Column<double>(x, [](const StudySummaryRow& s) { return s.rotation_mean_deg; });
  d["rotation_median_deg"] = Column<double>(x, [](const StudySummaryRow& s) { return s.rotation_median_deg; });
  d["rotation_max_deg"] = Column<double>(x, [](const StudySummaryRow& s) { return s.rotation_max_deg; });
  d["translation_mean_mm"] = Column<double>(x, [](const StudySummaryRow& s) { return s.translation_mean_mm; });
  d["translation_median_mm"] = Column<double>(x, [](const StudySummaryRow& s) { return s.translation_median_mm; });
  d["translation_max_mm"] = Column<double>(x, [](const StudySummaryRow& s) { return s.translation_max_mm; });
  return d;
}

}  // namespace

void BindStudies(py::module_& m) {
  OptionsClass<calib::PointCountOptions>(m, "PointCountOptions", "N_points (the paper's pose objective)")
      .field("alpha", &calib::PointCountOptions::alpha, "weight of reflected points")
      .field("height_threshold_override_m", &calib::PointCountOptions::height_threshold_override_m,
             "None = the cell's height threshold (m)")
      .field("mirror_margin_m", &calib::PointCountOptions::mirror_margin_m, "(m)")
      .field("mirror_index", &calib::PointCountOptions::mirror_index, "")
      .validate().finish();

  using O = StudyOptions;
  OptionsClass<O>(m, "StudyOptions", "Options of run_study (docs/studies.md); see mirror_angle_study()")
      .property("kind", [](const O& o) { return std::string(ToString(o.kind)); },
                [](O& o, const std::string& s) { o.kind = ParseStudyKind(s, "kind"); },
                "'poses' or 'mirror-angle'")
      .field("seed", &O::seed, "study seed")
      .field("runs", &O::runs, "repetitions per pose, angle and method")
      .field("decimation", &O::decimation, "calibration captures render every n-th pixel")
      .field("search_decimation", &O::search_decimation, "")
      .field("reflection_tilts", &O::reflection_tilts, "")
      .field("methods", &O::methods, "'rigid', 'constrained-robot', 'constrained'")
      .field("random_poses", &O::random_poses, "")
      .field("searches", &O::searches, "")
      .field("poses", &O::poses, "empty = the kind's default")
      .field("min_reflect_points", &O::min_reflect_points, "")
      .field("floor_margin_m", &O::floor_margin_m, "(m)")
      .field("max_pose_attempts", &O::max_pose_attempts, "")
      .field("alg1_samples", &O::alg1_samples, "")
      .field("nlopt_max_evaluations", &O::nlopt_max_evaluations, "")
      .field("counting", &O::counting, "")
      .field("displacement_deg", &O::displacement_deg, "poses study: mirror rotation (deg)")
      .field("angles_deg", &O::angles_deg, "mirror-angle study: swept rotations (deg)")
      .field("converge_rotation_deg", &O::converge_rotation_deg, "(deg)")
      .field("converge_translation_mm", &O::converge_translation_mm, "(mm)")
      .field("shard_index", &O::shard_index, "")
      .field("shard_count", &O::shard_count, "")
      .field("jobs", &O::jobs, "capture groups calibrated concurrently")
      .field("render_threads", &O::render_threads, "")
      .validate().finish();

  py::class_<StudyPose>(m, "StudyPose")
      .def_readonly("name", &StudyPose::name)
      .def_readonly("source", &StudyPose::source)
      .def_readonly("joints_rad", &StudyPose::joints_rad)
      .def_property_readonly("n_points", [](const StudyPose& p) { return p.points.n_points; })
      .def_readonly("floor_clearance_m", &StudyPose::floor_clearance_m);

  py::class_<StudyResult>(m, "StudyResult",
                          "A study's runs; records()/summary() give them as dicts of numpy arrays "
                          "(one entry per results.csv / summary.csv column)")
      .def_readonly("options", &StudyResult::options)
      .def_readonly("poses", &StudyResult::poses)
      .def_readonly("planned_runs", &StudyResult::planned_runs)
      .def_readonly("cell_name", &StudyResult::cell_name)
      .def_readonly("cell_hash", &StudyResult::cell_hash)
      .def_readonly("seconds", &StudyResult::seconds)
      .def("records", &RecordsArrays, "one row per run: dict of column name -> numpy array")
      .def("summary", &SummaryArrays, "one row per (pose, angle, method): dict of arrays")
      .def("summary_table", &FormatSummaryTable)
      .def("write", &WriteStudy, py::arg("dir"), py::call_guard<py::gil_scoped_release>(),
           "config.txt, poses.csv, results.csv, results.jsonl, summary.csv, timings.csv")
      .def("__len__", [](const StudyResult& r) { return r.records.size(); });

  m.def(
      "run_study",
      [](const datasets::CellConfig& cell, const StudyOptions& options, py::object progress) {
        StudyProgress cb;
        if (!progress.is_none()) {
          // Called from the study's worker threads: take the GIL for each call.
          // The lambda holds the callable through a shared_ptr, so that copies of it made
          // without the GIL touch no Python reference count.
          auto held = std::make_shared<py::object>(progress);
          cb = [held](int done, int total, const std::string& what) {
            py::gil_scoped_acquire gil;
            try {
              (*held)(done, total, what);
            } catch (py::error_already_set& e) {
              // Called from worker threads: an exception cannot cross them. Report, go on.
              e.discard_as_unraisable("mirrorcal study progress callback");
            }
          };
        }
        StudyResult r;
        {
          py::gil_scoped_release release;
          r = RunStudy(cell, options, cb);
        }
        // `cb` holds a Python object: drop it with the GIL held.
        cb = nullptr;
        return r;
      },
      py::arg("cell"), py::arg("options"), py::arg("progress") = py::none(),
      "Runs a study (every random choice from options.seed); progress(done, total, what) is "
      "called after each run.");
  m.def("read_study", &ReadStudy, py::arg("dir"), py::call_guard<py::gil_scoped_release>(),
        "Reads a study directory (written by `mirrorcal study` or StudyResult.write), checked");
}

}  // namespace mirrorcal::python
