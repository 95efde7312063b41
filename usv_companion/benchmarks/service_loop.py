"""The service loop over loopback: the service (in this process, rCBF robust) against the
SITL (a child process, wall clock) over UDP at 50 Hz, Case B, once engaged, on the event
loop `usv-companion run` takes (`service.event_loop`: uvloop's where installed), writing its
run folder as that command does (in a temporary folder, removed after).

Latency: from the arrival of the newest state message (GLOBAL_POSITION_INT or ATTITUDE,
before the session sees it) to the RC override written to the socket, once a state: the
watchdog's steps, which stand in for a state late by Rover's loop (a 40 ms gap in its 25 ms
stream, `step_clock`), have no new state to time from and are counted apart (`steps`);
processing: from the start of the session call that stepped (that message's, or the
timer's) to that send.
Both are timed through the service's public `probe` hook
(`usv_companion.service.companion.ServiceProbe`). The controller's own cost (`step_ns` of each
control sample, through the service's `observers`) is shown apart: the latency without it, and its
share of the CPU. CPU: this process's CPU time over wall time while engaged (the service is
all it runs then). The machine's floor is measured next, on the same SITL, for as long
(`benchmarks.floor`): the same datagrams taken and answered, nothing else.

`service_profile` runs the same loop under cProfile while engaged and splits the CPU of the
event loop (all but its wait in epoll) by where it goes (`PROFILE_PARTS`, each the
cumulative time of one function): cProfile slows Python calls, so its shares are the
figures, not its seconds.
"""

from __future__ import annotations

import asyncio
import cProfile
import json
import pstats
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl.launch import shipped_params, start_sitl, stop_sitl
from usv_companion import assemble
from usv_companion.benchmarks.floor import STATE_IDS, floor_run
from usv_companion.benchmarks.missions import CONFIG_DIR, mission_variant
from usv_companion.harness.pilot import Pilot, free_udp_port, until_bound
from usv_companion.mavlink.events import COMPONENT_ID, Sample
from usv_companion.mavlink.wire import Wire
from usv_companion.service import event_loop
from usv_companion.service.companion import Service

#: The setpoint whose send ends it.
SETPOINT_ID = mav.MAVLINK_MSG_ID_RC_CHANNELS_OVERRIDE
#: Where the service's CPU goes: (part, file, function) whose cumulative time is the part's.
#: The session's timer holds the controller's step, which is shown apart and taken out of it.
PROFILE_PARTS = (
    ("the controller's step (`Controller.step`)", "usv_companion/control/controller.py", "step"),
    ("of which the backup layer (`backup.best`)", "usv_companion/control/backup.py", "best"),
    ("decoding (`Wire.decode`: framing, pymavlink, signature)", "usv_companion/mavlink/wire.py",
     "decode"),
    ("the session's `receive`", "usv_companion/mavlink/session.py", "receive"),
    ("the session's `timer`, without the controller's step", "usv_companion/mavlink/session.py",
     "timer"),
    ("sending: pack (`Transport.hold`)", "usv_companion/mavlink/transport.py", "hold"),
    ("sending: sendto, tlog (`Transport.flush`)", "usv_companion/mavlink/transport.py",
     "flush"),
)  # fmt: skip
#: The event loop's wait, not work.
IDLE_FUNCTION = "<method 'poll' of 'select.epoll' objects>"


class SetpointTimer:
    """A `ServiceProbe` that times the first setpoint sent after each state arrival while
    `recording`: from that arrival (latency) and from the start of the session call that
    stepped (processing), in ns; as a service observer, the controller's `step_ns` of those
    setpoints' samples (`controller_ns`) and of every step's (`every_step_ns`)."""

    def __init__(self, clock: Callable[[], int] = time.perf_counter_ns) -> None:
        self.clock = clock
        self.recording = False
        self.state_ns = 0
        self.call_ns = 0
        self.latency_ns: list[int] = []
        self.processing_ns: list[int] = []
        self.controller_ns: list[int] = []
        self.every_step_ns: list[int] = []

    def received(self, msg_id: int) -> None:
        if msg_id in STATE_IDS:
            self.state_ns = self.call_ns = self.clock()

    def tick(self) -> None:
        self.call_ns = self.clock()

    def sent(self, msg_id: int) -> None:
        if msg_id == SETPOINT_ID and self.recording and self.state_ns:
            t = self.clock()
            self.latency_ns.append(t - self.state_ns)
            self.processing_ns.append(t - self.call_ns)
            self.state_ns = 0  # timed once: the next setpoint waits for a new state

    def observe(self, event: Any) -> None:
        """A service observer: the controller's time of each control sample recorded."""
        if not (isinstance(event, Sample) and self.recording):
            return
        step_ns = event.step_ns  # the row is not made: a service without logs makes none
        self.every_step_ns.append(step_ns)
        if len(self.controller_ns) < len(self.latency_ns):
            self.controller_ns.append(step_ns)


def neutral_packet(svc: Service) -> bytes:
    """The service's own neutral setpoint (`Outputs.neutral`), packed as it sends it: what
    the floor answers with."""
    sysid = svc.session.sysid
    assert sysid is not None
    neutral = svc.session.out.neutral(sysid)
    return Wire(neutral.system or sysid, COMPONENT_ID).encode(neutral.msg)


async def engage(svc: Service, pilot: Pilot) -> None:
    """The demo's pilot arms and sets the mode, then leaves: only the service runs."""
    pilot_stop = asyncio.Event()
    flying = asyncio.create_task(pilot.fly(pilot_stop))
    try:
        for _ in range(400):
            if svc.session.phase == "engaged":
                break
            await asyncio.sleep(0.05)
        else:
            raise RuntimeError("the service did not engage within 20 s")
    finally:
        pilot_stop.set()
        await flying
        if pilot.transport is not None:
            pilot.transport.close()


def service_loop(
    config_dir: Path = CONFIG_DIR,
    seconds: float = 10.0,
    on_sitl: Callable[[subprocess.Popen], None] | None = None,
    profiler: cProfile.Profile | None = None,
    keep_samples: bool = False,
    floor: bool = False,
) -> dict[str, Any]:
    """Latency, processing (ms, p50 / p99) and CPU of the service over `seconds` engaged;
    `measured` is False, with a note, where the run could not be made. `on_sitl` is called
    with the SITL's process once it runs; `profiler` is enabled while engaged;
    `keep_samples` adds every sample (`samples_ms`), the CPU time and the wall time engaged
    (`cpu_s`, `wall_s`: unrounded), for `pooled`; `floor` then measures the machine's floor
    for as long on the same SITL (`benchmarks.floor`: `floor_cpu_percent`, and with
    `keep_samples` `floor_cpu_s`, `floor_wall_s`)."""
    path = config_dir / "case_b.yaml"
    m = mission_variant(path, {})
    assert m is not None
    p_service, p_pilot = free_udp_port(), free_udp_port()
    outs = [f"udpout:127.0.0.1:{p_service}", f"udpout:127.0.0.1:{p_pilot}"]
    procs: list[Any] = []
    timer = SetpointTimer()
    # the run folder `usv-companion run` writes (tlog, inputs.csv, controller.csv), as on the boat
    run_dir = Path(tempfile.mkdtemp(prefix="usv-bench-run-"))
    svc = Service(assemble.session(m), f"udpin:127.0.0.1:{p_service}", run_dir, probe=timer,
                  logs=m.logs, observers=(timer.observe,), mission=m)  # fmt: skip

    floor_figures: dict[str, Any] = {}

    async def serve() -> tuple[float, float, str]:
        stop = asyncio.Event()
        task = asyncio.create_task(svc.run(stop))
        pilot = await Pilot.listen(svc.session.mode, p_pilot)
        await until_bound(svc, task)
        procs.append(
            start_sitl(
                path,
                outs,
                params_files=[shipped_params(m.output.mode)],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
        )
        if on_sitl is not None:
            on_sitl(procs[-1])
        try:
            await engage(svc, pilot)
            await asyncio.sleep(0.5)  # settle the streams
            timer.recording = True
            if profiler is not None:
                profiler.enable()
            w0, c0 = time.perf_counter(), time.process_time()
            await asyncio.sleep(seconds)
            w1, c1 = time.perf_counter(), time.process_time()
            if profiler is not None:
                profiler.disable()
            timer.recording = False
            engaged = svc.session.phase == "engaged"
            left = "" if engaged else svc.session.fault or svc.session.waiting or "released"
        finally:
            stop.set()
            await task
        if floor and not left:
            try:
                floor_wall, floor_cpu = await floor_run(
                    p_service, neutral_packet(svc), svc.session.h, seconds
                )
            except OSError as e:  # the service's figures stand without it
                floor_figures["floor_note"] = f"not measured ({e})"
            else:
                floor_figures["floor_cpu_percent"] = round(100.0 * floor_cpu / floor_wall, 2)
                if keep_samples:
                    floor_figures.update(floor_wall_s=floor_wall, floor_cpu_s=floor_cpu)
        return w1 - w0, c1 - c0, left

    try:
        wall, cpu, left = event_loop.run(serve())
    except (RuntimeError, OSError) as e:
        return {"measured": False, "note": f"not measured ({e})"}
    finally:
        for proc in procs:
            stop_sitl(proc)
        shutil.rmtree(run_dir, ignore_errors=True)
    lat_ms, proc_ms = np.array(timer.latency_ns) / 1e6, np.array(timer.processing_ns) / 1e6
    ctrl_ms = np.array(timer.controller_ns) / 1e6
    every_ms = np.array(timer.every_step_ns) / 1e6
    engaged = not left
    samples = {
        "latency": lat_ms.tolist(),
        "processing": proc_ms.tolist(),
        "controller": ctrl_ms.tolist(),
        "without_controller": (lat_ms[: len(ctrl_ms)] - ctrl_ms).tolist(),
        "every_step": every_ms.tolist(),
    }
    return {
        "measured": bool(engaged and len(lat_ms)),
        "engaged": engaged,
        "event_loop": event_loop.name(),
        **_figures(samples, wall, cpu),
        **floor_figures,
        **({"samples_ms": samples, "cpu_s": cpu, "wall_s": wall} if keep_samples else {}),
        "note": "" if engaged else f"not measured (the service stopped driving: {left})",
    }


def _figures(samples: dict[str, list[float]], wall: float, cpu: float) -> dict[str, Any]:
    """The loop's figures from its samples (ms, as `service_loop` keeps them), the wall
    time engaged and the CPU time over it (s)."""
    arrays = {k: np.asarray(v, dtype=float) for k, v in samples.items()}
    lat, ctrl, every = arrays["latency"], arrays["controller"], arrays["every_step"]
    return {
        "seconds": round(wall, 2),
        "setpoints": len(lat),
        "steps": len(every),
        "rate_hz": round(len(every) / wall, 1),
        "latency_ms": {"p50": _pct(lat, 50), "p99": _pct(lat, 99)},
        "processing_ms": {"p50": _pct(arrays["processing"], 50),
                          "p99": _pct(arrays["processing"], 99)},
        "controller_ms": {"p50": _pct(ctrl, 50), "p99": _pct(ctrl, 99)},
        "latency_without_controller_ms": {
            "p50": _pct(arrays["without_controller"], 50),
            "p99": _pct(arrays["without_controller"], 99),
        },
        "cpu_percent": round(100.0 * cpu / wall, 2),
        "controller_cpu_percent": round(100.0 * float(every.sum()) / 1e3 / wall, 2),
    }  # fmt: skip


#: A run's own figures that `pooled` keeps beside the pooled ones.
_EACH_RUN = (
    "latency_ms", "latency_without_controller_ms", "controller_ms", "cpu_percent",
    "controller_cpu_percent", "floor_cpu_percent",
)  # fmt: skip


def pooled(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Runs of `service_loop` (with their samples) as one: the percentiles of all their
    samples together, the CPU over all their engaged time, and each run's own figures."""
    failed = [r for r in runs if not r["measured"]]
    if failed or not runs:
        return {"measured": False, "note": failed[0]["note"] if failed else "not measured"}
    samples = {k: [v for r in runs for v in r["samples_ms"][k]] for k in runs[0]["samples_ms"]}
    wall, cpu = sum(r["wall_s"] for r in runs), sum(r["cpu_s"] for r in runs)
    floor: dict[str, Any] = {}
    if all("floor_cpu_s" in r for r in runs):
        floor_cpu, floor_wall = (sum(r[k] for r in runs) for k in ("floor_cpu_s", "floor_wall_s"))
        floor = {"floor_cpu_percent": round(100.0 * floor_cpu / floor_wall, 2)}
    elif notes := [r["floor_note"] for r in runs if "floor_note" in r]:
        floor = {"floor_note": notes[0]}
    return {
        "measured": True,
        "engaged": True,
        "event_loop": runs[0]["event_loop"],
        "runs": len(runs),
        **_figures(samples, wall, cpu),
        **floor,
        "each_run": [{k: r[k] for k in _EACH_RUN if k in r} for r in runs],
        "note": "",
    }


#: One `service_loop` in a process of its own, its figures and samples as JSON on stdout.
_ONE_RUN = (
    "import json, sys; from pathlib import Path; "
    "from usv_companion.benchmarks.service_loop import service_loop; "
    "print(json.dumps(service_loop(Path(sys.argv[1]), float(sys.argv[2]), keep_samples=True, "
    "floor=True)))"
)


def service_loops(
    config_dir: Path = CONFIG_DIR, seconds: float = 10.0, runs: int = 3
) -> dict[str, Any]:
    """`runs` service loops, each in a new process, as `usv-companion run` is (only the
    service's modules loaded, a heap of its own), `pooled`. One run's figures move by
    a tenth from run to run on this machine: pooled, a figure is the loop's, not the
    run's."""
    results = []
    for _ in range(runs):
        try:
            done = subprocess.run(
                [sys.executable, "-c", _ONE_RUN, str(config_dir), str(seconds)],
                capture_output=True, text=True, timeout=120 + 2 * seconds, check=False,
            )  # fmt: skip
        except subprocess.TimeoutExpired:
            return {"measured": False, "note": "not measured (a run did not finish in time)"}
        lines = done.stdout.strip().splitlines()
        if done.returncode != 0 or not lines:
            why = (done.stderr.strip().splitlines() or ["no output"])[-1]
            return {"measured": False, "note": f"not measured ({why})"}
        results.append(json.loads(lines[-1]))
    return pooled(results)


def service_profile(config_dir: Path = CONFIG_DIR, seconds: float = 10.0) -> dict[str, Any]:
    """The service loop under cProfile: `profile_parts` of `seconds` engaged."""
    profiler = cProfile.Profile()
    loop = service_loop(config_dir, seconds, profiler=profiler)
    if not loop["measured"]:
        return {"measured": False, "note": loop["note"]}
    return {"measured": True, "seconds": loop["seconds"], **profile_parts(pstats.Stats(profiler))}


def profile_parts(stats: pstats.Stats) -> dict[str, Any]:
    """The CPU of a profile (all but `IDLE_FUNCTION`), s, and each of `PROFILE_PARTS` (s and
    share), the session's timer without the controller, then the rest (the event loop, the
    service's callbacks and dispatch)."""
    table: dict[Any, Any] = stats.stats  # type: ignore[attr-defined]
    cpu = sum(tt for (_, _, name), (_, _, tt, _, _) in table.items() if name != IDLE_FUNCTION)
    cum = {part: 0.0 for part, _, _ in PROFILE_PARTS}
    for (path, _, name), (_, _, _, ct, _) in table.items():
        for part, suffix, function in PROFILE_PARTS:
            if name == function and path.replace("\\", "/").endswith(suffix):
                cum[part] += ct
    (controller, _, _), (backup, _, _), _, _, (timer, _, _), *_ = PROFILE_PARTS
    cum[timer] = max(0.0, cum[timer] - cum[controller])
    cum["the event loop, the service's callbacks and dispatch"] = max(
        0.0, cpu - sum(v for k, v in cum.items() if k != backup)
    )
    return {
        "cpu_s": round(cpu, 3),
        "parts": [
            {"part": k, "s": round(v, 3), "share": round(v / cpu, 3) if cpu else None}
            for k, v in cum.items()
        ],
    }


def _pct(a: np.ndarray, q: float) -> float | None:
    return round(float(np.percentile(a, q)), 3) if len(a) else None
