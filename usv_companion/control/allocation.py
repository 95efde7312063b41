"""Actuator limits and the split of (tau_x, tau_psi) into left/right thrust.

tau_x = T_left + T_right and tau_psi = (T_left - T_right) * b / 2 with b the hull
separation: body y points to starboard and z down, so more port thrust turns the boat to
starboard (psi increasing).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

from usv_companion.jit import jitable
from usv_companion.model import VesselParams
from usv_companion.schema import ConfigError, spec


@jitable
def clip(value: float, limit: float) -> float:
    """Clamp `value` to [-limit, limit]."""
    return -limit if value < -limit else (limit if value > limit else value)


@jitable
def _split(separation: float, t_max: float, tau_x: float, tau_psi: float) -> tuple[float, float]:
    """`allocate` for a hull of thruster `separation` (m) and thrusters of `t_max` (N)."""
    half_b = 0.5 * separation
    diff = clip(tau_psi / half_b, 2.0 * t_max)  # T_left - T_right
    room = t_max - 0.5 * abs(diff)
    common = clip(0.5 * tau_x, room)  # (T_left + T_right) / 2
    return common + 0.5 * diff, common - 0.5 * diff


def allocate(p: VesselParams, tau_x: float, tau_psi: float) -> tuple[float, float]:
    """Left and right thrust (N) for (tau_x, tau_psi), each within +-thruster_max_n.

    Where both cannot be met the yaw moment keeps priority and surge gives way, as a skid
    mixer does: tau_psi is first limited to what the pair can make alone.
    """
    return _split(p.thruster_separation_m, p.thruster_max_n, tau_x, tau_psi)


@jitable
def _combine(separation: float, t_left: float, t_right: float) -> tuple[float, float]:
    """`combine` for a hull of thruster `separation` (m)."""
    return t_left + t_right, (t_left - t_right) * 0.5 * separation


def combine(p: VesselParams, t_left: float, t_right: float) -> tuple[float, float]:
    """(tau_x, tau_psi) produced by left/right thrust: the inverse of `allocate`."""
    return _combine(p.thruster_separation_m, t_left, t_right)


class Actuation(NamedTuple):
    """What the thrusters can make of a command: forces (N, N m) and per-thruster thrust (N)."""

    tau_x: float
    tau_psi: float
    t_left: float
    t_right: float


#: What `actuated` needs of a vessel (`limits`): |tau_x| and |tau_psi| limits (N, N m),
#: thruster separation (m) and each thruster's limit (N).
Limits = tuple[float, float, float, float]


def limits(p: VesselParams) -> Limits:
    """The actuator limits of `p`, as `actuated` takes them."""
    return p.tau_x_max_n, p.tau_psi_max_nm, p.thruster_separation_m, p.thruster_max_n


@jitable
def actuated(lim: Limits, tau_x: float, tau_psi: float) -> tuple[float, float, float, float]:
    """`actuate` as a plain tuple, for the actuator limits `lim` (`limits`)."""
    tau_x_max, tau_psi_max, separation, t_max = lim
    t_left, t_right = _split(separation, t_max, clip(tau_x, tau_x_max), clip(tau_psi, tau_psi_max))
    made_x, made_psi = _combine(separation, t_left, t_right)
    return made_x, made_psi, t_left, t_right


def actuate(p: VesselParams, tau_x: float, tau_psi: float) -> Actuation:
    """Saturate a command to the paper's limits (|tau_x| <= tau_x_max, |tau_psi| <=
    tau_psi_max, Sec. V.B), split it, and recombine what the pair makes.

    With the paper's 4500 N / 4500 N m limits and 2 x 2250 N thrusters the reachable set
    is the diamond |tau_x|/2 + |tau_psi|/b <= 2250, smaller than the paper's box; the
    paper's simulations behave as if each thruster could make 4500 N.
    """
    return Actuation(*actuated(limits(p), tau_x, tau_psi))


@dataclass(frozen=True)
class ThrusterMap:
    """Thrust (N) <-> normalised setpoint in [-1, 1] <-> PWM (us), shared by SITL and service.

    The normalised command n maps linearly to thrust outside the deadband |n| <= deadband:
    n = deadband + (1 - deadband) * T / max_n, with max_n the thrust at full setpoint ahead
    and astern: `vehicle.thruster_max_n`, its one owner. (An asymmetric thruster is
    ArduPilot's to compensate, with MOT_THST_ASYM.)
    """

    deadband: float = spec(0.0, doc="setpoints with |n| below this give no thrust", ge=0, lt=1)
    pwm_min: int = spec(1100, doc="PWM at setpoint -1", unit="us", ge=800, le=2200)
    pwm_trim: int = spec(1500, doc="PWM at setpoint 0", unit="us", ge=800, le=2200)
    pwm_max: int = spec(1900, doc="PWM at setpoint +1", unit="us", ge=800, le=2200)

    def check(self) -> None:
        if not self.pwm_min < self.pwm_trim < self.pwm_max:
            raise ConfigError("pwm_trim", "need pwm_min < pwm_trim < pwm_max")

    def normalised_from_thrust(self, thrust_n: float, max_n: float) -> float:
        """The setpoint that makes `thrust_n` (N) on a thruster of `max_n` at full setpoint."""
        if thrust_n > 0:
            n = self.deadband + (1.0 - self.deadband) * thrust_n / max_n
        elif thrust_n < 0:
            n = -self.deadband + (1.0 - self.deadband) * thrust_n / max_n
        else:
            n = 0.0
        return clip(n, 1.0)

    def thrust_from_normalised(self, n: float, max_n: float) -> float:
        """The thrust (N) setpoint n makes on a thruster of `max_n` at full setpoint."""
        n = clip(n, 1.0)
        if abs(n) <= self.deadband:
            return 0.0
        scale = (abs(n) - self.deadband) / (1.0 - self.deadband)
        return scale * (max_n if n > 0 else -max_n)

    def pwm_from_normalised(self, n: float) -> int:
        n = clip(n, 1.0)
        span = (self.pwm_max - self.pwm_trim) if n >= 0 else (self.pwm_trim - self.pwm_min)
        return round(self.pwm_trim + n * span)

    def normalised_from_pwm(self, pwm: float) -> float:
        if pwm >= self.pwm_trim:
            return clip((pwm - self.pwm_trim) / (self.pwm_max - self.pwm_trim), 1.0)
        return clip((pwm - self.pwm_trim) / (self.pwm_trim - self.pwm_min), 1.0)
