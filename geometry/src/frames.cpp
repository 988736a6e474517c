#include "mirrorcal/geometry/frames.hpp"

namespace mirrorcal::geometry {

Mat4 DefaultWorldFromBase(double height_m) {
  const Mat3 R = Eigen::Vector3d(1.0, -1.0, -1.0).asDiagonal();
  return MakeTransform(R, Vec3(0.0, 0.0, height_m));
}

}  // namespace mirrorcal::geometry
