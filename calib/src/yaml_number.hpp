#pragma once
// The one reader of a finite number from a calibration-file YAML node (calibration_file.cpp,
// report.cpp), naming the file and the field when it is missing, not a number or not finite.
#include <yaml-cpp/yaml.h>

#include <cmath>
#include <string>

#include "mirrorcal/geometry/error.hpp"

namespace mirrorcal::calib::internal {

inline double FiniteNumber(const YAML::Node& node, const std::string& path,
                           const std::string& field) {
  if (!node || !node.IsScalar()) throw InputError(path, field, "missing or not a number");
  double v = 0.0;
  try {
    v = node.as<double>();
  } catch (const YAML::Exception&) {
    throw InputError(path, field, "not a number");
  }
  if (!std::isfinite(v)) throw InputError(path, field, "must be finite");
  return v;
}

}  // namespace mirrorcal::calib::internal
