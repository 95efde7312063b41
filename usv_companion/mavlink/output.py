"""Thrust setpoints -> the MAVLink messages of the output path, and their neutral / release.

`rc_skid`, the one output path that stock ArduPilot Rover makes safe: RC_CHANNELS_OVERRIDE of
each thruster's setpoint as PWM into MANUAL's skid steering with two paddles
(PILOT_STEER_TYPE 1, `config/ardupilot/rc_skid.param`: docs/ARDUPILOT.md): the port paddle on
RCMAP_ROLL's channel, the starboard one on RCMAP_THROTTLE's. Rover reads paddles as floats
(`RC_Channel::norm_input_dz`) and its mixer gives each thruster its own paddle back, so the
resolution is one microsecond of PWM; as throttle and steering, Rover would quantise the
throttle to whole percent and reverse the steering astern. Refused at
load, with the reason: `rc_passthrough` (RCIN outputs fail Rover's motors pre-arm check, and
pass the RC input through disarmed and in every failsafe) and `actuator` (Rover has no
MAV_CMD_DO_SET_ACTUATOR handler).

Releasing RC channels follows the RC_CHANNELS_OVERRIDE definition as ArduPilot applies it
(GCS_Common.cpp `handle_rc_channels_override`): 0 releases channels 1-8 and UINT16_MAX - 1
releases channels 9-16; UINT16_MAX (1-8) and 0 (9-16) leave a channel alone. ArduPilot never
applies channels 17 and 18 (NUM_RC_CHANNELS 16), so the configuration allows channels 1-16
only and the encoder always sends 17 and 18 as "ignore" (0).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from usv_companion.control.allocation import ThrusterMap
from usv_companion.schema import ConfigError, spec

UINT16_MAX = 65535
#: Output modes stock Rover cannot make safe, and why (see the module docstring).
UNSAFE_MODES = {
    "rc_passthrough": "rc_passthrough cannot be made safe on stock ArduPilot Rover (RCIN "
    "outputs fail the motors pre-arm check and pass through disarmed and in failsafe); "
    "use rc_skid",
    "actuator": "actuator cannot be made safe on stock ArduPilot Rover (Rover has no "
    "MAV_CMD_DO_SET_ACTUATOR handler: the ACK is UNSUPPORTED); use rc_skid",
}
#: The highest RC channel ArduPilot applies from RC_CHANNELS_OVERRIDE.
MAX_RC_CHANNEL = 16


@dataclass(frozen=True)
class OutputConfig:
    """How thrust reaches the autopilot (the service sends it, the SITL applies it)."""

    mode: Literal["rc_skid", "rc_passthrough", "actuator"] = spec(
        "rc_skid",
        doc="`rc_skid`: RC_CHANNELS_OVERRIDE throttle/steering into Rover's skid mixer in "
        "MANUAL; `rc_passthrough` and `actuator` cannot be made safe on stock Rover and are "
        "refused with the reason",
    )
    port_channel: int = spec(
        1, doc="RC channel of the port thruster's paddle (Rover's RCMAP_ROLL)", ge=1, le=16
    )
    starboard_channel: int = spec(
        3, doc="RC channel of the starboard thruster's paddle (RCMAP_THROTTLE)", ge=1, le=16
    )
    thrusters: ThrusterMap = spec(
        ThrusterMap(), doc="setpoint <-> PWM map and deadband of each thruster"
    )
    rc_receiver: bool = spec(
        True,
        doc="whether the autopilot has an RC receiver (the pilot's transmitter); false: the "
        "service sends neutral overrides while idle once the preflight has passed, so Rover, "
        "which refuses to arm in its radio failsafe, arms; they stop with the service and "
        "Rover's radio failsafe holds the boat",
    )

    def check(self) -> None:
        if self.mode in UNSAFE_MODES:
            raise ConfigError("mode", UNSAFE_MODES[self.mode])
        if self.port_channel == self.starboard_channel:
            raise ConfigError("starboard_channel", "is the same as port_channel")


def _ignore(ch: int) -> int:
    return UINT16_MAX if ch <= 8 else 0


#: RC_CHANNELS_OVERRIDE's 18 channels, each left alone.
IGNORED = tuple(_ignore(ch) for ch in range(1, 19))


def _release(ch: int) -> int:
    return 0 if ch <= 8 else UINT16_MAX - 1


def rc_override(target_system: int, values: dict[int, int]) -> Any:
    """RC_CHANNELS_OVERRIDE setting `values` (channel -> raw value), ignoring other channels.

    Channels 17 and 18 are always "ignore": ArduPilot does not apply them.
    """
    raw = list(IGNORED)
    for ch, value in values.items():
        if not 1 <= ch <= MAX_RC_CHANNEL:
            raise ValueError(f"RC override channels are 1..{MAX_RC_CHANNEL}: {sorted(values)}")
        raw[ch - 1] = value
    return mavlink.MAVLink_rc_channels_override_message(target_system, 1, *raw)


class OutputEncoder:
    """Builds the setpoint, neutral and release messages of one output configuration."""

    def __init__(self, cfg: OutputConfig, thruster_max_n: float) -> None:
        self.cfg = cfg
        self.map = cfg.thrusters
        self.thruster_max_n = thruster_max_n
        if not all(1 <= ch <= MAX_RC_CHANNEL for ch in self.channels()):
            raise ValueError(f"RC channels {self.channels()} not in 1..{MAX_RC_CHANNEL}")

    def channels(self) -> tuple[int, int]:
        """The two RC channels driven: port, starboard."""
        return self.cfg.port_channel, self.cfg.starboard_channel

    def normalised(self, t_left_n: float, t_right_n: float) -> tuple[float, float]:
        """Per-thruster thrust (N) -> normalised setpoints in [-1, 1]."""
        to_setpoint, t_max = self.map.normalised_from_thrust, self.thruster_max_n
        return to_setpoint(t_left_n, t_max), to_setpoint(t_right_n, t_max)

    def setpoint(self, target_system: int, left: float, right: float) -> Any:
        """The message commanding normalised setpoints (left, right)."""
        port, starboard = self.channels()
        pwm = self.map.pwm_from_normalised
        return rc_override(target_system, {port: pwm(left), starboard: pwm(right)})

    def neutral(self, target_system: int) -> Any:
        """The message commanding zero thrust."""
        return self.setpoint(target_system, 0.0, 0.0)

    def release(self, target_system: int) -> Any:
        """The message handing the outputs back: the RC channels released."""
        return rc_override(target_system, {ch: _release(ch) for ch in self.channels()})
