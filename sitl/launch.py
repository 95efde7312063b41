"""Start and stop the SITL as a child process (for `demo` and tests)."""

from __future__ import annotations

import ctypes
import signal
import socket
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

#: The parameter files shipped for each output mode, loaded as a user loads them onto a boat.
PARAM_FILES = Path(__file__).resolve().parents[1] / "config" / "ardupilot"


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A port on 127.0.0.1 that nobody uses right now (UDP, or TCP with SOCK_STREAM)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def shipped_params(output_mode: str) -> Path:
    """The shipped parameter file for an `output.mode` (config/ardupilot/MODE.param)."""
    return PARAM_FILES / f"{output_mode}.param"


def sitl_argv(
    mission: str | Path,
    outs: Sequence[str] = (),
    speedup: float = 1.0,
    seed: int | None = None,
    log_dir: str | Path | None = None,
    duration_s: float | None = None,
    params_files: Sequence[str | Path] = (),
    firmware: str | Path | None = None,
    gcs: str | None = None,
    companion: str | None = None,
) -> list[str]:
    """The command line of `python -m sitl` with these options; with `firmware`, ArduPilot's
    Rover firmware flies the plant (`sitl --firmware`), `gcs` its SERIAL0 and `companion` its
    SERIAL1 (`outs` is then unused)."""
    argv = [sys.executable, "-m", "sitl", str(mission), "--speedup", repr(float(speedup))]
    for out in () if firmware is not None else outs:
        argv += ["--out", out]
    if seed is not None:
        argv += ["--seed", str(seed)]
    if log_dir is not None:
        argv += ["--log", str(log_dir)]
    if duration_s is not None:
        argv += ["--duration", repr(float(duration_s))]
    for path in params_files:
        argv += ["--params", str(path)]
    if firmware is not None:
        argv += ["--firmware", str(firmware)]
        if gcs is not None:
            argv += ["--gcs", gcs]
        if companion is not None:
            argv += ["--companion", companion]
    return argv


def start_sitl(
    mission: str | Path,
    outs: Sequence[str] = (),
    speedup: float = 1.0,
    seed: int | None = None,
    log_dir: str | Path | None = None,
    duration_s: float | None = None,
    params_files: Sequence[str | Path] = (),
    firmware: str | Path | None = None,
    gcs: str | None = None,
    companion: str | None = None,
    **popen: object,
) -> subprocess.Popen:
    """Start `python -m sitl` in the background; stop it with `stop_sitl`. On Linux the
    SITL is also sent SIGTERM if this process dies first (a test runner killed by its
    timeout leaves no SITL behind)."""
    argv = sitl_argv(
        mission, outs, speedup, seed, log_dir, duration_s, params_files, firmware, gcs, companion
    )
    if sys.platform.startswith("linux"):
        popen.setdefault("preexec_fn", die_with_parent)
    return subprocess.Popen(argv, **popen)  # type: ignore[call-overload]


def die_with_parent(sig: int = signal.SIGTERM) -> None:
    """In a child before exec (Linux): it is sent `sig` when its parent dies
    (prctl(PR_SET_PDEATHSIG, sig), linux/prctl.h)."""
    ctypes.CDLL(None, use_errno=True).prctl(1, sig, 0, 0, 0)


def stop_sitl(proc: subprocess.Popen, timeout_s: float = 5.0) -> int:
    """SIGINT (a clean stop that flushes the log), then SIGKILL if it has not exited."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode
