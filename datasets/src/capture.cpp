#include "mirrorcal/datasets/capture.hpp"

namespace mirrorcal::datasets {

std::size_t Scan::CountValid() const {
  std::size_t n = 0;
  for (Eigen::Index i = 0; i < points.cols(); ++i) n += points.col(i).allFinite() ? 1 : 0;
  return n;
}

}  // namespace mirrorcal::datasets
