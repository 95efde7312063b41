"""Rover's MANUAL path from RC PWM to ThrottleLeft/Right PWM (`sitl.rover.rc_input`, `.motors`).

Every expected number is worked out by hand from ArduPilot's source (Rover 4.5:
`RC_Channel.cpp`, `Rover/radio.cpp`, `Rover/mode.cpp`, `Rover/mode_manual.cpp`,
`AR_Motors/AP_MotorsUGV.cpp`, `SRV_Channel/SRV_Channel.cpp`); the arithmetic is in the
comments. Defaults unless a test says otherwise: RCn 1100/1500/1900 with Rover's DZ 30,
SERVOn 1100/1500/1900, MOT_* as in AP_MotorsUGV's var_info.

Two rules recur. RC control_in is int16 arithmetic, so quotients truncate toward zero.
PWM is `trim + uint16_t(scaled * (max - trim) / 1000)` computed in float (single
precision): where the exact offset is an integer the float result can land just below it
and truncate 1 µs short (10 % on a motor: 0.1 is 0.099999994f, the PWM 1539 not 1540).
"""

from __future__ import annotations

import pytest

from sitl.rover.motors import (
    GROUND_STEERING,
    MAIN_SAIL,
    SCRIPT1,
    THROTTLE,
    THROTTLE_LEFT,
    THROTTLE_RIGHT,
    ServoChannel,
    SkidMotors,
    manual_update,
    pre_arm_check,
)
from sitl.rover.rc_input import (
    PilotSteerType,
    RcChannel,
    input_expo,
    manual_steering_expo,
    pilot_input,
    steering_control_in,
    throttle_control_in,
)

RC = RcChannel.rover_default()


def manual_pwm(
    motors: SkidMotors,
    steering_pwm: int,
    throttle_pwm: int,
    dt: float = 0.1,
    *,
    steer_type: int = PilotSteerType.DEFAULT,
    expo: float = 0.0,
    armed: bool = True,
) -> tuple[int, int]:
    """One MANUAL loop: RC1/RC3 PWM -> (SERVO1 ThrottleLeft, SERVO3 ThrottleRight) PWM."""
    steering, throttle = pilot_input(steering_pwm, throttle_pwm, steer_type)
    steering, throttle = manual_update(
        motors, steering, throttle, dt, steer_type=steer_type, steering_expo=expo
    )
    return motors.output_pwm(steering, throttle, dt, armed)


# --- parameters -------------------------------------------------------------------------


def test_defaults_match_the_parameter_tables() -> None:
    # RC_Channel.cpp var_info: MIN 1100, TRIM 1500, MAX 1900, REVERSED 0, DZ 0;
    # Rover::init_rc_in: set_default_dead_zone(30) on steering and throttle.
    assert RcChannel() == RcChannel(1100, 1500, 1900, 0, False)
    assert RcChannel.rover_default().dz == 30
    # SRV_Channel.cpp var_info: SERVOn_MIN 1100, MAX 1900, TRIM 1500, REVERSED 0.
    assert ServoChannel() == ServoChannel(1100, 1500, 1900, False)
    # AP_MotorsUGV.cpp var_info: SAFE_DISARM 0, THR_MIN 0, THR_MAX 100, SLEWRATE 100,
    # THST_EXPO 0, STR_THR_MIX 0.5, THST_ASYM 1.0.
    m = SkidMotors()
    assert (m.safe_disarm, m.thr_min, m.thr_max, m.slewrate) == (0, 0, 100, 100)
    assert (m.thst_expo, m.str_thr_mix, m.thst_asym) == (0.0, 0.5, 1.0)


def test_from_params_reads_the_ardupilot_names() -> None:
    params = {"MOT_SLEWRATE": 40, "MOT_THR_MIN": 5, "MOT_THST_ASYM": 1.6, "MOT_STR_THR_MIX": 0.8}
    m = SkidMotors.from_params(params)
    assert (m.slewrate, m.thr_min, m.thst_asym, m.str_thr_mix, m.thr_max) == (
        40,
        5,
        1.6,
        0.8,
        100,
    )
    servo = ServoChannel.from_params({"SERVO3_TRIM": 1490, "SERVO3_REVERSED": 1}, 3)
    assert servo == ServoChannel(1100, 1490, 1900, True)


# --- RC_Channel::pwm_to_angle_dz_trim ----------------------------------------------------


@pytest.mark.parametrize(
    ("pwm", "steering", "throttle"),
    [
        # DZ 30: trim_high 1530, trim_low 1470; MAX - trim_high = trim_low - MIN = 370.
        (1500, 0, 0),
        (1530, 0, 0),  # not > trim_high
        (1531, 12, 0),  # 4500*1/370 = 12.16 -> 12; 100*1/370 = 0.27 -> 0
        (1533, 36, 0),  # 4500*3/370 = 36.5 -> 36; 100*3/370 = 0.81 -> 0
        (1534, 48, 1),  # 4500*4/370 = 48.6 -> 48; 100*4/370 = 1.08 -> 1
        (1470, 0, 0),
        (1469, -12, 0),  # -4500/370 = -12.16 -> -12 (toward zero, not -13)
        (1467, -36, 0),  # -300/370 = -0.81 -> 0
        (1466, -48, -1),  # -400/370 = -1.08 -> -1
        (1700, 2067, 45),  # 4500*170/370 = 2067.57; 100*170/370 = 45.9
        (1715, 2250, 50),  # 4500*185/370 = 2250 exactly
        (1285, -2250, -50),  # 4500*(-185)/370
        (1345, -1520, -33),  # 4500*(-125)/370 = -1520.3; 100*(-125)/370 = -33.8
        (1900, 4500, 100),
        (1100, -4500, -100),
        (2000, 4500, 100),  # clamped to MAX first
        (900, -4500, -100),  # clamped to MIN
    ],
)
def test_control_in_with_rover_dead_zone(pwm: int, steering: int, throttle: int) -> None:
    # Rover::set_control_channels: steering set_angle(4500), throttle set_angle(100).
    assert steering_control_in(RC, pwm) == steering
    assert throttle_control_in(RC, pwm) == throttle


def test_control_in_reversed_and_without_dead_zone() -> None:
    rev = RcChannel(dz=30, reversed=True)
    # reverse_mul * 4500*170 / 370 = -765000/370 = -2067.57 -> -2067
    assert steering_control_in(rev, 1700) == -2067
    assert steering_control_in(rev, 1100) == 4500
    no_dz = RcChannel()
    assert steering_control_in(no_dz, 1501) == 11  # 4500*1/400 = 11.25
    assert steering_control_in(no_dz, 1499) == -11
    assert throttle_control_in(no_dz, 1504) == 1  # 100*4/400


def test_range_and_norm_inputs() -> None:
    ch = RcChannel()
    # pwm_to_range_dz: high_in * (r_in - (MIN + DZ)) / (MAX - (MIN + DZ))
    assert ch.range(1500, 1000) == 500  # 1000*400/800
    assert RcChannel(reversed=True).range(1300, 1000) == 750  # r_in = 1900-(1300-1100) = 1700
    assert RcChannel(dz=30).range(1130, 1000) == 0
    assert RcChannel(dz=30).range(1131, 1000) == 1  # 1000*1/770 = 1.3
    # norm_input: about trim, no dead zone; norm_input_dz: zero within trim ± DZ
    assert ch.norm_input(1700) == 0.5
    assert RcChannel(reversed=True).norm_input(1700) == -0.5
    assert ch.norm_input(2100) == 1.0
    assert RC.norm_input_dz(1715) == 0.5  # (1715-1530)/370
    assert RC.norm_input_dz(1285) == -0.5
    assert RC.norm_input_dz(1530) == 0.0
    assert RC.in_trim_dz(1470) and RC.in_trim_dz(1530) and not RC.in_trim_dz(1531)


# --- Mode::get_pilot_input ---------------------------------------------------------------


def test_pilot_input_steer_types() -> None:
    # stick right (1715 -> 2250) and half astern (1285 -> -50)
    assert pilot_input(1715, 1285, PilotSteerType.DEFAULT) == (-2250.0, -50.0)  # reversed
    assert pilot_input(1715, 1285, PilotSteerType.DIR_REVERSED_WHEN_REVERSING) == (
        -2250.0,
        -50.0,
    )
    assert pilot_input(1715, 1285, PilotSteerType.DIR_UNCHANGED_WHEN_REVERSING) == (
        2250.0,
        -50.0,
    )
    assert pilot_input(1715, 1285, 7) == (-2250.0, -50.0)  # unknown -> default branch
    assert pilot_input(1715, 1715, PilotSteerType.DEFAULT) == (2250.0, 50.0)  # ahead: as is
    assert pilot_input(1715, 1285, throttle_failsafe=True) == (0.0, 0.0)


def test_pilot_input_two_paddles() -> None:
    # left = RC1 norm_input_dz, right = RC3 norm_input_dz;
    # throttle = 0.5*(l+r)*100, steering = (l-r)*0.5*4500
    assert pilot_input(1900, 1100, PilotSteerType.TWO_PADDLES) == (4500.0, 0.0)  # l=1, r=-1
    assert pilot_input(1715, 1715, PilotSteerType.TWO_PADDLES) == (0.0, 50.0)  # 0.5, 0.5
    assert pilot_input(1715, 1500, PilotSteerType.TWO_PADDLES) == (1125.0, 25.0)  # 0.5, 0
    # ahead on the left paddle only ends at the left thruster only: (0.5+0)/2 = 0.25 and
    # (0.5-0)/2*4500 = 1125 -> motors 0.25 + 0.25 = 0.5 (1700) and 0 (1500)
    assert manual_pwm(SkidMotors(slewrate=0), 1715, 1500, steer_type=1) == (1700, 1500)


# --- the MANUAL grid: RC1/RC3 -> SERVO1/SERVO3 --------------------------------------------

# Mode::get_pilot_desired_steering_and_throttle first divides both by |s/4500| + |t/100|
# when that exceeds 1; output_skid_steering then gives left = t + s, right = t - s
# (s = steering/4500, t = throttle/100), PWM = 1500 ± |motor|*400.
GRID = [
    # (RC1, RC3, type 0 result, type 3 result)
    (1500, 1500, (1500, 1500), (1500, 1500)),
    (1500, 1900, (1900, 1900), (1900, 1900)),  # t = 1
    (1500, 1100, (1100, 1100), (1100, 1100)),  # t = -1, s = 0: no reversal to see
    (1900, 1500, (1900, 1100), (1900, 1100)),  # pivot: s = 1 -> +1 / -1
    (1100, 1500, (1100, 1900), (1100, 1900)),  # s = -1
    # s = 4500, t = 100: saturation 2 -> 2250, 50 -> left 1.0, right 0.0
    (1900, 1900, (1900, 1500), (1900, 1500)),
    (1715, 1715, (1900, 1500), (1900, 1500)),  # 2250, 50: saturation exactly 1, no scaling
    # 2250 and -50: type 0 flips steering to -2250 -> left -0.5-0.5 = -1, right 0;
    # type 3 keeps +2250 -> left 0, right -1
    (1715, 1285, (1100, 1500), (1500, 1100)),
    # -2250, 100: saturation 1.5 -> -1500, 66.67 -> left 1/3 -> 1500+int(133.3) = 1633
    (1285, 1900, (1633, 1900), (1633, 1900)),
    # 2067, -33 (saturation 0.789): type 0 s = -0.459333, t = -0.33
    #   left -0.789333 -> 1500-int(315.73) = 1185, right 0.129333 -> 1500+int(51.73) = 1551
    (1700, 1345, (1185, 1551), (1551, 1185)),
]


@pytest.mark.parametrize(("rc1", "rc3", "type0", "type3"), GRID)
def test_manual_grid(rc1: int, rc3: int, type0: tuple, type3: tuple) -> None:
    assert manual_pwm(SkidMotors(slewrate=0), rc1, rc3, steer_type=0) == type0
    assert manual_pwm(SkidMotors(slewrate=0), rc1, rc3, steer_type=3) == type3
    assert manual_pwm(SkidMotors(slewrate=0), rc1, rc3, steer_type=2) == type0


def test_dead_zone_edges_reach_the_outputs() -> None:
    m = SkidMotors(slewrate=0)
    assert manual_pwm(m, 1529, 1500) == (1500, 1500)
    assert manual_pwm(m, 1530, 1500) == (1500, 1500)
    # 1531 -> 12: s = 0.0026667 -> motors ±2.667 scaled -> 400*2.667/1000 = 1.07 -> ±1 µs
    assert manual_pwm(m, 1531, 1500) == (1501, 1499)
    assert manual_pwm(m, 1469, 1500) == (1499, 1501)
    assert manual_pwm(m, 1500, 1533) == (1500, 1500)  # throttle control_in 0
    # 1534 -> 1: 1*0.01f*100 rounds back to 1.0f -> 10 scaled -> 4 µs
    assert manual_pwm(m, 1500, 1534) == (1504, 1504)


# --- MOT_SLEWRATE --------------------------------------------------------------------------


def test_slew_ramp_from_rest_in_float() -> None:
    # MOT_SLEWRATE 100 %/s, dt 0.1: the throttle may move 100*0.1 = 10 a loop from
    # throttle_prev (get_slew_limited_throttle in the mode, slew_limit_throttle in output).
    # 10*k*0.01f is a hair under k/10 for k = 1,2,3,4,6,8 (0.099999994, ...), so those
    # PWMs truncate 1 µs short of 1500 + 40k: 1539, 1579, 1619, 1659, 1739, 1819.
    m = SkidMotors()
    ramp = [manual_pwm(m, 1500, 1900)[0] for _ in range(11)]
    assert ramp == [1539, 1579, 1619, 1659, 1700, 1739, 1780, 1819, 1860, 1900, 1900]
    assert m.throttle_prev == 100.0


def test_slew_reversal_and_steering_direction() -> None:
    # From full ahead (throttle_prev 100) the pilot holds full astern and full right:
    # pilot_input gives (-4500, -100) for type 0, (4500, -100) for type 3; saturation 2
    # halves both. dt 0.5 -> 50 a loop: limited throttle 50, 0, -50.
    # Loops 1-2: the limited throttle is not negative while the stick is, so type 0
    # flips steering back to +2250 - both types turn right ahead.
    #   t 0.5, s 0.5 -> (1.0, 0.0) -> 1900/1500; t 0, s 0.5 -> (0.5, -0.5) -> 1700/1300
    # Loop 3: throttle -0.5; type 0 keeps -2250 -> (-1, 0), type 3 +2250 -> (0, -1).
    for steer_type, last in ((0, (1100, 1500)), (3, (1500, 1100))):
        m = SkidMotors(throttle_prev=100.0)
        got = [manual_pwm(m, 1900, 1100, 0.5, steer_type=steer_type) for _ in range(3)]
        assert got == [(1900, 1500), (1700, 1300), last], steer_type


def test_manual_update_does_not_move_the_slew_state() -> None:
    m = SkidMotors(throttle_prev=20.0)
    assert manual_update(m, 0.0, 100.0, 0.1) == (0.0, 30.0)  # 20 + 100*0.1
    assert m.throttle_prev == 20.0


def test_disarmed_outputs_and_slew_decay() -> None:
    m = SkidMotors(throttle_prev=100.0)
    # set_throttle is ignored and output() zeroes _throttle; the slew still runs: 100 -> 90
    assert manual_pwm(m, 1500, 1900, armed=False) == (1500, 1500)  # Limit::TRIM
    assert m.throttle_prev == 90.0
    trims = (ServoChannel(trim=1490), ServoChannel(trim=1510))
    assert m.output_pwm(0.0, 100.0, 0.1, False, *trims) == (1490, 1510)  # 90 -> 80
    assert SkidMotors(safe_disarm=1).output_pwm(0.0, 50.0, 0.1, False) == (0, 0)  # ZERO_PWM
    # re-armed at 80: one loop reaches 90 -> 0.9 -> 1860
    assert manual_pwm(m, 1500, 1900) == (1860, 1860)


# --- output_skid_steering saturation (MOT_STR_THR_MIX) ------------------------------------


@pytest.mark.parametrize(
    ("mix", "steer50_thr100", "steer80_thr80"),
    [
        # thr 1.0, str 0.5: saturation 1.5, fair 2/3.
        # thr 0.8, str 0.8: saturation 1.6, fair 0.625.
        # 0.5: steering *= fair -> 0.3333, thr = 1 - 0.3333 -> right 0.3333 -> 1633;
        #      0.8*0.625 = 0.5 -> thr 0.5 -> right 0 (-0.00012 scaled in float) -> 1500
        (0.5, (1900, 1633), (1900, 1500)),
        # 0.0: throttle kept (lerp -> 1), steering = 1 - thr: 0 -> 1900/1900;
        #      0.2 -> right 0.6 -> 1740 exact, 599.99994 in float -> 1739
        (0.0, (1900, 1900), (1900, 1739)),
        # 1.0: steering kept, thr = 1 - |s|: 0.5 -> right 0 -> 1500; 0.2 -> -0.6 -> 1260
        (1.0, (1900, 1500), (1900, 1260)),
        # 0.75: steering *= lerp(fair, 1, 0.75, 0.5, 1) = fair + (1-fair)/2:
        #   5/6*0.5 = 0.41667 -> right 1-2*0.41667 = 0.16667 -> 1566;
        #   0.8125*0.8 = 0.65 -> right 0.35-0.65 = -0.3 -> 1380
        (0.75, (1900, 1566), (1900, 1380)),
        # 0.25: throttle *= lerp(fair, 1, 0.25, 0, 0.5) = fair + (1-fair)/2, steering = 1-thr:
        #   thr 0.8333 -> right 0.6667 -> 1766; thr 0.65 -> right 0.3 -> 1620, float 1619
        (0.25, (1900, 1766), (1900, 1619)),
    ],
)
def test_saturation_priority(mix: float, steer50_thr100: tuple, steer80_thr80: tuple) -> None:
    # Straight to AP_MotorsUGV (as GUIDED/AUTO do): steering 2250 / 3600, throttle 100 / 80.
    m = SkidMotors(slewrate=0, str_thr_mix=mix)
    assert m.output_pwm(2250.0, 100.0, 0.1, True) == steer50_thr100
    assert m.output_pwm(3600.0, 80.0, 0.1, True) == steer80_thr80


def test_manual_pre_scaling_leaves_no_symmetric_saturation() -> None:
    # MANUAL has already divided by |s|+|t|, so MOT_STR_THR_MIX changes nothing here.
    for mix in (0.0, 0.5, 1.0):
        assert manual_pwm(SkidMotors(slewrate=0, str_thr_mix=mix), 1900, 1900) == (1900, 1500)


# --- MOT_THST_ASYM --------------------------------------------------------------------------


def test_thrust_asymmetry() -> None:
    # MOT_THST_ASYM 2: lower limit -1/2, best steering throttle (1-0.5)/2 = 0.25; negative
    # motor outputs are multiplied by 2 after mixing.
    m = SkidMotors(slewrate=0, thst_asym=2.0)
    # pivot: t 0 < 0.25 -> steering range 0 + 0.5 -> s 0.5 -> left 0.5 (1700), right -1 (1100)
    assert manual_pwm(m, 1900, 1500) == (1700, 1100)
    assert manual_pwm(m, 1500, 1900) == (1900, 1900)
    # full astern: t clamped to -0.5, then *2 -> -1 -> 1100
    assert manual_pwm(m, 1500, 1100) == (1100, 1100)
    # s 1, t 0.5: range 0.75 -> s 0.75; max 1.25 -> fair 0.8 -> s 0.6, t 0.4;
    # left 1.0, right -0.2*2 = -0.4 -> 1500 - 160 = 1340
    assert m.output_pwm(4500.0, 50.0, 0.1, True) == (1900, 1340)
    # MOT_THST_ASYM below 1 is taken as 1
    assert SkidMotors(slewrate=0, thst_asym=0.5).output_pwm(4500.0, 0.0, 0.1, True) == (1900, 1100)


@pytest.mark.parametrize(
    ("mix", "expected"),
    [
        # steering 3150 (0.7), throttle -30: t -0.3 < 0.25 -> range 0 + 0.5 -> s 0.5;
        # min -0.8 / -0.5 = 1.6 = saturation, fair 0.625.
        # 0.5: s 0.3125, t = 0.3125 - 0.5 = -0.1875 -> left 0.125 (1550), right -0.5*2 (1100)
        (0.5, (1550, 1100)),
        # 1.0: s 0.5, t 0 -> left 0.5 (1700), right -1 (1100)
        (1.0, (1700, 1100)),
        # 0.0: t -0.3 kept, s = -0.3 + 0.5 = 0.2 -> left -0.1*2 = -0.2 -> 1500-80 = 1420
        #      exact; -199.99992 scaled in float -> 79.99997 -> 1421
        (0.0, (1421, 1100)),
    ],
)
def test_asymmetric_astern_saturation(mix: float, expected: tuple) -> None:
    m = SkidMotors(slewrate=0, thst_asym=2.0, str_thr_mix=mix)
    assert m.output_pwm(3150.0, -30.0, 0.1, True) == expected


def test_asymmetry_makes_str_thr_mix_matter_in_manual() -> None:
    # MANUAL, type 3, full right + full astern: (4500, -100) -> halved to (2250, -50);
    # t -0.5 (= lower), s 0.5 (range 0.5); min -1 / -0.5 = 2 -> fair 0.5.
    #   0.5: s 0.25, t -0.25 -> left 0 (1500), right -0.5*2 (1100)
    #   1.0: s 0.5, t 0 -> left 0.5 (1700), right -1 (1100)
    #   0.0: t -0.5, s = -0.5 + 0.5 = 0 -> both -1 (1100)
    for mix, expected in ((0.5, (1500, 1100)), (1.0, (1700, 1100)), (0.0, (1100, 1100))):
        m = SkidMotors(slewrate=0, thst_asym=2.0, str_thr_mix=mix)
        assert manual_pwm(m, 1900, 1100, steer_type=3) == expected, mix


# --- get_scaled_throttle: MOT_THR_MIN, MOT_THST_EXPO; set_throttle: MOT_THR_MAX ----------------


def test_throttle_min() -> None:
    m = SkidMotors(slewrate=0, thr_min=10)
    # ±(10 + |t|*0.9): 50 -> 55 -> 550 scaled -> 220 µs
    assert m.output_pwm(0.0, 50.0, 0.1, True) == (1720, 1720)
    assert m.output_pwm(0.0, -50.0, 0.1, True) == (1280, 1280)
    assert m.output_pwm(0.0, 0.0, 0.1, True) == (1500, 1500)  # is_zero: no offset
    # steering 12 -> motors ±0.26667 -> ±(10 + 0.24) -> ±102.4 scaled -> ±40.96 -> ±40
    assert m.output_pwm(12.0, 0.0, 0.1, True) == (1540, 1460)
    # THR_MIN is constrained to 0..min(20, THR_MAX): 30 acts as 20 -> 20 + 50*0.8 = 60
    # -> 600 exact, 599.99994 in float -> 1739
    assert SkidMotors(slewrate=0, thr_min=30).output_pwm(0.0, 50.0, 0.1, True) == (1739, 1739)


def test_throttle_max_limits_throttle_not_steering() -> None:
    m = SkidMotors(slewrate=0, thr_max=50)
    assert manual_pwm(m, 1500, 1900) == (1700, 1700)  # set_throttle clamps 100 to 50
    assert manual_pwm(m, 1900, 1500) == (1900, 1100)  # a pivot still reaches full
    # THR_MAX is constrained to 5..100: 3 acts as 5 -> 0.05f*100*10 = 49.999996 -> 1519
    assert SkidMotors(slewrate=0, thr_max=3).output_pwm(0.0, 100.0, 0.1, True) == (1519, 1519)


@pytest.mark.parametrize(
    ("expo", "half", "full"),
    [
        # 100*((e-1) + sqrt((1-e)^2 + 4e*0.5)) / (2e):
        # e 0.5: (-0.5 + sqrt(1.25)) / 1 = 0.618034 -> 618.03 scaled -> 247.2 -> 1747
        (0.5, 1747, 1900),
        # e -0.5: (-1.5 + sqrt(1.25)) / -1 = 0.381966 -> 152.8 -> 1652
        (-0.5, 1652, 1900),
        # |e| > 1 is invalid: linear
        (1.5, 1700, 1900),
    ],
)
def test_thrust_expo(expo: float, half: int, full: int) -> None:
    m = SkidMotors(slewrate=0, thst_expo=expo)
    assert m.output_pwm(0.0, 50.0, 0.1, True) == (half, half)
    assert m.output_pwm(0.0, -50.0, 0.1, True) == (3000 - half, 3000 - half)  # symmetric
    assert m.output_pwm(0.0, 100.0, 0.1, True) == (full, full)


# --- MANUAL_STR_EXPO -------------------------------------------------------------------------


def test_manual_steering_expo() -> None:
    # input_expo: (1-e)*x / (1 - e*|x|), x clamped to ±1; e >= 0.95 is linear.
    assert manual_steering_expo(2250.0, 0.5) == pytest.approx(1500.0)  # 0.25/0.75
    assert manual_steering_expo(2250.0, -0.5) == pytest.approx(2700.0)  # 0.75/1.25
    assert manual_steering_expo(4500.0, 0.5) == 4500.0
    assert input_expo(2.0, 0.5) == 1.0
    # 0.95 is 0.949999988f, below the double 0.95 it is compared with: still shaped
    assert input_expo(0.5, 0.95) == pytest.approx(0.025 / 0.525, rel=1e-6)
    assert input_expo(0.5, 0.96) == 0.5
    m = SkidMotors(slewrate=0)
    # 1715 -> 2250 -> 1500 with e 0.5: pivot ±1/3 -> 400/3 = 133.3 -> 1633 / 1367
    assert manual_pwm(m, 1715, 1500, expo=0.5) == (1633, 1367)
    assert manual_pwm(m, 1715, 1500, expo=-0.5) == (1740, 1260)  # ±0.6 -> 240 µs
    assert manual_pwm(m, 1715, 1500) == (1700, 1300)  # e 0: ±0.5


# --- SRV_Channel::pwm_from_angle ---------------------------------------------------------


def test_pwm_from_angle() -> None:
    assert ServoChannel().pwm_from_angle(500.0) == 1700
    assert ServoChannel(reversed=True).pwm_from_angle(500.0) == 1300  # value negated
    # asymmetric trims: positive side uses MAX-TRIM, negative TRIM-MIN
    assert ServoChannel(1100, 1400, 1900).pwm_from_angle(500.0) == 1650  # 1400 + 500*500/1000
    assert ServoChannel(1100, 1400, 1900).pwm_from_angle(-500.0) == 1250  # 1400 - 500*300/1000
    assert ServoChannel(1000, 1500, 2000).pwm_from_angle(-500.0) == 1250
    assert ServoChannel().pwm_from_angle(1500.0) == 1900  # clamped to ±1000
    assert ServoChannel().pwm_from_angle(-1500.0) == 1100
    assert ServoChannel().pwm_from_angle(999.9) == 1899  # 399.96 truncated
    # a reversed SERVO3 swaps the starboard thruster's sense
    m = SkidMotors(slewrate=0)
    assert m.output_pwm(4500.0, 0.0, 0.1, True, right=ServoChannel(reversed=True)) == (
        1900,
        1900,
    )


# --- AP_MotorsUGV::pre_arm_check -------------------------------------------------------------


@pytest.mark.parametrize(
    ("functions", "message"),
    [
        ((), "PreArm: no motor, sail or scripting outputs defined"),
        ((51, 53), "PreArm: no motor, sail or scripting outputs defined"),  # RCIN1, RCIN3
        ((95,), "PreArm: no motor, sail or scripting outputs defined"),  # only Script1 counts
        ((THROTTLE_LEFT, THROTTLE_RIGHT), None),
        ((THROTTLE_LEFT,), "PreArm: check skid steering config"),
        ((THROTTLE_RIGHT, GROUND_STEERING), "PreArm: check skid steering config"),
        ((THROTTLE,), "PreArm: check steering and throttle config"),
        ((GROUND_STEERING,), "PreArm: check steering and throttle config"),
        ((THROTTLE, GROUND_STEERING), None),
        ((MAIN_SAIL,), "PreArm: check steering and throttle config"),
        ((MAIN_SAIL, GROUND_STEERING), None),
        ((SCRIPT1,), None),
        ((THROTTLE_LEFT, THROTTLE_RIGHT, THROTTLE), "PreArm: check steering and throttle config"),
    ],
)
def test_pre_arm_check(functions: tuple[int, ...], message: str | None) -> None:
    assert pre_arm_check(functions) == message
