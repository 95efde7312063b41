"""The SITL without sockets: autopilot state machine, plant stepping, ground-truth log."""

from __future__ import annotations

import dataclasses
import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.autopilot import Autopilot
from sitl.groundtruth import GroundTruthWriter, load_ground_truth
from sitl.links import parse_udp_endpoint
from sitl.simulation import Simulation
from usv_companion.mavlink.output import OutputConfig
from usv_companion.mission import parse_mission
from usv_companion.model import VesselParams, steady_surge_speed
from usv_companion.sitl_settings import SitlConfig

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


def test_arm_and_mode_are_acknowledged_and_change_the_heartbeat() -> None:
    ap = Autopilot(OutputConfig(), SitlConfig())
    hb = ap.heartbeat()
    assert (hb.type, hb.autopilot) == (mavlink.MAV_TYPE_SURFACE_BOAT, 3)
    assert hb.custom_mode == MANUAL and not hb.base_mode & 128
    arm = ap.handle(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1), 0.0)
    assert ack_result(arm) == mavlink.MAV_RESULT_ACCEPTED and arm[0].target_system == 255
    mode = ap.handle(command(mavlink.MAV_CMD_DO_SET_MODE, 1, HOLD), 0.0)
    assert ack_result(mode) == mavlink.MAV_RESULT_ACCEPTED
    hb = ap.heartbeat()
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED and hb.custom_mode == HOLD
    set_mode = ap.handle(decoded(mavlink.MAVLink_set_mode_message(1, 1, GUIDED)), 0.0)
    assert set_mode[0].command == mavlink.MAVLINK_MSG_ID_SET_MODE and ap.mode == GUIDED
    assert ack_result(ap.handle(command(mavlink.MAV_CMD_DO_SET_MODE, 1, 99), 0.0)) == (
        mavlink.MAV_RESULT_DENIED
    )
    assert ap.mode == GUIDED


def test_every_command_gets_an_ack_and_others_vehicles_commands_are_ignored() -> None:
    ap = Autopilot(OutputConfig(), SitlConfig())
    replies = ap.handle(command(mavlink.MAV_CMD_DO_FLIGHTTERMINATION, 1), 0.0)
    assert ack_result(replies) == mavlink.MAV_RESULT_UNSUPPORTED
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


def test_skid_override_in_manual_only_from_the_gcs_and_until_the_timeout() -> None:
    ap = Autopilot(OutputConfig(), SitlConfig())  # rc_skid: steering ch1, throttle ch3
    ap.armed = True
    ap.handle(override({1: 1600, 3: 1700}, src=1), 0.0)  # not SYSID_MYGCS: ignored
    assert ap.setpoints(0.0) == (0.0, 0.0)
    ap.handle(override({1: 1600, 3: 1700}), 10.0)
    left, right = ap.setpoints(10.0)
    assert left == pytest.approx(0.5 + 0.25) and right == pytest.approx(0.5 - 0.25)
    assert ap.setpoints(13.0) == (left, right)  # RC_OVERRIDE_TIME = 3 s
    assert ap.setpoints(13.001) == (0.0, 0.0)
    ap.handle(override({1: 1600, 3: 1700}), 20.0)
    ap.handle(command(mavlink.MAV_CMD_DO_SET_MODE, 1, HOLD), 20.0)
    assert ap.setpoints(20.0) == (0.0, 0.0)  # only MANUAL mixes RC into the thrusters
    ap.handle(command(mavlink.MAV_CMD_DO_SET_MODE, 1, MANUAL), 20.0)
    ap.handle(override({1: 0, 3: 0}), 20.5)  # 0 releases channels 1-8
    assert ap.setpoints(20.5) == (0.0, 0.0)
    ap.handle(override({1: 1600, 3: 1700}), 21.0)
    ap.armed = False
    assert ap.setpoints(21.0) == (0.0, 0.0)


def test_passthrough_channels_and_actuators_drive_each_thruster() -> None:
    ap = Autopilot(OutputConfig(mode="rc_passthrough"), SitlConfig())
    ap.armed = True
    ap.handle(command(mavlink.MAV_CMD_DO_SET_MODE, 1, HOLD), 0.0)  # any mode
    ap.handle(override({9: 1900, 10: 1300}), 0.0)
    assert ap.setpoints(1.0) == pytest.approx((1.0, -0.5))
    ap.handle(override({9: 65534}), 1.0)  # UINT16_MAX - 1 releases channels 9-18
    assert ap.setpoints(1.0) == pytest.approx((0.0, -0.5))

    ap = Autopilot(OutputConfig(mode="actuator"), SitlConfig())
    ap.armed = True
    ack = ap.handle(command(mavlink.MAV_CMD_DO_SET_ACTUATOR, 0.25, -0.75), 0.0)
    assert ack_result(ack) == mavlink.MAV_RESULT_ACCEPTED
    ap.handle(command(mavlink.MAV_CMD_DO_SET_ACTUATOR, math.nan, 0.5), 0.0)  # NaN: unchanged
    assert ap.setpoints(100.0) == (0.25, 0.5)  # no timeout on actuator values
    assert ack_result(ap.handle(command(mavlink.MAV_CMD_DO_SET_ACTUATOR, 1, 1, 0, 0, 0, 0, 1),
                                0.0)) == mavlink.MAV_RESULT_UNSUPPORTED  # fmt: skip


def test_params_read_list_and_set_rewire_the_outputs() -> None:
    ap = Autopilot(OutputConfig(), SitlConfig(rc_override_time_s=1.5))
    listed = ap.handle(decoded(mavlink.MAVLink_param_request_list_message(1, 1)), 0.0)
    names = {p.param_id for p in listed}
    assert {"RC_OVERRIDE_TIME", "SERVO1_FUNCTION", "SERVO3_FUNCTION", "SYSID_THISMAV"} <= names
    assert all(p.param_count == len(listed) for p in listed)
    (value,) = ap.handle(
        decoded(mavlink.MAVLink_param_request_read_message(1, 1, b"RC_OVERRIDE_TIME", -1)), 0.0
    )
    assert value.param_value == 1.5
    ap.armed = True
    ap.handle(override({1: 1500, 3: 1900}), 0.0)
    assert ap.setpoints(0.0) == (1.0, 1.0)
    # swap the thruster wiring as a miswired boat would have it
    for servo, function in ((1, 74), (3, 73)):
        name = f"SERVO{servo}_FUNCTION".encode()
        ap.handle(decoded(mavlink.MAVLink_param_set_message(1, 1, name, function, 9)), 0.0)
    ap.handle(override({1: 1700}), 0.0)
    left, right = ap.setpoints(0.0)
    assert left < right
    (ro,) = ap.handle(decoded(mavlink.MAVLink_param_set_message(1, 1, b"SYSID_THISMAV", 5, 9)), 0)
    assert ro.param_value == 1.0


def test_streams_follow_their_intervals_and_set_message_interval() -> None:
    ap = Autopilot(OutputConfig(), SitlConfig(stream_rate_hz=4.0, ais_interval_s=3.0))
    times = [k * 0.001 for k in range(10001)]  # 10 s at 1 kHz
    counts: dict[int, int] = {}
    for t in times:
        for msg_id in ap.due(t):
            counts[msg_id] = counts.get(msg_id, 0) + 1
    assert counts[mavlink.MAVLINK_MSG_ID_HEARTBEAT] == 11  # t = 0, 1, ..., 10
    assert counts[mavlink.MAVLINK_MSG_ID_ATTITUDE] == 41
    assert counts[mavlink.MAVLINK_MSG_ID_AIS_VESSEL] == 4  # 0, 3, 6, 9
    att = mavlink.MAVLINK_MSG_ID_ATTITUDE
    ack = ap.handle(command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, att, 20000), 10.0)
    assert ack_result(ack) == mavlink.MAV_RESULT_ACCEPTED
    n = sum(att in ap.due(10.0 + k * 0.001) for k in range(1, 1001))
    assert n == 1 + 50  # at once, then on the 20 ms grid up to t = 11 s
    replies = ap.handle(command(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, att), 11.0)
    assert [r.interval_us for r in replies if r.get_type() == "MESSAGE_INTERVAL"] == [20000]
    ap.handle(command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, att, -1), 11.0)
    assert not any(att in ap.due(11.0 + k * 0.01) for k in range(300))
    assert ack_result(ap.handle(command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1e5), 0)) == (
        mavlink.MAV_RESULT_UNSUPPORTED
    )
    ap.handle(command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION), 0)
    assert ap.due(11.5) == [mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION]


MISSION = {
    "name": "core",
    "origin": {"lat_deg": 50.0, "lon_deg": -4.0},
    "trajectory": {"type": "line", "start_m": [0.0, 0.0], "velocity_mps": [0.0, 0.0]},
    "initial_state": {"u_mps": 0.0, "heading_deg": 30.0},
    "output": {"mode": "actuator"},
    "targets": [
        {"name": "ship", "r_min_m": 5.0, "position_m": [100.0, 0.0], "velocity_mps": [0.0, 2.0],
         "mmsi": 235000001, "track_id": 7},
    ],
}  # fmt: skip


def test_simulation_reaches_the_drag_balance_and_reports_it() -> None:
    sim = Simulation(parse_mission(MISSION))
    sim.autopilot.armed = True
    sim.autopilot.actuators[:2] = [0.4, 0.4]
    for _ in range(20000):
        row = sim.step()
    tau_x = 2 * 0.4 * 2250.0
    assert row[sim.columns.index("tau_x")] == pytest.approx(tau_x)
    assert sim.state.u == pytest.approx(steady_surge_speed(VesselParams(), tau_x), rel=1e-6)
    assert sim.state.psi == pytest.approx(math.radians(30.0))
    assert row[sim.columns.index("tgt0_y")] == pytest.approx(2.0 * 19.999)


def test_realism_mismatch_and_lag_change_the_plant() -> None:
    m = parse_mission({**MISSION, "sitl": {"realism": {"drag_scale": 1.5, "thruster_lag_s": 1.0}}})
    sim = Simulation(m)
    assert sim.plant == dataclasses.replace(m.vehicle).scaled(drag=1.5)
    sim.autopilot.armed = True
    sim.autopilot.actuators[:2] = [1.0, 1.0]
    for _ in range(1000):
        row = sim.step()
    t_left = row[sim.columns.index("t_left")]
    assert t_left == pytest.approx(2250.0 * (1 - math.exp(-1.0)), rel=1e-3)


def test_sensor_delay_reports_the_state_of_that_long_ago() -> None:
    m = parse_mission({**MISSION, "initial_state": {"u_mps": 2.0, "heading_deg": 0.0},
                       "sitl": {"realism": {"sensor_delay_s": 0.25}}})  # fmt: skip
    sim = Simulation(m)
    rows = [sim.step() for _ in range(1000)]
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
