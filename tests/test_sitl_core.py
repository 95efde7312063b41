"""The SITL without sockets: autopilot state machine, plant stepping, ground-truth log."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.autopilot import Autopilot
from sitl.groundtruth import GroundTruthWriter, load_ground_truth
from sitl.links import parse_udp_endpoint
from sitl.rover.params import ParamTable, rover_defaults
from sitl.simulation import Simulation
from usv_companion.model import VesselParams, steady_surge_speed
from usv_companion.settings.mission import parse_mission
from usv_companion.settings.param_file import read_param_file

MAV = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
MANUAL, HOLD, GUIDED = 0, 4, 15


def decoded(msg: mavlink.MAVLink_message, src: int = 255) -> mavlink.MAVLink_message:
    """The message as the SITL would receive it from system `src` (packed, parsed)."""
    sender = mavlink.MAVLink(None, srcSystem=src, srcComponent=190)
    return mavlink.MAVLink(None).decode(bytearray(msg.pack(sender)))


def command(cmd: int, *params: float) -> mavlink.MAVLink_message:
    p = [*params, *[0.0] * (7 - len(params))]
    return decoded(mavlink.MAVLink_command_long_message(1, 1, cmd, 0, *p))


def override(values: dict[int, int], src: int = 255) -> mavlink.MAVLink_message:
    raw = [values.get(ch, 65535 if ch <= 8 else 0) for ch in range(1, 19)]
    return decoded(mavlink.MAVLink_rc_channels_override_message(1, 1, *raw), src)


def ack_result(replies: list) -> int:
    (ack,) = [r for r in replies if r.get_type() == "COMMAND_ACK"]
    return ack.result


#: SIM_RC_FAIL 1: a boat without an RC receiver (the SITL's default has one, sticks at 1500).
NO_RECEIVER = {"SIM_RC_FAIL": 1}
PARAM_FILE = Path(__file__).resolve().parents[1] / "config" / "ardupilot" / "rc_skid.param"
SHIPPED = read_param_file(PARAM_FILE)


def rover(params: dict[str, float] | None = None, firmware: str = "4.5") -> Autopilot:
    """A stock Rover boat with these parameters on top of its defaults."""
    return Autopilot(ParamTable(firmware, params))


def fly(ap: Autopilot, t0: float, t1: float, values: dict[int, int] | None = None) -> None:
    """Rover's loop from t0 to t1; with `values`, an override before every loop (50 Hz)."""
    t = t0
    while t < t1 - 1e-9:
        t = round(t + 0.02, 6)
        if values is not None:
            ap.handle(override(values), t)
        ap.update(t)


def servos(ap: Autopilot) -> tuple[int, int]:
    return ap.pwm(1), ap.pwm(3)


def test_heartbeat_is_filled_as_rover_fills_it() -> None:
    """GCS_MAVLINK_Rover::base_mode / vehicle_system_status: MANUAL has MANUAL_INPUT,
    nothing has STABILIZE, ACTIVE even disarmed, HOLD is STANDBY."""
    ap = rover()
    hb = ap.heartbeat()
    assert (hb.type, hb.autopilot, hb.custom_mode) == (mavlink.MAV_TYPE_SURFACE_BOAT, 3, MANUAL)
    assert hb.base_mode == 1 | 64 and hb.system_status == mavlink.MAV_STATE_ACTIVE
    ap.handle(command(mavlink.MAV_CMD_DO_SET_MODE, 1, HOLD), 0.0)
    hb = ap.heartbeat()
    assert hb.base_mode == 1 and hb.system_status == mavlink.MAV_STATE_STANDBY
    ap.handle(command(mavlink.MAV_CMD_DO_SET_MODE, 1, GUIDED), 0.0)
    assert ap.heartbeat().base_mode == 1 | 8  # GUIDED_ENABLED
    assert ack_result(ap.handle(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1), 0.0)) == 0
    assert ap.heartbeat().base_mode == 1 | 8 | 128
    set_mode = ap.handle(decoded(mavlink.MAVLink_set_mode_message(1, 1, MANUAL)), 0.0)
    assert set_mode[0].command == mavlink.MAVLINK_MSG_ID_SET_MODE and ap.mode == MANUAL
    assert ack_result(ap.handle(command(mavlink.MAV_CMD_DO_SET_MODE, 1, 99), 0.0)) == (
        mavlink.MAV_RESULT_DENIED
    )


def test_commands_rover_lacks_are_unsupported_and_other_vehicles_are_ignored() -> None:
    ap = rover()
    for cmd in (mavlink.MAV_CMD_DO_SET_ACTUATOR, mavlink.MAV_CMD_DO_FLIGHTTERMINATION):
        assert ack_result(ap.handle(command(cmd, 0.5, 0.5), 0.0)) == mavlink.MAV_RESULT_UNSUPPORTED
    assert ack_result(ap.handle(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.5), 0.0)) == (
        mavlink.MAV_RESULT_DENIED
    )
    other = decoded(
        mavlink.MAVLink_command_long_message(7, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1,
                                             0, 0, 0, 0, 0, 0)
    )  # fmt: skip
    assert ap.handle(other, 0.0) == [] and not ap.armed
    as_int = decoded(
        mavlink.MAVLink_command_int_message(1, 1, 0, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0,
                                            1, 0, 0, 0, 0, 0, 0)
    )  # fmt: skip
    assert ack_result(ap.handle(as_int, 0.0)) == mavlink.MAV_RESULT_ACCEPTED and ap.armed


@pytest.mark.parametrize(
    ("steer_type", "steering", "throttle", "expected"),
    [
        # RC control_in: steering (pwm - 1500) * 4500 / 400, throttle (pwm - 1500) * 100 / 400;
        # mixer: left = t + s, right = t - s (of 4500 and 100); PWM = 1500 + 400 * motor
        (3, 1500, 1700, (1700, 1700)),
        (3, 1600, 1700, (1800, 1600)),  # s = 0.25, t = 0.5
        (3, 1600, 1300, (1400, 1200)),  # astern: steering keeps its sense
        (0, 1600, 1300, (1200, 1400)),  # Rover's default reverses steering astern
        (3, 1900, 1900, (1900, 1500)),  # |s| + |t| = 2: MANUAL scales both by 1/2
        # two paddles (the shipped file): RC1 is the port thruster, RC3 the starboard one
        (1, 1600, 1300, (1600, 1300)),
        (1, 1899, 1101, (1899, 1101)),
        (1, 1501, 1500, (1501, 1500)),  # one microsecond still gets through
    ],
)
def test_manual_skid_outputs_with_the_shipped_parameters(
    steer_type: int, steering: int, throttle: int, expected: tuple[int, int]
) -> None:
    ap = rover({**SHIPPED, "PILOT_STEER_TYPE": steer_type})
    ap.handle(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1), 0.0)
    fly(ap, 0.0, 0.2, {1: steering, 3: throttle})
    assert servos(ap) == expected


def test_rover_defaults_shape_the_command_dead_zone_and_slew() -> None:
    """A factory-fresh boat: RC3_DZ 30 and MOT_SLEWRATE 100 %/s on the throttle, SERVO1
    steering (26) and SERVO3 throttle (70): the port thruster gets the steering."""
    ap = rover()
    ap.handle(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1), 0.0)
    fly(ap, 0.0, 0.1, {1: 1500, 3: 1529})  # inside the dead zone
    assert servos(ap) == (1500, 1500)
    fly(ap, 0.1, 0.2, {1: 1500, 3: 1900})  # full throttle, slewed at 2 % per 20 ms loop
    assert ap.pwm(1) == 1500 and 1500 < ap.pwm(3) < 1500 + 400 * 0.12
    fly(ap, 0.2, 1.5, {1: 1500, 3: 1900})
    assert servos(ap) == (1500, 1900)


def test_overrides_from_the_gcs_id_only_then_the_radio_failsafe_and_hold() -> None:
    ap = rover({**SHIPPED, **NO_RECEIVER})
    ap.handle(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1), 0.0)
    ap.handle(override({1: 1700, 3: 1700}, src=1), 0.02)  # not SYSID_MYGCS: dropped
    ap.update(0.02)
    assert servos(ap) == (1500, 1500)
    fly(ap, 0.02, 1.0, {1: 1700, 3: 1700})
    assert servos(ap) == (1700, 1700)
    fly(ap, 1.0, 1.5)  # the companion stops: control_in holds...
    assert servos(ap) == (1700, 1700) and ap.mode == MANUAL
    fly(ap, 1.5, 1.52)  # ... until 500 ms after the last valid input: the radio failsafe
    assert servos(ap) == (1500, 1500) and ap.failsafe == {"Radio"}
    fly(ap, 1.52, 3.0)  # FS_TIMEOUT 1.5 s later: FS_ACTION 2, HOLD
    assert ap.mode == MANUAL
    fly(ap, 3.0, 3.1)
    assert ap.mode == HOLD and [m.text for m in ap.texts] == ["Radio Failsafe"]
    ap.handle(command(mavlink.MAV_CMD_DO_SET_MODE, 1, MANUAL), 3.1)
    fly(ap, 3.1, 3.2, {1: 1600, 3: 1600})
    assert servos(ap) == (1600, 1600) and ap.failsafe == set()
    assert ap.texts[-1].text == "Radio Failsafe Cleared"


def test_with_the_simulated_receiver_a_lapsed_override_hands_back_to_its_sticks() -> None:
    """SIM_RC_FAIL 0 (the default): the receiver's 1500 on every channel is valid RC input
    every loop; an override lapses after RC_OVERRIDE_TIME (1 s shipped) to it, MANUAL stays."""
    ap = rover(SHIPPED)
    fly(ap, 0.0, 2.0)  # no override, no radio failsafe: the receiver is there
    assert ap.failsafe == set() and ap.mode == MANUAL
    assert ack_result(ap.handle(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1), 2.0)) == 0
    fly(ap, 2.0, 3.0, {1: 1700, 3: 1700})
    assert servos(ap) == (1700, 1700)
    fly(ap, 3.0, 3.98)  # the last override came at 3.0 s: still in force at 3.98...
    assert servos(ap) == (1700, 1700)
    fly(ap, 3.98, 4.02)  # ... and gone 1 s after it: the sticks, at trim
    assert servos(ap) == (1500, 1500) and ap.radio_in[1] == ap.radio_in[3] == 1500
    fly(ap, 4.02, 10.0)
    assert ap.mode == MANUAL and ap.armed and ap.failsafe == set() and ap.texts == []


def test_without_a_receiver_arming_needs_overrides_flowing() -> None:
    """SIM_RC_FAIL 1: no RC input, so the radio failsafe is on 500 ms after boot and
    `AP_Arming::manual_transmitter_checks` refuses; neutral overrides are valid RC input."""
    ap = rover({**SHIPPED, **NO_RECEIVER})
    fly(ap, 0.0, 1.0)
    replies = ap.handle(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1), 1.0)
    assert ack_result(replies) == mavlink.MAV_RESULT_FAILED and not ap.armed
    texts = [(r.severity, r.text) for r in replies if r.get_type() == "STATUSTEXT"]
    assert texts == [(mavlink.MAV_SEVERITY_CRITICAL, "Arm: Radio failsafe on")]
    fly(ap, 1.0, 1.5, {1: 1500, 3: 1500})
    assert ack_result(ap.handle(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1), 1.5)) == 0
    # both checks report, the radio's first (AP_Arming's, then the motors')
    ap = rover({"SERVO1_FUNCTION": 59, "SERVO3_FUNCTION": 60, **NO_RECEIVER})
    fly(ap, 0.0, 1.0)
    replies = ap.handle(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1), 1.0)
    assert [r.text for r in replies if r.get_type() == "STATUSTEXT"] == [
        "Arm: Radio failsafe on", "PreArm: no motor, sail or scripting outputs define",
    ]  # fmt: skip


def test_rc_passthrough_fails_the_motors_pre_arm_check_and_ignores_disarming() -> None:
    ap = rover({"SERVO1_FUNCTION": 59, "SERVO3_FUNCTION": 60, **NO_RECEIVER})  # RCIN9, RCIN10
    replies = ap.handle(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1), 0.0)
    assert ack_result(replies) == mavlink.MAV_RESULT_FAILED and not ap.armed
    texts = [r.text for r in replies if r.get_type() == "STATUSTEXT"]
    # STATUSTEXT holds 50 characters of "PreArm: no motor, sail or scripting outputs defined"
    assert texts == ["PreArm: no motor, sail or scripting outputs define"]
    fly(ap, 0.0, 0.1, {9: 1900, 10: 1300})
    assert servos(ap) == (1900, 1300)  # disarmed, and yet the thrusters run
    fly(ap, 0.1, 5.0)  # overrides expire, the failsafe triggers: the PWMs stay
    assert servos(ap) == (1900, 1300)


def test_params_list_read_set_typed_and_the_gcs_id_moves() -> None:
    ap = rover()
    listed = ap.handle(decoded(mavlink.MAVLink_param_request_list_message(1, 1)), 0.0)
    assert len(listed) == len(rover_defaults("4.5"))
    assert [p.param_index for p in listed] == list(range(len(listed)))
    assert all(p.param_count == len(listed) for p in listed)
    (value,) = ap.handle(
        decoded(mavlink.MAVLink_param_request_read_message(1, 1, b"RC_OVERRIDE_TIME", -1)), 0.0
    )
    assert (value.param_value, value.param_index) == (3.0, 65535)  # -1 as uint16
    unknown = decoded(mavlink.MAVLink_param_set_message(1, 1, b"NO_SUCH_PARAM", 1.0, 9))
    assert ap.handle(unknown, 0.0) == []
    (mygcs,) = ap.handle(decoded(mavlink.MAVLink_param_set_message(1, 1, b"SYSID_MYGCS", 7.4, 9)),
                         0.0)  # fmt: skip
    assert mygcs.param_value == 7.0 and mygcs.param_type == mavlink.MAV_PARAM_TYPE_INT16
    ap.handle(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1), 0.0)
    fly(ap, 0.0, 1.5, {3: 1900})  # from 255: no longer the GCS
    assert ap.pwm(3) == 1500
    ap4 = rover(firmware="4.7")
    assert "MAV_GCS_SYSID" in ap4.params and "SYSID_MYGCS" not in ap4.params


def test_streams_as_rover_defaults_and_set_message_interval_rules() -> None:
    ap = rover()
    counts: dict[int, int] = {}
    for k in range(10001):  # 10 s at 1 kHz
        for msg_id in ap.due(k * 0.001):
            counts[msg_id] = counts.get(msg_id, 0) + 1
    # t = 1, 2, ..., 10: one interval after they were set at boot (GCS_Common.cpp)
    assert counts[mavlink.MAVLINK_MSG_ID_HEARTBEAT] == 10
    assert counts[mavlink.MAVLINK_MSG_ID_ATTITUDE] == 10  # SR0_EXTRA1 = 1 Hz
    assert mavlink.MAVLINK_MSG_ID_AIS_VESSEL not in counts  # SR0_ADSB = 0
    att = mavlink.MAVLINK_MSG_ID_ATTITUDE
    ack = ap.handle(command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, att, 20000), 10.0)
    assert ack_result(ack) == mavlink.MAV_RESULT_ACCEPTED  # 4.5 raises it to 25 ms
    n = sum(att in ap.due(10.0 + k * 0.001) for k in range(1, 1001))
    assert n == 40
    replies = ap.handle(command(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, att), 11.0)
    assert [r.interval_us for r in replies if r.get_type() == "MESSAGE_INTERVAL"] == [25000]
    ap.handle(command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, att, -1), 11.0)
    assert not any(att in ap.due(11.0 + k * 0.01) for k in range(300))
    assert ack_result(ap.handle(command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1e5), 0)) == (
        mavlink.MAV_RESULT_DENIED
    )
    ap7 = rover(firmware="4.7")  # 4.7 denies faster than 0.8 x the 50 Hz loop
    assert ack_result(ap7.handle(command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, att, 20000), 0)) == (
        mavlink.MAV_RESULT_DENIED
    )
    ap.handle(command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION), 0)
    # answered once, by the next loop, after its heartbeat and before the streams
    version = mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION
    assert ap.due(14.0)[:2] == [mavlink.MAVLINK_MSG_ID_HEARTBEAT, version]
    assert version not in ap.due(14.02)


MISSION = {
    "name": "core",
    "origin": {"lat_deg": 50.0, "lon_deg": -4.0},
    "trajectory": {"type": "line", "start_m": [0.0, 0.0], "velocity_mps": [0.0, 0.0]},
    "initial_state": {"u_mps": 0.0, "heading_deg": 30.0},
    "targets": [
        {"name": "ship", "r_min_m": 5.0, "position_m": [100.0, 0.0], "velocity_mps": [0.0, 2.0],
         "mmsi": 235000001, "track_id": 7},
    ],
}  # fmt: skip


def drive(sim: Simulation, steps: int, throttle_pwm: int) -> tuple[float, ...]:
    """Arm, then `steps` physics steps with both paddles at `pwm` every 100 steps."""
    sim.receive(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    for k in range(steps):
        if k % 100 == 0:
            sim.receive(override({1: throttle_pwm, 3: throttle_pwm}))
        row = sim.step()
    return row


def test_simulation_reaches_the_drag_balance_and_reports_it() -> None:
    sim = Simulation(parse_mission(MISSION), params=SHIPPED)
    row = drive(sim, 20000, 1660)  # both paddles at 1660 us: setpoint 0.4
    # the mixer's float arithmetic makes 0.4 of 1660 us into 0.39999998: PWM 1659 (truncated)
    tau_x = 2 * 2250.0 * (1659 - 1500) / 400
    assert row[sim.columns.index("tau_x")] == pytest.approx(tau_x)
    assert sim.state.u == pytest.approx(steady_surge_speed(VesselParams(), tau_x), rel=1e-6)
    assert sim.state.psi == pytest.approx(math.radians(30.0))
    # the scenario (the ship's motion) starts when the thrusters first move, one Rover loop in
    started = sim.vessel.started_at
    assert started is not None and 0.0 < started <= 0.02 + 1e-9
    assert row[sim.columns.index("tgt0_y")] == pytest.approx(2.0 * (19.999 - started))


def ais_heard_at(wait_s: float) -> tuple[float, list[float]]:
    """The scenario's start and the times the SITL's AIS receiver heard the ship, when the
    pilot hands over after `wait_s` s of the boat moored."""
    sim = Simulation(parse_mission(MISSION), params=SHIPPED)
    heard: list[float] = []
    for _ in range(round(wait_s * sim.physics_hz)):
        if sim.target_reports(mmsi_due=True):
            heard.append(sim.t)
        sim.step()
    heard.clear()  # what the receiver heard before the scenario (the ship still at its start)
    sim.receive(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    for k in range(round(20.0 * sim.physics_hz)):
        if k % 100 == 0:
            sim.receive(override({1: 1600, 3: 1600}))
        if sim.target_reports(mmsi_due=True):
            heard.append(sim.t)
        sim.step()
    assert sim.vessel.started_at is not None
    return sim.vessel.started_at, heard


@pytest.mark.parametrize("wait_s", [0.0, 1.3, 4.7])
def test_ais_slots_count_from_the_scenario_start_however_long_the_pilot_waited(
    wait_s: float,
) -> None:
    """Every vessel transmits as the scenario starts and every `ais_interval_s` after, so a
    run meets the encounter with reports of the same ages whenever the pilot armed."""
    start, heard = ais_heard_at(wait_s)
    interval = parse_mission(MISSION).sitl.ais_interval_s
    dt = 1.0 / parse_mission(MISSION).sim.physics_hz
    ages = [h - start for h in heard if h >= start]
    assert len(ages) >= 6
    for k, age in enumerate(ages):  # one physics step after the start, then each slot
        assert age == pytest.approx(dt + k * interval, abs=dt + 1e-9)


def test_realism_mismatch_and_lag_change_the_plant() -> None:
    m = parse_mission({**MISSION, "sitl": {"realism": {"drag_scale": 1.5, "thruster_lag_s": 1.0}}})
    sim = Simulation(m, params=SHIPPED)
    assert sim.plant == dataclasses.replace(m.vehicle).scaled(drag=1.5)
    row = drive(sim, 1020, 1900)  # full throttle from the first 20 ms loop on
    t_left = row[sim.columns.index("t_left")]
    assert t_left == pytest.approx(2250.0 * (1 - math.exp(-1.0)), rel=1e-3)


def test_sensor_delay_reports_the_state_of_that_long_ago() -> None:
    m = parse_mission({**MISSION, "initial_state": {"u_mps": 2.0, "heading_deg": 0.0},
                       "sitl": {"realism": {"sensor_delay_s": 0.25}}})  # fmt: skip
    sim = Simulation(m, params=SHIPPED)  # the boat waits at its start until thrust moves it
    sim.receive(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    rows = []
    for k in range(1000):
        if k % 100 == 0:
            sim.receive(override({1: 1700, 3: 1700}))
        rows.append(sim.step())
    assert sim.measured().x == rows[750][1]  # the state at t = 1.0 - 0.25 s
    assert sim.state.x > sim.measured().x > rows[0][1]


def test_ground_truth_round_trip_and_torn_last_line(tmp_path) -> None:
    sim = Simulation(parse_mission(MISSION))
    meta = {"physics_hz": sim.physics_hz,
            "targets": [{"index": 0, "name": "ship", "r_min_m": 5.0}]}  # fmt: skip
    w = GroundTruthWriter(tmp_path, sim.columns, meta)
    rows = [sim.step() for _ in range(10)]
    for row in rows:
        w.write(row)
    w.close(sim_time_s=sim.t)
    with open(tmp_path / "ground_truth.csv", "a") as f:
        f.write("0.011,1.0,2")  # a row cut short by a kill
    gt = load_ground_truth(tmp_path)
    assert len(gt.series["t"]) == 10
    assert list(gt.series["x"]) == [r[1] for r in rows]  # exact floats
    assert gt.target_paths["ship"][3].tolist() == [rows[3][-2], rows[3][-1]]
    assert gt.min_distance() == pytest.approx(100.0, abs=0.1)
    assert gt.min_clearance() == pytest.approx(gt.min_distance() - 5.0)
    assert gt.meta["sim_time_s"] == pytest.approx(0.01)


@pytest.mark.parametrize(
    "text", ["udpout:127.0.0.1", "tcp:1.2.3.4:5", "udpin:0.0.0.0:port", "udpout:h:70000"]
)
def test_bad_endpoints_are_rejected(text: str) -> None:
    with pytest.raises(ValueError):
        parse_udp_endpoint(text)


def test_position_is_zero_until_the_ekf_has_an_origin() -> None:
    sim = Simulation(parse_mission({**MISSION, "sitl": {"ekf_startup_s": 1.5}}))
    sim.receive(command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 33, 100000))  # 10 Hz
    fixes = []
    for _ in range(3000):
        sim.step()
        fixes += [(sim.t, m.lat, m.lon) for m in sim.outgoing()
                  if m.get_type() == "GLOBAL_POSITION_INT"]  # fmt: skip
    assert all((lat, lon) == (0, 0) for t, lat, lon in fixes if t < 1.5 - 1e-9)
    assert all(lat != 0 and lon != 0 for t, lat, lon in fixes if t >= 1.5)
    assert sum(t >= 1.5 for t, _, _ in fixes) >= 14


def test_ais_vessel_only_when_asked_one_vessel_per_message_round_robin() -> None:
    targets = [
        {"name": f"v{i}", "r_min_m": 5.0, "position_m": [100.0 + 10 * i, 0.0],
         "mmsi": 235000001 + i}
        for i in range(3)
    ]  # fmt: skip
    m = parse_mission({**MISSION, "targets": targets, "sitl": {"ais_interval_s": 1.0}})
    sim = Simulation(m)

    def ais_for(seconds: float) -> list:
        out = []
        for _ in range(round(seconds * sim.physics_hz)):
            sim.step()
            out += [m for m in sim.outgoing() if m.get_type() == "AIS_VESSEL"]
        return out

    assert ais_for(3.0) == []  # SR0_ADSB = 0: nothing until asked
    ack = sim.receive(command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 301, 250000))
    assert ack_result(ack) == mavlink.MAV_RESULT_ACCEPTED
    got = ais_for(3.0)
    # 4 Hz asks, one vessel each, a vessel only when its report is newer than its last send
    assert sorted({m.MMSI for m in got}) == [235000001, 235000002, 235000003]
    assert len(got) == 9  # each vessel once per 1 s report
    first = got[0]
    assert first.flags & mavlink.AIS_FLAGS_VALID_VELOCITY and first.velocity == 0
    assert first.heading == 51100 and first.COG == 36000  # stationary: not available (4.5)


def test_radar_tracks_come_once_a_sweep_from_the_radar_driver() -> None:
    m = parse_mission({**MISSION, "sitl": {"radar_interval_s": 0.5}})
    sim = Simulation(m)
    tracks = []
    for _ in range(2000):
        sim.step()
        tracks += [(sim.t, t) for t in sim.radar_tracks()]
        assert all(x.get_type() != "FOLLOW_TARGET" for x in sim.outgoing())
    assert [round(t, 3) for t, _ in tracks] == [0.001, 0.501, 1.001, 1.501]
    assert all(t.custom_state == 7 for _, t in tracks)


def test_gcs_failsafe_after_the_ground_station_falls_silent_unless_overrides_flow() -> None:
    """FS_GCS_ENABLE: FS_GCS_TIMEOUT (5 s) after the GCS's last heartbeat or override
    (`Rover::gcs_failsafe_check`), then FS_ACTION after FS_TIMEOUT (announced "GCS Failsafe"
    here, FS_THR_ENABLE being 0: the radio check makes no call); overrides from the GCS
    id count as contact, so while a companion sends them the failsafe never comes."""
    gcs_hb = decoded(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))  # MAV_TYPE_GCS
    ap = rover({**SHIPPED, "FS_GCS_ENABLE": 1, "FS_THR_ENABLE": 0})
    ap.handle(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1), 0.0)
    ap.handle(gcs_hb, 0.0)
    fly(ap, 0.0, 4.98)
    assert ap.failsafe == set()
    fly(ap, 4.98, 5.0)  # `last_gcs_update_ms >= gcs_timeout_ms`: on at 5 s exactly
    assert ap.failsafe == {"GCS"} and ap.mode == MANUAL
    fly(ap, 5.04, 6.6)  # FS_TIMEOUT 1.5 s later: Hold
    assert ap.mode == HOLD and ap.texts[-1].text == "GCS Failsafe"
    masked = rover({**SHIPPED, "FS_GCS_ENABLE": 1})
    masked.handle(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1), 0.0)
    masked.handle(gcs_hb, 0.0)
    fly(masked, 0.0, 20.0, {1: 1600, 3: 1600})  # the companion's overrides, from id 255
    assert masked.failsafe == set() and masked.mode == MANUAL
