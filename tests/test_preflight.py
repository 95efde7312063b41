"""The preflight: the autopilot parameters the rc_skid output path depends on, read with
PARAM_REQUEST_READ and judged in the pure session, and the `preflight` command's pure parts
(the command-path check and the report), against messages built as Rover sends them."""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest
import yaml
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from test_session import (
    MISSION,
    PARAM_FILE,
    Driver,
    H,
    answers,
    heartbeat,
    make_session,
    notices,
    param_value,
    position,
    read_param_file,
    rover_params,
    sent,
    wire,
)

from usv_companion import assemble
from usv_companion.commands.preflight import ECHO_REQUESTS, PreflightSession, report, table
from usv_companion.mavlink.events import Send
from usv_companion.mavlink.preflight import (
    ABSENT_ASKS,
    MAX_IN_FLIGHT,
    MISSING_ASKS,
    Preflight,
    PreflightSettings,
    requirements,
)
from usv_companion.mavlink.session import Session
from usv_companion.settings.mission import parse_mission

if TYPE_CHECKING:
    from conftest import CliResult

#: The requirement table of the default mission (channels 1 and 3, PWM 1100/1500/1900,
#: rc_sysid 255): name -> the value needed, as the table shows it.
DEFAULT_TABLE = {
    "FRAME_CLASS": "2", "SERVO1_FUNCTION": "73", "SERVO3_FUNCTION": "74",
    "SERVO1_MIN": "1100", "SERVO1_TRIM": "1500", "SERVO1_MAX": "1900",
    "SERVO3_MIN": "1100", "SERVO3_TRIM": "1500", "SERVO3_MAX": "1900",
    "RC1_MIN": "1100", "RC1_TRIM": "1500", "RC1_MAX": "1900", "RC1_DZ": "0", "RC1_REVERSED": "0",
    "RC3_MIN": "1100", "RC3_TRIM": "1500", "RC3_MAX": "1900", "RC3_DZ": "0", "RC3_REVERSED": "0",
    "RCMAP_ROLL": "1", "RCMAP_THROTTLE": "3", "PILOT_STEER_TYPE": "1", "MANUAL_STR_EXPO": "0",
    "MOT_SLEWRATE": "0", "MOT_THR_MIN": "0", "MOT_THR_MAX": "100", "MOT_THST_EXPO": "0",
    "MOT_THST_ASYM": "1", "RC_OPTIONS": "bit 1 clear", "RC_OVERRIDE_TIME": "(0, 1]",
    "FS_THR_ENABLE": "not 0", "SYSID_MYGCS": "255",
    "MAV_GCS_SYSID": "255, or a range to _HI with it",
    "MAV_GCS_SYSID_HI": "<= MAV_GCS_SYSID, or a range with 255",
}  # fmt: skip


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def run_preflight(
    params: dict[str, float], seconds: float = 1.5, **sections: Any
) -> tuple[Session, list[Any]]:
    """A session whose autopilot (disarmed) answers from `params`, run for `seconds`."""
    s = make_session(**sections)
    d = Driver(s, params)
    return s, d.run(seconds)


def texts(events: list[Any]) -> list[str]:
    return [m.text for m in sent(events, "STATUSTEXT")]


def preflight_texts(events: list[Any]) -> list[str]:
    return [n.text for n in notices(events) if n.text.startswith("preflight")]


# ------------------------------------------------------------------ the requirements


def test_requirement_table_of_the_default_mission() -> None:
    reqs = requirements(PreflightSettings())
    assert {r.name: r.needs for r in reqs} == DEFAULT_TABLE
    assert [r.name for r in reqs] == list(DEFAULT_TABLE)  # the order failures are named in


def test_requirements_follow_the_mission() -> None:
    s = make_session(
        output={"port_channel": 2, "starboard_channel": 4,
                "thrusters": {"pwm_min": 1000, "pwm_trim": 1490, "pwm_max": 2000}},
        link={"rc_sysid": 250},
    )  # fmt: skip
    needs = {r.name: r.needs for r in s.preflight.requirements}
    assert needs["RCMAP_ROLL"] == "2" and needs["RCMAP_THROTTLE"] == "4"
    assert (needs["RC2_MIN"], needs["RC4_TRIM"], needs["SERVO3_MAX"]) == ("1000", "1490", "2000")
    assert "RC1_MIN" not in needs and "RC3_DZ" not in needs
    assert needs["SYSID_MYGCS"] == "250"


@pytest.mark.parametrize("firmware", ["4.5", "4.7"])
def test_the_shipped_parameter_file_passes_on_rover(firmware: str) -> None:
    """Rover's defaults with config/ardupilot/rc_skid.param loaded: passed, one INFO notice
    (also a STATUSTEXT); the other firmware's name of the GCS id is n/a."""
    s, events = run_preflight(rover_params(firmware))
    assert s.preflight.state == "passed"
    assert preflight_texts(events) == ["preflight passed"]
    assert texts(events).count("preflight passed") == 1
    rows = {r["name"]: r["status"] for r in s.status()["preflight"]["table"]}
    other = ("MAV_GCS_SYSID", "MAV_GCS_SYSID_HI") if firmware == "4.5" else ("SYSID_MYGCS",)
    assert {n for n, st in rows.items() if st != "ok"} == set(other)
    assert all(rows[n] == "n/a" for n in other)


def test_a_factory_fresh_rover_fails_with_one_notice_naming_the_first_wrong_parameter() -> None:
    fresh = rover_params(param_file=False)
    s, events = run_preflight(fresh, 3.0)
    assert s.preflight.state == "failed"
    assert preflight_texts(events) == ["preflight: FRAME_CLASS is 1, needs 2"]
    assert texts(events) == ["preflight: FRAME_CLASS is 1, needs 2"]
    wrong = {r["name"] for r in s.preflight.table() if r["status"] == "wrong"}
    assert wrong == {"FRAME_CLASS", "SERVO1_FUNCTION", "SERVO3_FUNCTION", "RC1_DZ", "RC3_DZ",
                     "PILOT_STEER_TYPE", "MOT_SLEWRATE", "RC_OVERRIDE_TIME"}  # fmt: skip
    assert s.status()["preflight"]["failure"] == "preflight: FRAME_CLASS is 1, needs 2"


def test_every_parameter_file_line_is_a_requirement_or_fs_action() -> None:
    """The shipped file sets the requirements Rover's defaults do not meet (and FS_ACTION)."""
    names = set(read_param_file(PARAM_FILE))
    reqs = {r.name for r in requirements(PreflightSettings())}
    assert names - reqs == {"FS_ACTION"}
    fresh = rover_params(param_file=False)
    p = Preflight(PreflightSettings(), 1.0)
    p.start()
    p.values = fresh
    not_met = {r.name for r in p.requirements if not r.alternative and not r.test(fresh[r.name])}
    assert not_met <= names


@pytest.mark.parametrize(
    ("name", "value", "text"),
    [
        ("FRAME_CLASS", 1.0, "preflight: FRAME_CLASS is 1, needs 2"),
        ("PILOT_STEER_TYPE", 0.0, "preflight: PILOT_STEER_TYPE is 0, needs 1"),
        ("SERVO1_FUNCTION", 26.0, "preflight: SERVO1_FUNCTION is 26, needs 73"),
        ("SERVO3_TRIM", 1520.0, "preflight: SERVO3_TRIM is 1520, needs 1500"),
        ("RC1_DZ", 30.0, "preflight: RC1_DZ is 30, needs 0"),
        ("RC3_REVERSED", 1.0, "preflight: RC3_REVERSED is 1, needs 0"),
        ("RCMAP_THROTTLE", 2.0, "preflight: RCMAP_THROTTLE is 2, needs 3"),
        ("MANUAL_STR_EXPO", f32(0.2), "preflight: MANUAL_STR_EXPO is 0.2, needs 0"),
        ("MOT_THST_ASYM", f32(1.5), "preflight: MOT_THST_ASYM is 1.5, needs 1"),
        ("MOT_THR_MAX", 80.0, "preflight: MOT_THR_MAX is 80, needs 100"),
        ("RC_OPTIONS", 34.0, "preflight: RC_OPTIONS is 34, needs bit 1 clear"),
        ("RC_OVERRIDE_TIME", 3.0, "preflight: RC_OVERRIDE_TIME is 3, needs (0, 1]"),
        ("RC_OVERRIDE_TIME", 0.0, "preflight: RC_OVERRIDE_TIME is 0, needs (0, 1]"),
        ("RC_OVERRIDE_TIME", -1.0, "preflight: RC_OVERRIDE_TIME is -1, needs (0, 1]"),
        ("FS_THR_ENABLE", 0.0, "preflight: FS_THR_ENABLE is 0, needs not 0"),
        ("SYSID_MYGCS", 254.0, "preflight: SYSID_MYGCS is 254, needs 255"),
        ("MOT_SLEWRATE", math.nan, "preflight: MOT_SLEWRATE is nan, needs 0"),
        ("FS_THR_ENABLE", math.nan, "preflight: FS_THR_ENABLE is nan, needs not 0"),
    ],
)
def test_each_requirement_refuses(name: str, value: float, text: str) -> None:
    s, events = run_preflight(rover_params() | {name: value})
    assert s.preflight.state == "failed"
    assert preflight_texts(events) == [text]
    assert texts(events) == [text]  # whole in one STATUSTEXT
    assert s.preflight.blocker() == f"preflight failed ({name})"


def test_every_failure_fits_a_statustext_after_not_engaging() -> None:
    """The longest names with the longest needs: each failure notice within 50 characters,
    and the blocker with "not engaging: " too."""
    p = Preflight(PreflightSettings(port_channel=16, starboard_channel=15), 1.0)
    for req in p.requirements:
        assert len(f"preflight: {req.name} is 12345, needs {req.needs}") <= 50 or req.alternative
        assert len(f"not engaging: preflight failed ({req.name})") <= 50


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("FRAME_CLASS", 2.0000002),  # integers arrive as floats
        ("MOT_THST_ASYM", f32(1.0004)),
        ("RC_OVERRIDE_TIME", f32(0.5)),
        ("RC_OVERRIDE_TIME", f32(1.0)),
        ("RC_OPTIONS", 32.0 + 1.0 + 4.0),  # other bits do not matter
        ("FS_THR_ENABLE", 2.0),
    ],
)
def test_values_within_tolerance_and_other_accepted_values_pass(name: str, value: float) -> None:
    s, _ = run_preflight(rover_params() | {name: value})
    assert s.preflight.state == "passed"


@pytest.mark.parametrize(
    ("ids", "result"),
    [
        ({"MAV_GCS_SYSID": 255.0, "MAV_GCS_SYSID_HI": 0.0}, ""),
        ({"MAV_GCS_SYSID": 250.0, "MAV_GCS_SYSID_HI": 255.0}, ""),  # a range holding 255
        ({"MAV_GCS_SYSID": 200.0, "MAV_GCS_SYSID_HI": 255.0}, ""),
        ({"MAV_GCS_SYSID": 250.0, "MAV_GCS_SYSID_HI": 0.0},
         "preflight: MAV_GCS_SYSID is 250, needs 255"),
        ({"MAV_GCS_SYSID": 250.0, "MAV_GCS_SYSID_HI": 250.0},
         "preflight: MAV_GCS_SYSID is 250, needs 255"),  # HI not above: the one id
        ({"MAV_GCS_SYSID": 200.0, "MAV_GCS_SYSID_HI": 250.0},
         "preflight: MAV_GCS_SYSID is 200-250, needs 255"),
        ({}, "preflight: SYSID_MYGCS, MAV_GCS_SYSID missing"),
        ({"SYSID_MYGCS": 255.0, "MAV_GCS_SYSID": 255.0, "MAV_GCS_SYSID_HI": 0.0}, ""),
        ({"SYSID_MYGCS": 1.0, "MAV_GCS_SYSID": 255.0, "MAV_GCS_SYSID_HI": 0.0},
         "preflight: SYSID_MYGCS is 1, needs 255"),  # both names: both must hold it
    ],
)  # fmt: skip
def test_ground_station_id_of_either_release(ids: dict[str, float], result: str) -> None:
    params = {k: v for k, v in rover_params().items() if k != "SYSID_MYGCS"} | ids
    s, events = run_preflight(params, 3.5)  # neither name: missing after ABSENT_ASKS
    assert s.preflight.state == ("failed" if result else "passed")
    assert preflight_texts(events) == [result or "preflight passed"]


def test_a_parameter_the_firmware_lacks_is_missing() -> None:
    """An older Rover without MANUAL_STR_EXPO (added in 4.4): refused, named as missing, once
    passed over ABSENT_ASKS times (a lossy link loses a few answers, not that many in a row):
    asked again at once each time a name asked after it answers, so in a fraction of the
    time ABSENT_ASKS retries take, and asked exactly that often."""
    params = {k: v for k, v in rover_params().items() if k != "MANUAL_STR_EXPO"}
    s = make_session()
    retry = s.settings.link.request_retry_s
    d = Driver(s, params)
    events: list[Any] = []
    asked = 0
    while s.preflight.state in ("idle", "running") and d.t < ABSENT_ASKS * retry:
        step = d.run(H)
        events += step
        asked += sum(m.param_id == "MANUAL_STR_EXPO" for m in sent(step, "PARAM_REQUEST_READ"))
    assert preflight_texts(events) == ["preflight: MANUAL_STR_EXPO is missing, needs 0"]
    assert asked == ABSENT_ASKS and d.t < ABSENT_ASKS * retry / 3  # (the retries: all of it)
    row = next(r for r in s.preflight.table() if r["name"] == "MANUAL_STR_EXPO")
    assert (row["value"], row["status"]) == (None, "missing")


def test_other_output_modes_fail_at_once() -> None:
    for mode in ("rc_passthrough", "actuator"):
        p = Preflight(PreflightSettings(output_mode=mode), 1.0)
        events = p.start()
        text = f"preflight: output.mode {mode} unsupported"
        assert [n.text for n in notices(events)] == [text]
        assert p.state == "failed" and p.blocker() == "preflight failed (output.mode)"


# ------------------------------------------------------------------ the requests


def test_requests_by_name_paced_retried_and_decided_after_a_few_retries() -> None:
    """Once the autopilot is found: PARAM_REQUEST_READ by name (index -1) to (autopilot, 1),
    at most MAX_IN_FLIGHT outstanding, a name passed over (a later one answered first) asked
    again at once; the name the firmware lacks is given up after MISSING_ASKS asks."""
    s = make_session()
    retry = s.settings.link.request_retry_s
    assert s.tick(0.0) == []  # nobody to ask yet
    s.receive(heartbeat(system=7), 0.0)
    first = sent(s.tick(0.0), "PARAM_REQUEST_READ")
    assert len(first) == MAX_IN_FLIGHT
    assert sent(s.tick(0.01), "PARAM_REQUEST_READ") == []  # all in flight
    assert all((m.target_system, m.target_component, m.param_index) == (7, 1, -1) for m in first)
    # the ground station's names first: their absence takes the longest to tell
    assert [m.param_id for m in first[:3]] == ["SYSID_MYGCS", "MAV_GCS_SYSID", "MAV_GCS_SYSID_HI"]
    params = rover_params()
    asked = {m.param_id: 1 for m in first}
    for reply in answers([Send(m) for m in first], params, system=7):
        s.receive(reply, 0.0)
    t = 0.0
    while s.preflight.state == "running" and t < 10.0:
        t = round(t + H, 9)
        events = s.tick(t)
        for m in sent(events, "PARAM_REQUEST_READ"):
            asked[m.param_id] = asked.get(m.param_id, 0) + 1
        for reply in answers(events, params, system=7):
            s.receive(reply, t)
    assert s.preflight.state == "passed"
    assert asked["MAV_GCS_SYSID"] == asked["MAV_GCS_SYSID_HI"] == MISSING_ASKS
    # each round of the missing names ends with one read of the last name answered (the
    # fence that a reply passes them over with)
    assert s.preflight.names[-3] == "SYSID_MYGCS"  # the last name of the table answered
    assert asked["SYSID_MYGCS"] == MISSING_ASKS and asked["FRAME_CLASS"] == 1
    assert set(asked) == {r.name for r in s.preflight.requirements}
    assert t < 2 * retry  # passed over at each round trip (the retries: 4 x retry)


def test_parameter_values_only_from_the_autopilot() -> None:
    s = make_session()
    s.receive(heartbeat(), 0.0)
    s.tick(0.0)
    for system, component in ((1, 190), (42, 1), (255, 190)):
        events = s.receive(param_value("SYSID_MYGCS", 255.0, system, component), 0.1)
        assert "SYSID_MYGCS" not in s.preflight.values
    assert s.counters.rejected == {"PARAM_VALUE not from the autopilot": 3}
    assert [n.text for n in notices(events)] == []  # the first one was the notice
    s.receive(param_value("SYSID_MYGCS", 255.0), 0.1)
    assert s.preflight.values == {"SYSID_MYGCS": 255.0}


def test_an_autopilot_that_does_not_answer_blocks_and_is_asked_again() -> None:
    s, events = run_preflight({}, 3.0)
    assert s.preflight.state == "running"
    assert s.preflight.blocker() == "preflight: reading parameters"
    assert len(sent(events[-200:], "PARAM_REQUEST_READ")) > 0  # still asking
    d = Driver(s, {})
    d.t = 3.0
    d.armed = True
    events = d.run(0.5)
    assert s.phase == "idle"
    assert s.waiting == "preflight: reading parameters"
    assert "not engaging: preflight: reading parameters" in texts(events)


# ------------------------------------------------------------ engagement and reboot


def test_a_failed_preflight_blocks_engagement() -> None:
    s = make_session()
    d = Driver(s, rover_params() | {"PILOT_STEER_TYPE": 0.0})
    d.run(1.5)
    d.armed = True
    events = d.run(1.0)
    assert s.phase == "idle" and not sent(events, "RC_CHANNELS_OVERRIDE")
    assert texts(events) == ["not engaging: preflight failed (PILOT_STEER_TYPE)"]


def test_a_failed_preflight_does_not_pass_by_itself_but_after_a_reboot() -> None:
    params = rover_params() | {"FRAME_CLASS": 1.0}
    s = make_session()
    d = Driver(s, params)
    d.run(1.5)
    assert s.preflight.state == "failed"
    # the operator sets FRAME_CLASS: ArduPilot sends its PARAM_VALUE to every link
    params["FRAME_CLASS"] = 2.0
    events = s.receive(param_value("FRAME_CLASS", 2.0), d.t)
    assert s.preflight.state == "failed" and not notices(events)
    assert s.preflight.values["FRAME_CLASS"] == 2.0  # the table shows it
    # ... and reboots the autopilot, as FRAME_CLASS needs: the preflight runs again
    d.run(1.5)
    s.receive(position(0.1, d.t - 10, d.t - 10), d.t)  # time_boot_ms from zero again
    events = d.run(1.5)
    assert s.preflight.state == "passed" and s.preflight.runs == 2
    assert preflight_texts(events) == ["preflight passed"]


def test_reboot_reruns_the_preflight() -> None:
    s = make_session()
    d = Driver(s)
    d.run(3.0)
    assert s.preflight.state == "passed"
    events = s.receive(position(0.1, d.t - 10, d.t - 10), d.t)  # time_boot_ms from zero again
    assert any("rebooted" in n.text for n in notices(events))
    assert s.preflight.state == "running" and s.preflight.values == {}
    events = d.run(1.5)
    assert len(sent(events, "PARAM_REQUEST_READ")) >= len(s.preflight.requirements)
    assert s.preflight.state == "passed"


def test_a_parameter_broken_while_engaged_is_a_failsafe() -> None:
    s = make_session()
    d = Driver(s)
    d.engage()
    assert s.phase == "engaged"
    events = s.receive(param_value("RC_OVERRIDE_TIME", 0.0), d.t)
    text = "preflight: RC_OVERRIDE_TIME is 0, needs (0, 1]"
    assert [n.text for n in notices(events)] == [text, "preflight failed: neutral"]
    assert texts(events) == [text, "preflight failed: neutral"]
    assert s.phase == "faulted" and s.fault == "neutral"
    tail = sent(d.run(0.5), "RC_CHANNELS_OVERRIDE")
    assert tail and all((m.chan1_raw, m.chan3_raw) == (1500, 1500) for m in tail)
    d.armed = False
    d.run(0.2)
    d.armed = True
    d.run(0.5)
    assert s.phase == "idle"  # and it does not engage again
    assert s.waiting == "preflight failed (RC_OVERRIDE_TIME)"


def test_status_has_the_preflight_table() -> None:
    s, _ = run_preflight(rover_params())
    st = s.status()["preflight"]
    assert st["state"] == "passed" and st["failure"] == ""
    row = st["table"][0]
    assert row == {"name": "FRAME_CLASS", "value": 2.0, "needs": "2", "status": "ok"}


# ------------------------------------------------------- the command's pure parts


class Rover:
    """Answers the check session as Rover does: parameters, acks, RC_CHANNELS that show
    the overrides it accepts (from SYSID_MYGCS)."""

    def __init__(self, s: PreflightSession, params: dict[str, float]) -> None:
        self.s = s
        self.params = params
        self.t = 0.0
        self.armed = False
        self.rc = {ch: 0 for ch in range(1, 19)}  # no receiver
        self.apply_overrides = True
        self.sent: list[Any] = []

    def run(self, seconds: float) -> list[Any]:
        events: list[Any] = []
        replies: list[Any] = []
        for _ in range(round(seconds / H)):
            if round(self.t / H) % 2 == 0:
                events += self.s.receive(heartbeat(self.armed), self.t)
            for reply in replies:
                events += self.s.receive(reply, self.t)
            tick = self.s.tick(self.t)
            events += tick
            replies = self.answer(tick)
            self.t = round(self.t + H, 9)
        return events

    def answer(self, events: list[Any]) -> list[Any]:
        out = answers(events, self.params)
        for e in events:
            if not isinstance(e, Send):
                continue
            m = e.msg
            self.sent.append(e)
            if (
                m.get_type() == "RC_CHANNELS_OVERRIDE"
                and e.system == self.params.get("SYSID_MYGCS")
                and self.apply_overrides
            ):
                for ch in range(1, 9):
                    v = getattr(m, f"chan{ch}_raw")
                    if v != 65535:
                        self.rc[ch] = v if v else self.rc[ch]  # 0: released, keeps its value
            if m.get_type() == "COMMAND_LONG":
                out.append(wire(mavlink.MAVLink_command_ack_message(
                    m.command, mavlink.MAV_RESULT_ACCEPTED, 0, 0, 1, 191)))  # fmt: skip
                if m.command == mavlink.MAV_CMD_REQUEST_MESSAGE and m.param1 == 65:
                    chans = [self.rc[ch] for ch in range(1, 19)]
                    out.append(wire(mavlink.MAVLink_rc_channels_message(
                        round(self.t * 1000), 16, *chans, 255)))  # fmt: skip
        return out


def check_session(**sections: Any) -> PreflightSession:
    data = yaml.safe_load(yaml.safe_dump(MISSION))
    for key, value in sections.items():
        data[key] = {**data.get(key, {}), **value}
    return assemble.session(parse_mission(data), 1.0 / H, kind=PreflightSession)


def test_command_checks_parameters_then_the_echo_and_releases() -> None:
    s = check_session()
    rover = Rover(s, rover_params())
    events = rover.run(3.0)
    assert s.done and s.preflight.state == "passed" and s.path.echoed
    rc = [e for e in rover.sent if e.msg.get_type() == "RC_CHANNELS_OVERRIDE"]
    assert rc and all(e.system == 255 for e in rc)  # from the GCS id
    neutral = [e.msg for e in rc if e.msg.chan3_raw == 1500]
    assert neutral and all(m.chan1_raw == 1500 for m in neutral)
    released = [e.msg for e in rc if e.msg.chan3_raw == 0]
    assert len(released) == s.settings.release_repeats
    assert all(m.chan1_raw == 0 for m in released) and rc[-1].msg.chan3_raw == 0
    requests = [e.msg for e in rover.sent if e.msg.get_type() == "COMMAND_LONG"
                and e.msg.command == mavlink.MAV_CMD_REQUEST_MESSAGE
                and e.msg.param1 != mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION]  # fmt: skip
    assert requests and all(m.param1 == mavlink.MAVLINK_MSG_ID_RC_CHANNELS for m in requests)
    assert "command path: echoed ch1 1500, ch3 1500" in texts(events)
    code, out, err = report(s, "udpin:0.0.0.0:14550", 30.0)
    assert (code, err) == (0, "")
    lines = out.splitlines()
    assert lines[0] == "autopilot: system 1"
    assert lines[1].split() == ["parameter", "value", "needed", "ok"]
    assert lines[2].split() == ["FRAME_CLASS", "2", "2", "ok"]
    assert lines[-2] == ("command path: RC_CHANNELS echoed the neutral override "
                         "(ch1 1500, ch3 1500); channels released")  # fmt: skip
    assert lines[-1] == "ready"
    assert s.shutdown() == []  # nothing owed


def test_command_never_drives() -> None:
    s = check_session()
    rover = Rover(s, rover_params())
    rover.run(1.0)
    assert s.done  # the checks, the echo of the neutral override included, done disarmed
    checked = len(rover.sent)
    rover.armed = True  # armed in MANUAL, the engagement mode
    rover.run(2.0)
    assert s.phase == "idle"
    assert s.waiting == "checking only (preflight command)"
    assert not [e for e in rover.sent[checked:] if e.msg.get_type() == "RC_CHANNELS_OVERRIDE"]


def test_command_path_needs_a_disarmed_vehicle() -> None:
    s = check_session()
    rover = Rover(s, rover_params())
    rover.armed = True
    rover.run(3.0)
    assert not s.done and s.path.state == "waiting"
    assert not [e for e in rover.sent if e.msg.get_type() == "RC_CHANNELS_OVERRIDE"]
    code, out, _ = report(s, "x", 3.0)
    assert code == 2
    assert out.splitlines()[-1] == (
        "not ready: command path: vehicle armed: disarm it to check the command path"
    )


def test_command_path_fails_when_the_overrides_are_not_applied() -> None:
    s = check_session()
    rover = Rover(s, rover_params())
    rover.apply_overrides = False  # e.g. an RC_OVERRIDE_ENABLE switch off
    rover.run(2.0 + ECHO_REQUESTS * s.settings.link.request_retry_s + 1.0)
    assert s.done and not s.path.echoed
    failure = (
        "RC_CHANNELS shows ch1 0, ch3 0, not ch1 1500, ch3 1500: the overrides are not applied"
    )
    assert s.path.failure == failure
    rc = [e.msg for e in rover.sent if e.msg.get_type() == "RC_CHANNELS_OVERRIDE"]
    assert rc[-1].chan3_raw == 0 and rc[-1].chan1_raw == 0  # released all the same
    code, out, _ = report(s, "x", 30.0)
    assert code == 2 and out.splitlines()[-1] == f"not ready: command path: {failure}"


def test_command_stopped_early_releases_what_it_overrode() -> None:
    s = check_session()
    rover = Rover(s, rover_params())
    rover.apply_overrides = False
    rover.run(1.6)  # the preflight passed, the overrides started
    assert s.path.state == "sending"
    owed = [e.msg for e in s.shutdown()]
    assert len(owed) == s.settings.release_repeats
    assert all((m.chan1_raw, m.chan3_raw) == (0, 0) for m in owed)


def test_command_report_of_a_failed_preflight_and_of_silence() -> None:
    s = check_session()
    Rover(s, rover_params() | {"RC1_DZ": 30.0}).run(2.0)
    assert s.done
    code, out, err = report(s, "x", 30.0)
    assert code == 2 and err == ""
    assert "RC1_DZ            30     0" in out and out.splitlines()[-1] == (
        "not ready: preflight: RC1_DZ is 30, needs 0"
    )
    assert report(check_session(), "udpin:0.0.0.0:14550", 5.0) == (
        2,
        "",
        "error: no autopilot heartbeat on udpin:0.0.0.0:14550 within 5 s",
    )
    s = check_session()
    Rover(s, {}).run(1.0)
    assert report(s, "x", 1.0) == (
        2,
        "",
        "error: the autopilot (system 1) answered no PARAM_REQUEST_READ within 1 s",
    )


def test_table_is_aligned() -> None:
    rows = [
        {"name": "A", "value": 2.0, "needs": "2", "status": "ok"},
        {"name": "LONGER_NAME", "value": None, "needs": "0 < t <= 1", "status": "missing"},
    ]
    assert table(rows).splitlines() == [
        "parameter    value  needed      ok",
        "A            2      2           ok",
        "LONGER_NAME  -      0 < t <= 1  missing",
    ]  # fmt: skip


def test_command_without_an_autopilot_is_a_one_line_error(
    run_cli: Callable[..., CliResult], tmp_path: Path
) -> None:
    from usv_companion.harness.pilot import free_udp_port

    path = tmp_path / "mission.yaml"
    path.write_text(yaml.safe_dump(MISSION))
    endpoint = f"udpin:127.0.0.1:{free_udp_port()}"
    r = run_cli("preflight", str(path), "--connect", endpoint, "--timeout", "0.3")
    assert r.code == 2 and r.out == ""
    assert r.err.strip().splitlines()[-1] == (
        f"error: no autopilot heartbeat on {endpoint} within 0.3 s"
    )


# ------------------------------------------------------------------ against the SITL


@pytest.mark.e2e
@pytest.mark.parametrize("stock", [False, True], ids=["shipped-params", "factory-fresh"])
def test_preflight_command_against_the_sitl(
    run_cli: Callable[..., CliResult], tmp_path: Path, stock: bool
) -> None:
    """The SITL as a stock Rover with the shipped parameter file: ready (exit 0), the echo
    seen; factory-fresh: not ready (exit 2), naming the first wrong parameter."""
    import subprocess

    from sitl.launch import shipped_params, start_sitl, stop_sitl
    from usv_companion.harness.pilot import free_udp_port

    path = tmp_path / "mission.yaml"
    path.write_text(yaml.safe_dump(MISSION))
    port = free_udp_port()
    proc = start_sitl(
        path,
        outs=[f"udpout:127.0.0.1:{port}"],
        speedup=1.0,  # the command's clock is the wall clock
        params_files=() if stock else [shipped_params("rc_skid")],
        stdout=subprocess.DEVNULL,
    )
    try:
        r = run_cli(
            "preflight", str(path), "--connect", f"udpin:127.0.0.1:{port}", "--timeout", "30"
        )
    finally:
        stop_sitl(proc)
    lines = r.out.splitlines()
    if stock:
        assert r.code == 2, r.out + r.err
        assert lines[-1].startswith("not ready: preflight: ")
        assert "command path: not checked" in r.out
    else:
        assert r.code == 0, r.out + r.err
        assert lines[-1] == "ready"
        assert "command path: RC_CHANNELS echoed the neutral override" in r.out
