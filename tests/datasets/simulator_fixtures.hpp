#pragma once
// Fixtures shared by the simulator tests (simulator_test, realism_test): small cells, the tilt
// that looks through the mirror, low-resolution render options.
#include <gtest/gtest.h>

#include <cstring>
#include <vector>

#include "mirrorcal/datasets/simulator.hpp"
#include "mirrorcal/geometry/aiming.hpp"

namespace mirrorcal::datasets::test {

// A cell with nothing but the floor and the mirror.
inline CellConfig FlatCell() {
  CellConfig c = DefaultCell();
  c.robots.clear();
  c.boxes.count = 0;
  return c;
}

// The commanded tilt that sees the floor point under the sensor through mirror 0.
inline double MirrorTilt(const Simulator& sim) {
  const auto theta = geometry::ReflectionTiltAngle(sim.true_tilt(), sim.true_mirrors()[0].plane(),
                                                   Vec3(0.0, 0.0, sim.cell().sensor.height_m));
  EXPECT_TRUE(theta.has_value());
  return theta.value_or(0.0);
}

inline std::vector<geometry::Plane> Planes(const std::vector<geometry::MirrorRectangle>& m) {
  std::vector<geometry::Plane> p;
  for (const auto& r : m) p.push_back(r.plane());
  return p;
}

inline RenderOptions LowRes(int decimation = 4) {
  RenderOptions o;
  o.decimation = decimation;
  return o;
}

inline bool BitwiseEqual(const Points3& a, const Points3& b) {
  return a.cols() == b.cols() &&
         std::memcmp(a.data(), b.data(), sizeof(double) * 3 * a.cols()) == 0;
}

}  // namespace mirrorcal::datasets::test
