#pragma once
// Shared helpers of the Python bindings (the `_mirrorcal` extension): numpy <-> Eigen point
// sets without copies where the memory layouts agree, and the options-class binder that gives
// every mirrorcal Options struct keyword construction, to_dict() and a readable repr.
//
// Layout: mirrorcal's point sets are Points3, 3 x N column-major, i.e. x0 y0 z0 x1 y1 z1 ...
// in memory. That is exactly a C-contiguous numpy array of shape (N, 3), float64. So an (N, 3)
// float64 C-contiguous array is mapped (Eigen::Map) without a copy, and a Points3 is returned
// to Python as an (N, 3) array over the same memory (owned by a capsule or by the C++ object
// the array was read from). Any other dtype or layout is converted once by numpy (forcecast).

#include <optional>
#include <string>
#include <vector>

#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>
#include <pybind11/stl_bind.h>

#include "mirrorcal/datasets/capture.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/glass.hpp"
#include "mirrorcal/geometry/types.hpp"

PYBIND11_MAKE_OPAQUE(std::vector<mirrorcal::datasets::Scan>);
PYBIND11_MAKE_OPAQUE(std::vector<mirrorcal::datasets::ScanTruth>);

namespace mirrorcal::python {

namespace py = pybind11;

/// An array argument accepted as (N, 3) float64 C-contiguous; numpy converts other inputs
/// (a copy), float64 C-contiguous arrays pass through untouched.
using PointsArray = py::array_t<double, py::array::c_style | py::array::forcecast>;

/// Checks that `a` is (N, 3) and maps it as a 3 x N matrix over the array's memory (no copy).
/// Throws InputError("<array>", field, ...) otherwise.
Eigen::Map<const Points3> MapPoints(const PointsArray& a, const std::string& field);

/// The same for an output array: (N, 3), float64, C-contiguous and writable, else InputError.
Eigen::Map<Points3> MapOutputPoints(py::array& a, Eigen::Index n, const std::string& field);

/// Moves `P` to the heap and returns an (N, 3) array over its memory (owned by a capsule).
py::array PointsToArray(Points3&& P);

/// An (N, 3) array over `P`'s memory, kept valid by `owner` (the Python object holding P).
py::array PointsView(Points3& P, py::handle owner);

/// An array of `v`'s elements over v's memory, kept valid by `owner`.
template <class T>
py::array VectorView(std::vector<T>& v, py::handle owner) {
  return py::array_t<T>({static_cast<py::ssize_t>(v.size())}, {static_cast<py::ssize_t>(sizeof(T))},
                        v.data(), owner);
}

/// Copies a 1-D array into a vector (checks the length when `expected` >= 0).
template <class T>
std::vector<T> ToVector(const py::array_t<T, py::array::c_style | py::array::forcecast>& a,
                        const std::string& field, py::ssize_t expected = -1) {
  if (a.ndim() != 1)
    throw InputError("<array>", field, "expected a 1-D array, got " + std::to_string(a.ndim()) + "-D");
  if (expected >= 0 && a.shape(0) != expected)
    throw InputError("<array>", field,
                     "expected " + std::to_string(expected) + " elements, got " +
                         std::to_string(a.shape(0)));
  return std::vector<T>(a.data(), a.data() + a.shape(0));
}

/// T (4x4) applied to every row of `points`, into `out` when given (may alias `points`), else
/// into a new (N, 3) array.
py::array TransformPoints(const Mat4& T, const PointsArray& points, std::optional<py::array> out);

/// Every row of `points` (virtual points seen from `origin`) corrected for the glass at the
/// front face's `normal`, all in one frame (geometry::CorrectSecondSurface): a new (N, 3) array.
/// InputError for a zero or non-finite normal or an invalid glass.
py::array CorrectSecondSurfacePoints(const PointsArray& points, const Vec3& normal,
                                     const geometry::MirrorGlass& glass, const Vec3& origin);

/// Sets the fields named in `kwargs` on an options object bound with OptionsClass; a dict
/// value sets the fields of a nested options object ("nls={'huber_m': 0.003}"). Unknown
/// names raise TypeError listing the known ones.
void SetFields(py::object self, const py::dict& kwargs);

/// to_dict() of an options object (nested ones as dicts).
py::dict FieldsToDict(py::handle self);

/// Binds an Options struct: every field by name (def_readwrite or a property), plus
/// `T(**kwargs)`, to_dict(), copy(), __repr__, __eq__ (by to_dict) and, when the struct has
/// one, validate() returning "" or "<field>: <reason>".
template <class T>
class OptionsClass {
 public:
  OptionsClass(py::handle scope, const char* name, const char* doc) : cls_(scope, name, doc) {}

  template <class M>
  OptionsClass& field(const char* name, M T::*member, const char* doc) {
    cls_.def_readwrite(name, member, doc);
    names_.emplace_back(name);
    return *this;
  }
  template <class Get, class Set>
  OptionsClass& property(const char* name, Get get, Set set, const char* doc) {
    cls_.def_property(name, get, set, doc);
    names_.emplace_back(name);
    return *this;
  }
  OptionsClass& validate() {
    cls_.def("validate", &T::Validate,
             "'' when every field is in range, else '<field>: <reason>' for the first one out");
    return *this;
  }
  py::class_<T>& finish() {
    cls_.attr("_fields") = py::tuple(py::cast(names_));
    cls_.def(py::init([](py::kwargs kwargs) {
               T value{};
               // A temporary Python view of `value`, so that field setters (and their type
               // checks) run exactly as on a user's object.
               py::object self = py::cast(&value, py::return_value_policy::reference);
               SetFields(self, kwargs);
               return value;
             }),
             "Defaults, with the given fields set (nested options as dicts).");
    cls_.def("to_dict", [](py::object self) { return FieldsToDict(self); },
             "Every field by name (nested options as dicts).");
    cls_.def("copy", [](const T& self) { return T(self); });
    cls_.def("__copy__", [](const T& self) { return T(self); });
    cls_.def("__deepcopy__", [](const T& self, py::dict) { return T(self); });
    cls_.def("__eq__", [](py::object a, py::object b) {
      if (!py::isinstance(b, a.get_type())) return false;
      return FieldsToDict(a).equal(FieldsToDict(b));
    });
    cls_.def("__repr__", [](py::object self) {
      std::string s = py::str(self.get_type().attr("__name__"));
      s += "(";
      bool first = true;
      for (auto item : FieldsToDict(self)) {
        if (!first) s += ", ";
        first = false;
        s += std::string(py::str(item.first)) + "=" + std::string(py::repr(item.second));
      }
      return s + ")";
    });
    return cls_;
  }
  py::class_<T>& cls() { return cls_; }

 private:
  py::class_<T> cls_;
  std::vector<std::string> names_;
};

// Binders of the module's parts (one translation unit each, compiled in parallel).
void BindGeometry(py::module_& m);
void BindDatasets(py::module_& m);
void BindCalib(py::module_& m);
void BindStudies(py::module_& m);

}  // namespace mirrorcal::python
