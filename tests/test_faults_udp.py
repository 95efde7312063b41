"""Smoke tests of two SITL faults over UDP loopback (SITL child process, relay, service,
pilot: the rig of test_service_e2e): duplicated datagrams and an autopilot reboot.

Nothing here depends on how the wall clock interleaves the processes: the waits follow the
autopilot's own clock (time_boot_ms) or the service's notices, with generous caps, and the
assertions are outcomes that hold in any order (r_min kept on the SITL's ground truth, the
fault reached the service, the notice logged). The exact bounds are in test_faults.py, on
the lock-step harness.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from test_service_e2e import Rig, mission_file, rig

from sitl.groundtruth import load_ground_truth

pytestmark = pytest.mark.e2e
#: Longest wait for a condition, in control periods of wall time (0.01 s each at speedup 5):
#: a cap against a hang, not a bound under test.
CAP = 20000


def min_distance(sitl_dir: Path) -> float:
    """Smallest true distance to the target over the run (every physics step)."""
    g = load_ground_truth(sitl_dir).series
    return float(np.hypot(g["x"] - g["tgt0_x"], g["y"] - g["tgt0_y"]).min())


def autopilot_time_s(r: Rig) -> float:
    """The autopilot's time since boot in the latest position the relay passed on."""
    for m in reversed(r.relay.to_service):
        if m.get_type() == "GLOBAL_POSITION_INT":
            return m.time_boot_ms / 1000.0
    return 0.0


def interval_requests(r: Rig, msg_id: int) -> list[Any]:
    return [m for m in r.relay.from_service if m.get_type() == "COMMAND_LONG"
            and m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
            and int(m.param1) == msg_id]  # fmt: skip


async def test_duplicated_packets_keep_r_min(tmp_path: Path) -> None:
    path = mission_file(tmp_path, sitl={"faults": {"duplicate": 0.3}})
    async with rig(tmp_path, path) as r:
        r.pilot.want_armed = True
        await r.until(lambda: r.service.session.phase == "engaged", CAP)
        # past the closest approach to the buoy, on the autopilot's clock
        await r.until(lambda: autopilot_time_s(r) >= 36.0, CAP)
        rejected = r.service.session.counters.rejected
    assert "engaged in MANUAL" in r.relay.texts()
    assert rejected["out of order"] > 0  # the copies of state messages reached the service
    assert min_distance(r.sitl_dir) >= 5.0


async def test_autopilot_reboot_is_noticed_and_streams_requested_again(tmp_path: Path) -> None:
    path = mission_file(
        tmp_path,
        sitl={"faults": {"reboot_at_s": 12.0, "reboot_s": 1.0}},
        failsafe={"state_timeout_s": 0.5},  # shorter than the reboot
    )
    log = tmp_path / "svc" / "service.log"
    notice = "autopilot rebooted: requesting streams again"
    gpi = mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
    async with rig(tmp_path, path) as r:
        r.pilot.want_armed = True
        await r.until(lambda: r.service.session.phase == "engaged", CAP)
        before = len(interval_requests(r, gpi))
        await r.until(lambda: notice in log.read_text(), CAP)
        await r.until(lambda: len(interval_requests(r, gpi)) > before, CAP)
    assert log.read_text().count(notice) == 1
    texts = r.relay.texts()
    # the service stopped driving the silent, then disarmed, autopilot
    assert "vehicle state timeout: neutral" in texts or "released: disarmed" in texts
    g = load_ground_truth(r.sitl_dir).series
    rebooting = (g["t"] >= 12.0) & (g["t"] < 13.0)
    assert rebooting.any() and np.all(g["armed"][rebooting] == 0.0)  # the fault happened
    assert min_distance(r.sitl_dir) >= 5.0
