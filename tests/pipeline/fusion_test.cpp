// FuseToWorld: with the true mirror and radius the unreflected floor points land on the floor
// of W within the range noise; with a displaced nominal mirror they do not.
#include "mirrorcal/pipeline/fusion.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>

#include "mirrorcal/datasets/capture_io.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/datasets/simulated_calibration.hpp"

namespace mirrorcal::pipeline {
namespace {


struct FloorStats {
  std::size_t n = 0;
  double mean_abs = 0.0;
  double max_abs = 0.0;
};

// |z_W| of the fused via-mirror points whose truth label is the floor.
FloorStats ViaMirrorFloor(const FusedCloud& f, const datasets::Capture& cap) {
  FloorStats s;
  for (Eigen::Index i = 0; i < f.points.cols(); ++i) {
    if (f.source[i] != PointSource::kViaMirror) continue;
    const auto& truth = cap.truth[f.scan_index[i]];
    if (truth.label[f.point_index[i]] != 0) continue;
    const double z = std::abs(f.points(2, i));
    ++s.n;
    s.mean_abs += z;
    s.max_abs = std::max(s.max_abs, z);
  }
  if (s.n) s.mean_abs /= static_cast<double>(s.n);
  return s;
}

class FusionTest : public ::testing::Test {
 protected:
  void SetUp() override {
    datasets::MirrorDisplacement d;
    d.rot_horizontal_rad = 1.0 * kDegToRad;
    d.rot_vertical_rad = -0.5 * kDegToRad;
    d.translation_m = Vec3(0.01, 0.0, -0.005);
    datasets::RenderOptions ro;
    ro.decimation = 4;
    sim_ = datasets::SimulateCalibration(datasets::DefaultCell(), d, {}, 3, ro);
  }
  datasets::SimulatedCalibration sim_;
};

TEST_F(FusionTest, TrueMirrorPutsVirtualFloorPointsOnTheFloor) {
  const FusedCloud f = FuseToWorld(sim_.cell, sim_.capture, sim_.true_plane, sim_.true_radius_m);
  ASSERT_EQ(f.source.size(), static_cast<std::size_t>(f.points.cols()));
  EXPECT_GT(f.counts[static_cast<int>(PointSource::kDirect)], 10000u);
  EXPECT_GT(f.counts[static_cast<int>(PointSource::kViaMirror)], 5000u);
  EXPECT_GT(f.counts[static_cast<int>(PointSource::kDirectInTilted)], 1000u);
  // The classifier agrees with the simulator's truth except in a band at the mirror's edges
  // (the true mirror is displaced from the nominal rectangle).
  std::size_t agree = 0, tilted = 0;
  for (Eigen::Index i = 0; i < f.points.cols(); ++i) {
    if (f.source[i] == PointSource::kDirect) continue;
    ++tilted;
    const bool via = sim_.capture.truth[f.scan_index[i]].via_mirror[f.point_index[i]] != 0;
    agree += via == (f.source[i] == PointSource::kViaMirror) ? 1 : 0;
  }
  EXPECT_GT(static_cast<double>(agree) / tilted, 0.98);

  const FloorStats s = ViaMirrorFloor(f, sim_.capture);
  ASSERT_GT(s.n, 1000u);
  // Range noise: sigma = 1 mm (L / 2 m)^2 with L ~ 2.5-3.6 m through the mirror, i.e. 1.6-3.2
  // mm along the ray; the floor's z absorbs most of it.
  EXPECT_LT(s.mean_abs, 3e-3);
  EXPECT_LT(s.max_abs, 2.5e-2);

  // Direct floor points too.
  double direct_mean = 0.0;
  std::size_t nd = 0;
  for (Eigen::Index i = 0; i < f.points.cols(); ++i)
    if (f.source[i] == PointSource::kDirect &&
        sim_.capture.truth[f.scan_index[i]].label[f.point_index[i]] == 0) {
      direct_mean += std::abs(f.points(2, i));
      ++nd;
    }
  EXPECT_LT(direct_mean / nd, 2e-3);
}

// A second-surface mirror (4 mm glass, noise-free): with the cell's nominal glass equal to the
// truth the fusion corrects every return through the glass (geometry::CorrectSecondSurface) and
// the via-mirror floor lands on z_W = 0 to rounding; without it, millimetres off.
TEST(FusionGlass, NominalGlassPutsVirtualFloorPointsOnTheFloor) {
  datasets::CellConfig cell = datasets::DefaultCell();
  cell.sensor.sigma_2m_m = 0.0;
  cell.simulation.mirror_glass = {0.004, 1.5, 1.53, std::nullopt};
  cell.mirrors[0].glass = geometry::MirrorGlass{0.004, 1.5, 1.53, std::nullopt};
  datasets::MirrorDisplacement d;
  d.rot_horizontal_rad = 1.0 * kDegToRad;
  d.translation_m = Vec3(0.01, 0.0, -0.005);
  datasets::RenderOptions ro;
  ro.decimation = 4;
  const datasets::SimulatedCalibration sim = datasets::SimulateCalibration(cell, d, {}, 3, ro);
  auto floor = [&](const datasets::CellConfig& c) {
    const FusedCloud f = FuseToWorld(c, sim.capture, sim.true_plane, sim.true_radius_m);
    FloorStats s;
    for (Eigen::Index i = 0; i < f.points.cols(); ++i) {
      const auto& truth = sim.capture.truth[f.scan_index[i]];
      if (f.source[i] != PointSource::kViaMirror || !truth.via_mirror[f.point_index[i]] ||
          truth.label[f.point_index[i]] != 0)
        continue;
      ++s.n;
      s.mean_abs += std::abs(f.points(2, i));
      s.max_abs = std::max(s.max_abs, std::abs(f.points(2, i)));
    }
    if (s.n) s.mean_abs /= static_cast<double>(s.n);
    return s;
  };
  const FloorStats with = floor(sim.cell);
  ASSERT_GT(with.n, 1000u);
  EXPECT_LT(with.max_abs, 1e-9);
  datasets::CellConfig unknown = sim.cell;
  unknown.mirrors[0].glass.reset();
  const FloorStats without = floor(unknown);
  EXPECT_EQ(without.n, with.n);
  EXPECT_GT(without.mean_abs, 1e-3) << without.mean_abs;
}

TEST_F(FusionTest, NominalMirrorMisplacesVirtualFloorPoints) {
  const geometry::Plane nominal = datasets::NominalMirror(sim_.cell, 0).plane().Canonical();
  const FusedCloud f = FuseToWorld(sim_.cell, sim_.capture, nominal, sim_.true_radius_m);
  const FloorStats s = ViaMirrorFloor(f, sim_.capture);
  ASSERT_GT(s.n, 1000u);
  EXPECT_GT(s.mean_abs, 1e-2);  // a 1 deg mirror tilt moves the floor by centimetres
}

TEST_F(FusionTest, WrongRadiusMisplacesVirtualFloorPoints) {
  const FusedCloud f = FuseToWorld(sim_.cell, sim_.capture, sim_.true_plane, 0.0);
  EXPECT_GT(ViaMirrorFloor(f, sim_.capture).mean_abs, 5e-3);
}

TEST_F(FusionTest, PlyIsWrittenWithEveryPoint) {
  const FusedCloud f = FuseToWorld(sim_.cell, sim_.capture, sim_.true_plane, sim_.true_radius_m);
  const std::filesystem::path dir = std::filesystem::path(MIRRORCAL_TEST_TMP_DIR) / "fusion_test";
  std::filesystem::create_directories(dir);
  const std::string path = (dir / "fused.ply").string();
  WriteFusedPly(path, f);
  int w = 0, h = 0;
  const Points3 back = datasets::ReadCloud(path, &w, &h);
  EXPECT_EQ(back.cols(), f.points.cols());
  EXPECT_LT((back - f.points).cwiseAbs().maxCoeff(), 1e-4);  // float32 in the file
}

TEST(FusionInputTest, BadRadiusIsRejected) {
  const datasets::CellConfig cell = datasets::DefaultCell();
  datasets::Capture cap;
  EXPECT_THROW(FuseToWorld(cell, cap, geometry::Plane{Vec3::UnitX(), 1.2}, -0.1), InputError);
  EXPECT_THROW(FuseToWorld(cell, cap, geometry::Plane{Vec3::UnitX(), 1.2}, NAN), InputError);
  EXPECT_THROW(FuseToWorld(cell, cap, geometry::Plane{Vec3(2.0, 0.0, 0.0), 1.2}, 0.06), InputError);
}

TEST(FusionInputTest, UnknownSensorScansAreSkipped) {
  const datasets::CellConfig cell = datasets::DefaultCell();
  datasets::Capture cap;
  datasets::Scan s;
  s.sensor_id = "someone_else";
  s.width = 1;
  s.height = 1;
  s.points = Points3::Zero(3, 1);
  cap.scans.push_back(s);
  const FusedCloud f = FuseToWorld(cell, cap, geometry::Plane{Vec3::UnitX(), 1.2}, 0.06);
  EXPECT_EQ(f.points.cols(), 0);
  EXPECT_EQ(f.skipped_scans, 1);
}

}  // namespace
}  // namespace mirrorcal::pipeline
