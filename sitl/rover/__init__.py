"""ArduPilot Rover's own code paths, ported: pure functions and small state machines.

Each module names the ArduPilot file and function it ports; nothing here does I/O or reads
a clock. The SITL's autopilot (`sitl.autopilot`) is the shell that wires them together.
"""
