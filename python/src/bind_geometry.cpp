// geometry/: planes and H_m, the tilt unit and H_S, error metrics, applying a transform.

#include <optional>

#include "common.hpp"
#include "mirrorcal/geometry/glass.hpp"
#include "mirrorcal/geometry/metrics.hpp"
#include "mirrorcal/geometry/mirror.hpp"
#include "mirrorcal/geometry/tilt.hpp"

namespace mirrorcal::python {

// out = T applied to every row of `points` (as Apply(T, P) in types.hpp). Reads each point
// before writing it, so `out` may be `points` itself (in place).
py::array TransformPoints(const Mat4& T, const PointsArray& points, std::optional<py::array> out) {
  const Eigen::Map<const Points3> P = MapPoints(points, "points");
  py::array result;
  if (out) {
    result = *out;
  } else {
    result = py::array_t<double>({static_cast<py::ssize_t>(P.cols()), py::ssize_t{3}});
  }
  Eigen::Map<Points3> Q = MapOutputPoints(result, P.cols(), "out");
  const Mat3 A = T.topLeftCorner<3, 3>();
  const Vec3 t = T.topRightCorner<3, 1>();
  {
    py::gil_scoped_release release;
    for (Eigen::Index i = 0; i < P.cols(); ++i) {
      const Vec3 p = P.col(i);
      Q.col(i) = A * p + t;
    }
  }
  return result;
}

// Every row of `points` (virtual points in the frame of the optical centre `origin`) corrected
// for a second-surface mirror's glass at the front face's `normal` (geometry::CorrectSecondSurface,
// all in one frame: the tilted sensor frame S(theta) with the normal rotated into it, docs/apply.md).
py::array CorrectSecondSurfacePoints(const PointsArray& points, const Vec3& normal,
                                     const geometry::MirrorGlass& glass, const Vec3& origin) {
  if (!normal.allFinite() || !(normal.norm() > 0.0))
    throw InputError("<array>", "normal", "must be a finite non-zero 3-vector");
  ThrowIfInvalid(glass.Validate(), "<glass>");
  const Eigen::Map<const Points3> P = MapPoints(points, "points");
  py::array result = py::array_t<double>({static_cast<py::ssize_t>(P.cols()), py::ssize_t{3}});
  Eigen::Map<Points3> Q = MapOutputPoints(result, P.cols(), "out");
  const Vec3 n = normal.normalized();
  {
    py::gil_scoped_release release;
    for (Eigen::Index i = 0; i < P.cols(); ++i)
      Q.col(i) = geometry::CorrectSecondSurface(origin, P.col(i), n, glass);
  }
  return result;
}

void BindGeometry(py::module_& m) {
  py::class_<geometry::Plane>(m, "Plane",
                              "The plane n.x + d = 0 with |n| = 1 (metres). Canonical form: d >= 0 "
                              "(the sensor on the positive side).")
      .def(py::init([](const Vec3& n, double d) { return geometry::MakePlane(n, d); }),
           py::arg("n"), py::arg("d"), "Normalises n (and d with it).")
      .def_readwrite("n", &geometry::Plane::n, "unit normal (3,), a copy")
      .def_readwrite("d", &geometry::Plane::d, "offset (m)")
      .def("signed_distance", &geometry::Plane::SignedDistance, py::arg("p"))
      .def("canonical", &geometry::Plane::Canonical)
      .def("reflection_matrix", [](const geometry::Plane& p) { return geometry::ReflectionMatrix(p); },
           "H_m, the 4x4 Householder reflection (H_real_virtual; an involution, det -1)")
      .def("__repr__", [](const geometry::Plane& p) {
        return "Plane(n=[" + std::to_string(p.n.x()) + ", " + std::to_string(p.n.y()) + ", " +
               std::to_string(p.n.z()) + "], d=" + std::to_string(p.d) + ")";
      });

  py::class_<geometry::MirrorRectangle>(m, "MirrorRectangle",
                                        "A rectangular mirror in the base frame B (metres).")
      .def(py::init<>())
      .def_readwrite("center", &geometry::MirrorRectangle::center)
      .def_readwrite("normal", &geometry::MirrorRectangle::normal, "faces the cell (unit)")
      .def_readwrite("u", &geometry::MirrorRectangle::u, "width direction (unit)")
      .def_readwrite("half_width", &geometry::MirrorRectangle::half_width, "m, along u")
      .def_readwrite("half_height", &geometry::MirrorRectangle::half_height, "m, along v = n x u")
      .def_property_readonly("v", &geometry::MirrorRectangle::v)
      .def_property_readonly("plane", &geometry::MirrorRectangle::plane);

  py::class_<geometry::MirrorGlass>(
      m, "MirrorGlass",
      "A second-surface mirror's glass (datasheet values; the cell's mirrors[i].glass, a "
      "calibration's mirror.glass). thickness_m = 0 is a first-surface mirror.")
      .def(py::init([](double t, double n, double ng, std::optional<double> tol) {
             const geometry::MirrorGlass g{t, n, ng, tol};
             ThrowIfInvalid(g.Validate(), "<glass>");
             return g;
           }),
           py::arg("thickness_m") = 0.0, py::arg("refractive_index") = 1.5,
           py::arg("group_index") = 1.5, py::arg("thickness_tolerance_m") = py::none(),
           "Checks the ranges (InputError naming the field). thickness_tolerance_m None: "
           "EN 572-2's for the thickness; 0: measured.")
      .def_readwrite("thickness_m", &geometry::MirrorGlass::thickness_m)
      .def_readwrite("refractive_index", &geometry::MirrorGlass::refractive_index, "phase index n")
      .def_readwrite("group_index", &geometry::MirrorGlass::group_index, "group index n_g")
      .def_readwrite("thickness_tolerance_m", &geometry::MirrorGlass::thickness_tolerance_m,
                     "+- tolerance of the thickness (m); None: EN 572-2's")
      .def_property_readonly("enabled", &geometry::MirrorGlass::enabled, "thickness > 0")
      .def_property_readonly("thickness_std_m", &geometry::MirrorGlass::ThicknessStd,
                             "the tolerance band read as uniform: tolerance / sqrt(3)")
      .def("validate", &geometry::MirrorGlass::Validate)
      .def("__repr__", [](const geometry::MirrorGlass& g) {
        return "MirrorGlass(thickness_m=" + std::to_string(g.thickness_m) +
               ", refractive_index=" + std::to_string(g.refractive_index) +
               ", group_index=" + std::to_string(g.group_index) + ")";
      });

  py::class_<geometry::TiltUnitModel>(
      m, "TiltUnitModel",
      "A single-axis tilt unit: phi = quantised commanded angle + zero_offset_rad about the axis "
      "through axis_point along axis_direction (base frame); T_base_tilted = [R | p - R p].")
      .def(py::init<>())
      .def_static("paper", &geometry::TiltUnitModel::Paper, py::arg("r_m"),
                  "The paper's H_S unit with radius r (m): axis -y through (0, 0, -r).")
      .def_readwrite("axis_direction", &geometry::TiltUnitModel::axis_direction)
      .def_readwrite("axis_point", &geometry::TiltUnitModel::axis_point)
      .def_readwrite("zero_offset_rad", &geometry::TiltUnitModel::zero_offset_rad)
      .def_readwrite("resolution_rad", &geometry::TiltUnitModel::resolution_rad)
      .def_readwrite("min_angle_rad", &geometry::TiltUnitModel::min_angle_rad)
      .def_readwrite("max_angle_rad", &geometry::TiltUnitModel::max_angle_rad)
      .def_property_readonly("radius", &geometry::TiltUnitModel::radius, "r = -axis_point.z (m)")
      .def("quantize", &geometry::TiltUnitModel::Quantize, py::arg("theta_cmd_rad"))
      .def("T_base_tilted", &geometry::TiltUnitModel::TBaseTilted, py::arg("theta_cmd_rad"),
           "4x4 map from the tilted sensor frame S(theta) to the base frame B")
      .def("validate", &geometry::TiltUnitModel::Validate);

  py::class_<geometry::MirrorError>(m, "MirrorError",
                                    "Error of an estimated mirror: E = H_est^-1 H_true")
      .def_readonly("rotation_rad", &geometry::MirrorError::rotation_rad)
      .def_readonly("translation_m", &geometry::MirrorError::translation_m)
      .def_readonly("normal_angle_rad", &geometry::MirrorError::normal_angle_rad)
      .def_readonly("offset_m", &geometry::MirrorError::offset_m)
      .def_property_readonly("rotation_deg",
                             [](const geometry::MirrorError& e) { return e.rotation_rad * kRadToDeg; })
      .def_property_readonly("translation_mm",
                             [](const geometry::MirrorError& e) { return e.translation_m * 1e3; })
      .def("__repr__", [](const geometry::MirrorError& e) {
        return "MirrorError(rotation_deg=" + std::to_string(e.rotation_rad * kRadToDeg) +
               ", translation_mm=" + std::to_string(e.translation_m * 1e3) + ")";
      });

  m.def("reflection_matrix", &geometry::ReflectionMatrix, py::arg("plane"),
        "H_m of a plane (4x4): H_real_virtual, an involution with det -1");
  m.def("tilt_transform", &geometry::TiltTransform, py::arg("theta_rad"), py::arg("r_m"),
        "The paper's H_S(theta, r) = T_base_tilted (4x4)");
  m.def("mirror_error", &geometry::ComputeMirrorError, py::arg("estimate"), py::arg("truth"),
        "Rotational / translational error of E = H_est^-1 H_true, normal angle, offset difference");
  m.def("transform_error", &geometry::TransformError, py::arg("H_est"), py::arg("H_true"));
  m.def("second_surface_offset", &geometry::SecondSurfaceOffset, py::arg("ray_dir"),
        py::arg("normal"), py::arg("glass"),
        "Delta (m) to add to a virtual point measured along the unit ray through the glass, so "
        "that the front face's H_m maps it to the real hit (geometry::SecondSurfaceOffset)");
  m.def("correct_second_surface", &CorrectSecondSurfacePoints, py::arg("points"),
        py::arg("normal"), py::arg("glass"), py::arg("origin") = Vec3::Zero().eval(),
        "Each row of an (N, 3) array of virtual points seen from `origin` corrected for the "
        "glass at the front face's normal, all in one frame (the tilted sensor frame, the "
        "normal rotated into it): a new (N, 3) array. Apply before T_base_virtual.");
  m.def("transform_points", &TransformPoints, py::arg("T"), py::arg("points"),
        py::arg("out") = py::none(),
        "T (4x4) applied to each row of an (N, 3) array. No copy of a float64 C-contiguous "
        "input; the result is written into `out` when given ((N, 3) float64 C-contiguous, may "
        "be `points` itself), else into a new array.");
}

}  // namespace mirrorcal::python
