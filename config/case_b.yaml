# Case B of the paper (Sec. V.A): a target moving east at u_0 = 1 m/s along x_0 = 0,
# y_0 = t - 25; the plan x_d = y_d = t - 25 (eq. 58) meets it at (0, 0). Gains of Table II.
name: case-b
description: Paper Case B - target crossing east at 1 m/s, meets the plan at (0, 0) at t = 25 s
origin: {lat_deg: 50.3600, lon_deg: -4.1400}   # any origin: the paper works in local NED
vehicle:
  # The paper limits tau_x and tau_psi independently (|tau_x| <= 4500 N, |tau_psi| <= 4500 N m).
  # With 2250 N thrusters only the diamond |tau_x|/2 + |tau_psi|/b <= 2250 is reachable;
  # 4500 N per thruster makes every pair of the paper's box reachable, as its simulations assume.
  thruster_max_n: 4500.0
gains:
  alpha: 0.75
  beta: 1.0
  k: 5.0
  kx: 0.5
  ky: 0.5
  ku: 0.075
  kv: 0.075
  kr: 0.075
  t_d: 0.01
  filter_start: zero      # the paper's u^_c(0) = v^_c(0) = 0
trajectory:
  type: line
  start_m: [-25.0, -25.0]
  velocity_mps: [1.0, 1.0]
initial_state: {}          # on x_d(0), heading 45 deg, surge sqrt(2) m/s, v = r = 0
tracking:
  # The paper's vessel holds its velocity exactly: what is uncertain in its AIS reports is
  # their speed's 0.1 kn resolution (0.026 m/s at most), not a real ship's drift (0.05 m/s).
  speed_sigma_mps: 0.02
targets:
  - name: vessel
    r_min_m: 5.0
    position_m: [0.0, -25.0]
    velocity_mps: [0.0, 1.0]
    mmsi: 235000001
sim:
  duration_s: 50.0
  rate_hz: 50.0
  physics_hz: 1000.0
