"""Per-link message intervals as ArduPilot Rover keeps them: stream groups, SET_MESSAGE_INTERVAL.

Ports ``GCS_MAVLINK::handle_command_set_message_interval``, ``set_message_interval``,
``set_ap_message_interval``, ``cap_message_interval`` (4.7), ``get_interval_for_stream``,
``get_default_interval_for_ap_message``, ``handle_command_get_message_interval`` and
``mavlink_id_to_ap_message_id`` (libraries/GCS_MAVLink/GCS_Common.cpp), plus
``handle_request_data_stream`` (libraries/GCS_MAVLink/GCS_Param.cpp). The stream groups are
Rover/GCS_Mavlink.cpp (4.5) and libraries/GCS_MAVLink/GCS_MAVLink_Parameters.cpp (4.7).
ArduPilot's buckets (messages sharing a slot at the closest interval) are not modelled.
"""

from __future__ import annotations

from collections.abc import Mapping

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.rover.overrides import check_firmware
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


class StreamSchedule:
    """Message intervals of one MAVLink link (0 ms = not sent)."""

    def __init__(self, firmware: str = "4.5", rates_hz: Mapping[str, int] | None = None,
                 loop_rate_hz: int = ROVER_LOOP_RATE_HZ, ignore_streamrate: bool = False) -> None:
        self.firmware = check_firmware(firmware)
        self.loop_rate_hz = loop_rate_hz
        # SERIALn_OPTIONS "Ignore Streamrate" (4.5) / MAVn_OPTIONS bit 2 (4.7)
        self.ignore_streamrate = ignore_streamrate
        self.rates_hz = {**STREAM_DEFAULT_RATES_HZ, **(rates_hz or {})}
        self._groups = STREAM_GROUPS[firmware]
        self._known = {msg_id(n) for n in KNOWN_MESSAGES[firmware]}
        self._interval: dict[int, int] = {}
        for group in self.rates_hz:  # initialise_message_intervals_from_streamrates
            self._init_group(group)
        self._set(msg_id("HEARTBEAT"), 1000)

    def _init_group(self, group: str) -> None:
        """``initialise_message_intervals_for_stream``."""
        interval = interval_for_rate(self.rates_hz[group])
        for name in self._groups[group]:
            self._set(msg_id(name), interval)

    def _set(self, mid: int, interval_ms: int) -> None:
        """``set_ap_message_interval``: PARAM_VALUE forced into 100..1000 ms, loop cap."""
        if mid == mavlink.MAVLINK_MSG_ID_PARAM_VALUE:
            interval_ms = 100 if interval_ms == 0 else min(interval_ms, 1000)
        self._interval[mid] = loop_cap_ms(interval_ms, self.loop_rate_hz)

    def intervals(self) -> tuple[tuple[int, int], ...]:
        """(message id, interval ms) of every message, sorted: the schedule's whole state."""
        return tuple(sorted(self._interval.items()))

    def interval_ms(self, mid: int) -> int:
        """Current interval of message ``mid`` in ms; 0 = not sent."""
        return self._interval.get(mid, 0)

    def default_interval_ms(self, mid: int) -> int | None:
        """``get_default_interval_for_ap_message``: heartbeat 1000, else its stream's interval."""
        if mid == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            return 1000
        for group, names in self._groups.items():
            if any(msg_id(n) == mid for n in names):
                return interval_for_rate(self.rates_hz[group])
        return None

    def set_message_interval(self, param1: float, param2: float, param3: float = 0.0) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL (message id, interval us, instance); returns MAV_RESULT."""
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
        self._set(mid, interval_ms)
        return ACCEPTED

    def get_message_interval(self, param1: float) -> tuple[int, int]:
        """MAV_CMD_GET_MESSAGE_INTERVAL -> (MAV_RESULT, MESSAGE_INTERVAL.interval_us)."""
        mid = int(param1)
        if mid >= 2 << 15 or mid not in self._known:
            return FAILED, 0
        interval = self.interval_ms(mid)
        return ACCEPTED, (interval * 1000 if interval else -1)

    def request_data_stream(self, stream_id: int, rate_hz: int, start_stop: int) -> None:
        """REQUEST_DATA_STREAM: sets the group rate and re-initialises its messages.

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
            self._init_group(group)

    def due(self, mid: int, last_sent: float | None, now: float) -> bool:
        """Whether message ``mid`` last sent at ``last_sent`` (s) is due at ``now`` (s)."""
        interval = self.interval_ms(mid)
        if interval == 0:
            return False
        return last_sent is None or (now - last_sent) * 1000.0 >= interval - 1e-6
