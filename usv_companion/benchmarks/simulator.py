"""Offline simulation speed: simulated seconds per wall second, Case A with the paper's law
(50 Hz control, 1 kHz RK4 physics)."""

from __future__ import annotations

import statistics
import time
from pathlib import Path
from typing import Any

from usv_companion import assemble
from usv_companion.benchmarks.missions import CONFIG_DIR, mission_variant


def offline_speed(config_dir: Path = CONFIG_DIR, repeats: int = 3) -> dict[str, Any]:
    """The median wall time of `repeats` offline runs of Case A and its real-time factor."""
    m = mission_variant(config_dir / "case_a.yaml", {"safety": {"mode": "paper"}})
    assert m is not None
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        assemble.run_offline(m)
        walls.append(time.perf_counter() - t0)
    wall = statistics.median(walls)
    return {
        "sim_s": m.sim.duration_s,
        "physics_hz": m.sim.physics_hz,
        "control_hz": m.sim.rate_hz,
        "wall_s": round(wall, 4),
        "realtime_factor": round(m.sim.duration_s / wall, 1),
    }
