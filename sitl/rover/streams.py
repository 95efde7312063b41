"""Per-link message intervals as ArduPilot Rover keeps them: stream groups, SET_MESSAGE_INTERVAL.

Ports ``GCS_MAVLINK::handle_command_set_message_interval``, ``set_message_interval``,
``set_ap_message_interval``, ``cap_message_interval`` (4.7), ``get_interval_for_stream``,
``get_default_interval_for_ap_message``, ``handle_command_get_message_interval`` and
``mavlink_id_to_ap_message_id`` (libraries/GCS_MAVLink/GCS_Common.cpp), plus
``handle_request_data_stream`` (libraries/GCS_MAVLink/GCS_Param.cpp). The stream groups are
Rover/GCS_Mavlink.cpp (4.5) and libraries/GCS_MAVLink/GCS_MAVLink_Parameters.cpp (4.7).

When messages go out is ArduPilot's too (GCS_Common.cpp): HEARTBEAT and PARAM_VALUE are
scheduled each on its own (``deferred_message``); every other streamed message is in one of
ten buckets (``deferred_message_bucket``), one per interval, a message set to an interval no
bucket has going to a free one, or when none is free to the bucket of the closest interval
(``set_ap_message_interval``, ``remove_message_from_bucket``). A bucket's messages go out
together, in ``ap_message`` order (``next_deferred_bucket_message_to_send``): the state's
ATTITUDE and GLOBAL_POSITION_INT of the same instant, back to back, as the firmware sends
them. A bucket or a message set at time t first goes out one interval after t, then on a
regular clock (``update_send``: ``last_sent_ms += interval``, caught up to now when it is
more than an interval behind); the bucket due soonest goes first (``find_next_bucket_to_send``).
`StreamSchedule.due` answers for any time; the autopilot asks it once a 50 Hz loop, at the
loop's time, as Rover's scheduler runs ``update_send`` (`sitl.autopilot.Autopilot.due`).
Not modelled: ``get_reschedule_interval_ms``'s slow-downs (parameter and mission transfers,
``stream_slowdown_ms``) and ``update_send``'s time budget.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.rover.overrides import check_firmware, millis
from sitl.rover.params import STREAM_DEFAULT_RATES_HZ

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
DENIED = mavlink.MAV_RESULT_DENIED
FAILED = mavlink.MAV_RESULT_FAILED

_FLT_EPSILON = 1.1920928955078125e-07

#: Rover's SCHED_LOOP_RATE default (AP_Scheduler.cpp SCHEDULER_DEFAULT_LOOP_RATE, not Copter).
ROVER_LOOP_RATE_HZ = 50

_COMMON_GROUPS: dict[str, tuple[str, ...]] = {
    "EXT_STAT": ("SYS_STATUS", "POWER_STATUS", "MCU_STATUS", "MEMINFO", "MISSION_CURRENT",
                 "GPS_RAW_INT", "GPS_RTK", "GPS2_RAW", "GPS2_RTK", "NAV_CONTROLLER_OUTPUT",
                 "FENCE_STATUS", "POSITION_TARGET_GLOBAL_INT"),
    "POSITION": ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"),
    "RC_CHAN": ("SERVO_OUTPUT_RAW", "RC_CHANNELS", "RC_CHANNELS_RAW"),
    "EXTRA2": ("VFR_HUD",),
    "ADSB": ("ADSB_VEHICLE", "AIS_VESSEL"),
}
_RAW_SENS = ("RAW_IMU", "SCALED_IMU2", "SCALED_IMU3", "SCALED_PRESSURE", "SCALED_PRESSURE2",
             "SCALED_PRESSURE3")

#: Stream group -> MAVLink messages, by firmware (features behind #if assumed built in).
STREAM_GROUPS: dict[str, dict[str, tuple[str, ...]]] = {
    "4.5": {
        **_COMMON_GROUPS,
        "RAW_SENS": _RAW_SENS,
        "RAW_CTRL": ("RC_CHANNELS_SCALED",),  # MSG_SERVO_OUT
        "EXTRA1": ("ATTITUDE", "SIMSTATE", "AHRS2", "PID_TUNING"),
        "EXTRA3": ("AHRS", "WIND", "RANGEFINDER", "DISTANCE_SENSOR", "SYSTEM_TIME",
                   "BATTERY_STATUS", "GIMBAL_DEVICE_ATTITUDE_STATUS", "OPTICAL_FLOW",
                   "MAG_CAL_REPORT", "MAG_CAL_PROGRESS", "EKF_STATUS_REPORT", "VIBRATION",
                   "RPM", "WHEEL_DISTANCE", "ESC_TELEMETRY_1_TO_4", "EFI_STATUS"),
        "PARAMS": ("PARAM_VALUE",),
    },
    "4.7": {
        **_COMMON_GROUPS,
        "RAW_SENS": (*_RAW_SENS, "AIRSPEED"),
        "RAW_CTRL": (),
        "EXTRA1": ("ATTITUDE", "SIMSTATE", "AHRS2", "RPM", "PID_TUNING", "ESC_TELEMETRY_1_TO_4",
                   "WHEEL_DISTANCE", "GENERATOR_STATUS", "WINCH_STATUS", "EFI_STATUS"),
        "EXTRA3": ("AHRS", "WIND", "WATER_DEPTH", "DISTANCE_SENSOR", "SYSTEM_TIME",
                   "TERRAIN_REPORT", "TERRAIN_REQUEST", "BATTERY_STATUS",
                   "GIMBAL_DEVICE_ATTITUDE_STATUS", "OPTICAL_FLOW", "MAG_CAL_REPORT",
                   "MAG_CAL_PROGRESS", "EKF_STATUS_REPORT", "VIBRATION"),
        "PARAMS": ("PARAM_VALUE", "AVAILABLE_MODES"),
    },
}

_KNOWN_COMMON = (
    "HEARTBEAT", "HOME_POSITION", "GPS_GLOBAL_ORIGIN", "SYS_STATUS", "POWER_STATUS",
    "MCU_STATUS", "MEMINFO", "NAV_CONTROLLER_OUTPUT", "MISSION_CURRENT", "SERVO_OUTPUT_RAW",
    "RC_CHANNELS", "RC_CHANNELS_RAW", "RAW_IMU", "SCALED_IMU", "SCALED_IMU2", "SCALED_IMU3",
    "SCALED_PRESSURE", "SCALED_PRESSURE2", "SCALED_PRESSURE3", "GPS_RAW_INT", "GPS_RTK",
    "GPS2_RAW", "GPS2_RTK", "SYSTEM_TIME", "PARAM_VALUE", "FENCE_STATUS", "SIMSTATE",
    "SIM_STATE", "AHRS2", "AHRS", "ATTITUDE", "ATTITUDE_QUATERNION", "GLOBAL_POSITION_INT",
    "LOCAL_POSITION_NED", "VFR_HUD", "WIND", "RANGEFINDER", "DISTANCE_SENSOR", "TERRAIN_REQUEST",
    "OPTICAL_FLOW", "MAG_CAL_PROGRESS", "MAG_CAL_REPORT", "EKF_STATUS_REPORT", "PID_TUNING",
    "VIBRATION", "RPM", "MISSION_ITEM_REACHED", "ATTITUDE_TARGET", "POSITION_TARGET_GLOBAL_INT",
    "POSITION_TARGET_LOCAL_NED", "ADSB_VEHICLE", "BATTERY_STATUS", "EXTENDED_SYS_STATE",
    "AUTOPILOT_VERSION", "EFI_STATUS", "GENERATOR_STATUS", "WINCH_STATUS",
    "ESC_TELEMETRY_1_TO_4", "WATER_DEPTH", "HIGH_LATENCY2", "AIS_VESSEL",
)
#: MAVLink messages ``mavlink_id_to_ap_message_id`` knows (camera/gimbal entries left out).
KNOWN_MESSAGES: dict[str, frozenset[str]] = {
    "4.5": frozenset((*_KNOWN_COMMON, "RC_CHANNELS_SCALED", "HWSTATUS", "BATTERY2", "AOA_SSA")),
    "4.7": frozenset((*_KNOWN_COMMON, "HIGHRES_IMU", "TERRAIN_REPORT", "AIRSPEED",
                      "AVAILABLE_MODES", "AVAILABLE_MODES_MONITOR")),
}

#: ``enum ap_message`` (libraries/GCS_MAVLink/ap_message.h) as MAVLink messages, in order: the
#: order a bucket's messages go out in (the firmware's log agrees: ATTITUDE before
#: GLOBAL_POSITION_INT, GPS_RAW_INT before EKF_STATUS_REPORT). Others go after, by id.
AP_MESSAGE_ORDER = (
    "HEARTBEAT", "ATTITUDE", "ATTITUDE_QUATERNION", "GLOBAL_POSITION_INT", "SYS_STATUS",
    "POWER_STATUS", "MEMINFO", "NAV_CONTROLLER_OUTPUT", "MISSION_CURRENT", "VFR_HUD",
    "SERVO_OUTPUT_RAW", "RC_CHANNELS", "RC_CHANNELS_RAW", "RAW_IMU", "SCALED_IMU",
    "SCALED_IMU2", "SCALED_IMU3", "SCALED_PRESSURE", "SCALED_PRESSURE2", "SCALED_PRESSURE3",
    "GPS_RAW_INT", "GPS_RTK", "GPS2_RAW", "GPS2_RTK", "SYSTEM_TIME", "RC_CHANNELS_SCALED",
    "PARAM_VALUE", "FENCE_STATUS", "AHRS", "SIMSTATE", "SIM_STATE", "AHRS2", "HWSTATUS",
    "WIND", "RANGEFINDER", "DISTANCE_SENSOR", "TERRAIN_REQUEST", "BATTERY2",
    "OPTICAL_FLOW", "MAG_CAL_PROGRESS", "MAG_CAL_REPORT", "EKF_STATUS_REPORT",
    "LOCAL_POSITION_NED", "PID_TUNING", "VIBRATION", "RPM", "WHEEL_DISTANCE",
    "MISSION_ITEM_REACHED", "POSITION_TARGET_GLOBAL_INT", "POSITION_TARGET_LOCAL_NED",
    "ADSB_VEHICLE", "BATTERY_STATUS", "AOA_SSA", "ESC_TELEMETRY_1_TO_4", "EXTENDED_SYS_STATE",
    "AUTOPILOT_VERSION", "EFI_STATUS", "GENERATOR_STATUS", "WINCH_STATUS", "WATER_DEPTH",
    "HIGH_LATENCY2", "AIS_VESSEL",
)  # fmt: skip
#: Streamed messages scheduled each on its own (``GCS_MAVLINK::deferred_message``), not in a
#: bucket.
ON_THEIR_OWN = frozenset((mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_PARAM_VALUE))
#: ``GCS_MAVLINK::deferred_message_bucket[10]`` (GCS.h).
BUCKETS = 10

#: REQUEST_DATA_STREAM stream ids -> group (GCS_Param.cpp ``handle_request_data_stream``).
DATA_STREAM_GROUPS: dict[int, str] = {
    mavlink.MAV_DATA_STREAM_RAW_SENSORS: "RAW_SENS",
    mavlink.MAV_DATA_STREAM_EXTENDED_STATUS: "EXT_STAT",
    mavlink.MAV_DATA_STREAM_RC_CHANNELS: "RC_CHAN",
    mavlink.MAV_DATA_STREAM_RAW_CONTROLLER: "RAW_CTRL",
    mavlink.MAV_DATA_STREAM_POSITION: "POSITION",
    mavlink.MAV_DATA_STREAM_EXTRA1: "EXTRA1",
    mavlink.MAV_DATA_STREAM_EXTRA2: "EXTRA2",
    mavlink.MAV_DATA_STREAM_EXTRA3: "EXTRA3",
}


#: Ids of messages newer than some pymavlink releases (MAVLink common.xml).
_EXTRA_IDS = {"AVAILABLE_MODES": 435, "AVAILABLE_MODES_MONITOR": 437}


def msg_id(name: str) -> int:
    """MAVLink message id of ``name`` (e.g. "AIS_VESSEL" -> 301)."""
    mid = getattr(mavlink, f"MAVLINK_MSG_ID_{name}", None)
    return _EXTRA_IDS[name] if mid is None else mid


def interval_for_rate(rate_hz: int) -> int:
    """``GCS_MAVLINK::get_interval_for_stream``: 1000/rate ms (C division), 0 off, <= 60 s."""
    if rate_hz == 0:
        return 0
    ret = int(1000 / rate_hz) & 0xFFFFFFFF  # uint32_t of an int division
    return min(ret, 60000)


def loop_cap_ms(interval_ms: int, loop_rate_hz: int = ROVER_LOOP_RATE_HZ) -> int:
    """Fastest interval the scheduler allows: ``cap_message_interval`` (0.8 x loop rate).

    4.5 applies the same rule inline in ``set_ap_message_interval``.
    """
    period_us = 1_000_000 // loop_rate_hz  # AP_Scheduler::_loop_period_us
    if interval_ms != 0 and interval_ms * 800 < period_us:
        return int(period_us / 800.0)
    return interval_ms


_ORDER = {msg_id(name): i for i, name in enumerate(AP_MESSAGE_ORDER)}


def _send_order(mid: int) -> tuple[int, int]:
    """A message's place in a bucket's output (`AP_MESSAGE_ORDER`)."""
    return (_ORDER.get(mid, len(_ORDER)), mid)


@dataclass
class _Slot:
    """A bucket (``deferred_message_bucket_t``), or a message on its own: its interval
    (0: a free bucket), its messages and when it last went out (ms since boot)."""

    interval_ms: int = 0
    ids: set[int] = field(default_factory=set)
    last_sent_ms: int = 0

    def wait_ms(self, now_ms: int) -> int:
        """How long until it is due (0: due, or overdue)."""
        return max(0, self.interval_ms - (now_ms - self.last_sent_ms))

    def remove(self, mid: int) -> None:
        """``remove_message_from_bucket``: an empty bucket is freed."""
        self.ids.discard(mid)
        if not self.ids:
            self.interval_ms = self.last_sent_ms = 0

    def sent(self, now_ms: int) -> None:
        """``update_send``'s reschedule: on a regular clock, caught up when far behind."""
        self.last_sent_ms += self.interval_ms
        if now_ms - self.last_sent_ms > self.interval_ms:
            self.last_sent_ms = now_ms


class StreamSchedule:
    """Message intervals of one MAVLink link (0 ms = not sent) and when each goes out
    (`due`; see the module docstring): times in seconds since boot."""

    def __init__(self, firmware: str = "4.5", rates_hz: Mapping[str, int] | None = None,
                 loop_rate_hz: int = ROVER_LOOP_RATE_HZ, ignore_streamrate: bool = False) -> None:
        self.firmware = check_firmware(firmware)
        self.loop_rate_hz = loop_rate_hz
        # SERIALn_OPTIONS "Ignore Streamrate" (4.5) / MAVn_OPTIONS bit 2 (4.7)
        self.ignore_streamrate = ignore_streamrate
        self.rates_hz = {**STREAM_DEFAULT_RATES_HZ, **(rates_hz or {})}
        self._groups = STREAM_GROUPS[firmware]
        self._known = {msg_id(n) for n in KNOWN_MESSAGES[firmware]}
        self._own: dict[int, _Slot] = {}
        self._buckets = [_Slot() for _ in range(BUCKETS)]
        for group in self.rates_hz:  # initialise_message_intervals_from_streamrates
            self._init_group(group, 0)
        self._set(msg_id("HEARTBEAT"), 1000, 0)

    def _init_group(self, group: str, now_ms: int) -> None:
        """``initialise_message_intervals_for_stream``."""
        interval = interval_for_rate(self.rates_hz[group])
        for name in self._groups[group]:
            self._set(msg_id(name), interval, now_ms)

    def _set(self, mid: int, interval_ms: int, now_ms: int) -> None:
        """``set_ap_message_interval``: PARAM_VALUE forced into 100..1000 ms, loop cap; a
        message of `ON_THEIR_OWN` restarts its clock, any other goes to a bucket."""
        if mid == mavlink.MAVLINK_MSG_ID_PARAM_VALUE:
            interval_ms = 100 if interval_ms == 0 else min(interval_ms, 1000)
        interval_ms = loop_cap_ms(interval_ms, self.loop_rate_hz)
        if mid in ON_THEIR_OWN:
            self._own[mid] = _Slot(interval_ms, {mid}, now_ms)
            return
        used = [b for b in self._buckets if b.interval_ms]
        current = next((b for b in used if mid in b.ids), None)
        closest = min(used, key=lambda b: abs(b.interval_ms - interval_ms), default=None)
        free = next((b for b in self._buckets if not b.interval_ms), None)
        if current is not None:
            if closest is current and current.interval_ms == interval_ms:
                return
            current.remove(mid)
            if free is None and not current.ids:
                free = current
        if interval_ms == 0:
            return
        if free is not None and (closest is None or closest.interval_ms != interval_ms):
            free.interval_ms, free.last_sent_ms = interval_ms, now_ms
            closest = free
        assert closest is not None  # ten buckets: one is free or in use
        closest.ids.add(mid)

    def intervals(self) -> tuple[tuple[int, int], ...]:
        """(message id, interval ms) of every message scheduled, sorted."""
        ids = {*self._own, *(m for b in self._buckets for m in b.ids)}
        return tuple(sorted((m, self.interval_ms(m)) for m in ids))

    def interval_ms(self, mid: int) -> int:
        """Current interval of message ``mid`` in ms (its bucket's); 0 = not sent
        (``get_ap_message_interval``)."""
        own = self._own.get(mid)
        if own is not None:
            return own.interval_ms
        return next((b.interval_ms for b in self._buckets if mid in b.ids), 0)

    def default_interval_ms(self, mid: int) -> int | None:
        """``get_default_interval_for_ap_message``: heartbeat 1000, else its stream's interval."""
        if mid == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            return 1000
        for group, names in self._groups.items():
            if any(msg_id(n) == mid for n in names):
                return interval_for_rate(self.rates_hz[group])
        return None

    def set_message_interval(
        self, param1: float, param2: float, param3: float = 0.0, now_s: float = 0.0
    ) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL (message id, interval us, instance) at `now_s`;
        returns MAV_RESULT."""
        if self.firmware == "4.7" and abs(param3) >= _FLT_EPSILON:  # !is_zero(packet.param3)
            return DENIED
        mid, interval_us = int(param1), int(param2)
        if mid not in self._known:
            return DENIED
        if interval_us == 0:
            interval_ms = self.default_interval_ms(mid) or 0
        elif interval_us == -1:
            interval_ms = 0
        elif interval_us < 0 and self.firmware == "4.7":
            return DENIED
        elif interval_us < 1000:  # 4.5: also every negative other than -1
            interval_ms = 1
        elif interval_us > 60_000_000:
            interval_ms = 60000
        else:
            interval_ms = interval_us // 1000
        if (self.firmware == "4.7" and interval_ms != 0
                and loop_cap_ms(interval_ms, self.loop_rate_hz) > interval_ms):
            return DENIED
        self._set(mid, interval_ms, millis(now_s))
        return ACCEPTED

    def get_message_interval(self, param1: float) -> tuple[int, int]:
        """MAV_CMD_GET_MESSAGE_INTERVAL -> (MAV_RESULT, MESSAGE_INTERVAL.interval_us)."""
        mid = int(param1)
        if mid >= 2 << 15 or mid not in self._known:
            return FAILED, 0
        interval = self.interval_ms(mid)
        return ACCEPTED, (interval * 1000 if interval else -1)

    def request_data_stream(
        self, stream_id: int, rate_hz: int, start_stop: int, now_s: float = 0.0
    ) -> None:
        """REQUEST_DATA_STREAM at `now_s`: sets the group rate and re-initialises its messages.

        start_stop 0 = rate 0, 1 = ``rate_hz``, anything else is ignored;
        MAV_DATA_STREAM_ALL sets every group except PARAMS (ADSB included).
        """
        if self.ignore_streamrate or start_stop not in (0, 1):
            return
        freq = rate_hz if start_stop == 1 else 0
        if stream_id == mavlink.MAV_DATA_STREAM_ALL:
            groups = [g for g in self.rates_hz if g != "PARAMS"]
        elif stream_id in DATA_STREAM_GROUPS:
            groups = [DATA_STREAM_GROUPS[stream_id]]
        else:
            return
        for group in groups:
            self.rates_hz[group] = freq
            self._init_group(group, millis(now_s))

    def due(self, now_s: float, sendable: Collection[int]) -> tuple[list[int], list[int]]:
        """The messages that go out at `now_s`, of those in `sendable`: (those on their own,
        the buckets'), in the order ``update_send`` sends them; each slot sent is
        rescheduled."""
        now_ms = millis(now_s)
        own: list[int] = []
        for mid, slot in sorted(self._own.items()):
            if slot.interval_ms and slot.wait_ms(now_ms) == 0:
                slot.sent(now_ms)
                if mid in sendable:
                    own.append(mid)
        streamed: list[int] = []
        while True:
            used = [b for b in self._buckets if b.ids]
            nxt = min(used, key=lambda b: b.wait_ms(now_ms), default=None)
            if nxt is None or nxt.wait_ms(now_ms) > 0:
                return own, streamed
            streamed += sorted((m for m in nxt.ids if m in sendable), key=_send_order)
            nxt.sent(now_ms)
