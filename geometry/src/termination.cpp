#include "mirrorcal/geometry/termination.hpp"

#include <ostream>

#include "mirrorcal/geometry/error.hpp"

namespace mirrorcal::geometry {
namespace {
constexpr Termination kAll[] = {
    Termination::kNotRun,           Termination::kConverged,
    Termination::kMaxIterations,    Termination::kNoData,
    Termination::kNoOverlap,        Termination::kInitialisationFailed,
    Termination::kNoConvergence,    Termination::kResidualTooHigh,
    Termination::kDegenerateGeometry, Termination::kTooFewCorrespondences,
    Termination::kNumericalFailure, Termination::kInvalidInput,
    Termination::kNoCapture,
};
}  // namespace

const char* ToString(Termination t) {
  switch (t) {
    case Termination::kNotRun: return "not_run";
    case Termination::kConverged: return "converged";
    case Termination::kMaxIterations: return "max_iterations";
    case Termination::kNoData: return "no_data";
    case Termination::kNoOverlap: return "no_overlap";
    case Termination::kInitialisationFailed: return "initialisation_failed";
    case Termination::kNoConvergence: return "no_convergence";
    case Termination::kResidualTooHigh: return "residual_too_high";
    case Termination::kDegenerateGeometry: return "degenerate_geometry";
    case Termination::kTooFewCorrespondences: return "too_few_correspondences";
    case Termination::kNumericalFailure: return "numerical_failure";
    case Termination::kInvalidInput: return "invalid_input";
    case Termination::kNoCapture: return "no_capture";
  }
  MIRRORCAL_CHECK(false, "unknown Termination value " << static_cast<int>(t));
  return "";
}

Termination ParseTermination(const std::string& s, const std::string& field,
                             const std::string& source) {
  for (const Termination t : kAll)
    if (s == ToString(t)) return t;
  throw InputError(source, field, "unknown termination '" + s + "'");
}

std::ostream& operator<<(std::ostream& os, Termination t) { return os << ToString(t); }

}  // namespace mirrorcal::geometry
