#include "mirrorcal/pipeline/occlusion_figure.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "mirrorcal/datasets/file_io.hpp"
#include "mirrorcal/geometry/error.hpp"

namespace mirrorcal::pipeline {

std::string BevFigureOptions::Validate() const {
  if (scale < 1 || scale > 16) return "scale: must be in [1, 16]";
  return "";
}

namespace {

// The height image: 0 where no point below max_height_m fell into the cell, else
// 40 + 215 * (highest such point's z_W) / max_height_m (the floor dark grey).
std::vector<std::uint8_t> HeightImage(const Points3& cloud_W, const datasets::BevGrid& g,
                                         double max_height_m) {
  MIRRORCAL_CHECK(max_height_m > 0.0, "max height must be positive");
  std::vector<float> top(static_cast<std::size_t>(g.width_px) * g.height_px, -1.0f);
  for (Eigen::Index i = 0; i < cloud_W.cols(); ++i) {
    const double x = cloud_W(0, i), y = cloud_W(1, i), z = cloud_W(2, i);
    if (!(z < max_height_m)) continue;  // also drops NaN
    const double fc = (x - g.origin_m.x()) / g.resolution_m;
    const double fr = (y - g.origin_m.y()) / g.resolution_m;
    if (!(fc >= 0.0 && fr >= 0.0 && fc < g.width_px && fr < g.height_px)) continue;
    const std::size_t idx = static_cast<std::size_t>(g.height_px - 1 - static_cast<int>(fr)) *
                                g.width_px + static_cast<std::size_t>(fc);
    top[idx] = std::max(top[idx], static_cast<float>(std::max(0.0, z)));
  }
  std::vector<std::uint8_t> out(top.size(), 0);
  for (std::size_t i = 0; i < top.size(); ++i)
    if (top[i] >= 0.0f)
      out[i] = static_cast<std::uint8_t>(40 + std::lround(215.0 * std::min(1.0, top[i] / max_height_m)));
  return out;
}

// Distinct colours (BGR) for the regions.
const cv::Scalar kRegionColours[] = {{40, 40, 230},  {230, 140, 30}, {40, 200, 40},
                                     {200, 40, 200}, {30, 200, 230}, {230, 230, 40}};
}  // namespace

void WriteOcclusionBevPng(const std::string& path, const Points3& cloud_W,
                          const OcclusionDetection& det, const TiltPlan* plan,
                          const BevFigureOptions& options) {
  ThrowIfInvalid(options.Validate());
  const datasets::BevGrid& g = det.grid;
  const int s = options.scale;
  std::vector<std::uint8_t> height = HeightImage(cloud_W, g, det.height_threshold_m);
  cv::Mat grey(g.height_px, g.width_px, CV_8U, height.data());
  cv::Mat big;
  cv::resize(grey, big, cv::Size(g.width_px * s, g.height_px * s), 0, 0, cv::INTER_NEAREST);
  cv::Mat img;
  cv::cvtColor(big, img, cv::COLOR_GRAY2BGR);

  // Pixel of a W floor point in the scaled image.
  auto to_px = [&](const Vec3& X) {
    return cv::Point(static_cast<int>(std::lround((X.x() - g.origin_m.x()) / g.resolution_m * s)),
                     static_cast<int>(std::lround(
                         (g.height_px - (X.y() - g.origin_m.y()) / g.resolution_m) * s)));
  };
  const int n_colours = static_cast<int>(sizeof(kRegionColours) / sizeof(kRegionColours[0]));
  for (std::size_t k = 0; k < det.regions.size(); ++k) {
    const OcclusionRegion& r = det.regions[k];
    const cv::Scalar colour = kRegionColours[k % n_colours];
    std::vector<std::uint8_t> mask = r.shadow_mask;
    cv::Mat m(g.height_px, g.width_px, CV_8U, mask.data());
    cv::Mat mb;
    cv::resize(m, mb, img.size(), 0, 0, cv::INTER_NEAREST);
    cv::Mat tint(img.size(), img.type(), colour);
    cv::Mat blended;
    cv::addWeighted(img, 0.55, tint, 0.45, 0.0, blended);
    blended.copyTo(img, mb);
    std::vector<std::vector<cv::Point>> contours;
    cv::findContours(mb, contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_SIMPLE);
    cv::drawContours(img, contours, -1, colour, 2);
  }
  for (std::size_t k = 0; k < det.regions.size(); ++k) {
    const cv::Point p = to_px(det.regions[k].target_W);
    const cv::Scalar colour = kRegionColours[k % n_colours];
    cv::drawMarker(img, p, cv::Scalar(255, 255, 255), cv::MARKER_CROSS, 8 * s, 3);
    cv::drawMarker(img, p, colour, cv::MARKER_CROSS, 8 * s, 1);
    char label[96];
    std::snprintf(label, sizeof(label), "T%zu", k);
    if (plan && k < plan->targets.size()) {
      const TargetPlan& t = plan->targets[k];
      if (t.reachable && t.scan >= 0)
        std::snprintf(label, sizeof(label), "T%zu: mirror %d, tilt %.2f deg", k,
                      plan->scans[t.scan].mirror_index, plan->scans[t.scan].tilt_cmd_rad * kRadToDeg);
      else
        std::snprintf(label, sizeof(label), "T%zu: unreachable", k);
    }
    int baseline = 0;
    const cv::Size text = cv::getTextSize(label, cv::FONT_HERSHEY_SIMPLEX, 0.5, 3, &baseline);
    cv::Point at(p.x + 5 * s, p.y - 3 * s);
    if (at.x + text.width > img.cols - 4) at.x = std::max(4, p.x - 5 * s - text.width);
    at.y = std::max(at.y, text.height + 4);
    cv::putText(img, label, at, cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(0, 0, 0), 3, cv::LINE_AA);
    cv::putText(img, label, at, cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(255, 255, 255), 1,
                cv::LINE_AA);
  }
  char legend[160];
  std::snprintf(legend, sizeof(legend),
                "height below %.2f m (grey; black = no data), shadows tinted, x = targets; "
                "W x right, y up",
                det.height_threshold_m);
  cv::putText(img, legend, cv::Point(6, img.rows - 8), cv::FONT_HERSHEY_SIMPLEX, 0.45,
              cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
  // Encoded in memory and written atomically, as every file mirrorcal writes.
  std::vector<unsigned char> png;
  bool ok = false;
  try {
    ok = cv::imencode(".png", img, png);
  } catch (const cv::Exception& e) {
    throw InputError(path, "<file>", std::string("cannot encode the PNG: ") + e.what());
  }
  if (!ok) throw InputError(path, "<file>", "cannot encode the PNG");
  datasets::WriteFileAtomically(path, std::string(png.begin(), png.end()));
}

}  // namespace mirrorcal::pipeline
