#include "mirrorcal/solvers/ransac.hpp"

#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <random>

#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/solvers/kdtree.hpp"

namespace mirrorcal::solvers {

namespace {

constexpr double kPi = 3.14159265358979323846;

std::string CheckCommon(int max_iterations, double confidence, double threshold, int subset,
                        int top_k) {
  if (max_iterations < 1) return "max_iterations: must be >= 1";
  if (!(confidence > 0.0 && confidence <= 1.0)) return "confidence: must be in (0, 1]";
  if (!(std::isfinite(threshold) && threshold > 0.0))
    return "inlier_threshold_m: must be finite and > 0 (metres)";
  if (subset < 1) return "scoring_subset_size: must be >= 1";
  if (top_k < 1) return "rescore_top_k: must be >= 1";
  return "";
}

void CheckCorrespondences(const Correspondences& c, Eigen::Index n_source, Eigen::Index n_target) {
  for (std::size_t k = 0; k < c.size(); ++k) {
    if (c[k].first < 0 || c[k].first >= n_source || c[k].second < 0 ||
        c[k].second >= n_target)
      throw InputError("<input>", "correspondences[" + std::to_string(k) + "]",
                       "index out of range");
  }
}

// Correspondences whose both ends are finite.
Correspondences FiniteCorrespondences(const Correspondences& c, const Points3& s,
                                      const Points3& t) {
  Correspondences out;
  out.reserve(c.size());
  for (const auto& [i, j] : c)
    if (s.col(i).allFinite() && t.col(j).allFinite()) out.emplace_back(i, j);
  return out;
}

std::vector<int> FiniteIndices(const Points3& p) {
  std::vector<int> idx;
  for (Eigen::Index i = 0; i < p.cols(); ++i)
    if (p.col(i).allFinite()) idx.push_back(static_cast<int>(i));
  return idx;
}

// A seeded subset of at most `size` of `indices` (partial Fisher-Yates), kept in index order so
// that scoring visits memory sequentially.
std::vector<int> SeededSubset(std::vector<int> indices, int size, std::mt19937_64& rng) {
  const int n = static_cast<int>(indices.size());
  if (size >= n) return indices;
  for (int k = 0; k < size; ++k) {
    std::uniform_int_distribution<int> u(k, n - 1);
    std::swap(indices[k], indices[u(rng)]);
  }
  indices.resize(size);
  std::sort(indices.begin(), indices.end());
  return indices;
}

// Number of source columns in `subset` whose image under T lands within sqrt(threshold2) of the
// target. Stops (returning a value < stop_below) as soon as the count can no longer reach
// `stop_below`: a lossless bail-out, since such a hypothesis cannot beat the current best.
int CountInliers(const Mat4& T, const Points3& source, const std::vector<int>& subset,
                 const KdTree& tree, double threshold2, int stop_below) {
  const Mat3 R = T.topLeftCorner<3, 3>();
  const Vec3 t = T.topRightCorner<3, 1>();
  const int n = static_cast<int>(subset.size());
  const double threshold = std::sqrt(threshold2);
  int count = 0;
  for (int k = 0; k < n; ++k) {
    if (count + (n - k) < stop_below) return count;
    if (tree.NearestWithin(R * source.col(subset[k]) + t, threshold, nullptr) >= 0) ++count;
  }
  return count;
}

struct CorrespondenceFit {
  int inliers = 0;
  double rms = 0.0;
};

CorrespondenceFit CorrespondenceInliers(const Mat4& T, const Points3& s, const Points3& t,
                                        const Correspondences& c, double threshold2,
                                        Correspondences* inliers) {
  CorrespondenceFit fit;
  double sum2 = 0.0;
  if (inliers) inliers->clear();
  for (const auto& [i, j] : c) {
    const double d2 = (Apply(T, Vec3(s.col(i))) - t.col(j)).squaredNorm();
    if (d2 <= threshold2) {
      ++fit.inliers;
      sum2 += d2;
      if (inliers) inliers->emplace_back(i, j);
    }
  }
  if (fit.inliers > 0) fit.rms = std::sqrt(sum2 / fit.inliers);
  return fit;
}

// Iterations needed so that an all-inlier sample of size s has been drawn with the given
// confidence, for inlier ratio w.
long long RequiredIterations(double w, int s, double confidence) {
  if (confidence >= 1.0 || w <= 0.0) return std::numeric_limits<long long>::max();
  const double p_good = std::pow(std::min(w, 1.0), s);
  if (p_good >= 1.0) return 1;
  const double denom = std::log1p(-p_good);
  if (!(denom < 0.0)) return std::numeric_limits<long long>::max();
  const double k = std::ceil(std::log1p(-confidence) / denom);
  return k > 1e18 ? std::numeric_limits<long long>::max() : static_cast<long long>(k);
}

struct Candidate {
  Mat4 T;
  int subset_score;
  int order;  // draw index, breaks ties deterministically
};

// Keeps the best `k` candidates by (subset_score desc, order asc).
void PushCandidate(std::vector<Candidate>* top, int k, Candidate c) {
  top->push_back(std::move(c));
  std::sort(top->begin(), top->end(), [](const Candidate& a, const Candidate& b) {
    return a.subset_score != b.subset_score ? a.subset_score > b.subset_score
                                            : a.order < b.order;
  });
  if (static_cast<int>(top->size()) > k) top->resize(k);
}

int MinScoreToEnterTop(const std::vector<Candidate>& top, int k) {
  if (static_cast<int>(top.size()) < k) return 0;
  return top.back().subset_score + 1;
}

}  // namespace

std::string ReflectionRansacOptions::Validate() const {
  if (std::string e = CheckCommon(max_iterations, confidence, inlier_threshold_m,
                                  scoring_subset_size, rescore_top_k);
      !e.empty())
    return e;
  if (!(prior.n.allFinite() && std::abs(prior.n.norm() - 1.0) < 1e-6 && std::isfinite(prior.d)))
    return "prior: normal must be unit and finite, offset finite";
  if (!(max_normal_deviation_rad > 0.0 && max_normal_deviation_rad <= kPi))
    return "max_normal_deviation_rad: must be in (0, pi] (radians)";
  if (!(std::isfinite(max_offset_deviation_m) && max_offset_deviation_m > 0.0))
    return "max_offset_deviation_m: must be finite and > 0 (metres)";
  if (refine_iterations < 0) return "refine_iterations: must be >= 0";
  return "";
}

std::string RigidRansacOptions::Validate() const {
  if (std::string e = CheckCommon(max_iterations, confidence, inlier_threshold_m,
                                  scoring_subset_size, rescore_top_k);
      !e.empty())
    return e;
  if (!(edge_length_similarity >= 0.0 && edge_length_similarity <= 1.0))
    return "edge_length_similarity: must be in [0, 1]";
  if (!(std::isfinite(min_sample_edge_m) && min_sample_edge_m >= 0.0))
    return "min_sample_edge_m: must be finite and >= 0 (metres)";
  return "";
}

std::optional<geometry::Plane> FitReflection(const Points3& v, const Points3& p) {
  MIRRORCAL_CHECK(v.cols() == p.cols(), "FitReflection: sizes differ");
  const Eigen::Index n = v.cols();
  if (n < 3) return std::nullopt;
  const Points3 m = 0.5 * (v + p);
  const Points3 w = v - p;
  const Vec3 mean = m.rowwise().mean();
  const Points3 mc = m.colwise() - mean;
  const Mat3 A = 4.0 * mc * mc.transpose() - w * w.transpose();
  if (!A.allFinite()) return std::nullopt;
  Eigen::SelfAdjointEigenSolver<Mat3> eig(A);
  const Vec3 ev = eig.eigenvalues();
  // A unique minimiser needs a gap between the two smallest eigenvalues.
  const double scale = std::max(std::abs(ev(0)), std::abs(ev(2)));
  if (!(ev(1) - ev(0) > 1e-12 * std::max(scale, 1e-300))) return std::nullopt;
  const Vec3 normal = eig.eigenvectors().col(0);
  return geometry::Plane{normal, -normal.dot(mean)}.Canonical();
}

ReflectionRansacResult ReflectionRansac(const Points3& virtual_points,
                                        const Points3& target_points,
                                        const Correspondences& correspondences,
                                        const ReflectionRansacOptions& options) {
  ThrowIfInvalid(options.Validate());
  CheckCorrespondences(correspondences, virtual_points.cols(), target_points.cols());
  ReflectionRansacResult result;
  const Correspondences corr =
      FiniteCorrespondences(correspondences, virtual_points, target_points);
  const std::vector<int> finite_virtual = FiniteIndices(virtual_points);
  if (finite_virtual.empty()) {
    result.failure_reason = "no finite virtual points";
    return result;
  }
  if (FiniteIndices(target_points).empty()) {
    result.failure_reason = "no finite target points";
    return result;
  }
  if (corr.empty()) {
    result.failure_reason = "no (finite) correspondences";
    return result;
  }

  std::mt19937_64 rng(options.seed);
  const std::vector<int> subset = SeededSubset(finite_virtual, options.scoring_subset_size, rng);
  const KdTree tree(target_points);
  const double thr2 = options.inlier_threshold_m * options.inlier_threshold_m;
  const geometry::Plane prior = options.prior.Canonical();
  const double cos_max = std::cos(options.max_normal_deviation_rad);
  const int nc = static_cast<int>(corr.size());

  std::vector<Candidate> top;
  double best_corr_ratio = 0.0;
  long long needed = options.max_iterations;
  std::uniform_int_distribution<int> pick(0, nc - 1);
  int it = 0;
  for (; it < options.max_iterations && it < needed; ++it) {
    const auto [i, j] = corr[pick(rng)];
    const std::optional<geometry::Plane> hyp =
        geometry::PlaneFromCorrespondence(virtual_points.col(i), target_points.col(j));
    if (!hyp) {
      ++result.degenerate_samples;
      continue;
    }
    if (hyp->n.dot(prior.n) < cos_max || std::abs(hyp->d - prior.d) > options.max_offset_deviation_m) {
      ++result.rejected_by_prior;
      continue;
    }
    const Mat4 H = geometry::ReflectionMatrix(*hyp);
    const int min_score = MinScoreToEnterTop(top, options.rescore_top_k);
    const int score = CountInliers(H, virtual_points, subset, tree, thr2, std::max(min_score, 1));
    if (score < std::max(min_score, 1)) continue;
    PushCandidate(&top, options.rescore_top_k, Candidate{H, score, it});
    const double ratio =
        static_cast<double>(CorrespondenceInliers(H, virtual_points, target_points, corr, thr2,
                                                  nullptr).inliers) / nc;
    if (ratio > best_corr_ratio) {
      best_corr_ratio = ratio;
      needed = RequiredIterations(ratio, 1, options.confidence);
    }
  }
  result.iterations = it;
  if (top.empty()) {
    result.failure_reason = result.rejected_by_prior + result.degenerate_samples == it
                                ? "every hypothesis was rejected by the prior or degenerate"
                                : "no hypothesis had an inlier";
    return result;
  }

  // Rescore the best few on every finite virtual point.
  int best_full = -1;
  Mat4 best_H = top.front().T;
  for (const Candidate& c : top) {
    const int full = CountInliers(c.T, virtual_points, finite_virtual, tree, thr2, best_full + 1);
    if (full > best_full) {
      best_full = full;
      best_H = c.T;
    }
  }
  std::optional<geometry::ReflectionProjection> proj = geometry::NearestReflection(best_H);
  MIRRORCAL_CHECK(proj.has_value(), "a Householder matrix must project onto itself");
  geometry::Plane plane = proj->plane.Canonical();

  // Closed-form refits on the inlier correspondences (see the header for the derivation). A
  // refit is accepted only if it does not lose cloud inliers, so refinement cannot make the
  // RANSAC answer worse on the criterion RANSAC optimised.
  Correspondences inl;
  for (int r = 0; r < options.refine_iterations; ++r) {
    CorrespondenceInliers(geometry::ReflectionMatrix(plane), virtual_points, target_points, corr,
                          thr2, &inl);
    Points3 V(3, inl.size()), P(3, inl.size());
    for (std::size_t k = 0; k < inl.size(); ++k) {
      V.col(k) = virtual_points.col(inl[k].first);
      P.col(k) = target_points.col(inl[k].second);
    }
    const std::optional<geometry::Plane> refit = FitReflection(V, P);
    if (!refit) break;
    const int full = CountInliers(geometry::ReflectionMatrix(*refit), virtual_points,
                                  finite_virtual, tree, thr2, 0);
    if (full < best_full) break;
    const bool unchanged = (refit->n - plane.n).norm() < 1e-12 && std::abs(refit->d - plane.d) < 1e-12;
    plane = *refit;
    best_full = full;
    if (unchanged) break;
  }

  const Mat4 H = geometry::ReflectionMatrix(plane);
  const CorrespondenceFit fit =
      CorrespondenceInliers(H, virtual_points, target_points, corr, thr2, nullptr);
  result.success = true;
  result.plane = plane;
  result.inlier_count = best_full;
  result.inlier_ratio = static_cast<double>(best_full) / finite_virtual.size();
  result.correspondence_inliers = fit.inliers;
  result.correspondence_inlier_ratio = static_cast<double>(fit.inliers) / nc;
  result.correspondence_rms_m = fit.rms;
  return result;
}

namespace {

// Least-squares rigid motion (Umeyama without scale) mapping columns of S onto columns of T.
std::optional<Mat4> FitRigid(const Points3& S, const Points3& T) {
  if (S.cols() < 3) return std::nullopt;
  const Mat4 M = Eigen::umeyama(S, T, false);
  if (!M.allFinite()) return std::nullopt;
  return M;
}

}  // namespace

RigidRansacResult RigidRansac(const Points3& source_points, const Points3& target_points,
                              const Correspondences& correspondences,
                              const RigidRansacOptions& options) {
  ThrowIfInvalid(options.Validate());
  CheckCorrespondences(correspondences, source_points.cols(), target_points.cols());
  RigidRansacResult result;
  const Correspondences corr =
      FiniteCorrespondences(correspondences, source_points, target_points);
  const std::vector<int> finite_source = FiniteIndices(source_points);
  if (finite_source.empty()) {
    result.failure_reason = "no finite source points";
    return result;
  }
  if (FiniteIndices(target_points).empty()) {
    result.failure_reason = "no finite target points";
    return result;
  }
  if (corr.size() < 3) {
    result.failure_reason = "fewer than 3 (finite) correspondences";
    return result;
  }

  std::mt19937_64 rng(options.seed);
  const std::vector<int> subset = SeededSubset(finite_source, options.scoring_subset_size, rng);
  const KdTree tree(target_points);
  const double thr2 = options.inlier_threshold_m * options.inlier_threshold_m;
  const int nc = static_cast<int>(corr.size());
  const double s = options.edge_length_similarity;

  std::vector<Candidate> top;
  double best_corr_ratio = 0.0;
  long long needed = options.max_iterations;
  std::uniform_int_distribution<int> pick(0, nc - 1);
  Points3 S(3, 3), T(3, 3);
  int it = 0;
  for (; it < options.max_iterations && it < needed; ++it) {
    int k[3];
    k[0] = pick(rng);
    do k[1] = pick(rng); while (nc > 1 && k[1] == k[0]);
    do k[2] = pick(rng); while (nc > 2 && (k[2] == k[0] || k[2] == k[1]));
    for (int a = 0; a < 3; ++a) {
      S.col(a) = source_points.col(corr[k[a]].first);
      T.col(a) = target_points.col(corr[k[a]].second);
    }
    bool ok = true;
    for (int a = 0; a < 3 && ok; ++a) {
      const int b = (a + 1) % 3;
      const double ls = (S.col(a) - S.col(b)).norm();
      const double lt = (T.col(a) - T.col(b)).norm();
      ok = ls >= options.min_sample_edge_m && lt >= options.min_sample_edge_m && ls >= s * lt &&
           lt >= s * ls;
    }
    // Collinear samples do not fix the rotation about their line.
    if (ok) {
      const double area = (S.col(1) - S.col(0)).cross(S.col(2) - S.col(0)).norm();
      ok = area >= options.min_sample_edge_m * options.min_sample_edge_m;
    }
    if (!ok) {
      ++result.rejected_by_checker;
      continue;
    }
    const std::optional<Mat4> M = FitRigid(S, T);
    if (!M) {
      ++result.rejected_by_checker;
      continue;
    }
    const int min_score = MinScoreToEnterTop(top, options.rescore_top_k);
    const int score = CountInliers(*M, source_points, subset, tree, thr2, std::max(min_score, 1));
    if (score < std::max(min_score, 1)) continue;
    PushCandidate(&top, options.rescore_top_k, Candidate{*M, score, it});
    const double ratio = static_cast<double>(
                             CorrespondenceInliers(*M, source_points, target_points, corr, thr2,
                                                   nullptr).inliers) / nc;
    if (ratio > best_corr_ratio) {
      best_corr_ratio = ratio;
      needed = RequiredIterations(ratio, 3, options.confidence);
    }
  }
  result.iterations = it;
  if (top.empty()) {
    result.failure_reason = result.rejected_by_checker == it
                                ? "every sample was rejected by the edge-length checker"
                                : "no hypothesis had an inlier";
    return result;
  }

  int best_full = -1;
  Mat4 best = top.front().T;
  for (const Candidate& c : top) {
    const int full = CountInliers(c.T, source_points, finite_source, tree, thr2, best_full + 1);
    if (full > best_full) {
      best_full = full;
      best = c.T;
    }
  }
  // One least-squares refit on the inlier correspondences, kept if it loses no cloud inliers.
  Correspondences inl;
  CorrespondenceInliers(best, source_points, target_points, corr, thr2, &inl);
  if (inl.size() >= 3) {
    Points3 Si(3, inl.size()), Ti(3, inl.size());
    for (std::size_t k = 0; k < inl.size(); ++k) {
      Si.col(k) = source_points.col(inl[k].first);
      Ti.col(k) = target_points.col(inl[k].second);
    }
    if (const std::optional<Mat4> M = FitRigid(Si, Ti)) {
      const int full = CountInliers(*M, source_points, finite_source, tree, thr2, 0);
      if (full >= best_full) {
        best = *M;
        best_full = full;
      }
    }
  }
  const CorrespondenceFit fit =
      CorrespondenceInliers(best, source_points, target_points, corr, thr2, nullptr);
  result.success = true;
  result.T_target_source = best;
  result.inlier_count = best_full;
  result.inlier_ratio = static_cast<double>(best_full) / finite_source.size();
  result.correspondence_inliers = fit.inliers;
  result.correspondence_inlier_ratio = static_cast<double>(fit.inliers) / nc;
  result.correspondence_rms_m = fit.rms;
  return result;
}

}  // namespace mirrorcal::solvers
