"""The SITL as a separate process, driven with pymavlink over 127.0.0.1 as a ground station.

Every test starts `python -m sitl` through a fixture that stops it (SIGINT, then SIGKILL)
whatever happens, on a free UDP port. Rates and times are measured in simulated time (the
`time_boot_ms` the SITL sends), so `--speedup` keeps the tests short.
"""

from __future__ import annotations

import math
import os
import socket
import statistics
import subprocess
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pytest
import yaml

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil

from sitl.groundtruth import load_ground_truth
from sitl.launch import start_sitl, stop_sitl
from usv_companion.mavlink.geo import geodetic_to_ned
from usv_companion.mavlink.protocol import parse_ais_vessel, parse_radar_track
from usv_companion.model import VesselParams, VesselState, rk4_step, steady_surge_speed

pytestmark = pytest.mark.e2e

mavlink = mavutil.mavlink
ORIGIN = (50.36, -4.14)
BASE: dict[str, Any] = {
    "name": "sitl-test",
    "origin": {"lat_deg": ORIGIN[0], "lon_deg": ORIGIN[1]},
    "trajectory": {"type": "line", "start_m": [0.0, 0.0], "velocity_mps": [0.0, 0.0]},
    "initial_state": {"u_mps": 0.0, "heading_deg": 0.0},
}
#: The parameter file the project ships for rc_skid, loaded as a user loads it onto the boat.
SHIPPED = Path(__file__).resolve().parents[1] / "config" / "ardupilot" / "rc_skid.param"


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Client:
    """A ground station (system 255) listening where the SITL sends."""

    def __init__(self, port: int) -> None:
        self.conn = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{port}", source_system=255, source_component=190
        )
        self.sim_ms = 0

    def recv(self, kind: str | list[str], timeout: float = 5.0) -> Any:
        """The next message of that type (wall timeout), tracking the SITL's sim time."""
        deadline = time.monotonic() + timeout
        kinds = [kind] if isinstance(kind, str) else kind
        while (left := deadline - time.monotonic()) > 0:
            msg = self.conn.recv_match(blocking=True, timeout=left)
            if msg is None:
                break
            if hasattr(msg, "time_boot_ms"):
                self.sim_ms = msg.time_boot_ms
            if msg.get_type() in kinds:
                return msg
        raise AssertionError(f"no {kinds} within {timeout} s")

    def collect(self, kind: str, sim_seconds: float, timeout: float = 30.0) -> list[Any]:
        """Every `kind` message over the next `sim_seconds` of simulated time."""
        out: list[Any] = []
        start = None
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            msg = self.conn.recv_match(blocking=True, timeout=0.5)
            if msg is None:
                continue
            if hasattr(msg, "time_boot_ms"):
                self.sim_ms = msg.time_boot_ms
                start = self.sim_ms if start is None else start
            if msg.get_type() == kind:
                out.append(msg)
            if start is not None and self.sim_ms - start >= sim_seconds * 1000:
                return out
        raise AssertionError(f"{sim_seconds} simulated s did not pass within {timeout} s")

    def command(self, cmd: int, *params: float) -> int:
        """COMMAND_LONG, retried until its COMMAND_ACK; returns the result."""
        p = [*params, *[0.0] * (7 - len(params))]
        for _ in range(10):
            self.conn.mav.command_long_send(1, 1, cmd, 0, *p)
            try:
                ack = self.recv("COMMAND_ACK", timeout=0.5)
            except AssertionError:
                continue
            if ack.command == cmd:
                return ack.result
        raise AssertionError(f"no COMMAND_ACK for {cmd}")

    def arm(self) -> None:
        assert self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED

    def interval(self, msg_id: int, hz: float) -> None:
        result = self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)
        assert result == mavlink.MAV_RESULT_ACCEPTED

    def rc(self, values: dict[int, int]) -> None:
        raw = [values.get(ch, 65535 if ch <= 8 else 0) for ch in range(1, 19)]
        self.conn.mav.rc_channels_override_send(1, 1, *raw)

    def close(self) -> None:
        self.conn.close()


class Run(NamedTuple):
    """A started SITL: the client talking to it, its log folder, its process."""

    client: Client
    log: Path
    proc: subprocess.Popen


SitlFactory = Callable[..., Run]


@pytest.fixture
def sitl(tmp_path: Path) -> Iterator[SitlFactory]:
    """Start a SITL on a mission (BASE updated with `changes`) and a client on a free port."""
    procs: list[subprocess.Popen] = []
    clients: list[Client] = []

    def start(
        changes: dict[str, Any] | None = None,
        speedup: float = 10.0,
        params_files: tuple[Path, ...] = (SHIPPED,),
        **kw: Any,
    ) -> Run:
        data = {**BASE, **(changes or {})}
        data["sitl"] = {"ekf_startup_s": 0.0, **data.get("sitl", {})}
        mission = tmp_path / f"mission{len(procs)}.yaml"
        mission.write_text(yaml.safe_dump(data))
        port = free_udp_port()
        client = Client(port)
        clients.append(client)
        log = tmp_path / f"run{len(procs)}"
        procs.append(
            start_sitl(
                mission,
                [f"udpout:127.0.0.1:{port}"],
                speedup=speedup,
                log_dir=log,
                seed=1,
                params_files=params_files,
                **kw,
            )
        )
        client.recv("HEARTBEAT", timeout=5.0)
        return Run(client, log, procs[-1])

    try:
        yield start
    finally:
        for proc in procs:
            stop_sitl(proc)
        for c in clients:
            c.close()


def test_a_ground_station_sees_a_rover_boat_arms_it_and_changes_its_mode(tmp_path: Path) -> None:
    """A factory-fresh boat (no parameter file), in real time: position (0, 0) until the
    EKF has an origin, then the mission's origin."""
    mission = tmp_path / "m.yaml"
    mission.write_text(yaml.safe_dump({**BASE, "sitl": {"ekf_startup_s": 1.0}}))
    port = free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
    proc = start_sitl(mission, [f"udpout:127.0.0.1:{port}"], speedup=1.0)
    try:
        hb = gcs.wait_heartbeat(timeout=2.0)  # real time: within 2 s of the start
        assert hb is not None
        assert hb.type == mavlink.MAV_TYPE_SURFACE_BOAT
        assert hb.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
        assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
        assert gcs.flightmode == "MANUAL" and not gcs.motors_armed()
        gcs.arducopter_arm()
        ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=2.0)
        assert ack.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        gcs.motors_armed_wait()
        gcs.set_mode("HOLD")
        ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=2.0)
        assert (ack.command, ack.result) == (mavlink.MAV_CMD_DO_SET_MODE, 0)
        deadline = time.monotonic() + 3.0
        while gcs.flightmode != "HOLD" and time.monotonic() < deadline:
            gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
        assert gcs.flightmode == "HOLD" and gcs.motors_armed()
        pos = gcs.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=2.0)
        while pos.time_boot_ms < 1000:
            assert (pos.lat, pos.lon) == (0, 0)
            pos = gcs.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=2.0)
        assert (pos.lat, pos.lon) == (round(ORIGIN[0] * 1e7), round(ORIGIN[1] * 1e7))
        assert gcs.recv_match(type="ATTITUDE", blocking=True, timeout=2.0).yaw == 0.0
        gcs.mav.command_long_send(
            1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
            0, 0, 0, 0, 0, 0,
        )  # fmt: skip
        version = gcs.recv_match(type="AUTOPILOT_VERSION", blocking=True, timeout=2.0)
        assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        gcs.param_fetch_one("RC_OVERRIDE_TIME")
        param = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=2.0)
        assert (param.param_id, param.param_value) == ("RC_OVERRIDE_TIME", 3.0)
    finally:
        assert stop_sitl(proc) == 0  # SIGINT is a clean stop
        gcs.close()


def test_constant_thrust_gives_the_drag_balance_speed(sitl: SitlFactory) -> None:
    client = sitl().client
    client.arm()
    client.interval(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20.0)
    start = client.sim_ms
    pos = None
    while client.sim_ms - start < 30000:
        client.rc({1: 1740, 3: 1740})  # both paddles at setpoint 0.6
        msg = client.recv(["LOCAL_POSITION_NED", "SERVO_OUTPUT_RAW"])
        pos = msg if msg.get_type() == "LOCAL_POSITION_NED" else pos
        servo = msg if msg.get_type() == "SERVO_OUTPUT_RAW" else None
    while servo is None:  # the next SERVO_OUTPUT_RAW, while the overrides still flow
        client.rc({1: 1740, 3: 1740})
        servo = client.recv("SERVO_OUTPUT_RAW")
    assert (servo.servo1_raw, servo.servo3_raw) == (1740, 1740)
    expected = steady_surge_speed(VesselParams(), 2 * 0.6 * 2250.0)
    assert pos is not None
    assert math.hypot(pos.vx, pos.vy) == pytest.approx(expected, rel=2e-3)
    assert pos.vx == pytest.approx(expected, rel=2e-3)  # heading north, straight


def test_more_port_thrust_turns_to_starboard(sitl: SitlFactory) -> None:
    client = sitl().client  # rc_skid, MANUAL
    client.arm()
    client.interval(mavlink.MAVLINK_MSG_ID_ATTITUDE, 10.0)
    client.interval(mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 10.0)
    start = client.sim_ms
    yaws = []
    while client.sim_ms - start < 5000:
        client.rc({1: 1580, 3: 1420})  # paddles: port +0.2, starboard -0.2
        att = client.recv("ATTITUDE")
        yaws.append(att.yaw)
    assert att.yawspeed > 0.05
    assert yaws[-1] > yaws[0] + 0.2
    client.rc({1: 1580, 3: 1420})
    servo = client.recv("SERVO_OUTPUT_RAW")
    # each within the microsecond the mixer's float truncation may take off
    assert 1579 <= servo.servo1_raw <= 1580 and 1420 <= servo.servo3_raw <= 1421


def test_the_companion_stopping_and_a_disarm_give_zero_thrust(sitl: SitlFactory) -> None:
    """Overrides stop: 0.5 s later the radio failsafe zeroes the thrust (FS_THR_ENABLE), and
    after FS_TIMEOUT Rover holds. Disarmed while overriding: zero at once. A boat without
    an RC receiver (SIM_RC_FAIL 1), armed while a neutral override is valid RC input."""
    client, log, proc = sitl({"sitl": {"ekf_startup_s": 0.0, "params": {"SIM_RC_FAIL": 1}}})
    client.interval(mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 10.0)
    for _ in range(20):  # until a loop has read the override: no radio failsafe
        client.rc({1: 1500, 3: 1500})
        client.recv("SERVO_OUTPUT_RAW")
        if client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED:
            break
    else:
        raise AssertionError("the SITL did not arm")
    start = client.sim_ms
    while client.sim_ms - start < 2000:
        client.rc({1: 1700, 3: 1700})
        client.recv("SERVO_OUTPUT_RAW")
    last_sent_ms = client.sim_ms
    while client.recv("SERVO_OUTPUT_RAW").servo1_raw != 1500:
        pass
    texts = [client.recv("STATUSTEXT", timeout=5.0).text]
    assert texts == ["Radio Failsafe"]
    while client.recv("HEARTBEAT").custom_mode != 4:  # HOLD
        pass
    assert client.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 0) == mavlink.MAV_RESULT_ACCEPTED
    start = client.sim_ms
    while client.sim_ms - start < 1000:
        client.rc({1: 1700, 3: 1700})
        client.recv("SERVO_OUTPUT_RAW")
    assert client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0) == mavlink.MAV_RESULT_ACCEPTED
    disarmed_ms = client.sim_ms
    while client.sim_ms - disarmed_ms < 1000:
        client.rc({1: 1700, 3: 1700})
        servo = client.recv("SERVO_OUTPUT_RAW")
    assert (servo.servo1_raw, servo.servo3_raw) == (1500, 1500)
    hb = client.recv("HEARTBEAT")
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert stop_sitl(proc) == 0
    gt = load_ground_truth(log)
    t, thrust = gt.series["t"], gt.series["t_left"]
    falls = np.flatnonzero((thrust[:-1] > 0) & (thrust[1:] == 0)) + 1
    failsafe, cut = t[falls[0]], t[falls[1]]  # the radio failsafe, then the disarm
    # the last override reached the SITL a little before the client's last message
    assert 0.4 <= failsafe - last_sent_ms / 1000 <= 1.0
    assert 0.0 <= cut - disarmed_ms / 1000 <= 0.2
    assert thrust[(t > disarmed_ms / 1000 + 0.2)].max() == 0.0


def test_ais_and_radar_reports_match_the_scenario(sitl: SitlFactory) -> None:
    target = {
        "name": "ferry", "r_min_m": 10.0, "position_m": [200.0, -100.0],
        "velocity_mps": [1.5, 2.0], "mmsi": 235000001, "track_id": 42,
    }  # fmt: skip
    changes = {"targets": [target], "sitl": {"ais_interval_s": 2.0, "firmware": "4.7"}}
    client = sitl(changes, speedup=10.0).client
    assert client.collect("AIS_VESSEL", 3.0) == []  # SR0_ADSB = 0: not until asked
    client.interval(mavlink.MAVLINK_MSG_ID_AIS_VESSEL, 4.0)
    ais = [parse_ais_vessel(m) for m in client.collect("AIS_VESSEL", 7.0)]
    assert len(ais) >= 3
    for a in ais:
        assert a.mmsi == 235000001
        # 2.5 m/s is 48.6 knots/10: AIS carries 49 (0.1 kn), AP_AIS 4.7 sends int(252.07) cm/s
        assert a.sog_mps == 2.52
        assert math.degrees(a.cog_rad) == pytest.approx(
            math.degrees(math.atan2(2.0, 1.5)), abs=0.05
        )  # AIS COG in 0.1 deg
        assert math.degrees(a.heading_rad) == pytest.approx(math.degrees(a.cog_rad), abs=0.6)
        assert a.length_m > 0 and a.beam_m > 0
        # the boat has not moved, so the scenario has not started: the ferry waits at its
        # start (sitl.plant); AIS positions are in 1/10000 minute: 0.19 m of latitude
        north, east = geodetic_to_ned(a.lat_deg, a.lon_deg, *ORIGIN)
        assert (north, east) == (pytest.approx(200.0, abs=0.2), pytest.approx(-100.0, abs=0.2))
    radar = client.recv("FOLLOW_TARGET", timeout=5.0)
    assert (radar.get_srcSystem(), radar.get_srcComponent()) == (1, 158)  # a radar driver
    r = parse_radar_track(radar)
    north, east = geodetic_to_ned(r.lat_deg, r.lon_deg, *ORIGIN)
    assert r.track_id == 42 and radar.est_capabilities == 0b011 and r.time_ms > 0
    assert (north, east) == (pytest.approx(200.0, abs=0.02), pytest.approx(-100.0, abs=0.02))
    assert (r.vn_mps, r.ve_mps, r.sigma_m) == (1.5, 2.0, 0.0)


def test_set_message_interval_changes_the_measured_rate(sitl: SitlFactory) -> None:
    client = sitl(speedup=10.0).client

    def rate() -> float:
        msgs = client.collect("ATTITUDE", 6.0)
        times = [m.time_boot_ms / 1000.0 for m in msgs]
        return (len(times) - 1) / (times[-1] - times[0])

    assert rate() == pytest.approx(1.0, rel=0.05)  # Rover's default stream rate
    client.interval(mavlink.MAVLINK_MSG_ID_ATTITUDE, 25.0)
    client.recv("ATTITUDE")
    assert rate() == pytest.approx(25.0, rel=0.05)


def test_packet_loss_and_noise_show_up_at_the_configured_level(sitl: SitlFactory) -> None:
    realism = {"packet_loss": 0.3, "position_noise_m": 1.5, "heading_noise_deg": 2.0}
    target = {"name": "buoy", "r_min_m": 5.0, "position_m": [50.0, 0.0], "track_id": 3,
              "position_accuracy_m": 2.0}  # fmt: skip
    changes = {"targets": [target], "sitl": {"realism": realism, "radar_interval_s": 0.1}}
    client = sitl(changes, speedup=10.0).client
    client.interval(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20.0)
    client.interval(mavlink.MAVLINK_MSG_ID_ATTITUDE, 20.0)
    msgs = client.collect("LOCAL_POSITION_NED", 30.0, timeout=60.0)
    times = [m.time_boot_ms for m in msgs]
    expected = (times[-1] - times[0]) / 50 + 1  # one every 50 ms were sent
    assert len(msgs) / expected == pytest.approx(0.7, abs=0.06)
    assert statistics.pstdev(m.x for m in msgs) == pytest.approx(1.5, rel=0.15)
    assert statistics.pstdev(m.y for m in msgs) == pytest.approx(1.5, rel=0.15)
    radar = [parse_radar_track(m) for m in client.collect("FOLLOW_TARGET", 30.0, timeout=60.0)]
    assert len(radar) / 300 == pytest.approx(0.7, abs=0.08)
    north = [geodetic_to_ned(r.lat_deg, r.lon_deg, *ORIGIN)[0] for r in radar]
    assert statistics.mean(north) == pytest.approx(50.0, abs=0.5)
    assert statistics.pstdev(north) == pytest.approx(2.0, rel=0.15)
    assert {r.sigma_m for r in radar} == {2.0}
    yaws = [math.degrees(m.yaw) for m in client.collect("ATTITUDE", 20.0, timeout=60.0)]
    assert statistics.pstdev(yaws) == pytest.approx(2.0, rel=0.15)


def test_speedup_runs_fifty_seconds_fast_with_the_same_physics(sitl: SitlFactory) -> None:
    client, log, proc = sitl(speedup=10.0, duration_s=50.0)
    client.arm()
    client.interval(mavlink.MAVLINK_MSG_ID_ATTITUDE, 20.0)
    # (port, starboard) paddle PWMs: setpoints (0.8, 0.8), (1.0, 0.2), (-0.3, 0.5), (0.5, 0.5)
    steps = [(1820, 1820), (1900, 1580), (1380, 1700), (1700, 1700)]
    for i, (port, starboard) in enumerate(steps):
        while client.sim_ms < (i + 1) * 10000:
            client.rc({1: port, 3: starboard})
            client.recv("ATTITUDE")
    assert proc.wait(timeout=30.0) == 0  # --duration 50 ends the run by itself
    gt = load_ground_truth(log)
    assert gt.meta["sim_time_s"] == 50.0
    assert 5.0 < gt.meta["sim_time_s"] / gt.meta["wall_time_s"] <= 10.5
    s = gt.series
    assert len(s["t"]) == 50000 and s["t"][-1] == pytest.approx(49.999)
    seen = set(np.round(s["n_left"], 4))
    assert all(any(abs(v - want) < 0.006 for v in seen) for want in (0.8, 1.0, -0.3, 0.5))
    assert s["tau_x"] == pytest.approx(s["t_left"] + s["t_right"])
    assert s["tau_psi"] == pytest.approx((s["t_left"] - s["t_right"]) * 2.0 / 2)
    # open loop: the same thrust sequence through model.rk4_step from the same start
    p = VesselParams()
    state = VesselState(*(s[k][0] for k in ("x", "y", "psi", "u", "v", "r")))
    worst = 0.0
    for k in range(len(s["t"]) - 1):
        state = rk4_step(p, state, s["tau_x"][k], s["tau_psi"][k], 1e-3)
        worst = max(worst, abs(state.x - s["x"][k + 1]), abs(state.y - s["y"][k + 1]))
    assert worst < 1e-9
    assert np.hypot(np.diff(s["x"]), np.diff(s["y"])).sum() > 100.0  # it did go somewhere
