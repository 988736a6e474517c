#include "mirrorcal/pipeline/occlusion.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <sstream>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "mirrorcal/geometry/error.hpp"

namespace mirrorcal::pipeline {

std::string OcclusionOptions::Validate() const {
  if (max_regions < 0 || max_regions > 1000) return "max_regions: must be in [0, 1000]";
  if (height_threshold_override_m &&
      !(std::isfinite(*height_threshold_override_m) && *height_threshold_override_m > 0.0))
    return "height_threshold_override_m: must be finite and > 0";
  if (!(cell_size_m >= 0.001 && cell_size_m <= 0.2)) return "cell_size_m: must be in [0.001, 0.2]";
  if (!(join_gap_m >= 0.0 && join_gap_m <= 1.0)) return "join_gap_m: must be in [0, 1]";
  if (min_region_cells < 1) return "min_region_cells: must be >= 1";
  if (shadow_closing_m && !(*shadow_closing_m >= 0.0 && *shadow_closing_m <= 0.5))
    return "shadow_closing_m: must be in [0, 0.5]";
  return "";
}

std::vector<std::uint8_t> OcclusionDetection::ShadowUnion() const {
  std::vector<std::uint8_t> out(static_cast<std::size_t>(grid.width_px) * grid.height_px, 0);
  for (const OcclusionRegion& r : regions)
    for (std::size_t i = 0; i < out.size() && i < r.shadow_mask.size(); ++i)
      out[i] = std::max(out[i], r.shadow_mask[i]);
  return out;
}

datasets::BevGrid OcclusionGrid(const datasets::CellConfig& cell, double cell_size_m) {
  MIRRORCAL_CHECK(cell_size_m > 0.0, "cell size must be positive");
  if (cell.mounting_T_world_base) {
    const Mat4 T = cell.T_world_base();
    const Mat3 R = T.topLeftCorner<3, 3>();
    const Vec3 c = T.topRightCorner<3, 1>();
    const double tx = std::tan(0.5 * cell.sensor.hfov_rad), ty = std::tan(0.5 * cell.sensor.vfov_rad);
    Vec2 lo = Vec2::Constant(std::numeric_limits<double>::infinity()), hi = -lo;
    const int kSteps = 16;  // along each image edge: the footprint of a tilted view is a quad
    for (int e = 0; e < 4; ++e) {
      for (int k = 0; k <= kSteps; ++k) {
        const double s = -1.0 + 2.0 * k / kSteps;
        const Vec2 xy = e == 0 ? Vec2(s, -1.0) : e == 1 ? Vec2(s, 1.0) : e == 2 ? Vec2(-1.0, s)
                                                                                : Vec2(1.0, s);
        const Vec3 d = R * Vec3(xy.x() * tx, xy.y() * ty, 1.0).normalized();
        const double t = d.z() < -1e-9 ? std::min(-c.z() / d.z(), cell.sensor.max_range_m)
                                       : cell.sensor.max_range_m;
        const Vec2 p = (c + t * d).head<2>();
        lo = lo.cwiseMin(p);
        hi = hi.cwiseMax(p);
      }
    }
    datasets::BevGrid g;
    g.resolution_m = cell_size_m;
    const int c0 = static_cast<int>(std::floor(lo.x() / cell_size_m)) - 1;
    const int r0 = static_cast<int>(std::floor(lo.y() / cell_size_m)) - 1;
    g.width_px = static_cast<int>(std::ceil(hi.x() / cell_size_m)) + 1 - c0;
    g.height_px = static_cast<int>(std::ceil(hi.y() / cell_size_m)) + 1 - r0;
    g.origin_m = Vec2(c0 * cell_size_m, r0 * cell_size_m);
    return g;
  }
  const double h = cell.sensor.height_m;
  const double half_x = h * std::tan(0.5 * cell.sensor.hfov_rad) + cell_size_m;
  const double half_y = h * std::tan(0.5 * cell.sensor.vfov_rad) + cell_size_m;
  datasets::BevGrid g;
  g.resolution_m = cell_size_m;
  const int nx = static_cast<int>(std::ceil(half_x / cell_size_m));
  const int ny = static_cast<int>(std::ceil(half_y / cell_size_m));
  g.width_px = 2 * nx;
  g.height_px = 2 * ny;
  g.origin_m = Vec2(-nx * cell_size_m, -ny * cell_size_m);
  return g;
}

namespace {

// Cell (col, row) of a W floor position, or false when outside the grid.
inline bool CellOf(const datasets::BevGrid& g, double x, double y, int& col, int& row) {
  const double fc = (x - g.origin_m.x()) / g.resolution_m;
  const double fr = (y - g.origin_m.y()) / g.resolution_m;
  if (!(fc >= 0.0 && fr >= 0.0 && fc < g.width_px && fr < g.height_px)) return false;
  col = static_cast<int>(fc);
  row = g.height_px - 1 - static_cast<int>(fr);
  return true;
}

cv::Mat Disc(int radius_cells) {
  return cv::getStructuringElement(cv::MORPH_ELLIPSE,
                                   cv::Size(2 * radius_cells + 1, 2 * radius_cells + 1));
}

}  // namespace

OcclusionDetection DetectOcclusions(const datasets::CellConfig& cell,
                                    const datasets::Scan& scan, const OcclusionOptions& options) {
  ThrowIfInvalid(options.Validate());
  if (scan.sensor_id != cell.sensor.id)
    throw InputError("<scan>", "sensor_id",
                     "'" + scan.sensor_id + "' is not the main sensor '" + cell.sensor.id + "'");
  if (!(std::abs(scan.tilt_rad) <= 1e-12))
    throw InputError("<scan>", "tilt_rad", "the direct scan must be at commanded tilt 0");
  if (scan.points.cols() == 0) throw InputError("<scan>", "points", "empty scan");

  OcclusionDetection out;
  const double h = cell.sensor.height_m;
  out.height_threshold_m = options.height_threshold_override_m.value_or(cell.HeightThreshold());
  if (!(out.height_threshold_m < h))
    throw InputError("<options>", "height_threshold_override_m",
                     "must be below the sensor height");
  out.max_regions = options.max_regions > 0
                        ? options.max_regions
                        : std::max<int>(1, static_cast<int>(cell.robots.size()));
  out.grid = OcclusionGrid(cell, options.cell_size_m);
  const datasets::BevGrid& g = out.grid;
  const int W = g.width_px, H = g.height_px;

  // Pass 1 (the only pass over the whole cloud): z_W = row 2 of T_world_base applied to p.
  // Only occluders get their full W coordinates.
  const Mat4 T_world_base = cell.T_world_base();
  const double r20 = T_world_base(2, 0), r21 = T_world_base(2, 1), r22 = T_world_base(2, 2),
               t2 = T_world_base(2, 3);
  const double thr = out.height_threshold_m;
  const double r00 = T_world_base(0, 0), r01 = T_world_base(0, 1), r02 = T_world_base(0, 2),
               t0 = T_world_base(0, 3), r10 = T_world_base(1, 0), r11 = T_world_base(1, 1),
               r12 = T_world_base(1, 2), t1 = T_world_base(1, 3);
  const double inv_res = 1.0 / g.resolution_m;
  const double ox = g.origin_m.x(), oy = g.origin_m.y();
  // -inf while binning, so that the per-point update is a branchless max (the heights of
  // neighbouring floor points differ by noise: a compare-and-branch mispredicts half the time);
  // NaN for "nothing seen" afterwards.
  out.below_threshold_top_m.assign(static_cast<std::size_t>(W) * H,
                                   -std::numeric_limits<float>::infinity());
  float* top = out.below_threshold_top_m.data();
  // The below-threshold scene needs a cell's highest point, not every point: bin every k-th
  // pixel of every k-th row, k such that neighbouring binned pixels still meet the floor at most
  // half a cell apart (full resolution: 1.9 mm floor spacing, 1 cm cells, k = 2). Every pixel
  // is still tested against the threshold.
  const int image_width = scan.organised() ? scan.width : cell.sensor.width_px;
  const double floor_spacing = h * 2.0 * std::tan(0.5 * cell.sensor.hfov_rad) / std::max(1, image_width);
  const int k_bin = std::max(1, static_cast<int>(std::floor(0.5 * g.resolution_m / floor_spacing)));
  const Eigen::Index cols = scan.organised() ? scan.width : scan.points.cols();
  const Eigen::Index rows = scan.organised() ? scan.height : 1;
  const Eigen::Index col_step = scan.organised() ? k_bin : static_cast<Eigen::Index>(k_bin) * k_bin;
  MIRRORCAL_CHECK(rows * cols == scan.points.cols(), "scan width x height != number of points");
  std::vector<int> occluders;
  occluders.reserve(static_cast<std::size_t>(scan.points.cols() / 8));
  std::size_t valid = 0;
  const double* data = scan.points.data();
  // A non-finite coordinate makes z_W NaN or infinite (0 * inf and 0 * NaN are NaN), which fails
  // the comparison: one test instead of three isfinite calls.
  auto test = [&](Eigen::Index i, double& x, double& y, double& z, double& zw) {
    x = data[3 * i];
    y = data[3 * i + 1];
    z = data[3 * i + 2];
    zw = r20 * x + r21 * y + r22 * z + t2;
    if (!(std::abs(zw) < 1e6)) return false;
    ++valid;
    if (zw > thr) {
      occluders.push_back(static_cast<int>(i));
      return false;
    }
    return true;
  };
  for (Eigen::Index row = 0; row < rows; ++row) {
    const bool bin_row = row % k_bin == 0;
    const Eigen::Index base = row * cols;
    for (Eigen::Index c0 = 0; c0 < cols; c0 += col_step) {
      double x, y, z, zw;
      if (test(base + c0, x, y, z, zw) && bin_row) {
        const double fc = (r00 * x + r01 * y + r02 * z + t0 - ox) * inv_res;
        const double fr = (r10 * x + r11 * y + r12 * z + t1 - oy) * inv_res;
        if (fc >= 0.0 && fr >= 0.0 && fc < W && fr < H) {
          float& t_cell = top[static_cast<std::size_t>(H - 1 - static_cast<int>(fr)) * W +
                              static_cast<std::size_t>(fc)];
          t_cell = std::max(t_cell, static_cast<float>(zw));
        }
      }
      const Eigen::Index end = std::min(cols, c0 + col_step);
      for (Eigen::Index c = c0 + 1; c < end; ++c) test(base + c, x, y, z, zw);
    }
  }
  for (float& t_cell : out.below_threshold_top_m)
    if (t_cell == -std::numeric_limits<float>::infinity()) t_cell = std::numeric_limits<float>::quiet_NaN();
  out.valid_points = valid;
  if (valid == 0) throw InputError("<scan>", "points", "no finite point in the direct scan");
  out.occluder_points = occluders.size();
  if (occluders.empty()) return out;

  // Occluders in W and their footprint cells.
  const Mat3 R = T_world_base.topLeftCorner<3, 3>();
  const Vec3 t = T_world_base.topRightCorner<3, 1>();
  Points3 occ_W(3, static_cast<Eigen::Index>(occluders.size()));
  std::vector<int> occ_cell(occluders.size(), -1);
  cv::Mat footprint = cv::Mat::zeros(H, W, CV_8U);
  for (std::size_t k = 0; k < occluders.size(); ++k) {
    const Vec3 X = R * scan.points.col(occluders[k]) + t;
    occ_W.col(static_cast<Eigen::Index>(k)) = X;
    int c = 0, r = 0;
    if (CellOf(g, X.x(), X.y(), c, r)) {
      occ_cell[k] = r * W + c;
      footprint.at<std::uint8_t>(r, c) = 255;
    }
  }

  // Components of the dilated footprint; each occupied cell takes its component's label.
  // (A fresh Mat: `joined = footprint` would share its pixels and dilate the footprint too.)
  cv::Mat joined;
  const int join_radius = static_cast<int>(std::lround(0.5 * options.join_gap_m / g.resolution_m));
  if (join_radius > 0) {
    cv::dilate(footprint, joined, Disc(join_radius));
  } else {
    joined = footprint.clone();
  }
  cv::Mat labels, stats, centroids;
  const int num_labels = cv::connectedComponentsWithStats(joined, labels, stats, centroids, 8, CV_32S);
  out.components = num_labels - 1;
  std::vector<std::size_t> cells_of(static_cast<std::size_t>(num_labels), 0);
  for (int r = 0; r < H; ++r) {
    const std::uint8_t* f = footprint.ptr<std::uint8_t>(r);
    const int* l = labels.ptr<int>(r);
    for (int c = 0; c < W; ++c)
      if (f[c]) ++cells_of[static_cast<std::size_t>(l[c])];
  }
  std::vector<int> order;
  for (int l = 1; l < num_labels; ++l)
    if (cells_of[static_cast<std::size_t>(l)] >= static_cast<std::size_t>(options.min_region_cells))
      order.push_back(l);
  // Largest footprint first; ties by label (deterministic).
  std::sort(order.begin(), order.end(), [&](int a, int b) {
    return cells_of[a] != cells_of[b] ? cells_of[a] > cells_of[b] : a < b;
  });
  if (static_cast<int>(order.size()) > out.max_regions) order.resize(out.max_regions);
  std::vector<int> region_of_label(static_cast<std::size_t>(num_labels), -1);
  for (std::size_t k = 0; k < order.size(); ++k) region_of_label[order[k]] = static_cast<int>(k);

  // Points of each kept region.
  out.regions.resize(order.size());
  std::vector<std::vector<int>> members(order.size());
  for (std::size_t k = 0; k < occluders.size(); ++k) {
    if (occ_cell[k] < 0) continue;
    const int region = region_of_label[labels.at<int>(occ_cell[k] / W, occ_cell[k] % W)];
    if (region >= 0) members[region].push_back(static_cast<int>(k));
  }

  // Closing radius of the shadow: the floor spacing of neighbouring pixels. A ray through a
  // pixel meets the floor h / f_x apart from its neighbour's, whatever the occluder's height,
  // since the shadow is where those rays would have met the floor.
  double closing_m = 0.0;
  if (options.shadow_closing_m) {
    closing_m = *options.shadow_closing_m;
  } else {
    const int width = scan.organised() ? scan.width : cell.sensor.width_px;
    closing_m = h * 2.0 * std::tan(0.5 * cell.sensor.hfov_rad) / std::max(1, width) +
                g.resolution_m;
  }
  const int closing_radius = static_cast<int>(std::ceil(closing_m / g.resolution_m));

  // Optical centre of S(0) in W (straight down: (0, 0, h)); h is its height above the floor.
  const Vec3 C = T_world_base.topRightCorner<3, 1>();
  const Mat4 T_base_world = InverseOrthogonal(T_world_base);
  for (std::size_t k = 0; k < order.size(); ++k) {
    OcclusionRegion& reg = out.regions[k];
    const std::vector<int>& m = members[k];
    reg.point_indices.reserve(m.size());
    reg.occluder_points_W.resize(3, static_cast<Eigen::Index>(m.size()));
    reg.footprint_cells = cells_of[order[k]];
    cv::Mat shadow = cv::Mat::zeros(H, W, CV_8U);
    for (std::size_t j = 0; j < m.size(); ++j) {
      const Vec3 X = occ_W.col(m[j]);
      reg.point_indices.push_back(occluders[m[j]]);
      reg.occluder_points_W.col(static_cast<Eigen::Index>(j)) = X;
      reg.max_height_m = std::max(reg.max_height_m, X.z());
      if (!(X.z() < h)) continue;  // above the optical centre: casts no shadow downward
      const Vec3 F = C + (X - C) * (h / (h - X.z()));
      int c = 0, r = 0;
      if (CellOf(g, F.x(), F.y(), c, r)) shadow.at<std::uint8_t>(r, c) = 255;
    }
    if (closing_radius > 0) cv::morphologyEx(shadow, shadow, cv::MORPH_CLOSE, Disc(closing_radius));
    reg.shadow_mask.assign(static_cast<std::size_t>(W) * H, 0);
    double sx = 0.0, sy = 0.0;
    for (int r = 0; r < H; ++r) {
      const std::uint8_t* s = shadow.ptr<std::uint8_t>(r);
      for (int c = 0; c < W; ++c) {
        if (!s[c]) continue;
        reg.shadow_mask[static_cast<std::size_t>(r) * W + c] = 255;
        ++reg.shadow_cells;
        const Vec2 p = g.PixelCentre(c, r);
        sx += p.x();
        sy += p.y();
      }
    }
    reg.shadow_area_m2 = static_cast<double>(reg.shadow_cells) * g.resolution_m * g.resolution_m;
    if (reg.shadow_cells > 0) {
      reg.shadow_centroid_W = Vec3(sx / reg.shadow_cells, sy / reg.shadow_cells, 0.0);
      reg.target_W = reg.shadow_centroid_W;
      int c = 0, r = 0;
      const bool inside = CellOf(g, reg.target_W.x(), reg.target_W.y(), c, r) &&
                          reg.shadow_mask[static_cast<std::size_t>(r) * W + c];
      if (!inside) {
        double best = std::numeric_limits<double>::infinity();
        for (int rr = 0; rr < H; ++rr)
          for (int cc = 0; cc < W; ++cc) {
            if (!reg.shadow_mask[static_cast<std::size_t>(rr) * W + cc]) continue;
            const Vec2 p = g.PixelCentre(cc, rr);
            const double d2 = (p - reg.shadow_centroid_W.head<2>()).squaredNorm();
            if (d2 < best) {
              best = d2;
              reg.target_W = Vec3(p.x(), p.y(), 0.0);
            }
          }
      }
    } else {
      // Every point above the sensor or off the grid: fall back to the footprint's centre.
      reg.shadow_centroid_W = Vec3(reg.occluder_points_W.row(0).mean(),
                                   reg.occluder_points_W.row(1).mean(), 0.0);
      reg.target_W = reg.shadow_centroid_W;
    }
    reg.target_B = Apply(T_base_world, reg.target_W);
  }
  return out;
}

}  // namespace mirrorcal::pipeline
