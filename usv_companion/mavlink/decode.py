"""Decoded MAVLink messages -> checked domain values: vehicle state and target reports.

Pure: messages are anything with the pymavlink field attributes, times are arguments.
A message with any bad field (NaN, out of range, a jump beyond physical limits, a stale
timestamp) is rejected whole; the reason is returned for counting and logging.

ArduPilot specifics. GLOBAL_POSITION_INT holds lat = lon = 0 until the EKF has an origin
(`send_global_position_int` ignores the result of `get_location`): exactly (0, 0) is "no
position yet", rejected without becoming the reference of the jump check. AIS_VESSEL
fields count only where its flags say so; see `ais_report`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

from usv_companion.control.targets import UNKNOWN_SPEED_SIGMA_MPS, Report
from usv_companion.mavlink.geo import geodetic_to_ned
from usv_companion.mavlink.protocol import (
    AIS_HIGH_VELOCITY_MPS,
    AIS_VELOCITY_CM_S,
    parse_ais_vessel,
    parse_radar_track,
)
from usv_companion.model import VesselState, ned_to_body

#: A decrease of the autopilot's time_boot_ms by more than this (s) means it rebooted.
REBOOT_BACKSTEP_S = 2.0
#: A sender's timestamp may run ahead of its clock as mapped to ours by this much (s).
FUTURE_TOLERANCE_S = 1.0
#: Why a GLOBAL_POSITION_INT at exactly lat = lon = 0 is not used.
NO_POSITION_YET = "no position yet (EKF origin not set)"


@dataclass(frozen=True)
class Limits:
    """Plausibility limits (see `FailsafeConfig`)."""

    plausible_speed_mps: float = 15.0
    max_yaw_rate_rps: float = math.pi
    jump_margin_m: float = 5.0


class Rejected(NamedTuple):
    """Why a message was not used: `reason` is the kind (counted), `detail` what it was
    (the field, its value and the limit; '' when the kind says it all)."""

    reason: str
    detail: str = ""

    @property
    def text(self) -> str:
        """The detail, or the kind without one."""
        return self.detail or self.reason


def _g(v: float) -> str:
    return f"{v:.3g}"


class TimedState(NamedTuple):
    """The vehicle state and the receive times (service clock, s) of its two sources."""

    state: VesselState
    t_position: float
    t_attitude: float

    @property
    def t(self) -> float:
        """Time of the older of the two sources."""
        return min(self.t_position, self.t_attitude)


class SenderClock:
    """A sender's clock mapped to ours: offset = the smallest (receive time - stamp) seen.

    A stamp that maps more than `FUTURE_TOLERANCE_S` past the receive time is from the
    future; it is rejected and does not move the offset (one bad stamp cannot make every
    later report look old or fresh).
    """

    def __init__(self) -> None:
        self.offset = math.inf

    def future(self, stamp_s: float, t: float) -> bool:
        """Whether `stamp_s`, received at t, is ahead of the sender's clock."""
        return math.isfinite(self.offset) and stamp_s + self.offset > t + FUTURE_TOLERANCE_S

    def update(self, stamp_s: float, t: float) -> float:
        """Take an accepted stamp; the time on our clock it stands for."""
        self.offset = min(self.offset, t - stamp_s)
        return stamp_s + self.offset


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def _valid_latlon(lat: float, lon: float) -> bool:
    return _finite(lat, lon) and -90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0


class StateDecoder:
    """Vehicle state in the mission's NED frame from GLOBAL_POSITION_INT and ATTITUDE.

    Position and NED velocity come from GLOBAL_POSITION_INT (geodetic, converted around the
    mission origin), heading and yaw rate from ATTITUDE; body velocities are the NED
    velocities rotated by the heading (`ned_to_body`).
    """

    def __init__(self, origin_lat_deg: float, origin_lon_deg: float, limits: Limits) -> None:
        self.origin = (origin_lat_deg, origin_lon_deg)
        self.limits = limits
        self.reset()

    def reset(self) -> None:
        """Forget everything (after an autopilot reboot)."""
        self._pos: tuple[float, float, float, float] | None = None  # x, y, vn, ve
        self._pos_boot_s: float | None = None
        self._att: tuple[float, float] | None = None  # psi, r
        self._att_boot_s: float | None = None
        self._t_pos = -math.inf
        self._t_att = -math.inf
        #: The latest rejection of each source: (receive time, what it was).
        self._rejected: dict[str, tuple[float, str]] = {}
        self.clock = SenderClock()

    def future(self, source: str, boot_s: float, t: float) -> Rejected | None:
        """A rejection if the time_boot_ms (s) of a `source` ("position", "attitude")
        message received at t is ahead of the autopilot's clock, else None."""
        if not self.clock.future(boot_s, t):
            return None
        ahead = boot_s + self.clock.offset - t
        detail = f"{source} time {_g(ahead)} s ahead of its clock, beyond {_g(FUTURE_TOLERANCE_S)}"
        return self._reject(source, t, Rejected("timestamp from the future", detail))

    @staticmethod
    def _order(last_boot_s: float | None, boot_s: float) -> str | None:
        if last_boot_s is not None and boot_s <= last_boot_s:
            return "out of order" if last_boot_s - boot_s < REBOOT_BACKSTEP_S else None
        return None

    def _reject(self, source: str, t: float, r: Rejected) -> Rejected:
        self._rejected[source] = (t, r.text)
        return r

    def rejected_run(self, now: float, timeout_s: float) -> str | None:
        """What the states were if a source has had nothing accepted for `timeout_s` while
        its messages kept being rejected (the latest rejection since its last accepted
        one), else None: a run of rejected states, not a silent autopilot."""
        for source, t_ok in (("position", self._t_pos), ("attitude", self._t_att)):
            seen = self._rejected.get(source)
            if now - t_ok > timeout_s and seen is not None and seen[0] > t_ok:
                return seen[1]
        return None

    def position(self, msg: Any, t: float) -> Rejected | None:
        """Take a GLOBAL_POSITION_INT received at t; None if accepted.

        Exactly lat = lon = 0 is ArduPilot's "no EKF origin yet": rejected, and nothing of it
        (time, position) is kept, so the first real fix is not a jump from (0, 0).
        """
        if msg.lat == 0 and msg.lon == 0:
            return Rejected(NO_POSITION_YET)
        lat, lon = msg.lat * 1e-7, msg.lon * 1e-7
        vn, ve = msg.vx / 100.0, msg.vy / 100.0
        boot_s = msg.time_boot_ms / 1000.0
        if not _valid_latlon(lat, lon):
            detail = f"position lat {_g(lat)} lon {_g(lon)} deg beyond 90, 180"
            return self._reject("position", t, Rejected("position out of range", detail))
        lim = self.limits
        speed = math.hypot(vn, ve)
        if speed > lim.plausible_speed_mps:
            detail = f"speed {_g(speed)} m/s beyond {_g(lim.plausible_speed_mps)}"
            return self._reject("position", t, Rejected("speed out of range", detail))
        if (why := self._order(self._pos_boot_s, boot_s)) is not None:
            return self._reject("position", t, Rejected(why, f"position {why}"))
        x, y = geodetic_to_ned(lat, lon, *self.origin)
        if self._pos is not None and self._pos_boot_s is not None:
            dt = abs(boot_s - self._pos_boot_s)
            jump = math.hypot(x - self._pos[0], y - self._pos[1])
            allowed = lim.plausible_speed_mps * dt + lim.jump_margin_m
            if jump > allowed:
                detail = f"position jump {_g(jump)} m beyond {_g(allowed)}"
                return self._reject("position", t, Rejected("position jump", detail))
        self._pos = (x, y, vn, ve)
        self._pos_boot_s = boot_s
        self._t_pos = t
        self.clock.update(boot_s, t)
        return None

    def attitude(self, msg: Any, t: float) -> Rejected | None:
        """Take an ATTITUDE received at t; None if accepted."""
        psi, r = float(msg.yaw), float(msg.yawspeed)
        boot_s = msg.time_boot_ms / 1000.0
        if not _finite(psi, r) or abs(psi) > 2.0 * math.pi:
            detail = f"heading {_g(psi)} rad, yaw rate {_g(r)} rad/s: not finite"
            if _finite(psi, r):
                detail = f"heading {_g(psi)} rad beyond {_g(2.0 * math.pi)}"
            return self._reject("attitude", t, Rejected("heading out of range", detail))
        if abs(r) > self.limits.max_yaw_rate_rps:
            detail = f"yaw rate {_g(r)} rad/s beyond {_g(self.limits.max_yaw_rate_rps)}"
            return self._reject("attitude", t, Rejected("yaw rate out of range", detail))
        if (why := self._order(self._att_boot_s, boot_s)) is not None:
            return self._reject("attitude", t, Rejected(why, f"attitude {why}"))
        self._att = (psi, r)
        self._att_boot_s = boot_s
        self._t_att = t
        self.clock.update(boot_s, t)
        return None

    @property
    def position_boot_s(self) -> float:
        """The autopilot's time_boot_ms (s) of the latest accepted position (0 before one)."""
        return self._pos_boot_s or 0.0

    @property
    def state_s(self) -> float:
        """The receive time of the older source of the latest state (-inf before both),
        as `current().t`, without building the state."""
        if self._pos is None or self._att is None:
            return -math.inf
        return min(self._t_pos, self._t_att)

    def current(self) -> TimedState | None:
        """The latest state, or None until both a position and an attitude were accepted."""
        if self._pos is None or self._att is None:
            return None
        x, y, vn, ve = self._pos
        psi, r = self._att
        u, v = ned_to_body(psi, vn, ve)
        return TimedState(VesselState(x, y, psi, u, v, r), self._t_pos, self._t_att)


def ais_report(
    msg: Any,
    t: float,
    origin: tuple[float, float],
    limits: Limits,
    velocity_unit_mps: float = AIS_VELOCITY_CM_S,
    unknown_speed_sigma_mps: float = UNKNOWN_SPEED_SIGMA_MPS,
    low_accuracy_sigma_m: float = 0.0,
    position_scale: float = 1.0,
) -> Report | Rejected:
    """An AIS_VESSEL received at t as a report observed at t - tslc.

    `velocity_unit_mps`: the unit of `velocity` (0.01, cm/s, as MAVLink defines it and
    ArduPilot 4.7 sends it; 0.1 knot from ArduPilot 4.5: `protocol.ais_velocity_unit_mps`);
    `position_scale` undoes the autopilot's position scale (`protocol.ais_position_scale`).

    Flags. The velocity is known only when both AIS_FLAGS_VALID_COG and
    AIS_FLAGS_VALID_VELOCITY are set, or when the speed is valid and zero (a moored vessel
    often sends no course). Otherwise the report keeps its position with zero velocity and
    `speed_sigma_mps` set: the valid speed when only the course is missing, else
    `unknown_speed_sigma_mps`, so its uncertainty grows at that rate (see `targets`).
    AIS_FLAGS_HIGH_VELOCITY means 102.2 knots or more, above any plausible speed: rejected.
    A report without AIS_FLAGS_POSITION_ACCURACY (fix worse than 10 m) carries
    `low_accuracy_sigma_m` as its sigma_0 (0: the mission's accuracy alone, as before).
    A valid-flagged COG outside [0, 36000) cdeg, a position out of range or exactly (0, 0)
    are rejected.
    """
    a = parse_ais_vessel(msg, velocity_unit_mps, position_scale)
    if (msg.lat == 0 and msg.lon == 0) or not _valid_latlon(a.lat_deg, a.lon_deg):
        return Rejected("AIS position out of range")
    if a.cog_rad is not None and not 0 <= msg.COG < 36000:
        return Rejected("AIS course or speed out of range")
    sog = a.sog_mps
    if a.high_velocity:
        sog = max(sog or 0.0, AIS_HIGH_VELOCITY_MPS)
    if sog is not None and (not _finite(sog) or sog > limits.plausible_speed_mps):
        return Rejected("AIS course or speed out of range")
    x, y = geodetic_to_ned(a.lat_deg, a.lon_deg, *origin)
    sigma_0 = 0.0 if a.position_accurate else low_accuracy_sigma_m
    if sog is not None and (a.cog_rad is not None or sog == 0.0):
        cog = a.cog_rad or 0.0
        vx, vy = sog * math.cos(cog), sog * math.sin(cog)
        return Report("ais", a.mmsi, t - a.tslc_s, x, y, vx, vy, sigma_0)
    speed_sigma = unknown_speed_sigma_mps if sog is None else sog
    return Report("ais", a.mmsi, t - a.tslc_s, x, y, 0.0, 0.0, sigma_0, speed_sigma)


def radar_report(
    msg: Any, t_obs: float, origin: tuple[float, float], limits: Limits
) -> Report | Rejected:
    """A radar-track FOLLOW_TARGET as a report observed at t_obs (service clock)."""
    if not _finite(*msg.position_cov[:2]) or min(msg.position_cov[:2]) < 0:
        return Rejected("radar position variance out of range")
    r = parse_radar_track(msg)
    if not _valid_latlon(r.lat_deg, r.lon_deg):
        return Rejected("radar position out of range")
    if not _finite(r.vn_mps, r.ve_mps, r.sigma_m) or math.hypot(r.vn_mps, r.ve_mps) > (
        limits.plausible_speed_mps
    ):
        return Rejected("radar velocity out of range")
    x, y = geodetic_to_ned(r.lat_deg, r.lon_deg, *origin)
    return Report("radar", r.track_id, t_obs, x, y, r.vn_mps, r.ve_mps, r.sigma_m)
