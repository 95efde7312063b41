"""Configuration: the mission file and its sections, ArduPilot parameter files."""
