"""The SITL's imperative shell: paces the simulation on the monotonic clock and moves packets.

Step k of the physics ends at wall time `start + (k + 1) / (physics_hz * speedup)`: deadlines
come from the step count, never from accumulated sleeps, so the simulated clock does not
drift from the wall clock. The loop sleeps until the next deadline (at least a millisecond of
wall time), reads every socket, applies the messages at the current simulated time, runs
every step that is due (at most 20 ms of wall time's worth at once, so packets keep flowing
when the CPU falls behind) and sends what became due. Physics steps are never skipped: a slow
machine runs late and catches up, and the largest lag is reported.

The sockets are polled, not waited on, as the firmware does: ArduPilot's SITL sleeps on its
clock (AP_HAL_SITL SITL_State `wait_clock`, clock_nanosleep under strace) and reads each
serial port with a select of zero timeout from its timer (UARTDriver.cpp `_select_check`,
`_timer_tick`). So a datagram to the SITL wakes nobody: its sender pays for a send, not for
waking the SITL's process (on loopback that cost the service's setpoint some 60 µs of CPU a
send), and it is read at the next loop, within a millisecond, as the firmware reads it.
"""

from __future__ import annotations

import dataclasses
import math
import random
import sys
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from usv_companion.mavlink.signing import open_signing
from usv_companion.model import VesselParams
from usv_companion.settings.mission import Mission

from .autopilot import COMPID
from .faults import Shaper
from .groundtruth import GroundTruthWriter
from .links import UdpLink
from .simulation import RADAR_COMPID, Simulation

#: Shortest wait between two loop iterations (wall clock).
MIN_WAIT_S = 0.001
#: Most wall time's worth of physics run between two socket reads.
MAX_BATCH_WALL_S = 0.02


@dataclass(frozen=True)
class RunStats:
    """How a SITL run went."""

    sim_time_s: float
    wall_time_s: float
    max_lag_s: float
    steps: int
    rejected: dict[str, int]


def ground_truth_meta(
    mission: Mission, physics_hz: float, plant: VesselParams, speedup: float, seed: int | None
) -> dict:
    """The run's description written beside the ground truth (`ground_truth.json`)."""
    return {
        "mission": mission.name,
        "physics_hz": physics_hz,
        "origin": {"lat_deg": mission.origin.lat_deg, "lon_deg": mission.origin.lon_deg},
        "speedup": speedup,
        "seed": mission.sitl.seed if seed is None else seed,
        "plant": dataclasses.asdict(plant),
        "output_mode": mission.output.mode,
        "targets": [
            {
                "index": i,
                "name": t.name,
                "r_min_m": t.r_min_m,
                "mmsi": t.mmsi,
                "track_id": t.track_id,
            }
            for i, t in enumerate(mission.targets)
        ],
    }


def serve(
    mission: Mission,
    endpoints: Sequence[str],
    speedup: float = 1.0,
    seed: int | None = None,
    log_dir: str | Path | None = None,
    duration_s: float | None = None,
    stopping: Callable[[], bool] = lambda: False,
    params: dict[str, float] | None = None,
) -> RunStats:
    """Run the SITL until `stopping()` is true or `duration_s` of simulated time has passed;
    `params`: a parameter file's values (see `Simulation`)."""
    if not speedup > 0:
        raise ValueError(f"speedup must be positive, got {speedup}")
    sim = Simulation(mission, seed, boot_unix_s=time.time(), params=params)
    signing = open_signing(mission.sitl.signing, "sitl")
    faults = mission.sitl.faults
    shaping = faults.duplicate > 0 or faults.reorder > 0 or faults.delay_s > 0
    links = [
        UdpLink(e, sim.lost, signing, Shaper(faults, random.Random(sim.rng.random())) if shaping
                else None)
        for e in endpoints
    ]  # fmt: skip
    writer = None
    if log_dir is not None:
        meta = ground_truth_meta(mission, sim.physics_hz, sim.plant, speedup, seed)
        writer = GroundTruthWriter(log_dir, sim.columns, meta)
    h_wall = sim.h / speedup
    max_batch = max(1, int(MAX_BATCH_WALL_S / h_wall))
    n_end = None if duration_s is None else round(duration_s * sim.physics_hz)
    max_lag_steps = 0
    wall0 = time.monotonic()
    try:
        _broadcast(links, sim.outgoing())
        while not stopping() and (n_end is None or sim.k < n_end):
            now = time.monotonic()
            for link in links:
                for msg in link.receive(now):
                    link.send(sim.receive(msg), sim.t)
                link.flush(sim.t)
            due = math.floor((now - wall0) / h_wall)
            if n_end is not None:
                due = min(due, n_end)
            for _ in range(min(due - sim.k, max_batch)):
                row = sim.step()
                if writer is not None:
                    writer.write(row)
                out = sim.outgoing()
                if out:
                    _broadcast(links, out, sim.t)
                tracks = sim.radar_tracks()
                if tracks:
                    _broadcast(links, tracks, sim.t, RADAR_COMPID)
            max_lag_steps = max(max_lag_steps, due - sim.k)
            wait = wall0 + (sim.k + 1) * h_wall - time.monotonic()
            if wait > 0:
                time.sleep(max(wait, MIN_WAIT_S))
    finally:
        wall = time.monotonic() - wall0
        rejected = sum((link.rejected for link in links), Counter())
        stats = RunStats(sim.t, wall, max_lag_steps * sim.h, sim.k, dict(rejected))
        if signing is not None:
            signing.close()
        if writer is not None:
            writer.close(
                sim_time_s=stats.sim_time_s,
                wall_time_s=round(wall, 3),
                max_lag_s=stats.max_lag_s,
            )
        for link in links:
            link.close()
    return stats


def _broadcast(
    links: Sequence[UdpLink], msgs: list, t: float = 0.0, component: int = COMPID
) -> None:
    for link in links:
        link.send(msgs, t, component)


def banner(mission: Mission, endpoints: Sequence[str], speedup: float) -> None:
    """One line on stderr saying what the SITL serves."""
    print(
        f"sitl: {mission.name} at {mission.sim.physics_hz:g} Hz physics, speedup {speedup:g}, "
        f"serving {', '.join(endpoints)} (Ctrl-C stops)",
        file=sys.stderr,
        flush=True,
    )
