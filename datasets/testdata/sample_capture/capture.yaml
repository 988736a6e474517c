# Sample capture for mirrorcal tests (written by make_sample_capture.py).
format: mirrorcal-capture
version: 1
cell: sample_cell
units: m
frame: tilted_sensor
scans:
  - cloud: scan_000.pcd
    truth: scan_000.truth.pcd
    tilt_deg: 0.0
    timestamp: 1633046400.0
    sensor_id: ensenso_n35
    width: 32
    height: 24
    robots:
      - id: ur5_left
        joints_deg: [0, -90, 90, -90, -90, 0]
  - cloud: scan_001.pcd
    truth: scan_001.truth.pcd
    tilt_deg: 35.0
    timestamp: 1633046401.5
    sensor_id: ensenso_n35
    width: 32
    height: 24
    robots:
      - id: ur5_left
        joints_deg: [10, -80, 85, -95, -90, 5]
  - cloud: scan_002.ply
    truth: scan_002.truth.pcd
    tilt_deg: -20.0
    timestamp: 1633046403.25
    sensor_id: ensenso_n35
    width: 32
    height: 24
    robots:
      - id: ur5_left
        joints_deg: [20, -70, 80, -100, -90, 10]
