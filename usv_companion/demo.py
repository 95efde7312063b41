"""The one-command demo: the SITL as a child process, the service and a pilot in this process.

Over 127.0.0.1 on free ports: the SITL serves the service and a ground station (the
"pilot"); the pilot arms the vehicle and switches it into the engagement mode as soon as it
hears the autopilot, the service engages, flies `sim.duration_s` of trajectory and the
pilot disarms. The summary is `sim`'s JSON computed from the SITL's ground truth, sampled at
the service's control instants (mapped to SITL time through the autopilot's time_boot_ms);
the filter switching and commands come from the service's controller log. With a `live`
section, the live page (`usv_companion.live`) is served while it flies.
"""

from __future__ import annotations

import asyncio
import math
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.groundtruth import load_ground_truth
from sitl.launch import shipped_params, start_sitl, stop_sitl
from usv_companion import assemble
from usv_companion.control.trajectory import Trajectory
from usv_companion.harness.pilot import Pilot, free_udp_port, until_bound
from usv_companion.live.view import LiveView, serve_with
from usv_companion.mavlink.session import Session
from usv_companion.mavlink.signing import SigningConfig
from usv_companion.model import VesselParams
from usv_companion.results.service_run import accelerations
from usv_companion.service.companion import Service
from usv_companion.settings.mission import Mission
from usv_companion.settings.service import LiveConfig
from usv_companion.simulation.offline import COLUMNS, SimResult

#: Simulated seconds ArduPilot's firmware takes before the service can engage: it arms about
#: 20 s after boot and its EKF uses GPS some 15 s later.
FIRMWARE_READY_S = 45.0


class StatusLine:
    """The run's status on stderr: time, distance to the nearest target, error, filter. On a
    terminal one line, rewritten every `period_s`; elsewhere (a log file, a pipe) a line of
    its own every `log_period_s`, so that a log holds lines, not one line of carriage
    returns."""

    def __init__(
        self, stream: Any = sys.stderr, period_s: float = 0.25, log_period_s: float = 5.0
    ) -> None:
        self.stream = stream
        self.tty = bool(getattr(stream, "isatty", lambda: False)())
        self.period = period_s if self.tty else log_period_s
        self._next = 0.0

    def __call__(self, session: Session, now: float) -> None:
        wall = time.monotonic()
        row = session.last_sample
        if wall < self._next or row is None:
            return
        self._next = wall + self.period
        text = (
            f"  t {row['t']:6.1f} s   distance {row['nearest_distance']:6.2f} m   "
            f"tracking error {row['tracking_error']:5.2f} m   "
            f"filter {'ON ' if row['filter_active'] else 'off'}   [{session.phase}]"
        )
        self.stream.write(f"\r{text}" if self.tty else f"{text}\n")
        self.stream.flush()

    def end(self) -> None:
        """Finish the terminal's line (once: later calls write nothing)."""
        if self._next > 0.0 and self.tty:
            self.stream.write("\n")
            self.stream.flush()
        self._next = 0.0


def nearest_rows(times: np.ndarray, at: np.ndarray) -> np.ndarray:
    """The index of the row nearest each time in `at`, in sorted `times` (the firmware's
    physics frames are not evenly spaced while its rate settles)."""
    right = np.clip(np.searchsorted(times, at), 1, len(times) - 1)
    left = right - 1
    return np.where(np.abs(times[left] - at) <= np.abs(times[right] - at), left, right)


def ground_truth_result(
    vehicle: VesselParams,
    trajectory: Trajectory,
    sitl_dir: Path,
    ctrl: dict[str, np.ndarray],
    rate_hz: float,
    wall_s: float,
) -> SimResult:
    """A `SimResult` of the run: true state at the control instants, controller internals."""
    gt = load_ground_truth(sitl_dir)
    g = gt.series
    t = ctrl["t"]
    offset = float(np.median(ctrl["vehicle_time_s"] - t))  # SITL time of trajectory t = 0
    idx = nearest_rows(g["t"], t + offset)
    traj = trajectory
    desired = np.array([[(p := traj.sample(float(tk))).x, p.y] for tk in t]).reshape(-1, 2)
    x, y = g["x"][idx], g["y"][idx]
    paths = {name: p[idx] for name, p in gt.target_paths.items()}
    near = (
        np.min([np.hypot(x - p[:, 0], y - p[:, 1]) for p in paths.values()], axis=0)
        if (paths)
        else np.full(len(t), math.inf)
    )
    at = ("t", "x", "y", "psi", "u", "v", "r", "tau_x", "tau_psi")
    acc = accelerations(vehicle, {c: g[c][idx] for c in at})
    cols = {
        "t": t, "x": x, "y": y, "psi": g["psi"][idx], "u": g["u"][idx], "v": g["v"][idx],
        "r": g["r"][idx], "x_d": desired[:, 0], "y_d": desired[:, 1],
        "tracking_error": np.hypot(x - desired[:, 0], y - desired[:, 1]),
        "tau_x": g["tau_x"][idx], "tau_psi": g["tau_psi"][idx],
        "u_dot": acc[:, 0], "v_dot": acc[:, 1], "r_dot": acc[:, 2], "nearest_distance": near,
    }  # fmt: skip
    series = {c: cols[c] if c in cols else ctrl[c] for c in COLUMNS}
    engaged = g["t"] >= offset
    dist = [np.hypot(g["x"] - p[:, 0], g["y"] - p[:, 1])[engaged] for p in gt.target_paths.values()]
    min_d = min((float(d.min()) for d in dist if len(d)), default=math.inf)
    min_c = min(
        (float(d.min()) - gt.r_min[n] for d, n in zip(dist, gt.target_paths, strict=True)
         if len(d)),
        default=math.inf,
    )  # fmt: skip
    finite = bool(all(np.all(np.isfinite(v)) for v in series.values() if v is not near))
    return SimResult(
        series=series, target_paths=paths, r_min=gt.r_min, min_distance=min_d,
        min_clearance=min_c, rate_hz=rate_hz, physics_hz=gt.physics_hz,
        duration_s=float(t[-1] + 1.0 / rate_hz) if len(t) else 0.0, wall_time_s=wall_s,
        step_ns=ctrl["step_ns"] if "step_ns" in ctrl else np.empty(0), finite=finite,
        limits={"tau_x": vehicle.tau_x_max_n, "tau_psi": vehicle.tau_psi_max_nm},
    )  # fmt: skip


async def fly_demo(
    mission_path: Path,
    session: Session,
    duration: float,
    out: Path,
    speedup: float,
    signing: SigningConfig | None = None,
    on_tick: Callable[[Session, float], None] | None = None,
    timeout_s: float = 60.0,
    before_stop: Callable[[], None] | None = None,
    params_files: Sequence[Path] = (),
    mission: Mission | None = None,
    live: LiveConfig | None = None,
    on_live: Callable[[str], None] = lambda url: None,
    follow_clock: bool = False,
    firmware: Path | None = None,
) -> tuple[Service, float]:
    """Run SITL (on `mission_path`) + service (`session`) + pilot until `duration` s of the
    trajectory are flown; (service, wall s). With `firmware`, ArduPilot's Rover firmware flies
    the plant (`sitl --firmware`): the pilot on its SERIAL0, the service on its SERIAL1, the
    service's clock following the firmware's. `params_files` are loaded into the SITL at boot;
    `mission` (the one in force) is written into the service's run folder; `follow_clock`:
    the service's clock keeps the SITL's simulated time (`service.clock`, for the soak).

    With `live` (and `mission`), the live page is served while it flies; `on_live(url)` is
    told its address before the SITL starts (LiveError if it cannot listen).

    `before_stop` runs before the SITL is stopped (and prints its last line)."""
    svc_port, pilot_port = free_udp_port(), free_udp_port()
    endpoint = f"udpin:127.0.0.1:{svc_port}"
    view = None
    if live is not None and mission is not None:  # the live page reads the service's clock
        view = LiveView(session, mission, lambda: service.clock.now(), endpoint, live)
    stop = asyncio.Event()

    def tick(session: Session, now: float) -> None:
        if on_tick is not None:
            on_tick(session, now)
        row = session.last_sample
        if row is not None and row["t"] >= duration - 0.5 / service.rate_hz:
            stop.set()

    service = Service(
        session, endpoint, out / "service", speedup, tick, signing=signing, mission=mission,
        observers=() if view is None else (view.feed,),
        follow_clock=follow_clock or firmware is not None,
    )

    async def flight() -> tuple[Service, float]:
        pilot = await Pilot.listen(service.session.mode, pilot_port)
        pilot_stop = asyncio.Event()
        flying = asyncio.create_task(pilot.fly(pilot_stop))
        running = asyncio.create_task(service.run(stop))
        await until_bound(service, running)
        proc = start_sitl(
            mission_path,
            outs=[f"udpout:127.0.0.1:{svc_port}", f"udpout:127.0.0.1:{pilot_port}"],
            speedup=speedup,
            log_dir=out / "sitl",
            params_files=params_files,
            firmware=firmware,
            gcs=f"udpout:127.0.0.1:{pilot_port}",
            companion=f"udpout:127.0.0.1:{svc_port}",
            stdout=asyncio.subprocess.DEVNULL,
        )
        wall0 = time.monotonic()
        # the firmware paces itself at `speedup` only as far as the machine keeps up
        flight_s = (duration if firmware is None else 3.0 * (duration + FIRMWARE_READY_S)) / speedup
        watch = asyncio.create_task(_until_exit(proc))
        try:
            done, _ = await asyncio.wait(
                (running, watch),
                timeout=timeout_s + flight_s,
                return_when=asyncio.FIRST_COMPLETED,
            )
            if running not in done:
                stop.set()
                await running
                if watch in done:
                    raise RuntimeError(f"the SITL exited (code {proc.returncode}) before the end")
                raise TimeoutError
        finally:
            watch.cancel()
            pilot.want_armed = False
            pilot.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0)
            await asyncio.sleep(0.1)
            pilot_stop.set()
            await flying
            pilot.transport.close()
            if before_stop is not None:
                before_stop()
            stop_sitl(proc)
        return service, time.monotonic() - wall0

    return await serve_with(view, flight(), on_live)


async def _until_exit(proc: Any) -> None:
    while proc.poll() is None:
        await asyncio.sleep(0.2)


async def fly_mission(
    mission_path: Path,
    mission: Mission,
    out: Path,
    speedup: float,
    on_tick: Callable[[Session, float], None] | None = None,
    before_stop: Callable[[], None] | None = None,
    live: LiveConfig | None = None,
    on_live: Callable[[str], None] = lambda url: None,
    follow_clock: bool = False,
    firmware: Path | None = None,
) -> tuple[Service, float]:
    """`fly_demo` of a mission as loaded: its session, its duration and signing, and the
    shipped parameter file of its output mode loaded into the SITL (the built-in one, or
    ArduPilot's `firmware`); the live page served with `live`."""
    return await fly_demo(
        mission_path,
        assemble.session(mission),
        mission.sim.duration_s,
        out,
        speedup,
        mission.link.signing,
        on_tick,
        before_stop=before_stop,
        params_files=[shipped_params(mission.output.mode)],
        mission=mission,
        live=live,
        on_live=on_live,
        follow_clock=follow_clock,
        firmware=firmware,
    )
