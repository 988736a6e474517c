// Uses mirrorcal from an installed package: reflects a point through the default cell's
// nominal mirror (geometry, datasets) and checks that H_m is an involution; names the
// calibration methods (calib).
#include <iostream>

#include "mirrorcal/calib/calibrate.hpp"
#include "mirrorcal/datasets/cell.hpp"
#include "mirrorcal/geometry/mirror.hpp"

int main() {
  const mirrorcal::datasets::CellConfig cell = mirrorcal::datasets::DefaultCell();
  const mirrorcal::geometry::Plane mirror = mirrorcal::datasets::NominalMirror(cell, 0).plane();
  const mirrorcal::Mat4 H = mirrorcal::geometry::ReflectionMatrix(mirror);
  const double err = (H * H - mirrorcal::Mat4::Identity()).norm();
  std::cout << "consumer: virtual point of (0.25, 0, 2.1) is "
            << mirrorcal::geometry::Reflect(mirror, mirrorcal::Vec3(0.25, 0, 2.1)).transpose()
            << ", |H H - I| = " << err << "; methods: "
            << mirrorcal::calib::ToString(mirrorcal::calib::Method::kConstrained) << ", "
            << mirrorcal::calib::ToString(mirrorcal::calib::Method::kRigid) << "\n";
  return err < 1e-12 ? 0 : 1;
}
