"""One control period of the engaged service: the controller's step, its setpoint message,
its CSV row (made when first read, after the setpoint has gone) and its NAMED_VALUE_FLOAT
telemetry.

Pure but for `time.perf_counter_ns`, which only times the step (the law reads no clock).

The step follows the state, so the time between two steps is the state's interval
(`link.state_rate_hz`, on the autopilot's own loop: every 25 ms from the built-in SITL at
the default 40 Hz, on ArduPilot's regular clock), not the nominal period:
the controller is given the trajectory time since the previous step of the engagement as its
sample period (the nominal period at the first step, and at most `MAX_DT_PERIODS` of it).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from functools import partial
from typing import Any, NamedTuple

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from usv_companion.control.barrier import TargetState
from usv_companion.control.controller import Controller, StepResult
from usv_companion.mavlink.decode import TimedState
from usv_companion.mavlink.events import Sample
from usv_companion.mavlink.output import OutputEncoder

#: The longest sample period given to the controller, in nominal periods.
MAX_DT_PERIODS = 4.0
#: Columns of a control sample's row, in order.
SAMPLE_COLUMNS = (
    "t", "vehicle_time_s", "x", "y", "psi", "u", "v", "r", "x_d", "y_d", "tracking_error",
    "tau_x", "tau_psi", "tau_x_cmd", "tau_psi_cmd", "t_left", "t_right", "n_left", "n_right",
    "u_c", "v_c", "r_c", "filter_active", "B", "I", "J", "multiplier", "nearest_distance",
    "guard_active", "guard_infeasible", "outpaced", "backup", "trapped", "state_age_s",
    "step_ns",
)  # fmt: skip


class StepOutput(NamedTuple):
    """What one step gives: the setpoint message, its sample (the row made when first
    read), and the outpaced flag."""

    setpoint: Any
    sample: Sample
    outpaced: bool


class ControlStep:
    """The controller and the output encoder of one engagement, stepped once a period."""

    def __init__(self, controller: Controller, encoder: OutputEncoder, period_s: float) -> None:
        self.controller = controller
        self.encoder = encoder
        self.h = period_s
        self._t_prev: float | None = None  # trajectory time of the previous step

    def step(
        self,
        t: float,
        now: float,
        cur: TimedState,
        position_boot_s: float,
        targets: Sequence[TargetState],
        age: float,
        sysid: int,
    ) -> StepOutput:
        """The controller at trajectory time t on `cur` (measured `age` s ago).

        Raises ArithmeticError or ValueError when the law cannot be evaluated (for example a
        target reported on the boat)."""
        s = cur.state
        prev, self._t_prev = self._t_prev, t
        dt = self.h if prev is None or t <= prev else min(t - prev, MAX_DT_PERIODS * self.h)
        t0 = time.perf_counter_ns()
        out = self.controller.step(t, s, targets, dt, age)
        step_ns = time.perf_counter_ns() - t0
        left, right = self.encoder.normalised(out.t_left, out.t_right)
        row = partial(sample_row, t, now, cur, position_boot_s, targets, out, left, right, step_ns)
        setpoint = self.encoder.setpoint(sysid, left, right)
        return StepOutput(setpoint, Sample(build=row, step_ns=step_ns), out.outpaced)


def sample_row(
    t: float,
    now: float,
    cur: TimedState,
    position_boot_s: float,
    targets: Sequence[TargetState],
    out: StepResult,
    left: float,
    right: float,
    step_ns: int,
) -> dict[str, float]:
    """The CSV row of one step (`SAMPLE_COLUMNS`): its inputs, the controller's result `out`,
    the normalised thrusts and the step's time."""
    s, f = cur.state, out.safety
    nearest = min((math.hypot(s.x - g.x, s.y - g.y) for g in targets), default=math.inf)
    return {
        "t": t, "vehicle_time_s": position_boot_s + (now - cur.t_position),
        "x": s.x, "y": s.y, "psi": s.psi, "u": s.u, "v": s.v, "r": s.r,
        "x_d": s.x - out.ex, "y_d": s.y - out.ey, "tracking_error": math.hypot(out.ex, out.ey),
        "tau_x": out.tau_x, "tau_psi": out.tau_psi, "tau_x_cmd": out.tau_x_cmd,
        "tau_psi_cmd": out.tau_psi_cmd, "t_left": out.t_left, "t_right": out.t_right,
        "n_left": left, "n_right": right, "u_c": out.u_c, "v_c": out.v_c, "r_c": out.r_c,
        "filter_active": float(f.active), "B": f.B, "I": f.I, "J": f.J,
        "multiplier": f.multiplier, "nearest_distance": nearest,
        "guard_active": float(out.guard_active),
        "guard_infeasible": float(not out.guard_feasible), "outpaced": float(out.outpaced),
        "backup": float(out.backup), "trapped": float(out.trapped),
        "state_age_s": now - cur.t, "step_ns": step_ns,
    }  # fmt: skip


def telemetry(row: dict[str, float], ms: int) -> Sequence[Any]:
    """NAMED_VALUE_FLOAT messages of one sample: B, I-J, filter on, nearest, error, and the
    robust mode's outpaced flag; `ms` is the time_boot_ms to stamp them with."""
    values = {
        "cbf_B": row["B"],
        "cbf_I_J": row["I"] - row["J"],
        "filter_on": row["filter_active"],
        "near_m": row["nearest_distance"],
        "track_err": row["tracking_error"],
        "outpaced": row["outpaced"],
    }
    return [
        mavlink.MAVLink_named_value_float_message(ms, name.encode(), float(v))
        for name, v in values.items()
    ]
