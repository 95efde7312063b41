# expect: link.gcs_sysids[0]: a system id is 1..255, got 300
name: broken
origin: {lat_deg: 50.0, lon_deg: -4.0}
trajectory: {type: line, start_m: [-25.0, -25.0], velocity_mps: [1.0, 1.0]}
targets:
  - {name: buoy, r_min_m: 5.0, position_m: [0.5, -0.5]}
link: {gcs_sysids: [300]}
