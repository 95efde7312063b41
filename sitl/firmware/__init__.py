"""ArduPilot's own Rover firmware in the loop: the process (`process`), the WAM-V plant as its
JSON physics (`physics`), and the AIS receiver fed NMEA sentences (`nmea`)."""
