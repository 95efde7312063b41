# expect: sim.target_reports: untold_delay_s and speed_step_mps need interval_s > 0
name: broken
origin: {lat_deg: 50.0, lon_deg: -4.0}
trajectory: {type: line, start_m: [-25.0, -25.0], velocity_mps: [1.0, 1.0]}
targets:
  - {name: buoy, r_min_m: 5.0, position_m: [0.5, -0.5]}
sim: {target_reports: {untold_delay_s: 0.3}}
