# expect: trajectory.type: must be one of 'line', 'waypoints', 'inspection', 'segments', got the text 'spiral'
name: broken
origin: {lat_deg: 50.0, lon_deg: -4.0}
trajectory: {type: spiral}
targets:
  - {name: buoy, r_min_m: 5.0, position_m: [0.5, -0.5]}
