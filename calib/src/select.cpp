// Stages 1-2 of the calibration: split the tilted scans at the nominal mirror rectangle, select
// the points that constrain the mirror, downsample, estimate normals.
#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <memory>

#include "internal.hpp"
#include "mirrorcal/solvers/cloud.hpp"
#include "mirrorcal/geometry/parallel.hpp"
#include "mirrorcal/solvers/reflection_icp.hpp"

namespace mirrorcal::calib::internal {
namespace {

// Keeps the columns whose neighbourhood is a surface: point-to-plane residuals are only
// meaningful there, and the normals at edges and corners (which mix two faces) bias the fit.
void KeepSurfacePoints(Points3* points, Points3* normals, const std::vector<double>& spread,
                double max_spread) {
  Eigen::Index m = 0;
  for (Eigen::Index i = 0; i < points->cols(); ++i) {
    if (!(spread[i] <= max_spread) || !normals->col(i).allFinite()) continue;
    points->col(m) = points->col(i);
    normals->col(m) = normals->col(i);
    ++m;
  }
  points->conservativeResize(3, m);
  normals->conservativeResize(3, m);
}

// Subsamples the floor and the structure above it (robot, boxes) separately: the floor fixes
// only the mirror's tilt about its horizontal axis, while the mirror's offset and its rotation
// about the vertical come from the far fewer structure points, which are all kept (up to
// max_structure). `heights` are the points' heights above the floor (metres); a NaN height
// excludes the point. Every k-th point of each group (no voxel grid: it would bias the noise,
// see StrideSubsample). Returns the picked columns, floor first.
std::vector<int> FloorAndStructureIndices(const Points3& points, const double* heights,
                                          double floor_band_m, Eigen::Index max_floor,
                                          Eigen::Index max_structure) {
  Eigen::Index n_floor = 0, n_structure = 0;
  for (Eigen::Index i = 0; i < points.cols(); ++i) {
    if (std::isnan(heights[i]) || !points.col(i).allFinite()) continue;
    ++(std::abs(heights[i]) < floor_band_m ? n_floor : n_structure);
  }
  auto stride = [](Eigen::Index n, Eigen::Index budget) {
    return std::max<Eigen::Index>(1, (n + budget - 1) / budget);
  };
  const Eigen::Index s_floor = stride(n_floor, max_floor);
  const Eigen::Index s_structure = stride(n_structure, max_structure);
  std::vector<int> floor, structure;
  floor.reserve(n_floor / s_floor + 1);
  structure.reserve(n_structure / s_structure + 1);
  Eigen::Index seen_floor = 0, seen_structure = 0;
  for (Eigen::Index i = 0; i < points.cols(); ++i) {
    if (std::isnan(heights[i]) || !points.col(i).allFinite()) continue;
    if (std::abs(heights[i]) < floor_band_m) {
      if (seen_floor++ % s_floor == 0) floor.push_back(static_cast<int>(i));
    } else if (seen_structure++ % s_structure == 0) {
      structure.push_back(static_cast<int>(i));
    }
  }
  floor.insert(floor.end(), structure.begin(), structure.end());
  return floor;
}

Points3 Gather(const Points3& P, const std::vector<int>& idx) {
  Points3 out(3, idx.size());
  for (std::size_t j = 0; j < idx.size(); ++j) out.col(j) = P.col(idx[j]);
  return out;
}

// The cloud the normals are computed against: a voxel-decimated copy of the full cloud the
// samples come from (the normal of a neighbourhood does not need every sample, and k nearest
// neighbours of the full-density structure would span only the noise). A few hundred thousand
// samples fill the voxels as well as all of them (at 2 m a full-resolution scan samples every
// ~2 mm; the voxels are ~8 mm).
std::shared_ptr<const solvers::KdTree> NormalReference(const Points3& full,
                                                        const CalibrationOptions& o) {
  constexpr Eigen::Index kMaxSamples = 250000;
  if (full.cols() == 0) return nullptr;
  const double voxel_m = o.select.normal_radius_m / 3.0;
  // A finite cloud within the budget is its own stride subsample (stride 1).
  if (full.cols() <= kMaxSamples && full.allFinite())
    return std::make_shared<const solvers::KdTree>(solvers::VoxelDownsample(full, voxel_m));
  return std::make_shared<const solvers::KdTree>(
      solvers::VoxelDownsample(solvers::StrideSubsample(full, kMaxSamples), voxel_m));
}

// The samples of a cloud the estimators use: floor and structure subsampled separately, normals
// on the metric scale (oriented toward the origin of the cloud's frame, the sensor), edges and
// clutter dropped.
void SurfaceSamples(const Points3& full, const double* heights,
                    const solvers::KdTree* reference, Eigen::Index max_floor,
                    Eigen::Index max_structure, const CalibrationOptions& o, int threads,
                    Points3* points, Points3* normals) {
  *points = Gather(full, FloorAndStructureIndices(full, heights, o.select.floor_band_m, max_floor,
                                                  max_structure));
  if (points->cols() < 3 || reference == nullptr) {
    points->resize(3, 0);
    normals->resize(3, 0);
    return;
  }
  std::vector<double> spread;
  *normals = solvers::EstimateNormalsRadius(*points, *reference, o.select.normal_radius_m, 24,
                                            Vec3::Zero(), &spread, threads);
  KeepSurfacePoints(points, normals, spread, o.select.max_normal_spread_m);
}

}  // namespace

Scene SplitScans(const CalibrationProblem& problem, const CalibrationOptions& o) {
  Scene scene;
  scene.direct = &problem.direct_points_base;
  scene.target_floor_budget = o.select.max_target_points;
  scene.target_structure_budget = 2 * Eigen::Index{o.select.max_structure_points};
  scene.scans.resize(problem.reflection_scans.size());
  std::vector<int> ambiguous(problem.reflection_scans.size(), 0);
  // Stage 1: a point seen at tilt theta is virtual when the ray from the tilted optical centre
  // to it crosses the nominal mirror rectangle before reaching it. Rays within split_margin_m of
  // the rectangle's edges are ambiguous under a displaced mirror and dropped. The split uses the
  // nominal radius: r is known to well under the margin.
  const double r0 = problem.nominal_tilt.radius();
  // Each scan is cut into chunks of kSplitChunk points; a (scan, chunk) task classifies its
  // points, then (after all have counted) copies them to its own offset in the scan's clouds,
  // so that the clouds keep the scan's point order for any thread count. (One task per scan
  // left a core idle for a third of the split: three scans on two threads.)
  constexpr Eigen::Index kSplitChunk = 1 << 16;
  struct Chunk {
    std::size_t scan = 0;
    Eigen::Index begin = 0, end = 0;
    Eigen::Index n_virtual = 0, n_direct = 0, n_ambiguous = 0;
    Eigen::Index at_virtual = 0, at_direct = 0;  // offsets in the scan's clouds
  };
  std::vector<Chunk> chunks;
  for (std::size_t k = 0; k < problem.reflection_scans.size(); ++k) {
    const Eigen::Index n = problem.reflection_scans[k].points_tilted.cols();
    for (Eigen::Index b = 0; b < n; b += kSplitChunk)
      chunks.push_back(Chunk{k, b, std::min(n, b + kSplitChunk)});
  }
  std::vector<std::vector<signed char>> kinds(scene.scans.size());  // 0 dropped, 1 virtual, 2 direct
  for (std::size_t k = 0; k < kinds.size(); ++k)
    kinds[k].resize(static_cast<std::size_t>(problem.reflection_scans[k].points_tilted.cols()));
  auto classify_chunk = [&](Chunk& c) {
    const auto& scan = problem.reflection_scans[c.scan];
    const Mat4 T_base_tilted = geometry::TiltTransform(scan.tilt_rad, r0);
    const Vec3 C = T_base_tilted.topRightCorner<3, 1>();
    const geometry::RayClassifier classify(problem.nominal_mirror, C, o.select.split_margin_m);
    const Points3& P = scan.points_tilted;
    signed char* kind = kinds[c.scan].data();
    for (Eigen::Index i = c.begin; i < c.end; ++i) {
      kind[i] = 0;
      const Vec3 p = P.col(i);
      if (!p.allFinite() || p.norm() > o.select.max_range_m) continue;
      switch (classify(Apply(T_base_tilted, p))) {
        case geometry::RayPath::kDirect:
          kind[i] = 2;
          ++c.n_direct;
          break;
        case geometry::RayPath::kViaMirror:
          kind[i] = 1;
          ++c.n_virtual;
          break;
        case geometry::RayPath::kAmbiguous:
          ++c.n_ambiguous;
          break;
      }
    }
  };
  auto copy_chunk = [&](const Chunk& c) {
    const Points3& P = problem.reflection_scans[c.scan].points_tilted;
    SplitScan& split = scene.scans[c.scan];
    const signed char* kind = kinds[c.scan].data();
    Eigen::Index v = c.at_virtual, d = c.at_direct;
    for (Eigen::Index i = c.begin; i < c.end; ++i) {
      if (kind[i] == 1) split.virtual_points.col(v++) = P.col(i);
      if (kind[i] == 2) split.direct_points.col(d++) = P.col(i);
    }
  };
  // The reference clouds: the direct scan's, then each scan's direct and virtual ones (largest
  // first, so that the last to start are the short ones). The paper's method samples its own
  // clouds (rigid.cpp) and needs none.
  const bool constrained = o.method == Method::kConstrained;
  const bool direct_references = o.use_direct_in_tilted && constrained;
  std::vector<std::function<void()>> references;
  if (constrained)
    references.emplace_back(
        [&] { scene.direct_reference = NormalReference(problem.direct_points_base, o); });
  for (SplitScan& split : scene.scans) {
    if (direct_references)
      references.emplace_back([&o, s = &split] {
        s->direct_reference = NormalReference(s->direct_points, o);
      });
  }
  for (SplitScan& split : scene.scans) {
    if (constrained)
      references.emplace_back([&o, s = &split] {
        s->virtual_reference = NormalReference(s->virtual_points, o);
      });
  }
  // Every task writes only its own outputs, so the result does not depend on the thread count
  // or on which thread takes which task; the references are handed out as threads come free
  // (their costs differ by a factor of two or more).
  const int n_chunks = static_cast<int>(chunks.size());
  ParallelTasks(n_chunks, o.threads,
                [&](int task) { classify_chunk(chunks[static_cast<std::size_t>(task)]); });
  {
    std::vector<Eigen::Index> n_virtual(scene.scans.size(), 0), n_direct(scene.scans.size(), 0);
    for (Chunk& c : chunks) {
      c.at_virtual = n_virtual[c.scan];
      c.at_direct = n_direct[c.scan];
      n_virtual[c.scan] += c.n_virtual;
      n_direct[c.scan] += c.n_direct;
      ambiguous[c.scan] += static_cast<int>(c.n_ambiguous);
    }
    for (std::size_t k = 0; k < scene.scans.size(); ++k) {
      scene.scans[k].tilt_rad = problem.reflection_scans[k].tilt_rad;
      scene.scans[k].virtual_points.resize(3, n_virtual[k]);
      scene.scans[k].direct_points.resize(3, n_direct[k]);
    }
  }
  ParallelTasks(n_chunks, o.threads,
                [&](int task) { copy_chunk(chunks[static_cast<std::size_t>(task)]); });
  kinds.clear();
  ParallelTasks(static_cast<int>(references.size()), o.threads,
                [&](int task) { references[static_cast<std::size_t>(task)](); });
  for (const int a : ambiguous) scene.ambiguous += a;
  return scene;
}

Prepared Prepare(Scene& scene, const CalibrationProblem& problem, const CalibrationOptions& o,
                 const State* estimate) {
  Prepared prep;
  prep.threads = o.threads;
  prep.counts.ambiguous = scene.ambiguous;
  const double r0 = problem.nominal_tilt.radius();
  // Heights of virtual points for the floor/structure split: with the current estimate when
  // there is one (mm-accurate after ICP), else with the nominal mirror.
  const Mat4 H_height = geometry::ReflectionMatrix(
      estimate ? estimate->plane : problem.nominal_mirror.plane());
  const bool robot_only = o.selection == PointSelection::kRobotOnly;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  // Height above the floor, NaN when the robot-only selection (stage 2) drops the point.
  auto height = [&](const Vec3& X_B) {
    const double h = problem.HeightAboveFloor(X_B);
    return robot_only && h < problem.height_threshold_m ? nan : h;
  };

  // Target: the direct scan, downsampled. It does not depend on the estimate: computed once per
  // selection at the scene's budgets and shared by both passes; a pass with smaller target
  // budgets (the coarse one) takes every k-th of those samples, with their normals. (A dense
  // target slows the early ICP iterations, whose queries lie centimetres off the surface.)
  std::shared_ptr<const TargetSamples>& cached = scene.target[robot_only ? 1 : 0];
  auto finish = [&](std::shared_ptr<TargetSamples> t, bool with_spacing) {
    t->tree = std::make_shared<const solvers::KdTree>(t->points);
    const Eigen::Index n = t->points.cols();
    t->surfaces.resize(n);
    // The spacing only serves the rounds' tangential gate: not computed when it is off, nor for
    // a thinned target (the coarse pass's, which RANSAC and the start search use without it;
    // AssociateAll checks that the spacing is there when it gates).
    const bool spacing = with_spacing && o.nls.tangential_gate_factor > 0.0;
    if (spacing) t->spacing.assign(n, std::numeric_limits<double>::infinity());
    ParallelFor(n, o.threads, [&](Eigen::Index begin, Eigen::Index end) {
      std::vector<int> idx;
      std::vector<double> d2;
      for (Eigen::Index i = begin; i < end; ++i) {
        const Vec3 q = t->points.col(i);
        t->surfaces[i] = LocalSurface{q, t->normals.col(i)};
        if (!spacing || std::abs(problem.HeightAboveFloor(q)) < o.select.floor_band_m) continue;
        t->tree->KNearest(q, 2, &idx, &d2);  // itself, then its nearest neighbour
        if (idx.size() == 2) t->spacing[i] = std::sqrt(d2[1]);
      }
    });
    return std::shared_ptr<const TargetSamples>(std::move(t));
  };
  if (!cached) {
    StageTimer timer("target samples");
    auto t = std::make_shared<TargetSamples>();
    // Out-of-range and non-finite points get a NaN height, which excludes them.
    const Points3& D = *scene.direct;
    // Every entry is written before it is read: not value-initialised (a zeroed vector was a
    // serial memset of ~10 MB with its page faults).
    const std::unique_ptr<double[]> h(new double[static_cast<std::size_t>(D.cols())]);
    ParallelFor(D.cols(), o.threads, [&](Eigen::Index begin, Eigen::Index end) {
      for (Eigen::Index i = begin; i < end; ++i)
        h[i] = D.col(i).allFinite() && D.col(i).norm() <= o.select.max_range_m ? height(D.col(i))
                                                                               : nan;
    });
    SurfaceSamples(D, h.get(), scene.direct_reference.get(), scene.target_floor_budget,
                   scene.target_structure_budget, o, o.threads, &t->points, &t->normals);
    cached = finish(std::move(t), true);
  }
  prep.target_samples = cached;
  const Eigen::Index floor_budget = o.select.max_target_points;
  const Eigen::Index structure_budget = 2 * Eigen::Index{o.select.max_structure_points};
  if (floor_budget < scene.target_floor_budget || structure_budget < scene.target_structure_budget) {
    const TargetSamples& full = *cached;
    std::vector<double> h(full.points.cols());
    for (Eigen::Index i = 0; i < full.points.cols(); ++i) h[i] = height(full.points.col(i));
    const std::vector<int> idx =
        FloorAndStructureIndices(full.points, h.data(), o.select.floor_band_m, floor_budget, structure_budget);
    auto t = std::make_shared<TargetSamples>();
    t->points = Gather(full.points, idx);
    t->normals = Gather(full.normals, idx);
    prep.target_samples = finish(std::move(t), false);
  }
  prep.counts.target = static_cast<int>(prep.target().cols());

  // The sources (each scan's virtual cloud, then its tilted-direct one: the order of
  // prep.sources), one task each, handed out as threads come free, the largest clouds first.
  // A task computes its cloud's heights, picks and normals on its own thread(s) and writes only
  // its own slot, and a normal depends only on its point and the reference cloud, so the
  // sources do not depend on the thread count. (Source after source, each spread over the
  // threads, left a core idle during each cloud's serial pick and paid a thread start per
  // loop.)
  const bool tilted_direct = o.use_direct_in_tilted && o.method == Method::kConstrained;
  struct SourceJob {
    const SplitScan* split = nullptr;
    bool via_mirror = true;
    Source source;
  };
  std::vector<SourceJob> jobs;
  for (const SplitScan& split : scene.scans) {
    jobs.push_back(SourceJob{&split, true, {}});
    if (tilted_direct) jobs.push_back(SourceJob{&split, false, {}});
  }
  std::vector<int> order(jobs.size());
  for (std::size_t j = 0; j < jobs.size(); ++j) order[j] = static_cast<int>(j);
  auto raw = [](const SourceJob& job) {
    return job.via_mirror ? job.split->virtual_points.cols() : job.split->direct_points.cols();
  };
  std::stable_sort(order.begin(), order.end(),
                   [&](int a, int b) { return raw(jobs[a]) > raw(jobs[b]); });
  const int n_jobs = static_cast<int>(jobs.size());
  const int inner_threads = std::max(1, o.threads / std::max(1, n_jobs));
  ParallelTasks(n_jobs, o.threads, [&](int task) {
    SourceJob& job = jobs[static_cast<std::size_t>(order[static_cast<std::size_t>(task)])];
    const SplitScan& split = *job.split;
    const Points3& P = job.via_mirror ? split.virtual_points : split.direct_points;
    const Mat4 T_base_tilted = geometry::TiltTransform(split.tilt_rad, r0);
    const Mat4 T_height = job.via_mirror ? Mat4(H_height * T_base_tilted) : T_base_tilted;
    // Every entry is written before it is read: not value-initialised (a zeroed vector per
    // cloud was a memset and the page faults of up to ~9 MB on the calling thread).
    const std::unique_ptr<double[]> h(new double[static_cast<std::size_t>(P.cols())]);
    ParallelFor(P.cols(), inner_threads, [&](Eigen::Index begin, Eigen::Index end) {
      for (Eigen::Index i = begin; i < end; ++i) h[i] = height(Apply(T_height, Vec3(P.col(i))));
    });
    job.source.tilt_rad = split.tilt_rad;
    job.source.via_mirror = job.via_mirror;
    SurfaceSamples(P, h.get(),
                   job.via_mirror ? split.virtual_reference.get() : split.direct_reference.get(),
                   o.select.max_source_points, o.select.max_structure_points, o, inner_threads,
                   &job.source.points, &job.source.normals);
  });
  for (const SplitScan& split : scene.scans) {
    prep.counts.virtual_raw += static_cast<int>(split.virtual_points.cols());
    prep.counts.tilted_direct_raw += static_cast<int>(split.direct_points.cols());
  }
  for (SourceJob& job : jobs) {
    (job.via_mirror ? prep.counts.virtual_selected : prep.counts.tilted_direct_selected) +=
        static_cast<int>(job.source.points.cols());
    prep.sources.push_back(std::move(job.source));
  }
  return prep;
}

Mat4 SourceToReal(const Source& s, const State& state) {
  const Mat4 H_S = geometry::TiltTransform(s.tilt_rad, state.r);
  return s.via_mirror ? Mat4(geometry::ReflectionMatrix(state.plane) * H_S) : H_S;
}

Points3 StackVirtual(const Prepared& prep, double r, const Mat4& T_left, Points3* normals) {
  Eigen::Index total = 0;
  for (const auto& s : prep.sources) total += s.via_mirror ? s.points.cols() : 0;
  Points3 P(3, total);
  if (normals) normals->resize(3, total);
  Eigen::Index at = 0;
  for (const auto& s : prep.sources) {
    if (!s.via_mirror) continue;
    const Mat4 T = T_left * geometry::TiltTransform(s.tilt_rad, r);
    P.middleCols(at, s.points.cols()) = Apply(T, s.points);
    if (normals) normals->middleCols(at, s.points.cols()) = T.topLeftCorner<3, 3>() * s.normals;
    at += s.points.cols();
  }
  return P;
}

std::vector<Pair> AssociateAll(const Prepared& prep, const State& state, double gate_m,
                               double max_normal_angle_rad, int* matched_virtual,
                               int* total_virtual, double tangential_factor) {
  std::vector<Pair> pairs;
  int mv = 0, tv = 0;
  for (std::size_t k = 0; k < prep.sources.size(); ++k) {
    const Source& s = prep.sources[k];
    const Mat4 T = SourceToReal(s, state);
    const Points3 X = Apply(T, s.points);
    const Points3 N = T.topLeftCorner<3, 3>() * s.normals;
    const std::vector<int> match =
        solvers::Associate(X, N, prep.tree(), prep.target_normals(), gate_m, max_normal_angle_rad,
                           prep.threads);
    for (Eigen::Index i = 0; i < X.cols(); ++i) {
      // Only surfaces the direct sensor (at the origin of B) sees at a non-grazing angle can be
      // in the target. Faces seen only through the mirror (e.g. box sides facing it) otherwise
      // pair with the nearest edge of the direct view and pull the mirror one way.
      const Vec3 x = X.col(i), nx = N.col(i);
      if (nx.allFinite() && nx.dot(-x) < std::sin(kMinDirectViewAngleRad) * x.norm()) continue;
      if (s.via_mirror) ++tv;
      if (match[i] < 0) continue;
      if (s.via_mirror) ++mv;  // the overlap counts what lies within the gate
      if (tangential_factor > 0.0) {
        MIRRORCAL_CHECK(!prep.target_samples->spacing.empty(),
                        "the target was prepared without spacing (nls.tangential_gate_factor 0)");
        const LocalSurface& surf = prep.surface(match[i]);
        const Vec3 w = x - surf.q;
        const double along = w.dot(surf.n);
        const double max_t = tangential_factor * prep.target_samples->spacing[match[i]];
        if (w.squaredNorm() - along * along > max_t * max_t) continue;
      }
      pairs.push_back(Pair{static_cast<int>(k), s.points.col(i), match[i]});
    }
  }
  if (matched_virtual) *matched_virtual = mv;
  if (total_virtual) *total_virtual = tv;
  return pairs;
}

double Residual(const Prepared& prep, const Pair& pair, const State& state) {
  const Vec3 x = Apply(SourceToReal(prep.sources[pair.source], state), pair.p);
  return prep.surface(pair.target).Residual(x.data());
}

}  // namespace mirrorcal::calib::internal
