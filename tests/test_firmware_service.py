"""The companion service on ArduPilot's own Rover firmware (`../shared/ardupilot/ardurover`).

- `preflight` against a factory-fresh board (only the bench calibration,
  `config/ardupilot/sitl-bench.param`) exits 2 naming SERVO1_FUNCTION, and against one with
  `config/ardupilot/rc_skid.param` exits 0. No physics matters to a parameter read or an
  override echo: the firmware's built-in skid-steer toy boat (`-M motorboat-skid`).
- The WAM-V (`usv-companion sitl MISSION --firmware PATH`: the firmware with the WAM-V plant
  as its JSON physics; `--gcs` its SERIAL0, `--companion` its SERIAL1) armed in MANUAL before
  EKF3 uses GPS: the service waits, and drives only once the firmware's EKF_STATUS_REPORT
  has an absolute position; the ground station's heartbeat stops: neutral; a parameter set
  from MAVProxy on SERIAL0 reaches component 191 on SERIAL1 and is echoed.

What is asserted is what the firmware reports on SERIAL0, the ground station's port:
SERVO_OUTPUT_RAW (its `time_usec` is the simulated clock), EKF_STATUS_REPORT, STATUSTEXT
(the service's, component 191, carried by the firmware's routing), PARAM_VALUE. Every wait is
bounded in simulated and in wall time, every process started here is stopped here, and no
assertion is on a wall-clock time. Each test has UDP ports of its own (free ones) and a
firmware instance held for it.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import subprocess
import sys
import time
from collections.abc import AsyncIterator, Callable, Iterator
from contextlib import asynccontextmanager, contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
from conftest import write_mission
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.firmware.process import BENCH_PARAMS, REPO_ROOT, FirmwareArgs, FirmwareProcess
from sitl.firmware.serve import reserve_instance
from sitl.launch import start_sitl, stop_sitl
from usv_companion import assemble
from usv_companion.harness.pilot import free_udp_port, until_bound
from usv_companion.service.companion import Service
from usv_companion.settings.mission import load_mission

pytestmark = pytest.mark.firmware

RC_SKID = REPO_ROOT / "config" / "ardupilot" / "rc_skid.param"
GCS_SYSID = 255
MANUAL = 0
TRIM = (1500, 1500)
ENGAGED = "engaged in MANUAL"
#: The firmware's simulated time per wall second asked for (as far as the machine keeps up).
SPEEDUP = 4.0
ORIGIN = (50.36, -4.14)


def mission_file(tmp: Path, **over: Any) -> Path:
    """A line past a buoy (a known position: no AIS needed), for Rover 4.7."""
    data: dict[str, Any] = {
        "name": "firmware",
        "origin": {"lat_deg": ORIGIN[0], "lon_deg": ORIGIN[1]},
        "vehicle": {"thruster_max_n": 4500.0},
        "trajectory": {"type": "line", "start_m": [0.0, 0.0], "velocity_mps": [1.0, 0.0]},
        "targets": [{"name": "buoy", "r_min_m": 5.0, "position_m": [40.0, 30.0]}],
        "sim": {"rate_hz": 20.0, "duration_s": 600.0},
        "sitl": {"firmware": "4.7"},
    }
    return write_mission(tmp, data, over)


@contextmanager
def motorboat(
    ardurover: Path, workdir: Path, files: tuple[Path, ...], gcs: int, companion: int
) -> Iterator[FirmwareProcess]:
    """The firmware's motorboat-skid, SERIAL0 and SERIAL1 sending to these UDP ports (given
    SERIAL0, it does not wait for a TCP client there), on an instance held for it
    (`reserve_instance`: 6, else one from 40 up, so that two test runs at once, or
    test_firmware_failsafes' benches and `sitl --firmware`'s bridges, never share the TCP
    ports of one: 5760 + 10·N + n)."""
    try:
        instance, held = reserve_instance(6, 7)
    except OSError:
        instance, held = reserve_instance(40, 60)
    args = FirmwareArgs(
        ardurover, model="motorboat-skid", home=(*ORIGIN, 0.0, 0.0), defaults=files,
        serials={0: f"udpclient:127.0.0.1:{gcs}", 1: f"udpclient:127.0.0.1:{companion}"},
        instance=instance,
    )  # fmt: skip
    try:
        with FirmwareProcess(args, workdir) as firmware:
            yield firmware
    finally:
        held.close()


def preflight(mission: Path, port: int, timeout_s: float) -> subprocess.CompletedProcess[str]:
    """`usv-companion preflight` listening for the firmware's SERIAL1 on `port`."""
    argv = [sys.executable, "-m", "usv_companion", "preflight", str(mission),
            "--connect", f"udpin:127.0.0.1:{port}", "--timeout", f"{timeout_s:g}"]  # fmt: skip
    return subprocess.run(argv, capture_output=True, text=True, timeout=timeout_s + 30.0)


@pytest.mark.parametrize(
    ("files", "code", "named"),
    [((BENCH_PARAMS,), 2, "SERVO1_FUNCTION"), ((BENCH_PARAMS, RC_SKID), 0, None)],
    ids=["factory-fresh", "rc_skid.param"],
)
def test_preflight_on_the_firmware(
    ardurover: Path, tmp_path: Path, files: tuple[Path, ...], code: int, named: str | None
) -> None:
    port, gcs = free_udp_port(), free_udp_port()  # (SERIAL0: nobody reads it)
    with motorboat(ardurover, tmp_path / "firmware", files, gcs, port):
        done = preflight(mission_file(tmp_path), port, 40.0)
    assert done.returncode == code, done.stdout + done.stderr
    table = done.stdout
    if named is not None:
        # Rover's default SERVO1_FUNCTION is 26 (GroundSteering); the boat needs 73
        row = next(line for line in table.splitlines() if line.startswith(named))
        assert row.split()[1:3] == ["26", "73"], table
        assert "preflight: SERVO1_FUNCTION is 26, needs 73" in done.stdout + done.stderr
    else:
        assert "SERVO1_FUNCTION" in table


# ------------------------------------------------------------------ the WAM-V rig


@dataclass
class GroundStation(asyncio.DatagramProtocol):
    """The ground station on the firmware's SERIAL0 (system 255): what the firmware sends,
    in order, each with the simulated time of the latest SERVO_OUTPUT_RAW or SYSTEM_TIME;
    a heartbeat once a simulated second while `beating`."""

    seen: list[tuple[float, Any]] = field(default_factory=list)
    t: float = 0.0
    beating: bool = True
    peer: Any = None
    udp: Any = None
    mav: Any = None
    last_beat: float = -math.inf  # when the last heartbeat was sent
    _next_beat: float = 0.0

    def connection_made(self, transport: Any) -> None:
        self.udp = transport
        self.mav = mavlink.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=190)

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self.peer = addr
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True  # the firmware's console text at boot is not MAVLink
        for msg in parser.parse_buffer(data) or []:
            if isinstance(msg, mavlink.MAVLink_bad_data):
                continue
            kind = msg.get_type()
            if kind == "SERVO_OUTPUT_RAW":
                self.t = max(self.t, msg.time_usec / 1e6)
            elif kind == "SYSTEM_TIME":
                self.t = max(self.t, msg.time_boot_ms / 1e3)
            self.seen.append((self.t, msg))
        if self.beating and self.t >= self._next_beat:
            self._next_beat = self.t + 1.0
            self.last_beat = self.t
            self.send(mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))  # fmt: skip

    def send(self, msg: Any) -> None:
        if self.peer is not None:
            self.udp.sendto(msg.pack(self.mav), self.peer)

    def command(self, cmd: int, *params: float) -> None:
        p = [*params, *[0.0] * (7 - len(params))]
        self.send(mavlink.MAVLink_command_long_message(1, 1, cmd, 0, *p))

    def of(self, kind: str, component: int = 1) -> list[tuple[float, Any]]:
        """(t, message) of every `kind` received from that component of system 1."""
        return [(t, m) for t, m in self.seen if m.get_type() == kind
                and (m.get_srcSystem(), m.get_srcComponent()) == (1, component)]  # fmt: skip

    def texts(self, component: int = 1) -> list[tuple[float, str]]:
        return [(t, m.text) for t, m in self.of("STATUSTEXT", component)]

    def heartbeat(self) -> Any:
        """The firmware's latest HEARTBEAT (None before one)."""
        beats = self.of("HEARTBEAT")
        return beats[-1][1] if beats else None

    async def until(self, test: Callable[[], bool], sim_s: float, wall_s: float) -> bool:
        """Wait until `test()`, at most `sim_s` simulated and `wall_s` wall seconds."""
        start, deadline = self.t, time.monotonic() + wall_s
        while not test():
            if self.t - start > sim_s or time.monotonic() > deadline:
                return False
            await asyncio.sleep(0.02)
        return True


@asynccontextmanager
async def wamv(
    ardurover: Path, tmp_path: Path, mission: Path
) -> AsyncIterator[tuple[GroundStation, Service, asyncio.Event]]:
    """The service on the firmware's SERIAL1 (its clock following the firmware's), the
    firmware flying the WAM-V (`sitl --firmware`) and the ground station on SERIAL0; all
    stopped on the way out."""
    m = load_mission(mission)
    service_port = free_udp_port()
    loop = asyncio.get_running_loop()
    udp, gcs = await loop.create_datagram_endpoint(GroundStation, local_addr=("127.0.0.1", 0))
    gcs_port = udp.get_extra_info("sockname")[1]
    stop = asyncio.Event()
    service = Service(
        assemble.session(m), f"udpin:127.0.0.1:{service_port}", tmp_path / "service",
        SPEEDUP, mission=m, follow_clock=True,
    )  # fmt: skip
    running = asyncio.create_task(service.run(stop))
    proc = None
    try:
        await until_bound(service, running)
        proc = start_sitl(
            mission, speedup=SPEEDUP, log_dir=tmp_path / "sitl", firmware=ardurover,
            params_files=[RC_SKID], gcs=f"udpout:127.0.0.1:{gcs_port}",
            companion=f"udpout:127.0.0.1:{service_port}", stdout=subprocess.DEVNULL,
        )  # fmt: skip
        assert await gcs.until(lambda: gcs.heartbeat() is not None, 30.0, 60.0), "no firmware"
        for msg_id, us in ((mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 50_000),
                           (mavlink.MAVLINK_MSG_ID_HEARTBEAT, 100_000),
                           (mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT, 100_000),
                           (mavlink.MAVLINK_MSG_ID_SYSTEM_TIME, 200_000)):  # fmt: skip
            gcs.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, us)
        yield gcs, service, stop
    finally:
        stop.set()
        await asyncio.wait_for(running, 30.0)
        if proc is not None:
            stop_sitl(proc)
        udp.close()


def servos(gcs: GroundStation) -> list[tuple[float, int, int]]:
    """(t, SERVO1, SERVO3) of every SERVO_OUTPUT_RAW."""
    return [(t, m.servo1_raw, m.servo3_raw) for t, m in gcs.of("SERVO_OUTPUT_RAW")]


def ekf_absolute(m: Any) -> bool:
    return bool(m.flags & mavlink.EKF_POS_HORIZ_ABS)


async def arm_in_manual(gcs: GroundStation) -> float:
    """MANUAL, then arm, asked again every simulated second until the firmware is armed in
    MANUAL (it refuses for some 20 s after boot); the simulated time it was."""

    def armed() -> bool:
        hb = gcs.heartbeat()
        return hb is not None and bool(hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED) and (
            hb.custom_mode == MANUAL)

    for _ in range(60):
        gcs.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MANUAL)
        gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        if await gcs.until(armed, 1.0, 10.0):
            return gcs.t
    raise AssertionError(f"not armed in MANUAL: {gcs.texts()[-5:]}")


def first(items: list[tuple[float, Any]], test: Callable[[Any], bool]) -> float:
    """The time of the first item whose message passes `test` (inf if none)."""
    return next((t for t, m in items if test(m)), math.inf)


def off_trim(m: Any) -> bool:
    return (m.servo1_raw, m.servo3_raw) != TRIM


def said(gcs: GroundStation, text: str) -> float:
    """When the ground station got the service's STATUSTEXT `text` (inf: not yet)."""
    return first(gcs.of("STATUSTEXT", 191), lambda m: m.text == text)


async def engaged(gcs: GroundStation, then_s: float) -> float:
    """Armed in MANUAL, then until the service says it engaged and `then_s` simulated
    seconds more; the time it was armed at."""
    t_armed = await arm_in_manual(gcs)
    assert await gcs.until(lambda: said(gcs, ENGAGED) < math.inf, 60.0, 90.0), gcs.texts(191)
    assert await gcs.until(lambda: gcs.t > said(gcs, ENGAGED) + then_s, then_s + 2.0, 30.0)
    return t_armed


def test_armed_before_the_ekf_uses_gps_the_service_waits_then_engages(
    ardurover: Path, tmp_path: Path
) -> None:
    async def body() -> tuple[GroundStation, float, float]:
        async with wamv(ardurover, tmp_path, mission_file(tmp_path)) as (gcs, _, _):
            t_armed = await arm_in_manual(gcs)
            ekf = gcs.of("EKF_STATUS_REPORT")
            assert ekf and not ekf_absolute(ekf[-1][1]), "EKF3 used GPS before the arming"
            t_last_without = ekf[-1][0]
            assert await gcs.until(lambda: said(gcs, ENGAGED) < math.inf, 60.0, 90.0)
            assert await gcs.until(lambda: gcs.t > said(gcs, ENGAGED) + 2.0, 4.0, 30.0)
        return gcs, t_armed, t_last_without

    gcs, t_armed, armed_without = asyncio.run(body())
    # the service's STATUSTEXTs, carried by the firmware: it waited once armed, then engaged
    # (each message is stamped with the latest simulated time heard before it, in the order
    # the firmware sent them)
    disarmed = max(t for t, m in gcs.of("HEARTBEAT") if t <= t_armed
                   and not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)  # fmt: skip
    t_waiting = said(gcs, "not engaging: EKF has no absolute position")
    t_engaged = said(gcs, ENGAGED)
    assert disarmed <= t_waiting < t_engaged
    ekf = gcs.of("EKF_STATUS_REPORT")
    t_gps = first(ekf, ekf_absolute)  # the first report with an absolute position
    last_without = max(t for t, m in ekf if t < t_gps and not ekf_absolute(m))
    assert armed_without <= last_without
    # SERVO1/SERVO3 at trim while armed without the EKF's absolute position, off trim once
    # it has one (the boat holds its line from rest; the firmware's time runs on while a
    # loaded machine keeps the service waiting: a generous bound on how soon)
    outputs = [(t, m) for t, m in gcs.of("SERVO_OUTPUT_RAW") if t >= disarmed]  # (at boot: 0)
    t_moving = first(outputs, off_trim)
    assert last_without < t_moving <= t_gps + 5.0
    assert t_engaged <= t_moving


def test_the_ground_stations_heartbeat_stopping_gives_neutral(
    ardurover: Path, tmp_path: Path
) -> None:
    lost = "ground station heartbeat lost: neutral"

    async def body() -> tuple[GroundStation, float, float]:
        async with wamv(ardurover, tmp_path, mission_file(tmp_path)) as (gcs, service, _):
            await engaged(gcs, 3.0)
            gcs.beating = False
            t_silent = gcs.last_beat
            assert await gcs.until(lambda: said(gcs, lost) < math.inf, 10.0, 40.0)
            assert await gcs.until(lambda: gcs.t > said(gcs, lost) + 3.0, 5.0, 30.0)
            assert service.session.phase == "faulted"
        return gcs, t_silent, service.session.settings.gcs_timeout_s

    gcs, t_silent, timeout = asyncio.run(body())
    outputs = gcs.of("SERVO_OUTPUT_RAW")
    t_lost = said(gcs, lost)
    # driving until the heartbeat stopped; the failsafe after the ground station's timeout
    # (the STATUSTEXT's time is that of the last SERVO_OUTPUT_RAW before it, at 20 Hz)
    assert any(off_trim(m) for t, m in outputs if said(gcs, ENGAGED) < t < t_silent)
    assert t_silent + timeout - 0.1 < t_lost <= t_silent + timeout + 4.0
    # SERVO1/SERVO3 at trim from a Rover loop and a stream period after the neutral failsafe
    # (its override sent with the STATUSTEXT)
    after = [m for t, m in outputs if t > t_lost + 0.5]
    assert len(after) > 20 and not any(off_trim(m) for m in after)


def test_a_parameter_set_from_mavproxy_on_serial0_reaches_component_191(
    ardurover: Path, tmp_path: Path
) -> None:
    """MAVProxy as the ground station on SERIAL0, addressed to component 191; the service on
    SERIAL1 of a factory-fresh board (its preflight fails: the parameters are served
    anyway). No physics matters: the firmware's motorboat-skid."""
    pytest.importorskip("MAVProxy")
    from test_params_mavproxy import MavProxy

    async def body() -> None:
        mission = mission_file(tmp_path)
        gcs_port, service_port = free_udp_port(), free_udp_port()
        m = load_mission(mission)
        service = Service(
            assemble.session(m), f"udpin:127.0.0.1:{service_port}", tmp_path / "service",
            params_path=tmp_path / "mission.params",
        )  # fmt: skip
        stop = asyncio.Event()
        running = asyncio.create_task(service.run(stop))
        mavproxy: MavProxy | None = None
        firmware = contextlib.ExitStack()
        try:
            await until_bound(service, running)
            mavproxy = await MavProxy.start(gcs_port, tmp_path, GCS_SYSID)
            await mavproxy.expect(r"Waiting for heartbeat")  # its port is bound
            firmware.enter_context(
                motorboat(ardurover, tmp_path / "firmware", (BENCH_PARAMS,), gcs_port, service_port)
            )
            session = service.session
            fp = session.settings.fields
            assert fp is not None
            # (after the autopilot's own table, downloaded before its target became 191)
            await mavproxy.expect(rf"Received {len(fp.names())} parameters", timeout=60.0)
            # (its STATUSTEXT may come before the firmware has heard MAVProxy, and is then
            # not forwarded to SERIAL0: the session is asked)
            deadline = time.monotonic() + 60.0
            while session.preflight.state != "failed":
                assert time.monotonic() < deadline, session.preflight.status()
                await asyncio.sleep(0.1)
            assert session.preflight.failure == "preflight: SERVO1_FUNCTION is 26, needs 73"
            mark = len(mavproxy.out)
            mavproxy.send("param set USV_TELEM_HZ 2")
            # the service's STATUSTEXT and PARAM_VALUE, through the firmware's routing
            await mavproxy.expect(r"AP: USV_TELEM_HZ set to 2", mark)
            mark = len(mavproxy.out)
            mavproxy.send("param fetch USV_TELEM_HZ")
            await mavproxy.expect(r"USV_TELEM_HZ = 2\.0+\b", mark)
            assert session.settings.telemetry_rate_hz == 2.0
            assert "Failed to set USV_TELEM_HZ" not in mavproxy.out
        finally:
            if mavproxy is not None:
                await mavproxy.stop()
            stop.set()
            await asyncio.wait_for(running, 30.0)
            firmware.close()

    asyncio.run(body())
