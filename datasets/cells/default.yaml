# mirrorcal default cell: one Ensenso N35-like depth sensor on a FLIR PTU-E46 tilt unit, 2.1 m
# above the floor looking down, one vertical mirror on the -x side of the cell, one DENSO
# COBOTTA and four cardboard boxes. Field reference: docs/cell.md.
#
# Frames: B = sensor optical frame at zero tilt (x right, y down, z to the floor; the floor is
# z_B = sensor.height_m). W = world, z up, origin on the floor under the sensor, x_W = x_B,
# y_W = -y_B. Mirrors are given in B, robots and boxes in W.
# Units are in the key names: _m metres, _mm millimetres, _deg degrees, _px pixels.
# This file is in the older layout (the sensor's noise keys under sensor:). Only the physical keys
# are required: the simulator's (noise_model, sigma_2m_mm, min_grazing_deg, seed, reflectance,
# encoder_zero_offset_deg, boxes) are optional and may go in a simulation: block; a sensor that
# does not look straight down takes sensor.mounting (docs/cell.md; `mirrorcal cell init`).

name: default

sensor:
  id: main                    # Scan::sensor_id of this sensor
  resolution_px: [1280, 1024] # [width, height] in pixels
  fov_deg: [60.0, 50.0]       # [horizontal, vertical] field of view, degrees
  height_m: 2.1               # optical centre above the floor, metres
  range_m: [0.3, 4.5]         # [min, max] total optical path with a return, metres
  noise_model: quadratic      # quadratic: sigma = sigma_2m (L/2m)^2; linear: sigma_2m (L/2m)
  sigma_2m_mm: 1.0            # range noise std along the ray at 2 m, millimetres (0 = off)
  min_grazing_deg: 30.0       # no return below this angle between ray and surface, degrees
  seed: 1                     # seed of the per-pixel noise/dropout hash

tilt:
  r_m: 0.06                   # tilt radius: the axis is parallel to y_B at z_B = -r, metres
  tilt_limits_deg: [-60.0, 60.0]  # [min, max] commanded angle, degrees (+ turns toward -x)
  resolution_deg: 0.01286     # commanded-angle step (PTU-E46), degrees; 0 = continuous
  encoder_zero_offset_deg: 0.0    # true zero offset: physical = commanded + offset, degrees

mirrors:
  - id: mirror0
    center_m: [-1.2, 0.0, 1.1]  # centre in B, metres (z_B = 1.1: 1.0 m above the floor)
    normal: [1.0, 0.0, 0.0]     # reflecting side's unit normal in B, must face the sensor
    width_axis: [0.0, 1.0, 0.0] # unit in-plane width direction u in B (height: v = n x u)
    size_m: [0.9, 1.2]          # [width along u, height along v], metres
    reflectance: 0.92           # in (0, 1]; a return survives with probability reflectance^2
    displacement:               # optional: true pose = nominal moved about the mirror centre
      rot_horizontal_deg: 0.0   # rotation about u (the horizontal in-plane axis), degrees
      rot_vertical_deg: 0.0     # rotation about v (the vertical in-plane axis), degrees
      translation_mm: [0.0, 0.0, 0.0]  # translation in B after the rotations, millimetres

robots:
  - id: robot0
    base_position_m: [0.0, 0.0, 0.0]   # robot base origin in W, metres (on the floor)
    base_yaw_deg: 0.0                  # base rotation about W z, degrees
    joints_deg: [0.0, 20.0, 100.0, 0.0, 60.0, 0.0]  # joints 1..6, degrees, within the limits
    link_radii_m: [0.045, 0.04, 0.035, 0.035, 0.03, 0.025]  # optional: capsule radii, metres
    base_box_size_m: [0.16, 0.16, 0.10]  # optional: base box [x, y, z] size, metres

boxes:                        # optional (default: none)
  count: 4                    # number of cardboard boxes
  size_min_m: [0.15, 0.15, 0.10]  # per-axis size range [x, y, z], metres
  size_max_m: [0.35, 0.30, 0.25]
  region_min_m: [-0.6, -0.6]  # placement region on the floor, W [x, y], metres
  region_max_m: [0.6, 0.6]
  min_gap_m: 0.05             # clearance between footprints (and robot bases), metres
  seed: 7                     # placement seed

# Optional: the paper's robot height threshold above the floor, metres (docs/cell.md). Absent,
# it is the tallest object allowed in the cell plus 5 cm: max(boxes.size_max_m z = 0.25, the
# robots' base_box_size_m z = 0.10) + 0.05 = 0.30 m here.
# height_threshold_m: 0.30

# Optional fixed second sensor (the paper's "two sensors" baseline), no tilt unit:
# second_sensor:
#   id: aux
#   resolution_px: [1280, 1024]
#   fov_deg: [60.0, 50.0]
#   range_m: [0.3, 4.5]
#   noise_model: quadratic
#   sigma_2m_mm: 1.0
#   min_grazing_deg: 30.0
#   seed: 2
#   position_m: [-1.0, 0.0, 0.3]   # optical centre in B, metres
#   rpy_deg: [0.0, 30.0, 0.0]      # orientation in B: R = Rz(yaw) Ry(pitch) Rx(roll), degrees
