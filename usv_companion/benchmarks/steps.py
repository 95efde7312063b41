"""One controller step against the number of targets (1, 3, 10, 20, 100), on Case A's plan.

The MPC-CBF row times one solve (the step that solves; it holds between solves) with the
NLP built beforehand, at 1 and 10 targets.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from usv_companion import assemble
from usv_companion.benchmarks.missions import CONFIG_DIR, CONTROLLERS, available
from usv_companion.control.barrier import TargetState
from usv_companion.model import VesselState
from usv_companion.results.metrics import step_stats_us


def ring_targets(n: int, radius_m: float = 30.0) -> list[TargetState]:
    """n stationary targets on a circle about the origin, r_min 5 m: a fixed, fair layout."""
    angles = [2.0 * math.pi * i / n for i in range(n)]
    return [
        TargetState(radius_m * math.cos(a), radius_m * math.sin(a), 0.0, 0.0, 5.0) for a in angles
    ]


def plan_state(traj: Any) -> Callable[[float], VesselState]:
    """The state on the plan at time t, 0.5 m to port of it (so the tracking law works)."""

    def at(t: float) -> VesselState:
        d = traj.sample(t)
        psi = math.atan2(d.vy, d.vx)
        return VesselState(
            d.x - 0.5 * math.sin(psi), d.y + 0.5 * math.cos(psi), psi, math.hypot(d.vx, d.vy),
            0.0, 0.0,
        )  # fmt: skip

    return at


def time_steps(
    controller: Any, targets: list[TargetState], n_steps: int, h: float
) -> dict[str, float]:
    """Mean and p99 (µs) of `n_steps` controller steps along the plan, from its start."""
    controller.reset()
    ns = np.empty(n_steps, dtype=np.int64)
    clock = time.perf_counter_ns
    state_at = plan_state(controller.trajectory)
    for i in range(n_steps):
        t = i * h
        s = state_at(t)
        t0 = clock()
        controller.step(t, s, targets, h)
        ns[i] = clock() - t0
    return step_stats_us(ns)


def step_scaling(
    config_dir: Path = CONFIG_DIR,
    counts: tuple[int, ...] = (1, 3, 10, 20, 100),
    n_steps: int = 3000,
) -> dict[str, Any]:
    """Per controller, mean and p99 of one step for each number of targets in `counts`,
    Case A's plan at its control rate (the MPC-CBF: one solve, every Ts, up to 10 targets);
    a controller this build lacks is None."""
    out: dict[str, Any] = {}
    for label, overrides in CONTROLLERS:
        m = available(config_dir / "case_a.yaml", overrides)
        if m is None:
            out[label] = None
            continue
        is_mpc = "controller" in overrides
        c = assemble.controller(m, assemble.plan(m).trajectory)
        row: dict[str, Any] = {}
        for n in counts:
            if is_mpc and n > 10:
                row[str(n)] = None
                continue
            targets = ring_targets(n)
            if is_mpc:
                c.prepare(n)
                row[str(n)] = time_steps(c, targets, max(n_steps // 30, 20), c.settings.ts)
            else:
                row[str(n)] = time_steps(c, targets, n_steps, 1.0 / m.sim.rate_hz)
        out[label] = row
    return out
