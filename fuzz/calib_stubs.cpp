// The two name functions of calib/src/calibrate.cpp that calibration_file.cpp's writers call;
// the fuzz targets parse calibration files and never write one, so they are all of calib that
// is needed (the real calibrate.cpp pulls in the whole solver stack).
#include "mirrorcal/calib/calibrate.hpp"

namespace mirrorcal::calib {
const char* ToString(Method m) { return m == Method::kRigid ? "rigid" : "constrained"; }
const char* ToString(PointSelection s) {
  return s == PointSelection::kRobotOnly ? "robot-only" : "static-surfaces";
}
}  // namespace mirrorcal::calib
