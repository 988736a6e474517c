#pragma once
// A synthetic direct scan for the occlusion tests: a pinhole sensor of the cell at tilt 0 looking
// at the floor of W, with horizontal square plates (occluders) at given heights. Ray cast in
// closed form: pixel (u, v) has the ray d_B = ((u + 0.5 - W/2) / fx, (v + 0.5 - H/2) / fy, 1);
// a plate at height z0 is the plane z_B = h - z0, the floor z_B = h; W has x_W = x_B,
// y_W = -y_B, z_W = h - z_B.
#include <limits>
#include <vector>

#include "mirrorcal/datasets/capture.hpp"
#include "mirrorcal/datasets/cell.hpp"

namespace mirrorcal::pipeline::testing {

struct Plate {
  Vec2 centre_W = Vec2::Zero();  // W (x, y), metres
  double side_m = 0.3;
  double height_m = 0.8;
};

inline datasets::Scan PlateScan(const datasets::CellConfig& cell, const std::vector<Plate>& plates) {
  const double h = cell.sensor.height_m;
  const int W = cell.sensor.width_px, H = cell.sensor.height_px;
  const double fx = cell.sensor.fx(), fy = cell.sensor.fy();
  datasets::Scan s;
  s.sensor_id = cell.sensor.id;
  s.width = W;
  s.height = H;
  s.points.resize(3, static_cast<Eigen::Index>(W) * H);
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u) {
      const Vec3 d((u + 0.5 - 0.5 * W) / fx, (v + 0.5 - 0.5 * H) / fy, 1.0);
      double depth = h;  // floor
      for (const Plate& p : plates) {
        const double zb = h - p.height_m;
        const Vec3 X = d * zb;
        if (std::abs(X.x() - p.centre_W.x()) <= 0.5 * p.side_m &&
            std::abs(-X.y() - p.centre_W.y()) <= 0.5 * p.side_m)
          depth = std::min(depth, zb);
      }
      s.points.col(static_cast<Eigen::Index>(v) * W + u) = d * depth;
    }
  return s;
}

// The default cell with a small sensor (fast to cast) and no boxes.
inline datasets::CellConfig SmallSensorCell(int width = 320, int height = 256) {
  datasets::CellConfig cell = datasets::DefaultCell();
  cell.sensor.width_px = width;
  cell.sensor.height_px = height;
  cell.boxes.count = 0;
  cell.height_threshold_m = 0.30;
  return cell;
}

}  // namespace mirrorcal::pipeline::testing
