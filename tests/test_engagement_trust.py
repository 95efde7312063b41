"""Engagement on what the autopilot trusts, in lock step: no driving before the EKF has an
absolute position, neutral when the EKF flags a failsafe or the GPS fix drops below 3D,
and a run of rejected states named as what they are.

Runs on `usv_companion.harness.lockstep.Harness` with test_faults' mission (a line past a
ship reported over AIS). The built-in SITL reports its EKF without absolute position until
`sitl.ekf_startup_s`, as Rover's does before EKF3 uses GPS; the faults while driving are
the autopilot's own messages altered on their way to the service (`Tampered`), at a time
set by the test. Thrust is read from the plant's ground truth at every physics step.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from test_faults import PHYSICS_HZ, SHIP, truth
from test_service_e2e import mission_file

from sitl.autopilot import COMPID
from usv_companion.harness.lockstep import TO_SERVICE, Harness, Seen
from usv_companion.mavlink.protocol import ROVER_MODES
from usv_companion.settings.mission import load_mission

#: Rover's loop period: an output changes at most this long after its cause.
LOOP_S = 0.02
#: When the tests' faults start (the boat has been driving for some 10 s by then).
FAULT_AT_S = 14.0


class Tampered(Harness):
    """The harness with the autopilot's messages passed through `tamper` (message -> the
    message the service receives instead) from `at_s` on."""

    def __init__(self, *args: Any, tamper: Callable[[Any], Any], at_s: float, **kw: Any) -> None:
        super().__init__(*args, **kw)
        self.tamper = tamper
        self.at_s = at_s

    def _sitl_send(
        self, msgs: Iterable[Any], capture: bool = False, component: int = COMPID
    ) -> None:
        if self.sim.t >= self.at_s - 1e-9:
            msgs = [self.tamper(m) for m in msgs]
        super()._sitl_send(msgs, capture, component)


def untouched(msg: Any) -> Any:
    return msg


def build(tmp_path: Path, tamper: Callable[[Any], Any] = untouched, **sitl: Any) -> Tampered:
    path = mission_file(
        tmp_path, targets=[SHIP], sim={"physics_hz": PHYSICS_HZ},
        sitl={"ais_interval_s": 1.0, **sitl},
    )  # fmt: skip
    return Tampered(load_mission(path), record=True, tamper=tamper, at_s=FAULT_AT_S)


def arm(h: Harness) -> None:
    """The pilot arms in the engagement mode, once the preflight has passed (at most 10 s)."""
    while h.session.preflight.state != "passed" or h.sim.t < 2.0:
        assert h.sim.t < 10.0, h.texts()
        h.period()
    ap = h.sim.autopilot
    ap.mode = ROVER_MODES[h.session.mode_name]
    ap.armed = True


def thrust(h: Harness) -> tuple[np.ndarray, np.ndarray]:
    """Time and the larger thruster's thrust magnitude at every physics step."""
    g = truth(h)
    return g["t"], np.maximum(np.abs(g["t_left"]), np.abs(g["t_right"]))


def first_received(h: Harness, kind: str, test: Callable[[Any], bool]) -> Seen:
    return next(
        s for s in h.log if s.direction == TO_SERVICE and s.msg.get_type() == kind and test(s.msg)
    )


def notice_time(h: Harness, text: str) -> float:
    return next(s.t for s in h.log if s.direction == "notice" and s.msg.text == text)


def drive_then_fault(tmp_path: Path, tamper: Callable[[Any], Any]) -> Tampered:
    """Engaged before `FAULT_AT_S`, then the autopilot's messages tampered; run to 20 s."""
    h = build(tmp_path, tamper)
    arm(h)
    h.run_until(FAULT_AT_S)
    assert h.session.phase == "engaged", h.texts()
    h.run_until(20.0)
    return h


def assert_neutral_at(h: Harness, text: str, cause: Seen) -> None:
    """`text` was the fault (latched, neutral) within a control period of the message that
    caused it, and the thrusters gave no thrust from one Rover loop after it; they had been
    driving until the cause."""
    assert (h.session.phase, h.session.fault) == ("faulted", "neutral"), h.texts()
    t_fault = notice_time(h, text)
    assert cause.t <= t_fault <= cause.t + h.h + 1e-9
    t, n = thrust(h)
    assert np.any(n[(t > FAULT_AT_S - 2.0) & (t < cause.t)] > 0.0)
    assert np.all(n[t >= t_fault + LOOP_S + 1e-9] == 0.0)
    assert "vehicle state timeout: neutral" not in h.texts()


def test_armed_before_the_ekf_has_a_position_waits_then_engages(tmp_path: Path) -> None:
    h = build(tmp_path, ekf_startup_s=8.0)
    arm(h)
    assert h.sim.t < 7.0
    h.run_until(7.9)
    assert h.session.phase == "idle"
    assert h.session.waiting == "EKF has no absolute position"
    assert "not engaging: EKF has no absolute position" in h.texts()
    t, n = thrust(h)
    assert np.all(n == 0.0)
    h.run_until(12.0)
    assert h.session.phase == "engaged", h.texts()
    # the first report with an absolute position came at the EKF's start-up time, and the
    # service engaged in the control period it arrived
    good = first_received(h, "EKF_STATUS_REPORT", lambda m: m.flags & mavlink.EKF_POS_HORIZ_ABS)
    assert good.t >= 8.0
    t_engaged = notice_time(h, "engaged in MANUAL")
    assert good.t <= t_engaged <= good.t + h.h + 1e-9
    t, n = thrust(h)
    assert np.all(n[t < t_engaged] == 0.0)
    assert np.any(n[(t > t_engaged) & (t < t_engaged + 1.0)] > 0.0)


def test_an_ekf_failsafe_while_driving_gives_neutral(tmp_path: Path) -> None:
    def const_pos(m: Any) -> Any:
        if m.get_type() == "EKF_STATUS_REPORT":
            m.flags |= mavlink.EKF_CONST_POS_MODE  # `Rover::ekf_position_ok` fails armed
        return m

    h = drive_then_fault(tmp_path, const_pos)
    # (before EKF3 uses GPS it is in constant position mode too: the first one since)
    cause = first_received(
        h, "EKF_STATUS_REPORT",
        lambda m: m.flags & mavlink.EKF_CONST_POS_MODE and m.flags & mavlink.EKF_POS_HORIZ_ABS,
    )  # fmt: skip
    assert cause.t >= FAULT_AT_S
    assert_neutral_at(h, "EKF failsafe: constant position mode: neutral", cause)


def test_the_gps_fix_dropping_to_2d_gives_neutral(tmp_path: Path) -> None:
    def fix_2d(m: Any) -> Any:
        if m.get_type() == "GPS_RAW_INT":
            m.fix_type = mavlink.GPS_FIX_TYPE_2D_FIX
        return m

    h = drive_then_fault(tmp_path, fix_2d)
    cause = first_received(h, "GPS_RAW_INT", lambda m: m.fix_type == 2)
    assert cause.t >= FAULT_AT_S
    assert_neutral_at(h, "GPS fix 2D, needs 3D: neutral", cause)


def test_a_run_of_rejected_states_faults_naming_the_field(tmp_path: Path) -> None:
    def spinning(m: Any) -> Any:
        if m.get_type() == "ATTITUDE":
            m.yawspeed = 5.0  # beyond failsafe.plausible_yaw_rate_dps 180
        return m

    h = drive_then_fault(tmp_path, spinning)
    limit = math.radians(180.0)
    text = f"rejected state: yaw rate 5 rad/s beyond {limit:.3g}"
    assert f"{text}: neutral" in h.texts()
    assert h.session.counters.rejected["yaw rate out of range"] > 0
    # the fault came once no attitude had been accepted for the state timeout: a control
    # period after the timeout past the last good one
    last_good = max(
        s.t for s in h.log if s.direction == TO_SERVICE and s.msg.get_type() == "ATTITUDE"
        and s.t < FAULT_AT_S
    )  # fmt: skip
    timeout = h.session.settings.state_timeout_s
    t_fault = notice_time(h, f"{text}: neutral")
    assert last_good + timeout < t_fault <= last_good + timeout + h.h + 1e-9
    t, n = thrust(h)
    assert np.all(n[t >= t_fault + LOOP_S + 1e-9] == 0.0)
    assert "vehicle state timeout: neutral" not in h.texts()
