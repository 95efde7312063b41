"""Differential conformance: the built-in SITL's Rover against ArduPilot's own Rover firmware.

Each test sends the same inputs to both, as the ground station (system 255), and compares
what comes back: servo outputs, COMMAND_ACKs, STATUSTEXTs, HEARTBEATs, PARAM_VALUEs. One
row of docs/ARDUPILOT.md's table "The behaviours the service relies on" per test. The
firmware runs its skid-steer toy boat (`-M motorboat-skid`: in MANUAL the physics does not
matter to the servos) with `sitl-bench.param` and `rc_skid.param`, booted once for the
module (`firmware_bench.Bench`); the built-in SITL's `Autopilot` is driven in-process with
the same parameter file as Rover 4.7, one 50 Hz loop at a time (`BuiltIn`). Every test
starts from the same baseline, set over MAVLink on both; times are simulated seconds.
Where the firmware and the port differ, the test pins the difference and the table says
why.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterator, Mapping
from itertools import pairwise
from pathlib import Path
from typing import Any, Protocol

import pytest
from firmware_bench import (
    GCS_SYSID,
    HOLD,
    MANUAL,
    OVERRIDE_PERIOD_S,
    RC_SKID,
    Bench,
    Servo,
    override_values,
)
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from test_sitl_core import ack_result, decoded
from test_sitl_core import command as command_long

from sitl.autopilot import LOOP_HZ, Autopilot
from sitl.rover.params import ParamTable
from usv_companion.settings.param_file import read_param_file

pytestmark = pytest.mark.firmware

SHIPPED = read_param_file(RC_SKID)
#: What every test starts from, on both sides: the shipped file, the receiver, no GCS
#: failsafe, SERVO2 unassigned.
BASELINE = {
    **SHIPPED, "SIM_RC_FAIL": 0, "FS_GCS_ENABLE": 0, "SERVO2_FUNCTION": 0, "RC1_DZ": 0,
    "RC3_DZ": 0, "MANUAL_STR_EXPO": 0, "PILOT_STEER_TYPE": 1, "MOT_STR_THR_MIX": 0.5,
}  # fmt: skip
ACCEPTED, DENIED, FAILED, UNSUPPORTED = 0, 2, 4, 3
#: How far (simulated s) a time measured on the firmware's servo stream may be from the
#: firmware's own: an override leaves up to OVERRIDE_PERIOD_S before the moment measured
#: from, reaches the firmware over UDP in wall time (at SPEEDUP 3, 20 ms of a loaded
#: machine's scheduling are 60 ms simulated), waits for Rover's 20 ms loop, and is seen on
#: the next 25 ms SERVO_OUTPUT_RAW. The port, in lock step, is exact to its 20 ms loop.
STREAM_TOLERANCE_S = 0.25


class Side(Protocol):
    """What a test drives: the firmware's `Bench` or the port's `BuiltIn`."""

    t: float
    servos: list[Servo]
    texts: list[tuple[float, str]]
    modes: list[tuple[float, int]]
    mode: int | None
    armed: bool
    heartbeat: Any

    def override(self, channels: Mapping[int, int] | None) -> None: ...
    def until_overridden(self, channels: Mapping[int, int]) -> None: ...
    def send_override(self, channels: Mapping[int, int], sysid: int = GCS_SYSID) -> None: ...
    def send_heartbeat(self) -> None: ...
    def command(self, cmd: int, *params: float) -> int: ...
    def message_interval(self, msg_id: int) -> int: ...
    def set_param(self, name: str, value: float) -> tuple[float, int]: ...
    def read_param(self, name: str) -> tuple[float, int] | None: ...
    def run_for(self, sim_s: float) -> None: ...


def set_interval_at(ap: Autopilot, msg_id: int, interval_us: int, t: float) -> None:
    """SET_MESSAGE_INTERVAL to the port's autopilot at its time t (s)."""
    ap.handle(command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval_us), t)


def set_two_intervals(fw: Bench, attitude_us: int, gap_s: float, position_us: int) -> None:
    """On the firmware: ATTITUDE to `attitude_us`, GLOBAL_POSITION_INT to `position_us`
    `gap_s` later, then half a second for the buckets to settle."""
    interval = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
    assert fw.command(interval, mavlink.MAVLINK_MSG_ID_ATTITUDE, attitude_us) == ACCEPTED
    fw.run_for(gap_s)
    gpi = mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
    assert fw.command(interval, gpi, position_us) == ACCEPTED
    fw.run_for(0.5)


class BuiltIn:
    """The built-in SITL's autopilot (Rover 4.7) driven in-process with the Bench's API."""

    def __init__(self, params: Mapping[str, float]) -> None:
        self.ap = Autopilot(ParamTable("4.7", params))
        self.loops = 0
        self.t = 0.0
        self.servos: list[Servo] = []
        self.texts: list[tuple[float, str]] = []
        self.modes: list[tuple[float, int]] = []
        self.mode: int | None = self.ap.mode
        self.armed = False
        self.heartbeat: Any = self.ap.heartbeat()
        self.overriding: dict[int, int] | None = None
        self._last_override = -1.0
        self.replies: list[Any] = []

    def _take(self, replies: list[Any]) -> None:
        self.replies += replies
        for r in replies:
            if r.get_type() == "STATUSTEXT":
                self.texts.append((self.t, r.text))

    def _send(self, msg: Any, sysid: int = GCS_SYSID) -> list[Any]:
        return self._handle(decoded(msg, sysid))

    def _handle(self, msg: Any) -> list[Any]:
        replies = self.ap.handle(msg, self.t)
        self._take(replies)
        return replies

    def send_override(self, channels: Mapping[int, int], sysid: int = GCS_SYSID) -> None:
        raw = override_values(channels)
        self._send(mavlink.MAVLink_rc_channels_override_message(1, 1, *raw), sysid)

    def override(self, channels: Mapping[int, int] | None) -> None:
        self.overriding = None if channels is None else dict(channels)
        self._last_override = -1.0

    def until_overridden(self, channels: Mapping[int, int]) -> None:
        """Nothing to wait for: the override goes in at the next loop `run_for` runs."""

    def send_heartbeat(self) -> None:
        self._send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, 8, 0, 0, 0, 3))

    def command(self, cmd: int, *params: float) -> int:
        return ack_result(self._handle(command_long(cmd, *params)))

    def message_interval(self, msg_id: int) -> int:
        replies = self._handle(command_long(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, msg_id))
        assert ack_result(replies) == ACCEPTED, (msg_id, ack_result(replies))
        return next(r.interval_us for r in replies if r.get_type() == "MESSAGE_INTERVAL")

    def set_param(self, name: str, value: float) -> tuple[float, int]:
        msg = mavlink.MAVLink_param_set_message(1, 1, name.encode(), value, 9)
        (echo,) = self._send(msg)
        return echo.param_value, echo.param_type

    def read_param(self, name: str) -> tuple[float, int]:
        (value,) = self._send(mavlink.MAVLink_param_request_read_message(1, 1, name.encode(), -1))
        return value.param_value, value.param_type

    def run_for(self, sim_s: float) -> None:
        end = self.t + sim_s
        while (self.loops + 1) / LOOP_HZ <= end + 1e-9:
            self.loops += 1
            self.t = self.loops / LOOP_HZ
            if self.overriding is not None and self.t - self._last_override >= OVERRIDE_PERIOD_S:
                self._last_override = self.t
                self.send_override(self.overriding)
            self.ap.update(self.t)
            self._take(self.ap.texts)
            self.ap.texts = []
            self.servos.append(Servo(self.t, tuple(self.ap.pwm(n) for n in range(1, 5))))
            self.heartbeat = self.ap.heartbeat()
            self.mode, self.armed = self.ap.mode, self.ap.armed
            self.modes.append((self.t, self.ap.mode))


@pytest.fixture(scope="module")
def firmware(ardurover: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Bench]:
    """One firmware for the module, booted and armed once (its gyros settle first)."""
    bench = Bench(ardurover, tmp_path_factory.mktemp("conformance"), {"SIM_RC_FAIL": 0})
    try:
        bench.boot()
        bench.arm_in_manual()
        assert bench.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0) == ACCEPTED
        yield bench
    finally:
        bench.stop()


@pytest.fixture
def sides(firmware: Bench) -> tuple[Bench, BuiltIn]:
    """(firmware, built-in), both disarmed in MANUAL at BASELINE with no override."""
    fw = firmware
    fw.override(None)
    if fw.armed:
        fw.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    for name, value in BASELINE.items():
        fw.set_param(name, value)
    fw.run_for(1.5)  # earlier overrides lapse (RC_OVERRIDE_TIME 1 s)
    if fw.mode != MANUAL:
        assert fw.command(mavlink.MAV_CMD_DO_SET_MODE, 1, MANUAL) == ACCEPTED
    fw.run_for(0.2)
    assert not fw.armed and fw.mode == MANUAL
    port = BuiltIn(SHIPPED)
    for name, value in BASELINE.items():
        port.set_param(name, value)
    port.run_for(0.2)
    return fw, port


def both(sides: tuple[Bench, BuiltIn], probe: Callable[[Side], Any]) -> tuple[Any, Any]:
    """The probe's result on the firmware and on the built-in SITL."""
    fw, port = sides
    return probe(fw), probe(port)


def arm(side: Side) -> None:
    assert side.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
    side.run_for(0.2)
    assert side.armed


def steady(side: Side, channels: Mapping[int, int], sim_s: float = 0.3) -> tuple[int, int]:
    """(SERVO1, SERVO3) after `channels` has been overridden for `sim_s`, from when the
    autopilot shows the override in effect."""
    side.override(channels)
    side.until_overridden(channels)
    side.run_for(sim_s)
    return side.servos[-1].pair


def first_after(side: Side, t0: float, test: Callable[[Servo], bool]) -> float:
    return next(s.t for s in side.servos if s.t > t0 and test(s))


# -- RC overrides: the GCS id, expiry ---------------------------------------------------------


def test_overrides_only_from_the_gcs_id_and_they_expire(sides: tuple[Bench, BuiltIn]) -> None:
    def probe(side: Side) -> tuple[Any, ...]:
        arm(side)
        for _ in range(10):  # from system 7, not MAV_GCS_SYSID: dropped
            side.send_override({1: 1700, 3: 1700}, sysid=7)
            side.run_for(0.05)
        other = side.servos[-1].pair
        driven = steady(side, {1: 1700, 3: 1600}, 1.0)
        side.override(None)
        last = side.t
        side.run_for(2.0)
        back = first_after(side, last, lambda s: s.pair == (1500, 1500)) - last
        return other, driven, side.servos[-1].pair, side.mode, back

    (*fw, fw_back), (*port, port_back) = both(sides, probe)
    # a lapsed override (RC_OVERRIDE_TIME 1 s) hands back to the receiver's sticks at trim
    assert fw == port == [(1500, 1500), (1700, 1600), (1500, 1500), MANUAL]
    assert port_back == pytest.approx(1.0, abs=1.0 / LOOP_HZ + 1e-9)
    assert fw_back == pytest.approx(1.0, abs=STREAM_TOLERANCE_S)


# -- MANUAL: PWM -> control_in -> skid mixer -> PWM -------------------------------------------

GRID = [(1500, 1700), (1515, 1700), (1700, 1300), (1300, 1300), (1600, 1500), (1900, 1900),
        (1100, 1700), (1530, 1530), (1545, 1440), (1250, 1800)]  # fmt: skip


@pytest.mark.parametrize(
    "params",
    [
        {"PILOT_STEER_TYPE": 1},
        {"PILOT_STEER_TYPE": 0, "RC1_DZ": 30, "RC3_DZ": 30},
        {"PILOT_STEER_TYPE": 3},
        {"PILOT_STEER_TYPE": 2, "MANUAL_STR_EXPO": 0.5},
        {"PILOT_STEER_TYPE": 0, "MOT_THR_MIN": 10, "MOT_THR_MAX": 80},
        {"PILOT_STEER_TYPE": 0, "MOT_THST_EXPO": 0.4, "MOT_THST_ASYM": 2, "MOT_STR_THR_MIX": 0.2},
    ],
    ids=["paddles", "default-dz", "steer-3", "steer-2-expo", "thr-min-max", "expo-asym-mix"],
)
def test_manual_outputs_over_a_grid_of_sticks(
    sides: tuple[Bench, BuiltIn], params: dict[str, float]
) -> None:
    def probe(side: Side) -> list[tuple[int, int]]:
        for name, value in params.items():
            side.set_param(name, value)
        arm(side)
        return [steady(side, {1: s, 3: t}) for s, t in GRID]

    fw, port = both(sides, probe)
    assert fw == port


def test_slew_from_rest_and_trim_when_disarmed(sides: tuple[Bench, BuiltIn]) -> None:
    """MOT_SLEWRATE 100 %/s: full throttle from rest takes a second; a disarm gives trim."""

    def probe(side: Side) -> tuple[Any, ...]:
        side.set_param("MOT_SLEWRATE", 100)
        arm(side)
        start = side.t
        full = steady(side, {1: 1900, 3: 1900}, 1.5)
        ramp = first_after(side, start, lambda s: s.pair == (1900, 1900)) - start
        assert side.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0) == ACCEPTED
        side.run_for(0.1)
        return full, ramp, side.servos[-1].pair

    (fw_full, fw_ramp, fw_off), (port_full, port_ramp, port_off) = both(sides, probe)
    assert fw_full == port_full == (1900, 1900) and fw_off == port_off == (1500, 1500)
    assert port_ramp == pytest.approx(1.0, abs=1e-9)
    assert fw_ramp == pytest.approx(1.0, abs=STREAM_TOLERANCE_S)


# -- arming checks ------------------------------------------------------------------------------


def test_the_motors_pre_arm_check(sides: tuple[Bench, BuiltIn]) -> None:
    """Only one skid output: "PreArm: check skid steering config" (AP_MotorsUGV)."""

    def probe(side: Side) -> tuple[int, list[str]]:
        side.set_param("SERVO3_FUNCTION", 0)
        side.run_for(1.0)
        n = len(side.texts)
        result = side.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        side.run_for(0.2)
        if side.armed:
            side.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        side.set_param("SERVO3_FUNCTION", 74)
        side.run_for(1.0)
        return result, [text for _, text in side.texts[n:] if "PreArm" in text or "Arm:" in text]

    fw, port = both(sides, probe)
    assert fw == port == (FAILED, ["PreArm: check skid steering config"])


def test_without_a_receiver_arming_is_refused_until_overrides_flow(
    sides: tuple[Bench, BuiltIn],
) -> None:
    def probe(side: Side) -> tuple[Any, ...]:
        side.set_param("SIM_RC_FAIL", 1)
        side.run_for(1.5)  # the receiver's last frame is stale on both
        n = len(side.texts)
        refused = side.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        side.run_for(0.1)
        texts = [text for _, text in side.texts[n:] if text.startswith(("Arm", "PreArm"))]
        side.override({1: 1500, 3: 1500})
        side.run_for(0.5)
        accepted = side.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        side.run_for(0.1)
        side.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        side.set_param("SIM_RC_FAIL", 0)
        return refused, texts, accepted

    fw, port = both(sides, probe)
    assert fw == port == (FAILED, ["Arm: Radio failsafe on"], ACCEPTED)


# -- RCIN outputs, commands ----------------------------------------------------------------------


def test_rcin_outputs_copy_the_rc_input_in_any_mode(sides: tuple[Bench, BuiltIn]) -> None:
    """SERVO2 as RCIN9: the override's PWM disarmed and in HOLD; the receiver's once it
    lapses; without a receiver the last override's PWM stays."""

    def probe(side: Side) -> tuple[int, ...]:
        side.set_param("SERVO2_FUNCTION", 59)
        side.override({9: 1900})
        side.run_for(0.3)
        disarmed = side.servos[-1].outputs[1]
        side.command(mavlink.MAV_CMD_DO_SET_MODE, 1, HOLD)
        side.run_for(0.3)
        in_hold = side.servos[-1].outputs[1]
        side.override(None)
        side.run_for(1.5)
        lapsed = side.servos[-1].outputs[1]
        side.set_param("SIM_RC_FAIL", 1)
        side.override({9: 1300})
        side.run_for(0.3)
        side.override(None)
        side.run_for(2.0)
        kept = side.servos[-1].outputs[1]
        side.set_param("SIM_RC_FAIL", 0)
        side.set_param("SERVO2_FUNCTION", 0)
        return disarmed, in_hold, lapsed, kept

    fw, port = both(sides, probe)
    # the SITL's receiver has 8 channels: RCIN9 reads 0 once the override lapses
    assert fw == port == (1900, 1900, 0, 1300)


def test_commands_rover_lacks_are_unsupported(sides: tuple[Bench, BuiltIn]) -> None:
    def probe(side: Side) -> tuple[int, ...]:
        return (
            side.command(mavlink.MAV_CMD_DO_SET_ACTUATOR, 0.5, 0.5, 0, 0, 0, 0, 0),
            side.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4),
            side.command(mavlink.MAV_CMD_DO_SET_MODE, 1, MANUAL),
        )

    fw, port = both(sides, probe)
    assert fw == port == (UNSUPPORTED, ACCEPTED, ACCEPTED)


# -- failsafes ------------------------------------------------------------------------------------


def test_the_radio_failsafe_without_a_receiver(sides: tuple[Bench, BuiltIn]) -> None:
    """Overrides stop: MANUAL's input zeroed 500 ms after the last, "Radio Failsafe" and
    HOLD FS_TIMEOUT (1.5 s) later, CRITICAL while it lasts."""

    def probe(side: Side) -> tuple[Any, ...]:
        side.set_param("SIM_RC_FAIL", 1)
        side.override({1: 1500, 3: 1500})
        side.run_for(0.5)
        arm(side)
        steady(side, {1: 1700, 3: 1700}, 1.0)
        side.override(None)
        last = side.t
        n = len(side.texts)
        side.run_for(3.0)
        zero = first_after(side, last, lambda s: s.pair == (1500, 1500)) - last
        hold = next(t for t, mode in side.modes if t > last and mode == HOLD) - last
        texts = [text for _, text in side.texts[n:]]
        status = side.heartbeat.system_status
        side.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        side.set_param("SIM_RC_FAIL", 0)
        return zero, hold, texts, status

    (fw_zero, fw_hold, *fw_rest), (port_zero, port_hold, *port_rest) = both(sides, probe)
    assert fw_rest == port_rest == [["Radio Failsafe"], mavlink.MAV_STATE_CRITICAL]
    # the firmware's times carry its stream's and the bench's sampling (<= 0.1 s)
    assert port_zero == pytest.approx(0.5, abs=0.03) and fw_zero == pytest.approx(0.5, abs=0.1)
    assert port_hold == pytest.approx(2.0, abs=0.03) and fw_hold == pytest.approx(2.0, abs=0.15)


def test_the_gcs_failsafe_is_refreshed_by_overrides(sides: tuple[Bench, BuiltIn]) -> None:
    """FS_GCS_ENABLE 1, one GCS heartbeat: the overrides keep it quiet; FS_GCS_TIMEOUT (5 s)
    after the last one the GCS bit, and FS_TIMEOUT (1.5 s) later HOLD, announced by the
    radio check's call to `failsafe_trigger`: "Radio Failsafe"; a heartbeat clears it."""

    def probe(side: Side) -> tuple[Any, ...]:
        side.set_param("FS_GCS_ENABLE", 1)
        side.send_heartbeat()  # the GCS seen: the check starts
        arm(side)
        n = len(side.texts)
        steady(side, {1: 1600, 3: 1600}, 7.0)
        quiet = [text for _, text in side.texts[n:] if "Failsafe" in text]
        side.override(None)
        last = side.t
        n = len(side.texts)
        side.run_for(8.0)
        hold = next(t for t, mode in side.modes if t > last and mode == HOLD) - last
        status = side.heartbeat.system_status
        side.send_heartbeat()
        side.run_for(0.5)
        texts = [text for _, text in side.texts[n:] if "Failsafe" in text]
        side.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        side.set_param("FS_GCS_ENABLE", 0)
        return quiet, texts, status, hold

    fw, port = both(sides, probe)
    assert (
        fw[:3]
        == port[:3]
        == ([], ["Radio Failsafe", "GCS Failsafe Cleared"], mavlink.MAV_STATE_CRITICAL)
    )
    assert port[3] == pytest.approx(6.5, abs=0.05) and fw[3] == pytest.approx(6.5, abs=0.2)


# -- streams, heartbeat, parameters ------------------------------------------------------------


def test_set_message_interval_rules(sides: tuple[Bench, BuiltIn]) -> None:
    att, gpi = mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
    cases = [
        (9999, 100_000, 0),  # no such ap_message: DENIED
        (att, 100_000, 1),  # param3 != 0: DENIED in 4.7
        (att, -5, 0),  # negative other than -1: DENIED in 4.7
        (att, 10_000, 0),  # faster than 0.8 x the 50 Hz loop: DENIED in 4.7
        (att, 100_000, 0),
        (att, -1, 0),
        (att, 0, 0),  # back to the default
        (gpi, 200_000, 0),
    ]

    def probe(side: Side) -> list[int]:
        return [
            side.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, m, us, p3) for m, us, p3 in cases
        ]

    fw, port = both(sides, probe)
    assert fw == port == [DENIED, DENIED, DENIED, DENIED, ACCEPTED, ACCEPTED, ACCEPTED, ACCEPTED]


#: Ten messages the bench leaves at their streams' rates, each set to an interval of its
#: own (510, 520, ... 600 ms), and an eleventh set to 513 ms.
TEN = ("SYS_STATUS", "VFR_HUD", "GPS_RAW_INT", "SYSTEM_TIME", "LOCAL_POSITION_NED",
       "EKF_STATUS_REPORT", "AHRS", "AHRS2", "VIBRATION", "BATTERY_STATUS")  # fmt: skip
ELEVENTH = "RAW_IMU"


def test_with_every_bucket_taken_an_interval_shares_the_closest(
    sides: tuple[Bench, BuiltIn],
) -> None:
    """GCS_Common.cpp `set_ap_message_interval`: ten buckets; with none free a message
    joins the bucket of the closest interval, and `get_ap_message_interval` reports the
    bucket's interval (510 ms asked 513); once a bucket empties it is free again (513).
    Whatever buckets the streams held before, ten new intervals fill all ten."""
    interval = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
    ids = [getattr(mavlink, f"MAVLINK_MSG_ID_{name}") for name in (*TEN, ELEVENTH)]
    *ten, eleventh = ids

    def probe(side: Side) -> tuple[int, int]:
        try:
            for k, msg_id in enumerate(ten):
                assert side.command(interval, msg_id, (510 + 10 * k) * 1000) == ACCEPTED
            assert side.command(interval, eleventh, 513_000) == ACCEPTED
            shared = side.message_interval(eleventh)
            assert side.command(interval, ten[0], -1) == ACCEPTED  # its bucket empties
            assert side.command(interval, eleventh, 513_000) == ACCEPTED
            return shared, side.message_interval(eleventh)
        finally:
            for msg_id in ids:  # back to the streams' rates
                side.command(interval, msg_id, 0)

    fw, port = both(sides, probe)
    assert fw == port == (510_000, 513_000)


def test_a_message_set_to_a_new_interval_first_goes_out_one_interval_later(
    sides: tuple[Bench, BuiltIn],
) -> None:
    """GCS_Common.cpp `set_ap_message_interval`: a message set to an interval no bucket
    has gets a free bucket last sent now, so it first goes out one interval later (VFR_HUD
    at 2 s, stopped before), not at once."""
    vfr, interval = mavlink.MAVLINK_MSG_ID_VFR_HUD, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
    fw, port = sides
    try:
        assert fw.command(interval, vfr, -1) == ACCEPTED
        fw.run_for(1.0)  # what was on its way has come
        n = len(fw.sequence)
        assert fw.command(interval, vfr, 2_000_000) == ACCEPTED
        t_set = fw.t  # the firmware's time at the ACK: the set came no later
        assert fw.pump(lambda: "VFR_HUD" in fw.sequence[n:], 4.0), "no VFR_HUD in 4 s"
        fw_first = fw.t - t_set
    finally:
        fw.command(interval, vfr, 0)
    ap = port.ap
    set_interval_at(ap, vfr, -1, 10.0)
    set_interval_at(ap, vfr, 2_000_000, 11.0)
    port_first = next(k for k in range(1, 4000) if vfr in ap.due(11.0 + k * 0.001)) * 0.001
    print(f"first VFR_HUD after the set: firmware {fw_first:.3f} s, port {port_first:.3f} s")
    assert port_first == pytest.approx(2.0, abs=1e-6)
    assert abs(fw_first - 2.0) <= STREAM_TOLERANCE_S, fw_first


def test_streams_go_out_on_the_loop(sides: tuple[Bench, BuiltIn]) -> None:
    """Rover/Rover.cpp runs `GCS::update_send` once a 50 Hz loop: ATTITUDE at 25 ms and
    GLOBAL_POSITION_INT at 100 ms, set 13 ms apart, go out only at loop times (their
    time_boot_ms 20 ms apart, whatever their own phase), ATTITUDE 20 or 40 ms apart, three
    to one (every loop but one in five). Each bucket on a clock of its own, as the built-in
    SITL had them, would send ATTITUDE every 25 ms and GLOBAL_POSITION_INT 13 ms off it."""
    att, gpi = mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
    fw, port = sides
    interval = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
    try:
        set_two_intervals(fw, 25_000, 0.013, 100_000)
        n = len(fw.boot_ms)
        fw.run_for(3.0)
        fw_stamps = fw.boot_ms[n:]
    finally:
        fw.command(interval, att, 0)  # back to the stream's default
        fw.command(interval, gpi, 200_000)  # the bench's
    ap, port_stamps = port.ap, []
    set_interval_at(ap, att, 25_000, 10.0)
    set_interval_at(ap, gpi, 100_000, 10.013)
    for k in range(500, 3500):  # 10.5 to 13.5 s, at the port's 1 kHz physics
        t = 10.0 + k * 0.001
        port_stamps += [
            (mavlink.mavlink_map[m].msgname, round(t * 1000)) for m in ap.due(t) if m in (att, gpi)
        ]

    def loop_phases(stamps: list[tuple[str, int]]) -> Counter[int]:
        """How many stamps at each time modulo the 20 ms loop, off the commonest."""
        mods = Counter(ms % 20 for _, ms in stamps)
        phase = mods.most_common(1)[0][0]
        return Counter((ms - phase + 10) % 20 - 10 for _, ms in stamps)

    def gaps(stamps: list[tuple[str, int]]) -> Counter[int]:
        """ATTITUDE's gaps, to the loop (ms)."""
        times = [ms for kind, ms in stamps if kind == "ATTITUDE"]
        return Counter(20 * round((b - a) / 20) for a, b in pairwise(times))

    port_gaps, fw_gaps = gaps(port_stamps), gaps(fw_stamps)
    fw_phases = loop_phases(fw_stamps)
    print(f"ATTITUDE gaps: firmware {dict(fw_gaps)}, port {dict(port_gaps)}; "
          f"firmware's stamps off the loop (ms): {dict(fw_phases)}")  # fmt: skip
    assert set(loop_phases(port_stamps)) == {0}
    assert sum(kind == "GLOBAL_POSITION_INT" for kind, _ in port_stamps) == 30
    assert port_gaps == {20: 89, 40: 30}
    assert len(fw_stamps) > 100 and sum(fw_phases[d] for d in (-1, 0, 1)) == len(fw_stamps)
    assert set(fw_gaps) <= {20, 40} and 2.5 <= fw_gaps[20] / fw_gaps[40] <= 3.5, fw_gaps


def test_heartbeat_fields(sides: tuple[Bench, BuiltIn]) -> None:
    def probe(side: Side) -> list[tuple[int, int, int]]:
        out = []

        def look() -> None:
            side.run_for(0.3)
            hb = side.heartbeat
            out.append((hb.custom_mode, hb.base_mode, hb.system_status))

        look()  # MANUAL, disarmed
        arm(side)
        look()  # MANUAL, armed
        side.command(mavlink.MAV_CMD_DO_SET_MODE, 1, HOLD)
        look()  # HOLD, armed
        side.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        look()  # HOLD, disarmed
        return out

    fw, port = both(sides, probe)
    assert fw == port == [(0, 65, 4), (0, 193, 4), (4, 129, 3), (4, 1, 3)]


def test_reads_are_answered_in_order_and_a_name_it_lacks_not_at_all(
    sides: tuple[Bench, BuiltIn],
) -> None:
    """What the preflight's rule for a missing parameter rests on (`mavlink.preflight`): a
    burst of PARAM_REQUEST_READ by name is answered in the order asked, and a name the
    firmware lacks (this 4.7 build has neither SYSID_MYGCS nor MAV_GCS_SYSID_HI) gets no
    PARAM_VALUE, so a later name's answer passes it over. The port answers in order and
    leaves out what its table lacks, alike."""
    fw, port = sides
    names = ["FRAME_CLASS", "MAV_GCS_SYSID_HI", "SYSID_MYGCS", "RC1_MIN", "MAV_GCS_SYSID",
             "RC3_MAX"]  # fmt: skip
    expected = ["FRAME_CLASS", "RC1_MIN", "MAV_GCS_SYSID", "RC3_MAX"]
    start = len(fw.param_order)
    for name in names:
        fw.conn.mav.param_request_read_send(1, 1, name.encode(), -1)

    def answered() -> list[str]:
        return [n for n in fw.param_order[start:] if n in names]

    assert fw.pump(lambda: len(answered()) >= len(expected), 3.0, 20.0)
    fw.run_for(1.0)  # time for a late answer to the missing names
    replies = [port._send(mavlink.MAVLink_param_request_read_message(1, 1, n.encode(), -1))
               for n in names]  # fmt: skip
    assert answered() == expected
    # the port serves MAV_GCS_SYSID_HI, which this build lacks (docs/ARDUPILOT.md)
    assert [r.param_id for rs in replies for r in rs] == [
        "FRAME_CLASS", "MAV_GCS_SYSID_HI", "RC1_MIN", "MAV_GCS_SYSID", "RC3_MAX",
    ]  # fmt: skip


def test_packets_sent_in_one_datagram_are_each_read(firmware: Bench) -> None:
    """What the service's held sends rest on (`Transport.send`'s `hold`: a step's telemetry
    in one datagram): the firmware reads a datagram of several packets as it reads them one
    a datagram. Four PARAM_REQUEST_READs in one datagram are each answered, in order."""
    names = ["RC1_MIN", "RC1_MAX", "RC3_MIN", "RC3_MAX"]
    mav = firmware.conn.mav
    packets = []
    for name in names:
        packets.append(bytes(mavlink.MAVLink_param_request_read_message(
            1, 1, name.encode(), -1).pack(mav)))  # fmt: skip
        mav.seq = (mav.seq + 1) % 256
    start = len(firmware.param_order)
    firmware.conn.write(b"".join(packets))

    def answered() -> list[str]:
        return [n for n in firmware.param_order[start:] if n in names]

    assert firmware.pump(lambda: len(answered()) >= len(names), 3.0, 20.0)
    assert answered() == names


def test_parameter_defaults_types_and_rounding(sides: tuple[Bench, BuiltIn]) -> None:
    """Every parameter the port serves, read from both (the shipped file loaded on both);
    PARAM_SET of an integer rounds as AP_Param::set_float."""
    fw, port = sides
    names = list(port.ap.params.values)
    fw_values = {n: fw.read_param(n) for n in names}
    port_values = {n: port.read_param(n) for n in names}
    differ = {n for n in names if fw_values[n] != port_values[n]}
    # this firmware (May 2025 master) predates MAV_GCS_SYSID_HI and ARMING_SKIPCHK (it has
    # ARMING_CHECK, 1) and has three MAVLink links (MAV1..MAV3), the port serves four
    assert differ == {"MAV_GCS_SYSID_HI", "ARMING_SKIPCHK"} | {n for n in names if "MAV4_" in n}
    assert all(fw_values[n] is None for n in differ)
    assert fw.read_param("ARMING_CHECK") == (1.0, mavlink.MAV_PARAM_TYPE_INT32)
    assert fw.set_param("MOT_SLEWRATE", 50.7) == port.set_param("MOT_SLEWRATE", 50.7) == (50, 4)
    fw.set_param("MOT_SLEWRATE", 0)


def test_position_is_zero_until_there_is_one(firmware: Bench) -> None:
    """GLOBAL_POSITION_INT from boot: lat = lon = 0 until the autopilot has a position, then
    never 0 again; the service takes (0, 0) as no fix. The port's rule (test_sitl_core::
    test_position_is_zero_until_the_ekf_has_an_origin) gates it on the EKF origin; the
    firmware's first position comes earlier, with its GPS fix (AHRS on DCM), about 10 s
    before "EKF3 IMU0 origin set"."""
    texts = firmware.texts
    gps = next(t for t, text in texts if text.startswith("GPS 1: detected"))
    origin = next(t for t, text in texts if text == "EKF3 IMU0 origin set")
    first = next(t for t, lat, lon in firmware.positions if lat != 0 or lon != 0)
    assert all(lat == lon == 0 for t, lat, lon in firmware.positions if t < first)
    assert all(lat != 0 and lon != 0 for t, lat, lon in firmware.positions if t >= first)
    assert gps < first < origin - 5.0


def test_the_firmware_never_sends_follow_target(firmware: Bench) -> None:
    """Every message type the module's firmware sent: FOLLOW_TARGET is not among them (the
    built-in SITL's radar tracks come from the radar driver's component instead)."""
    assert "SERVO_OUTPUT_RAW" in firmware.kinds and "FOLLOW_TARGET" not in firmware.kinds


def test_one_interval_goes_out_together_in_ap_message_order(sides: tuple[Bench, BuiltIn]) -> None:
    """GCS_Common.cpp's buckets: ATTITUDE set to 100 ms, then GLOBAL_POSITION_INT 37 ms
    later, join one bucket (with RC_CHANNELS, at 100 ms since the bench's boot) and go out
    back to back, ATTITUDE first (ap_message order). Each message on its own clock, as the
    built-in SITL had them, would send them 37 ms apart."""
    att, gpi = mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
    fw, port = sides
    interval = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL

    def pairs(kinds: list[str]) -> tuple[int, int]:
        """(how many GLOBAL_POSITION_INT, how many of them right after an ATTITUDE)."""
        after = [a for a, b in pairwise(kinds) if b == "GLOBAL_POSITION_INT"]
        return len(after), sum(a == "ATTITUDE" for a in after)

    set_two_intervals(fw, 100_000, 0.037, 100_000)
    n = len(fw.sequence)
    fw.run_for(3.0)
    fw_n, fw_together = pairs(fw.sequence[n:])
    fw.command(interval, att, 0)  # back to the stream's default
    fw.command(interval, gpi, 200_000)  # the bench's
    ap, sequence = port.ap, []
    for msg_id, us in ((mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 25_000),
                       (mavlink.MAVLINK_MSG_ID_RC_CHANNELS, 100_000), (gpi, 200_000),
                       (att, 100_000)):  # fmt: skip
        set_interval_at(ap, msg_id, us, 10.0)
    set_interval_at(ap, gpi, 100_000, 10.037)
    for k in range(500, 3500):  # 10.5 to 13.5 s, at 1 kHz
        sequence += [mavlink.mavlink_map[m].msgname for m in ap.due(10.0 + k * 0.001)]
    port_n, port_together = pairs(sequence)
    assert port_n == 30 and port_together == 30
    assert fw_n >= 25 and fw_together >= 0.9 * fw_n, (fw_n, fw_together)
