// The `mirrorcal._mirrorcal` extension module: exceptions, the log hook and the numpy helpers
// (common.hpp); the classes and functions are bound in bind_*.cpp.

#include <exception>
#include <memory>

#include "common.hpp"

namespace mirrorcal::python {

Eigen::Map<const Points3> MapPoints(const PointsArray& a, const std::string& field) {
  if (a.ndim() != 2 || a.shape(1) != 3) {
    std::string shape = "(";
    for (py::ssize_t i = 0; i < a.ndim(); ++i) shape += (i ? ", " : "") + std::to_string(a.shape(i));
    throw InputError("<array>", field, "expected an array of shape (N, 3), got shape " + shape + ")");
  }
  return Eigen::Map<const Points3>(a.data(), 3, static_cast<Eigen::Index>(a.shape(0)));
}

Eigen::Map<Points3> MapOutputPoints(py::array& a, Eigen::Index n, const std::string& field) {
  if (!py::isinstance<py::array_t<double>>(a) || a.dtype().kind() != 'f' || a.itemsize() != 8)
    throw InputError("<array>", field, "must be a float64 array");
  if (a.ndim() != 2 || a.shape(0) != n || a.shape(1) != 3)
    throw InputError("<array>", field, "must have shape (" + std::to_string(n) + ", 3)");
  if (!(a.flags() & py::array::c_style))
    throw InputError("<array>", field, "must be C-contiguous");
  if (!a.writeable()) throw InputError("<array>", field, "must be writeable");
  return Eigen::Map<Points3>(static_cast<double*>(a.mutable_data()), 3, n);
}

py::array PointsToArray(Points3&& P) {
  auto* owned = new Points3(std::move(P));
  py::capsule owner(owned, [](void* p) { delete static_cast<Points3*>(p); });
  return PointsView(*owned, owner);
}

py::array PointsView(Points3& P, py::handle owner) {
  const auto n = static_cast<py::ssize_t>(P.cols());
  constexpr auto d = static_cast<py::ssize_t>(sizeof(double));
  return py::array_t<double>({n, py::ssize_t{3}}, {3 * d, d}, P.data(), owner);
}

void SetFields(py::object self, const py::dict& kwargs) {
  const py::tuple fields = self.attr("_fields");
  for (auto item : kwargs) {
    const std::string key = py::str(item.first);
    bool known = false;
    for (auto f : fields) known = known || std::string(py::str(f)) == key;
    if (!known) {
      std::string list;
      for (auto f : fields) list += (list.empty() ? "" : ", ") + std::string(py::str(f));
      throw py::type_error(std::string(py::str(self.get_type().attr("__name__"))) +
                           ": unknown option '" + key + "' (fields: " + list + ")");
    }
    py::object current = self.attr(key.c_str());
    if (py::isinstance<py::dict>(item.second) && py::hasattr(current, "_fields")) {
      // def_readwrite returns nested structs by reference: setting their fields sets ours.
      SetFields(current, item.second.cast<py::dict>());
    } else {
      self.attr(key.c_str()) = item.second;
    }
  }
}

py::dict FieldsToDict(py::handle self) {
  py::dict out;
  const py::tuple fields = self.attr("_fields");
  for (auto f : fields) {
    py::object v = self.attr(f);
    out[f] = py::hasattr(v, "_fields") ? py::object(FieldsToDict(v)) : v;
  }
  return out;
}

}  // namespace mirrorcal::python

namespace py = pybind11;
using namespace mirrorcal::python;

PYBIND11_MODULE(_mirrorcal, m) {
  m.doc() = "mirrorcal: mirror-assisted depth sensing calibration (C++ core; see docs/python.md)";
  m.attr("__version__") = MIRRORCAL_VERSION;

  // mirrorcal::InputError -> mirrorcal.InputError(ValueError) with .file and .field (the C++
  // error's source() and field()); LogicError (a violated precondition: a bug) ->
  // mirrorcal.LogicError(RuntimeError).
  static py::exception<mirrorcal::InputError> input_error(m, "InputError", PyExc_ValueError);
  input_error.attr("__doc__") =
      "Bad input or configuration. `file` is the offending file (or '<options>', '<array>', "
      "'<capture>', ...), `field` the key or field path, e.g. 'scans[2].tilt_deg'.";
  input_error.attr("file") = py::none();
  input_error.attr("field") = py::none();
  static py::exception<mirrorcal::LogicError> logic_error(m, "LogicError", PyExc_RuntimeError);
  py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const mirrorcal::InputError& e) {
      // Call the class (not py::exception::operator(), which only sets the error string).
      py::object instance = py::handle(input_error.ptr())(e.what());
      instance.attr("file") = e.source();
      instance.attr("field") = e.field();
      PyErr_SetObject(input_error.ptr(), instance.ptr());
    } catch (const mirrorcal::LogicError& e) {
      logic_error(e.what());
    }
  });

  m.def(
      "set_log_sink",
      [](py::object sink) {
        if (sink.is_none()) {
          mirrorcal::SetLogSink({});
          return;
        }
        // Library code logs from worker threads too: take the GIL for every message, with no
        // library lock held (SinkCalls::kConcurrent: the GIL serialises the calls; under the
        // library's lock a thread waiting for the GIL and a thread holding it while logging
        // would deadlock). The callable is kept alive by the lambda; the last reference may
        // drop on a worker thread, so its deleter takes the GIL.
        std::shared_ptr<py::object> held(new py::object(sink), [](py::object* p) {
          py::gil_scoped_acquire gil;
          delete p;
        });
        mirrorcal::SetLogSink([held](mirrorcal::LogLevel level, const std::string& msg) {
          py::gil_scoped_acquire gil;
          static const char* names[] = {"debug", "info", "warning", "error"};
          try {
            (*held)(names[static_cast<int>(level)], msg);
          } catch (py::error_already_set& e) {
            e.discard_as_unraisable("mirrorcal log sink");
          }
        }, mirrorcal::SinkCalls::kConcurrent);
      },
      py::arg("sink"),
      "Route the library's log (level, message) to a callable, e.g. "
      "lambda level, msg: print(level, msg); None restores the default (discard).");

  BindGeometry(m);
  BindDatasets(m);
  BindCalib(m);
  BindStudies(m);
}
