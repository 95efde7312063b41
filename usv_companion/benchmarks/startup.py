"""Start-up, with the compiled check's cache empty (the first start on a boat) and filled
(every later one): a new process importing the service and warming the backup check up
(`startup`), and the real service's time to READY (`ready`).

`ready` starts `usv-companion run` as systemd would, with `$NOTIFY_SOCKET` a Unix datagram
socket of its own, against the built-in SITL already running (an autopilot that has booted
before the Pi), and times its start to READY=1: import, the check compiled or loaded, the
autopilot's heartbeat heard and its parameters read by the preflight. On a boat READY also
waits for an autopilot that boots later, which no benchmark can shorten.
"""

from __future__ import annotations

import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from sitl.launch import shipped_params, start_sitl, stop_sitl
from usv_companion.harness.pilot import free_udp_port
from usv_companion.jit import available
from usv_companion.settings.mission import load_mission

#: The mission the service is started with (`ready`).
READY_MISSION = Path(__file__).resolve().parents[2] / "config" / "case_b.yaml"
#: How long a start may take before `ready` gives up on it (s).
READY_TIMEOUT_S = 120.0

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


def cold_and_warm(start: Callable[[dict[str, str]], float], warm_runs: int) -> dict[str, Any]:
    """`start(env)` (wall seconds of one start) once with the compiled check's cache empty,
    then `warm_runs` times with it filled: the cold figure and the warm ones' median."""
    with tempfile.TemporaryDirectory(prefix="usv-cache-") as cache:
        env = {**os.environ, "USV_COMPANION_CACHE_DIR": cache}
        cold = start(env)
        warm = [start(env) for _ in range(warm_runs)]
    return {"compiled": available(), "cold_s": round(cold, 2),
            "warm_s": round(statistics.median(warm), 2), "warm_runs": warm_runs}  # fmt: skip


def startup(warm_runs: int = 3) -> dict[str, Any]:
    """A new process importing the service and warming the check up, cold and warm."""
    return cold_and_warm(_once, warm_runs)


def _ready_once(env: dict[str, str], endpoint: str) -> float:
    """Seconds from starting `usv-companion run` to its READY=1 (TimeoutError past
    `READY_TIMEOUT_S`); the service is stopped (SIGTERM) before it returns."""
    with tempfile.TemporaryDirectory(prefix="usv-ready-") as tmp, \
            socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:  # fmt: skip
        address = str(Path(tmp) / "notify")
        sock.bind(address)
        argv = [sys.executable, "-m", "usv_companion", "run", str(READY_MISSION),
                "--connect", endpoint, "--out", str(Path(tmp) / "run")]  # fmt: skip
        t0 = time.perf_counter()
        proc = subprocess.Popen(argv, env={**env, "NOTIFY_SOCKET": address},
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
        try:
            while True:
                left = READY_TIMEOUT_S - (time.perf_counter() - t0)
                if left <= 0 or proc.poll() is not None:
                    raise TimeoutError(f"no READY=1 from the service (exit {proc.poll()})")
                sock.settimeout(left)
                if b"READY=1" in sock.recv(4096).split(b"\n"):
                    return time.perf_counter() - t0
        finally:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(10.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def ready(warm_runs: int = 3) -> dict[str, Any]:
    """The real service's time to READY (module docstring), wall seconds, cold and warm
    (`cold_and_warm`)."""
    port = free_udp_port()
    mode = load_mission(READY_MISSION).output.mode
    sitl = start_sitl(READY_MISSION, [f"udpout:127.0.0.1:{port}"],
                      params_files=[shipped_params(mode)], stdout=subprocess.DEVNULL,
                      stderr=subprocess.DEVNULL)  # fmt: skip
    endpoint = f"udpin:127.0.0.1:{port}"
    try:
        figures = cold_and_warm(lambda env: _ready_once(env, endpoint), warm_runs)
    except (TimeoutError, OSError) as e:
        return {"measured": False, "note": f"not measured ({e})"}
    finally:
        stop_sitl(sitl)
    return {"measured": True, **figures}
