"""Fault injection end to end: the SITL (`sitl.faults`) loses, duplicates, reorders and
delays packets, jumps an AIS position, glitches the GPS and reboots the autopilot mid-run;
the service keeps r_min, or commands neutral within the state timeout and says so.

Uses the loopback rig of test_service_e2e (SITL child process, relay, service, pilot).
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from test_service_e2e import Rig, mission_file, rig

from sitl.groundtruth import load_ground_truth
from usv_companion.geo import geodetic_to_ned

pytestmark = pytest.mark.e2e
SHIP = {"name": "ship", "r_min_m": 5.0, "position_m": [0.5, -0.5], "mmsi": 235000009}


def min_distance(sitl_dir: Path) -> float:
    """Smallest true distance to the target over the run (1 kHz ground truth)."""
    g = load_ground_truth(sitl_dir).series
    return float(np.hypot(g["x"] - g["tgt0_x"], g["y"] - g["tgt0_y"]).min())


def neutral_within_timeout(r: Rig, text: str) -> None:
    """`text` was sent as STATUSTEXT, at most (state timeout + one period) worth of moving
    setpoints after the last plausible vehicle position, and only neutral ones after it."""
    origin = r.service.session.settings.origin
    last_ok, last_xy, i_text = None, None, None
    for i, (from_service, m) in enumerate(r.relay.order):
        if not from_service and m.get_type() == "GLOBAL_POSITION_INT":
            xy = geodetic_to_ned(m.lat * 1e-7, m.lon * 1e-7, *origin)
            if last_xy is None or math.dist(xy, last_xy) < 10.0:
                last_ok, last_xy = i, xy
        if from_service and m.get_type() == "STATUSTEXT" and m.text == text:
            i_text = i
            break
    assert i_text is not None and last_ok is not None, r.relay.texts()
    between = [m for f, m in r.relay.order[last_ok:i_text] if f]
    moving = [m for m in r.relay.setpoints() if m in between and (m.chan1_raw, m.chan3_raw)
              != (1500, 1500)]  # fmt: skip
    h = 1.0 / r.service.rate_hz
    # the relay's order is wall-clock arrival: on a loaded machine the service may see the
    # last state up to a period after the relay logged it, hence one period of slack more
    assert len(moving) <= math.ceil((r.service.session.settings.state_timeout_s + h) / h) + 2
    after = [m for f, m in r.relay.order[i_text:] if f and m.get_type() == "RC_CHANNELS_OVERRIDE"]
    assert after and all((m.chan1_raw, m.chan3_raw) in ((1500, 1500), (0, 0)) for m in after)


async def _fly(r: Rig, until_t: float) -> None:
    r.pilot.want_armed = True
    await r.until(lambda: r.service.session.phase == "engaged")
    await r.until(lambda: (r.service.session.last_sample or {"t": 0})["t"] >= until_t, 3000)


@pytest.mark.parametrize(
    "faults", [{"duplicate": 0.3}, {"reorder": 0.3}, {"delay_s": 0.15}],
    ids=["duplicated", "reordered", "delayed"],
)  # fmt: skip
async def test_duplicated_reordered_delayed_packets_keep_r_min(
    tmp_path: Path, faults: dict[str, float]
) -> None:
    path = mission_file(tmp_path, sitl={"faults": faults})
    async with rig(tmp_path, path) as r:
        await _fly(r, 32.0)
        assert r.service.session.phase == "engaged"
        rejected = r.service.session.counters.rejected
    seqs = [m.get_seq() for m in r.relay.to_service]
    backwards = sum(0 < (a - b) % 256 < 128 for a, b in itertools.pairwise(seqs))
    if "duplicate" in faults:
        assert rejected["out of order"] > 0  # the copies of state messages
    if "reorder" in faults:
        assert backwards > 0
    assert min_distance(r.sitl_dir) >= 5.0


async def test_ais_jump_of_100_m_is_rejected_and_r_min_kept(tmp_path: Path) -> None:
    faults = {"ais_jump_at_s": 17.0, "ais_jump_m": 100.0, "ais_jump_s": 6.0}
    path = mission_file(tmp_path, targets=[SHIP], sitl={"faults": faults, "ais_interval_s": 1.0})
    async with rig(tmp_path, path) as r:
        await _fly(r, 32.0)
        assert r.service.session.phase == "engaged"
        assert r.service.session.counters.rejected["ais position jump"] >= 3
    assert "rejected: ais position jump" in r.relay.texts()
    assert min_distance(r.sitl_dir) >= 5.0


@pytest.mark.parametrize(
    "faults",
    [{"loss_at_s": 12.0, "loss_s": 1.5}, {"gps_glitch_at_s": 12.0, "gps_glitch_m": 50.0}],
    ids=["loss-burst", "gps-glitch"],
)
async def test_loss_burst_and_gps_glitch_give_neutral_within_the_timeout(
    tmp_path: Path, faults: dict[str, float]
) -> None:
    fast = {"state_timeout_s": 0.5}  # shorter than the faults it must catch
    async with rig(tmp_path, mission_file(tmp_path, sitl={"faults": faults}, failsafe=fast)) as r:
        r.pilot.want_armed = True
        await r.until(lambda: r.service.session.phase == "engaged")
        await r.until(lambda: r.service.session.phase == "faulted", 1000)
        await r.periods(20)
        assert r.service.session.fault == "neutral"
        neutral_within_timeout(r, "vehicle state timeout: neutral")
        if "gps_glitch_at_s" in faults:
            assert r.service.session.counters.rejected["position jump"] > 0
    assert min_distance(r.sitl_dir) >= 5.0


async def test_autopilot_reboot_mid_run(tmp_path: Path) -> None:
    path = mission_file(
        tmp_path,
        sitl={"faults": {"reboot_at_s": 12.0, "reboot_s": 1.0}},
        failsafe={"state_timeout_s": 0.5},  # shorter than the reboot
    )
    async with rig(tmp_path, path) as r:
        r.pilot.want_armed = True
        await r.until(lambda: r.service.session.phase == "engaged")
        await r.until(lambda: r.service.session.phase == "faulted", 1000)
        mark = len(r.relay.from_service)
        # the rebooted autopilot is disarmed: the pilot has control; streams asked again
        await r.until(lambda: r.service.session.phase != "faulted", 1000)
        await r.until(lambda: any(_interval_request(m) for m in r.relay.from_service[mark:]))
        neutral_within_timeout(r, "vehicle state timeout: neutral")
        assert "failsafe cleared: pilot has control" in r.relay.texts()
    log = (tmp_path / "svc" / "service.log").read_text()
    assert "autopilot rebooted: requesting streams again" in log
    assert min_distance(r.sitl_dir) >= 5.0


def _interval_request(m: Any) -> bool:
    return m.get_type() == "COMMAND_LONG" and m.command == 511  # MAV_CMD_SET_MESSAGE_INTERVAL
