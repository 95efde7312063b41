"""What the autopilot trusts of its own navigation: EKF_STATUS_REPORT and GPS_RAW_INT.

Pure: fed the autopilot's EKF_STATUS_REPORT and GPS_RAW_INT with the time, `problem(now)`
says why its position must not be driven on ('' when it may). The session does not engage
while there is one, and goes neutral (latched) when one comes up while driving.

How ArduPilot fills EKF_STATUS_REPORT (libraries/AP_NavEKF3/AP_NavEKF3_Outputs.cpp,
`NavEKF3_core::send_status_report`): `flags` are the filter status bits
(`NavEKF3_core::updateFilterStatus`, AP_NavEKF3_Control.cpp), EKF_UNINITIALIZED while the
filter is not initialised; the variances are the square roots of the innovation test
ratios (`getVariances`), compass_variance the largest of the three axes. Seen on Rover
4.7's SITL from boot: 0x0400 (uninitialised), 0x0000, then 0x00a7 (attitude, horizontal
and vertical velocity, vertical position, constant position mode) until EKF3 uses GPS
("EKF3 IMU0 is using GPS"), then 0x033f (relative and absolute horizontal position, and
their predicted flags; no constant position mode).

Required: a report at all, and one not older than `STALE_S`; attitude, horizontal velocity
and absolute horizontal position (EKF_ATTITUDE, EKF_VELOCITY_HORIZ, EKF_POS_HORIZ_ABS); no
EKF failsafe as Rover declares one once armed (Rover/ekf_check.cpp): EKF_UNINITIALIZED,
EKF_CONST_POS_MODE (`Rover::ekf_position_ok`), or two of the compass, velocity and
horizontal position variances at or above FS_EKF_THRESH's default 0.8
(`Rover::ekf_over_threshold`; Rover takes the compass vector's length, the message carries
its largest axis). And a GPS_RAW_INT not older than `STALE_S` with fix_type 3D or better.
"""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

#: A report older than this (s) no longer counts (requested at 5 Hz: ten lost in a row).
STALE_S = 2.0
#: Both streams' interval (µs) as the session asks for them (SET_MESSAGE_INTERVAL).
INTERVAL_US = 2e5
#: Rover's FS_EKF_THRESH default (Rover/Parameters.cpp).
VARIANCE_LIMIT = 0.8
#: The flags that must be set, and what is missing without each, in this order.
REQUIRED = (
    (mavlink.EKF_ATTITUDE, "EKF has no attitude"),
    (mavlink.EKF_VELOCITY_HORIZ, "EKF has no horizontal velocity"),
    (mavlink.EKF_POS_HORIZ_ABS, "EKF has no absolute position"),
)
#: GPS_RAW_INT fix types below 3D, as the waiting reason names them.
FIX_NAMES = {
    mavlink.GPS_FIX_TYPE_NO_GPS: "no GPS",
    mavlink.GPS_FIX_TYPE_NO_FIX: "GPS has no fix",
    mavlink.GPS_FIX_TYPE_2D_FIX: "GPS fix 2D",
}


def _g(v: float) -> str:
    return f"{v:.3g}"


def ekf_problem(msg: Any) -> str:
    """What an EKF_STATUS_REPORT says is wrong ('' if nothing): see the module docstring."""
    flags = int(msg.flags)
    if flags & mavlink.EKF_UNINITIALIZED:
        return "EKF failsafe: not initialised"
    for bit, missing in REQUIRED:
        if not flags & bit:
            return missing
    if flags & mavlink.EKF_CONST_POS_MODE:
        return "EKF failsafe: constant position mode"
    variances = (
        ("compass", msg.compass_variance),
        ("velocity", msg.velocity_variance),
        ("position", msg.pos_horiz_variance),
    )
    over = [f"{name} {_g(v)}" for name, v in variances if not v < VARIANCE_LIMIT]  # NaN: over
    if len(over) >= 2:
        return f"EKF failsafe: variance {', '.join(over)} beyond {_g(VARIANCE_LIMIT)}"
    return ""


def gps_problem(msg: Any) -> str:
    """What a GPS_RAW_INT says is wrong ('' if its fix is 3D or better)."""
    fix = int(msg.fix_type)
    if fix >= mavlink.GPS_FIX_TYPE_3D_FIX:
        return ""
    return f"{FIX_NAMES.get(fix, f'GPS fix type {fix}')}, needs 3D"


class NavTrust:
    """The latest EKF_STATUS_REPORT and GPS_RAW_INT verdicts of one autopilot."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Forget both (at start, and after an autopilot reboot)."""
        self._ekf: tuple[float, str] | None = None  # receive time, problem
        self._gps: tuple[float, str] | None = None

    def ekf(self, msg: Any, now: float) -> None:
        """Take an EKF_STATUS_REPORT of our autopilot received at `now`."""
        self._ekf = (now, ekf_problem(msg))

    def gps(self, msg: Any, now: float) -> None:
        """Take a GPS_RAW_INT of our autopilot received at `now`."""
        self._gps = (now, gps_problem(msg))

    def problem(self, now: float) -> str:
        """Why the autopilot's navigation is not to be trusted at `now` ('' if it is)."""
        for name, seen in (("EKF_STATUS_REPORT", self._ekf), ("GPS_RAW_INT", self._gps)):
            if seen is None:
                return f"no {name} yet"
            t, why = seen
            if now - t > STALE_S:
                return f"no {name} for {_g(now - t)} s"
            if why:
                return why
        return ""
