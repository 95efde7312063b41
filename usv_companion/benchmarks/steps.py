"""One controller step against the number of targets (1, 3, 10, 20, 100), on Case A's plan.

The MPC-CBF row times one solve (the step that solves; it holds between solves) with the
NLP built beforehand, at 1 and 10 targets. Where numba is installed the robust mode is
timed twice: with the backup check compiled (its row), and as Python (`PYTHON_CHECK`, a
new process with USV_COMPANION_JIT=0, the path of a boat without the `fast` extra).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from usv_companion import assemble
from usv_companion.benchmarks.missions import CONFIG_DIR, CONTROLLERS, available
from usv_companion.control.barrier import TargetState
from usv_companion.jit import available as compiled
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


#: The robust mode with the backup check run as Python (module docstring).
PYTHON_CHECK = "rCBF (robust), check as Python"
ROBUST = "rCBF (robust)"


def step_scaling(
    config_dir: Path = CONFIG_DIR,
    counts: tuple[int, ...] = (1, 3, 10, 20, 100),
    n_steps: int = 3000,
    labels: tuple[str, ...] | None = None,
) -> dict[str, Any]:
    """Per controller (of `labels`, default all and `PYTHON_CHECK`), mean and p99 of one
    step for each number of targets in `counts`, Case A's plan at its control rate (the
    MPC-CBF: one solve, every Ts, up to 10 targets); a controller this build lacks is None."""
    out: dict[str, Any] = {}
    for label, overrides in CONTROLLERS:
        if labels is not None and label not in labels:
            continue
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
        if label == ROBUST and labels is None and compiled():
            out[PYTHON_CHECK] = python_check(config_dir, tuple(c for c in counts if c <= 20),
                                             n_steps)  # fmt: skip
    return out


def python_check(config_dir: Path, counts: tuple[int, ...], n_steps: int) -> dict[str, Any]:
    """The robust row of `step_scaling` in a new process with the check run as Python."""
    code = (
        "import json, sys; from pathlib import Path\n"
        "from usv_companion.benchmarks.steps import ROBUST, step_scaling\n"
        f"r = step_scaling(Path(sys.argv[1]), {counts!r}, {n_steps}, labels=(ROBUST,))\n"
        "json.dump(r[ROBUST], sys.stdout)\n"
    )
    env = {**os.environ, "USV_COMPANION_JIT": "0"}
    out = subprocess.run([sys.executable, "-c", code, str(config_dir)], env=env,
                         capture_output=True, text=True, check=True)  # fmt: skip
    row: dict[str, Any] = json.loads(out.stdout)
    return row
