# expect: targets: expected a list, got a mapping
name: broken
origin: {lat_deg: 50.0, lon_deg: -4.0}
trajectory: {type: line, start_m: [-25.0, -25.0], velocity_mps: [1.0, 1.0]}
targets: {name: buoy}
