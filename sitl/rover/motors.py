"""Skid-steering outputs of ArduPilot Rover, ported: MANUAL's mode step, AP_MotorsUGV, SRV_Channel.

The path from MANUAL's pilot steering/throttle to the ThrottleLeft (73) / ThrottleRight (74)
PWMs of a skid-steer boat, as Rover 4.5 computes it:

- `manual_update`: `Mode::get_pilot_desired_steering_and_throttle` (`Rover/mode.cpp`: the
  skid-steer pre-scaling and the slew-reversal check) and `ModeManual::update`
  (`Rover/mode_manual.cpp`: MANUAL_STR_EXPO), giving what MANUAL passes to
  `set_steering` / `set_throttle`.
- `SkidMotors.output`: `AP_MotorsUGV::output` (`libraries/AR_Motors/AP_MotorsUGV.cpp`) for a
  frame whose only outputs are ThrottleLeft/Right: `set_throttle`'s MOT_THR_MAX clamp,
  `slew_limit_throttle` (MOT_SLEWRATE), `output_skid_steering` (MOT_THST_ASYM,
  MOT_STR_THR_MIX), `output_throttle` / `get_scaled_throttle` (MOT_THR_MIN, MOT_THST_EXPO).
  It returns the values handed to `SRV_Channels::set_output_scaled`, -1000..1000.
- `ServoChannel.pwm_from_angle`: `SRV_Channel::pwm_from_angle` (`libraries/SRV_Channel/
  SRV_Channel.cpp`) with SERVOn_MIN/TRIM/MAX/REVERSED; the skid outputs are angle-type with
  range 1000 (`AP_MotorsUGV::setup_servo_output`: `set_angle(k_throttleLeft, 1000)`).
- `pre_arm_check`: `AP_MotorsUGV::pre_arm_check`'s messages for a set of SERVOn_FUNCTIONs.

Not ported (defaults leave them inactive): wheel-rate control (WRC_*), brushed-with-relay
outputs (MOT_PWM_TYPE 3), omni frames (FRAME_TYPE), MOT_REV_DELAY and the battery power
limiter (both added after 4.5), and the limit flags used by the speed/steering controllers.
Every floating-point step is rounded to single precision (`f32`) as ArduPilot's `float`
code computes it: 30 % on a motor is 0.29999998 there, and its PWM 1619 µs, not 1620.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from sitl.rover.rc_input import (
    PilotSteerType,
    constrain,
    is_negative,
    is_positive,
    is_zero,
    manual_steering_expo,
)
from usv_companion.mavlink.protocol import f32

#: SERVOn_FUNCTION values (`SRV_Channel.h` Function / `SRV_Channel.cpp` var_info).
GROUND_STEERING = 26
THROTTLE = 70
THROTTLE_LEFT = 73
THROTTLE_RIGHT = 74
MAIN_SAIL = 89
SCRIPT1 = 94
WING_SAIL_ELEVATOR = 128
SAIL_MAST_ROTATION = 137

#: `AP_MotorsUGV::setup_servo_output`: ThrottleLeft/Right are angle outputs of ±1000.
SKID_OUTPUT_RANGE = 1000

_F001 = f32(0.01)  # the 0.01f literal


def _linear_interpolate(
    out_low: float, out_high: float, value: float, in_low: float, in_high: float
) -> float:
    """`linear_interpolate` (`libraries/AP_Math/AP_Math.cpp`), clamped at both ends."""
    if in_low > in_high:
        in_low, in_high = in_high, in_low
        out_low, out_high = out_high, out_low
    if value <= in_low:
        return out_low
    if value >= in_high:
        return out_high
    p = f32(f32(value - in_low) / f32(in_high - in_low))
    return f32(out_low + f32(p * f32(out_high - out_low)))


@dataclass(frozen=True)
class ServoChannel:
    """SERVOn_MIN/TRIM/MAX/REVERSED (`SRV_Channel.cpp` var_info: 1100/1500/1900, 0)."""

    min: int = 1100
    trim: int = 1500
    max: int = 1900
    reversed: bool = False

    @classmethod
    def from_params(cls, params: Mapping[str, float], servo: int) -> ServoChannel:
        """SERVO{servo}_MIN/TRIM/MAX/REVERSED from a parameter table (defaults if absent)."""
        d = cls()
        p = f"SERVO{servo}_"
        return cls(
            min=int(params.get(p + "MIN", d.min)),
            trim=int(params.get(p + "TRIM", d.trim)),
            max=int(params.get(p + "MAX", d.max)),
            reversed=bool(params.get(p + "REVERSED", 0)),
        )

    def pwm_from_angle(self, scaled: float, high_out: int = SKID_OUTPUT_RANGE) -> int:
        """`SRV_Channel::pwm_from_angle`: -high_out..high_out to PWM about SERVOn_TRIM.

        REVERSED negates the value; it is clamped to ±high_out; positive values use
        MAX - TRIM, negative ones TRIM - MIN; the offset truncates (`uint16_t` cast).
        """
        scaled = f32(scaled)
        if self.reversed:
            scaled = -scaled
        scaled = constrain(scaled, -high_out, high_out)
        if scaled > 0:
            return self.trim + int(f32(f32(scaled * (self.max - self.trim)) / high_out))
        return self.trim - int(f32(f32(-scaled * (self.trim - self.min)) / high_out))


@dataclass
class SkidMotors:
    """AP_MotorsUGV's MOT_* parameters (defaults from its var_info) and its throttle state.

    `throttle_prev` is `_throttle_prev`, the slew-limited throttle (-100..100) of the last
    `output` call; it is the only state.
    """

    safe_disarm: int = 0  # MOT_SAFE_DISARM: 1 = no PWM (0 µs) while disarmed, 0 = SERVOn_TRIM
    thr_min: int = 0  # MOT_THR_MIN, %
    thr_max: int = 100  # MOT_THR_MAX, %
    slewrate: int = 100  # MOT_SLEWRATE, %/s of throttle (-100..100 units); 0 = no limit
    thst_expo: float = 0.0  # MOT_THST_EXPO, -1..1, 0 = linear
    str_thr_mix: float = 0.5  # MOT_STR_THR_MIX, 0..1, higher prioritises steering
    thst_asym: float = 1.0  # MOT_THST_ASYM, forward/reverse thrust ratio, >= 1
    throttle_prev: float = 0.0

    @classmethod
    def from_params(cls, params: Mapping[str, float]) -> SkidMotors:
        """The MOT_* values of a parameter table (defaults for the absent ones)."""
        d = cls()
        return cls(
            safe_disarm=int(params.get("MOT_SAFE_DISARM", d.safe_disarm)),
            thr_min=int(params.get("MOT_THR_MIN", d.thr_min)),
            thr_max=int(params.get("MOT_THR_MAX", d.thr_max)),
            slewrate=int(params.get("MOT_SLEWRATE", d.slewrate)),
            thst_expo=float(params.get("MOT_THST_EXPO", d.thst_expo)),
            str_thr_mix=float(params.get("MOT_STR_THR_MIX", d.str_thr_mix)),
            thst_asym=float(params.get("MOT_THST_ASYM", d.thst_asym)),
        )

    def _limits(self) -> tuple[int, int]:
        """`AP_MotorsUGV::sanity_check_parameters`: THR_MAX in 5..100, THR_MIN 0..min(20, max)."""
        thr_max = int(constrain(self.thr_max, 5, 100))
        thr_min = int(constrain(self.thr_min, 0, min(20, thr_max)))
        return thr_min, thr_max

    def slew_limited_throttle(self, throttle: float, dt: float) -> float:
        """`AP_MotorsUGV::get_slew_limited_throttle`: within ±MOT_SLEWRATE·dt of throttle_prev."""
        if self.slewrate <= 0:
            return throttle
        step = f32(float(self.slewrate) * f32(dt))
        lo = f32(self.throttle_prev - step)
        hi = f32(self.throttle_prev + step)
        return constrain(throttle, lo, hi)

    def scaled_throttle(self, throttle: float) -> float:
        """`AP_MotorsUGV::get_scaled_throttle`: MOT_THR_MIN offset, then MOT_THST_EXPO curve."""
        throttle = f32(throttle)
        if is_zero(throttle):
            return throttle
        thr_min, _ = self._limits()
        if thr_min > 0:
            offset = -thr_min if is_negative(throttle) else thr_min
            throttle = f32(offset + f32(throttle * f32(f32(100.0 - thr_min) * _F001)))
        e = f32(self.thst_expo)
        if is_zero(e) or e > 1.0 or e < -1.0:
            return throttle
        sign = -1.0 if throttle < 0.0 else 1.0
        pct = f32(constrain(throttle, -100.0, 100.0) * _F001)
        one_minus = f32(1.0 - e)
        radicand = f32(f32(one_minus * one_minus) + f32(f32(4.0 * e) * abs(pct)))
        root = f32(math.sqrt(radicand)) if radicand >= 0.0 else 0.0  # safe_sqrt
        return f32(f32(f32(100.0 * sign) * f32(f32(e - 1.0) + root)) / f32(2.0 * e))

    def mix(self, steering: float, throttle: float) -> tuple[float, float]:
        """`AP_MotorsUGV::output_skid_steering`'s armed mixer: (left, right) motor, -1..1.

        steering is -4500..4500, throttle -100..100. With MOT_THST_ASYM = a, reverse runs to
        -1/a before the asymmetry correction multiplies negative motor outputs by a.
        """
        steering = constrain(f32(steering), -4500.0, 4500.0)
        s = f32(steering / 4500.0)
        t = f32(f32(throttle) * _F001)
        asym = f32(max(f32(self.thst_asym), 1.0))
        lower = f32(-1.0 / asym)  # double arithmetic stored to float, as in the C++
        best = f32((1.0 + lower) * 0.5)  # throttle at which the most steering is available
        steering_range = f32(max(t, 0.0) - lower) if t < best else f32(1.0 - best)
        s = constrain(s, -steering_range, steering_range)
        t = constrain(t, lower, 1.0)
        max_output = f32(t + abs(s))
        min_output = f32(t - abs(s))
        saturation = max(max_output, f32(min_output / lower))
        if saturation > 1.0:
            mix = constrain(f32(self.str_thr_mix), 0.0, 1.0)
            fair = f32(1.0 / saturation)
            if mix >= 0.5:  # prioritise steering
                s = f32(s * _linear_interpolate(fair, 1.0, mix, 0.5, 1.0))
                t = f32(1.0 - abs(s)) if t >= best else f32(abs(s) + lower)
            else:  # prioritise throttle
                t = f32(t * _linear_interpolate(fair, 1.0, f32(0.5 - mix), 0.0, 0.5))
                sign = 1.0 if is_positive(s) else -1.0
                s = (f32(1.0 - t) if t >= best else f32(t - lower)) * sign
        left = f32(t + s)
        right = f32(t - s)
        if is_negative(right):
            right = f32(right * asym)
        if is_negative(left):
            left = f32(left * asym)
        return left, right

    def output(
        self, steering: float, throttle: float, dt: float, armed: bool
    ) -> tuple[float, float]:
        """One `set_steering` / `set_throttle` / `AP_MotorsUGV::output` cycle.

        Returns the ThrottleLeft and ThrottleRight values of `set_output_scaled`
        (-1000..1000); (0, 0) while disarmed, when the outputs sit at their disarmed limit
        instead (see `output_pwm`). Updates `throttle_prev`.
        """
        _, thr_max = self._limits()
        # set_throttle ignores the request while disarmed and output() zeroes _throttle
        t = constrain(f32(throttle), -thr_max, thr_max) if armed else 0.0
        t = self.slew_limited_throttle(t, dt)  # slew_limit_throttle
        self.throttle_prev = t
        if not armed:
            return 0.0, 0.0
        left, right = self.mix(steering, t)
        # output_throttle: get_scaled_throttle, then set_output_scaled(throttle * 10)
        out_left = f32(self.scaled_throttle(f32(100.0 * left)) * 10.0)
        out_right = f32(self.scaled_throttle(f32(100.0 * right)) * 10.0)
        return out_left, out_right

    def output_pwm(
        self,
        steering: float,
        throttle: float,
        dt: float,
        armed: bool,
        left: ServoChannel | None = None,
        right: ServoChannel | None = None,
    ) -> tuple[int, int]:
        """`output` then `SRV_Channel::calc_pwm`: the ThrottleLeft and ThrottleRight PWMs.

        Disarmed, `output_skid_steering` sets `SRV_Channel::Limit::TRIM` (SERVOn_TRIM) or,
        with MOT_SAFE_DISARM = 1, `Limit::ZERO_PWM` (0: no pulses).
        """
        left = ServoChannel() if left is None else left
        right = ServoChannel() if right is None else right
        out_l, out_r = self.output(steering, throttle, dt, armed)
        if not armed:
            return (0, 0) if self.safe_disarm else (left.trim, right.trim)
        return left.pwm_from_angle(out_l), right.pwm_from_angle(out_r)


def manual_update(
    motors: SkidMotors,
    steering: float,
    throttle: float,
    dt: float,
    *,
    steer_type: int = PilotSteerType.DEFAULT,
    steering_expo: float = 0.0,
    firmware: str = "4.5",
) -> tuple[float, float]:
    """MANUAL's (steering, throttle) for `set_steering` / `set_throttle`, from `pilot_input`.

    `Mode::get_pilot_desired_steering_and_throttle`: a skid-steer vehicle scales both down
    by |steering/4500| + |throttle/100| when that exceeds 1; the throttle is slew limited
    against `motors.throttle_prev` (nothing is stored), and with PILOT_STEER_TYPE 0 or 2
    the steering flips back when the limited throttle has not yet crossed zero with the
    stick. `ModeManual::update` then applies MANUAL_STR_EXPO (`steering_expo`).
    The throttle is normalised as `throttle / 100.0f` in 4.5 and `throttle * 0.01f` in 4.7
    (master): the two differ in the last bit of the saturation sum, and so by 1 us at some
    saturated outputs (1250/1800 us with the default dead zone: 1899 in 4.5, 1900 on the
    4.7 firmware).
    """
    steering, throttle = f32(steering), f32(throttle)
    s_norm = constrain(f32(steering / 4500.0), -1.0, 1.0)
    t_norm = f32(throttle / 100.0) if firmware == "4.5" else f32(throttle * _F001)
    t_norm = constrain(t_norm, -1.0, 1.0)
    saturation = f32(abs(s_norm) + abs(t_norm))
    if saturation > 1.0:
        steering = f32(steering / saturation)
        throttle = f32(throttle / saturation)
    limited = motors.slew_limited_throttle(throttle, dt)
    if is_negative(throttle) != is_negative(limited) and steer_type in (
        PilotSteerType.DEFAULT,
        PilotSteerType.DIR_REVERSED_WHEN_REVERSING,
    ):
        steering = -steering
    return manual_steering_expo(steering, steering_expo), limited


def pre_arm_check(output_functions: Iterable[int]) -> str | None:
    """`AP_MotorsUGV::pre_arm_check`: the text it sends for SERVOn_FUNCTION values, or None.

    Omni frames (FRAME_TYPE) and the relay check of MOT_PWM_TYPE 3 are not modelled.
    """
    assigned = set(output_functions)
    throttle = THROTTLE in assigned
    left = THROTTLE_LEFT in assigned
    right = THROTTLE_RIGHT in assigned
    steering = GROUND_STEERING in assigned
    sail = bool(assigned & {MAIN_SAIL, WING_SAIL_ELEVATOR, SAIL_MAST_ROTATION})
    if not (left or right or throttle or steering or SCRIPT1 in assigned or sail):
        return "PreArm: no motor, sail or scripting outputs defined"
    if left != right:
        return "PreArm: check skid steering config"
    if (sail or throttle) != steering:
        return "PreArm: check steering and throttle config"
    return None
