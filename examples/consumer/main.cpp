// Uses mirrorcal::geometry from an installed package: reflects a point through the default
// cell's mirror and checks H_m is an involution.
#include <iostream>

#include "mirrorcal/geometry/mirror.hpp"

int main() {
  const mirrorcal::geometry::Plane mirror{mirrorcal::Vec3::UnitX(), 1.2};
  const mirrorcal::Mat4 H = mirrorcal::geometry::ReflectionMatrix(mirror);
  const double err = (H * H - mirrorcal::Mat4::Identity()).norm();
  std::cout << "consumer: virtual point of (0.25, 0, 2.1) is "
            << mirrorcal::geometry::Reflect(mirror, mirrorcal::Vec3(0.25, 0, 2.1)).transpose()
            << ", |H H - I| = " << err << "\n";
  return err < 1e-12 ? 0 : 1;
}
