"""The autopilot's protocol state machine, without I/O: ArduPilot Rover as the wire sees it.

`Autopilot` is fed decoded MAVLink messages and the simulated time and answers with the
messages to send back; it keeps the mode, the arming state, RC overrides, actuator values,
the parameter table and the stream schedule, and turns them into the normalised setpoints
of the two thruster outputs. Nothing here reads a clock or touches a socket.

Outputs follow ArduPilot's boat wiring: SERVO1 drives the port thruster, SERVO3 the
starboard one, and each output's SERVOn_FUNCTION says where its value comes from:

| function | source | modes |
|---|---|---|
| 73 / 74 ThrottleLeft / Right | skid mixer of RC throttle and steering | MANUAL only |
| 51-66 RCIN1-RCIN16 | that RC channel passed through | any |
| 184-189 Actuator1-6 | the last MAV_CMD_DO_SET_ACTUATOR value, no timeout | any |

The mixer reads RCMAP_THROTTLE and RCMAP_ROLL; in every mode but MANUAL it holds the boat
(zero thrust), since the SITL has no navigation controllers.

Disarmed, every output is at trim (zero thrust). An RC override lasts RC_OVERRIDE_TIME
seconds after the last RC_CHANNELS_OVERRIDE that set it, and is accepted only from system
SYSID_MYGCS, as in ArduPilot.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from usv_companion.control.allocation import ThrusterMap
from usv_companion.mavlink.output import OutputConfig
from usv_companion.mavlink.protocol import ROVER_MODE_NAMES, ROVER_MODES, skid_mix
from usv_companion.sitl_settings import SitlConfig

SYSID = 1
COMPID = 1
UINT16_MAX = 65535

#: SERVOn_FUNCTION values (ArduPilot SRV_Channel::Function).
FUNC_THROTTLE_LEFT = 73
FUNC_THROTTLE_RIGHT = 74
FUNC_RCIN1 = 51
FUNC_ACTUATOR1 = 184
#: The outputs wired to the port and starboard thrusters.
LEFT_SERVO = 1
RIGHT_SERVO = 3

#: Streamed messages, grouped as ArduPilot's SRx_ stream groups (REQUEST_DATA_STREAM).
STREAM_GROUPS: dict[int, tuple[int, ...]] = {
    mavlink.MAV_DATA_STREAM_EXTENDED_STATUS: (
        mavlink.MAVLINK_MSG_ID_SYS_STATUS,
        mavlink.MAVLINK_MSG_ID_GPS_RAW_INT,
    ),
    mavlink.MAV_DATA_STREAM_RC_CHANNELS: (
        mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,
        mavlink.MAVLINK_MSG_ID_RC_CHANNELS,
    ),
    mavlink.MAV_DATA_STREAM_POSITION: (
        mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
        mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    ),
    mavlink.MAV_DATA_STREAM_EXTRA1: (mavlink.MAVLINK_MSG_ID_ATTITUDE,),
    mavlink.MAV_DATA_STREAM_EXTRA2: (mavlink.MAVLINK_MSG_ID_VFR_HUD,),
    mavlink.MAV_DATA_STREAM_EXTRA3: (mavlink.MAVLINK_MSG_ID_SYSTEM_TIME,),
}
GROUPED: tuple[int, ...] = tuple(i for ids in STREAM_GROUPS.values() for i in ids)
#: Messages that can also be asked for once with MAV_CMD_REQUEST_MESSAGE.
ON_REQUEST: tuple[int, ...] = (
    mavlink.MAVLINK_MSG_ID_HEARTBEAT,
    mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
    mavlink.MAVLINK_MSG_ID_AIS_VESSEL,
    mavlink.MAVLINK_MSG_ID_FOLLOW_TARGET,
    *GROUPED,
)

Message = Any  # a pymavlink MAVLink_message
#: Commands whose first two parameters are whole numbers (mode, message id, interval).
_INDEX_COMMANDS = frozenset(
    (
        mavlink.MAV_CMD_DO_SET_MODE,
        mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
        mavlink.MAV_CMD_GET_MESSAGE_INTERVAL,
        mavlink.MAV_CMD_REQUEST_MESSAGE,
    )
)


@dataclass
class Param:
    """One parameter: its value and whether PARAM_SET may change it."""

    value: float
    writable: bool = True


def default_params(output: OutputConfig, cfg: SitlConfig) -> dict[str, Param]:
    """The parameter table the SITL boots with, wired for the mission's output mode."""
    if output.mode == "rc_skid":
        left, right = FUNC_THROTTLE_LEFT, FUNC_THROTTLE_RIGHT
    elif output.mode == "rc_passthrough":
        left = FUNC_RCIN1 + output.left_channel - 1
        right = FUNC_RCIN1 + output.right_channel - 1
    else:
        left = FUNC_ACTUATOR1 + output.left_actuator - 1
        right = FUNC_ACTUATOR1 + output.right_actuator - 1
    tm = output.thrusters
    params = {
        "SYSID_THISMAV": Param(SYSID, writable=False),
        "SYSID_MYGCS": Param(cfg.gcs_sysid),
        "FRAME_CLASS": Param(2, writable=False),  # boat
        "INITIAL_MODE": Param(ROVER_MODES["MANUAL"], writable=False),
        "RC_OVERRIDE_TIME": Param(cfg.rc_override_time_s),
        "RCMAP_ROLL": Param(output.steering_channel),
        "RCMAP_THROTTLE": Param(output.throttle_channel),
    }
    for servo, function in ((LEFT_SERVO, left), (RIGHT_SERVO, right)):
        params[f"SERVO{servo}_FUNCTION"] = Param(function)
        params[f"SERVO{servo}_MIN"] = Param(tm.pwm_min, writable=False)
        params[f"SERVO{servo}_TRIM"] = Param(tm.pwm_trim, writable=False)
        params[f"SERVO{servo}_MAX"] = Param(tm.pwm_max, writable=False)
    return params


def _base_mode(mode: int, armed: bool) -> int:
    flags = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if armed:
        flags |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    name = ROVER_MODE_NAMES.get(mode, "")
    if name == "MANUAL":
        flags |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    else:
        flags |= mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
    if name in ("AUTO", "GUIDED", "RTL", "SMART_RTL", "LOITER", "FOLLOW", "DOCK", "CIRCLE"):
        flags |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    return flags


def _ack(command: int, result: int, msg: Message) -> Message:
    return mavlink.MAVLink_command_ack_message(
        command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
    )


class Autopilot:
    """Modes, arming, RC overrides, actuators, parameters and stream schedule of the SITL.

    `handle(msg, t)` answers one message; `setpoints(t)` gives the normalised port and
    starboard outputs; `due(t)` lists the message ids whose stream interval has elapsed.
    """

    def __init__(self, output: OutputConfig, cfg: SitlConfig) -> None:
        self.thrusters: ThrusterMap = output.thrusters
        self.params = default_params(output, cfg)
        self.mode = int(self.params["INITIAL_MODE"].value)
        self.armed = False
        self.rc: dict[int, tuple[int, float]] = {}  # channel -> (PWM, time it was set)
        self.actuators = [0.0] * 6
        default = 1.0 / cfg.stream_rate_hz if cfg.stream_rate_hz > 0 else 0.0
        self.default_interval: dict[int, float] = dict.fromkeys(GROUPED, default)
        self.default_interval[mavlink.MAVLINK_MSG_ID_HEARTBEAT] = 1.0
        self.default_interval[mavlink.MAVLINK_MSG_ID_AIS_VESSEL] = cfg.ais_interval_s
        self.default_interval[mavlink.MAVLINK_MSG_ID_FOLLOW_TARGET] = cfg.radar_interval_s
        self.interval = dict(self.default_interval)  # s; 0 = not streamed
        self.next_due = dict.fromkeys(self.interval, 0.0)
        self.requested: list[int] = []
        self.handlers: dict[int, Callable[[Message, float], list[Message]]] = {
            mavlink.MAVLINK_MSG_ID_COMMAND_LONG: self._command,
            mavlink.MAVLINK_MSG_ID_COMMAND_INT: self._command,
            mavlink.MAVLINK_MSG_ID_SET_MODE: self._set_mode_msg,
            mavlink.MAVLINK_MSG_ID_RC_CHANNELS_OVERRIDE: self._rc_override,
            mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: self._param_list,
            mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ: self._param_read,
            mavlink.MAVLINK_MSG_ID_PARAM_SET: self._param_set,
            mavlink.MAVLINK_MSG_ID_REQUEST_DATA_STREAM: self._data_stream,
        }

    # -- input -------------------------------------------------------------------------

    def handle(self, msg: Message, t: float) -> list[Message]:
        """Process one received message at simulated time t; return the replies."""
        handler = self.handlers.get(msg.get_msgId())
        if handler is None or not self._for_us(msg):
            return []
        return handler(msg, t)

    @staticmethod
    def _for_us(msg: Message) -> bool:
        target = getattr(msg, "target_system", 0)
        component = getattr(msg, "target_component", 0)
        return target in (0, SYSID) and component in (0, COMPID)

    def _command(self, msg: Message, t: float) -> list[Message]:
        cmd = msg.command
        if msg.get_msgId() == mavlink.MAVLINK_MSG_ID_COMMAND_INT:
            p = [msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z]
        else:
            p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
        extra: list[Message] = []
        if cmd in _INDEX_COMMANDS and not all(math.isfinite(v) for v in p[:2]):
            result = mavlink.MAV_RESULT_DENIED  # a NaN or infinite mode or message id
        elif cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            result = self._arm(p[0])
        elif cmd == mavlink.MAV_CMD_DO_SET_MODE:
            result = self._set_mode(int(p[0]), int(p[1]))
        elif cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(int(p[0]), p[1])
        elif cmd == mavlink.MAV_CMD_GET_MESSAGE_INTERVAL:
            result, extra = self._get_interval(int(p[0]))
        elif cmd == mavlink.MAV_CMD_REQUEST_MESSAGE:
            result = self._request(int(p[0]))
        elif cmd == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            result = self._request(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        elif cmd == mavlink.MAV_CMD_DO_SET_ACTUATOR:
            result = self._set_actuators(p)
        else:
            result = mavlink.MAV_RESULT_UNSUPPORTED
        return [_ack(cmd, result, msg), *extra]

    def _arm(self, value: float) -> int:
        if value not in (0.0, 1.0):
            return mavlink.MAV_RESULT_DENIED
        self.armed = value == 1.0
        return mavlink.MAV_RESULT_ACCEPTED

    def _set_mode(self, base_mode: int, custom_mode: int) -> int:
        if not base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return mavlink.MAV_RESULT_DENIED
        if custom_mode not in ROVER_MODE_NAMES or ROVER_MODE_NAMES[custom_mode] == "INITIALIZING":
            return mavlink.MAV_RESULT_DENIED
        self.mode = custom_mode
        return mavlink.MAV_RESULT_ACCEPTED

    def _set_mode_msg(self, msg: Message, t: float) -> list[Message]:
        result = self._set_mode(msg.base_mode, msg.custom_mode)
        return [_ack(mavlink.MAVLINK_MSG_ID_SET_MODE, result, msg)]

    def _set_interval(self, msg_id: int, interval_us: float) -> int:
        if msg_id not in self.interval:
            return mavlink.MAV_RESULT_UNSUPPORTED
        if interval_us == -1:
            self.interval[msg_id] = 0.0
        elif interval_us == 0:
            self.interval[msg_id] = self.default_interval[msg_id]
        elif interval_us > 0:
            self.interval[msg_id] = interval_us * 1e-6
        else:
            return mavlink.MAV_RESULT_DENIED
        self.next_due[msg_id] = 0.0
        return mavlink.MAV_RESULT_ACCEPTED

    def _get_interval(self, msg_id: int) -> tuple[int, list[Message]]:
        if msg_id not in self.interval:
            return mavlink.MAV_RESULT_UNSUPPORTED, []
        iv = self.interval[msg_id]
        us = round(iv * 1e6) if iv > 0 else -1
        return mavlink.MAV_RESULT_ACCEPTED, [mavlink.MAVLink_message_interval_message(msg_id, us)]

    def _request(self, msg_id: int) -> int:
        if msg_id not in ON_REQUEST:
            return mavlink.MAV_RESULT_UNSUPPORTED
        self.requested.append(msg_id)
        return mavlink.MAV_RESULT_ACCEPTED

    def _set_actuators(self, p: list[float]) -> int:
        if p[6] != 0:
            return mavlink.MAV_RESULT_UNSUPPORTED  # only actuators 1-6 exist
        for i, value in enumerate(p[:6]):
            if not math.isnan(value):
                self.actuators[i] = max(-1.0, min(1.0, value))
        return mavlink.MAV_RESULT_ACCEPTED

    def _rc_override(self, msg: Message, t: float) -> list[Message]:
        if msg.get_srcSystem() != int(self.params["SYSID_MYGCS"].value):
            return []
        for ch in range(1, 19):
            raw = getattr(msg, f"chan{ch}_raw")
            if ch <= 8:
                release, ignore = raw == 0, raw == UINT16_MAX
            else:
                release, ignore = raw == UINT16_MAX - 1, raw in (0, UINT16_MAX)
            if release:
                self.rc.pop(ch, None)
            elif not ignore:
                self.rc[ch] = (raw, t)
        return []

    def _data_stream(self, msg: Message, t: float) -> list[Message]:
        ids = GROUPED if msg.req_stream_id == mavlink.MAV_DATA_STREAM_ALL else ()
        ids = STREAM_GROUPS.get(msg.req_stream_id, ids)
        rate = msg.req_message_rate if msg.start_stop else 0
        for msg_id in ids:
            self.interval[msg_id] = 1.0 / rate if rate > 0 else 0.0
            self.next_due[msg_id] = 0.0
        return []

    # -- parameters --------------------------------------------------------------------

    def param_value(self, name: str) -> Message:
        """PARAM_VALUE of one parameter."""
        names = list(self.params)
        return mavlink.MAVLink_param_value_message(
            name.encode(),
            float(self.params[name].value),
            mavlink.MAV_PARAM_TYPE_REAL32,
            len(names),
            names.index(name),
        )

    def _param_list(self, msg: Message, t: float) -> list[Message]:
        return [self.param_value(n) for n in self.params]

    def _param_read(self, msg: Message, t: float) -> list[Message]:
        names = list(self.params)
        if 0 <= msg.param_index < len(names):
            return [self.param_value(names[msg.param_index])]
        name = _param_name(msg.param_id)
        return [self.param_value(name)] if name in self.params else []

    def _param_set(self, msg: Message, t: float) -> list[Message]:
        name = _param_name(msg.param_id)
        if name not in self.params:
            return []
        param = self.params[name]
        if param.writable and math.isfinite(msg.param_value):
            param.value = float(msg.param_value)
        return [self.param_value(name)]

    # -- outputs -----------------------------------------------------------------------

    def rc_value(self, ch: int, t: float) -> int | None:
        """The overridden PWM of RC channel ch, or None once released or timed out."""
        entry = self.rc.get(ch)
        timeout = self.params["RC_OVERRIDE_TIME"].value
        if entry is None or timeout == 0:
            return None
        pwm, since = entry
        if timeout > 0 and t - since > timeout:
            return None
        return pwm

    def _rc_normalised(self, ch: int, t: float) -> float:
        pwm = self.rc_value(ch, t)
        return 0.0 if pwm is None else self.thrusters.normalised_from_pwm(pwm)

    def _output(self, servo: int, t: float) -> float:
        function = int(self.params[f"SERVO{servo}_FUNCTION"].value)
        if function in (FUNC_THROTTLE_LEFT, FUNC_THROTTLE_RIGHT):
            if ROVER_MODE_NAMES.get(self.mode) != "MANUAL":
                return 0.0
            throttle = self._rc_normalised(int(self.params["RCMAP_THROTTLE"].value), t)
            steering = self._rc_normalised(int(self.params["RCMAP_ROLL"].value), t)
            left, right = skid_mix(throttle, steering)
            return left if function == FUNC_THROTTLE_LEFT else right
        if FUNC_RCIN1 <= function < FUNC_RCIN1 + 16:
            return self._rc_normalised(function - FUNC_RCIN1 + 1, t)
        if FUNC_ACTUATOR1 <= function < FUNC_ACTUATOR1 + 6:
            return self.actuators[function - FUNC_ACTUATOR1]
        return 0.0

    def setpoints(self, t: float) -> tuple[float, float]:
        """Normalised port and starboard thruster outputs in [-1, 1] at time t."""
        if not self.armed:
            return 0.0, 0.0
        return self._output(LEFT_SERVO, t), self._output(RIGHT_SERVO, t)

    # -- streams -----------------------------------------------------------------------

    def due(self, t: float) -> list[int]:
        """Ids of the messages to send at time t: the requested ones and the streams due."""
        out, self.requested = self.requested, []
        for msg_id, iv in self.interval.items():
            if iv > 0 and t >= self.next_due[msg_id] - 1e-9:
                out.append(msg_id)
                # the next slot on the interval's grid after t: no drift, no bursts
                self.next_due[msg_id] = (math.floor(t / iv + 1e-9) + 1) * iv
        return out

    def heartbeat(self) -> Message:
        """HEARTBEAT of a Rover in boat frame."""
        return mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_SURFACE_BOAT,
            mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
            _base_mode(self.mode, self.armed),
            self.mode,
            mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY,
            3,
        )


def _param_name(raw: bytes | str) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode(errors="replace")
    return raw.split("\x00", 1)[0]
