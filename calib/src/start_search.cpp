// Stage 4: the start search (start_search.hpp explains the minima it avoids).
#include "start_search.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>

#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/manifold.hpp"
#include "mirrorcal/geometry/parallel.hpp"
#include "mirrorcal/solvers/reflection_icp.hpp"

namespace mirrorcal::calib::internal {
namespace {

using geometry::Termination;

// Every k-th column of (P, N) among `idx` (all columns when idx is null), about `samples` in all.
void Subsample(const Points3& P, const Points3& N, const std::vector<int>* idx,
               Eigen::Index samples, Points3* Ps, Points3* Ns) {
  const Eigen::Index n = idx ? static_cast<Eigen::Index>(idx->size()) : P.cols();
  const Eigen::Index stride = std::max<Eigen::Index>(1, n / samples);
  Ps->resize(3, (n + stride - 1) / stride);
  Ns->resize(3, Ps->cols());
  for (Eigen::Index j = 0; j < Ps->cols(); ++j) {
    const Eigen::Index c = idx ? (*idx)[j * stride] : j * stride;
    Ps->col(j) = P.col(c);
    Ns->col(j) = N.col(c);
  }
}

class StartSearch {
 public:
  StartSearch(const Prepared& coarse, const CalibrationProblem& problem,
              const CalibrationOptions& o)
      : coarse_(coarse), problem_(problem), o_(o) {
    P_ = StackVirtual(coarse, problem.nominal_tilt.radius(), Mat4::Identity(), &N_);
    icp_.max_iterations = o.icp.max_iterations;
    icp_.initial_gate_m = o.icp.initial_gate_m;
    icp_.min_gate_m = o.icp.min_gate_m;
    icp_.gate_residual_factor = o.icp.gate_residual_factor;
    icp_.huber_m = o.icp.huber_m;
    icp_.max_normal_angle_rad = o.icp.max_normal_angle_rad;
    icp_.convergence_rotation_rad = o.icp.convergence_rotation_rad;
    icp_.convergence_offset_m = o.icp.convergence_offset_m;
    // The ICP must keep as many pairs as the overlap gate will ask of the result.
    icp_.min_correspondences = o.gates.min_overlap_points;
    icp_.threads = o.threads;
  }

  StartSearchResult Run(const geometry::Plane& ransac_plane) {
    const geometry::Plane nominal = problem_.nominal_mirror.plane().Canonical();
    TryStart(ransac_plane, "RANSAC");
    if (o_.start.nominal_start && geometry::PlaneMinus(nominal, ransac_plane).norm() > 1e-9)
      TryStart(nominal, "nominal");
    if (best_score_ < 0 && P_.cols() >= o_.gates.min_overlap_points) TipScan(nominal);
    ProbeRounds();
    StartSearchResult out;
    out.icp_iterations = icp_iterations_;
    if (best_score_ < 0) {
      out.termination = Termination::kNoOverlap;
      out.message = last_message_;
      return out;
    }
    out.ok = true;
    out.termination = best_.termination;
    out.plane = best_.plane;
    out.support = best_score_;
    out.structure = static_cast<int>(StructureOf(best_.plane).size());
    return out;
  }

 private:
  int Support(const geometry::Plane& plane) const {
    return StructureSupport(coarse_, problem_, o_, P_, N_, plane, o_.start.support_radius_m,
                            o_.threads);
  }

  // Columns of P that `plane` maps above the floor: the structure the support is counted on.
  std::vector<int> StructureOf(const geometry::Plane& plane) const {
    const Mat4 H = geometry::ReflectionMatrix(plane);
    std::vector<int> idx;
    for (Eigen::Index i = 0; i < P_.cols(); ++i)
      if (problem_.HeightAboveFloor(Apply(H, Vec3(P_.col(i)))) > o_.select.floor_band_m)
        idx.push_back(int(i));
    return idx;
  }

  // Best plane of a (turn, shift) grid around `around`: turns about `axis` (in the mirror plane)
  // through `pivot` (on `around`), then shifts along the turned normal; scored by the support
  // of the samples (Ps, Ns) within the grid's radius. One task per turn; ties go to the lowest
  // grid index.
  geometry::Plane GridScan(const Points3& Ps, const Points3& Ns, const Vec3& pivot,
                           const Vec3& axis, const geometry::Plane& around,
                           const StartSearchOptions::Grid& g, bool structure_only) const {
    const int nt = 2 * g.turns + 1, ns = 2 * g.shifts + 1;
    auto cell = [&](int t, int k) {
      const Vec3 n =
          Eigen::AngleAxisd((t - g.turns) * g.turn_step_deg * M_PI / 180.0, axis) * around.n;
      return geometry::Plane{n, -n.dot(pivot) + (around.d + around.n.dot(pivot)) +
                                    (k - g.shifts) * g.shift_step_m};
    };
    std::vector<int> score(nt * ns, -1);
    ParallelTasks(nt, o_.threads, [&](int t) {
      for (int k = 0; k < ns; ++k)
        score[t * ns + k] = StructureSupport(coarse_, problem_, o_, Ps, Ns, cell(t, k),
                                             g.radius_m, 1, structure_only);
    });
    const int best_cell =
        static_cast<int>(std::max_element(score.begin(), score.end()) - score.begin());
    return cell(best_cell / ns, best_cell % ns);
  }

  // ICP from `start`; its result replaces the best when it has more structure support.
  void TryStart(const geometry::Plane& start, const char* name) {
    solvers::ReflectionIcpSummary icp;
    solvers::ReflectionIcpOptions wide = icp_;
    const int attempts = best_score_ < 0 ? o_.start.gate_attempts : 1;
    for (int attempt = 0; attempt < attempts;
         ++attempt, wide.initial_gate_m *= o_.start.gate_widening_factor) {
      icp = solvers::ReflectionIcp(P_, N_, coarse_.tree(), coarse_.target_normals(), start, wide);
      icp_iterations_ += icp.iterations;
      if (icp.termination != Termination::kTooFewCorrespondences || icp.iterations > 1) break;
    }
    if (icp.termination == Termination::kTooFewCorrespondences ||
        icp.termination == Termination::kNumericalFailure) {
      last_message_ = icp.message;
      return;
    }
    const int score = Support(icp.plane);
    std::ostringstream os;
    os << "ICP start " << name << ": " << score << " structure points within "
       << o_.start.support_radius_m * 1e2 << " cm (n " << icp.plane.n.transpose() << ", d "
       << icp.plane.d << "), " << icp.iterations << " iterations, " << icp.message;
    Log(LogLevel::kDebug, os.str());
    if (score > best_score_) best_score_ = score, best_ = icp;
  }

  void TipScan(const geometry::Plane& nominal) {
    Points3 Ps, Ns;
    Subsample(P_, N_, nullptr, o_.start.tip_scan_samples, &Ps, &Ns);
    const Vec3 pivot = nominal.Project(Ps.rowwise().mean());
    const Vec3 horizontal = problem_.nominal_mirror.u.normalized();
    const geometry::Plane c =
        GridScan(Ps, Ns, pivot, horizontal, nominal, o_.start.coarse_grid, false);
    const geometry::Plane f = GridScan(Ps, Ns, pivot, horizontal, c, o_.start.fine_grid, false);
    std::ostringstream os;
    os << "horizontal tip/shift scan: n " << f.n.transpose() << ", d " << f.d;
    Log(LogLevel::kDebug, os.str());
    TryStart(f, "tip scan");
  }

  void ProbeRounds() {
    const StartSearchOptions& s = o_.start;
    for (int round = 0; round < s.probe_rounds && best_score_ >= 0; ++round) {
      geometry::Plane probe_best = best_.plane;
      int probe_score = best_score_;
      const Vec3 centre = best_.plane.Project(problem_.nominal_mirror.center);
      const Vec3 vertical = problem_.nominal_mirror.v().normalized();
      auto probe = [&](const geometry::Plane& p) {
        const int score = Support(p);
        if (score > probe_score) probe_score = score, probe_best = p;
      };
      for (const double shift : s.probe_shifts_m)
        probe(geometry::Plane{best_.plane.n, best_.plane.d + shift});
      for (const double deg : s.probe_turns_deg) {
        const Vec3 n = Eigen::AngleAxisd(deg * M_PI / 180.0, vertical) * best_.plane.n;
        probe(geometry::Plane{n, -n.dot(centre)});
      }
      const std::vector<int> idx = StructureOf(best_.plane);
      if (idx.size() >= static_cast<std::size_t>(s.turn_scan_min_structure) &&
          best_score_ < s.turn_scan_below_support * idx.size()) {
        Points3 Ps, Ns;
        Subsample(P_, N_, &idx, s.turn_scan_samples, &Ps, &Ns);
        Vec3 centroid = Vec3::Zero();
        for (Eigen::Index j = 0; j < Ps.cols(); ++j) centroid += Ps.col(j);
        const Vec3 pivot = best_.plane.Project(centroid / Ps.cols());
        const geometry::Plane coarse_plane =
            GridScan(Ps, Ns, pivot, vertical, best_.plane, s.coarse_grid, true);
        const geometry::Plane fine_plane =
            GridScan(Ps, Ns, pivot, vertical, coarse_plane, s.fine_grid, true);
        std::ostringstream os;
        os << "turn/shift scan (support " << best_score_ << " of " << idx.size()
           << " structure points): n " << fine_plane.n.transpose() << ", d " << fine_plane.d;
        Log(LogLevel::kDebug, os.str());
        probe(fine_plane);
      }
      if (probe_score <= best_score_) break;
      const int before = best_score_;
      TryStart(probe_best, "probe");
      if (best_score_ > before) continue;
      // The polish slid away from a probe the structure supports better: its cost on the coarse,
      // floor-dominated samples has a minimum the structure rejects. A floor seen through a
      // near-vertical mirror pins d only through the mirror's small tip (the reflected floor
      // moves 2 delta n_z), so an in-plane displacement of the virtual floor, which no plane
      // explains (the refraction of a second-surface mirror shifts it by millimetres), is
      // fitted by sliding d by centimetres (4 mm glass, 3.4 deg tip: -53 mm, support 18 -> the
      // probe's 71). The structure support is the search's criterion: keep the probe's plane,
      // and let the joint refinement, which weights the structure, polish it.
      if (probe_score > best_score_) {
        std::ostringstream os;
        os << "ICP polish of the probe lost structure support (" << best_score_ << " < "
           << probe_score << "): keeping the probe's plane (n " << probe_best.n.transpose()
           << ", d " << probe_best.d << ")";
        Log(LogLevel::kDebug, os.str());
        best_.plane = probe_best.Canonical();
        best_score_ = probe_score;
        continue;
      }
      break;
    }
  }

  const Prepared& coarse_;
  const CalibrationProblem& problem_;
  const CalibrationOptions& o_;
  Points3 P_, N_;  // the coarse virtual points of all tilts, frame B (r at its prior)
  solvers::ReflectionIcpOptions icp_;
  solvers::ReflectionIcpSummary best_;
  int best_score_ = -1;
  int icp_iterations_ = 0;
  std::string last_message_;
};

}  // namespace

int StructureSupport(const Prepared& coarse, const CalibrationProblem& problem,
                     const CalibrationOptions& o, const Points3& P, const Points3& N,
                     const geometry::Plane& plane, double radius_m, int threads,
                     bool structure_only) {
  const Mat4 H = geometry::ReflectionMatrix(plane);
  const Points3 X = Apply(H, P);
  const Points3 NX = H.topLeftCorner<3, 3>() * N;
  const std::vector<int> match = solvers::Associate(X, NX, coarse.tree(), coarse.target_normals(),
                                                    radius_m, o.icp.max_normal_angle_rad, threads);
  int score = 0;
  for (Eigen::Index i = 0; i < X.cols(); ++i)
    score += match[i] >= 0 &&
             (!structure_only || problem.HeightAboveFloor(X.col(i)) > o.select.floor_band_m);
  return score;
}

StartSearchResult SearchStart(const Prepared& coarse, const CalibrationProblem& problem,
                              const geometry::Plane& ransac_plane, const CalibrationOptions& o) {
  StageTimer timer("start search");
  return StartSearch(coarse, problem, o).Run(ransac_plane);
}

}  // namespace mirrorcal::calib::internal
