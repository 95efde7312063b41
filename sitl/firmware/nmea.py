"""The AIS transmissions of the mission's vessels as NMEA `!AIVDM` sentences, for the
firmware's AIS receiver (AP_AIS on a serial port with SERIALn_PROTOCOL 40, AIS_TYPE 1).

Encoded with pyais (`pyais.encode.encode_dict`). Class A vessels send position reports of
type 1 (SOTDMA, scheduled) and static and voyage data (type 5, two sentences); Class B "CS"
vessels type 18. The reporting intervals are those of ITU-R M.1371-5, Table 1 (Class A)
and Table 2 (Class B CS): a Class A vessel underway at 0–14 kn reports every 10 s, 14–23 kn
every 6 s, faster every 2 s, at anchor or moored (not moving) every 3 min, and its static
data every 6 min; a Class B CS every 30 s above 2 kn, else every 3 min.

Note (`libraries/AP_AIS/AP_AIS.cpp`, `AP_AIS::payload_decode`): AP_AIS decodes types 1, 2, 3
(position, Class A), 4 (base station) and 5 (static); a Class B type 18 report reaches the
receiver and is dropped there, so a Class B vessel never becomes an AIS_VESSEL.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pyais.encode import encode_dict

#: One knot in m/s.
KNOT_MPS = 1852.0 / 3600.0
#: Static and voyage data (type 5) interval of a Class A vessel (s).
STATIC_INTERVAL_S = 360.0
#: Navigational status (ITU-R M.1371 message 1): 0 under way using engine, 1 at anchor.
UNDER_WAY, AT_ANCHOR = 0, 1


def report_interval_s(ais_class: str, sog_mps: float) -> float:
    """How often a vessel of this class sends its position at this speed (M.1371-5)."""
    knots = sog_mps / KNOT_MPS
    if ais_class == "B":
        return 30.0 if knots > 2.0 else 180.0
    if knots <= 0.0:
        return 180.0
    if knots <= 14.0:
        return 10.0
    return 6.0 if knots <= 23.0 else 2.0


@dataclass(frozen=True)
class Report:
    """One vessel's position as its AIS transponder encodes it."""

    mmsi: int
    lat_deg: float
    lon_deg: float
    sog_mps: float
    cog_deg: float | None  # None: not available (a vessel at rest)
    heading_deg: float | None
    accurate: bool  # position accuracy flag: better than 10 m
    utc_second: int


def position_sentences(report: Report, ais_class: str) -> list[str]:
    """The `!AIVDM` sentence(s) of one position report: type 1 (Class A) or 18 (Class B)."""
    fields = {
        "type": 1 if ais_class == "A" else 18,
        "mmsi": report.mmsi,
        "speed": min(102.2, round(report.sog_mps / KNOT_MPS, 1)),
        "accuracy": report.accurate,
        "lon": report.lon_deg,
        "lat": report.lat_deg,
        "course": 360.0 if report.cog_deg is None else round(report.cog_deg % 360.0, 1) % 360.0,
        "heading": 511 if report.heading_deg is None else round(report.heading_deg) % 360,
        "second": report.utc_second % 60,
    }
    if ais_class == "A":
        fields["status"] = UNDER_WAY if report.sog_mps > 0 else AT_ANCHOR
    return encode_dict(fields, talker_id="AI", sentence_type="VDM", radio_channel="A")


def static_sentences(mmsi: int, name: str, bow_m: int, stern_m: int, port_m: int,
                     starboard_m: int) -> list[str]:
    """The `!AIVDM` sentences of a Class A vessel's static and voyage data (type 5)."""
    fields = {
        "type": 5,
        "mmsi": mmsi,
        "ais_version": 2,
        "shipname": name.upper()[:20],
        "to_bow": bow_m,
        "to_stern": stern_m,
        "to_port": port_m,
        "to_starboard": starboard_m,
        "epfd": 1,
    }
    return encode_dict(fields, talker_id="AI", sentence_type="VDM", radio_channel="A")


def course_deg(vn: float, ve: float) -> float | None:
    """Course over ground from an NED velocity (deg from north); None at rest."""
    return None if math.hypot(vn, ve) == 0.0 else math.degrees(math.atan2(ve, vn)) % 360.0
