format: mirrorcal-capture
version: 1
cell: fuzz_cell
units: m
frame: tilted_sensor
scans:
  - cloud: scan_000.pcd
    truth: scan_000.truth.pcd
    tilt_deg: 0.0
    tilt_deg: 30.0
    timestamp: 1633046400.0
    sensor_id: main
    width: 2
    height: 2
    robots:
      - id: ur5_left
        joints_deg: [0, -90, 90, -90, -90, 0]
  - cloud: scan_001.ply
    tilt_deg: 35.0
    timestamp: 1633046401.5
    width: 4
    height: 1
    robots: []
