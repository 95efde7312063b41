"""Start-up: a new process importing the service and warming the backup check up, with the
compiled check's cache empty (the first start on a boat) and filled (every later one).

This is the part of the time to READY that is the companion's own: READY also waits for the
autopilot's first heartbeat, which no benchmark can shorten.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from typing import Any

from usv_companion.jit import available

#: What the service does before it can step: import itself, compile or load the check.
_START = (
    "from usv_companion.service.companion import Service\n"
    "from usv_companion.control import backup\n"
    "backup.warm_up()\n"
)


def _once(env: dict[str, str]) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", _START], env=env, check=True)
    return time.perf_counter() - t0


def startup(warm_runs: int = 3) -> dict[str, Any]:
    """Wall seconds of one cold start and the median of `warm_runs` warm ones."""
    with tempfile.TemporaryDirectory(prefix="usv-cache-") as cache:
        env = {**os.environ, "USV_COMPANION_CACHE_DIR": cache}
        cold = _once(env)
        warm = [_once(env) for _ in range(warm_runs)]
    return {"compiled": available(), "cold_s": round(cold, 2),
            "warm_s": round(statistics.median(warm), 2), "warm_runs": warm_runs}  # fmt: skip
