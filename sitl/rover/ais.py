"""AIS_VESSEL as ArduPilot's AP_AIS fills and sends it (libraries/AP_AIS/AP_AIS.cpp).

Ports ``AP_AIS::decode_position_report`` (AIVDM types 1-3) and
``decode_static_and_voyage_data`` (type 5) as far as they fill ``mavlink_ais_vessel_t``,
``AP_AIS::send`` (one vessel per call, round robin, resent when updated or after 30 s),
``get_vessel_index`` (list size, eviction of the farthest vessel) and the expiry in
``AP_AIS::update``. Class B reports (types 18, 19, 24) are not decoded by either release.

"4.5" is AP_AIS before PR #30185 (May 2025): velocity is the raw AIS SOG in 0.1 knot,
the turn rate is (ROT/4.733)^2/6 without sign, an unavailable COG stays 36000.
"4.7" converts SOG to cm/s, keeps the turn-rate sign in cdeg/s and zeroes an invalid COG.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.rover.overrides import check_firmware
from usv_companion.mavlink.protocol import f32

#: Re-send an unchanged vessel after this long (AP_AIS::send, 30000 ms).
RESEND_MS = 30000
#: AIS_LIST_MAX default (1..100) and the chunk the vessel list grows by (_list {8}).
LIST_MAX_DEFAULT = 25
LIST_CHUNK = 8
#: AIS_TIME_OUT default in seconds.
TIME_OUT_DEFAULT_S = 600

#: AIS "not available" values: latitude 91 deg, longitude 181 deg (1/10000 min units).
LAT_NOT_AVAILABLE = 91 * 600000
LON_NOT_AVAILABLE = 181 * 600000



#: KNOTS_TO_M_PER_SEC = 1/M_PER_SEC_TO_KNOTS, M_PER_SEC_TO_KNOTS = 1.94384449f (AP_Math).
KNOTS_TO_M_PER_SEC = f32(1.0 / f32(1.94384449))


def ais_position(deg: float) -> int:
    """Degrees to the AIVDM position unit (1/10000 minute)."""
    return round(deg * 600000)


@dataclass(frozen=True)
class AisVessel:
    """One vessel's AIVDM content in AIS units, and when its last position report came.

    ``last_update`` (s) is set by position reports only; None means no position yet, and
    AP_AIS never sends such a vessel. Defaults are the AIS "not available" values and the
    zeros of a vessel without a type 5 report.
    """

    mmsi: int
    last_update: float | None = None
    lat: int = LAT_NOT_AVAILABLE  # 1/10000 min
    lon: int = LON_NOT_AVAILABLE  # 1/10000 min
    sog: int = 1023  # 0.1 knot, 1023 = not available, 1022 = 102.2 kn or more
    cog: int = 3600  # 0.1 deg, 3600 = not available
    heading: int = 511  # deg, 511 = not available
    rot: int = -128  # ROT_AIS, -128 = no turn information, +-127 = no turn indicator
    nav_status: int = 15  # 15 = not defined
    position_accuracy: bool = False
    ship_type: int = 0
    bow: int = 0  # m, 511 = 511 m or more
    stern: int = 0  # m, 511 = 511 m or more
    port: int = 0  # m, 63 = 63 m or more
    starboard: int = 0  # m, 63 = 63 m or more
    callsign: str = ""
    name: str = ""


def _scale_lat_lon(raw: int, firmware: str) -> int:
    """1/10000 min -> degE7: 4.5 float constant, 4.7 ``AP_AIS::scale_lat_lon``.

    4.7: the product is taken in double but its scale, (1/600000) * 1e7, is a float
    (16.666666030883789, ArduPilot builds with -fsingle-precision-constant): measured on the
    firmware (tests/test_conformance_ais.py), raw 30216755 gives 503612564 (50.36 deg N: the
    exact scale gives 503612583, 0.21 m further north) and -2484506 gives -41408431."""
    if firmware == "4.5":
        return int(raw * (f32(1.0 / 600000.0) * 1e7))
    ret = raw * float(f32(f32(1.0 / 600000.0) * f32(1e7)))
    return 0x7FFFFFFF if not -(2**31) <= ret <= 2**31 - 1 else int(ret)


def _turn_rate(rot: int, firmware: str) -> tuple[int, int]:
    """(turn_rate, flags) from ROT_AIS, as decode_position_report computes them."""
    flags = 0
    if firmware == "4.5":
        if rot > -128:
            flags |= mavlink.AIS_FLAGS_VALID_TURN_RATE
        if rot in (127, -127):
            return rot, flags | mavlink.AIS_FLAGS_TURN_RATE_SIGN_ONLY
        return int(f32(f32(f32(rot / f32(4.733)) ** 2) / 6.0)), flags
    if rot <= -128:
        return 0, flags
    flags |= mavlink.AIS_FLAGS_VALID_TURN_RATE
    sign = 1 if rot > 0 else -1
    if rot in (127, -127):
        return sign, flags | mavlink.AIS_FLAGS_TURN_RATE_SIGN_ONLY
    # deg/min = (ROT/4.733)^2, to cdeg/s (x 100/60), below INT8_MAX
    return int(sign * min(f32((rot / 4.733) ** 2) * (100.0 / 60.0), 126)), flags


def ais_vessel_fields(vessel: AisVessel, now: float, firmware: str = "4.5") -> dict[str, object]:
    """AIS_VESSEL fields AP_AIS sends for ``vessel`` at ``now`` (s).

    ``tslc`` is whole seconds since the last position report (AP_AIS::send).
    """
    check_firmware(firmware)
    if vessel.last_update is None:
        raise ValueError(f"vessel {vessel.mmsi} has no position report; AP_AIS does not send it")
    flags = 0
    if vessel.position_accuracy:
        flags |= mavlink.AIS_FLAGS_POSITION_ACCURACY
    cog = vessel.cog * 10  # 0.1 deg -> cdeg
    if cog < 36000:
        flags |= mavlink.AIS_FLAGS_VALID_COG
    elif firmware == "4.7":
        cog = 0
    velocity = vessel.sog if firmware == "4.5" else 0
    if vessel.sog < 1023:
        flags |= mavlink.AIS_FLAGS_VALID_VELOCITY
        if firmware == "4.7":  # 0.1 knot -> cm/s
            velocity = int(vessel.sog * 0.1 * KNOTS_TO_M_PER_SEC * 100.0)
    if vessel.sog == 1022:
        flags |= mavlink.AIS_FLAGS_HIGH_VELOCITY
    turn_rate, turn_flags = _turn_rate(vessel.rot, firmware)
    flags |= turn_flags
    dims = (vessel.bow, vessel.stern, vessel.port, vessel.starboard)
    if all(d != 0 for d in dims):
        flags |= mavlink.AIS_FLAGS_VALID_DIMENSIONS
        for value, limit, flag in ((vessel.bow, 511, mavlink.AIS_FLAGS_LARGE_BOW_DIMENSION),
                                   (vessel.stern, 511, mavlink.AIS_FLAGS_LARGE_STERN_DIMENSION),
                                   (vessel.port, 63, mavlink.AIS_FLAGS_LARGE_PORT_DIMENSION),
                                   (vessel.starboard, 63,
                                    mavlink.AIS_FLAGS_LARGE_STARBOARD_DIMENSION)):
            if value == limit:
                flags |= flag
    callsign, name = vessel.callsign[:7], vessel.name[:20]
    if callsign:
        flags |= mavlink.AIS_FLAGS_VALID_CALLSIGN
    if name:
        flags |= mavlink.AIS_FLAGS_VALID_NAME
    return {
        "MMSI": vessel.mmsi,
        "lat": _scale_lat_lon(vessel.lat, firmware),
        "lon": _scale_lat_lon(vessel.lon, firmware),
        "COG": cog,
        "heading": vessel.heading * 100,  # deg -> cdeg; 511 (n/a) becomes 51100
        "velocity": velocity,
        "turn_rate": turn_rate,
        "navigational_status": vessel.nav_status,
        "type": vessel.ship_type,
        "dimension_bow": vessel.bow,
        "dimension_stern": vessel.stern,
        "dimension_port": vessel.port,
        "dimension_starboard": vessel.starboard,
        "callsign": callsign,
        "name": name,
        "tslc": int((round(now * 1000) - round(vessel.last_update * 1000)) * 0.001),
        "flags": flags,
    }


def _distance_m(lat1: int, lon1: int, lat2: int, lon2: int) -> float:
    """Flat-earth distance between degE7 points, after ``Location::get_distance``."""
    scale = max(math.cos(math.radians((lat1 + lat2) / 2 * 1e-7)), 0.01)
    return math.hypot(lat2 - lat1, (lon2 - lon1) * scale) * 0.011131884502145034


class AisSender:
    """AP_AIS's vessel list and its AIS_VESSEL round robin."""

    def __init__(self, firmware: str = "4.5", list_max: int = LIST_MAX_DEFAULT) -> None:
        self.firmware = check_firmware(firmware)
        self.list_max = list_max  # AIS_LIST_MAX
        self._slots: list[AisVessel | None] = []
        self._last_send_ms: list[int] = []
        self._send_index = 0

    @property
    def capacity(self) -> int:
        """Current list size (``_list.max_items()``, a multiple of 8)."""
        return len(self._slots)

    @property
    def vessels(self) -> list[AisVessel]:
        """The vessels held, in list order."""
        return [v for v in self._slots if v is not None]

    def _valid(self, lat: int, lon: int) -> bool:
        """4.5: not (0, 0); 4.7: ``AP_AIS::check_location`` (also within +-90/+-180 deg)."""
        if lat == 0 and lon == 0:
            return False
        return self.firmware == "4.5" or (abs(lat) <= 900000000 and abs(lon) <= 1800000000)

    def _index_for(self, vessel: AisVessel, own: tuple[int, int] | None) -> int | None:
        """``AP_AIS::get_vessel_index``: same MMSI, first empty slot, grow, or evict."""
        for i, v in enumerate(self._slots):
            if v is not None and v.mmsi == vessel.mmsi:
                return i
        for i, v in enumerate(self._slots):
            if v is None or v.last_update is None:  # last_update_ms == 0 counts as empty
                return i
        if self.capacity < self.list_max:
            index = self.capacity
            self._slots += [None] * LIST_CHUNK
            self._last_send_ms += [0] * LIST_CHUNK
            return index
        if vessel.last_update is None:  # static report: called without a location
            return None
        lat, lon = (_scale_lat_lon(vessel.lat, self.firmware),
                    _scale_lat_lon(vessel.lon, self.firmware))
        if not self._valid(lat, lon) or own is None:
            return None
        far, far_dist = None, 0.0
        for i, v in enumerate(self._slots):
            assert v is not None
            vlat, vlon = (_scale_lat_lon(v.lat, self.firmware),
                          _scale_lat_lon(v.lon, self.firmware))
            if self.firmware == "4.7" and not self._valid(vlat, vlon):
                return i  # a vessel with no valid location is replaced first
            d = _distance_m(vlat, vlon, *own)
            if d > far_dist:
                far, far_dist = i, d
        if far is not None and _distance_m(lat, lon, *own) < far_dist:
            return far
        return None

    def update(self, vessel: AisVessel, own_position: tuple[float, float] | None = None) -> bool:
        """Store ``vessel`` (replacing the one with its MMSI); False if the list has no room.

        ``own_position`` (lat, lon in degrees) lets a closer vessel evict the farthest one
        when the list is full, as ``get_vessel_index`` does with the AHRS location.
        """
        own = None if own_position is None else (round(own_position[0] * 1e7),
                                                 round(own_position[1] * 1e7))
        index = self._index_for(vessel, own)
        if index is None:
            return False
        old = self._slots[index]
        if old is None or old.mmsi != vessel.mmsi:
            self._last_send_ms[index] = 0  # clear_list_item
        self._slots[index] = vessel
        return True

    def expire(self, now: float, time_out_s: float = TIME_OUT_DEFAULT_S) -> None:
        """Drop vessels with no position report for AIS_TIME_OUT (``AP_AIS::update``)."""
        now_ms = round(now * 1000)
        for i, v in enumerate(self._slots):
            if v is None or v.last_update is None:
                continue
            last_ms = round(v.last_update * 1000)
            if self.firmware == "4.5":
                timeout_ms = int(time_out_s) * 1000
                expired = now_ms >= timeout_ms and last_ms < now_ms - timeout_ms
            else:
                expired = now_ms - last_ms >= max(int(time_out_s), 1) * 1000
            if expired:
                self._slots[i] = None
                self._last_send_ms[i] = 0

    def send(self, now: float) -> dict[str, object] | None:
        """``AP_AIS::send``: AIS_VESSEL of the next vessel due, or None. One per call.

        The index advances before each check, so the first call looks at slot 1. A vessel is
        due when updated since its last send or when the last send is over 30 s old.
        """
        now_ms = round(now * 1000)
        for _ in range(self.capacity):
            self._send_index = (self._send_index + 1) % self.capacity
            v = self._slots[self._send_index]
            if v is None or v.last_update is None:
                continue
            last_send = self._last_send_ms[self._send_index]
            if last_send < round(v.last_update * 1000) or now_ms - last_send > RESEND_MS:
                self._last_send_ms[self._send_index] = now_ms
                return ais_vessel_fields(v, now, self.firmware)
        return None
