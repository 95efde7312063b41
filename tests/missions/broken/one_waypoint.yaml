# expect: trajectory.waypoints_m: needs at least two waypoints
name: broken
origin: {lat_deg: 50.0, lon_deg: -4.0}
trajectory: {type: waypoints, waypoints_m: [[0.0, 0.0]]}
targets:
  - {name: buoy, r_min_m: 5.0, position_m: [0.5, -0.5]}
