#pragma once
// Shared helpers for the geometry property tests: seeded random planes, points, rotations.
#include <random>

#include "mirrorcal/geometry/mirror.hpp"

namespace mirrorcal::test {

inline Vec3 RandomUnit(std::mt19937_64& rng) {
  std::normal_distribution<double> g(0.0, 1.0);
  Vec3 v(g(rng), g(rng), g(rng));
  return v.normalized();
}

inline Vec3 RandomPoint(std::mt19937_64& rng, double scale = 3.0) {
  std::uniform_real_distribution<double> u(-scale, scale);
  return {u(rng), u(rng), u(rng)};
}

inline geometry::Plane RandomPlane(std::mt19937_64& rng) {
  std::uniform_real_distribution<double> u(-3.0, 3.0);
  return geometry::Plane{RandomUnit(rng), u(rng)};
}

inline Mat3 RandomRotation(std::mt19937_64& rng, double max_angle) {
  std::uniform_real_distribution<double> u(-max_angle, max_angle);
  return Eigen::AngleAxisd(u(rng), RandomUnit(rng)).toRotationMatrix();
}

}  // namespace mirrorcal::test
