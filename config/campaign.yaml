# Default scenario campaign (issue 3): straight or curved plans at 0.5-2 m/s through or
# near the unsafe set, 1-3 targets stationary or moving at up to 1.5 m/s at any angle,
# controller at 10/20/50 Hz, 0-100 ms measurement delay, position noise up to 0.1 m and
# heading noise up to 0.5 deg, targets' reported positions off by up to 3 sigma of their
# declared accuracy (0-1 m), +-10 % mass and drag mismatch, thruster lag in 30 % of runs.
name: default
plan_speed_mps: [0.5, 2.0]
curved_fraction: 0.3
turn_deg: [20.0, 90.0]
offset_m: [-3.0, 3.0]
targets: [1, 3]
target_speed_mps: [0.0, 1.5]
stationary_fraction: 0.3
r_min_m: [5.0, 5.0]
spread_m: 6.0
rates_hz: [10.0, 20.0, 50.0]
delay_s: [0.0, 0.1]
position_noise_m: 0.1
heading_noise_deg: 0.5
target_accuracy_m: [0.0, 1.0]
mismatch: 0.1
thruster_lag_fraction: 0.3
thruster_lag_s: [0.05, 0.3]
encounter_s: 25.0
after_s: 30.0
physics_hz: 200.0
gains: {filter_start: command}     # Table II gains, DSC started at the first command
safety: {mode: robust}
# Half the scenarios see their targets only through AIS reports (simulation/reports.py):
# every 2-10 s, each 0.1-0.4 s later than told (the firmware's AP_AIS: 0.15-0.26 s in real
# time, 0.31-0.43 s at speedup 5), speeds in 0.1 kn; the table predicts them 0.2 s older
# with 0.07 s of spread (tracking.ais_delay_s / ais_delay_sigma_s, the mission's defaults).
ais: {fraction: 0.5}
