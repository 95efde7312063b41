"""Signing end to end over 127.0.0.1: SITL, service and pilot share a key; a third process
injects an unsigned, a wrong-key, a replayed and a far-future forged packet. All are
rejected and counted, none changes anything, and the mission completes."""

from __future__ import annotations

import asyncio
import json
import sys
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from test_service_e2e import mission_file, rig

from sitl.groundtruth import load_ground_truth
from usv_companion.commands.key import write_key
from usv_companion.mavlink.events import COMPONENT_ID
from usv_companion.mavlink.signing import Signing, TimestampStore, reframe, timestamp_of
from usv_companion.mavlink.wire import Wire

pytestmark = pytest.mark.e2e
KEY = bytes.fromhex("5a" * 32)
WRONG = bytes.fromhex("a5" * 32)
#: The third process: sends each datagram (hex) to its address, then exits.
SENDER = """
import json, socket, sys
with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
    for host, port, data in json.loads(sys.argv[1]):
        s.sendto(bytes.fromhex(data), (host, port))
"""


async def third_process(datagrams: list[tuple[tuple[str, int], bytes]]) -> None:
    arg = json.dumps([[a[0], a[1], d.hex()] for a, d in datagrams])
    proc = await asyncio.create_subprocess_exec(sys.executable, "-c", SENDER, arg)
    assert await proc.wait() == 0


def command(cmd: int, target: tuple[int, int], *params: float) -> mavlink.MAVLink_message:
    p = [*params, *[0.0] * (7 - len(params))]
    return mavlink.MAVLink_command_long_message(*target, cmd, 0, *p)


def unsigned(msg: mavlink.MAVLink_message, system: int = 255, component: int = 190) -> bytes:
    return bytes(msg.pack(mavlink.MAVLink(None, srcSystem=system, srcComponent=component)))


async def test_signed_mission_completes_and_forgeries_change_nothing(tmp_path: Path) -> None:
    key_file = tmp_path / "signing.key"
    write_key(key_file, KEY)
    signing = {"signing": {"key_file": str(key_file)}}
    path = mission_file(tmp_path, link=signing, sitl=signing, sim={"duration_s": 30.0})
    gcs = Wire(255, 190, Signing(KEY, store=TimestampStore(tmp_path / "gcs-ts")))
    pilot_wire = Wire(0, 0, Signing(KEY, store=TimestampStore(tmp_path / "pilot-ts")))
    async with rig(tmp_path, path, pilot_wire=pilot_wire) as r:
        s = r.service.session
        r.pilot.want_armed = True
        await r.until(lambda: s.phase == "engaged")
        await r.until(lambda: (s.last_sample or {"t": 0})["t"] >= 8.0)
        service = ("127.0.0.1", r.service.transport._udp.get_extra_info("sockname")[1])
        sitl = r.relay.sitl_addr
        pause = command(mavlink.MAV_CMD_DO_PAUSE_CONTINUE, (1, COMPONENT_ID), 0.0)
        disarm = command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1, 1), 0.0)
        genuine = gcs.encode(command(mavlink.MAV_CMD_DO_PAUSE_CONTINUE, (1, COMPONENT_ID), 1.0))
        await third_process([(service, genuine)])  # the ground station's, obeyed (harmless)
        await r.until(lambda: s.commands_accepted == 1)
        overrides = [m for m in r.relay.from_service if m.get_type() == "RC_CHANNELS_OVERRIDE"]
        far = timestamp_of(2e9) + 10**12
        hb = mavlink.MAVLink_heartbeat_message(11, 3, 0, 0, 3, 3)
        await third_process([
            (service, unsigned(pause)),
            (service, reframe(unsigned(pause), WRONG, 0, timestamp_of(2e9))),
            (service, genuine),  # replayed
            (service, reframe(unsigned(hb, 1, 1), WRONG, 0, far)),  # the autopilot's stream
            (sitl, unsigned(disarm)),
            (sitl, reframe(unsigned(disarm), WRONG, 0, far)),
            (sitl, bytes(overrides[0].get_msgbuf())),  # the service's own, replayed
        ])  # fmt: skip
        await r.until(lambda: (s.last_sample or {"t": 0})["t"] >= 29.9, 3000)
        assert s.phase == "engaged" and not s.paused and s.commands_accepted == 1
        rejected = s.counters.rejected
    assert rejected["signing: unsigned"] >= 1
    assert rejected["signing: bad signature"] >= 2
    assert rejected["signing: replayed (old signing timestamp)"] >= 1
    gt = load_ground_truth(r.sitl_dir).series
    engaged = np.flatnonzero(gt["armed"] == 1.0)
    assert np.all(gt["armed"][engaged[0] : engaged[-1]] == 1.0)  # the disarm did nothing
    assert np.hypot(gt["x"] - gt["tgt0_x"], gt["y"] - gt["tgt0_y"]).min() >= 5.0
    out = tmp_path / "svc"
    status = json.loads((out / "status.json").read_text())
    assert status["signing"] and status["rejected"] == rejected
    for f in ("service.log", "status.json"):
        assert KEY.hex() not in (out / f).read_text()
    stamp = TimestampStore(Path(f"{key_file}.service-timestamp")).load()
    assert stamp > timestamp_of(1.7e9)
