#pragma once
// A structured synthetic robot cell for the solver tests: a floor with a few boxes and a wedge,
// sampled with a seeded jitter, with analytic normals facing the sensor (origin of B, z down).
#include <random>

#include "mirrorcal/geometry/mirror.hpp"

namespace mirrorcal::test {

struct Scene {
  Points3 points;
  Points3 normals;
};

// Samples the parallelogram origin + s*a + t*b, s, t in [0, 1], on a jittered grid of spacing
// `step` (metres), with normal n.
inline void AddPatch(const Vec3& origin, const Vec3& a, const Vec3& b, const Vec3& n, double step,
                     std::mt19937_64& rng, std::vector<Vec3>* pts, std::vector<Vec3>* nrm) {
  std::uniform_real_distribution<double> jitter(-0.3, 0.3);
  const int na = std::max(1, static_cast<int>(a.norm() / step));
  const int nb = std::max(1, static_cast<int>(b.norm() / step));
  for (int i = 0; i <= na; ++i)
    for (int j = 0; j <= nb; ++j) {
      const double s = std::clamp((i + jitter(rng)) / na, 0.0, 1.0);
      const double t = std::clamp((j + jitter(rng)) / nb, 0.0, 1.0);
      pts->push_back(origin + s * a + t * b);
      nrm->push_back(n.normalized());
    }
}

// Box on the floor (floor at z = floor_z, up is -z): centre (cx, cy), size (sx, sy, h), yaw.
inline void AddBox(double cx, double cy, double sx, double sy, double h, double yaw,
                   double floor_z, double step, std::mt19937_64& rng, std::vector<Vec3>* pts,
                   std::vector<Vec3>* nrm) {
  const Mat3 R = Eigen::AngleAxisd(yaw, Vec3::UnitZ()).toRotationMatrix();
  const Vec3 ex = R * Vec3(sx, 0, 0), ey = R * Vec3(0, sy, 0), ez(0, 0, -h);
  const Vec3 c0 = Vec3(cx, cy, floor_z) - 0.5 * ex - 0.5 * ey;  // bottom corner
  AddPatch(c0 + ez, ex, ey, -Vec3::UnitZ(), step, rng, pts, nrm);  // top
  AddPatch(c0, ex, ez, -ey, step, rng, pts, nrm);
  AddPatch(c0 + ey, ex, ez, ey, step, rng, pts, nrm);
  AddPatch(c0, ey, ez, -ex, step, rng, pts, nrm);
  AddPatch(c0 + ex, ey, ez, ex, step, rng, pts, nrm);
}

// About `step`-spaced samples: step 0.02 gives ~9k points.
inline Scene MakeCellScene(double step, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::vector<Vec3> pts, nrm;
  const double fz = 2.0;
  AddPatch(Vec3(-0.8, -0.7, fz), Vec3(1.5, 0, 0), Vec3(0, 1.3, 0), -Vec3::UnitZ(), step, rng,
           &pts, &nrm);
  AddBox(-0.3, -0.2, 0.40, 0.25, 0.30, 0.5, fz, step, rng, &pts, &nrm);
  AddBox(0.35, 0.25, 0.20, 0.35, 0.45, -0.3, fz, step, rng, &pts, &nrm);
  AddBox(0.2, -0.4, 0.15, 0.15, 0.15, 0.9, fz, step, rng, &pts, &nrm);
  // An asymmetric wedge: a slanted face and one vertical face.
  const Vec3 w0(-0.6, 0.25, fz), wa(0.35, 0.05, 0.0), wb(0.0, 0.3, -0.25);
  AddPatch(w0, wa, wb, wa.cross(wb).z() < 0 ? wa.cross(wb) : Vec3(-wa.cross(wb)), step, rng,
           &pts, &nrm);
  AddPatch(w0 + Vec3(0, 0.3, 0), wa, Vec3(0, 0, -0.25), Vec3(0, 1, 0), step, rng, &pts, &nrm);
  Scene s;
  s.points.resize(3, pts.size());
  s.normals.resize(3, pts.size());
  for (std::size_t i = 0; i < pts.size(); ++i) {
    s.points.col(i) = pts[i];
    s.normals.col(i) = nrm[i];
  }
  return s;
}

inline Points3 AddNoise(const Points3& p, double sigma, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> g(0.0, sigma);
  Points3 out = p;
  for (Eigen::Index i = 0; i < p.cols(); ++i)
    for (int k = 0; k < 3; ++k) out(k, i) += g(rng);
  return out;
}

}  // namespace mirrorcal::test

namespace mirrorcal::test {

// A height field z = 2 - sum_k a_k exp(-|xy - c_k|^2 / (2 s_k^2)) over [-0.5, 0.5]^2 with
// random bumps, on a jittered grid of `step`, normals analytic and facing the sensor. Unlike
// boxes and planes (locally mirror-symmetric), overlapping bumps make neighbourhoods chiral, so
// the mirror image of a patch is a different patch.
inline Scene MakeBumpyScene(double step, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> uc(-0.5, 0.5), ua(0.01, 0.04), us(0.03, 0.08);
  std::uniform_real_distribution<double> jitter(-0.3, 0.3);
  struct Bump { double x, y, a, s; };
  std::vector<Bump> bumps(60);
  for (Bump& b : bumps) b = {uc(rng), uc(rng), ua(rng), us(rng)};
  const int n = static_cast<int>(1.0 / step);
  Scene out;
  out.points.resize(3, (n + 1) * (n + 1));
  out.normals.resize(3, (n + 1) * (n + 1));
  int k = 0;
  for (int i = 0; i <= n; ++i)
    for (int j = 0; j <= n; ++j, ++k) {
      const double x = -0.5 + (i + jitter(rng)) * step, y = -0.5 + (j + jitter(rng)) * step;
      double z = 2.0, gx = 0.0, gy = 0.0;
      for (const Bump& b : bumps) {
        const double e = b.a * std::exp(-((x - b.x) * (x - b.x) + (y - b.y) * (y - b.y)) /
                                        (2 * b.s * b.s));
        z -= e;
        gx += e * (x - b.x) / (b.s * b.s);  // dz/dx
        gy += e * (y - b.y) / (b.s * b.s);
      }
      out.points.col(k) = Vec3(x, y, z);
      out.normals.col(k) = Vec3(gx, gy, -1.0).normalized();  // gradient of f - z, facing -z
    }
  return out;
}

}  // namespace mirrorcal::test
