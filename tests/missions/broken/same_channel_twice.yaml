# expect: output.starboard_channel: is the same as port_channel
name: broken
origin: {lat_deg: 50.0, lon_deg: -4.0}
trajectory: {type: line, start_m: [-25.0, -25.0], velocity_mps: [1.0, 1.0]}
targets:
  - {name: buoy, r_min_m: 5.0, position_m: [0.5, -0.5]}
output: {port_channel: 3}
