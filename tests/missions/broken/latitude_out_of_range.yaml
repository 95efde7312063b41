# expect: origin.lat_deg: must be at most 90 deg, got 95
name: broken
origin: {lat_deg: 95.0, lon_deg: -4.0}
trajectory: {type: line, start_m: [-25.0, -25.0], velocity_mps: [1.0, 1.0]}
targets:
  - {name: buoy, r_min_m: 5.0, position_m: [0.5, -0.5]}
