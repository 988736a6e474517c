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
    if (best_.support < 0 && P_.cols() >= o_.gates.min_overlap_points) TipScan(nominal);
    ProbeRounds();
    StartSearchResult out;
    out.icp_iterations = icp_iterations_;
    if (best_.support < 0) {
      out.termination = Termination::kNoOverlap;
      out.message = last_message_;
      return out;
    }
    out.ok = true;
    out.termination = best_icp_.termination;
    out.plane = best_icp_.plane;
    out.support = best_.support;
    out.structure = best_.structure;
    return out;
  }

 private:
  // A candidate's structure support and the structure it is counted on.
  struct Score {
    int support = -1;   // -1: no candidate
    int structure = 0;  // virtual points the plane maps above the floor
  };

  Score ScoreOf(const geometry::Plane& plane) const {
    return Score{StructureSupport(coarse_, problem_, o_, P_, N_, plane,
                                  o_.start.support_radius_m, o_.threads),
                 static_cast<int>(StructureOf(plane).size())};
  }

  // Whether the structure gate's share (GateOptions::min_structure_support) holds for s, without
  // the gate's exemption of a small structure: the plane explains what it lifts off the floor.
  bool Explains(const Score& s) const {
    return s.support > 0 && s.support >= o_.gates.min_structure_support * s.structure;
  }

  // The search's order: a plane that explains its structure beats one that does not, then the
  // larger support. The support alone ranked planes counted on different structure: a plane
  // with the wrong tip tilts the reflected floor by twice the error and lifts it all off the
  // floor, so the whole floor counts as its "structure", where chance matches add up (scene 15
  // of the grid, seed 1: the nominal start's ICP, tip -0.04 deg, 33 of 7459 points, 0.4 %,
  // beat the RANSAC start's ICP, tip 3.1 deg and 1.4 deg off in yaw, 6 of 139, 4.3 %, whose
  // probes reach the truth; the turn/shift scan about the vertical keeps the tip it starts
  // from, and every plane it scanned lifted the same 7459 points).
  bool Better(const Score& a, const Score& b) const {
    if (a.support < 0) return false;
    if (b.support < 0) return true;
    if (Explains(a) != Explains(b)) return Explains(a);
    return a.support > b.support;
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

  // ICP from `start`; its result replaces the best when the search's order (Better) ranks it
  // higher. A start with no pair within the ICP's first gate is first tried shifted along its
  // normal by each of probe_shifts_m (when shift_starts), then, while no start has succeeded,
  // retried with a wider gate. The shifts come first because the normal is what RANSAC's floor
  // inliers pin least (start_search.hpp), and a wider gate admits pairs of the floor with the
  // wrong floor, which can pull the plane into a wrong tip: +15 deg tip, -5 deg yaw, seed 2,
  // second capture: RANSAC 0.5 deg and 72 mm off (15 pairs within the 6 cm gate), its ICP at a
  // wider gate 3.7 deg off in tip (660 of 7289 points), the ICP from it shifted by +4, +6 or +8
  // cm on the truth (1863 of 29597).
  void TryStart(const geometry::Plane& start, const char* name, bool shift_starts = true) {
    solvers::ReflectionIcpSummary icp;
    solvers::ReflectionIcpOptions wide = icp_;
    const int attempts = best_.support < 0 ? o_.start.gate_attempts : 1;
    for (int attempt = 0; attempt < attempts;
         ++attempt, wide.initial_gate_m *= o_.start.gate_widening_factor) {
      icp = solvers::ReflectionIcp(P_, N_, coarse_.tree(), coarse_.target_normals(), start, wide);
      icp_iterations_ += icp.iterations;
      const bool out_of_gate =
          icp.termination == Termination::kTooFewCorrespondences && icp.iterations <= 1;
      if (!out_of_gate) break;
      if (attempt == 0 && shift_starts) {
        for (const double shift : o_.start.probe_shifts_m) {
          const solvers::ReflectionIcpSummary shifted = solvers::ReflectionIcp(
              P_, N_, coarse_.tree(), coarse_.target_normals(),
              geometry::Plane{start.n, start.d + shift}, icp_);
          icp_iterations_ += shifted.iterations;
          std::ostringstream os;
          os << name << " shifted by " << shift * 1e2 << " cm";
          Consider(shifted, os.str());
        }
        // A shifted start reached the surface: the wider gates are for a start that none did.
        if (best_.support >= 0) break;
      }
    }
    Consider(icp, name);
  }

  // An ICP result: logged, and the best when Better ranks it above the best so far.
  void Consider(const solvers::ReflectionIcpSummary& icp, const std::string& name) {
    if (icp.termination == Termination::kTooFewCorrespondences ||
        icp.termination == Termination::kNumericalFailure) {
      last_message_ = icp.message;
      return;
    }
    const Score score = ScoreOf(icp.plane);
    std::ostringstream os;
    os << "ICP start " << name << ": " << score.support << " of " << score.structure
       << " structure points within " << o_.start.support_radius_m * 1e2 << " cm (n "
       << icp.plane.n.transpose() << ", d " << icp.plane.d << "), " << icp.iterations
       << " iterations, " << icp.message;
    Log(LogLevel::kDebug, os.str());
    if (Better(score, best_)) best_ = score, best_icp_ = icp;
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
    for (int round = 0; round < s.probe_rounds && best_.support >= 0; ++round) {
      geometry::Plane probe_best = best_icp_.plane;
      Score probe_score = best_;
      const Vec3 vertical = problem_.nominal_mirror.v().normalized();
      auto probe = [&](const geometry::Plane& p) {
        const Score score = ScoreOf(p);
        if (Better(score, probe_score)) probe_score = score, probe_best = p;
      };
      // Shifts along the normal and turns about the vertical through the mirror centre.
      auto probe_around = [&](const geometry::Plane& around) {
        const Vec3 centre = around.Project(problem_.nominal_mirror.center);
        for (const double shift : s.probe_shifts_m)
          probe(geometry::Plane{around.n, around.d + shift});
        for (const double deg : s.probe_turns_deg) {
          const Vec3 n = Eigen::AngleAxisd(deg * M_PI / 180.0, vertical) * around.n;
          probe(geometry::Plane{n, -n.dot(centre)});
        }
      };
      probe_around(best_icp_.plane);
      const std::vector<int> idx = StructureOf(best_icp_.plane);
      if (idx.size() >= static_cast<std::size_t>(s.turn_scan_min_structure) &&
          best_.support < s.turn_scan_below_support * idx.size()) {
        Points3 Ps, Ns;
        Subsample(P_, N_, &idx, s.turn_scan_samples, &Ps, &Ns);
        Vec3 centroid = Vec3::Zero();
        for (Eigen::Index j = 0; j < Ps.cols(); ++j) centroid += Ps.col(j);
        const Vec3 pivot = best_icp_.plane.Project(centroid / Ps.cols());
        const geometry::Plane coarse_plane =
            GridScan(Ps, Ns, pivot, vertical, best_icp_.plane, s.coarse_grid, true);
        const geometry::Plane fine_plane =
            GridScan(Ps, Ns, pivot, vertical, coarse_plane, s.fine_grid, true);
        std::ostringstream os;
        os << "turn/shift scan (support " << best_.support << " of " << idx.size()
           << " structure points): n " << fine_plane.n.transpose() << ", d " << fine_plane.d;
        Log(LogLevel::kDebug, os.str());
        probe(fine_plane);
      }
      if (!Better(probe_score, best_)) break;
      const Score before = best_;
      TryStart(probe_best, "probe", false);
      if (Better(best_, before)) continue;
      // The polish slid away from a probe the structure supports better: its cost on the coarse,
      // floor-dominated samples has a minimum the structure rejects. A floor seen through a
      // near-vertical mirror pins d only through the mirror's small tip (the reflected floor
      // moves 2 delta n_z), so an in-plane displacement of the virtual floor, which no plane
      // explains (the refraction of a second-surface mirror shifts it by millimetres), is
      // fitted by sliding d by centimetres (4 mm glass, 3.4 deg tip: -53 mm, support 18 -> the
      // probe's 71). The structure support is the search's criterion: keep the probe's plane,
      // and let the joint refinement, which weights the structure, polish it.
      if (Better(probe_score, best_)) {
        std::ostringstream os;
        os << "ICP polish of the probe lost structure support (" << best_.support << " of "
           << best_.structure << " < " << probe_score.support << " of " << probe_score.structure
           << "): keeping the probe's plane (n " << probe_best.n.transpose()
           << ", d " << probe_best.d << ")";
        Log(LogLevel::kDebug, os.str());
        best_icp_.plane = probe_best.Canonical();
        best_ = probe_score;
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
  solvers::ReflectionIcpSummary best_icp_;  // the best candidate's ICP (its plane replaced when a
                                            // probe's plane is kept)
  Score best_;                              // its score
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
