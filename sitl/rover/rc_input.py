"""RC input of ArduPilot Rover, ported: RCn_* channel scaling and MANUAL's pilot input.

What a PWM on the steering and throttle channels becomes before it reaches the motors
library, as Rover 4.5 computes it:

- `RcChannel`: the RCn_MIN/TRIM/MAX/DZ/REVERSED parameters and the conversions of
  `libraries/RC_Channel/RC_Channel.cpp` (`pwm_to_angle_dz_trim`, `pwm_to_range_dz`,
  `norm_input`, `norm_input_dz`), integer arithmetic included.
- `steering_control_in` / `throttle_control_in`: the channels as `Rover::set_control_channels`
  (`Rover/radio.cpp`) configures them, steering an angle of ±4500, throttle an angle of ±100.
- `pilot_input`: `Mode::get_pilot_input` (`Rover/mode.cpp`) for every PILOT_STEER_TYPE.
- `input_expo` / `manual_steering_expo`: MANUAL_STR_EXPO as `ModeManual::update`
  (`Rover/mode_manual.cpp`) applies it through `input_expo` (`libraries/AP_Math/control.cpp`).

ArduPilot's `float` arithmetic is single precision; `f32` rounds each result to it, so the
floating-point values here are the ones the autopilot computes, to the bit. Pure functions
of explicit arguments; nothing here reads a clock or does I/O.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

from usv_companion.mavlink.protocol import f32

#: `Rover/defines.h` SERVO_MAX: the steering channel's angle range (`set_angle(SERVO_MAX)`).
STEERING_ANGLE = 4500
#: `Rover/radio.cpp` `set_control_channels`: `channel_throttle->set_angle(100)`.
THROTTLE_ANGLE = 100
#: `Rover/radio.cpp` `init_rc_in`: `set_default_dead_zone(30)` on steering, throttle, lateral,
#: roll and pitch; RCn_DZ itself defaults to 0 (`RC_Channel.cpp` var_info).
ROVER_DEFAULT_DZ = 30
#: `libraries/AP_Math/AP_Math.h` is_positive/is_negative/is_zero threshold (FLT_EPSILON).
FLT_EPSILON = 1.1920928955078125e-07


class PilotSteerType(IntEnum):
    """PILOT_STEER_TYPE (`Rover/defines.h` `pilot_steer_type_t`, `Rover/Parameters.cpp`)."""

    DEFAULT = 0  # steering direction reversed when throttle < 0 (same code path as 2)
    TWO_PADDLES = 1  # steering channel = left paddle, throttle channel = right paddle
    DIR_REVERSED_WHEN_REVERSING = 2
    DIR_UNCHANGED_WHEN_REVERSING = 3


def _cdiv(a: int, b: int) -> int:
    """C integer division: the quotient truncated toward zero."""
    q = abs(a) // abs(b)
    return q if (a >= 0) == (b >= 0) else -q


def constrain(x: float, lo: float, hi: float) -> float:
    """`AP_Math` constrain_float: x clamped to [lo, hi]."""
    return lo if x < lo else hi if x > hi else x


def is_negative(x: float) -> bool:
    """`AP_Math` is_negative: x <= -FLT_EPSILON."""
    return x <= -FLT_EPSILON


def is_positive(x: float) -> bool:
    """`AP_Math` is_positive: x >= FLT_EPSILON."""
    return x >= FLT_EPSILON


def is_zero(x: float) -> bool:
    """`AP_Math` is_zero: |x| < FLT_EPSILON."""
    return abs(x) < FLT_EPSILON


@dataclass(frozen=True)
class RcChannel:
    """One RC input channel's RCn_MIN/TRIM/MAX/DZ/REVERSED (`RC_Channel.cpp` var_info).

    The defaults are the library's (1100/1500/1900, DZ 0, not reversed); Rover raises the
    default DZ of its steering and throttle channels to 30 (`RcChannel.rover_default()`).
    """

    min: int = 1100
    trim: int = 1500
    max: int = 1900
    dz: int = 0
    reversed: bool = False

    @classmethod
    def rover_default(cls) -> RcChannel:
        """RC1/RC3 with Rover's defaults: DZ 30 from `Rover::init_rc_in`."""
        return cls(dz=ROVER_DEFAULT_DZ)

    def angle(self, pwm: int, high_in: int, dead_zone: int | None = None) -> int:
        """`RC_Channel::pwm_to_angle_dz_trim(dz, trim)`: control_in of an ANGLE channel.

        PWM is clamped to [MIN, MAX]; outside trim ± DZ it scales linearly to ±high_in on
        each side of trim; int16/int32 arithmetic, so the quotient truncates toward zero.
        """
        dz = self.dz if dead_zone is None else dead_zone
        trim_high = self.trim + dz
        trim_low = self.trim - dz
        reverse_mul = -1 if self.reversed else 1
        r_in = int(constrain(int(pwm), self.min, self.max))
        if r_in > trim_high and self.max != trim_high:
            return _cdiv(reverse_mul * high_in * (r_in - trim_high), self.max - trim_high)
        if r_in < trim_low and trim_low != self.min:
            return _cdiv(reverse_mul * high_in * (r_in - trim_low), trim_low - self.min)
        return 0

    def range(self, pwm: int, high_in: int, dead_zone: int | None = None) -> int:
        """`RC_Channel::pwm_to_range_dz(dz)`: control_in of a RANGE channel (0..high_in)."""
        dz = self.dz if dead_zone is None else dead_zone
        r_in = int(constrain(int(pwm), self.min, self.max))
        if self.reversed:
            r_in = self.max - (r_in - self.min)
        trim_low = self.min + dz
        if r_in > trim_low:
            return _cdiv(high_in * (r_in - trim_low), self.max - trim_low)
        return 0

    def norm_input(self, pwm: int) -> float:
        """`RC_Channel::norm_input`: -1..1 about trim, ignoring the dead zone."""
        reverse_mul = -1.0 if self.reversed else 1.0
        if pwm < self.trim:
            if self.min >= self.trim:
                return 0.0
            ret = f32(reverse_mul * (pwm - self.trim) / (self.trim - self.min))
        else:
            if self.max <= self.trim:
                return 0.0
            ret = f32(reverse_mul * (pwm - self.trim) / (self.max - self.trim))
        return constrain(ret, -1.0, 1.0)

    def norm_input_dz(self, pwm: int) -> float:
        """`RC_Channel::norm_input_dz`: -1..1 about trim, zero within trim ± DZ."""
        dz_min = self.trim - self.dz
        dz_max = self.trim + self.dz
        reverse_mul = -1.0 if self.reversed else 1.0
        if pwm < dz_min and dz_min > self.min:
            ret = f32(reverse_mul * (pwm - dz_min) / (dz_min - self.min))
        elif pwm > dz_max and self.max > dz_max:
            ret = f32(reverse_mul * (pwm - dz_max) / (self.max - dz_max))
        else:
            ret = 0.0
        return constrain(ret, -1.0, 1.0)

    def in_trim_dz(self, pwm: int) -> bool:
        """`RC_Channel::in_trim_dz`: PWM within trim ± DZ (inclusive)."""
        return self.trim - self.dz <= pwm <= self.trim + self.dz


def steering_control_in(channel: RcChannel, pwm: int) -> int:
    """Steering control_in (-4500..4500): `channel_steer->set_angle(SERVO_MAX)`."""
    return channel.angle(pwm, STEERING_ANGLE)


def throttle_control_in(channel: RcChannel, pwm: int) -> int:
    """Throttle control_in (-100..100): `channel_throttle->set_angle(100)`."""
    return channel.angle(pwm, THROTTLE_ANGLE)


def pilot_input(
    steering_pwm: int,
    throttle_pwm: int,
    steer_type: int = PilotSteerType.DEFAULT,
    steering: RcChannel | None = None,
    throttle: RcChannel | None = None,
    *,
    throttle_failsafe: bool = False,
) -> tuple[float, float]:
    """`Mode::get_pilot_input` (`Rover/mode.cpp`): (steering -4500..4500, throttle -100..100).

    steering_pwm is the RCMAP_ROLL channel (RC1 by default), throttle_pwm the
    RCMAP_THROTTLE one (RC3). Channels default to `RcChannel.rover_default()`. A throttle
    failsafe gives (0, 0). Types 0, 2 and any unknown value reverse steering when the
    throttle control_in is negative; 3 leaves it; 1 reads the channels as two paddles.
    """
    steering = RcChannel.rover_default() if steering is None else steering
    throttle = RcChannel.rover_default() if throttle is None else throttle
    if throttle_failsafe:
        return 0.0, 0.0
    if steer_type == PilotSteerType.TWO_PADDLES:
        left = steering.norm_input_dz(steering_pwm)
        right = throttle.norm_input_dz(throttle_pwm)
        steering_out = f32(f32(f32(left - right) * 0.5) * 4500.0)
        return steering_out, f32(f32(0.5 * f32(left + right)) * 100.0)
    throttle_out = float(throttle_control_in(throttle, throttle_pwm))
    steering_out = float(steering_control_in(steering, steering_pwm))
    if steer_type == PilotSteerType.DIR_UNCHANGED_WHEN_REVERSING:
        return steering_out, throttle_out
    steering_dir = -1.0 if is_negative(throttle_out) else 1.0
    return steering_dir * steering_out, throttle_out


def input_expo(value: float, expo: float) -> float:
    """`input_expo` (`libraries/AP_Math/control.cpp`) on a -1..1 input.

    The input is clamped to ±1; expo >= 0.95 leaves it linear.
    """
    value = constrain(f32(value), -1.0, 1.0)
    expo = f32(expo)
    if expo < 0.95:
        return f32(f32(f32(1.0 - expo) * value) / f32(1.0 - f32(expo * abs(value))))
    return value


def manual_steering_expo(steering: float, expo: float) -> float:
    """`ModeManual::update`: steering = 4500 * input_expo(steering / 4500, MANUAL_STR_EXPO)."""
    return f32(4500.0 * input_expo(f32(steering / 4500.0), expo))
