{format: mirrorcal-capture, version: 1, cell: c, units: m, frame: tilted_sensor, scans: [{cloud: scan_001.ply, tilt_deg: 1e400, timestamp: 0, width: 4, height: 1}]}
