// BEV box detection on the evaluation set, per sensing strategy (an app, not Google Benchmark):
// the figures of docs/occlusion.md, "BEV box detection".
//
// Generates an evaluation set (datasets::GenerateEvalSet on the default cell) into --out, fuses
// every frame into W with the cell's nominal mirror (the eval set has no mirror displacement:
// checked), and for each of the paper's four strategies builds the BEV height image
// (robot removed by the height threshold, robot base excluded), detects the boxes and scores
// them against the ground-truth footprints:
//   - recall at IoU 0.5 and 0.75 (greedy one-to-one matching in score order), mean IoU of the
//     boxes matched at 0.5, false positives per frame;
//   - target coverage (BoxCoverage) of every box and of the boxes the arm occludes in the direct
//     view (EvalFrame::occluded_boxes), and relative to the two-sensor result.
// Strategies (PointSource sets): direct only {direct}; reflection only {via_mirror,
// direct_in_tilted} (the tilted scan alone); direct + reflection {direct, via_mirror,
// direct_in_tilted}; two sensors {direct, second_sensor}.
//
// Usage: bev_detection --out DIR [--scenes N] [--frames N] [--decimation N] [--png N]
//                      [--min-hidden F] [--rectangle-masks] [--verbose]
//   (defaults 2 scenes x 10 frames, full resolution; DIR is replaced when it holds an eval set;
//   --png N writes the BEV pictures of the first N frames of each scene, every strategy, into
//   DIR/bev_png; --min-hidden sets EvalSetOptions::min_hidden_fraction (default 0.1), the share
//   of a box the arm must hide in every frame; --rectangle-masks scores the fitted rectangles
//   (BoxMaskMode::kRectangle) instead of the segmented regions (the default); --verbose prints every matched box: IoU, size against the truth, centre error).

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include "mirrorcal/datasets/capture_io.hpp"
#include "mirrorcal/datasets/eval_set.hpp"
#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/pipeline/bev.hpp"
#include "mirrorcal/pipeline/fusion.hpp"

namespace {

using namespace mirrorcal;
using pipeline::PointSource;

struct Strategy {
  const char* name;
  std::vector<PointSource> sources;
};

const std::vector<Strategy>& Strategies() {
  static const std::vector<Strategy> s = {
      {"direct only", {PointSource::kDirect}},
      {"reflection only", {PointSource::kViaMirror, PointSource::kDirectInTilted}},
      {"direct + reflection",
       {PointSource::kDirect, PointSource::kViaMirror, PointSource::kDirectInTilted}},
      {"two sensors", {PointSource::kDirect, PointSource::kSecondSensor}},
  };
  return s;
}

double Iou(const std::vector<std::uint8_t>& a, const std::vector<std::uint8_t>& b) {
  std::size_t inter = 0, uni = 0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    inter += a[i] && b[i];
    uni += a[i] || b[i];
  }
  return uni ? static_cast<double>(inter) / static_cast<double>(uni) : 0.0;
}

struct Tally {
  std::size_t gt = 0, tp50 = 0, tp75 = 0, fp50 = 0, frames = 0;
  double iou_sum = 0;  // over the matches at 0.5
  double cov_sum = 0;
  std::size_t cov_n = 0;
  double occ_cov_sum = 0;
  std::size_t occ_n = 0;
  std::size_t occ_gt = 0, occ_tp50 = 0;
  double occ_hidden_sum = 0, occ_hidden_max = 0;  // hidden fraction of the occluded boxes
  std::size_t heavy_gt = 0, heavy_tp50 = 0;  // boxes at least half hidden
  double heavy_cov_sum = 0;
};

// Greedy matching in score order (detections are sorted): each detection takes the unmatched
// truth of highest IoU if it reaches `thr`.
std::vector<int> Match(const std::vector<pipeline::BoxDetection>& dets,
                       const std::vector<std::vector<std::uint8_t>>& gt, double thr,
                       std::vector<double>* ious) {
  std::vector<int> truth_of(dets.size(), -1);
  std::vector<bool> taken(gt.size(), false);
  if (ious) ious->assign(dets.size(), 0.0);
  for (std::size_t d = 0; d < dets.size(); ++d) {
    int best = -1;
    double best_iou = thr;
    for (std::size_t g = 0; g < gt.size(); ++g) {
      if (taken[g]) continue;
      const double iou = Iou(dets[d].mask, gt[g]);
      if (iou >= best_iou) best = static_cast<int>(g), best_iou = iou;
    }
    if (best >= 0) {
      taken[static_cast<std::size_t>(best)] = true;
      truth_of[d] = best;
      if (ious) (*ious)[d] = best_iou;
    }
  }
  return truth_of;
}

}  // namespace

int main(int argc, char** argv) {
  std::string out;
  datasets::EvalSetOptions eo;
  eo.scenes = 2;
  eo.frames = 10;
  eo.overwrite = true;
  int png_frames = 0;
  bool verbose = false;
  bool rectangle_masks = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "bev_detection: %s needs a value\n", a.c_str());
        std::exit(2);
      }
      return argv[++i];
    };
    if (a == "--out") out = next();
    else if (a == "--scenes") eo.scenes = std::atoi(next().c_str());
    else if (a == "--frames") eo.frames = std::atoi(next().c_str());
    else if (a == "--decimation") eo.decimation = std::atoi(next().c_str());
    else if (a == "--png") png_frames = std::atoi(next().c_str());
    else if (a == "--verbose") verbose = true;
    else if (a == "--rectangle-masks") rectangle_masks = true;
    else if (a == "--min-hidden") eo.min_hidden_fraction = std::atof(next().c_str());
    else {
      std::fprintf(stderr, "usage: bev_detection --out DIR [--scenes N] [--frames N] [--decimation N] [--png N] [--min-hidden F] [--rectangle-masks] [--verbose]\n");
      return 2;
    }
  }
  if (out.empty()) {
    std::fprintf(stderr, "bev_detection: --out DIR is required\n");
    return 2;
  }
  try {
    const auto t0 = std::chrono::steady_clock::now();
    const datasets::EvalSetSummary set = datasets::GenerateEvalSet(datasets::DefaultCell(), out, eo);
    const double gen_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::printf("eval set: %d scenes x %d frames, decimation %d, seed %llu, BEV %d x %d px at %.1f mm "
                "(generated in %.0f s)\n",
                eo.scenes, eo.frames, eo.decimation, static_cast<unsigned long long>(eo.seed),
                set.grid.width_px, set.grid.height_px, 1e3 * set.grid.resolution_m, gen_s);
    pipeline::BoxDetectorOptions detector = pipeline::BoxDetectorOptionsForCell(set.scenes.front().cell);
    if (rectangle_masks) detector.mask = pipeline::BoxMaskMode::kRectangle;
    std::printf("detector: height %.3f to %.3f m, closing %.3f m, step %.3f m, min area %.4f m^2, min side "
                "%.3f m, top tolerance %.3f m, min score %.2f, %s masks\n",
                detector.min_object_height_m, detector.max_object_height_m, detector.close_radius_m, detector.height_step_m,
                detector.min_area_m2, detector.min_side_m, detector.top_tolerance_m, detector.min_score,
                rectangle_masks ? "rectangle" : "region");
    const std::filesystem::path png_dir = std::filesystem::path(out) / "bev_png";
    if (png_frames > 0) std::filesystem::create_directories(png_dir);

    std::vector<Tally> tally(Strategies().size());
    double detect_s = 0;
    std::size_t detect_n = 0;
    for (const datasets::EvalScene& sc : set.scenes) {
      for (const auto& m : sc.cell.mirrors) {
        const auto& d = m.displacement;
        if (d.rot_horizontal_rad != 0 || d.rot_vertical_rad != 0 || !d.translation_m.isZero())
          throw InputError(sc.dir + "/cell.yaml", "mirrors.displacement",
                           "the eval set is expected to have no mirror displacement");
      }
      const pipeline::BevOptions bev = pipeline::BevOptionsForCell(sc.cell);
      std::vector<std::vector<std::uint8_t>> gt;
      std::vector<double> tops;
      for (const auto& b : sc.boxes) {
        gt.push_back(datasets::RasterizeBoxBev(set.grid, b));
        tops.push_back(b.size_m.z());
      }
      const geometry::Plane mirror = datasets::NominalMirror(sc.cell, 0).plane().Canonical();
      for (std::size_t fi = 0; fi < sc.frames.size(); ++fi) {
        const datasets::EvalFrame& fr = sc.frames[fi];
        const datasets::Capture cap = datasets::LoadCapture((std::filesystem::path(out) / fr.dir).string());
        const pipeline::FusedCloud fused = pipeline::FuseToWorld(sc.cell, cap, mirror, sc.cell.tilt.r_m);
        std::vector<bool> occluded(sc.boxes.size(), false);
        for (int b : fr.occluded_boxes) occluded[static_cast<std::size_t>(b)] = true;
        for (std::size_t s = 0; s < Strategies().size(); ++s) {
          const auto t1 = std::chrono::steady_clock::now();
          const pipeline::BevHeightImage img =
              pipeline::MakeBevHeightImage(fused, set.grid, bev, Strategies()[s].sources);
          const auto dets = pipeline::DetectBoxes(img, detector);
          detect_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - t1).count();
          ++detect_n;
          Tally& t = tally[s];
          ++t.frames;
          t.gt += gt.size();
          std::vector<double> ious;
          const auto m50 = Match(dets, gt, 0.5, &ious);
          std::vector<bool> found(gt.size(), false);
          for (std::size_t d = 0; d < dets.size(); ++d) {
            if (m50[d] < 0) {
              ++t.fp50;
              continue;
            }
            ++t.tp50;
            t.iou_sum += ious[d];
            if (verbose) {  // one line per matched box
              const auto& b = sc.boxes[static_cast<std::size_t>(m50[d])];
              std::printf("%s f%zu s%zu box%d iou %.3f size %.3f %.3f (true %.3f %.3f) dc %.4f %.4f fill %.2f flat %.2f\n", sc.dir.c_str(), fi, s, m50[d], ious[d], dets[d].size_m.x(), dets[d].size_m.y(), b.size_m.x(), b.size_m.y(), dets[d].centre_m.x()-b.center_xy_m.x(), dets[d].centre_m.y()-b.center_xy_m.y(), dets[d].fill_ratio, dets[d].flatness);
            }
            found[static_cast<std::size_t>(m50[d])] = true;
          }
          for (int m : Match(dets, gt, 0.75, nullptr)) t.tp75 += m >= 0;
          const auto cov = pipeline::BoxCoverage(img, gt, tops);
          for (std::size_t b = 0; b < cov.size(); ++b) {
            t.cov_sum += cov[b];
            ++t.cov_n;
            if (occluded[b]) {
              t.occ_cov_sum += cov[b];
              ++t.occ_n;
              ++t.occ_gt;
              t.occ_tp50 += found[b];
              t.occ_hidden_sum += fr.hidden_fraction[b];
              t.occ_hidden_max = std::max(t.occ_hidden_max, fr.hidden_fraction[b]);
            }
            if (fr.hidden_fraction[b] >= 0.5) {
              ++t.heavy_gt;
              t.heavy_tp50 += found[b];
              t.heavy_cov_sum += cov[b];
            }
          }
          if (static_cast<int>(fi) < png_frames) {
            std::string name = Strategies()[s].name;
            for (char& c : name)
              if (c == ' ' || c == '+') c = '_';
            const std::string file = sc.dir + "_frame_" + std::to_string(fi) + "_" + name + ".png";
            pipeline::WriteBevPng((png_dir / file).string(), img, dets, gt);
          }
        }
      }
    }
    std::printf("\n%-20s %8s %8s %9s %8s %9s %9s %9s %9s\n", "strategy", "rec@50", "rec@75", "meanIoU",
                "FP/frame", "coverage", "cov.occl", "rel.2sens", "rec.occl");
    const Tally& two = tally.back();
    const double two_cov = two.cov_n ? two.cov_sum / two.cov_n : 0;
    for (std::size_t s = 0; s < tally.size(); ++s) {
      const Tally& t = tally[s];
      const double cov = t.cov_n ? t.cov_sum / t.cov_n : 0;
      std::printf("%-20s %8.3f %8.3f %9.3f %8.2f %9.3f %9.3f %9.3f %9.3f\n", Strategies()[s].name,
                  t.gt ? double(t.tp50) / t.gt : 0.0, t.gt ? double(t.tp75) / t.gt : 0.0,
                  t.tp50 ? t.iou_sum / t.tp50 : 0.0, t.frames ? double(t.fp50) / t.frames : 0.0, cov,
                  t.occ_n ? t.occ_cov_sum / t.occ_n : 0.0, two_cov > 0 ? cov / two_cov : 0.0,
                  t.occ_gt ? double(t.occ_tp50) / t.occ_gt : 0.0);
    }
    std::printf("\n%zu boxes over %zu frames; %zu occluded in the direct view (hidden fraction >= %.2f, "
                "mean %.2f, max %.2f), %zu at least half hidden%s\n",
                two.gt, two.frames, two.occ_gt, eo.min_hidden_fraction,
                two.occ_gt ? two.occ_hidden_sum / two.occ_gt : 0.0, two.occ_hidden_max, two.heavy_gt,
                two.heavy_gt ? ":" : "");
    for (std::size_t s = 0; s < tally.size() && two.heavy_gt > 0; ++s)
      std::printf("  %-20s recall@50 %.3f, coverage %.3f of the half-hidden boxes\n", Strategies()[s].name,
                  tally[s].heavy_gt ? double(tally[s].heavy_tp50) / tally[s].heavy_gt : 0.0,
                  tally[s].heavy_gt ? tally[s].heavy_cov_sum / tally[s].heavy_gt : 0.0);
    std::printf("BEV image + detection %.1f ms per frame and strategy\n",
                detect_n ? 1e3 * detect_s / detect_n : 0.0);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bev_detection: %s\n", e.what());
    return 1;
  }
  return 0;
}
