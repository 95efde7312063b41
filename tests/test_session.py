"""The MAVLink session core without sockets: identity, streams, value checks, engagement,
failsafes and outputs, against messages built as an autopilot would send them.

The autopilot of these tests answers the preflight's parameter reads as Rover 4.5 does
after `config/ardupilot/rc_skid.param` was loaded (`ROVER_PARAMS`); the preflight's own
tests are in test_preflight.py.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest
import yaml
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from usv_companion import assemble
from usv_companion.mavlink.events import Notice, Sample, Send
from usv_companion.mavlink.geo import ned_to_geodetic
from usv_companion.mavlink.output import OutputEncoder
from usv_companion.mavlink.protocol import ROVER_MODES, ais_vessel_fields
from usv_companion.mavlink.session import Session
from usv_companion.settings.mission import MissionError, parse_mission
from usv_companion.settings.param_file import read_param_file

ORIGIN = (50.0, -4.0)
MISSION = {
    "name": "unit",
    "origin": {"lat_deg": ORIGIN[0], "lon_deg": ORIGIN[1]},
    "trajectory": {"type": "line", "start_m": [-10.0, -10.0], "velocity_mps": [1.0, 1.0]},
    "targets": [
        {"name": "ship", "r_min_m": 5.0, "position_m": [0.0, 0.0], "mmsi": 235000001,
         "max_age_s": 4.0},
    ],
    "sim": {"rate_hz": 20.0},
    "failsafe": {"state_timeout_s": 0.5, "heartbeat_timeout_s": 2.0},
    # the preflight decides that the other firmware's name of the GCS id is missing after
    # 4 asks: at 1 s with this retry time
    "link": {"request_retry_s": 0.25},
}  # fmt: skip
H = 0.05
REPO = Path(__file__).resolve().parents[1]
PARAM_FILE = REPO / "config" / "ardupilot" / "rc_skid.param"

#: Rover's defaults of the parameters the preflight reads (docs/ardupilot-protocol.md,
#: docs/ardupilot-rc-motors.md), common to 4.5 and 4.7; RC1..RC4_DZ are Rover's 30.
ROVER_DEFAULTS: dict[str, float] = {
    "FRAME_CLASS": 1, "SERVO1_FUNCTION": 26, "SERVO3_FUNCTION": 70,
    **{f"SERVO{n}_{k}": v for n in range(1, 17)
       for k, v in (("MIN", 1100), ("TRIM", 1500), ("MAX", 1900), ("REVERSED", 0))},
    **{f"RC{n}_{k}": v for n in range(1, 17)
       for k, v in (("MIN", 1100), ("TRIM", 1500), ("MAX", 1900), ("REVERSED", 0),
                    ("DZ", 30 if n <= 4 else 0))},
    "RCMAP_ROLL": 1, "RCMAP_THROTTLE": 3, "PILOT_STEER_TYPE": 0, "MANUAL_STR_EXPO": 0.0,
    "MOT_SLEWRATE": 100, "MOT_THR_MIN": 0, "MOT_THR_MAX": 100, "MOT_THST_EXPO": 0.0,
    "MOT_THST_ASYM": 1.0, "RC_OPTIONS": 32, "RC_OVERRIDE_TIME": 3.0, "FS_THR_ENABLE": 1,
    "FS_ACTION": 2,
}  # fmt: skip
#: The ground station's id, by firmware.
GCS_IDS = {"4.5": {"SYSID_MYGCS": 255.0},
           "4.7": {"MAV_GCS_SYSID": 255.0, "MAV_GCS_SYSID_HI": 0.0}}  # fmt: skip
REAL32 = {"MANUAL_STR_EXPO", "MOT_THST_EXPO", "MOT_THST_ASYM", "RC_OVERRIDE_TIME"}


def rover_params(firmware: str = "4.5", param_file: bool = True) -> dict[str, float]:
    """What the autopilot holds: Rover's defaults, then the project's parameter file."""
    params = {k: float(v) for k, v in ROVER_DEFAULTS.items()} | GCS_IDS[firmware]
    return params | (read_param_file(PARAM_FILE) if param_file else {})


ROVER_PARAMS = rover_params()


def param_value(name: str, value: float, system: int = 1, component: int = 1) -> Any:
    """PARAM_VALUE as ArduPilot answers a read by name (index -1, sent as uint16)."""
    kind = mavlink.MAV_PARAM_TYPE_REAL32 if name in REAL32 else mavlink.MAV_PARAM_TYPE_INT16
    return wire(
        mavlink.MAVLink_param_value_message(name.encode(), value, kind, 1000, 65535),
        system, component,
    )  # fmt: skip


#: flight_sw_version of Rover 4.7.0 (its AIS_VESSEL.velocity is in cm/s, as MAVLink says).
ROVER_4_7 = (4 << 24) | (7 << 16)


def answers(events: list[Any], params: dict[str, float], system: int = 1) -> list[Any]:
    """The autopilot's PARAM_VALUE replies to the PARAM_REQUEST_READs among `events`, its
    COMMAND_ACKs of stream and message requests, and AUTOPILOT_VERSION (Rover 4.7)."""
    replies = [
        param_value(m.param_id, params[m.param_id], system)
        for m in sent(events, "PARAM_REQUEST_READ")
        if m.param_id in params
    ]
    for m in sent(events, "COMMAND_LONG"):
        if m.command in (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAV_CMD_REQUEST_MESSAGE):
            replies.append(ack(m.command))
        if m.command == mavlink.MAV_CMD_REQUEST_MESSAGE and m.param1 == 148:
            version = mavlink.MAVLink_autopilot_version_message(
                0, ROVER_4_7, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0
            )
            replies.append(wire(version, system))
    return replies


def make_session(**sections: Any) -> Session:
    data = yaml.safe_load(yaml.safe_dump(MISSION))
    for key, value in sections.items():
        data[key] = {**data.get(key, {}), **value} if isinstance(value, dict) else value
    m = parse_mission(data)
    return assemble.session(m, 1.0 / H)


def wire(msg: Any, system: int = 1, component: int = 1) -> Any:
    """The message as it arrives: packed by `system`/`component` and parsed back."""
    buf = msg.pack(mavlink.MAVLink(None, srcSystem=system, srcComponent=component))
    return mavlink.MAVLink(None).parse_buffer(buf)[0]


def heartbeat(armed: bool = False, mode: str = "MANUAL", system: int = 1) -> Any:
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if armed:
        base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    return wire(
        mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_SURFACE_BOAT, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, base,
            ROVER_MODES[mode], mavlink.MAV_STATE_ACTIVE, 3,
        ),
        system,
    )  # fmt: skip


def position(t: float, x: float, y: float, vn: float = 1.0, ve: float = 1.0, **kw: Any) -> Any:
    lat, lon = ned_to_geodetic(x, y, *ORIGIN)
    fields = {
        "time_boot_ms": round(t * 1000), "lat": round(lat * 1e7), "lon": round(lon * 1e7),
        "alt": 0, "relative_alt": 0, "vx": round(vn * 100), "vy": round(ve * 100), "vz": 0,
        "hdg": 4500,
    }  # fmt: skip
    fields.update(kw)
    return wire(mavlink.MAVLink_global_position_int_message(**fields))


def attitude(t: float, yaw: float = math.pi / 4, yawspeed: float = 0.0) -> Any:
    return wire(
        mavlink.MAVLink_attitude_message(round(t * 1000), 0.0, 0.0, yaw, 0.0, 0.0, yawspeed)
    )


#: EKF_STATUS_REPORT flags of Rover's EKF3 using GPS (attitude, velocities, positions).
EKF_GOOD = 0x033F


def ekf_status(flags: int = EKF_GOOD, variance: float = 0.1) -> Any:
    """EKF_STATUS_REPORT as `NavEKF3_core::send_status_report` fills it."""
    return wire(
        mavlink.MAVLink_ekf_status_report_message(flags, variance, variance, 0.1, variance, 0.0)
    )


def gps_raw(fix_type: int = mavlink.GPS_FIX_TYPE_3D_FIX) -> Any:
    return wire(mavlink.MAVLink_gps_raw_int_message(0, fix_type, 0, 0, 0, 80, 120, 0, 0, 14))


def ais(x: float, y: float, tslc: float = 0.0, mmsi: int = 235000001) -> Any:
    lat, lon = ned_to_geodetic(x, y, *ORIGIN)
    return wire(
        mavlink.MAVLink_ais_vessel_message(
            **ais_vessel_fields(mmsi, lat, lon, math.pi / 2, 1.0, None, tslc)
        ),
        system=1,
        component=mavlink.MAV_COMP_ID_ONBOARD_COMPUTER2,
    )


def ack(command: int, result: int = mavlink.MAV_RESULT_ACCEPTED) -> Any:
    return wire(mavlink.MAVLink_command_ack_message(command, result, 0, 0, 1, 191))


def sent(events: list[Any], kind: str) -> list[Any]:
    return [e.msg for e in events if isinstance(e, Send) and e.msg.get_type() == kind]


def notices(events: list[Any]) -> list[Notice]:
    return [e for e in events if isinstance(e, Notice)]


class Driver:
    """Feeds a session a consistent vehicle: heartbeats, state, AIS, and control ticks."""

    def __init__(self, session: Session, params: dict[str, float] | None = None) -> None:
        self.s = session
        self.t = 0.0
        self.armed = False
        self.mode = "MANUAL"
        self.state_on = True
        self.ais_on = True
        self.gcs_on = False  # a ground station's heartbeat once a second
        self.nav_on = True  # EKF_STATUS_REPORT and GPS_RAW_INT at 5 Hz, with these values
        self.ekf_flags = EKF_GOOD
        self.variance = 0.1
        self.fix_type = mavlink.GPS_FIX_TYPE_3D_FIX
        self.params = ROVER_PARAMS if params is None else params
        self._replies: list[Any] = []  # answers to the last tick's parameter reads

    def engage(self) -> list[Any]:
        """Run 0.2 s disarmed, then arm (in MANUAL) and run 1 s: the pilot hands over (the
        preflight passes at 1 s)."""
        events = self.run(0.2)
        self.armed = True
        return events + self.run(1.0)

    def run(self, duration: float) -> list[Any]:
        events: list[Any] = []
        for _ in range(round(duration / H)):
            k = round(self.t / H)
            if k % 2 == 0:
                events += self.s.receive(heartbeat(self.armed, self.mode), self.t)
            if self.state_on:
                events += self.s.receive(position(self.t, self.t - 10, self.t - 10), self.t)
                events += self.s.receive(attitude(self.t), self.t)
            if k % 4 == 0 and self.nav_on:
                events += self.s.receive(ekf_status(self.ekf_flags, self.variance), self.t)
                events += self.s.receive(gps_raw(self.fix_type), self.t)
            if k % 20 == 0 and self.ais_on:
                events += self.s.receive(ais(0.0, self.t - 20.0), self.t)
            if k % 20 == 0 and self.gcs_on:
                events += self.s.receive(gcs_heartbeat(), self.t)
            for reply in self._replies:
                events += self.s.receive(reply, self.t)
            tick = self.s.tick(self.t)
            self._replies = answers(tick, self.params)
            events += tick
            self.t = round(self.t + H, 9)
        return events


def gcs_heartbeat(system: int = 255, component: int = 190) -> Any:
    return wire(
        mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3
        ),
        system, component,
    )  # fmt: skip


# ------------------------------------------------------------ identity and streams


def test_learns_sysid_from_the_autopilot_heartbeat_only() -> None:
    s = make_session()
    assert s.tick(0.0) == []  # nothing is sent before the autopilot is known
    s.receive(gcs_heartbeat(), 0.0)
    assert s.sysid is None
    s.receive(heartbeat(system=7), 0.1)
    assert s.sysid == 7
    s.receive(heartbeat(system=9), 0.2)  # a second autopilot does not take over
    assert s.sysid == 7


def test_heartbeat_once_a_second_as_onboard_controller() -> None:
    s = make_session()
    d = Driver(s)
    events = d.run(3.0)
    hbs = sent(events, "HEARTBEAT")
    assert len(hbs) == 3
    assert all(m.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER for m in hbs)
    assert all(m.autopilot == mavlink.MAV_AUTOPILOT_INVALID for m in hbs)


def test_message_intervals_requested_one_at_a_time_retried_and_after_reboot() -> None:
    s = make_session(link={"state_rate_hz": 25.0, "heartbeat_rate_hz": 5.0, "request_retry_s": 1.0})
    s.receive(heartbeat(), 0.0)
    first = sent(s.tick(0.0), "COMMAND_LONG")
    assert [(m.command, m.param1, m.param2) for m in first] == [
        (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0.0, 200000.0)
    ]
    assert sent(s.tick(0.5), "COMMAND_LONG") == []  # waiting for the ack
    assert [m.param1 for m in sent(s.tick(1.01), "COMMAND_LONG")] == [0.0]  # retried
    requested = []
    t = 1.1
    for _ in range(5):
        s.receive(ack(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL), t)
        t += 0.05
        requested += [(m.param1, m.param2) for m in sent(s.tick(t), "COMMAND_LONG")]
    # the state streams, EKF_STATUS_REPORT and GPS_RAW_INT at 5 Hz, then AUTOPILOT_VERSION
    # (REQUEST_MESSAGE 148: the AIS speed unit)
    assert requested == [(33.0, 40000.0), (30.0, 40000.0), (193.0, 200000.0),
                         (24.0, 200000.0), (148.0, 0.0)]  # fmt: skip
    # the autopilot reboots: its clock starts again from zero
    s.receive(position(100.0, 0.0, 0.0), 2.0)
    events = s.receive(position(0.5, 0.0, 0.0), 2.1)
    assert any("rebooted" in n.text for n in notices(events))
    s.receive(heartbeat(), 2.15)
    assert [m.param1 for m in sent(s.tick(2.2), "COMMAND_LONG")] == [0.0]


# ------------------------------------------------------------------ value checks


@pytest.mark.parametrize(
    ("msg", "reason", "detail"),
    [
        (attitude(1.0, yaw=math.nan), "heading out of range",
         "heading nan rad, yaw rate 0 rad/s: not finite"),
        (attitude(1.0, yawspeed=10.0), "yaw rate out of range",
         "yaw rate 10 rad/s beyond 3.14"),  # failsafe.plausible_yaw_rate_dps 180
        (position(1.0, 0.0, 0.0, lat=95 * 10**7), "position out of range",
         "position lat 95 lon -4 deg beyond 90, 180"),
        (position(1.0, 0.0, 0.0, vn=40.0), "speed out of range",
         "speed 40 m/s beyond 15"),  # hypot(40, 1)
        # 15 m/s over the 0.1 s since the last one, plus the 5 m margin
        (position(1.0, 500.0, 0.0), "position jump", "position jump 500 m beyond 6.5"),
        (position(0.5, 0.0, 0.0), "out of order", "position out of order"),
        # the autopilot's clock is the session's (0.9 s stamped, received at 0.9 s): 3.5 s
        # stamped, received at 1.0 s, is 2.5 s ahead
        (attitude(3.5), "timestamp from the future",
         "attitude time 2.5 s ahead of its clock, beyond 1"),
    ],
)  # fmt: skip
def test_bad_values_are_rejected_whole(msg: Any, reason: str, detail: str) -> None:
    s = make_session()
    s.receive(heartbeat(), 0.0)
    s.receive(position(0.9, 0.0, 0.0), 0.9)
    s.receive(attitude(0.9), 0.9)
    before = s.decoder.current()
    events = s.receive(msg, 1.0)
    assert s.decoder.current() == before
    assert s.counters.rejected == {reason: 1}
    assert [n.text for n in notices(events)] == [f"rejected state: {detail}"]


def test_state_in_mission_ned_with_body_velocities() -> None:
    s = make_session()
    s.receive(heartbeat(), 0.0)
    s.receive(position(1.0, 12.0, -7.0, vn=1.0, ve=1.0), 1.0)
    s.receive(attitude(1.0, yaw=math.pi / 4, yawspeed=0.1), 1.0)
    cur = s.decoder.current()
    assert cur is not None
    st = cur.state
    assert st.x == pytest.approx(12.0, abs=0.02) and st.y == pytest.approx(-7.0, abs=0.02)
    assert st.u == pytest.approx(math.sqrt(2.0), abs=1e-6) and st.v == pytest.approx(0, abs=1e-6)
    assert st.r == pytest.approx(0.1)


def test_messages_from_others_do_not_set_the_state() -> None:
    s = make_session()
    s.receive(heartbeat(), 0.0)
    lat, lon = ned_to_geodetic(3.0, 3.0, *ORIGIN)
    forged = mavlink.MAVLink_global_position_int_message(
        1000, round(lat * 1e7), round(lon * 1e7), 0, 0, 0, 0, 0, 0
    )
    s.receive(wire(forged, system=42), 1.0)
    s.receive(attitude(1.0), 1.0)
    assert s.decoder.current() is None


# ------------------------------------------------------------ engagement, failsafes


def test_engages_only_armed_in_mode_with_state_and_target() -> None:
    s = make_session()
    d = Driver(s)
    events = d.run(1.0)
    assert s.phase == "idle" and not sent(events, "RC_CHANNELS_OVERRIDE")
    d.armed, d.mode = True, "HOLD"
    assert not sent(d.run(0.5), "RC_CHANNELS_OVERRIDE")
    d.mode = "MANUAL"
    events = d.run(0.5)
    assert s.phase == "engaged"
    overrides = [e for e in events if isinstance(e, Send)
                 and e.msg.get_type() == "RC_CHANNELS_OVERRIDE"]  # fmt: skip
    assert overrides and all(e.system == 255 for e in overrides)  # from SYSID_MYGCS
    samples = [e.row for e in events if isinstance(e, Sample)]
    assert samples[0]["t"] == 0.0  # the trajectory clock starts at engagement
    assert samples[1]["t"] == pytest.approx(H)


NO_GPS_YET = 0x00A7  # Rover 4.7's SITL before EKF3 uses GPS (constant position mode)


@pytest.mark.parametrize(
    ("change", "why"),
    [
        ({"nav_on": False}, "no EKF_STATUS_REPORT yet"),
        ({"ekf_flags": 0x0400}, "EKF failsafe: not initialised"),
        ({"ekf_flags": 0}, "EKF has no attitude"),
        ({"ekf_flags": mavlink.EKF_ATTITUDE}, "EKF has no horizontal velocity"),
        ({"ekf_flags": NO_GPS_YET}, "EKF has no absolute position"),
        ({"ekf_flags": EKF_GOOD | mavlink.EKF_CONST_POS_MODE},
         "EKF failsafe: constant position mode"),
        ({"variance": 0.8},
         "EKF failsafe: variance compass 0.8, velocity 0.8, position 0.8 beyond 0.8"),
        ({"fix_type": 2}, "GPS fix 2D, needs 3D"),
        ({"fix_type": 1}, "GPS has no fix, needs 3D"),
        ({"fix_type": 0}, "no GPS, needs 3D"),
    ],
)  # fmt: skip
def test_waits_for_what_the_autopilot_trusts(change: dict[str, Any], why: str) -> None:
    s = make_session()
    d = Driver(s)
    for key, value in change.items():
        setattr(d, key, value)
    d.engage()
    d.run(1.0)
    assert s.phase == "idle" and s.waiting == why
    # the notice fits in one STATUSTEXT
    assert len(f"not engaging: {why}") <= 50 or why.startswith("EKF failsafe: variance")
    d.nav_on, d.ekf_flags, d.variance, d.fix_type = True, EKF_GOOD, 0.1, 3
    d.run(0.25)
    assert s.phase == "engaged"


def test_an_ekf_variance_failsafe_and_a_silent_ekf_stream_give_neutral() -> None:
    for change, text in (
        # two of three at FS_EKF_THRESH (`Rover::ekf_over_threshold`)
        ({"variance": 0.9}, "EKF failsafe: variance compass 0.9, velocity 0.9, position 0.9 "
                            "beyond 0.8: neutral"),
        ({"nav_on": False}, "no EKF_STATUS_REPORT for 2.05 s: neutral"),  # 5 Hz, last at 0
    ):  # fmt: skip
        s = make_session()
        d = Driver(s)
        d.engage()
        assert s.phase == "engaged"
        for key, value in change.items():
            setattr(d, key, value)
        events = d.run(2.5)
        assert (s.phase, s.fault) == ("faulted", "neutral")
        assert text in [n.text for n in notices(events)]
        tail = sent(d.run(0.5), "RC_CHANNELS_OVERRIDE")
        assert tail and all(m.chan1_raw == 1500 and m.chan3_raw == 1500 for m in tail)


def test_trajectory_clock_can_start_at_a_utc_time() -> None:
    """engagement.start_utc: no engaging before the autopilot's UTC says so; then the
    trajectory time is UTC minus the start, whenever the pilot handed over."""
    start = "2026-12-15T10:00:00Z"
    epoch = 1797328800.0  # 2026-12-15T10:00:00Z
    s = make_session(engagement={"start_utc": start})
    d = Driver(s)

    def streams(events: list[Any]) -> set[float]:
        return {m.param1 for m in sent(events, "COMMAND_LONG")
                if m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL}  # fmt: skip

    assert mavlink.MAVLINK_MSG_ID_SYSTEM_TIME in streams(d.run(1.0))
    assert mavlink.MAVLINK_MSG_ID_SYSTEM_TIME not in streams(Driver(make_session()).run(1.0))
    d.armed = True
    d.run(1.0)
    assert s.phase == "idle" and "no UTC time" in s.waiting
    utc_at_t0 = epoch - 3.0  # the autopilot's clock: 3 s before the start when d.t == 0
    s.receive(wire(mavlink.MAVLink_system_time_message(round((utc_at_t0 + d.t) * 1e6),
                                                       round(d.t * 1000))), d.t)  # fmt: skip
    d.run(0.5)
    assert s.phase == "idle" and s.waiting.startswith("waiting for the start time")
    events = d.run(1.0)
    assert s.phase == "engaged"
    samples = [e.row for e in events if isinstance(e, Sample)]
    assert samples[0]["t"] == pytest.approx(0.0, abs=H)  # engaged at the start time
    assert samples[-1]["t"] == pytest.approx(d.t - H - 3.0, abs=1e-6)


def test_a_start_time_without_zone_is_refused() -> None:
    with pytest.raises(MissionError, match=r"engagement\.start_utc: give the time zone"):
        make_session(engagement={"start_utc": "2026-12-15T10:00:00"})


def test_waits_for_the_target_of_interest() -> None:
    s = make_session()
    d = Driver(s)
    d.ais_on = False  # no AIS report
    d.run(1.2)
    assert s.preflight.state == "passed"
    d.armed = True
    events = d.run(0.5)
    assert s.phase == "idle"
    assert s.waiting == "no report of target ship"
    assert not sent(events, "RC_CHANNELS_OVERRIDE")


def test_already_armed_in_mode_at_start_waits_for_a_handover() -> None:
    s = make_session()
    d = Driver(s)
    d.armed = True
    d.run(1.0)
    assert s.phase == "idle"
    d.armed = False
    d.run(0.2)
    d.armed = True
    d.run(0.2)
    assert s.phase == "engaged"


def test_disarm_releases_within_one_period() -> None:
    s = make_session()
    d = Driver(s)
    d.engage()
    assert s.phase == "engaged"
    s.receive(heartbeat(armed=False), d.t)
    events = s.tick(d.t)
    rc = sent(events, "RC_CHANNELS_OVERRIDE")
    assert len(rc) == 1 and rc[0].chan1_raw == 0 and rc[0].chan3_raw == 0  # released
    assert [m.text for m in sent(events, "STATUSTEXT")] == ["released: disarmed"]
    assert s.phase == "idle"


def test_state_timeout_gives_neutral_and_a_warning_until_the_pilot_takes_over() -> None:
    s = make_session()
    d = Driver(s)
    d.engage()
    assert s.phase == "engaged"
    d.state_on = False
    events = d.run(1.0)
    assert s.phase == "faulted"
    texts = [(m.severity, m.text) for m in sent(events, "STATUSTEXT")]
    assert texts == [(mavlink.MAV_SEVERITY_WARNING, "vehicle state timeout: neutral")]
    neutral = [m for m in sent(events, "RC_CHANNELS_OVERRIDE") if m.chan3_raw == 1500]
    assert neutral and all(m.chan1_raw == 1500 for m in neutral)
    assert not sent(events[-5:], "HEARTBEAT")
    assert len(sent(events, "HEARTBEAT")) <= 1  # none once faulted
    d.state_on = True
    d.run(0.5)
    assert s.phase == "faulted"  # latched while armed in the mode
    d.mode = "HOLD"
    d.run(0.2)
    assert s.phase == "idle"


def test_heartbeat_loss_stops_commanding() -> None:
    s = make_session()
    d = Driver(s)
    d.engage()
    events = []
    for _ in range(60):  # state keeps coming, heartbeats do not
        d.t = round(d.t + H, 9)
        s.receive(position(d.t, d.t - 10, d.t - 10), d.t)
        s.receive(attitude(d.t), d.t)
        events += s.tick(d.t)
    assert s.phase == "faulted"
    assert any("heartbeat lost" in n.text for n in notices(events))
    after = events[[i for i, e in enumerate(events) if isinstance(e, Notice)][-1] :]
    assert not sent(after, "RC_CHANNELS_OVERRIDE") and not sent(after, "HEARTBEAT")


@pytest.mark.parametrize(
    ("policy", "phase"), [("neutral", "faulted"), ("release", "faulted"), ("continue", "engaged")]
)
def test_target_lost_policy(policy: str, phase: str) -> None:
    s = make_session(failsafe={"target_lost": policy})
    d = Driver(s)
    d.engage()
    assert s.phase == "engaged"
    d.ais_on = False  # AIS stops; the vehicle goes on
    events = d.run(5.5)
    assert s.phase == phase
    assert any(f"target ship lost: {'predicting' if policy == 'continue' else policy}" in n.text
               for n in notices(events))  # fmt: skip
    tail = sent(d.run(0.5), "RC_CHANNELS_OVERRIDE")
    if policy == "neutral":
        assert tail and all(m.chan3_raw == 1500 and m.chan1_raw == 1500 for m in tail)
    elif policy == "release":
        assert not tail


# ------------------------------------------------------------- the ground station


def gcs_texts(events: list[Any]) -> list[tuple[int, str]]:
    return [(m.severity, m.text) for m in sent(events, "STATUSTEXT")
            if m.text.startswith("ground station")]  # fmt: skip


def test_ground_station_watch_starts_only_once_one_is_heard() -> None:
    s = make_session(failsafe={"gcs_timeout_s": 2.0})
    d = Driver(s)
    d.engage()
    events = d.run(6.0)  # no ground station ever
    assert s.phase == "engaged" and not gcs_texts(events)
    assert s.status()["ground_station"] == "unheard"


@pytest.mark.parametrize(
    ("action", "phase"), [("neutral", "faulted"), ("release", "faulted"), ("continue", "engaged")]
)
def test_ground_station_heartbeat_lost(action: str, phase: str) -> None:
    s = make_session(failsafe={"gcs_timeout_s": 2.0, "gcs_lost": action})
    d = Driver(s)
    d.gcs_on = True
    d.engage()
    events = d.run(3.0)
    assert s.phase == "engaged" and not gcs_texts(events)
    assert s.status()["ground_station"] == "heard"
    d.gcs_on = False  # the operator's link goes
    events = d.run(3.0)
    assert s.phase == phase
    said = "continuing" if action == "continue" else action
    assert gcs_texts(events) == [(mavlink.MAV_SEVERITY_WARNING,
                                  f"ground station heartbeat lost: {said}")]  # fmt: skip
    assert s.status()["ground_station"] == "lost"
    i = next(i for i, e in enumerate(events) if isinstance(e, Notice) and "lost" in e.text)
    rc = sent(events[i:], "RC_CHANNELS_OVERRIDE")
    if action == "neutral":
        assert rc and all((m.chan1_raw, m.chan3_raw) == (1500, 1500) for m in rc)
    elif action == "release":
        assert [(m.chan1_raw, m.chan3_raw) for m in rc] == [(0, 0)] * 3
    else:
        assert len(rc) > 10 and len(sent(events[i:], "NAMED_VALUE_FLOAT")) > 0  # driving on
    d.gcs_on = True  # back: a notice; a latched failsafe stays until the pilot takes over
    events = d.run(1.0)
    assert gcs_texts(events) == [(mavlink.MAV_SEVERITY_NOTICE, "ground station heartbeat back")]
    assert s.phase == phase
    if action == "neutral":
        d.mode = "HOLD"
        d.run(0.2)
        d.mode = "MANUAL"
        d.run(0.2)
        assert s.phase == "engaged"


def arm_after_the_ground_station_fell_silent(**failsafe: Any) -> tuple[Session, Driver, list]:
    """A ground station heard for 1.5 s then silent for 3 s; then the pilot arms for 1 s."""
    s = make_session(failsafe={"gcs_timeout_s": 2.0, **failsafe})
    d = Driver(s)
    d.gcs_on = True
    d.run(1.5)
    d.gcs_on = False
    d.run(3.0)
    d.armed = True
    return s, d, d.run(1.0)


def test_ground_station_lost_while_idle_blocks_engaging() -> None:
    s, d, events = arm_after_the_ground_station_fell_silent()
    assert s.phase == "idle" and s.waiting == "no ground station heartbeat"
    assert not sent(events, "RC_CHANNELS_OVERRIDE")
    d.gcs_on = True
    d.run(1.0)
    assert s.phase == "engaged"
    s, _, events = arm_after_the_ground_station_fell_silent(gcs_lost="continue")
    assert s.phase == "engaged"
    assert gcs_texts(events) == [(mavlink.MAV_SEVERITY_WARNING,
                                  "ground station heartbeat lost: continuing")]  # fmt: skip


@pytest.mark.parametrize(
    ("system", "component", "kind"),
    [
        (1, 191, mavlink.MAV_TYPE_GCS),  # the service's own id
        (42, 190, mavlink.MAV_TYPE_GCS),  # not one of link.gcs_sysids
        (255, 190, mavlink.MAV_TYPE_ONBOARD_CONTROLLER),  # not a ground station
    ],
)
def test_only_ground_station_heartbeats_start_the_watch(
    system: int, component: int, kind: int
) -> None:
    s = make_session(failsafe={"gcs_timeout_s": 2.0})
    d = Driver(s)
    d.engage()
    hb = mavlink.MAVLink_heartbeat_message(kind, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)
    s.receive(wire(hb, system, component), d.t)
    d.run(4.0)
    assert s.phase == "engaged" and s.status()["ground_station"] == "unheard"


def test_telemetry_named_values() -> None:
    s = make_session(link={"telemetry_rate_hz": 2.0})
    d = Driver(s)
    d.run(1.2)  # the preflight passes at 1 s
    d.armed = True
    events = d.run(2.0)
    names = [m.name for m in sent(events, "NAMED_VALUE_FLOAT")]
    assert set(names) == {"cbf_B", "cbf_I_J", "filter_on", "near_m", "track_err", "outpaced"}
    assert names.count("near_m") == 4
    near = [m.value for m in sent(events, "NAMED_VALUE_FLOAT") if m.name == "near_m"]
    assert all(v > 5.0 for v in near)


# ------------------------------------------------------------------------ outputs


@pytest.mark.parametrize("left,right", [(0.3, 0.1), (-0.5, 0.5), (1.0, 0.2), (0.0, 0.0)])
def test_rc_skid_setpoint_is_one_paddle_per_thruster(left: float, right: float) -> None:
    """Port on channel 1 (RCMAP_ROLL), starboard on 3 (RCMAP_THROTTLE), to the microsecond."""
    s = make_session()
    enc: OutputEncoder = s.encoder
    msg = enc.setpoint(1, left, right)
    assert (msg.chan1_raw, msg.chan3_raw) == (round(1500 + 400 * left), round(1500 + 400 * right))
    tm = enc.map
    assert tm.normalised_from_pwm(msg.chan1_raw) == pytest.approx(left, abs=0.0013)
    assert tm.normalised_from_pwm(msg.chan3_raw) == pytest.approx(right, abs=0.0013)


@pytest.mark.parametrize(
    ("mode", "why"),
    [("rc_passthrough", "RCIN outputs fail the motors pre-arm check"),
     ("actuator", "Rover has no MAV_CMD_DO_SET_ACTUATOR handler")],
)  # fmt: skip
def test_output_modes_stock_rover_cannot_make_safe_are_refused(mode: str, why: str) -> None:
    with pytest.raises(MissionError, match=rf"output\.mode: {mode} cannot be made safe.*{why}"):
        make_session(output={"mode": mode})


def test_telemetry_rate_set_as_a_parameter() -> None:
    """USV_TELEM_HZ (component 191's parameter, tests/test_params.py) sets the rate of the
    NAMED_VALUE_FLOAT telemetry as link.telemetry_rate_hz does."""
    s = make_session(link={"telemetry_rate_hz": 2.0})
    d = Driver(s)
    d.run(1.2)
    ps = mavlink.MAVLink_param_set_message(1, 191, b"USV_TELEM_HZ", 1.0,
                                           mavlink.MAV_PARAM_TYPE_REAL32)  # fmt: skip
    events = s.receive(wire(ps, 255, 190), d.t)
    assert [(m.param_id, m.param_value) for m in sent(events, "PARAM_VALUE")] == [
        ("USV_TELEM_HZ", 1.0)
    ]
    d.armed = True
    events = d.run(4.0)
    assert [m.name for m in sent(events, "NAMED_VALUE_FLOAT")].count("near_m") == 4
    assert s.status()["params"]["USV_TELEM_HZ"] == 1.0
