#pragma once
/// @file features.hpp
/// FPFH descriptors (Rusu et al., "Fast Point Feature Histograms (FPFH) for 3D registration",
/// ICRA 2009) and nearest-neighbour matching in feature space, the correspondence source of the
/// RANSAC initialisers (ransac.hpp). PCL computes the histograms behind this Eigen-only
/// interface.
///
/// FPFH is invariant to rigid motions but NOT to reflections: the Darboux frame uses a cross
/// product, so the angle theta changes sign in a mirror image. Virtual (mirror) clouds must be
/// pre-reflected with a nominal mirror before their features are compared with real ones
/// (docs/conventions.md, "Mirror planes").

#include <string>
#include <utility>
#include <vector>

#include "mirrorcal/geometry/types.hpp"

namespace mirrorcal::solvers {

struct FpfhOptions {
  /// Support radius of the histograms (metres); PCL uses it for both the SPFH and the FPFH
  /// neighbourhoods. Must be > 0 and finite.
  double radius_m = 0.10;
  /// Worker threads (>= 1). Each point's histogram is computed independently, so the result does
  /// not depend on this value.
  int threads = 1;
  /// Add the point's own SPFH to the weighted sum of its neighbours' SPFH, as in Rusu et al.'s
  /// Eq. (4) and Open3D's compute_fpfh_feature (each sub-histogram then sums to 200). PCL leaves
  /// it out (false, each sums to 100). The own term makes features of smooth, curved surfaces
  /// more distinctive: on the robot clouds of the paper's method Open3D's definition finds ~3x
  /// the mutual matches of PCL's on the same points and normals.
  bool own_spfh = false;

  /// "" or "<field>: <reason>" for the first field out of range (geometry/error.hpp).
  std::string Validate() const;
};

/// One 33-bin FPFH histogram per column (three 11-bin sub-histograms, each summing to 100).
using Features = Eigen::Matrix<float, 33, Eigen::Dynamic>;

/// FPFH of every column of `points` with the given (unit, consistently oriented) `normals`.
/// Points or normals that are not finite, and points whose histogram is undefined (no neighbour
/// within the radius, or a non-finite result from PCL), get an all-zero column and
/// `(*valid)[i] = false`. All-zero columns are ignored by MatchFeatures.
/// @param points 3 x N, metres.
/// @param normals 3 x N unit normals (same N as points; throws LogicError otherwise).
/// @param options validated with Validate(); out of range throws InputError("<options>", field).
/// @param valid optional, receives N flags.
Features ComputeFpfh(const Points3& points, const Points3& normals, const FpfhOptions& options,
                     std::vector<bool>* valid = nullptr);

/// Nearest neighbour in feature space (L2, exact kd-tree search) of every valid (non-zero)
/// source column among the valid target columns. Returns (source index, target index) pairs
/// sorted by source index. With `mutual_filter`, a pair is kept only when the source column is
/// also the nearest neighbour of its target column among the source columns. Deterministic,
/// and the same for any number of `threads` (they share the queries).
std::vector<std::pair<int, int>> MatchFeatures(const Features& source, const Features& target,
                                               bool mutual_filter, int threads = 1);

}  // namespace mirrorcal::solvers
