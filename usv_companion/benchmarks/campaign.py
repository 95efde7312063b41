"""Campaign throughput: scenarios per minute of `config/campaign.yaml`, in this process and
with local worker pools; and, in the same run, with the backup check run as Python."""

from __future__ import annotations

import functools
import json
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import yaml

from usv_companion.benchmarks.missions import CONFIG_DIR
from usv_companion.control.backup import warm_up
from usv_companion.jit import available
from usv_companion.schema import load
from usv_companion.simulation.campaign import CampaignSpec, scenario_row


def campaign(
    config_dir: Path = CONFIG_DIR, n: int = 40, workers: tuple[int, ...] = (1, 2)
) -> dict[str, Any]:
    """Scenarios per minute over the first `n` scenarios (seed 1), for each number of
    `workers` (1: in this process; more: a process pool, its start-up included), the
    backup check's kernel compiled first (`compiled` false: numba absent, the check runs
    as Python). With numba, also `python_per_minute` (the same scenarios, the campaign
    command with 2 workers and USV_COMPANION_JIT=0) and `compile_s` (a fresh process's
    `backup.warm_up`)."""
    path = config_dir / "campaign.yaml"
    spec = load(CampaignSpec, yaml.safe_load(path.read_text())) if path.exists() else None
    spec = spec or CampaignSpec()
    job = functools.partial(scenario_row, spec, 1)
    warm_up()  # a forked worker inherits the compiled kernel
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
    compiled = available()
    return {
        "measured": True,
        "scenarios": n,
        "per_minute": per_minute,
        "compiled": compiled,
        "python_per_minute": _as_python(path, n) if compiled and path.exists() else None,
        "compile_s": _compile_s() if compiled else None,
        "note": "",
    }


def _as_python(spec: Path, n: int) -> float:
    """Scenarios per minute of `usv-companion campaign SPEC --scenarios n --seed 1
    --workers 2` with the backup check run as Python."""
    with tempfile.TemporaryDirectory() as out:
        done = subprocess.run(
            [sys.executable, "-m", "usv_companion", "campaign", str(spec), "--scenarios",
             str(n), "--seed", "1", "--workers", "2", "--json", "--no-plots", "--out", out],
            env={**os.environ, "USV_COMPANION_JIT": "0"}, capture_output=True, text=True,
            check=True,
        )  # fmt: skip
    return float(json.loads(done.stdout)["scenarios_per_minute"])


def _compile_s() -> float:
    """Seconds a fresh process takes to compile the backup check (`backup.warm_up`)."""
    code = (
        "import time; from usv_companion.control.backup import warm_up; "
        "t = time.perf_counter(); warm_up(); print(time.perf_counter() - t)"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    )
    return round(float(done.stdout), 2)
