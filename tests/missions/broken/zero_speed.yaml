# expect: trajectory.speed_mps: must be greater than 0 m/s, got 0
name: broken
origin: {lat_deg: 50.0, lon_deg: -4.0}
trajectory: {type: inspection, speed_mps: 0.0}
targets:
  - {name: buoy, r_min_m: 5.0, position_m: [0.5, -0.5]}
