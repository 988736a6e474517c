name: default
sensor:
  id: main
  resolution_px: [1280, 1024]
  fov_deg: [59.999999999999993, 50]
  height_m: 2.1000000000000001
  range_m: [0.29999999999999999, 4.5]
  noise_model: quadratic
  sigma_2m_mm: 1
  min_grazing_deg: 29.999999999999996
  seed: 1
tilt:
  r_m: 0.059999999999999998
  tilt_limits_deg: [-59.999999999999993, 59.999999999999993]
  resolution_deg: 0.01286
  encoder_zero_offset_deg: 0
mirrors:
  - id: mirror0
    center_m: [-1.2, 0, 1.1000000000000001]
    normal: [1, 0, 0]
    width_axis: [0, 1, 0]
    size_m: [0.90000000000000002, 1.2]
    reflectance: 0.92000000000000004
    displacement:
      rot_horizontal_deg: 0
      rot_vertical_deg: 0
      translation_mm: [0, 0, 0]
robots:
  - id: robot0
    base_position_m: [0, 0, 0]
    base_yaw_deg: 0
    joints_deg: [0, 20, 100, 0, 59.999999999999993, 0]
    link_radii_m: [0.044999999999999998, 0.040000000000000001, 0.035000000000000003, 0.035000000000000003, 0.029999999999999999, 0.025000000000000001]
    base_box_size_m: [0.16, 0.16, 0.10000000000000001]
boxes:
  count: 4
  size_min_m: [0.14999999999999999, 0.14999999999999999, 0.10000000000000001]
  size_max_m: [0.34999999999999998, 0.29999999999999999, 0.25]
  region_min_m: [-0.59999999999999998, -0.59999999999999998]
  region_max_m: [0.59999999999999998, 0.59999999999999998]
  min_gap_m: 0.050000000000000003
  seed: 7
