"""The built-in SITL: the mission's vessel as an ArduPilot-Rover-like MAVLink 2 autopilot.

- `autopilot.Autopilot`: the protocol state machine (modes, arming, overrides, params,
  streams), no I/O;
- `simulation.Simulation`: plant + targets + autopilot + realism, stepped, no I/O;
- `server.serve`: the shell pacing it on the monotonic clock over `links.UdpLink`s;
- `groundtruth.load_ground_truth`: the log of a run; `launch.start_sitl` / `stop_sitl`:
  the SITL as a child process.
"""
