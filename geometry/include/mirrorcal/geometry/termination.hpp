#pragma once
/// @file termination.hpp
/// Why a solver or the calibration stopped: one vocabulary for the ICPs, the calibration
/// summary, the calibration file (YAML and JSON), the studies' CSV and the CLI. The strings of
/// ToString are the spellings those files carry; Parse reads them back.

#include <iosfwd>
#include <string>

namespace mirrorcal::geometry {

enum class Termination {
  kNotRun,                 ///< "not_run": a default result that no solver has filled in
  kConverged,              ///< "converged": the update fell below the tolerances
  kMaxIterations,          ///< "max_iterations": the iteration limit came first (see the solver)
  kNoData,                 ///< "no_data": an input has no usable point
  kNoOverlap,              ///< "no_overlap": too few points of one view match the other
  kInitialisationFailed,   ///< "initialisation_failed": no start was found (RANSAC)
  kNoConvergence,          ///< "no_convergence": the solve failed or ended in a wrong minimum
  kResidualTooHigh,        ///< "residual_too_high": the fit is worse than the accepted RMS
  kDegenerateGeometry,     ///< "degenerate_geometry": the data do not constrain the unknowns
  kTooFewCorrespondences,  ///< "too_few_correspondences": an ICP lost its pairs
  kNumericalFailure,       ///< "numerical_failure": singular normal equations, non-finite step
  kInvalidInput,           ///< "invalid_input": empty or non-finite clouds given to a solver
  kNoCapture,              ///< "no_capture": a study run whose capture could not be rendered
};

/// The one spelling of each value (lower case, underscores).
const char* ToString(Termination t);
/// Inverse of ToString; throws InputError(source, field, ...) for an unknown spelling.
Termination ParseTermination(const std::string& s, const std::string& field = "termination",
                             const std::string& source = "<input>");
std::ostream& operator<<(std::ostream& os, Termination t);

}  // namespace mirrorcal::geometry
