"""Finished runs: the run folder, its figures and metrics, report, replay and MCAP export."""
