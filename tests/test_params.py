"""The service's own MAVLink parameters (component 191), through the pure session: list, read
by name and by index, writes in and out of range, who may write and when, what the values
change, and their persistence beside the mission.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from test_session import (
    MISSION,
    Driver,
    H,
    heartbeat,
    make_session,
    notices,
    rover_params,
    sent,
    wire,
)

from usv_companion import assemble
from usv_companion.control.robust import SafetyConfig
from usv_companion.mavlink import params
from usv_companion.mavlink.params import ParamsChanged, f32
from usv_companion.mavlink.session import Session
from usv_companion.schema import SetupError
from usv_companion.service import param_store
from usv_companion.settings.mission import TargetConfig, parse_mission
from usv_companion.settings.service import FailsafeConfig, LinkConfig

GCS = (255, 190)
ALL = [
    "USV_ENGAGE", "USV_RMIN_MARGIN", "USV_TGT_MMSI_HI", "USV_TGT_MMSI_LO", "USV_STANDOFF",
    "USV_SPEED_MAX", "USV_FS_TGT_LOST", "USV_FS_GCS_LOST", "USV_TELEM_HZ",
]  # fmt: skip
#: Two AIS targets and a planned one.
THREE = [
    {"name": "ship", "r_min_m": 5.0, "position_m": [0.0, 0.0], "mmsi": 235000001,
     "max_age_s": 4.0},
    {"name": "tug", "r_min_m": 6.0, "position_m": [40.0, 0.0], "mmsi": 244000002},
    {"name": "buoy", "r_min_m": 3.0, "position_m": [0.0, 40.0]},
]  # fmt: skip


def known(s: Session) -> Session:
    """The session once it has heard the autopilot (system 1)."""
    s.receive(heartbeat(), 0.0)
    return s


def request_list(target: tuple[int, int] = (1, 191), src: tuple[int, int] = GCS) -> Any:
    return wire(mavlink.MAVLink_param_request_list_message(*target), *src)


def request_read(name: str = "", index: int = -1, target: tuple[int, int] = (1, 191)) -> Any:
    return wire(mavlink.MAVLink_param_request_read_message(*target, name.encode(), index), *GCS)


def param_set(
    name: str,
    value: float,
    src: tuple[int, int] = GCS,
    target: tuple[int, int] = (1, 191),
    kind: int = mavlink.MAV_PARAM_TYPE_REAL32,  # as MAVProxy sends every value to ArduPilot
) -> Any:
    return wire(mavlink.MAVLink_param_set_message(*target, name.encode(), value, kind), *src)


def values(events: list[Any]) -> list[tuple[str, float]]:
    return [(m.param_id, m.param_value) for m in sent(events, "PARAM_VALUE")]


def texts(events: list[Any]) -> list[tuple[int, str]]:
    return [(m.severity, m.text) for m in sent(events, "STATUSTEXT")]


def changed(events: list[Any]) -> list[dict[str, float]]:
    return [e.values for e in events if isinstance(e, ParamsChanged)]


# ------------------------------------------------------------------ the table


def test_table_names_types_and_ranges_come_from_the_mission_schema() -> None:
    fp = make_session().settings.fields
    assert fp is not None
    assert fp.names() == ALL
    assert all(len(n) <= 16 for n in fp.names())
    kinds = {p.name: p.type for p in fp.params}
    ints = {"USV_ENGAGE", "USV_TGT_MMSI_HI", "USV_TGT_MMSI_LO", "USV_FS_TGT_LOST",
            "USV_FS_GCS_LOST"}  # fmt: skip
    assert {n for n, k in kinds.items() if k == mavlink.MAV_PARAM_TYPE_INT32} == ints
    assert {n for n, k in kinds.items() if k == mavlink.MAV_PARAM_TYPE_REAL32} == set(ALL) - ints

    def meta(cls: type, key: str) -> dict[str, Any]:
        return dict({f.name: f.metadata for f in dataclasses.fields(cls)}[key])

    telem, rate = fp.param("USV_TELEM_HZ"), meta(LinkConfig, "telemetry_rate_hz")
    assert telem is not None and telem.range == params.Range(ge=rate["ge"], le=rate["le"])
    standoff, speed = fp.param("USV_STANDOFF"), fp.param("USV_SPEED_MAX")
    assert standoff is not None and standoff.range.gt == meta(TargetConfig, "r_min_m")["gt"]
    assert speed is not None and speed.range.gt == meta(SafetyConfig, "max_speed_mps")["gt"]
    lost = fp.param("USV_FS_TGT_LOST")
    assert lost is not None and lost.choices == ("neutral", "release", "continue")
    assert lost.range == params.Range(ge=0, le=2)
    assert lost.range_text() == "0..2 (0 neutral, 1 release, 2 continue)"
    assert telem.range_text() == "0..50 Hz" and speed.range_text() == "> 0 m/s"
    assert FailsafeConfig.__dataclass_fields__["gcs_lost"].default == "neutral"
    hi, lo = fp.param("USV_TGT_MMSI_HI"), fp.param("USV_TGT_MMSI_LO")
    assert hi is not None and lo is not None
    assert (hi.range.le, lo.range.le) == (999, 999_999)  # TargetConfig.mmsi le=999999999


def test_parameters_that_do_not_apply_are_not_served() -> None:
    paper = make_session(safety={"mode": "paper"}).settings.fields
    assert paper is not None and "USV_SPEED_MAX" not in paper.names()
    radar = make_session(
        targets=[{"name": "buoy", "r_min_m": 5.0, "position_m": [0.0, 0.0], "track_id": 3}]
    ).settings.fields
    assert radar is not None and "USV_TGT_MMSI_HI" not in radar.names()
    assert "USV_STANDOFF" in radar.names()
    bare = make_session(targets=[]).settings.fields
    assert bare is not None
    assert bare.names() == ["USV_ENGAGE", "USV_SPEED_MAX", "USV_FS_TGT_LOST",
                            "USV_FS_GCS_LOST", "USV_TELEM_HZ"]  # fmt: skip


# ------------------------------------------------------------------ reading


def test_list_answers_every_parameter_with_its_index_and_the_count() -> None:
    s = make_session()
    assert s.receive(request_list(), 0.0) == []  # the autopilot's system id is not known yet
    known(s)
    events = s.receive(request_list(), 0.1)
    msgs = sent(events, "PARAM_VALUE")
    assert [m.param_id for m in msgs] == ALL
    assert [m.param_index for m in msgs] == list(range(len(ALL)))
    assert {m.param_count for m in msgs} == {len(ALL)}
    assert all(e.system is None for e in events)  # from the vehicle's system id, component 191
    assert dict(values(events)) == {
        "USV_ENGAGE": 1.0, "USV_RMIN_MARGIN": 0.0, "USV_TGT_MMSI_HI": 235.0,
        "USV_TGT_MMSI_LO": 1.0, "USV_STANDOFF": 5.0, "USV_SPEED_MAX": 5.0,
        "USV_FS_TGT_LOST": 0.0, "USV_FS_GCS_LOST": 0.0, "USV_TELEM_HZ": 4.0,
    }  # fmt: skip
    # every component of our system, or every system (QGroundControl, MAVProxy without a
    # target component): answered; another component or system: not
    assert len(sent(s.receive(request_list((1, 0)), 0.2), "PARAM_VALUE")) == len(ALL)
    assert len(sent(s.receive(request_list((0, 0)), 0.2), "PARAM_VALUE")) == len(ALL)
    assert s.receive(request_list((1, 1)), 0.3) == []
    assert s.receive(request_list((2, 191)), 0.3) == []
    # reading is open to anyone who asks (only writes are a ground station's)
    assert len(sent(s.receive(request_list(src=(42, 1)), 0.3), "PARAM_VALUE")) == len(ALL)


def test_read_by_name_and_by_index() -> None:
    s = known(make_session())
    (by_name,) = sent(s.receive(request_read("USV_TELEM_HZ"), 0.1), "PARAM_VALUE")
    assert (by_name.param_id, by_name.param_value) == ("USV_TELEM_HZ", 4.0)
    assert (by_name.param_index, by_name.param_count) == (ALL.index("USV_TELEM_HZ"), len(ALL))
    assert by_name.param_type == mavlink.MAV_PARAM_TYPE_REAL32
    (by_index,) = sent(s.receive(request_read(index=2), 0.1), "PARAM_VALUE")
    assert (by_index.param_id, by_index.param_value, by_index.param_index) == (
        "USV_TGT_MMSI_HI", 235.0, 2,
    )  # fmt: skip
    assert by_index.param_type == mavlink.MAV_PARAM_TYPE_INT32
    # the name is ignored when an index is given, as MAVLink says
    (m,) = sent(s.receive(request_read("USV_TELEM_HZ", 0), 0.1), "PARAM_VALUE")
    assert m.param_id == "USV_ENGAGE"
    # unknown name or index, or another component: no answer
    assert s.receive(request_read("SERVO1_FUNCTION"), 0.1) == []
    assert s.receive(request_read(index=len(ALL)), 0.1) == []
    assert s.receive(request_read("USV_TELEM_HZ", target=(1, 1)), 0.1) == []
    assert s.receive(request_read("USV_TELEM_HZ", target=(1, 0)), 0.1) == []


# ------------------------------------------------------------------ writing


def test_set_in_range_is_applied_echoed_announced_and_given_to_persist() -> None:
    s = known(make_session())
    events = s.receive(param_set("USV_TELEM_HZ", 2.0), 0.1)
    assert values(events) == [("USV_TELEM_HZ", 2.0)]
    assert s.settings.telemetry_rate_hz == 2.0
    assert texts(events) == [(mavlink.MAV_SEVERITY_INFO, "USV_TELEM_HZ set to 2")]
    assert changed(events) == [{"USV_TELEM_HZ": 2.0}]
    # an integer parameter set as ArduPilot's ground stations do (the float of the value,
    # any param_type): accepted
    events = s.receive(param_set("USV_FS_TGT_LOST", 2, kind=mavlink.MAV_PARAM_TYPE_INT32), 0.2)
    assert values(events) == [("USV_FS_TGT_LOST", 2.0)]
    assert s.settings.target_lost == "continue"
    assert changed(events) == [{"USV_TELEM_HZ": 2.0, "USV_FS_TGT_LOST": 2.0}]
    events = s.receive(param_set("USV_FS_GCS_LOST", 1), 0.3)
    assert s.settings.gcs_lost == "release"
    # setting the value in force: echoed, nothing else
    events = s.receive(param_set("USV_TELEM_HZ", 2.0), 0.4)
    assert values(events) == [("USV_TELEM_HZ", 2.0)] and not texts(events)
    assert not changed(events)
    assert s.status()["params"]["USV_TELEM_HZ"] == 2.0


def test_real32_values_are_kept_as_the_float32_the_wire_carries() -> None:
    s = known(make_session())
    (m,) = sent(s.receive(param_set("USV_RMIN_MARGIN", 0.1), 0.1), "PARAM_VALUE")
    assert m.param_value == f32(0.1)
    assert abs(m.param_value - 0.1) < 1e-5  # what MAVProxy compares to confirm a set
    assert s.targets.interests[0].r_min_m == pytest.approx(5.1)


@pytest.mark.parametrize(
    ("name", "value", "old", "text"),
    [
        ("USV_TELEM_HZ", 99.0, 4.0, "USV_TELEM_HZ 99 outside 0..50 Hz"),
        ("USV_TELEM_HZ", -1.0, 4.0, "USV_TELEM_HZ -1 outside 0..50 Hz"),
        ("USV_STANDOFF", 0.0, 5.0, "USV_STANDOFF 0 outside > 0 m"),
        ("USV_SPEED_MAX", -2.0, 5.0, "USV_SPEED_MAX -2 outside > 0 m/s"),
        ("USV_RMIN_MARGIN", 150.0, 0.0, "USV_RMIN_MARGIN 150 outside 0..100 m"),
        ("USV_ENGAGE", 2.0, 1.0, "USV_ENGAGE 2 outside 0..1"),
        ("USV_FS_GCS_LOST", 3.0, 0.0, "USV_FS_GCS_LOST 3 outside 0..2"),
        ("USV_FS_TGT_LOST", 1.5, 0.0, "USV_FS_TGT_LOST 1.5 is not a whole number"),
        ("USV_TELEM_HZ", math.nan, 4.0, "USV_TELEM_HZ nan is not a float32 number"),
        ("USV_TGT_MMSI_LO", 5.0, 1.0, "USV_TGT_MMSI_LO 5 names no mission target"),
    ],
)  # fmt: skip
def test_set_out_of_range_is_refused_with_the_old_value_and_one_warning(
    name: str, value: float, old: float, text: str
) -> None:
    s = known(make_session())
    before = s.settings
    events = s.receive(param_set(name, value), 0.1)
    assert values(events) == [(name, old)]
    assert texts(events) == [(mavlink.MAV_SEVERITY_WARNING, text)]
    assert not changed(events)
    assert s.settings == before and s.status()["params"][name] == old


def test_writes_are_refused_while_driving_but_usv_engage_0_stops_at_once() -> None:
    s = make_session()
    d = Driver(s)
    d.engage()
    assert s.phase == "engaged"
    events = s.receive(param_set("USV_TELEM_HZ", 2.0), d.t)
    assert values(events) == [("USV_TELEM_HZ", 4.0)]
    assert texts(events) == [(mavlink.MAV_SEVERITY_WARNING,
                              "USV_TELEM_HZ not changed while driving")]  # fmt: skip
    assert s.settings.telemetry_rate_hz == 4.0 and not changed(events)
    events = s.receive(param_set("USV_ENGAGE", 0.0), d.t)
    assert s.phase == "idle" and s.paused
    assert values(events) == [("USV_ENGAGE", 0.0)]
    assert (mavlink.MAV_SEVERITY_NOTICE, "paused by ground station: outputs released") in texts(
        events
    )
    rc = sent(events, "RC_CHANNELS_OVERRIDE")
    assert rc and (rc[0].chan1_raw, rc[0].chan3_raw) == (0, 0)  # released
    assert changed(events) == [{"USV_ENGAGE": 0.0}]
    d.run(1.0)
    assert s.phase == "idle" and s.waiting == "paused by ground station"
    # not driving now: the other writes are taken; USV_ENGAGE 1 lets it engage again
    assert values(s.receive(param_set("USV_TELEM_HZ", 2.0), d.t)) == [("USV_TELEM_HZ", 2.0)]
    s.receive(param_set("USV_ENGAGE", 1.0), d.t)
    d.armed = False
    d.run(0.2)
    d.armed = True
    d.run(0.5)
    assert s.phase == "engaged"


def test_served_while_the_preflight_fails() -> None:
    """A factory-fresh autopilot fails the preflight: the operator can still see and set the
    service's parameters from the ground station (the service never drives meanwhile)."""
    s = make_session()
    d = Driver(s, rover_params(param_file=False) | {"FRAME_CLASS": 2})  # a boat
    d.engage()
    assert (s.preflight.state, s.phase) == ("failed", "idle")
    assert s.preflight.failure == "preflight: SERVO1_FUNCTION is 26, needs 73"
    assert [m.param_id for m in sent(s.receive(request_list(), d.t), "PARAM_VALUE")] == ALL
    (m,) = sent(s.receive(request_read("USV_STANDOFF"), d.t), "PARAM_VALUE")
    assert (m.param_id, m.param_value) == ("USV_STANDOFF", 5.0)
    events = s.receive(param_set("USV_STANDOFF", 8.0), d.t)
    assert values(events) == [("USV_STANDOFF", 8.0)]
    assert changed(events) == [{"USV_STANDOFF": 8.0}]
    d.run(1.0)
    assert s.phase == "idle" and s.status()["params"]["USV_STANDOFF"] == 8.0


def test_writes_only_from_a_ground_station_system_and_to_component_191() -> None:
    s = known(make_session())
    events = s.receive(param_set("USV_TELEM_HZ", 2.0, src=(42, 1)), 0.1)
    assert values(events) == [("USV_TELEM_HZ", 4.0)]  # the value in force, unchanged
    assert texts(events) == [(mavlink.MAV_SEVERITY_WARNING,
                              "rejected: parameter set not from a ground station")]  # fmt: skip
    assert s.counters.rejected == {"parameter set not from a ground station": 1}
    assert s.settings.telemetry_rate_hz == 4.0
    # the autopilot itself is no ground station either; the count goes on, one notice
    events = s.receive(param_set("USV_TELEM_HZ", 2.0, src=(1, 1)), 0.1)
    assert not texts(events)
    assert s.counters.rejected == {"parameter set not from a ground station": 2}
    # addressed to another component (the autopilot's, or all): not for us
    assert s.receive(param_set("USV_TELEM_HZ", 2.0, target=(1, 1)), 0.1) == []
    assert s.receive(param_set("USV_TELEM_HZ", 2.0, target=(1, 0)), 0.1) == []
    assert s.receive(param_set("USV_TELEM_HZ", 2.0, target=(2, 191)), 0.1) == []
    # a name that is not ours (the autopilot's, through a router): no answer
    assert s.receive(param_set("SYSID_MYGCS", 200.0), 0.1) == []
    s = known(make_session(link={"gcs_sysids": [250]}))
    assert values(s.receive(param_set("USV_TELEM_HZ", 2.0, src=(250, 190)), 0.1)) == [
        ("USV_TELEM_HZ", 2.0)
    ]


# ----------------------------------------------------------- what the values do


def test_standoff_and_margin_set_the_targets_r_min() -> None:
    s = known(make_session(targets=THREE))
    assert [i.r_min_m for i in s.targets.interests] == [5.0, 6.0]
    assert [t.r_min for t in s.feed.planned] == [3.0]
    s.receive(param_set("USV_STANDOFF", 8.0), 0.1)  # the target of interest: ship
    s.receive(param_set("USV_RMIN_MARGIN", 0.5), 0.2)
    assert [i.r_min_m for i in s.targets.interests] == [8.5, 6.5]
    assert [t.r_min for t in s.feed.planned] == [3.5]
    assert [i.r_min_m for i in s.settings.interests] == [8.5, 6.5]
    # what the controller is given: the reported target's radius from the table
    d = Driver(s)
    d.run(1.2)
    radii = sorted(t.radius for t in s.current_targets(0.0, d.t))
    assert radii == [3.5, 8.5]  # buoy (planned), ship (reported; the tug never is)


def test_the_target_of_interest_is_chosen_by_mmsi_halves() -> None:
    s = known(make_session(targets=THREE))
    s.receive(param_set("USV_STANDOFF", 8.0), 0.1)
    # the last six digits of the tug's MMSI: the only target with them
    events = s.receive(param_set("USV_TGT_MMSI_LO", 2.0), 0.2)
    assert dict(values(events)) == {
        "USV_TGT_MMSI_HI": 244.0, "USV_TGT_MMSI_LO": 2.0, "USV_STANDOFF": 6.0,
    }  # fmt: skip
    assert texts(events) == [(mavlink.MAV_SEVERITY_INFO,
                              "target of interest tug (MMSI 244000002)")]  # fmt: skip
    assert s.field is not None and s.field.target == "tug"
    # the stand-off is now the tug's; the ship is back at its mission r_min
    assert [i.r_min_m for i in s.targets.interests] == [5.0, 6.0]
    assert changed(events) == [{"USV_TGT_MMSI_HI": 244.0, "USV_TGT_MMSI_LO": 2.0}]
    events = s.receive(param_set("USV_STANDOFF", 7.0), 0.3)
    assert [i.r_min_m for i in s.targets.interests] == [5.0, 7.0]
    assert changed(events) == [
        {"USV_TGT_MMSI_HI": 244.0, "USV_TGT_MMSI_LO": 2.0, "USV_STANDOFF": 7.0}
    ]
    # the first three digits: the ship again
    s.receive(param_set("USV_TGT_MMSI_HI", 235.0), 0.4)
    assert s.field.target == "ship" and s.status()["params"]["USV_TGT_MMSI_LO"] == 1.0
    # no mission target has these digits: refused, the ship stays
    events = s.receive(param_set("USV_TGT_MMSI_HI", 211.0), 0.5)
    assert values(events) == [("USV_TGT_MMSI_HI", 235.0)]
    assert texts(events) == [(mavlink.MAV_SEVERITY_WARNING,
                              "USV_TGT_MMSI_HI 211 names no mission target")]  # fmt: skip


def test_failsafe_policies_take_effect() -> None:
    s = make_session()
    d = Driver(s)
    d.run(0.5)
    s.receive(param_set("USV_FS_TGT_LOST", 2.0), d.t)  # continue
    d.engage()
    d.ais_on = False
    events = d.run(5.0)
    assert s.phase == "engaged"
    assert any(n.text == "target ship lost: predicting" for n in notices(events))


def test_speed_cap_applies_from_the_next_engagement() -> None:
    s = make_session()
    d = Driver(s)
    d.run(0.5)
    first = s.controller
    s.receive(param_set("USV_SPEED_MAX", 0.5), d.t)
    assert s.controller is first and first.safety.max_speed_mps == 5.0  # not yet
    d.engage()
    assert s.phase == "engaged"
    assert s.controller is not first and s.controller.safety.max_speed_mps == f32(0.5)
    assert s.controller.safety == dataclasses.replace(first.safety, max_speed_mps=f32(0.5))
    assert s.stepper.controller is s.controller
    again = s.controller
    d.armed = False
    d.run(0.2)
    d.armed = True
    d.run(0.2)
    assert s.controller is again  # unchanged settings: the same controller, reset


def test_pause_and_continue_commands_keep_usv_engage_in_step() -> None:
    s = known(make_session())

    def pause(param1: float) -> list[Any]:
        cmd = mavlink.MAVLink_command_long_message(
            1, 191, mavlink.MAV_CMD_DO_PAUSE_CONTINUE, 0, param1, 0, 0, 0, 0, 0, 0
        )
        return s.receive(wire(cmd, *GCS), 0.1)

    events = pause(0.0)
    assert s.paused and values(events) == [("USV_ENGAGE", 0.0)]
    assert changed(events) == [{"USV_ENGAGE": 0.0}]
    assert values(pause(0.0)) == []  # already paused: nothing changes
    events = pause(1.0)
    assert not s.paused and values(events) == [("USV_ENGAGE", 1.0)] and changed(events) == [{}]


# ------------------------------------------------------------------ persistence


def test_values_persist_beside_the_mission_and_are_reloaded(tmp_path: Path) -> None:
    mission = tmp_path / "mission.yaml"
    store = param_store.path_for(mission)
    assert store == tmp_path / "mission.yaml.params"
    assert param_store.load(store) == {}  # no file yet
    s = known(make_session(targets=THREE))
    last: dict[str, float] = {}
    for name, value in [("USV_TELEM_HZ", 2.0), ("USV_TGT_MMSI_LO", 2.0), ("USV_STANDOFF", 7.5),
                        ("USV_RMIN_MARGIN", 0.1), ("USV_FS_GCS_LOST", 1.0),
                        ("USV_SPEED_MAX", 1.5), ("USV_ENGAGE", 0.0)]:  # fmt: skip
        events = s.receive(param_set(name, value), 0.1)
        (last,) = changed(events)
        param_store.save(store, last)  # what the service shell does with each ParamsChanged
    text = store.read_text()
    assert text.splitlines()[0].startswith("# usv-companion")
    assert text.splitlines()[1:] == [
        "USV_ENGAGE 0", "USV_RMIN_MARGIN 0.1", "USV_TGT_MMSI_HI 244", "USV_TGT_MMSI_LO 2",
        "USV_STANDOFF 7.5", "USV_SPEED_MAX 1.5", "USV_FS_GCS_LOST 1", "USV_TELEM_HZ 2",
    ]  # fmt: skip
    # a restart: the mission as written, the file over it
    again = make_session(targets=THREE)
    again.load_params(param_store.load(store))
    assert again.status()["params"] == s.status()["params"]
    assert again.field == s.field
    assert again.paused and again.settings.gcs_lost == "release"
    assert again.settings.telemetry_rate_hz == 2.0
    assert [i.r_min_m for i in again.targets.interests] == pytest.approx([5.1, 7.6])
    log = [n.text for n in notices(again.tick(0.0))]
    assert log[0].startswith("parameters from file: USV_ENGAGE 0, USV_RMIN_MARGIN 0.1")
    assert "paused by ground station" in log
    d = Driver(again)
    d.run(0.5)
    d.armed = True
    d.run(1.0)
    assert again.phase == "idle" and again.paused
    # assemble.session takes the values too
    via = assemble.session(parse_mission({**MISSION, "targets": THREE}), 1.0 / H,
                           params=param_store.load(store))  # fmt: skip
    assert via.field == s.field and via.paused
    # back at the mission's values: nothing to persist, the file goes
    for name, value in [("USV_ENGAGE", 1.0), ("USV_TGT_MMSI_LO", 1.0), ("USV_RMIN_MARGIN", 0.0),
                        ("USV_FS_GCS_LOST", 0.0), ("USV_SPEED_MAX", 5.0),
                        ("USV_TELEM_HZ", 4.0)]:  # fmt: skip
        (last,) = changed(s.receive(param_set(name, value), 0.2))
    assert last == {}
    param_store.save(store, last)
    assert not store.exists()


def test_a_file_value_the_mission_no_longer_allows_is_ignored_with_a_notice(
    tmp_path: Path,
) -> None:
    store = tmp_path / "m.yaml.params"
    store.write_text(
        "# hand-written\nUSV_TELEM_HZ,80\nUSV_FOO 1\nUSV_FS_TGT_LOST 1\nUSV_STANDOFF 1e39\n"
    )
    s = make_session()
    s.load_params(param_store.load(store))
    assert s.settings.telemetry_rate_hz == 4.0 and s.settings.target_lost == "release"
    log = [(n.severity, n.text) for n in notices(s.tick(0.0))]
    assert (mavlink.MAV_SEVERITY_WARNING,
            "parameter file: unknown parameter USV_FOO ignored") in log  # fmt: skip
    assert (mavlink.MAV_SEVERITY_WARNING,
            "parameter file: USV_TELEM_HZ 80 outside 0..50 Hz: ignored") in log  # fmt: skip
    big = "parameter file: USV_STANDOFF 1e+39 is not a float32 number: ignored"
    assert (mavlink.MAV_SEVERITY_WARNING, big) in log
    assert s.tick(0.1) == []  # told once


def test_an_unreadable_parameter_file_is_an_error_naming_the_line(tmp_path: Path) -> None:
    store = tmp_path / "m.yaml.params"
    store.write_text("USV_TELEM_HZ 2\nUSV_ENGAGE\n")
    with pytest.raises(SetupError, match=r"m\.yaml\.params: line 2: expected NAME VALUE"):
        param_store.load(store)
    store.write_text("USV_TELEM_HZ nan\n")
    with pytest.raises(SetupError, match="line 1"):
        param_store.load(store)


def test_sessions_without_a_table_serve_no_parameters() -> None:
    s = make_session()
    plain = Session(dataclasses.replace(s.settings, fields=None), s.controller, s.encoder)
    known(plain)
    assert plain.receive(request_list(), 0.1) == []
    assert plain.receive(param_set("USV_TELEM_HZ", 2.0), 0.1) == []
    assert plain.status()["params"] == {}


def test_the_file_can_live_where_the_service_may_write(tmp_path: Path) -> None:
    """Under systemd the mission's folder (/etc/usv-companion) is read-only: the file goes to
    the state directory; a file that cannot be written raises OSError (the shell warns)."""
    state = tmp_path / "state"
    assert param_store.path_for("/etc/usv-companion/mission.yaml", state) == (
        state / "mission.yaml.params"
    )
    with pytest.raises(OSError):
        param_store.save(state / "mission.yaml.params", {"USV_TELEM_HZ": 2.0})  # no folder
    s = known(make_session())
    assert texts(s.announce(mavlink.MAV_SEVERITY_WARNING, "parameters not saved")) == [
        (mavlink.MAV_SEVERITY_WARNING, "parameters not saved")
    ]
