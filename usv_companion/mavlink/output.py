"""Thrust setpoints -> the MAVLink messages of each output mode, and their neutral / release.

- `rc_skid`: RC_CHANNELS_OVERRIDE, throttle and steering = `skid_unmix` of the normalised
  per-thruster setpoints, as PWM;
- `rc_passthrough`: RC_CHANNELS_OVERRIDE, one channel per thruster, PWM of its setpoint;
- `actuator`: COMMAND_LONG MAV_CMD_DO_SET_ACTUATOR, the setpoint per actuator index, NaN
  for the others.

Releasing RC channels follows the RC_CHANNELS_OVERRIDE definition: 0 releases channels 1-8
and UINT16_MAX - 1 releases channels 9-18; UINT16_MAX (1-8) and 0 (9-18) leave a channel alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from usv_companion.control.allocation import ThrusterMap
from usv_companion.mavlink.protocol import skid_unmix
from usv_companion.schema import ConfigError, spec

UINT16_MAX = 65535


@dataclass(frozen=True)
class OutputConfig:
    """How thrust reaches the autopilot (the service sends it, the SITL applies it)."""

    mode: Literal["rc_skid", "rc_passthrough", "actuator"] = spec(
        "rc_skid",
        doc="`rc_skid`: RC_CHANNELS_OVERRIDE throttle/steering for the skid mixer; "
        "`rc_passthrough`: one RC channel per thruster; `actuator`: MAV_CMD_DO_SET_ACTUATOR",
    )
    steering_channel: int = spec(1, doc="rc_skid: steering RC channel (RCMAP_ROLL)", ge=1, le=18)
    throttle_channel: int = spec(
        3, doc="rc_skid: throttle RC channel (RCMAP_THROTTLE)", ge=1, le=18
    )
    left_channel: int = spec(9, doc="rc_passthrough: RC channel of the port thruster", ge=1, le=18)
    right_channel: int = spec(
        10, doc="rc_passthrough: RC channel of the starboard thruster", ge=1, le=18
    )
    left_actuator: int = spec(
        1, doc="actuator: DO_SET_ACTUATOR index of the port thruster", ge=1, le=6
    )
    right_actuator: int = spec(
        2, doc="actuator: DO_SET_ACTUATOR index of the starboard thruster", ge=1, le=6
    )
    thrusters: ThrusterMap = spec(
        ThrusterMap(), doc="setpoint <-> PWM map and deadband of each thruster"
    )

    def check(self) -> None:
        pairs = {
            "rc_skid": ("steering_channel", "throttle_channel"),
            "rc_passthrough": ("left_channel", "right_channel"),
            "actuator": ("left_actuator", "right_actuator"),
        }
        a, b = pairs[self.mode]
        if getattr(self, a) == getattr(self, b):
            raise ConfigError(b, f"is the same as {a}")


def _ignore(ch: int) -> int:
    return UINT16_MAX if ch <= 8 else 0


def _release(ch: int) -> int:
    return 0 if ch <= 8 else UINT16_MAX - 1


def rc_override(target_system: int, values: dict[int, int]) -> Any:
    """RC_CHANNELS_OVERRIDE setting `values` (channel -> raw value), ignoring other channels."""
    raw = [values.get(ch, _ignore(ch)) for ch in range(1, 19)]
    return mavlink.MAVLink_rc_channels_override_message(target_system, 1, *raw)


class OutputEncoder:
    """Builds the setpoint, neutral and release messages of one output configuration."""

    def __init__(self, cfg: OutputConfig, thruster_max_n: float) -> None:
        self.cfg = cfg
        self.map = cfg.thrusters
        self.thruster_max_n = thruster_max_n

    def channels(self) -> tuple[int, int]:
        """The two RC channels (or actuator indices) this mode drives."""
        c = self.cfg
        if c.mode == "rc_skid":
            return c.throttle_channel, c.steering_channel
        if c.mode == "rc_passthrough":
            return c.left_channel, c.right_channel
        return c.left_actuator, c.right_actuator

    def normalised(self, t_left_n: float, t_right_n: float) -> tuple[float, float]:
        """Per-thruster thrust (N) -> normalised setpoints in [-1, 1]."""
        to_setpoint, t_max = self.map.normalised_from_thrust, self.thruster_max_n
        return to_setpoint(t_left_n, t_max), to_setpoint(t_right_n, t_max)

    def setpoint(self, target_system: int, left: float, right: float) -> Any:
        """The message commanding normalised setpoints (left, right)."""
        a, b = self.channels()
        pwm = self.map.pwm_from_normalised
        if self.cfg.mode == "rc_skid":
            throttle, steering = skid_unmix(left, right)
            return rc_override(target_system, {a: pwm(throttle), b: pwm(steering)})
        if self.cfg.mode == "rc_passthrough":
            return rc_override(target_system, {a: pwm(left), b: pwm(right)})
        params = [math.nan] * 6
        params[a - 1], params[b - 1] = left, right
        return mavlink.MAVLink_command_long_message(
            target_system, 1, mavlink.MAV_CMD_DO_SET_ACTUATOR, 0, *params, 0.0
        )

    def neutral(self, target_system: int) -> Any:
        """The message commanding zero thrust."""
        return self.setpoint(target_system, 0.0, 0.0)

    def release(self, target_system: int) -> Any:
        """The message handing the outputs back: RC channels released, actuators at zero.

        DO_SET_ACTUATOR values persist in the autopilot, so the actuator mode "releases" by
        commanding zero thrust.
        """
        if self.cfg.mode == "actuator":
            return self.neutral(target_system)
        return rc_override(target_system, {ch: _release(ch) for ch in self.channels()})
