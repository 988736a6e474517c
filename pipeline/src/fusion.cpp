#include "mirrorcal/pipeline/fusion.hpp"

#include <cmath>
#include <sstream>

#include "mirrorcal/datasets/capture_io.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/tilt.hpp"

namespace mirrorcal::pipeline {

const char* PointSourceName(PointSource source) {
  switch (source) {
    case PointSource::kDirect:
      return "direct";
    case PointSource::kViaMirror:
      return "via_mirror";
    case PointSource::kDirectInTilted:
      return "direct_in_tilted";
    case PointSource::kSecondSensor:
      return "second_sensor";
  }
  return "unknown";
}

FusedCloud FuseToWorld(const datasets::CellConfig& cell, const datasets::Capture& capture,
                       const geometry::Plane& mirror, double tilt_radius_m) {
  if (cell.mirrors.empty()) throw InputError("<cell>", "mirrors", "the cell has no mirror");
  if (!std::isfinite(tilt_radius_m) || tilt_radius_m < 0.0)
    throw InputError("<options>", "tilt_radius_m", "must be finite and >= 0");
  if (!mirror.n.allFinite() || !std::isfinite(mirror.d) || std::abs(mirror.n.norm() - 1.0) > 1e-6)
    throw InputError("<options>", "mirror", "must be a finite plane with a unit normal");

  const Mat4 T_world_base = cell.T_world_base();
  const Mat4 H_m = geometry::ReflectionMatrix(mirror);
  const geometry::MirrorRectangle rect = datasets::NominalMirror(cell, 0);

  FusedCloud out;
  std::size_t total = 0;
  for (const datasets::Scan& s : capture.scans) total += static_cast<std::size_t>(s.points.cols());
  out.points.resize(3, static_cast<Eigen::Index>(total));
  out.source.reserve(total);
  out.scan_index.reserve(total);
  out.point_index.reserve(total);
  Eigen::Index n = 0;
  auto push = [&](const Vec3& X, PointSource src, int scan, Eigen::Index i) {
    out.points.col(n++) = X;
    out.source.push_back(src);
    out.scan_index.push_back(scan);
    out.point_index.push_back(static_cast<int>(i));
    ++out.counts[static_cast<int>(src)];
  };

  for (std::size_t k = 0; k < capture.scans.size(); ++k) {
    const datasets::Scan& scan = capture.scans[k];
    const int scan_id = static_cast<int>(k);
    if (scan.sensor_id == cell.sensor.id) {
      const Mat4 T_base_tilted = geometry::TiltTransform(scan.tilt_rad, tilt_radius_m);
      const Mat4 T_direct = T_world_base * T_base_tilted;
      const bool tilted = std::abs(scan.tilt_rad) > 1e-12;
      const Mat4 T_virtual = T_world_base * H_m * T_base_tilted;
      const geometry::RayClassifier via_mirror(rect, T_base_tilted.topRightCorner<3, 1>());
      for (Eigen::Index i = 0; i < scan.points.cols(); ++i) {
        const Vec3 p = scan.points.col(i);
        if (!p.allFinite()) continue;
        if (!tilted) {
          push(Apply(T_direct, p), PointSource::kDirect, scan_id, i);
          continue;
        }
        if (via_mirror(Apply(T_base_tilted, p)) == geometry::RayPath::kViaMirror)
          push(Apply(T_virtual, p), PointSource::kViaMirror, scan_id, i);
        else
          push(Apply(T_direct, p), PointSource::kDirectInTilted, scan_id, i);
      }
    } else if (cell.second_sensor && scan.sensor_id == cell.second_sensor->sensor.id) {
      const Mat4 T = T_world_base * cell.second_sensor->T_base_sensor;
      for (Eigen::Index i = 0; i < scan.points.cols(); ++i) {
        const Vec3 p = scan.points.col(i);
        if (p.allFinite()) push(Apply(T, p), PointSource::kSecondSensor, scan_id, i);
      }
    } else {
      ++out.skipped_scans;
      Log(LogLevel::kWarning, "FuseToWorld: skipping scan " + std::to_string(k) +
                                  " of unknown sensor '" + scan.sensor_id + "'");
    }
  }
  out.points.conservativeResize(3, n);
  return out;
}

void WriteFusedPly(const std::string& path, const FusedCloud& cloud) {
  MIRRORCAL_CHECK(cloud.source.size() == static_cast<std::size_t>(cloud.points.cols()),
                  "FusedCloud: source is not index-aligned with points");
  static const std::uint8_t kColours[4][3] = {
      {70, 130, 180}, {230, 110, 20}, {60, 180, 75}, {200, 60, 200}};
  Eigen::Matrix<std::uint8_t, 3, Eigen::Dynamic> colours(3, cloud.points.cols());
  for (Eigen::Index i = 0; i < cloud.points.cols(); ++i) {
    const auto* c = kColours[static_cast<int>(cloud.source[i])];
    colours.col(i) << c[0], c[1], c[2];
  }
  std::ostringstream comment;
  comment << "mirrorcal fused cloud, frame W (m):";
  for (int s = 0; s < 4; ++s)
    comment << " " << PointSourceName(static_cast<PointSource>(s)) << "=" << cloud.counts[s];
  datasets::WritePlyColored(path, cloud.points, colours, comment.str());
}

}  // namespace mirrorcal::pipeline
