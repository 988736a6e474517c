schema: mirrorcal-calibration
schema_version: 1
mirrorcal_version: 0.1.0
created_utc: 2026-12-17T17:33:59Z
success: true
termination: max_iterations
failure_reason: ""
inputs:
  cell: /tmp/fzdemo/cell.yaml
  mirror_index: 0
  sensor_id: main
  captures:
    - path: /tmp/fzdemo/capture
      hash: fnv1a64:c7190c020c92f5d9
method: constrained
point_selection: static-surfaces
mirror:
  frame: base
  normal: [0.9987097991621604, -0.02599447728331597, -0.04362366569013209]
  offset_m: 1.2345318763203195
  H_real_virtual:
    - [-0.9948425258850455, 0.051921878373891665, 0.08713476480021809, -2.4658781645183026]
    - [0.051921878373891665, 0.9986485743015343, -0.002267948773594218, 0.06418202162907596]
    - [0.08713476480021809, -0.002267948773594218, 0.9961939515835112, 0.10770961171281822]
    - [0, 0, 0, 1]
tilt_unit:
  radius_m: 0.05998858082774568
  radius_estimated: true
  radius_observable: true
  encoder_zero_offset_rad: 0
  encoder_zero_offset_estimated: false
uncertainty:
  normal_std_deg: 0.004267225102511363
  offset_std_mm: 0.09779117111651724
  radius_std_mm: 0.05784375599524754
  encoder_zero_offset_std_rad: 0
  covariance_order: [n_x, n_y, n_z, d_m, r_m]
  covariance:
    - [3.9423727996038535e-12, 1.4411837089886945e-10, 4.307940531312953e-12, -4.3781660921683766e-11, 1.601235282674823e-11]
    - [1.4411837089886945e-10, 5.46743692496178e-09, 3.881836294800533e-11, -1.4054793694873936e-09, -8.434783543976823e-11]
    - [4.307940531312953e-12, 3.8818362948005365e-