"""Soak run: the SITL and the service on loopback for two simulated hours at 50 Hz, sped up,
sampling memory (RSS of both processes, optionally tracemalloc) and the control loop's
period and lateness; reports growth, drift and failsafes (a bench, not a test).

Time is simulated time: the service's clock follows the SITL's (`service.clock`, `follow`),
so that the failsafe timeouts are judged in it and a wall-clock hiccup of the loaded
machine, times the speedup, is not a state timeout. Per sampling window: the steps run and
expected (window / h: a deficit is steps missed, or a state slower than h), the mean,
spread, 99th percentile and largest period between steps (h = 20 ms at 50 Hz), the largest
state age at a step. The drift is the difference of the mean period
between the first window after warm-up and the last. The summary adds the largest lateness
of the service's timer (`max_late_s`: wall time times the speedup), the engagements lost to
a failsafe or released (`failsafes`, with when and why: Rover's own failsafes release) and
the SITL's largest lag behind its schedule.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import statistics
import tracemalloc
from pathlib import Path
from typing import Any

import yaml

from usv_companion.demo import fly_mission
from usv_companion.mavlink.session import Session
from usv_companion.settings.mission import load_mission

#: The soak mission: two hours along a line, a buoy near the start, a ship alongside.
MISSION: dict[str, Any] = {
    "name": "soak",
    "origin": {"lat_deg": 50.36, "lon_deg": -4.14},
    "vehicle": {"thruster_max_n": 4500.0},
    "trajectory": {"type": "line", "start_m": [-25.0, -25.0], "velocity_mps": [1.0, 1.0]},
    "targets": [
        {"name": "buoy", "r_min_m": 5.0, "position_m": [0.5, -0.5]},
        {"name": "ship", "r_min_m": 5.0, "position_m": [-10.0, 10.0], "velocity_mps": [1.0, 1.0],
         "mmsi": 235000001},
    ],
    "sim": {"rate_hz": 50.0, "physics_hz": 100.0, "duration_s": 7200.0},
    "link": {"telemetry_rate_hz": 1.0},
}  # fmt: skip


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--hours", type=float, default=2.0, help="simulated hours (default 2)")
    p.add_argument("--speedup", type=float, default=3.0,
                   help="simulated s per wall s (default 3: what a loaded 2-core machine holds)")
    p.add_argument("--out", default="runs/soak", help="run directory (default runs/soak)")
    p.add_argument("--sample-s", type=float, default=60.0, help="sampling period, simulated s")
    p.add_argument("--tracemalloc", action="store_true", help="also trace Python allocations")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")


def rss_mb(pid: str = "self") -> float:
    """Resident set size of a process (MB), from /proc."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


class Sampler:
    """Called at every control tick: lateness, period, and memory every `sample_s`."""

    def __init__(self, rate_hz: float, sample_s: float, trace: bool) -> None:
        self.h = 1.0 / rate_hz
        self.sample_s = sample_s
        self.trace = trace
        self.t_window: float | None = None
        self.last = 0.0
        self.periods: list[float] = []
        self.max_age_s = 0.0
        self.samples: list[dict[str, float]] = []
        self.sitl_pid: str | None = None
        self.failsafes: list[str] = []
        self._phase = "idle"

    def __call__(self, session: Session, now: float) -> None:
        if session.phase == "faulted" and self._phase != "faulted":
            self.failsafes.append(f"{now:.3f} s: {session.fault}")
        elif session.phase == "idle" and self._phase == "engaged":  # e.g. Rover's own failsafe
            self.failsafes.append(f"{now:.3f} s: released ({session.waiting or 'by the pilot'})")
        self._phase = session.phase
        row = session.last_sample
        if row is not None and row["t"] >= 0 and session.phase == "engaged":
            self.max_age_s = max(self.max_age_s, row["state_age_s"])
        if self.t_window is None:
            self.t_window, self.last = now, now
            return
        self.periods.append(now - self.last)
        self.last = now
        if now - self.t_window >= self.sample_s:
            self.samples.append(self._sample(now))
            self.t_window = now

    def _sample(self, now: float) -> dict[str, float]:
        per = sorted(self.periods)
        row = {
            "t_s": round(now, 1),
            "rss_service_mb": round(rss_mb(), 2),
            "rss_sitl_mb": round(rss_mb(self.sitl_pid), 2) if self.sitl_pid else float("nan"),
            "ticks": len(per),
            "ticks_expected": round((now - (self.t_window or 0.0)) / self.h),
            "period_mean_ms": round(1e3 * statistics.fmean(per), 4),
            "period_sd_ms": round(1e3 * statistics.pstdev(per), 3),
            "period_p99_ms": round(1e3 * per[int(0.99 * (len(per) - 1))], 3),
            "period_max_ms": round(1e3 * per[-1], 3),
            "state_age_max_ms": round(1e3 * self.max_age_s, 3),
        }
        self.max_age_s = 0.0
        if self.trace:
            row["traced_mb"] = round(tracemalloc.get_traced_memory()[0] / 2**20, 3)
        self.periods = []
        return row


def _find_sitl_pid(out: Path) -> str | None:
    for status in Path("/proc").glob("[0-9]*/cmdline"):
        try:
            cmd = status.read_bytes().split(b"\0")
        except OSError:
            continue
        if b"sitl" in cmd and str(out / "soak.yaml").encode() in cmd:
            return status.parent.name
    return None


def summary(samples: list[dict[str, float]]) -> dict[str, float]:
    """Growth and drift between the first sample after warm-up and the last one."""
    first, last = samples[min(1, len(samples) - 1)], samples[-1]
    out = {
        "samples": len(samples),
        "rss_service_growth_mb": round(last["rss_service_mb"] - first["rss_service_mb"], 2),
        "rss_sitl_growth_mb": round(last["rss_sitl_mb"] - first["rss_sitl_mb"], 2),
        "period_first_ms": first["period_mean_ms"],
        "period_last_ms": last["period_mean_ms"],
        "period_drift_ms": round(last["period_mean_ms"] - first["period_mean_ms"], 4),
        "period_p99_ms_max": max(s["period_p99_ms"] for s in samples),
        "period_max_ms": max(s["period_max_ms"] for s in samples),
        "state_age_max_ms": max(s["state_age_max_ms"] for s in samples),
        "ticks_skipped": sum(max(0, s["ticks_expected"] - s["ticks"]) for s in samples[1:]),
    }
    if "traced_mb" in last:
        out["traced_growth_mb"] = round(last["traced_mb"] - first["traced_mb"], 3)
    return out


def sitl_max_lag(out: Path) -> float | None:
    """The SITL's largest lag behind its schedule (simulated s), from its ground-truth log's
    metadata (None if it has none)."""
    for meta in sorted((out / "sitl").glob("*.json")):
        try:
            value = json.loads(meta.read_text()).get("max_lag_s")
        except (OSError, ValueError, AttributeError):
            continue
        if value is not None:
            return float(value)
    return None


def main(args: argparse.Namespace) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    data = {**MISSION, "sim": {**MISSION["sim"], "duration_s": args.hours * 3600.0}}
    path = out / "soak.yaml"
    path.write_text(yaml.safe_dump(data))
    mission = load_mission(path)
    sampler = Sampler(mission.sim.rate_hz, args.sample_s, args.tracemalloc)

    def tick(session: Session, now: float) -> None:
        if sampler.sitl_pid is None:
            sampler.sitl_pid = _find_sitl_pid(out)
        sampler(session, now)

    if args.tracemalloc:
        tracemalloc.start()
    service, wall = asyncio.run(
        fly_mission(path, mission, out, args.speedup, on_tick=tick, follow_clock=True)
    )
    status = service.status()
    result = {
        "sim_hours": args.hours,
        "speedup": args.speedup,
        "wall_s": round(wall, 1),
        **summary(sampler.samples),
        "max_late_ms": round(1e3 * status["max_late_s"], 3),
        "failsafes": len(sampler.failsafes),
        "failsafe_notes": sampler.failsafes,
        "sitl_max_lag_s": sitl_max_lag(out),
        "status": status,
    }
    (out / "soak.json").write_text(json.dumps({**result, "series": sampler.samples}, indent=1))
    if args.json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(f"{key}: {value}")
    return 0
