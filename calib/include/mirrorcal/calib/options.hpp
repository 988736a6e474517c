#pragma once
/// @file options.hpp
/// The options of Calibrate, one struct per stage (calibrate.hpp lists the stages). Every field
/// has its unit in its comment; every struct has `std::string Validate() const` returning "" or
/// "<field path>: <reason>", nested structs prefixing their member name
/// ("ransac.inlier_m: must be > 0"; see mirrorcal/geometry/error.hpp). Calibrate rejects invalid
/// options with InputError("<options>", <field path>, <reason>).

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace mirrorcal::calib {

enum class Method {
  kConstrained,  ///< mirror-plane model + tilt radius (default)
  kRigid,        ///< the paper's: rigid 6-DOF correction, projected to a reflection
};
enum class PointSelection {
  kStaticSurfaces,  ///< every surface seen in both views: robot, boxes, floor (default)
  kRobotOnly,       ///< the paper's: above CalibrationProblem::height_threshold_m, both views
};

/// Stages 1-2: the split of the tilted scans at the nominal mirror, and the points kept.
struct SelectionOptions {
  double split_margin_m = 0.06;         ///< ambiguous band around the nominal mirror edges (m)
  double max_range_m = 6.0;             ///< ignore returns farther than this (m)
  /// Point budgets after subsampling (every k-th point, which keeps the noise zero-mean):
  int max_target_points = 30000;        ///< floor points of the direct (target) cloud
  int max_source_points = 8000;         ///< floor points per virtual / tilted-direct cloud
  int max_structure_points = 15000;     ///< points above the floor per source cloud (target: 2x)
  /// Budget divisor of the coarse first pass that feeds RANSAC and ICP (its estimate then
  /// selects the points of the joint solve). Its target is every k-th of the full target.
  int coarse_budget_divisor = 4;
  double floor_band_m = 0.02;           ///< |height| below this counts as floor (m)
  int normal_neighbours = 12;           ///< k for PCA normals of the feature clouds
  double normal_radius_m = 0.025;       ///< support radius of the residuals' normals (m)
  /// Points whose neighbourhood spreads more than this along its normal are dropped (edges,
  /// corners, clutter; ~radius/4 across an edge, ~sigma on a noisy plane) (m).
  double max_normal_spread_m = 0.005;

  std::string Validate() const;
};

/// Stage 3 of the constrained method: FPFH matches + 1-point reflection RANSAC.
struct RansacInitOptions {
  bool enabled = true;                  ///< false: start from the nominal mirror
  double fpfh_voxel_m = 0.03;           ///< cloud resolution for features (m)
  double fpfh_radius_m = 0.15;          ///< FPFH support radius (m)
  /// Fewer mutual feature matches than this: use every source point's nearest feature instead.
  int min_mutual_matches = 30;
  int iterations = 3000;                ///< hypotheses drawn at most
  double inlier_m = 0.03;               ///< inlier distance (m)
  double max_displacement_rad = 0.5;    ///< prior: hypotheses farther from nominal are rejected
  double max_shift_m = 0.25;            ///< prior on |d - d_nominal| (m)

  std::string Validate() const;
};

/// Stage 4: the reflection ICP (solvers::ReflectionIcp) run from each start of the start
/// search. It only has to bring the joint solve into its basin with the right association.
struct IcpOptions {
  int max_iterations = 40;              ///< per start
  double initial_gate_m = 0.06;         ///< first correspondence gate (m)
  double min_gate_m = 0.008;            ///< the gate never shrinks below this (m)
  double gate_residual_factor = 4.0;    ///< gate = max(min_gate, factor * robust scale)
  double huber_m = 0.004;               ///< Huber threshold of the residuals (m)
  /// Pairs whose normals disagree by more are not associated (rad); also used by the start
  /// search's support counts.
  double max_normal_angle_rad = 0.7;
  /// Stop when the update of the normal / offset is below these (rad / m): 1e-5 (0.0006 deg,
  /// 0.01 mm) is far below what the joint solve needs, and tighter tolerances never end on
  /// noisy data (the gated pair set changes every iteration).
  double convergence_rotation_rad = 1e-5;
  double convergence_offset_m = 1e-5;

  std::string Validate() const;
};

/// Stage 4: where the reflection ICP starts and how its result is checked (start_search.hpp
/// explains the minima these searches avoid). Angles of the user-facing grids are in degrees.
struct StartSearchOptions {
  /// Start ICP from the nominal plane too (besides the RANSAC plane): RANSAC counts mostly floor
  /// inliers, which cannot tell neighbouring minima apart.
  bool nominal_start = true;
  /// Radius of the structure-support count: a virtual point supports a plane when it lands
  /// within this of the direct surface with a compatible normal (m). ~3 sigma of the direct
  /// scan's noise at 2 m, far below the few-cm spacing of the wrong minima.
  double support_radius_m = 0.01;
  /// A start with no pair within the ICP's first gate: multiply the gate by this and retry ...
  double gate_widening_factor = 2.0;
  /// ... up to this many attempts in all, while no start has succeeded (afterwards a far start
  /// would only spend its iteration budget at a wide gate).
  int gate_attempts = 3;

  /// Tip scan about the mirror's horizontal axis, run when no ICP start reached the surface
  /// (a mirror tipped far up or down: the nominal plane tilts the reflected floor by twice the
  /// tip). Every point counts (the floor sees a tip).
  int tip_scan_samples = 600;           ///< virtual points scored per grid cell (every k-th)
  /// Probes around the best plane, one round = shifts along the normal and turns about the
  /// mirror's vertical axis through its centre; a probe that beats the best is polished by ICP.
  int probe_rounds = 3;                 ///< a round that finds nothing better ends the search
  std::vector<double> probe_shifts_m = {-0.08, -0.06, -0.04, -0.02, 0.02, 0.04, 0.06, 0.08};
  std::vector<double> probe_turns_deg = {-6.0, -4.5, -3.0, -1.5, 1.5, 3.0, 4.5, 6.0};
  /// Turn/shift scan about the mirror's vertical axis, run in a probe round when less than this
  /// share of the structure supports the best plane (right solutions on the default cell:
  /// 28-100 %, by how much of the structure the tilted views see).
  double turn_scan_below_support = 0.4;
  int turn_scan_min_structure = 50;     ///< ... and at least this many structure points exist
  int turn_scan_samples = 300;          ///< structure points scored per grid cell (every k-th)

  /// A (turn, shift) grid of planes about an axis in the mirror plane: turns of `turns` x
  /// `turn_step_deg` each side, shifts of `shifts` x `shift_step_m` each side, scored by the
  /// support within `radius_m`.
  struct Grid {
    double turn_step_deg = 1.0;
    int turns = 20;
    double shift_step_m = 0.02;
    int shifts = 25;
    double radius_m = 0.03;
    std::string Validate() const;
  };
  /// Coarse grid of both scans: +-20 deg x +-50 cm. The shift range is wide because the plane
  /// a scan starts from can be far off at the pivot (32 cm after a 15 deg turn with +50 mm).
  Grid coarse_grid = {1.0, 20, 0.02, 25, 0.03};
  /// Fine grid around the coarse winner: +-1 deg x +-2 cm at half the coarse steps.
  Grid fine_grid = {0.5, 2, 0.01, 2, 0.02};

  std::string Validate() const;
};

/// Stages 5-6: the joint Ceres solve over (n, d, r), its association rounds and covariance.
struct NlsOptions {
  /// Gate of the first association (m): half the ICP's first gate, once ICP has brought the
  /// association into the basin.
  double initial_gate_m = 0.03;
  double min_gate_m = 0.008;            ///< the gate never shrinks below this (m)
  double gate_residual_factor = 4.0;    ///< next gate = factor x robust residual scale (MAD)
  double huber_m = 0.004;               ///< Huber threshold of the residuals (m)
  double max_normal_angle_rad = 0.7;    ///< normal-compatibility test of the associations (rad)
  /// Pairs on the structure whose source point lies farther from its direct-scan sample along
  /// the sample's tangent plane than this x the sample's spacing (the distance to its nearest
  /// neighbour) are not associated; 0 = no such test (the default). Such a point is past the
  /// edge of what the direct view sampled (the far side of a link, beside a silhouette), where
  /// the tangent plane is an extrapolation that is one-sided on curved links: on noise-free
  /// captures these pairs had mean residuals of -0.4 to -1.4 mm at 2-8 mm from their samples and
  /// biased the offset by +0.2-0.3 mm; 0.75 removed most of it (docs/accuracy.md, "Over varied
  /// scenes"). With noise the test also drops good pairs (their noise moves them along the
  /// surface) and the rounds' error grew (30 noisy scenes: median 0.0081 -> 0.0109 deg), while
  /// stage 7 (DenseOptions) removes the bias by itself: so it is off unless stage 7 is.
  double tangential_gate_factor = 0.0;
  int max_outer_iterations = 6;         ///< association / Ceres solve rounds
  /// The rounds have converged when the state moves less than this between two rounds
  /// (|PlaneMinus| + |delta r|, rad + m).
  double convergence_step = 1e-7;
  /// With stage 7 after them (DenseOptions::enabled), the rounds end once a round moves the
  /// state by less than this (rad + m: 0.003 deg or 0.05 mm), well below what stage 7 resolves
  /// and re-pairs from anyway; past it the rounds only wander by the re-association's noise,
  /// one Ceres solve each (docs/accuracy.md, "Where the time goes", session 13: 30 grid scenes
  /// with and without noise gave the same errors with three rounds as with six).
  double dense_handover_step = 5e-5;
  int ceres_max_iterations = 30;        ///< per Ceres solve
  double ceres_function_tolerance = 1e-10;   ///< Ceres' relative cost decrease tolerance
  double ceres_parameter_tolerance = 1e-10;  ///< Ceres' relative step tolerance
  /// r counts as unobservable (and is held at its prior) when its std exceeds this: 3 sigma
  /// must stay within the 0.5 mm accuracy goal (m).
  double radius_max_std_m = 0.00015;

  std::string Validate() const;
};

/// Stage 7 of the constrained method: the dense refinement. The association rounds (stage 5)
/// use a few tens of thousands of subsampled points; a capture holds 0.2-0.6 M virtual points
/// that overlap the direct surface, and the estimate's variance falls with their number. From
/// the rounds' estimate, every point of every tilted scan is paired with the point of the FULL
/// direct scan seen in its direction (solvers::ProjectiveIndex::NearestInDirection), whose
/// tangent plane comes from its neighbours in the direct scan, and the model is solved again by
/// Gauss-Newton with fixed pairs (analytic Jacobians, Huber weights), re-associating `rounds`
/// times. Its estimate replaces the rounds' only when its own figure for the normal's std is
/// below the rounds' (a mirror tipped far up shows mostly surfaces that the direct view sees
/// near range steps, which stage 7 does not pair: it then has less to go on than the rounds).
/// Stage 7's anchor of a direct point's tangent plane, m . x = offset.
enum class SurfaceAnchor {
  /// Through q itself: q's range noise enters every residual paired with it, at full size.
  kPoint,
  /// Through the mean of q's window: the noise averages over the window, but on a curved
  /// surface (the robot's links) the mean lies inside it, a bias of a tenth of a millimetre in
  /// the mirror's offset (noise-free scenes: worst 0.16 mm against the point's 0.024 mm).
  kMean,
  /// Through the quadric fitted to q's window, evaluated at q: unbiased on surfaces of
  /// constant curvature, and the noise of a 6-parameter fit to ~25 points.
  kQuadric,
};

/// Stage 7's estimate of a direct point's tangent plane from its window.
enum class SurfaceFit {
  /// PCA of the window's points (then SurfaceAnchor's quadric in the PCA frame), the fit
  /// before. The range noise moves each point along its ray, so on a surface seen at an angle
  /// the points are smeared along the ray as well as across it: the PCA plane turns toward the
  /// ray by ~sigma^2 / spread^2 (errors in variables). Measured, that did not move the mirror
  /// (grid scene 0, noise on the direct scan only: 0.0050 deg with PCA, 0.0045 with
  /// kInverseDepth, both before the Jacobian fix; docs/accuracy.md, "Why stage 7 stayed at
  /// twice the bound").
  kPca,
  /// Least squares in inverse depth: in the frame of q's ray (unit d, normal to it t1, t2) a
  /// point p has depth z = p . d along the ray and direction coordinates a = p . t1 / z,
  /// b = p . t2 / z, exact (the noise is along the ray). A plane w . p = 1 is
  /// 1 / z = w0 + w1 a + w2 b (w = w0 d + w1 t1 + w2 t2): linear in coefficients with exact
  /// regressors, so the fit has no errors-in-variables bias; a, b squared and crossed add the
  /// curvature (6 terms from 9 points on, else the plane). The tangent plane at q's ray is the
  /// linear part: normal -w / |w|, and with the kQuadric anchor offset -1 / |w| (the fit at q's
  /// ray).
  kInverseDepth,
};

struct DenseOptions {
  bool enabled = true;                  ///< false: the estimate of stage 5 is final
  int rounds = 2;                       ///< associations (each followed by a solve)
  int iterations = 1;                   ///< Gauss-Newton iterations per round
  /// Pair gate (m): factor x 1.4826 MAD of the rounds' residuals, at least min_gate_m.
  double gate_residual_factor = 4.0;
  double min_gate_m = 0.004;
  /// The tangent plane of a direct point: fitted (surface_fit) to the points within
  /// +-normal_half_bins bins of it (about a pixel each), at least min_normal_points of them.
  int normal_half_bins = 2;
  int min_normal_points = 6;
  /// Direct points with a range step of more than step_jump_m (m) within +-step_half_bins bins
  /// are not paired: their tangent plane ends at the step (a silhouette, a box edge), and the
  /// points seen through the mirror just past it (the far side of a link, a box side the
  /// direct view cannot see) would pair with it and pull one way.
  int step_half_bins = 2;
  double step_jump_m = 0.02;
  /// Where the tangent plane of a direct point q is anchored (its normal is fitted to the
  /// +-normal_half_bins window either way, see surface_fit): see SurfaceAnchor.
  SurfaceAnchor anchor = SurfaceAnchor::kQuadric;
  /// How the tangent plane's normal (and the quadric anchor) is fitted: see SurfaceFit.
  SurfaceFit surface_fit = SurfaceFit::kInverseDepth;
  /// The Gauss-Newton Jacobian's normal: the plane fitted (inverse depth) to the +-this many
  /// bins about q, points across a range step left out; 0 = the residual's own normal. Each
  /// round re-pairs every point with the direct point in its direction, so the residual sees
  /// only the motion along the surface's normal at the scale of a pixel; a 5x5 window's normal
  /// is off by degrees on a noisy far floor, and with it in the Jacobian a step "sees" the
  /// tangential slide of the floor's points, information that the re-paired residual does not
  /// hold: the steps shrink and two rounds stayed near their start (with noise on the direct
  /// scan only, grid scene 0 erred 0.0044 deg after 2 rounds, 0.0016 after 8; docs/accuracy.md,
  /// "Why stage 7 stayed at twice the bound"). The residual keeps the local plane.
  int jacobian_half_bins = 4;
  /// As NlsOptions::tangential_gate_factor, against the full scan's spacing, measured at the
  /// point's ray foot on its partner's tangent plane (where its own range noise does not move it;
  /// at the point itself the gate cut the residual's noise: docs/accuracy.md, "The pairs chosen
  /// by the noise").
  double tangential_gate_factor = 0.75;
  /// Every k-th point seen directly in the tilted views (they constrain r only, and a quarter of
  /// them fix it to a few micrometres; the virtual points are all used).
  int tilted_direct_stride = 4;
  /// The covariance's clusters: tiles of this many bins (pixels) square of the direct image.
  int cluster_tile_bins = 16;
  /// Each residual's weight, 1 / its predicted variance under the sensor's range-noise model
  /// sigma(L) = sigma_2m (L / 2 m)^p (datasets::SensorConfig::Sigma; the range noise moves a
  /// point along its ray): var e = (sigma(|v|) m . u)^2 + weight_direct_share (sigma(|q|) m . d)^2,
  /// |v| the tilted-view point's optical path (through the mirror: the path via the mirror), u
  /// its ray in B, q the direct point, d its ray, m the tangent plane's normal. sigma_2m cancels
  /// (the estimate and the sandwich covariance do not depend on the weights' scale), so only the
  /// exponent p is needed: 2 for the quadratic model (triangulation sensors, the simulator's
  /// default), 1 for the linear one; 0 weights every residual alike (Huber only, as before).
  /// The reflection paths are longer than the direct ones: their variances differ by up to ~20x
  /// (docs/accuracy.md, "Stage 7 weighted"). Unset (the default): the sensor's own exponent,
  /// CalibrationProblem::range_noise_exponent (the cell's sensor.range_noise_exponent, or its
  /// noise model's); set, it overrides the sensor's.
  std::optional<double> weight_range_exponent;
  /// The direct point's share of its range variance in the residual: the tangent plane's
  /// offset is a quadric fitted over the +-normal_half_bins window (anchor kQuadric), whose value
  /// at the centre of a full 5x5 window has 0.15 of one sample's variance; in [0, 1].
  double weight_direct_share = 0.25;

  std::string Validate() const;
};

/// The model check after stage 7 (ModelMisfit in calibrate.hpp; docs/accuracy.md, "Model
/// misfit"), on by default. A statistic flags a misfit when it is significant (|z| > z_limit
/// against its jackknife std) AND large enough to matter: the calibration's first-order shift
/// it implies exceeds a minimum effect (below). Significance alone flags noise-free captures,
/// whose jackknife std shrinks with the noise while the estimator's discretisation structure
/// does not; size alone flags noise.
struct MisfitOptions {
  bool enabled = true;
  /// Significance: a tested statistic's |value / std| beyond this. Clean captures with noise
  /// reach |z| ~6 over the tested statistics (docs/accuracy.md).
  double z_limit = 6.0;
  /// Size: the minimum effect, the shift of the calibration (MisfitTerm::shift_*) below which a
  /// significant statistic is not a misfit. Half the accuracy targets (docs/accuracy.md: median
  /// rotational error 0.03 deg, median translational error 1 mm, |r error| 0.5 mm): a
  /// departure that moves the calibration by less leaves the other half of the error budget
  /// to the noise (clean captures: worst 0.021 deg / 0.49 mm) and the calibration within
  /// target; one that moves it by more, unmodelled, spends the budget on a bias the reported
  /// std does not contain. 0 turns the size test off (significance alone).
  double min_rotation_deg = 0.015;
  double min_translation_mm = 0.5;
  double min_radius_mm = 0.25;
  /// Jackknife groups: tiles of tile_bins x tile_bins bins of the direct image's projective
  /// index (stage 7's bins); each deletes one tile's pairs.
  int tile_bins = 64;
  /// Fewer groups: the check is not computed (a jackknife over few groups is no std).
  int min_groups = 8;
  /// The floor-tilt statistic's jackknife: runs of consecutive direct points (image rows).
  int floor_blocks = 64;
  /// The statistics that enter the verdict, by family: "tilts" (the reflection scans' own
  /// refits of (n, d, r) against each other), "surfaces" (the virtual points on the floor and
  /// off it refit (n, d, r) apart, against each other), and the one-effect-at-a-time terms range_bias,
  /// range_scale, tilt_axis_x, tilt_axis_z, encoder_offset, mirror_bow_height,
  /// mirror_bow_width, mirror_glass, and floor_tilt_about_y (the direct scan's floor leaning
  /// about the tilt axis: an encoder zero offset), and free_space_in_front (against
  /// max_free_space_in_front_percent, not a z). The others are reported, not judged:
  /// encoder_offset's column is nearly a turn of the mirror (|z| ~ 10 on clean captures),
  /// range_scale's nearly the offset's.
  std::vector<std::string> tested = {"tilts", "surfaces", "tilt_axis_x", "tilt_axis_z", "range_bias",
                                     "mirror_bow_height", "mirror_bow_width", "mirror_glass",
                                     "floor_tilt_about_y", "free_space_in_front"};
  /// The surfaces' split ("surfaces" family): a virtual point's pair is on the floor when its
  /// direct point lies within this of the cell's floor (m), (0, 0.5].
  double floor_band_m = 0.01;
  /// The glass term's shape: a sheet of this phase and group index (soda-lime glass 1.5).
  double glass_refractive_index = 1.5;
  double glass_group_index = 1.5;
  /// The free-space statistic free_space_in_front (%; the free-space gate's share of judged
  /// virtual points in front of the direct surface, no std): a misfit above this, in (0, 100].
  /// It sees the structure stage 7 dropped, which no pair statistic can: a 4 mm glass unknown
  /// to the cell reads 3.5-5.5 % on the grid scenes it moves the minimum on, clean captures
  /// 0.00 %, the absorbed departures at most 0.31 % (flying pixels); the limit is about their
  /// geometric mean (docs/accuracy.md, "Model misfit"). Tested when "free_space_in_front" is in
  /// `tested`.
  double max_free_space_in_front_percent = 1.0;

  std::string Validate() const;
};

/// Method::kRigid, the paper's method (rigid.cpp): Open3D's global registration of the robot
/// clouds as in Open3D's tutorial, every length a multiple of the voxel: normals 2, FPFH 5,
/// RANSAC 1.5 voxels on the voxel clouds, point-to-plane ICP 0.4 voxel on the full clouds.
/// bench/peers/open3d_paper_baseline.py runs the same values in Open3D.
struct RigidOptions {
  double voxel_m = 0.005;               ///< voxel grid of the feature clouds (m)
  double normal_radius_m = 0.01;        ///< PCA normals: neighbours within this (m) ...
  int normal_max_neighbours = 30;       ///< ... at most this many
  double fpfh_radius_m = 0.025;         ///< FPFH support radius (m)
  /// Fewer mutual feature matches than this: every source point's nearest feature instead
  /// (Open3D's mutual filter falls back below 3 x the sample size).
  int min_mutual_matches = 9;
  int ransac_iterations = 100000;       ///< 3-point hypotheses drawn at most (Open3D's default)
  double ransac_confidence = 0.999;     ///< early termination, in (0, 1]
  double ransac_inlier_m = 0.0075;      ///< correspondence distance of RANSAC (m)
  double ransac_edge_similarity = 0.9;  ///< Open3D's edge-length checker, in [0, 1]
  double icp_max_correspondence_m = 0.002;  ///< ICP's fixed correspondence distance (m)
  int icp_max_iterations = 30;          ///< Open3D's default
  /// Acceptance of the reported reflection (rigid.cpp, gates.hpp). Its fitness: of the virtual
  /// points above the height threshold under the REPORTED plane, the share within
  /// evaluation_distance_m (m) of a direct robot point ...
  double evaluation_distance_m = 0.0075;
  /// ... must reach this. Right answers: 0.8-0.9 on the simulated default cell, 0.39-0.43 on
  /// the synthetic test cell (whose direct view misses every face turned to the mirror); wrong
  /// ones: below 0.05 on both.
  double min_fitness = 0.2;
  /// A pure displacement of the mirror makes the registered T H_nominal a reflection; the
  /// projection discards a rotation about the mirror normal and a glide along the plane. Right
  /// answers leave up to ~0.3 deg and ~8 mm (the robot slides along its links); reject beyond
  /// this rotation (rad) ...
  double max_projection_rotation_rad = 2.0 * 3.14159265358979323846 / 180.0;
  /// ... or this translation (m).
  double max_projection_translation_m = 0.05;

  std::string Validate() const;
};

/// Acceptance gates shared by both methods (gates.hpp).
struct GateOptions {
  int min_overlap_points = 150;         ///< fewer matched virtual points: fail (no overlap)
  double max_residual_rms_m = 0.010;    ///< larger final RMS: fail (m)
  /// Fewer matched virtual points among the selected ones: fail. Only a coarse gate: how many
  /// virtual points have a direct counterpart depends on the scene's occlusions (60-95%), so it
  /// cannot tell a wrong local minimum (~60-75% on the simulated cell) from a right solution.
  double min_inlier_ratio = 0.15;
  /// Fewer of the virtual points above the floor within support_radius_m of the direct surface
  /// after the start search: fail (a wrong minimum; checked when there are >=
  /// min_overlap_points such points; constrained method). A coarse net only: right solutions on
  /// the default cell have 3-100 % (a mirror tipped up sees mostly the sides of the robot and
  /// boxes that the direct view cannot).
  double min_structure_support = 0.02;
  /// The free-space gate (constrained method, after the refinement): the virtual points mapped
  /// to real space by the estimate, along the direct rays nearest to them, are consistent with
  /// the direct surface (within free_space_gate_m), behind it (occluded: not counted) or in
  /// front of it, in space the direct scan saw empty. More than this share of in-front points
  /// among the consistent and in-front ones: fail (a wrong plane). Checked when at least
  /// min_overlap_points points are judged. See docs/accuracy.md, "The basin's corners", for the
  /// shares measured on right and wrong planes.
  double max_free_space_contradiction = 0.35;
  double free_space_gate_m = 0.03;      ///< consistent within this of the direct range (m)

  std::string Validate() const;
};

struct CalibrationOptions {
  Method method = Method::kConstrained;
  PointSelection selection = PointSelection::kStaticSurfaces;
  bool estimate_radius = true;          ///< estimate r (held at its prior if unobservable)
  bool use_direct_in_tilted = true;     ///< use points seen directly in tilted views (constrain r)
  /// Estimate the tilt encoder's zero offset from the floor seen in the direct scan (see
  /// EstimateEncoderOffset); off: the offset is the nominal 0.
  bool estimate_encoder_offset = false;

  SelectionOptions select;              ///< stages 1-2
  RansacInitOptions ransac;             ///< stage 3 (constrained)
  IcpOptions icp;                       ///< stage 4 (constrained)
  StartSearchOptions start;             ///< stage 4 (constrained)
  NlsOptions nls;                       ///< stages 5-6 (constrained)
  DenseOptions dense;                   ///< stage 7 (constrained)
  MisfitOptions misfit;                 ///< the model check after stage 7
  RigidOptions rigid;                   ///< Method::kRigid
  GateOptions gates;                    ///< acceptance, both methods

  int threads = 2;                      ///< worker threads; results do not depend on it
  std::uint64_t seed = 1;               ///< RANSAC's random draws

  std::string Validate() const;
};

}  // namespace mirrorcal::calib
