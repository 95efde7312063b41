"""The wire contract shared by the SITL and the service: modes, mixers, message mappings.

Pure translation between domain values (SI, NED, radians) and MAVLink field values; no
sockets. Both ends import these functions, so the SITL and the service cannot disagree.

Radar tracks travel as FOLLOW_TARGET (common dialect), mapped as:

| field | meaning |
|---|---|
| `custom_state` | radar track id |
| `timestamp` | time of the measurement, ms since the sender's boot |
| `est_capabilities` | 3 (bit 0 position, bit 1 velocity) |
| `lat`, `lon` | absolute position, degE7 |
| `vel[0]`, `vel[1]` | NED velocity north, east (m/s); `vel[2]` = 0 |
| `position_cov[0]`, `position_cov[1]` | position variance north, east (m^2) |

AIS targets travel as AIS_VESSEL with the standard units (degE7, cdeg, cm/s, s), as
ArduPilot's AP_AIS fills it (libraries/AP_AIS/AP_AIS.cpp), with these differences the
decoder (`parse_ais_vessel`) allows for:

- `flags` says which fields hold a value: COG only with AIS_FLAGS_VALID_COG, `velocity` only
  with AIS_FLAGS_VALID_VELOCITY (AIS_FLAGS_HIGH_VELOCITY: 102.2 knots or more, the value is a
  lower bound), AIS_FLAGS_POSITION_ACCURACY set for a fix better than 10 m;
- `velocity`: ArduPilot before 4.7 (AP_AIS before PR #30185) sends the raw AIS SOG in 0.1 knot,
  4.7 in cm/s, MAVLink's unit; `ais_velocity_unit_mps` maps AUTOPILOT_VERSION's
  `flight_sw_version` to the unit;
- COG: before 4.7 an unavailable course is sent as 36000 (4.7 sends 0), without the flag;
- `heading`: 51100 (AIS 511) from ArduPilot, 36000 from this project's SITL: unknown.
"""

from __future__ import annotations

import math
import struct
from typing import Any, NamedTuple

from pymavlink.dialects.v20 import ardupilotmega as mavlink

#: ArduPilot Rover custom modes, by name (HEARTBEAT.custom_mode).
ROVER_MODES: dict[str, int] = {
    v.name.removeprefix("ROVER_MODE_"): k
    for k, v in mavlink.enums["ROVER_MODE"].items()
    if v.name != "ROVER_MODE_ENUM_END"
}
ROVER_MODE_NAMES: dict[int, str] = {v: k for k, v in ROVER_MODES.items()}

#: est_capabilities bits of FOLLOW_TARGET we fill: position and velocity.
RADAR_CAPABILITIES = 0b011
#: AIS_VESSEL flags we set: COG, velocity and dimensions valid.
AIS_FLAGS = (
    mavlink.AIS_FLAGS_VALID_COG
    | mavlink.AIS_FLAGS_VALID_VELOCITY
    | mavlink.AIS_FLAGS_VALID_DIMENSIONS
)
#: AIS "heading not available" as this module's `ais_vessel_fields` sends it. Any heading
#: of 36000 or more (ArduPilot sends 51100, AIS 511 x 100) is read as unknown.
AIS_HEADING_UNKNOWN = 36000
#: AIS_VESSEL.velocity units: MAVLink's cm/s (ArduPilot 4.7) and 0.1 knot (ArduPilot 4.5, 4.6).
AIS_VELOCITY_CM_S = 0.01
AIS_VELOCITY_DECIKNOT = 0.1 * 1852.0 / 3600.0
#: The speed AIS_FLAGS_HIGH_VELOCITY stands for: 102.2 knots or more (m/s).
AIS_HIGH_VELOCITY_MPS = 102.2 * 1852.0 / 3600.0
#: The first ArduPilot release whose AIS_VESSEL.velocity is in cm/s (major, minor).
AIS_VELOCITY_CM_S_SINCE = (4, 7)


def _f32(x: float) -> float:
    """x rounded to single precision."""
    return struct.unpack("f", struct.pack("f", x))[0]


#: What AIS_VESSEL's lat and lon are multiplied by to undo Rover 4.7's scale: AP_AIS turns
#: 1/10000 min into degE7 with (1/600000) * 1e7 rounded to a float, 16.666666030883789, so
#: every position is 3.8e-8 of itself short (0.21 m towards the equator at 50 deg N;
#: measured on the firmware, tests/test_conformance_ais.py). 1 before 4.7 (not measured).
AIS_POSITION_SCALE_47 = (1e7 / 600000.0) / _f32(_f32(1.0 / 600000.0) * _f32(1e7))


def f32(x: float) -> float:
    """x rounded to IEEE single precision, as a C `float` (and MAVLink's float fields) hold it;
    beyond the float range it is +-inf."""
    try:
        return float(struct.unpack("<f", struct.pack("<f", x))[0])
    except OverflowError:
        return math.inf if x > 0 else -math.inf


def deg_e7(value_deg: float) -> int:
    return round(value_deg * 1e7)


def cdeg(angle_rad: float) -> int:
    """An angle as AIS centi-degrees in [0, 36000)."""
    return round(math.degrees(angle_rad) % 360.0 * 100.0) % 36000


class AisReport(NamedTuple):
    """What an AIS_VESSEL message says, in SI units; None where its flags say "no value"."""

    mmsi: int
    lat_deg: float
    lon_deg: float
    cog_rad: float | None
    sog_mps: float | None
    heading_rad: float | None
    tslc_s: float
    length_m: float
    beam_m: float
    high_velocity: bool = False
    position_accurate: bool = False


def firmware_version(flight_sw_version: int) -> tuple[int, int, int, int]:
    """(major, minor, patch, type) of AUTOPILOT_VERSION.flight_sw_version.

    ArduPilot packs it as major << 24 | minor << 16 | patch << 8 | FIRMWARE_VERSION_TYPE
    (0 dev, 64 alpha, 128 beta, 192 rc, 255 official).
    """
    v = int(flight_sw_version) & 0xFFFFFFFF
    return v >> 24, (v >> 16) & 0xFF, (v >> 8) & 0xFF, v & 0xFF


def ais_velocity_unit_mps(flight_sw_version: int | None) -> float:
    """The unit (m/s) of AIS_VESSEL.velocity from an ArduPilot of this flight_sw_version.

    0.1 knot before 4.7, cm/s from 4.7 on (4.7.0-dev included): AP_AIS sent the raw AIS SOG
    until PR #30185 (opened 2025-05-28, after the 4.6 branch was made; that no 4.6.x carries
    it was not checked against the 4.6 tags). Unknown (None or 0: no AUTOPILOT_VERSION yet):
    cm/s, the unit MAVLink defines.
    """
    if not flight_sw_version:
        return AIS_VELOCITY_CM_S
    major, minor, _, _ = firmware_version(flight_sw_version)
    if (major, minor) >= AIS_VELOCITY_CM_S_SINCE:
        return AIS_VELOCITY_CM_S
    return AIS_VELOCITY_DECIKNOT


def ais_vessel_fields(
    mmsi: int,
    lat_deg: float,
    lon_deg: float,
    cog_rad: float,
    sog_mps: float,
    heading_rad: float | None,
    tslc_s: float,
    bow_m: int = 5,
    stern_m: int = 5,
    port_m: int = 2,
    starboard_m: int = 2,
    name: str = "",
) -> dict[str, Any]:
    """Keyword arguments of `MAVLink.ais_vessel_send` for one report."""
    return {
        "MMSI": int(mmsi),
        "lat": deg_e7(lat_deg),
        "lon": deg_e7(lon_deg),
        "COG": cdeg(cog_rad),
        "heading": AIS_HEADING_UNKNOWN if heading_rad is None else cdeg(heading_rad),
        "velocity": min(65534, round(sog_mps * 100.0)),
        "turn_rate": 0,
        "navigational_status": 0,
        "type": 0,
        "dimension_bow": bow_m,
        "dimension_stern": stern_m,
        "dimension_port": port_m,
        "dimension_starboard": starboard_m,
        "callsign": b"",
        "name": name.encode()[:20],
        "tslc": min(65535, round(tslc_s)),
        "flags": AIS_FLAGS,
    }


def ais_position_scale(flight_sw_version: int | None) -> float:
    """What an ArduPilot of this version's AIS_VESSEL positions are multiplied by to be the
    vessel's: `AIS_POSITION_SCALE_47` from 4.7 on, else 1."""
    if not flight_sw_version:
        return 1.0
    major, minor, _, _ = firmware_version(flight_sw_version)
    return AIS_POSITION_SCALE_47 if (major, minor) >= (4, 7) else 1.0


def parse_ais_vessel(
    msg: Any, velocity_unit_mps: float = AIS_VELOCITY_CM_S, position_scale: float = 1.0
) -> AisReport:
    """An AIS_VESSEL message in SI units (no range checks: see `decode.ais_report`).

    COG and speed are None unless `flags` marks them valid; `velocity_unit_mps` is the unit
    of `velocity` (`ais_velocity_unit_mps` of the autopilot's version), `position_scale`
    undoes its position scale (`ais_position_scale`). A heading of 36000 or more is unknown
    (None).
    """
    flags = int(msg.flags)
    cog_valid = bool(flags & mavlink.AIS_FLAGS_VALID_COG)
    sog_valid = bool(flags & mavlink.AIS_FLAGS_VALID_VELOCITY)
    return AisReport(
        mmsi=int(msg.MMSI),
        lat_deg=msg.lat * 1e-7 * position_scale,
        lon_deg=msg.lon * 1e-7 * position_scale,
        cog_rad=math.radians(msg.COG / 100.0) if cog_valid else None,
        sog_mps=msg.velocity * velocity_unit_mps if sog_valid else None,
        heading_rad=None
        if not 0 <= msg.heading < AIS_HEADING_UNKNOWN
        else math.radians(msg.heading / 100.0),
        tslc_s=float(msg.tslc),
        length_m=float(msg.dimension_bow + msg.dimension_stern),
        beam_m=float(msg.dimension_port + msg.dimension_starboard),
        high_velocity=bool(flags & mavlink.AIS_FLAGS_HIGH_VELOCITY),
        position_accurate=bool(flags & mavlink.AIS_FLAGS_POSITION_ACCURACY),
    )


class RadarReport(NamedTuple):
    """What a radar-track FOLLOW_TARGET message says, in SI units."""

    track_id: int
    time_ms: int
    lat_deg: float
    lon_deg: float
    vn_mps: float
    ve_mps: float
    sigma_m: float


def radar_track_fields(
    track_id: int,
    time_ms: int,
    lat_deg: float,
    lon_deg: float,
    vn_mps: float,
    ve_mps: float,
    sigma_m: float,
) -> dict[str, Any]:
    """Keyword arguments of `MAVLink.follow_target_send` for one radar track."""
    var = float(sigma_m) ** 2
    return {
        "timestamp": int(time_ms),
        "est_capabilities": RADAR_CAPABILITIES,
        "lat": deg_e7(lat_deg),
        "lon": deg_e7(lon_deg),
        "alt": 0.0,
        "vel": [float(vn_mps), float(ve_mps), 0.0],
        "acc": [0.0, 0.0, 0.0],
        "attitude_q": [1.0, 0.0, 0.0, 0.0],
        "rates": [0.0, 0.0, 0.0],
        "position_cov": [var, var, 0.0],
        "custom_state": int(track_id),
    }


def parse_radar_track(msg: Any) -> RadarReport:
    """A FOLLOW_TARGET message as a radar track (no validation)."""
    cov = list(msg.position_cov)
    return RadarReport(
        track_id=int(msg.custom_state),
        time_ms=int(msg.timestamp),
        lat_deg=msg.lat * 1e-7,
        lon_deg=msg.lon * 1e-7,
        vn_mps=float(msg.vel[0]),
        ve_mps=float(msg.vel[1]),
        sigma_m=math.sqrt(max(0.0, 0.5 * (cov[0] + cov[1]))),
    )


def parse_endpoint(text: str) -> tuple[str, str, int]:
    """An endpoint string as (kind, host, port); ValueError naming the problem if malformed.

    `udpin:HOST:PORT` (or `udp:`; HOST may be empty for 0.0.0.0, PORT 0 for any),
    `udpout:HOST:PORT`, `tcp:HOST:PORT`, or a serial device: an absolute path such as
    `/dev/serial0` or a Windows port `COM3`, as ("serial", device, 0).
    """
    kind, _, rest = text.partition(":")
    if kind in ("udpin", "udpout", "udp", "tcp"):
        kind = "udpin" if kind == "udp" else kind
        host, sep, port = rest.rpartition(":")
        if not sep or (not host and kind != "udpin"):
            raise ValueError(f"{text!r}: expected {kind}:HOST:PORT")
        if not port.isdigit():
            raise ValueError(f"{text!r}: port {port!r} is not a number")
        number = int(port)
        if not 0 < number < 65536 and not (kind == "udpin" and number == 0):
            raise ValueError(f"{text!r}: port {number} is out of range (1..65535)")
        return kind, host or "0.0.0.0", number
    if text.startswith("/") or (text[:3].upper() == "COM" and text[3:].isdigit()):
        return "serial", text, 0
    raise ValueError(
        f"{text!r}: expected udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT or a serial "
        "device such as /dev/serial0"
    )
