"""Campaign throughput: scenarios per minute of `config/campaign.yaml`, in this process and
with local worker pools."""

from __future__ import annotations

import functools
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import yaml

from usv_companion.benchmarks.missions import CONFIG_DIR
from usv_companion.campaign import CampaignSpec, scenario_row
from usv_companion.control.backup import warm_up
from usv_companion.jit import available
from usv_companion.schema import load


def campaign(
    config_dir: Path = CONFIG_DIR, n: int = 40, workers: tuple[int, ...] = (1, 2)
) -> dict[str, Any]:
    """Scenarios per minute over the first `n` scenarios (seed 1), for each number of
    `workers` (1: in this process; more: a process pool, its start-up included), after
    the backup check's kernel is compiled (`compile_s`, once per process: a forked worker
    inherits it; `compiled` false: numba absent, the check runs as Python)."""
    path = config_dir / "campaign.yaml"
    spec = load(CampaignSpec, yaml.safe_load(path.read_text())) if path.exists() else None
    spec = spec or CampaignSpec()
    job = functools.partial(scenario_row, spec, 1)
    t0 = time.perf_counter()
    warm_up()  # the backup check's compilation, once per process (none without numba)
    compile_s = time.perf_counter() - t0
    per_minute: dict[str, float] = {}
    for w in workers:
        t0 = time.perf_counter()
        if w == 1:
            rows = [job(i) for i in range(n)]
        else:
            with ProcessPoolExecutor(w) as pool:
                rows = list(pool.map(job, range(n)))
        assert len(rows) == n
        per_minute[str(w)] = round(60.0 * n / (time.perf_counter() - t0), 1)
    return {
        "measured": True,
        "scenarios": n,
        "per_minute": per_minute,
        "compiled": available(),
        "compile_s": round(compile_s, 2),
        "note": "",
    }
