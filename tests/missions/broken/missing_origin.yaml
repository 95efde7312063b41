# expect: origin: required key is missing
name: broken
trajectory: {type: line, start_m: [-25.0, -25.0], velocity_mps: [1.0, 1.0]}
targets:
  - {name: buoy, r_min_m: 5.0, position_m: [0.5, -0.5]}
