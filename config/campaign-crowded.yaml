# Crowded encounters: 3-6 targets converging on and crossing a slow plan (0.3-1 m/s) at
# 0-1.5 m/s, most of them faster than the boat's plan; the same noise, delay, lag and
# mismatch ranges as config/campaign.yaml. Every target meets the plan within 8 m and 4 s
# of the first one, at any angle.
name: crowded
plan_speed_mps: [0.3, 1.0]
curved_fraction: 0.3
turn_deg: [20.0, 90.0]
offset_m: [-3.0, 3.0]
targets: [3, 6]
target_speed_mps: [0.0, 1.5]
stationary_fraction: 0.2
r_min_m: [5.0, 5.0]
spread_m: 8.0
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
gains: {filter_start: command}
safety: {mode: robust}
# Half the scenarios see their targets only through AIS reports (simulation/reports.py):
# every 2-10 s, each 0.1-0.4 s later than told (the firmware's AP_AIS: 0.15-0.26 s in real
# time, 0.31-0.43 s at speedup 5), speeds in 0.1 kn; the table predicts them 0.2 s older
# with 0.07 s of spread (tracking.ais_delay_s / ais_delay_sigma_s, the mission's defaults).
ais: {fraction: 0.5}
