#pragma once
// The model check after stage 7 (ModelMisfit in calibrate.hpp). Not installed.
#include <vector>

#include "dense_refinement.hpp"

namespace mirrorcal::calib::internal {

/// Tests the final dense pairs under `model` (the state RefineDense returns) for the effects
/// the model leaves out. `pairs` as RefineDense keeps them (per task); `k` = 4 when r was
/// estimated, else 3; `huber_m` the robust loss's threshold; clusters as stage 7's covariance.
ModelMisfit CheckModelMisfit(const Scene& scene, const CalibrationProblem& problem,
                             const Model& model, const std::vector<std::vector<DensePair>>& pairs,
                             const DenseTarget& target, int k, double huber_m,
                             const CalibrationOptions& o);

}  // namespace mirrorcal::calib::internal
