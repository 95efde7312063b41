"""A boat without an RC receiver (`output.rc_receiver: false`, the SITL at SIM_RC_FAIL 1),
in lock step: the idle service's neutral overrides let the pilot arm it, and when the
service dies Rover's radio failsafe still stops and holds it. With the setting left at its
default (a receiver), the same boat refuses to arm, as the firmware does.

Runs on `usv_companion.harness.lockstep.Harness`; thrust is the plant's ground truth.
"""

from __future__ import annotations

import itertools
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink
from test_faults import PHYSICS_HZ, SHIP, truth
from test_on_stock_rover import LOOP_S, thrust_zero_from
from test_service_e2e import mission_file

from usv_companion.harness.lockstep import FROM_SERVICE, TO_SERVICE, Harness
from usv_companion.settings.mission import load_mission


def harness(tmp_path: Path, rc_receiver: bool) -> Harness:
    path = mission_file(
        tmp_path, targets=[SHIP], sim={"physics_hz": PHYSICS_HZ},
        sitl={"ais_interval_s": 1.0, "params": {"SIM_RC_FAIL": 1}},
        output={"rc_receiver": rc_receiver},
    )  # fmt: skip
    return Harness(load_mission(path), signed=False, seed=0, record=True)


def command(h: Harness, cmd: int, *params: float) -> None:
    """A command from the pilot's ground station to the autopilot."""
    p = [*params, *[0.0] * (7 - len(params))]
    h.to_sitl(h.gcs_wire.encode(mavlink.MAVLink_command_long_message(1, 1, cmd, 0, *p)))


def texts_to_service(h: Harness) -> list[str]:
    seen = [s.msg for s in h.log if s.direction == TO_SERVICE]
    return [m.text for m in seen if m.get_type() == "STATUSTEXT"]


def test_neutral_while_idle_arms_the_boat_and_its_death_holds_it(tmp_path: Path) -> None:
    h = harness(tmp_path, rc_receiver=False)
    ap = h.sim.autopilot
    for _ in range(round(2.0 * PHYSICS_HZ)):  # the Pi comes up 2 s after the autopilot
        h.truth.append(h.sim.step())
        h.sim.outgoing()
    assert ap.mode_name == "HOLD" and ap.triggered == {"Radio"}
    h.run_until(8.0)
    assert h.session.preflight.state == "passed" and h.session.phase == "idle"
    # HOLD since the radio failsafe 1.5 s after boot, as on the firmware; the overrides are
    # valid RC input: the failsafe is over, and the pilot switches to MANUAL
    assert ap.mode_name == "HOLD" and ap.failsafe == set()
    assert texts_to_service(h)[-1:] == ["Radio Failsafe Cleared"]  # it began unheard
    sent = [s for s in h.log if s.direction == FROM_SERVICE and s.t > 6.0]
    overrides = [s for s in sent if s.msg.get_type() == "RC_CHANNELS_OVERRIDE"]
    assert overrides and all((s.msg.chan1_raw, s.msg.chan3_raw) == (1500, 1500) for s in overrides)
    assert max(b.t - a.t for a, b in itertools.pairwise(overrides)) < 0.2  # every step
    command(h, mavlink.MAV_CMD_DO_SET_MODE, 1, 0)
    command(h, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ap.mode_name == "MANUAL" and ap.armed
    h.run_until(20.0)
    assert h.session.phase == "engaged"
    t0 = h.sim.t
    for _ in range(round(3.0 * PHYSICS_HZ)):  # the service is gone: the SITL runs alone
        h.truth.append(h.sim.step())
        h.sim.outgoing()
    assert t0 + 0.5 <= thrust_zero_from(h, t0) <= t0 + 0.5 + 2 * LOOP_S + 1e-9
    assert ap.mode_name == "HOLD" and ap.triggered == {"Radio"}
    assert truth(h)["t_left"][-1] == 0.0


def test_without_the_setting_the_boat_refuses_to_arm(tmp_path: Path) -> None:
    h = harness(tmp_path, rc_receiver=True)
    h.run_until(8.0)
    ap = h.sim.autopilot
    assert h.session.preflight.state == "passed"
    assert ap.mode_name == "HOLD" and ap.triggered == {"Radio"}  # since 1.5 s after boot
    command(h, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    h.run_until(9.0)
    assert not ap.armed and "Arm: Radio failsafe on" in texts_to_service(h)
