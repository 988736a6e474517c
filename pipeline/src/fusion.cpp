#include "mirrorcal/pipeline/fusion.hpp"

#include <cctype>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <sstream>

#include "mirrorcal/datasets/capture_io.hpp"
#include "mirrorcal/datasets/file_io.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/glass.hpp"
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

const char* FusionFrameName(FusionFrame frame) {
  return frame == FusionFrame::kBase ? "base" : "world";
}

FusionFrame ParseFusionFrame(const std::string& text, const std::string& field) {
  if (text == "base") return FusionFrame::kBase;
  if (text == "world") return FusionFrame::kWorld;
  throw InputError("<cli>", field, "'" + text + "' is not a frame (base or world)");
}

std::string FusionOptions::Validate() const {
  if (frame != FusionFrame::kBase && frame != FusionFrame::kWorld) return "frame: unknown frame";
  if (mirror_index < 0) return "mirror_index: must be >= 0";
  if (!std::isfinite(encoder_zero_offset_rad)) return "encoder_zero_offset_rad: must be finite";
  return "";
}

FusedCloud FuseToWorld(const datasets::CellConfig& cell, const datasets::Capture& capture,
                       const geometry::Plane& mirror, double tilt_radius_m) {
  return FuseCapture(cell, capture, mirror, tilt_radius_m, FusionOptions{});
}

FusedCloud FuseCapture(const datasets::CellConfig& cell, const datasets::Capture& capture,
                       const geometry::Plane& mirror, double tilt_radius_m,
                       const FusionOptions& options) {
  ThrowIfInvalid(options.Validate());
  if (cell.mirrors.empty()) throw InputError("<cell>", "mirrors", "the cell has no mirror");
  if (options.mirror_index >= static_cast<int>(cell.mirrors.size()))
    throw InputError("<cell>", "mirrors",
                     "the cell has " + std::to_string(cell.mirrors.size()) +
                         " mirror(s); mirror index " + std::to_string(options.mirror_index) +
                         " does not exist");
  if (!std::isfinite(tilt_radius_m) || tilt_radius_m < 0.0)
    throw InputError("<options>", "tilt_radius_m", "must be finite and >= 0");
  if (!mirror.n.allFinite() || !std::isfinite(mirror.d) || std::abs(mirror.n.norm() - 1.0) > 1e-6)
    throw InputError("<options>", "mirror", "must be a finite plane with a unit normal");

  const Mat4 T_out_base =
      options.frame == FusionFrame::kWorld ? cell.T_world_base() : Mat4::Identity();
  const Mat4 H_m = geometry::ReflectionMatrix(mirror);
  const geometry::MirrorRectangle rect = datasets::NominalMirror(cell, options.mirror_index);
  // A second-surface mirror (the cell's mirrors[i].glass): `mirror` is the glass's front face and
  // a return through it is corrected before H_m (geometry::SecondSurfaceOffset).
  const geometry::MirrorGlass glass =
      cell.mirrors[options.mirror_index].glass.value_or(geometry::MirrorGlass{});

  FusedCloud out;
  out.frame = options.frame;
  out.mirror_index = options.mirror_index;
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
      const Mat4 T_base_tilted =
          geometry::TiltTransform(scan.tilt_rad + options.encoder_zero_offset_rad, tilt_radius_m);
      const Mat4 T_direct = T_out_base * T_base_tilted;
      const bool tilted = std::abs(scan.tilt_rad) > 1e-12;
      const Mat4 T_virtual = T_out_base * H_m * T_base_tilted;
      const geometry::RayClassifier via_mirror(rect, T_base_tilted.topRightCorner<3, 1>());
      const Vec3 n_tilted = T_base_tilted.topLeftCorner<3, 3>().transpose() * mirror.n;
      for (Eigen::Index i = 0; i < scan.points.cols(); ++i) {
        const Vec3 p = scan.points.col(i);
        if (!p.allFinite()) continue;
        if (!tilted) {
          push(Apply(T_direct, p), PointSource::kDirect, scan_id, i);
          continue;
        }
        if (via_mirror(Apply(T_base_tilted, p)) == geometry::RayPath::kViaMirror)
          push(Apply(T_virtual, geometry::CorrectSecondSurface(Vec3::Zero(), p, n_tilted, glass)),
               PointSource::kViaMirror, scan_id, i);
        else
          push(Apply(T_direct, p), PointSource::kDirectInTilted, scan_id, i);
      }
    } else if (cell.second_sensor && scan.sensor_id == cell.second_sensor->sensor.id) {
      const Mat4 T = T_out_base * cell.second_sensor->T_base_sensor;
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

namespace {

// Display colour of each PointSource (WriteFusedPly's documentation lists them).
constexpr std::uint8_t kColours[4][3] = {
    {70, 130, 180}, {230, 110, 20}, {60, 180, 75}, {200, 60, 200}};

template <typename T>
void Append(std::string* out, T v) {
  char buf[sizeof(T)];
  std::memcpy(buf, &v, sizeof(T));
  out->append(buf, sizeof(T));
}

}  // namespace

void WriteFusedCloud(const std::string& path, const FusedCloud& cloud) {
  const auto n = static_cast<std::size_t>(cloud.points.cols());
  MIRRORCAL_CHECK(cloud.source.size() == n && cloud.scan_index.size() == n,
                  "FusedCloud: source/scan_index are not index-aligned with points");
  std::string ext = std::filesystem::path(path).extension().string();
  for (char& c : ext) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  const bool ply = ext == ".ply";
  if (!ply && ext != ".pcd")
    throw InputError(path, "<file>", "unknown cloud extension '" + ext + "' (use .ply or .pcd)");
  std::ostringstream comment;
  comment << "mirrorcal applied calibration, frame " << FusionFrameName(cloud.frame)
          << " (m), mirror " << cloud.mirror_index << ":";
  for (int s = 0; s < 4; ++s)
    comment << " " << PointSourceName(static_cast<PointSource>(s)) << "=" << cloud.counts[s];
  std::ostringstream h;
  if (ply) {
    h << "ply\nformat binary_little_endian 1.0\ncomment " << comment.str()
      << "\ncomment source: 0 direct, 1 via_mirror (unreflected), 2 direct_in_tilted, "
         "3 second_sensor; mirror: index or -1; scan: index in the capture\n"
      << "element vertex " << n << "\nproperty float x\nproperty float y\nproperty float z\n"
      << "property uchar red\nproperty uchar green\nproperty uchar blue\n"
      << "property uchar source\nproperty short mirror\nproperty int scan\nend_header\n";
  } else {
    h << "# .PCD v0.7 - Point Cloud Data file format (written by mirrorcal)\n# " << comment.str()
      << "\nVERSION 0.7\nFIELDS x y z rgb source mirror scan\nSIZE 4 4 4 4 1 2 4\n"
      << "TYPE F F F F U I I\nCOUNT 1 1 1 1 1 1 1\nWIDTH " << n
      << "\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS " << n << "\nDATA binary\n";
  }
  std::string bytes = h.str();
  bytes.reserve(bytes.size() + n * 22);  // 3 x 4 + 3 (or 4) + 1 + 2 + 4 bytes
  for (std::size_t i = 0; i < n; ++i) {
    const auto j = static_cast<Eigen::Index>(i);
    for (int k = 0; k < 3; ++k) Append(&bytes, static_cast<float>(cloud.points(k, j)));
    const int src = static_cast<int>(cloud.source[i]);
    const std::uint8_t* c = kColours[src];
    if (ply) {
      for (int k = 0; k < 3; ++k) Append(&bytes, c[k]);
    } else {  // PCL's packed rgb: the bits of 0x00RRGGBB stored as a float
      const std::uint32_t rgb = (std::uint32_t{c[0]} << 16) | (std::uint32_t{c[1]} << 8) | c[2];
      float f;
      std::memcpy(&f, &rgb, sizeof(f));
      Append(&bytes, f);
    }
    Append(&bytes, static_cast<std::uint8_t>(src));
    Append(&bytes, static_cast<std::int16_t>(
                       cloud.source[i] == PointSource::kViaMirror ? cloud.mirror_index : -1));
    Append(&bytes, static_cast<std::int32_t>(cloud.scan_index[i]));
  }
  datasets::WriteFileAtomically(path, bytes);
}

void WriteFusedPly(const std::string& path, const FusedCloud& cloud) {
  MIRRORCAL_CHECK(cloud.source.size() == static_cast<std::size_t>(cloud.points.cols()),
                  "FusedCloud: source is not index-aligned with points");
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
