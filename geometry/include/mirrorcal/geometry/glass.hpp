#pragma once
/// @file glass.hpp
/// Second-surface (glass) mirrors: the reflecting layer lies behind a glass sheet whose front
/// face is the mirror plane the calibration estimates. A return through the glass is displaced
/// from the first-surface reflection at the front face; SecondSurfaceOffset is that
/// displacement in the virtual (mirror-image) space, so that
/// H_m (measured_virtual + offset) = real hit, with H_m the front face's Householder reflection.

#include <optional>
#include <string>

#include "mirrorcal/geometry/types.hpp"

namespace mirrorcal::geometry {

/// A glass sheet in front of the reflecting layer (a mirror's datasheet values). thickness_m = 0
/// is a first-surface mirror (no correction).
struct MirrorGlass {
  double thickness_m = 0.0;       ///< glass thickness (metres), in [0, 0.05]; 0 = first-surface
  double refractive_index = 1.5;  ///< phase index n (Snell's law), in [1, 3]
  double group_index = 1.5;       ///< group index n_g (time of flight in the glass), in [1, 3]
  /// The datasheet's thickness tolerance (metres, +-, in [0, 0.01]); empty: EN 572-2's for
  /// float glass of `thickness_m` (ThicknessTolerance). 0: the thickness is known exactly
  /// (measured). The calibration propagates it into its covariance.
  std::optional<double> thickness_tolerance_m;

  /// True for a second-surface mirror (thickness > 0).
  bool enabled() const { return thickness_m > 0.0; }
  /// The +- tolerance of thickness_m (metres): thickness_tolerance_m when given, else EN 572-2
  /// (float glass, Table 1): +-0.2 mm up to 6 mm nominal, +-0.3 mm for 8-12 mm, +-0.5 mm for
  /// 15 mm, +-1 mm for 19 and 25 mm (thicknesses between two classes take the thicker class's).
  double ThicknessTolerance() const;
  /// The standard deviation of the thickness (metres): the tolerance band read as a uniform
  /// distribution, ThicknessTolerance() / sqrt(3). 0 for a first-surface mirror.
  double ThicknessStd() const;
  /// Empty when valid, else "<field>: <reason>" with the field as named in the cell file
  /// (thickness_mm, refractive_index, group_index, thickness_tolerance_mm).
  std::string Validate() const;
};

/// The displacement Delta (metres, the frame of `ray_dir` and `normal`) to add to a virtual
/// point measured along the unit ray direction `ray_dir` through a second-surface mirror whose
/// front face has the unit normal `normal` (either sign), so that reflecting
/// measured + Delta about the front face gives the real hit:
///
///   Delta = 2 (t / cos_t) [ (1 / n) (u - (n_f.u) n_f) - n_g u ],
///   cos_i = |n_f.u|,  cos_t = sqrt(1 - (1 - cos_i^2) / n^2).
///
/// Depends on the front face's normal only, not on its offset. Non-finite only for n = 1 at
/// exactly grazing incidence (a ray that never enters the glass). glass.thickness_m = 0 gives
/// zero. The derivation is in glass.cpp.
Vec3 SecondSurfaceOffset(const Vec3& ray_dir, const Vec3& normal, const MirrorGlass& glass);

/// The virtual point seen from the optical centre `origin` at `measured_virtual`, corrected for
/// the glass: measured_virtual + SecondSurfaceOffset((measured_virtual - origin) normalised,
/// normal, glass). All in one frame. The origin itself is returned unchanged.
Vec3 CorrectSecondSurface(const Vec3& origin, const Vec3& measured_virtual, const Vec3& normal,
                          const MirrorGlass& glass);

}  // namespace mirrorcal::geometry
