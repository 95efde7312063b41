"""The service against the stock-Rover SITL, in lock step: disarm and Rover's failsafes give
zero thrust, the companion dying gives zero thrust within a second, the ground station's
heartbeat is watched, AIS is asked for and used, and (0, 0) positions are no fix.

Runs on `usv_companion.harness.lockstep.Harness` (the SITL's simulation with the shipped
parameter file, and the service's session), so every bound is exact; thrust is read from
the plant's ground truth at every physics step.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from test_faults import PHYSICS_HZ, SHIP, distances, harness, truth

from usv_companion.harness.lockstep import FROM_SERVICE, TO_SERVICE, Harness
from usv_companion.mavlink.decode import NO_POSITION_YET

#: Rover's loop period: an output changes at most this long after its cause.
LOOP_S = 0.02


def thrust_zero_from(h: Harness, t0: float) -> float:
    """The first time at or after t0 from which both thrusters give no thrust to the end."""
    g = truth(h)
    moving = (np.abs(g["t_left"]) > 0) | (np.abs(g["t_right"]) > 0)
    after = g["t"] >= t0 - 1e-9
    last_moving = g["t"][moving & after]
    return float(last_moving.max()) + 1.0 / PHYSICS_HZ if len(last_moving) else t0


def gcs_heartbeat(h: Harness) -> bytes:
    msg = mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3
    )
    return h.gcs_wire.encode(msg)


def test_disarm_gives_zero_thrust_within_a_control_period(tmp_path: Path) -> None:
    h = harness(tmp_path, {})
    h.run_until(20.0)
    assert h.session.phase == "engaged" and np.abs(truth(h)["t_left"][-100:]).max() > 0
    disarm = mavlink.MAVLink_command_long_message(
        1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0
    )
    t0 = h.sim.t
    h.to_sitl(h.gcs_wire.encode(disarm))
    h.run_until(t0 + 2.0)
    assert thrust_zero_from(h, t0) <= t0 + LOOP_S + 1e-9
    assert h.session.phase == "idle" and "released: disarmed" in h.texts()


def test_the_companion_dying_gives_zero_thrust_within_a_second(tmp_path: Path) -> None:
    """No more overrides: Rover's radio failsafe (FS_THR_ENABLE, 0.5 s after the last valid
    RC input) zeroes MANUAL's input, and FS_ACTION holds the boat after FS_TIMEOUT."""
    h = harness(tmp_path, {})
    h.run_until(20.0)
    t0 = h.sim.t
    for _ in range(round(3.0 * PHYSICS_HZ)):  # the service is gone: the SITL runs alone
        h.truth.append(h.sim.step())
        h.sim.outgoing()
    zero_at = thrust_zero_from(h, t0)
    assert t0 + 0.5 <= zero_at <= t0 + 0.5 + 2 * LOOP_S + 1e-9
    ap = h.sim.autopilot
    assert ap.mode_name == "HOLD" and ap.triggered == {"Radio"}


def test_a_lost_ground_station_takes_the_configured_action(tmp_path: Path) -> None:
    """The overrides the service sends as the GCS refresh Rover's own GCS failsafe
    (FS_GCS_ENABLE = 1 here): only the service's watch of the operator's heartbeat stops."""
    h = harness(tmp_path, {}, failsafe={"gcs_timeout_s": 2.0, "gcs_lost": "neutral"})
    h.sim.autopilot.params.set("FS_GCS_ENABLE", 1)
    t_end = h.sim.t + 6.0
    while h.sim.t < t_end:  # the operator's ground station, heard once a second
        h.to_service(gcs_heartbeat(h))
        h.run_until(h.sim.t + 1.0)
    t_lost = h.sim.t
    h.run_until(t_lost + 4.0)
    assert "ground station heartbeat lost: neutral" in h.texts()
    lost_at = next(s.t for s in h.log if s.direction != TO_SERVICE and getattr(
        s.msg, "text", "") == "ground station heartbeat lost: neutral")  # fmt: skip
    assert t_lost + 1.0 < lost_at <= t_lost + 2.0 + h.h + 1e-9  # last heartbeat t_lost - 1
    assert h.session.phase == "faulted" and h.session.fault == "neutral"
    assert thrust_zero_from(h, lost_at) <= lost_at + LOOP_S + 1e-9
    assert h.sim.autopilot.triggered == set()  # Rover's GCS failsafe: masked by the overrides


def test_ais_is_asked_for_and_used(tmp_path: Path) -> None:
    h = harness(tmp_path, {})
    h.run_until(40.0)
    sent = [s.msg for s in h.log if s.direction == FROM_SERVICE]
    asked = [m for m in sent if m.get_type() == "COMMAND_LONG"
             and m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL and m.param1 == 301]  # fmt: skip
    assert asked and asked[0].param2 == 1e5  # 10 Hz: autopilot_link.AIS_STREAM
    got = [s.msg for s in h.log if s.direction == TO_SERVICE and s.msg.get_type() == "AIS_VESSEL"]
    assert len(got) >= 30  # one a second (the ship reports every second here)
    assert h.session.link.ais_velocity_unit_mps == pytest.approx(1852.0 / 36000.0)  # 4.5
    view = h.session.targets.interest_view(h.session.targets.interests[0], h.sim.t)
    assert view is not None and abs(view.state.vx) + abs(view.state.vy) < 0.06  # at rest
    assert distances(h).min() >= SHIP["r_min_m"]


def test_positions_before_the_ekf_origin_are_no_fix(tmp_path: Path) -> None:
    h = harness(tmp_path, {})
    received: list[Any] = [s.msg for s in h.log if s.direction == TO_SERVICE]
    zero = [m for m in received if m.get_type() == "GLOBAL_POSITION_INT" and m.lat == 0]
    assert zero and all(m.time_boot_ms < 2000 for m in zero)  # sitl.ekf_startup_s
    assert h.session.counters.rejected[NO_POSITION_YET] == len(zero)
    assert "position jump" not in h.session.counters.rejected
    cur = h.session.decoder.current()
    assert cur is not None and abs(cur.state.x - h.sim.state.x) < 0.5
