"""The service against what a stock ArduPilot Rover puts on the wire: (0, 0) before the EKF
has an origin, COMMAND_ACKs meant for others, AIS_VESSEL on request with its flags and the
units of 4.5 and 4.7 (as `sitl.rover.ais` fills it), AIS staleness, RC channels 1-16 and
radar tracks only from a component other than the autopilot."""

from __future__ import annotations

import math
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from test_session import Driver, attitude, heartbeat, make_session, position, sent, wire

from sitl.rover.ais import AisVessel, ais_position, ais_vessel_fields
from usv_companion import assemble
from usv_companion.control.targets import (
    UNKNOWN_SPEED_SIGMA_MPS,
    Interest,
    Report,
    TargetTable,
    TrackingRule,
)
from usv_companion.mavlink.autopilot_link import AIS_STREAM, AutopilotLink, LinkSettings
from usv_companion.mavlink.decode import NO_POSITION_YET, Limits, Rejected, StateDecoder, ais_report
from usv_companion.mavlink.events import Notice
from usv_companion.mavlink.geo import ned_to_geodetic
from usv_companion.mavlink.output import OutputConfig, OutputEncoder, rc_override
from usv_companion.mavlink.protocol import (
    AIS_VELOCITY_CM_S,
    AIS_VELOCITY_DECIKNOT,
    ais_position_scale,
    ais_velocity_unit_mps,
    firmware_version,
    parse_ais_vessel,
    radar_track_fields,
)
from usv_companion.mavlink.target_feed import (
    AIS_UNIT_UNKNOWN,
    UNCONFIGURED_SOURCE,
    TargetFeed,
)
from usv_companion.settings.mission import MissionError, parse_mission

ORIGIN = (50.0, -4.0)
SET_INTERVAL = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
KNOT = 1852.0 / 3600.0


def version(major: int, minor: int, patch: int = 0, kind: int = 255) -> int:
    """AUTOPILOT_VERSION.flight_sw_version as ArduPilot packs it."""
    return major << 24 | minor << 16 | patch << 8 | kind


# ------------------------------------------------------------------ (0, 0) is no fix


def gpi(t: float, lat: int, lon: int) -> Any:
    return wire(mavlink.MAVLink_global_position_int_message(
        round(t * 1000), lat, lon, 0, 0, 100, 100, 0, 4500))  # fmt: skip


def test_zero_zero_is_no_position_and_not_the_jump_reference() -> None:
    d = StateDecoder(*ORIGIN, Limits())
    for k in range(5):
        assert d.position(gpi(0.1 * k, 0, 0), 0.1 * k) == Rejected(NO_POSITION_YET)
    assert d.current() is None and d.position_boot_s == 0.0
    # the first real fix, 500 m from the origin and ~5500 km from (0, 0): no jump
    lat, lon = ned_to_geodetic(500.0, 0.0, *ORIGIN)
    assert d.position(gpi(0.6, round(lat * 1e7), round(lon * 1e7)), 0.6) is None
    att = wire(mavlink.MAVLink_attitude_message(600, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0))
    assert d.attitude(att, 0.6) is None
    cur = d.current()
    assert cur is not None and cur.state.x == pytest.approx(500.0, abs=0.01)
    # only exactly (0, 0): a position on the equator or the meridian is a position
    assert d.position(gpi(0.7, round(lat * 1e7), 0), 0.7).reason == "position jump"


def test_the_vehicle_state_is_fresh_after_the_ekf_origin_is_set() -> None:
    """Through the session: the (0, 0) reports are counted and ignored; the first real fix
    makes the vehicle state fresh (what engagement needs of it), with no position jump."""
    s = make_session()
    t = 0.0
    for _ in range(10):  # the autopilot streams (0, 0) until the EKF has an origin
        s.receive(heartbeat(), t)
        s.receive(position(t, 0.0, 0.0, lat=0, lon=0), t)
        s.receive(attitude(t), t)
        s.tick(t)
        t = round(t + 0.05, 9)
    assert s.decoder.current() is None
    assert s.counters.rejected == {NO_POSITION_YET: 10}
    d = Driver(s)
    d.t = t
    d.run(0.5)
    cur = s.decoder.current()
    assert cur is not None and d.t - cur.t <= s.settings.state_timeout_s
    assert (cur.state.x, cur.state.y) == pytest.approx((d.t - 10.05, d.t - 10.05), abs=0.01)
    assert s.counters.rejected == {NO_POSITION_YET: 10}  # no position jump


# ------------------------------------------------------------- COMMAND_ACK addressed to us


def ack(target: tuple[int, int], command: int = SET_INTERVAL,
        result: int = mavlink.MAV_RESULT_ACCEPTED) -> Any:  # fmt: skip
    return wire(mavlink.MAVLink_command_ack_message(command, result, 0, 0, *target))


def link_with_request(**settings: Any) -> AutopilotLink:
    link = AutopilotLink(LinkSettings(**settings))
    link.heartbeat(heartbeat(), (1, 1), 0.0)
    assert link.send_requests(0.0)  # HEARTBEAT interval in flight
    return link


def test_acks_for_others_or_other_commands_do_not_complete_the_request() -> None:
    link = link_with_request()
    first = link.pending()
    for other in (ack((255, 190)), ack((1, 190)), ack((2, 191)), ack((0, 191)),
                  ack((1, 191), mavlink.MAV_CMD_REQUEST_MESSAGE),
                  ack((1, 191), result=mavlink.MAV_RESULT_IN_PROGRESS)):  # fmt: skip
        assert link.ack(other) == []
        assert link.pending() == first
    assert link.ack(ack((1, 191))) == []
    assert link.pending() == first[1:]
    link.send_requests(0.1)
    assert link.ack(ack((0, 0))) == []  # an autopilot that leaves the target empty
    assert link.pending() == first[2:]


def test_a_refused_stream_is_a_warning_naming_stream_and_result() -> None:
    link = link_with_request()
    link.ack(ack((1, 191)))
    link.send_requests(0.1)
    (n,) = link.ack(ack((1, 191), result=mavlink.MAV_RESULT_DENIED))
    assert n == Notice(mavlink.MAV_SEVERITY_WARNING,
                       "stream GLOBAL_POSITION_INT refused: MAV_RESULT_DENIED")  # fmt: skip


def test_an_ack_for_the_ground_station_does_not_stand_in_for_a_lost_request() -> None:
    s = make_session(link={"request_retry_s": 1.0})
    s.receive(heartbeat(), 0.0)
    (req,) = sent(s.tick(0.0), "COMMAND_LONG")  # lost on the way
    s.receive(ack((255, 190)), 0.2)  # the GCS's SET_MESSAGE_INTERVAL answered
    assert sent(s.tick(0.5), "COMMAND_LONG") == []
    (again,) = sent(s.tick(1.01), "COMMAND_LONG")
    assert (again.param1, again.param2) == (req.param1, req.param2)
    s.receive(ack((1, 191)), 1.1)
    (nxt,) = sent(s.tick(1.15), "COMMAND_LONG")
    assert nxt.param1 == mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT


# ----------------------------------------------------------------- AIS_VESSEL on request


def test_extra_streams_are_requested_after_the_services_own() -> None:
    assert AIS_STREAM == (301, 1e5)
    link = link_with_request(extra_streams=(AIS_STREAM,))
    assert link.pending() == [0, 33, 30, 193, 24, 301]
    link.ack(ack((1, 191)))
    asked = []
    for k in range(5):
        (cmd,) = [e.msg for e in link.send_requests(0.1 * k + 0.05)]
        asked.append(cmd.param1)
        link.ack(ack((1, 191)))
    assert asked == [33.0, 30.0, 193.0, 24.0, 301.0] and cmd.param2 == 1e5
    assert link.pending() == []
    link.queue_requests()  # heartbeat back or reboot: all again, AIS_VESSEL included
    assert link.pending() == [0, 33, 30, 193, 24, 301]
    assert AutopilotLink(LinkSettings()).settings.extra_streams == ()


def test_autopilot_version_is_requested_and_gives_the_ais_unit() -> None:
    link = link_with_request(request_version=True, extra_streams=(AIS_STREAM,))
    assert link.pending() == [0, 33, 30, 193, 24, 148, 301]
    assert link.ais_velocity_unit_mps is None
    for _ in range(5):
        link.ack(ack((1, 191)))
        link.send_requests(1.0)
    (req,) = [e.msg for e in link.send_requests(2.5)]  # retried: not yet acknowledged
    assert (req.command, req.param1) == (mavlink.MAV_CMD_REQUEST_MESSAGE, 148.0)
    assert link.ack(ack((1, 191))) == [] and link.pending() == [148, 301]  # wrong command
    link.ack(ack((1, 191), mavlink.MAV_CMD_REQUEST_MESSAGE))
    assert link.pending() == [301]
    zeros = b"\0" * 8
    av = mavlink.MAVLink_autopilot_version_message(
        0, version(4, 5, 7), 0, 0, 0, zeros, zeros, zeros, 0, 0, 0
    )
    (n,) = link.autopilot_version(av)
    assert n.text == "autopilot firmware 4.5.7 (official)"
    assert link.autopilot_version(av) == []
    assert link.ais_velocity_unit_mps == AIS_VELOCITY_DECIKNOT


def test_ais_is_refused_while_the_unit_is_unknown() -> None:
    feed = TargetFeed(TargetTable([], TrackingRule()), [], ORIGIN, Limits(), [],
                      velocity_unit_mps=None)  # fmt: skip
    assert feed.ais(from_rover(vessel(), "4.5"), 200.0) == AIS_UNIT_UNKNOWN
    feed.velocity_unit_mps = AIS_VELOCITY_DECIKNOT
    assert feed.ais(from_rover(vessel(), "4.5"), 200.0) is None


# ------------------------------------------------------------- AIS flags and units


def test_flight_sw_version_to_velocity_unit() -> None:
    assert firmware_version(version(4, 5, 7, 255)) == (4, 5, 7, 255)
    assert ais_velocity_unit_mps(version(4, 5, 7)) == AIS_VELOCITY_DECIKNOT
    assert ais_velocity_unit_mps(version(4, 6, 2)) == AIS_VELOCITY_DECIKNOT
    assert ais_velocity_unit_mps(version(4, 7, 0, 0)) == AIS_VELOCITY_CM_S  # 4.7.0-dev
    assert ais_velocity_unit_mps(version(5, 0)) == AIS_VELOCITY_CM_S
    assert ais_velocity_unit_mps(0) == ais_velocity_unit_mps(None) == AIS_VELOCITY_CM_S
    assert pytest.approx(0.1 * KNOT) == AIS_VELOCITY_DECIKNOT


def vessel(**kw: Any) -> AisVessel:
    lat, lon = ned_to_geodetic(120.0, -40.0, *ORIGIN)
    fields: dict[str, Any] = dict(
        mmsi=235000001, last_update=95.0, lat=ais_position(lat), lon=ais_position(lon),
        sog=123, cog=900, heading=88, position_accuracy=True, bow=10, stern=5, port=2,
        starboard=2,
    )  # fmt: skip
    fields.update(kw)
    return AisVessel(**fields)  # type: ignore[arg-type]


def from_rover(v: AisVessel, firmware: str, now: float = 100.0) -> Any:
    """The AIS_VESSEL an ArduPilot of `firmware` sends for `v`, as received."""
    f = ais_vessel_fields(v, now, firmware)
    f["callsign"], f["name"] = str(f["callsign"]).encode(), str(f["name"]).encode()
    return wire(mavlink.MAVLink_ais_vessel_message(**f))


UNITS = {"4.5": ais_velocity_unit_mps(version(4, 5, 7)),
         "4.7": ais_velocity_unit_mps(version(4, 7, 0, 0))}  # fmt: skip


SCALES = {"4.5": ais_position_scale(version(4, 5, 7)),
          "4.7": ais_position_scale(version(4, 7, 0, 0))}  # fmt: skip


def decode(msg: Any, firmware: str, t: float = 200.0) -> Report | Rejected:
    return ais_report(msg, t, ORIGIN, Limits(), UNITS[firmware], position_scale=SCALES[firmware])


def test_rover_4_7s_ais_position_scale_is_undone() -> None:
    """Rover 4.7 scales 1/10000 min to degE7 by a float constant: measured on the firmware
    (tests/test_conformance_ais.py), raw 30216755 (50.3612583 deg) came as 503612564 and
    -2484506 (-4.1408433 deg) as -41408431."""
    assert SCALES["4.5"] == 1.0
    # to within the one degE7 (1 cm) its truncation to an integer loses
    assert 503612564 * SCALES["4.7"] == pytest.approx(30216755 * 1e7 / 600000, abs=1.0)
    assert -41408431 * SCALES["4.7"] == pytest.approx(-2484506 * 1e7 / 600000, abs=1.0)
    # without it the vessel is 0.21 m south at 50 deg N: more than the 0.1 m asserted below
    msg = from_rover(vessel(), "4.7")
    raw = ais_report(msg, 200.0, ORIGIN, Limits(), UNITS["4.7"])
    assert isinstance(raw, Report) and raw.x == pytest.approx(120.0 - 0.21, abs=0.1)


@pytest.mark.parametrize("firmware", ["4.5", "4.7"])
def test_a_moving_vessel_from_both_firmwares(firmware: str) -> None:
    msg = from_rover(vessel(), firmware)
    r = decode(msg, firmware)
    assert isinstance(r, Report) and r.velocity_known
    assert (r.ident, r.t_obs) == (235000001, 195.0)  # tslc 5 s
    assert (r.x, r.y) == pytest.approx((120.0, -40.0), abs=0.1)
    # 12.3 kn due east (COG 90 deg)
    assert (r.vx, r.vy) == pytest.approx((0.0, 12.3 * KNOT), abs=0.01)
    a = parse_ais_vessel(msg, UNITS[firmware])
    assert a.heading_rad == pytest.approx(math.radians(88.0))
    assert a.position_accurate and not a.high_velocity and a.length_m == 15.0
    # read with the other firmware's unit the speed is off by a factor of 5
    wrong = "4.7" if firmware == "4.5" else "4.5"
    off = decode(msg, wrong)
    assert (isinstance(off, Report) and abs(off.vy - r.vy) > 1.0) or isinstance(off, Rejected)


@pytest.mark.parametrize("firmware", ["4.5", "4.7"])
def test_unavailable_course_speed_and_heading(firmware: str) -> None:
    # no course (4.5 sends COG 36000, 4.7 sends 0; neither flags it): speed known, direction
    # not: zero velocity, sigma growing at the speed
    r = decode(from_rover(vessel(cog=3600, sog=50), firmware), firmware)
    assert isinstance(r, Report) and not r.velocity_known
    assert (r.vx, r.vy) == (0.0, 0.0)
    assert (r.x, r.y) == pytest.approx((120.0, -40.0), abs=0.1)
    assert r.speed_sigma_mps == pytest.approx(5.0 * KNOT, abs=0.01)
    # no speed: zero velocity, the unknown-speed sigma
    r = decode(from_rover(vessel(sog=1023), firmware), firmware)
    assert isinstance(r, Report) and not r.velocity_known
    assert r.speed_sigma_mps == UNKNOWN_SPEED_SIGMA_MPS
    # moored: speed 0, no course: a known velocity of zero
    r = decode(from_rover(vessel(sog=0, cog=3600), firmware), firmware)
    assert isinstance(r, Report) and r.velocity_known and (r.vx, r.vy) == (0.0, 0.0)
    # heading 511 (sent as 51100) is unknown; 36000 too
    assert parse_ais_vessel(from_rover(vessel(heading=511), firmware)).heading_rad is None
    msg = from_rover(vessel(), firmware)
    msg.heading = 36000
    assert parse_ais_vessel(msg).heading_rad is None


@pytest.mark.parametrize("firmware", ["4.5", "4.7"])
def test_high_velocity_is_rejected_whatever_the_unit(firmware: str) -> None:
    msg = from_rover(vessel(sog=1022), firmware)
    assert msg.flags & mavlink.AIS_FLAGS_HIGH_VELOCITY
    for unit in (AIS_VELOCITY_CM_S, AIS_VELOCITY_DECIKNOT):  # 4.5's 1022 in cm/s: 10 m/s
        r = ais_report(msg, 200.0, ORIGIN, Limits(), unit)
        assert r == Rejected("AIS course or speed out of range")


def test_bad_ais_fields_are_rejected() -> None:
    msg = from_rover(vessel(), "4.7")
    msg.COG = 36500  # flagged valid, out of range
    assert decode(msg, "4.7") == Rejected("AIS course or speed out of range")
    msg = from_rover(vessel(), "4.7")
    msg.lat = msg.lon = 0
    assert decode(msg, "4.7") == Rejected("AIS position out of range")
    lat, lon = 91 * 600000, 181 * 600000  # AIS "not available"
    assert decode(from_rover(vessel(lat=lat, lon=lon), "4.7"), "4.7") == Rejected(
        "AIS position out of range"
    )
    fast = from_rover(vessel(sog=400), "4.7")  # 40 kn > plausible 15 m/s
    assert decode(fast, "4.7") == Rejected("AIS course or speed out of range")


def test_position_accuracy_flag_gives_the_low_accuracy_sigma() -> None:
    rough = from_rover(vessel(position_accuracy=False), "4.7")
    r = ais_report(rough, 200.0, ORIGIN, Limits(), low_accuracy_sigma_m=5.0)
    assert isinstance(r, Report) and r.sigma_m == 5.0
    assert isinstance(r := decode(rough, "4.7"), Report) and r.sigma_m == 0.0  # default
    fine = from_rover(vessel(), "4.7")
    r = ais_report(fine, 200.0, ORIGIN, Limits(), low_accuracy_sigma_m=5.0)
    assert isinstance(r, Report) and r.sigma_m == 0.0


def test_unknown_velocity_grows_the_uncertainty_faster() -> None:
    ship = Interest("ship", "ais", 235000001, r_min_m=5.0, accuracy_m=3.0, max_age_s=None)
    rule = TrackingRule(speed_sigma_mps=0.05, unknown_speed_sigma_mps=0.8)
    feed = TargetFeed(TargetTable([ship], rule), [], ORIGIN, Limits(), [],
                      velocity_unit_mps=UNITS["4.5"])  # fmt: skip
    assert feed.ais(from_rover(vessel(sog=1023), "4.5"), 200.0) is None
    v = feed.table.interest_view(ship, 205.0)  # 10 s after the observation
    assert v is not None and (v.state.vx, v.state.vy) == (0.0, 0.0)
    assert v.sigma_m == pytest.approx(math.hypot(3.0, 0.8 * 10.0))
    # the next report has a velocity again (observed at 200 s)
    assert feed.ais(from_rover(vessel(last_update=100.0), "4.5", now=101.0), 201.0) is None
    v = feed.table.interest_view(ship, 210.0)
    assert v is not None and v.state.vy == pytest.approx(12.3 * KNOT, abs=0.01)
    assert v.sigma_m == pytest.approx(math.hypot(3.0, 0.05 * 10.0))


# ------------------------------------------------------------------------ AIS max age


def test_max_age_defaults_by_source() -> None:
    m = parse_mission({
        "name": "ages", "origin": {"lat_deg": ORIGIN[0], "lon_deg": ORIGIN[1]},
        "trajectory": {"type": "line", "start_m": [-50.0, 0.0], "velocity_mps": [1.0, 0.0]},
        "targets": [
            {"name": "moored", "r_min_m": 5.0, "position_m": [0.0, 0.0], "mmsi": 235000001},
            {"name": "buoy", "r_min_m": 4.0, "position_m": [30.0, 10.0], "track_id": 7},
            {"name": "fast", "r_min_m": 4.0, "position_m": [30.0, -10.0], "mmsi": 2,
             "max_age_s": 12.0},
            {"name": "planned", "r_min_m": 4.0, "position_m": [60.0, 10.0]},
        ],
    })  # fmt: skip
    assert [t.max_age_s for t in m.targets] == [None, None, 12.0, None]
    assert [t.resolved_max_age_s for t in m.targets] == [200.0, 10.0, 12.0, 10.0]
    assert [i.max_age_s for i in assemble.interests(m)] == [200.0, 10.0, 12.0]
    assert Interest("r", "radar", 1, 1.0, 0.0).max_age_s == 10.0
    target = {"name": "t", "r_min_m": 1.0, "position_m": [0.0, 0.0], "max_age_s": 0}
    bad = {"name": "bad", "origin": {"lat_deg": 50.0, "lon_deg": -4.0},
           "trajectory": {"type": "line", "start_m": [-50.0, 0.0], "velocity_mps": [1.0, 0.0]},
           "targets": [target]}  # fmt: skip
    with pytest.raises(MissionError, match=r"targets\[0\]\.max_age_s"):
        parse_mission(bad)


def test_a_moored_vessel_reporting_every_3_minutes_is_not_lost() -> None:
    ship = Interest("ship", "ais", 235000001, r_min_m=5.0, accuracy_m=3.0)
    table = TargetTable([ship], TrackingRule())
    table.update(Report("ais", 235000001, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    assert table.stale(185.0) == []  # next report due at 180 s, sent within the round robin
    assert table.stale(201.0) == [ship]


# ------------------------------------------------------------------- RC channels 1-16


@pytest.mark.parametrize("key", ["port_channel", "starboard_channel"])
def test_rc_channels_17_and_18_are_refused_by_the_loader(key: str) -> None:
    data = {"name": "rc", "origin": {"lat_deg": 50.0, "lon_deg": -4.0},
            "trajectory": {"type": "line", "start_m": [0.0, 0.0], "velocity_mps": [1.0, 0.0]},
            "output": {key: 17}}  # fmt: skip
    with pytest.raises(MissionError) as err:
        parse_mission(data, "m.yaml")
    text = str(err.value)
    assert text.startswith(f"m.yaml: output.{key}: ") and "\n" not in text
    assert parse_mission({**data, "output": {key: 16}}).output.mode == "rc_skid"


def test_channels_17_and_18_are_only_ever_ignore() -> None:
    enc = OutputEncoder(OutputConfig(port_channel=15, starboard_channel=16), 100.0)
    for msg in (enc.setpoint(1, 0.5, -0.5), enc.neutral(1), enc.release(1)):
        assert (msg.chan17_raw, msg.chan18_raw) == (0, 0)
    assert (enc.release(1).chan15_raw, enc.release(1).chan16_raw) == (65534, 65534)
    with pytest.raises(ValueError):
        rc_override(1, {17: 1500})
    with pytest.raises(ValueError):
        OutputEncoder(OutputConfig(port_channel=17), 100.0)


# ------------------------------------------------------------- radar tracks: not from 1


def follow_target(track_id: int = 7) -> Any:
    lat, lon = ned_to_geodetic(30.0, 10.0, *ORIGIN)
    return mavlink.MAVLink_follow_target_message(
        **radar_track_fields(track_id, 1000, lat, lon, 0.0, 0.0, 1.0)
    )


def test_follow_target_only_from_another_component_of_the_autopilots_system() -> None:
    feed = TargetFeed(TargetTable([], TrackingRule()), [], ORIGIN, Limits(), [])
    assert feed.from_source((1, 1), 1, "AIS_VESSEL")  # AP_AIS: the autopilot itself
    assert feed.from_source((1, 68), 1, "AIS_VESSEL")
    assert not feed.from_source((1, 1), 1, "FOLLOW_TARGET")
    assert feed.from_source((1, mavlink.MAV_COMP_ID_ONBOARD_COMPUTER2), 1, "FOLLOW_TARGET")
    assert not feed.from_source((2, 68), 1, "FOLLOW_TARGET")
    assert not feed.from_source((1, 68), None, "FOLLOW_TARGET")
    assert feed.radar(follow_target(), (1, 1), 5.0) == UNCONFIGURED_SOURCE
    # configured sources are taken as given
    feed = TargetFeed(TargetTable([], TrackingRule()), [], ORIGIN, Limits(), [(1, 0)])
    assert feed.from_source((1, 1), 1, "FOLLOW_TARGET")
    assert feed.radar(follow_target(), (1, 1), 5.0) is None


def test_the_session_ignores_radar_tracks_from_the_autopilot() -> None:
    s = make_session(targets=[{"name": "buoy", "r_min_m": 4.0, "position_m": [30.0, 10.0],
                               "track_id": 7}])  # fmt: skip
    s.receive(heartbeat(), 0.0)
    s.receive(wire(follow_target(), 1, 1), 0.1)
    assert s.counters.rejected == {UNCONFIGURED_SOURCE: 1}
    assert s.targets.missing()
    s.receive(wire(follow_target(), 1, mavlink.MAV_COMP_ID_ONBOARD_COMPUTER2), 0.2)
    assert s.targets.missing() == []
