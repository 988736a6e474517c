#pragma once
/// @file score.hpp
/// How well a GIVEN calibration explains a capture, without estimating anything: the drift check
/// and the verification gate of the nightly job (recalibrate.hpp) are built on it.
///
/// The capture is split at the calibration's own mirror (the nominal rectangle moved onto the
/// calibrated plane), selected and subsampled as stage 2 of Calibrate does with the calibration
/// as the estimate, and every virtual and tilted-direct point is associated with the direct
/// scan under the calibration (the same AssociateAll as the joint solve). Reported:
///  - the point-to-surface residuals of those pairs (rms, median, p95);
///  - the inlier ratio: matched / selected virtual points (GateOptions::min_inlier_ratio);
///  - the structure support: of the virtual points the calibration maps above the floor, the
///    share that lands within support_radius_m of the direct surface with a compatible normal
///    (the figure of Calibrate's structure-support gate; the floor alone cannot tell a shift
///    along the normal or a turn about the vertical from the right plane, the structure can);
///  - a drift estimate ("pull"): a few rounds of association and one joint solve (NlsOptions,
///    r held) with the pairs fixed, started at the calibration; how far (n, d) moves. Residual statistics are blunt near a
///    good calibration (the gate clips them); the step says in which direction and how far the
///    data pull the plane.

#include <string>

#include "mirrorcal/calib/calibrate.hpp"

namespace mirrorcal::calib {

struct ScoreOptions {
  double gate_m = 0.01;            ///< association gate of the scored pairs (m)
  double support_radius_m = 0.01;  ///< structure-support radius (m), as StartSearchOptions'
  bool estimate_step = true;       ///< run the drift estimate ("step")
  /// Rounds of the drift estimate: associate under the latest plane (gate_m), one joint solve
  /// with those pairs fixed. One round under-reads a pull of more than a few millimetres (the
  /// pairs were gated at the old plane); three follow it most of the way.
  int step_rounds = 3;
  /// Judge the calibration's virtual points against the space the direct scan saw empty (the
  /// free-space gate's counts, gates.hpp): ~20 k points and the full direct scan's index.
  bool free_space = true;

  /// "" or "<field>: <reason>".
  std::string Validate() const;
};

struct CalibrationScore {
  bool ok = false;                 ///< false: too little data to score (see message)
  std::string message;             ///< why not ok ("" when ok)
  int virtual_selected = 0;        ///< selected virtual points
  int virtual_matched = 0;         ///< of them, matched within gate_m
  int pairs = 0;                   ///< residual pairs (virtual + tilted direct)
  double inlier_ratio = 0.0;       ///< virtual_matched / virtual_selected
  double residual_rms_m = 0.0;
  double residual_median_m = 0.0;
  double residual_p95_m = 0.0;
  int structure_points = 0;        ///< virtual points mapped above the floor band
  int structure_supported = 0;     ///< ... landing on the direct surface
  double structure_support = 0.0;  ///< structure_supported / structure_points (0 when none)

  /// The free-space gate's figures under the calibration (ScoreOptions::free_space): of the
  /// virtual points the direct view can judge (consistent with its surface or in front of it),
  /// the share in front, i.e. in space the direct scan saw empty; points at a hole of the
  /// direct scan are not judged (counted apart). Calibrate fails a plane above
  /// GateOptions::max_free_space_contradiction.
  int free_space_judged = 0;
  double free_space_contradiction = 0.0;
  int free_space_at_hole = 0;

  bool step_ok = false;            ///< the one-step solve ran and is usable
  geometry::Plane step_plane;      ///< its plane (canonical)
  double step_normal_rad = 0.0;    ///< angle between the calibration's and the step's normal
  double step_offset_m = 0.0;      ///< |d_step - d|
};

/// Scores the calibration (plane in B, tilt radius radius_m) on `problem` (its nominal mirror
/// gives the rectangle's extent; its nominal tilt is ignored in favour of radius_m). Throws
/// InputError for invalid options or an invalid problem; too little data is a score with
/// ok = false.
CalibrationScore ScoreCalibration(const CalibrationProblem& problem, const geometry::Plane& plane,
                                  double radius_m, const CalibrationOptions& options = {},
                                  const ScoreOptions& score = {});

/// The nominal rectangle moved onto `plane`: turned by the smallest rotation that takes its
/// normal to the plane's (the plane's sign chosen to face the same way), its centre projected
/// onto the plane. What the split of a scan at a calibrated mirror uses.
geometry::MirrorRectangle RectangleOnPlane(const geometry::MirrorRectangle& nominal,
                                           const geometry::Plane& plane);

}  // namespace mirrorcal::calib
