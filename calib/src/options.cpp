// Validate() of the calibration options (options.hpp): the first out-of-range field, by its
// path, or "".
#include "mirrorcal/calib/options.hpp"

#include <cmath>
#include <sstream>

#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/limits.hpp"

namespace mirrorcal::calib {
namespace {

// Collects the first failing check; later checks are skipped.
class Checker {
 public:
  void Positive(double v, const char* field) {
    if (error_.empty() && !(v > 0.0 && std::isfinite(v))) Fail(field, "must be > 0", v);
  }
  void AtLeast(double v, double min, const char* field) {
    if (error_.empty() && !(v >= min)) {
      std::ostringstream os;
      os << "must be >= " << min;
      Fail(field, os.str(), v);
    }
  }
  void InHalfOpenUnit(double v, const char* field) {  // [0, 1)
    if (error_.empty() && !(v >= 0.0 && v < 1.0)) Fail(field, "must be in [0, 1)", v);
  }
  void Require(bool ok, const char* field, const std::string& reason) {
    if (error_.empty() && !ok) error_ = std::string(field) + ": " + reason;
  }
  void Nested(const char* member, const std::string& error) {
    if (error_.empty()) error_ = NestedError(member, error);
  }
  const std::string& error() const { return error_; }

 private:
  void Fail(const char* field, const std::string& reason, double got) {
    std::ostringstream os;
    os << field << ": " << reason << " (got " << got << ")";
    error_ = os.str();
  }
  std::string error_;
};

}  // namespace

std::string SelectionOptions::Validate() const {
  Checker c;
  c.Positive(split_margin_m, "split_margin_m");
  c.Positive(max_range_m, "max_range_m");
  c.AtLeast(max_target_points, 100, "max_target_points");
  c.AtLeast(max_source_points, 100, "max_source_points");
  c.AtLeast(max_structure_points, 100, "max_structure_points");
  c.AtLeast(coarse_budget_divisor, 1, "coarse_budget_divisor");
  c.Positive(floor_band_m, "floor_band_m");
  c.AtLeast(normal_neighbours, 3, "normal_neighbours");
  c.Positive(normal_radius_m, "normal_radius_m");
  c.Positive(max_normal_spread_m, "max_normal_spread_m");
  return c.error();
}

std::string RansacInitOptions::Validate() const {
  Checker c;
  c.Positive(fpfh_voxel_m, "fpfh_voxel_m");
  c.Positive(fpfh_radius_m, "fpfh_radius_m");
  c.AtLeast(min_mutual_matches, 0, "min_mutual_matches");
  c.AtLeast(iterations, 1, "iterations");
  c.Positive(inlier_m, "inlier_m");
  c.Positive(max_displacement_rad, "max_displacement_rad");
  c.Require(max_displacement_rad <= M_PI, "max_displacement_rad", "must be <= pi");
  c.Positive(max_shift_m, "max_shift_m");
  return c.error();
}

std::string IcpOptions::Validate() const {
  Checker c;
  c.AtLeast(max_iterations, 1, "max_iterations");
  c.Positive(initial_gate_m, "initial_gate_m");
  c.Positive(min_gate_m, "min_gate_m");
  c.Require(min_gate_m <= initial_gate_m, "min_gate_m", "must not exceed initial_gate_m");
  c.Positive(gate_residual_factor, "gate_residual_factor");
  c.Positive(huber_m, "huber_m");
  c.Positive(max_normal_angle_rad, "max_normal_angle_rad");
  c.Require(max_normal_angle_rad <= M_PI, "max_normal_angle_rad", "must be <= pi");
  c.AtLeast(convergence_rotation_rad, 0.0, "convergence_rotation_rad");
  c.AtLeast(convergence_offset_m, 0.0, "convergence_offset_m");
  return c.error();
}

std::string StartSearchOptions::Grid::Validate() const {
  Checker c;
  c.Positive(turn_step_deg, "turn_step_deg");
  c.AtLeast(turns, 0, "turns");
  c.Positive(shift_step_m, "shift_step_m");
  c.AtLeast(shifts, 0, "shifts");
  c.Positive(radius_m, "radius_m");
  return c.error();
}

std::string StartSearchOptions::Validate() const {
  Checker c;
  c.Positive(support_radius_m, "support_radius_m");
  c.AtLeast(gate_widening_factor, 1.0, "gate_widening_factor");
  c.AtLeast(gate_attempts, 1, "gate_attempts");
  c.AtLeast(tip_scan_samples, 1, "tip_scan_samples");
  c.AtLeast(probe_rounds, 0, "probe_rounds");
  for (double s : probe_shifts_m) c.Require(std::isfinite(s), "probe_shifts_m", "must be finite");
  for (double t : probe_turns_deg)
    c.Require(std::isfinite(t), "probe_turns_deg", "must be finite");
  c.AtLeast(turn_scan_below_support, 0.0, "turn_scan_below_support");
  c.AtLeast(turn_scan_min_structure, 1, "turn_scan_min_structure");
  c.AtLeast(turn_scan_samples, 1, "turn_scan_samples");
  c.Nested("coarse_grid", coarse_grid.Validate());
  c.Nested("fine_grid", fine_grid.Validate());
  return c.error();
}

std::string NlsOptions::Validate() const {
  Checker c;
  c.Positive(initial_gate_m, "initial_gate_m");
  c.Positive(min_gate_m, "min_gate_m");
  c.Require(min_gate_m <= initial_gate_m, "min_gate_m", "must not exceed initial_gate_m");
  c.Positive(gate_residual_factor, "gate_residual_factor");
  c.Positive(huber_m, "huber_m");
  c.Positive(max_normal_angle_rad, "max_normal_angle_rad");
  c.Require(max_normal_angle_rad <= M_PI, "max_normal_angle_rad", "must be <= pi");
  c.AtLeast(tangential_gate_factor, 0.0, "tangential_gate_factor");
  c.AtLeast(max_outer_iterations, 1, "max_outer_iterations");
  c.AtLeast(convergence_step, 0.0, "convergence_step");
  c.AtLeast(dense_handover_step, 0.0, "dense_handover_step");
  c.AtLeast(ceres_max_iterations, 1, "ceres_max_iterations");
  c.AtLeast(ceres_function_tolerance, 0.0, "ceres_function_tolerance");
  c.AtLeast(ceres_parameter_tolerance, 0.0, "ceres_parameter_tolerance");
  c.Positive(radius_max_std_m, "radius_max_std_m");
  return c.error();
}

std::string DenseOptions::Validate() const {
  Checker c;
  c.AtLeast(rounds, 1, "rounds");
  c.AtLeast(iterations, 1, "iterations");
  c.Positive(gate_residual_factor, "gate_residual_factor");
  c.Positive(min_gate_m, "min_gate_m");
  c.AtLeast(normal_half_bins, 1, "normal_half_bins");
  c.AtLeast(jacobian_half_bins, 0, "jacobian_half_bins");
  c.AtLeast(min_normal_points, 3, "min_normal_points");
  c.AtLeast(step_half_bins, 1, "step_half_bins");
  c.Positive(step_jump_m, "step_jump_m");
  c.AtLeast(cluster_tile_bins, 1, "cluster_tile_bins");
  c.AtLeast(tilted_direct_stride, 1, "tilted_direct_stride");
  c.Positive(tangential_gate_factor, "tangential_gate_factor");
  c.Require(!weight_range_exponent ||
                (*weight_range_exponent >= 0.0 && *weight_range_exponent <= 4.0),
            "weight_range_exponent", "must be in [0, 4] (or unset: the sensor's)");
  c.Require(weight_direct_share >= 0.0 && weight_direct_share <= 1.0, "weight_direct_share",
            "must be in [0, 1]");
  return c.error();
}

std::string RigidOptions::Validate() const {
  Checker c;
  c.Positive(voxel_m, "voxel_m");
  c.Positive(normal_radius_m, "normal_radius_m");
  c.AtLeast(normal_max_neighbours, 3, "normal_max_neighbours");
  c.Positive(fpfh_radius_m, "fpfh_radius_m");
  c.AtLeast(min_mutual_matches, 0, "min_mutual_matches");
  c.AtLeast(ransac_iterations, 1, "ransac_iterations");
  c.Require(ransac_confidence > 0.0 && ransac_confidence <= 1.0, "ransac_confidence",
            "must be in (0, 1]");
  c.Positive(ransac_inlier_m, "ransac_inlier_m");
  c.Require(ransac_edge_similarity >= 0.0 && ransac_edge_similarity <= 1.0,
            "ransac_edge_similarity", "must be in [0, 1]");
  c.Positive(icp_max_correspondence_m, "icp_max_correspondence_m");
  c.AtLeast(icp_max_iterations, 1, "icp_max_iterations");
  c.Positive(evaluation_distance_m, "evaluation_distance_m");
  c.Positive(max_projection_rotation_rad, "max_projection_rotation_rad");
  c.Positive(max_projection_translation_m, "max_projection_translation_m");
  c.InHalfOpenUnit(min_fitness, "min_fitness");
  return c.error();
}

std::string GateOptions::Validate() const {
  Checker c;
  c.AtLeast(min_overlap_points, 10, "min_overlap_points");
  c.Positive(max_residual_rms_m, "max_residual_rms_m");
  c.InHalfOpenUnit(min_inlier_ratio, "min_inlier_ratio");
  c.InHalfOpenUnit(min_structure_support, "min_structure_support");
  c.InHalfOpenUnit(max_free_space_contradiction, "max_free_space_contradiction");
  c.Positive(free_space_gate_m, "free_space_gate_m");
  return c.error();
}

std::string MisfitOptions::Validate() const {
  Checker c;
  c.Positive(z_limit, "z_limit");
  c.AtLeast(min_rotation_deg, 0.0, "min_rotation_deg");
  c.AtLeast(min_translation_mm, 0.0, "min_translation_mm");
  c.AtLeast(min_radius_mm, 0.0, "min_radius_mm");
  c.AtLeast(tile_bins, 1, "tile_bins");
  c.AtLeast(min_groups, 2, "min_groups");
  c.AtLeast(floor_blocks, 2, "floor_blocks");
  c.Require(floor_band_m > 0.0 && floor_band_m <= 0.5, "floor_band_m", "must be in (0, 0.5] m");
  c.AtLeast(glass_refractive_index, 1.0, "glass_refractive_index");
  c.AtLeast(glass_group_index, 1.0, "glass_group_index");
  c.Require(max_free_space_in_front_percent > 0.0 && max_free_space_in_front_percent <= 100.0,
            "max_free_space_in_front_percent", "must be in (0, 100] %");
  return c.error();
}

std::string CalibrationOptions::Validate() const {
  Checker c;
  c.Nested("select", select.Validate());
  c.Nested("ransac", ransac.Validate());
  c.Nested("icp", icp.Validate());
  c.Nested("start", start.Validate());
  c.Nested("nls", nls.Validate());
  c.Nested("dense", dense.Validate());
  c.Nested("misfit", misfit.Validate());
  c.Nested("rigid", rigid.Validate());
  c.Nested("gates", gates.Validate());
  c.AtLeast(threads, 1, "threads");
  c.Require(threads <= kMaxThreads, "threads", "must be <= " + std::to_string(kMaxThreads));
  return c.error();
}

}  // namespace mirrorcal::calib
