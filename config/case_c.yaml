# Case C of the paper (Sec. V.A, Table I, Fig. 3): a stationary target at the origin,
# inspected from both sides by three lines and four arcs of radius 5 m at sqrt(2) m/s.
# Table I's first line passes 0.5 m from the target (Case A's 0.71 m).
name: case-c
description: Paper Case C - 360-degree inspection of a stationary target (Table I path)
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
  type: inspection
  arc_radius_m: 5.0
  offset_m: 0.5
  speed_mps: 1.4142135623730951
initial_state: {}          # on x_d(0), heading 45 deg, surge sqrt(2) m/s, v = r = 0
targets:
  - name: buoy
    r_min_m: 5.0
    position_m: [0.0, 0.0]
sim:
  duration_s: 145.0
  rate_hz: 50.0
  physics_hz: 1000.0
