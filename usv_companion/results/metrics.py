"""Figures of a run: the JSON contract of `sim --json` (see README, "Run summary")."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from usv_companion.simulation.offline import SimResult


def active_intervals(t: np.ndarray, active: np.ndarray) -> list[list[float]]:
    """[[on, off], ...] times (s) where `active` is true; an open interval ends at t[-1]."""
    if len(t) == 0:
        return []
    a = np.asarray(active, dtype=bool)
    edges = np.flatnonzero(np.diff(np.r_[False, a, False].astype(np.int8)))
    out = []
    for start, stop in zip(edges[::2], edges[1::2], strict=True):
        end = t[stop] if stop < len(t) else t[-1]
        out.append([round(float(t[start]), 3), round(float(end), 3)])
    return out


def saturation_fraction(command: np.ndarray, limit: float) -> float:
    """Fraction of samples whose commanded value reaches the limit."""
    if len(command) == 0:
        return 0.0
    return float(np.mean(np.abs(command) >= limit * (1.0 - 1e-9)))


def step_stats_us(step_ns: np.ndarray) -> dict[str, float]:
    """Mean and 99th percentile of controller step times, in microseconds."""
    if len(step_ns) == 0:
        return {"mean": 0.0, "p99": 0.0}
    us = step_ns / 1000.0
    return {"mean": round(float(us.mean()), 2), "p99": round(float(np.percentile(us, 99)), 2)}


def summarise(result: SimResult, mission: str) -> dict[str, Any]:
    """The summary object of one run."""
    s = result.series
    err = s["tracking_error"]
    finite = result.finite
    min_d = result.min_distance
    return {
        "mission": mission,
        "sim_time_s": round(float(s["t"][-1]) + 1.0 / result.rate_hz, 6) if len(err) else 0.0,
        "control_rate_hz": result.rate_hz,
        "physics_hz": result.physics_hz,
        "r_min_m": min(result.r_min.values()) if result.r_min else None,
        "min_distance_m": round(min_d, 4) if math.isfinite(min_d) else None,
        "min_clearance_m": round(result.min_clearance, 4)
        if math.isfinite(result.min_clearance)
        else None,
        "filter_active_intervals_s": active_intervals(s["t"], s["filter_active"]),
        "max_tracking_error_m": round(float(err.max()), 4) if len(err) else None,
        "final_tracking_error_m": round(float(err[-1]), 4) if len(err) else None,
        "saturation_fraction": {
            "tau_x": round(saturation_fraction(s["tau_x_cmd"], result.limits["tau_x"]), 4),
            "tau_psi": round(saturation_fraction(s["tau_psi_cmd"], result.limits["tau_psi"]), 4),
        },
        "finite": bool(finite),
        "wall_time_s": round(result.wall_time_s, 3),
        "controller_step_us": step_stats_us(result.step_ns),
    }
