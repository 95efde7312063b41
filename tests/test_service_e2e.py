"""End to end over 127.0.0.1: the SITL as a child process, the service and a pilot in-process,
and a relay between SITL and service that can drop or inject messages.

Assertions count messages and control periods, or read the SITL's ground truth; none
asserts a wall-clock time.
"""

from __future__ import annotations

import asyncio
import gc
import math
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import write_mission
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.groundtruth import load_ground_truth
from sitl.launch import shipped_params, start_sitl, stop_sitl
from usv_companion import assemble
from usv_companion.harness.pilot import Pilot, free_udp_port, until_bound
from usv_companion.mavlink.geo import ned_to_geodetic
from usv_companion.mavlink.protocol import ROVER_MODES, ais_vessel_fields
from usv_companion.mavlink.wire import Wire
from usv_companion.service.companion import Service
from usv_companion.settings.mission import load_mission

pytestmark = pytest.mark.e2e
SPEEDUP = 5.0
ORIGIN = (50.36, -4.14)


def mission_file(tmp: Path, **over: Any) -> Path:
    data = {
        "name": "e2e",
        "origin": {"lat_deg": ORIGIN[0], "lon_deg": ORIGIN[1]},
        "vehicle": {"thruster_max_n": 4500.0},
        "trajectory": {"type": "line", "start_m": [-25.0, -25.0], "velocity_mps": [1.0, 1.0]},
        "targets": [{"name": "buoy", "r_min_m": 5.0, "position_m": [0.5, -0.5]}],
        "sim": {"rate_hz": 20.0, "duration_s": 50.0},
        "link": {"telemetry_rate_hz": 2.0},
        # 1.5 simulated seconds is 0.3 s of wall time at SPEEDUP: a shared CI machine can
        # stall that long; the timeout tests read the value from the mission
        "failsafe": {"state_timeout_s": 1.5},
    }
    return write_mission(tmp, data, over)


@dataclass
class Relay(asyncio.DatagramProtocol):
    """SITL <-> service, logging what the service sends; can drop kinds of SITL messages."""

    service_port: int
    blocked: set[str] = field(default_factory=set)
    from_service: list[Any] = field(default_factory=list)
    to_service: list[Any] = field(default_factory=list)
    order: list[tuple[bool, Any]] = field(default_factory=list)  # (from service?, message)
    sitl_addr: Any = None
    udp: Any = None
    out: Any = None

    def datagram_received(self, data: bytes, addr: Any) -> None:
        msgs = mavlink.MAVLink(None).parse_buffer(data) or []
        if addr[1] == self.service_port:
            self.from_service += msgs
            self.order += [(True, m) for m in msgs]
            if self.sitl_addr is not None:
                self.udp.sendto(data, self.sitl_addr)
            return
        self.sitl_addr = addr
        if msgs and msgs[0].get_type() in self.blocked:
            return
        self.to_service += msgs
        self.order += [(False, m) for m in msgs]
        self.udp.sendto(data, ("127.0.0.1", self.service_port))

    def inject(self, msg: Any, system: int = 1, component: int = 240) -> None:
        buf = msg.pack(mavlink.MAVLink(None, srcSystem=system, srcComponent=component))
        self.udp.sendto(buf, ("127.0.0.1", self.service_port))

    def setpoints(self, start: int = 0) -> list[Any]:
        """Thrust setpoints the service sent (overrides that set a throttle value)."""
        return [
            m for m in self.from_service[start:]
            if m.get_type() == "RC_CHANNELS_OVERRIDE" and 800 <= m.chan3_raw <= 2200
        ]  # fmt: skip

    def texts(self) -> list[str]:
        return [m.text for m in self.from_service if m.get_type() == "STATUSTEXT"]


@dataclass
class Rig:
    relay: Relay
    pilot: Pilot
    service: Service
    sitl_dir: Path

    async def periods(self, n: int) -> None:
        """Wait n control periods of the service."""
        await asyncio.sleep(n / self.service.rate_hz / SPEEDUP)

    async def until(self, cond: Any, periods: int = 400) -> None:
        for _ in range(periods):
            if cond():
                return
            await self.periods(1)
        raise AssertionError("condition not reached")


@asynccontextmanager
async def rig(
    tmp_path: Path,
    mission_path: Path,
    mode: str | None = None,
    pilot_wire: Wire | None = None,
    stock: bool = False,
) -> AsyncIterator[Rig]:
    """SITL + relay + service + pilot; the SITL boots with the shipped parameter file unless
    `stock` (a factory-fresh Rover boat)."""
    mission = load_mission(mission_path)
    relay_port, service_port, pilot_port = free_udp_port(), free_udp_port(), free_udp_port()
    loop = asyncio.get_running_loop()
    relay = Relay(service_port)
    relay.udp, _ = await loop.create_datagram_endpoint(
        lambda: relay, local_addr=("127.0.0.1", relay_port)
    )
    sitl_dir = tmp_path / "sitl"
    stop = asyncio.Event()
    service = Service(
        assemble.session(mission), f"udpin:127.0.0.1:{service_port}", tmp_path / "svc", SPEEDUP,
        signing=mission.link.signing,
    )  # fmt: skip
    pilot = await Pilot.listen(ROVER_MODES[mode or service.session.mode_name], pilot_port,
                               pilot_wire)  # fmt: skip
    pilot.want_armed = False
    pilot_stop = asyncio.Event()
    tasks = [asyncio.create_task(service.run(stop)), asyncio.create_task(pilot.fly(pilot_stop))]
    # every port of this rig is bound before the SITL opens its own ephemeral ones
    await until_bound(service, tasks[0])
    proc = start_sitl(
        mission_path,
        outs=[f"udpout:127.0.0.1:{relay_port}", f"udpout:127.0.0.1:{pilot_port}"],
        speedup=SPEEDUP,
        log_dir=sitl_dir,
        params_files=() if stock else [shipped_params(mission.output.mode)],
        stdout=asyncio.subprocess.DEVNULL,
    )
    try:
        r = Rig(relay, pilot, service, sitl_dir)
        await pilot.heard.wait()
        await r.until(lambda: service.session.sysid is not None and service.session.link.link_ok)
        yield r
    finally:
        stop.set()
        pilot_stop.set()
        await asyncio.gather(*tasks)
        pilot.transport.close()
        relay.udp.close()
        stop_sitl(proc)
        assert proc.poll() is not None


def _mode_of(pilot: Pilot, name: str) -> bool:
    return pilot.custom_mode == ROVER_MODES[name]


async def test_engages_only_armed_in_mode_and_disarm_stops_within_a_period(
    tmp_path: Path,
) -> None:
    gc.unfreeze()
    async with rig(tmp_path, mission_file(tmp_path)) as r:
        await r.periods(20)
        assert gc.get_freeze_count() > 0  # start-up's objects out of the collector's scans
        assert r.relay.setpoints() == []  # disarmed
        r.pilot.mode = ROVER_MODES["HOLD"]
        r.pilot.want_armed = True
        await r.until(lambda: r.pilot.armed and _mode_of(r.pilot, "HOLD"))
        await r.periods(20)
        assert r.relay.setpoints() == []  # armed, but in HOLD
        r.pilot.mode = ROVER_MODES["MANUAL"]
        await r.until(lambda: r.service.session.phase == "engaged")
        await r.until(lambda: len(r.relay.setpoints()) > 20)
        r.pilot.want_armed = False
        await r.until(lambda: r.service.session.phase == "idle")
        await r.periods(10)
        # from the first disarmed heartbeat that reached the service: at most the one
        # setpoint of the control period in flight, then releases only
        seen_armed, after = False, None
        for i, (from_service, m) in enumerate(r.relay.order):
            if from_service or m.get_type() != "HEARTBEAT" or m.get_srcComponent() != 1:
                continue
            armed = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            seen_armed |= armed
            if seen_armed and not armed:
                after = [m for f, m in r.relay.order[i:] if f]
                break
        assert after is not None
        setpoints = [m for m in after if m.get_type() == "RC_CHANNELS_OVERRIDE"
                     and 800 <= m.chan3_raw <= 2200]  # fmt: skip
        assert len(setpoints) <= 1
        assert any(m.get_type() == "RC_CHANNELS_OVERRIDE" and m.chan3_raw == 0 for m in after)
        assert [t for t in r.relay.texts() if t.startswith("released")] == ["released: disarmed"]


async def test_state_loss_gives_neutral_thrust_and_a_warning(tmp_path: Path) -> None:
    async with rig(tmp_path, mission_file(tmp_path)) as r:
        r.pilot.want_armed = True
        await r.until(lambda: r.service.session.phase == "engaged")
        await r.periods(40)
        r.relay.blocked |= {"GLOBAL_POSITION_INT", "ATTITUDE"}
        mark = len(r.relay.from_service)
        await r.until(lambda: r.service.session.phase == "faulted")
        await r.periods(10)
        sent = r.relay.from_service[mark:]
        fault = next(i for i, m in enumerate(sent) if m.get_type() == "STATUSTEXT")
        assert sent[fault].text == "vehicle state timeout: neutral"
        assert sent[fault].severity == mavlink.MAV_SEVERITY_WARNING
        # setpoints after the last state: at most (state_timeout + one period) worth of them
        h = 1.0 / r.service.rate_hz
        moving = [m for m in r.relay.setpoints(mark) if (m.chan1_raw, m.chan3_raw) != (1500, 1500)]
        timeout = r.service.session.settings.state_timeout_s
        assert len(moving) <= math.ceil((timeout + h) / h) + 1
        after = r.relay.setpoints(mark + fault)
        assert after and all((m.chan1_raw, m.chan3_raw) == (1500, 1500) for m in after)
    gt = load_ground_truth(r.sitl_dir).series
    assert gt["n_left"][-1] == 0.0 and gt["n_right"][-1] == 0.0  # the SITL got neutral


async def _fly(tmp_path: Path, mission: Path, seconds: float) -> Any:
    async with rig(tmp_path, mission) as r:
        r.pilot.want_armed = True
        await r.until(lambda: r.service.session.phase == "engaged")
        await r.until(
            lambda: (r.service.session.last_sample or {"t": 0})["t"] >= seconds, periods=2000
        )
    return r, load_ground_truth(r.sitl_dir)


async def test_a_factory_fresh_rover_is_refused_naming_the_first_wrong_parameter(
    tmp_path: Path,
) -> None:
    """Without the shipped parameter file the SITL is wired as Rover ships (SERVO1 steering,
    SERVO3 throttle): the service never drives, and says which parameter is wrong."""
    async with rig(tmp_path, mission_file(tmp_path), stock=True) as r:
        r.pilot.want_armed = True
        await r.until(lambda: r.service.session.preflight.state == "failed", 2000)
        await r.periods(20)
        assert r.service.session.phase == "idle"
        assert not r.relay.setpoints()
    assert "preflight: SERVO1_FUNCTION is 26, needs 73" in r.relay.texts()
    gt = load_ground_truth(r.sitl_dir).series
    assert np.abs(gt["t_left"]).max() == 0.0 and np.abs(gt["t_right"]).max() == 0.0


async def test_ais_vessel_appearing_mid_run_is_avoided_and_lost_target_policy(
    tmp_path: Path,
) -> None:
    path = mission_file(
        tmp_path,
        targets=[{"name": "ship", "r_min_m": 4.0, "position_m": [40.0, 40.0], "mmsi": 235000009,
                  "max_age_s": 6.0}],
        tracking={"r_avoid_m": 6.0, "other_accuracy_m": 0.0},
    )  # fmt: skip
    async with rig(tmp_path, path) as r:
        r.pilot.want_armed = True
        await r.until(lambda: r.service.session.phase == "engaged")
        await r.until(lambda: (r.service.session.last_sample or {"t": 0})["t"] >= 5.0)
        # a vessel nobody planned for, stopped next to the plan at (1, -1), appears on AIS
        lat, lon = ned_to_geodetic(1.0, -1.0, *ORIGIN)
        fields = ais_vessel_fields(366000001, lat, lon, 0.0, 0.0, None, 0.0)

        async def broadcast() -> None:
            while r.service.session.phase == "engaged":
                r.relay.inject(mavlink.MAVLink_ais_vessel_message(**fields))
                await r.periods(20)

        task = asyncio.create_task(broadcast())
        await r.until(
            lambda: (r.service.session.last_sample or {"t": 0})["t"] >= 30.0, periods=4000
        )
        # the target of interest's reports stop: policy neutral
        r.relay.blocked.add("AIS_VESSEL")
        await r.until(lambda: r.service.session.phase == "faulted", periods=1000)
        await task
        assert "target ship lost: neutral" in r.relay.texts()
    gt = load_ground_truth(r.sitl_dir).series
    dist = np.hypot(gt["x"] - 1.0, gt["y"] + 1.0)
    assert dist.min() >= 6.0  # kept r_avoid from the vessel
    # it met the vessel and worked round it (most runs get past it by t = 30 s; now and
    # then the robust mode goes round it astern, slower: liveness is not asserted here)
    assert dist.min() <= 7.5
