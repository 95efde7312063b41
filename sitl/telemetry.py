"""Telemetry messages of the SITL from what its estimator reports: pure builders.

Units at the edge, as ArduPilot sends them: degE7, mm, cm/s, cdeg for the geodetic
messages; metres, m/s and radians for LOCAL_POSITION_NED and ATTITUDE. Times are the
simulated time since boot.
"""

from __future__ import annotations

import math
import random
from typing import NamedTuple

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from usv_companion.control.trajectory import TrajectoryPoint
from usv_companion.mavlink.geo import ned_to_geodetic
from usv_companion.mavlink.protocol import (
    ais_vessel_fields,
    cdeg,
    deg_e7,
    radar_track_fields,
)
from usv_companion.model import VesselState, body_to_ned
from usv_companion.settings.mission import TargetConfig
from usv_companion.simulation.realism import RealismConfig

from .autopilot import UINT16_MAX, Autopilot, Message

#: Sensors reported present, enabled and healthy in SYS_STATUS.
SENSORS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mavlink.MAV_SYS_STATUS_AHRS
)
#: AUTOPILOT_VERSION: what a ground station may expect of the SITL.
CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
)
#: flight_sw_version per imitated firmware (major << 24 | minor << 16 | patch << 8 | type).
FLIGHT_SW_VERSION = {
    "4.5": (4 << 24) | (5 << 16) | (7 << 8) | mavlink.FIRMWARE_VERSION_TYPE_OFFICIAL,
    "4.7": (4 << 24) | (7 << 16) | (0 << 8) | mavlink.FIRMWARE_VERSION_TYPE_DEV,
}


class Estimate(NamedTuple):
    """What the autopilot's estimator says at one instant: state and its geodetic position."""

    t: float
    state: VesselState
    lat_deg: float
    lon_deg: float
    vn: float
    ve: float


def estimate(t: float, s: VesselState, origin: tuple[float, float]) -> Estimate:
    """The estimate reporting state s (already noisy / delayed as configured) at time t."""
    lat, lon = ned_to_geodetic(s.x, s.y, *origin)
    vn, ve = body_to_ned(s.psi, s.u, s.v)
    return Estimate(t, s, lat, lon, vn, ve)


def _ms(t: float) -> int:
    return round(t * 1000.0) & 0xFFFFFFFF


def global_position_int(e: Estimate, origin_known: bool = True) -> Message:
    """GLOBAL_POSITION_INT; lat = lon = 0 before the EKF has an origin, as
    `GCS_MAVLINK::send_global_position_int` sends it (the result of get_location ignored)."""
    return mavlink.MAVLink_global_position_int_message(
        _ms(e.t),
        deg_e7(e.lat_deg) if origin_known else 0,
        deg_e7(e.lon_deg) if origin_known else 0,
        0,
        0,
        round(e.vn * 100.0),
        round(e.ve * 100.0),
        0,
        cdeg(e.state.psi),
    )


def local_position_ned(e: Estimate) -> Message:
    s = e.state
    return mavlink.MAVLink_local_position_ned_message(_ms(e.t), s.x, s.y, 0.0, e.vn, e.ve, 0.0)


def attitude(e: Estimate) -> Message:
    psi = math.atan2(math.sin(e.state.psi), math.cos(e.state.psi))
    return mavlink.MAVLink_attitude_message(_ms(e.t), 0.0, 0.0, psi, 0.0, 0.0, e.state.r)


def gps_raw_int(e: Estimate, realism: RealismConfig) -> Message:
    speed = math.hypot(e.vn, e.ve)
    cog = cdeg(math.atan2(e.ve, e.vn)) if speed > 0.05 else UINT16_MAX
    h_acc_mm = round(max(realism.position_noise_m, 0.01) * 1000.0)
    vel_acc_mm = round(max(realism.velocity_noise_mps, 0.01) * 1000.0)
    return mavlink.MAVLink_gps_raw_int_message(
        round(e.t * 1e6),
        mavlink.GPS_FIX_TYPE_3D_FIX,
        deg_e7(e.lat_deg),
        deg_e7(e.lon_deg),
        0,
        80,
        120,
        round(speed * 100.0),
        cog,
        14,
        h_acc=h_acc_mm,
        v_acc=2 * h_acc_mm,
        vel_acc=vel_acc_mm,
    )


#: EKF_STATUS_REPORT flags of Rover 4.7's SITL before EKF3 uses GPS (attitude, horizontal
#: and vertical velocity, vertical position, constant position mode), and after.
EKF_FLAGS_NO_GPS = (
    mavlink.EKF_ATTITUDE | mavlink.EKF_VELOCITY_HORIZ | mavlink.EKF_VELOCITY_VERT
    | mavlink.EKF_POS_VERT_ABS | mavlink.EKF_CONST_POS_MODE
)
EKF_FLAGS_GPS = (
    mavlink.EKF_ATTITUDE | mavlink.EKF_VELOCITY_HORIZ | mavlink.EKF_VELOCITY_VERT
    | mavlink.EKF_POS_HORIZ_REL | mavlink.EKF_POS_HORIZ_ABS | mavlink.EKF_POS_VERT_ABS
    | mavlink.EKF_PRED_POS_HORIZ_REL | mavlink.EKF_PRED_POS_HORIZ_ABS
)


def ekf_status_report(using_gps: bool) -> Message:
    """EKF_STATUS_REPORT as `NavEKF3_core::send_status_report` (AP_NavEKF3_Outputs.cpp)
    fills it: the flags of a healthy EKF3 before and after it uses GPS (0x00a7 and 0x033f on
    Rover 4.7's SITL), small variances."""
    flags = EKF_FLAGS_GPS if using_gps else EKF_FLAGS_NO_GPS
    return mavlink.MAVLink_ekf_status_report_message(flags, 0.01, 0.01, 0.01, 0.01, 0.0, 0.0)


def vfr_hud(e: Estimate, ap: Autopilot) -> Message:
    """VFR_HUD; throttle is the motors' throttle magnitude in percent
    (`GCS_MAVLINK_Rover::vfr_hud_throttle`)."""
    throttle = min(100, abs(round(ap.motors.throttle_prev)))
    heading = round(math.degrees(e.state.psi)) % 360
    return mavlink.MAVLink_vfr_hud_message(0.0, math.hypot(e.vn, e.ve), heading, throttle, 0.0, 0.0)


def sys_status() -> Message:
    return mavlink.MAVLink_sys_status_message(
        SENSORS,
        SENSORS,
        SENSORS | mavlink.MAV_SYS_STATUS_GEOFENCE,
        100,
        12600,
        -1,
        -1,
        0,
        0,
        0,
        0,
        0,
        0,
    )


def system_time(t: float, boot_unix_s: float) -> Message:
    return mavlink.MAVLink_system_time_message(round((boot_unix_s + t) * 1e6), _ms(t))


def servo_output_raw(t: float, ap: Autopilot) -> Message:
    """The PWM of SERVO1-SERVO16 (SERVO1 port thruster, SERVO3 starboard)."""
    pwm = [ap.pwm(n) for n in range(1, 17)]
    return mavlink.MAVLink_servo_output_raw_message(round(t * 1e6) & 0xFFFFFFFF, 0, *pwm)


def rc_channels(t: float, ap: Autopilot) -> Message:
    """RC_CHANNELS: each channel's radio_in (0 where nothing was ever received), 16 channels,
    RSSI 255 (unknown), as `GCS_MAVLINK::send_rc_channels` fills it."""
    raw = [ap.radio_in.get(ch, 0) for ch in range(1, 17)] + [0, 0]
    return mavlink.MAVLink_rc_channels_message(_ms(t), 16, *raw, 255)


def autopilot_version(firmware: str) -> Message:
    return mavlink.MAVLink_autopilot_version_message(
        CAPABILITIES, FLIGHT_SW_VERSION[firmware], 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0
    )


class TargetReport(NamedTuple):
    """A target as its sensor reports it now: identity and measured NED position/velocity."""

    name: str
    mmsi: int | None
    track_id: int | None
    x: float
    y: float
    vn: float
    ve: float
    sigma_m: float


def measured(c: TargetConfig, p: TrajectoryPoint, rng: random.Random) -> TargetReport:
    """Target `c` at its true sample `p` as its sensor reports it: the position with the
    declared accuracy's noise (`position_accuracy_m`, 1 sigma on each axis), the velocity
    as it is."""
    sigma = c.position_accuracy_m
    x = p.x + rng.gauss(0.0, sigma) if sigma else p.x
    y = p.y + rng.gauss(0.0, sigma) if sigma else p.y
    return TargetReport(c.name, c.mmsi, c.track_id, x, y, p.vx, p.vy, sigma)


def ais_vessel(r: TargetReport, origin: tuple[float, float]) -> Message:
    """AIS_VESSEL: position, COG and SOG from the track, heading = COG when under way."""
    assert r.mmsi is not None
    lat, lon = ned_to_geodetic(r.x, r.y, *origin)
    sog = math.hypot(r.vn, r.ve)
    cog = math.atan2(r.ve, r.vn) if sog > 0 else 0.0
    fields = ais_vessel_fields(
        r.mmsi, lat, lon, cog, sog, cog if sog > 0 else None, 0.0, name=r.name
    )
    return mavlink.MAVLink_ais_vessel_message(**fields)


def radar_track(r: TargetReport, t: float, origin: tuple[float, float]) -> Message:
    """FOLLOW_TARGET radar track with the measurement time and the position variance."""
    assert r.track_id is not None
    lat, lon = ned_to_geodetic(r.x, r.y, *origin)
    fields = radar_track_fields(r.track_id, _ms(t), lat, lon, r.vn, r.ve, r.sigma_m)
    return mavlink.MAVLink_follow_target_message(**fields)
