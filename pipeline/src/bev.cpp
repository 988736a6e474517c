#include "mirrorcal/pipeline/bev.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "mirrorcal/datasets/file_io.hpp"
#include "mirrorcal/geometry/error.hpp"

namespace mirrorcal::pipeline {
namespace {

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

bool FiniteNonNegative(double v) { return std::isfinite(v) && v >= 0.0; }

void CheckGrid(const datasets::BevGrid& g, const std::string& field) {
  if (g.width_px <= 0 || g.height_px <= 0)
    throw InputError("<bev>", field, "empty grid (width_px and height_px must be > 0)");
  if (!(g.resolution_m > 0.0) || !std::isfinite(g.resolution_m) || !g.origin_m.allFinite())
    throw InputError("<bev>", field, "resolution must be finite and > 0, origin finite");
}

std::size_t GridSize(const datasets::BevGrid& g) {
  return static_cast<std::size_t>(g.width_px) * static_cast<std::size_t>(g.height_px);
}

void CheckImage(const BevHeightImage& image) {
  CheckGrid(image.grid, "image.grid");
  const std::size_t n = GridSize(image.grid);
  if (image.height_m.size() != n)
    throw InputError("<bev>", "image.height_m", "has " + std::to_string(image.height_m.size()) +
                                                    " pixels, the grid " + std::to_string(n));
  if (image.count.size() != n)
    throw InputError("<bev>", "image.count", "has " + std::to_string(image.count.size()) +
                                                 " pixels, the grid " + std::to_string(n));
}

void CheckMasks(const BevHeightImage& image, const std::vector<std::vector<std::uint8_t>>& masks,
                const std::string& field) {
  const std::size_t n = GridSize(image.grid);
  for (std::size_t k = 0; k < masks.size(); ++k)
    if (masks[k].size() != n)
      throw InputError("<bev>", field + "[" + std::to_string(k) + "]",
                       "has " + std::to_string(masks[k].size()) + " pixels, the grid " +
                           std::to_string(n));
}

// Point in an oriented footprint (W x/y), as datasets::RasterizeBoxBev tests pixel centres.
bool InFootprint(const datasets::BoxPlacement& b, double x, double y) {
  const double c = std::cos(b.yaw_rad), s = std::sin(b.yaw_rad);
  const double dx = x - b.center_xy_m.x(), dy = y - b.center_xy_m.y();
  const double lx = c * dx + s * dy, ly = -s * dx + c * dy;  // Rz(-yaw) d
  return std::abs(lx) <= 0.5 * b.size_m.x() && std::abs(ly) <= 0.5 * b.size_m.y();
}

// Wraps an angle to [-pi/2, pi/2): a rectangle is symmetric under a half turn.
double WrapHalfTurn(double a) {
  a = std::fmod(a + 0.5 * M_PI, M_PI);
  if (a < 0) a += M_PI;
  return a - 0.5 * M_PI;
}

}  // namespace

std::string BevOptions::Validate() const {
  if (!std::isfinite(height_threshold_m))
    return "height_threshold_m: must be finite (< 0: the cell's, via BevOptionsForCell)";
  if (!FiniteNonNegative(floor_band_m)) return "floor_band_m: must be finite and >= 0";
  if (height_threshold_m >= 0.0 && height_threshold_m <= floor_band_m)
    return "height_threshold_m: must be above floor_band_m";
  if (!FiniteNonNegative(exclude_margin_m)) return "exclude_margin_m: must be finite and >= 0";
  for (std::size_t k = 0; k < exclude_footprints.size(); ++k) {
    const auto& f = exclude_footprints[k];
    if (!f.size_m.allFinite() || (f.size_m.head<2>().array() < 0.0).any() ||
        !f.center_xy_m.allFinite() || !std::isfinite(f.yaw_rad))
      return "exclude_footprints[" + std::to_string(k) + "]: must be finite with sizes >= 0";
  }
  return "";
}

BevOptions BevOptionsForCell(const datasets::CellConfig& cell, BevOptions base) {
  if (base.height_threshold_m < 0.0) base.height_threshold_m = cell.HeightThreshold();
  for (const datasets::RobotConfig& r : cell.robots) {
    datasets::BoxPlacement f;
    f.size_m = r.base_box_size_m + Vec3(2 * base.exclude_margin_m, 2 * base.exclude_margin_m, 0);
    f.center_xy_m = r.base_position_m.head<2>();
    f.yaw_rad = r.base_yaw_rad;
    base.exclude_footprints.push_back(f);
  }
  return base;
}

BevHeightImage MakeBevHeightImage(const FusedCloud& cloud, const datasets::BevGrid& grid,
                                  const BevOptions& options,
                                  const std::vector<PointSource>& sources) {
  ThrowIfInvalid(options.Validate());
  if (options.height_threshold_m < 0.0)
    throw InputError("<options>", "height_threshold_m",
                     "negative (= the cell's threshold) must be resolved first: "
                     "BevOptionsForCell(cell, options)");
  CheckGrid(grid, "grid");
  const std::size_t n_points = static_cast<std::size_t>(cloud.points.cols());
  if (cloud.source.size() != n_points)
    throw InputError("<cloud>", "source", "has " + std::to_string(cloud.source.size()) +
                                              " entries for " + std::to_string(n_points) +
                                              " points");

  bool keep[4] = {sources.empty(), sources.empty(), sources.empty(), sources.empty()};
  for (PointSource s : sources) {
    const int k = static_cast<int>(s);
    if (k < 0 || k > 3) throw InputError("<options>", "sources", "unknown point source");
    keep[k] = true;
  }

  BevHeightImage img;
  img.grid = grid;
  img.height_threshold_m = options.height_threshold_m;
  img.height_m.assign(GridSize(grid), kNaN);
  img.count.assign(GridSize(grid), 0);
  const double z_min = -options.floor_band_m - 0.05;
  for (std::size_t i = 0; i < n_points; ++i) {
    if (!keep[static_cast<int>(cloud.source[i])]) continue;
    const double x = cloud.points(0, static_cast<Eigen::Index>(i));
    const double y = cloud.points(1, static_cast<Eigen::Index>(i));
    const double z = cloud.points(2, static_cast<Eigen::Index>(i));
    if (!std::isfinite(x) || !std::isfinite(y) || !std::isfinite(z)) continue;
    if (z >= options.height_threshold_m) {
      ++img.points_above;
      continue;
    }
    if (z < z_min) continue;
    const double fc = std::floor((x - grid.origin_m.x()) / grid.resolution_m);
    const double fr = std::floor((y - grid.origin_m.y()) / grid.resolution_m);
    if (fc < 0 || fr < 0 || fc >= grid.width_px || fr >= grid.height_px) continue;
    bool excluded = false;
    for (const auto& f : options.exclude_footprints) excluded = excluded || InFootprint(f, x, y);
    if (excluded) {
      ++img.points_excluded;
      continue;
    }
    const int col = static_cast<int>(fc);
    const int row = grid.height_px - 1 - static_cast<int>(fr);
    const std::size_t k = img.Index(col, row);
    float& h = img.height_m[k];
    if (std::isnan(h) || z > h) h = static_cast<float>(z);
    ++img.count[k];
    ++img.points_used;
  }
  return img;
}

std::string BoxDetectorOptions::Validate() const {
  if (!FiniteNonNegative(min_object_height_m)) return "min_object_height_m: must be finite and >= 0";
  if (!FiniteNonNegative(close_radius_m)) return "close_radius_m: must be finite and >= 0";
  if (!(height_step_m > 0.0) || !std::isfinite(height_step_m))
    return "height_step_m: must be finite and > 0";
  if (!FiniteNonNegative(min_area_m2)) return "min_area_m2: must be finite and >= 0";
  if (!FiniteNonNegative(min_side_m)) return "min_side_m: must be finite and >= 0";
  if (!(top_tolerance_m > 0.0) || !std::isfinite(top_tolerance_m))
    return "top_tolerance_m: must be finite and > 0";
  if (!(min_score >= 0.0 && min_score <= 1.0)) return "min_score: must be in [0, 1]";
  if (mask != BoxMaskMode::kRectangle && mask != BoxMaskMode::kRegion)
    return "mask: unknown mode";
  return "";
}

std::vector<BoxDetection> DetectBoxes(const BevHeightImage& image,
                                      const BoxDetectorOptions& options) {
  ThrowIfInvalid(options.Validate());
  CheckImage(image);
  const datasets::BevGrid& g = image.grid;
  const int W = g.width_px, H = g.height_px;
  const double res = g.resolution_m;

  // Heights as a float image; unobserved pixels 0 (below every candidate height).
  cv::Mat height(H, W, CV_32F);
  cv::Mat observed(H, W, CV_8U);
  for (int r = 0; r < H; ++r)
    for (int c = 0; c < W; ++c) {
      const float h = image.height_m[image.Index(c, r)];
      const bool ok = !std::isnan(h);
      height.at<float>(r, c) = ok ? h : 0.0f;
      observed.at<std::uint8_t>(r, c) = ok ? 255 : 0;
    }
  cv::Mat candidate = height > static_cast<float>(options.min_object_height_m);  // 255 / 0

  // Closing of the candidate mask, restricted to unobserved pixels: sampling gaps and dropouts
  // inside a top are filled, the floor seen between boxes is never claimed. Filled pixels take
  // the largest height around them (grey dilation), so a filled gap at a step keeps the step.
  const int close_px = static_cast<int>(std::lround(options.close_radius_m / res));
  if (close_px > 0) {
    const cv::Mat kernel = cv::getStructuringElement(
        cv::MORPH_ELLIPSE, cv::Size(2 * close_px + 1, 2 * close_px + 1));
    cv::Mat closed;
    cv::morphologyEx(candidate, closed, cv::MORPH_CLOSE, kernel);
    cv::Mat fill = closed & ~observed & ~candidate;
    if (cv::countNonZero(fill) > 0) {
      cv::Mat object_height = cv::Mat::zeros(H, W, CV_32F);
      height.copyTo(object_height, candidate);
      cv::Mat dilated;
      cv::dilate(object_height, dilated, kernel);
      dilated.copyTo(height, fill);
      candidate |= fill;
    }
  }

  // Region growing over candidates: 4-neighbours join when their heights differ by at most
  // height_step_m (cv::floodFill in floating-range mode compares each pixel with the neighbour
  // it is reached from). Touching boxes with different tops split at the step; a slanted
  // surface (an arm link below the threshold) stays one region but is not flat.
  // floodFill's mask is 2 pixels larger; non-zero mask pixels are never filled.
  cv::Mat mask(H + 2, W + 2, CV_8U, cv::Scalar(1));
  mask(cv::Rect(1, 1, W, H)).setTo(0, candidate);
  const float step = static_cast<float>(options.height_step_m);
  const int flags = 4 | cv::FLOODFILL_MASK_ONLY | (2 << 8);  // newly filled mask pixels = 2
  const double min_area_px = options.min_area_m2 / (res * res);

  std::vector<BoxDetection> out;
  std::vector<cv::Point> region;
  std::vector<float> heights;
  for (int r = 0; r < H; ++r) {
    for (int c = 0; c < W; ++c) {
      if (mask.at<std::uint8_t>(r + 1, c + 1) != 0) continue;
      cv::Rect bbox;
      cv::floodFill(height, mask, cv::Point(c, r), cv::Scalar(), &bbox, cv::Scalar(step),
                    cv::Scalar(step), flags);
      region.clear();
      heights.clear();
      for (int rr = bbox.y; rr < bbox.y + bbox.height; ++rr)
        for (int cc = bbox.x; cc < bbox.x + bbox.width; ++cc) {
          std::uint8_t& m = mask.at<std::uint8_t>(rr + 1, cc + 1);
          if (m != 2) continue;
          m = 1;
          region.emplace_back(cc, rr);
          heights.push_back(height.at<float>(rr, cc));
        }
      if (static_cast<double>(region.size()) < std::max(min_area_px, 3.0)) continue;

      // Minimum-area rectangle of the pixel centres. The centres lie inside the footprint, up
      // to half a pixel from its edges when they run along the grid, arbitrarily close when
      // they are oblique, so the rectangle of centres is short by delta in [0, 1] px per side
      // length. A fully seen footprint holds one pixel centre per pixel area, so delta is the
      // growth that makes the area equal the region's pixel count N:
      // (w + delta)(h + delta) = N, clamped to [0, 1] (a partly seen top gives 0).
      const cv::RotatedRect rr = cv::minAreaRect(region);
      const double wc = rr.size.width, hc = rr.size.height;
      const double N = static_cast<double>(region.size());
      const double delta = std::clamp(
          0.5 * (-(wc + hc) + std::sqrt((wc + hc) * (wc + hc) - 4.0 * (wc * hc - N))), 0.0, 1.0);
      const double w_px = wc + delta, h_px = hc + delta;
      BoxDetection d;
      d.size_m = Vec2(w_px * res, h_px * res);
      if (std::min(d.size_m.x(), d.size_m.y()) < options.min_side_m) continue;
      // Pixel (col, row) centre -> W; image rows grow to -y, so an image angle a is -a in W.
      d.centre_m = Vec2(g.origin_m.x() + (rr.center.x + 0.5) * res,
                        g.origin_m.y() + (H - rr.center.y - 0.5) * res);
      d.yaw_rad = WrapHalfTurn(-rr.angle * M_PI / 180.0);
      auto mid = heights.begin() + static_cast<std::ptrdiff_t>(heights.size() / 2);
      std::nth_element(heights.begin(), mid, heights.end());
      d.top_height_m = *mid;
      std::size_t on_top = 0;
      for (float h : heights) on_top += std::abs(h - d.top_height_m) <= options.top_tolerance_m;
      d.region_px = region.size();
      d.fill_ratio = std::min(1.0, static_cast<double>(region.size()) / (w_px * h_px));
      d.flatness = static_cast<double>(on_top) / static_cast<double>(region.size());
      d.score = std::clamp(d.fill_ratio * d.flatness, 0.0, 1.0);
      if (d.score < options.min_score) continue;
      if (options.mask == BoxMaskMode::kRectangle) {
        datasets::BoxPlacement b;
        b.size_m = Vec3(d.size_m.x(), d.size_m.y(), d.top_height_m);
        b.center_xy_m = d.centre_m;
        b.yaw_rad = d.yaw_rad;
        d.mask = datasets::RasterizeBoxBev(g, b);
      } else {
        d.mask.assign(GridSize(g), 0);
        for (const cv::Point& p : region) d.mask[image.Index(p.x, p.y)] = 255;
      }
      out.push_back(std::move(d));
    }
  }
  std::stable_sort(out.begin(), out.end(), [](const BoxDetection& a, const BoxDetection& b) {
    if (a.score != b.score) return a.score > b.score;
    return a.region_px > b.region_px;
  });
  return out;
}

std::vector<double> BoxCoverage(const BevHeightImage& image,
                                const std::vector<std::vector<std::uint8_t>>& gt_masks,
                                const std::vector<double>& gt_top_heights_m, double tolerance_m) {
  CheckImage(image);
  if (gt_masks.size() != gt_top_heights_m.size())
    throw InputError("<coverage>", "gt_top_heights_m",
                     std::to_string(gt_top_heights_m.size()) + " heights for " +
                         std::to_string(gt_masks.size()) + " masks");
  CheckMasks(image, gt_masks, "gt_masks");
  if (!FiniteNonNegative(tolerance_m))
    throw InputError("<coverage>", "tolerance_m", "must be finite and >= 0");
  std::vector<double> out;
  out.reserve(gt_masks.size());
  for (std::size_t k = 0; k < gt_masks.size(); ++k) {
    const double top = gt_top_heights_m[k];
    if (!std::isfinite(top))
      throw InputError("<coverage>", "gt_top_heights_m[" + std::to_string(k) + "]",
                       "must be finite");
    std::size_t inside = 0, seen = 0;
    for (std::size_t i = 0; i < gt_masks[k].size(); ++i) {
      if (!gt_masks[k][i]) continue;
      ++inside;
      seen += image.count[i] > 0 && std::abs(image.height_m[i] - top) <= tolerance_m;
    }
    out.push_back(inside ? static_cast<double>(seen) / static_cast<double>(inside) : 0.0);
  }
  return out;
}

void WriteBevPng(const std::string& path, const BevHeightImage& image,
                 const std::vector<BoxDetection>& detections,
                 const std::vector<std::vector<std::uint8_t>>& gt_masks, int scale) {
  if (path.empty()) throw InputError("<bev>", "path", "empty output path");
  CheckImage(image);
  CheckMasks(image, gt_masks, "gt_masks");
  if (scale < 1 || scale > 16) throw InputError("<bev>", "scale", "must be in [1, 16]");
  const datasets::BevGrid& g = image.grid;
  const int W = g.width_px, H = g.height_px;

  // Intensity: unobserved 0, floor (z <= 0) 40, then linear up to 255 at the threshold.
  const double top = image.height_threshold_m > 0 ? image.height_threshold_m : 0.3;
  cv::Mat grey(H, W, CV_8U);
  for (int r = 0; r < H; ++r)
    for (int c = 0; c < W; ++c) {
      const float h = image.height_m[image.Index(c, r)];
      const double v = std::isnan(h) ? 0.0 : 40.0 + 215.0 * std::clamp(h / top, 0.0, 1.0);
      grey.at<std::uint8_t>(r, c) = static_cast<std::uint8_t>(std::lround(v));
    }
  cv::Mat big;
  cv::resize(grey, big, cv::Size(W * scale, H * scale), 0, 0, cv::INTER_NEAREST);
  cv::Mat rgb;
  cv::cvtColor(big, rgb, cv::COLOR_GRAY2BGR);
  const auto to_px = [&](double v) { return static_cast<float>(v * scale); };

  for (const auto& m : gt_masks) {
    cv::Mat mm(H, W, CV_8U, const_cast<std::uint8_t*>(m.data()));
    cv::Mat up;
    cv::resize(mm, up, rgb.size(), 0, 0, cv::INTER_NEAREST);
    std::vector<std::vector<cv::Point>> contours;
    cv::findContours(up, contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_SIMPLE);
    cv::drawContours(rgb, contours, -1, cv::Scalar(40, 40, 230), 1);  // BGR red
  }
  for (const BoxDetection& d : detections) {
    // W -> pixel (col, row) coordinates of the upscaled image (continuous, corners at 0).
    const double cx = (d.centre_m.x() - g.origin_m.x()) / g.resolution_m;
    const double cy = H - (d.centre_m.y() - g.origin_m.y()) / g.resolution_m;
    const cv::RotatedRect rr(cv::Point2f(to_px(cx), to_px(cy)),
                             cv::Size2f(to_px(d.size_m.x() / g.resolution_m),
                                        to_px(d.size_m.y() / g.resolution_m)),
                             static_cast<float>(-d.yaw_rad * 180.0 / M_PI));
    cv::Point2f corners[4];
    rr.points(corners);
    for (int k = 0; k < 4; ++k)
      cv::line(rgb, corners[k], corners[(k + 1) % 4], cv::Scalar(60, 200, 60), 2, cv::LINE_AA);
    std::ostringstream label;
    label.precision(2);
    label << std::fixed << d.score;
    cv::putText(rgb, label.str(), cv::Point(static_cast<int>(rr.center.x) - 14, static_cast<int>(rr.center.y) + 5),
                cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(60, 200, 60), 1, cv::LINE_AA);
  }
  std::vector<unsigned char> bytes;
  if (!cv::imencode(".png", rgb, bytes))
    throw InputError(path, "<png>", "PNG encoding failed");
  datasets::WriteFileAtomically(path, std::string(bytes.begin(), bytes.end()));
}

}  // namespace mirrorcal::pipeline
