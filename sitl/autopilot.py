"""The autopilot's protocol state machine, without I/O: a stock ArduPilot Rover boat.

`Autopilot` is fed decoded MAVLink messages and the simulated time since boot and answers
with the messages to send back. It keeps Rover's parameter table (`sitl.rover.params`: the
defaults of a factory-fresh boat, then a parameter file, then PARAM_SET), the mode, the
arming state, the RC overrides (`sitl.rover.overrides`), the stream schedule
(`sitl.rover.streams`) and the failsafes, and runs Rover's 50 Hz loop (`update`): radio and
GCS failsafes, then MANUAL's pilot input (`sitl.rover.rc_input`) through the skid mixer
(`sitl.rover.motors`) to the SERVOn PWMs. Nothing here reads a clock or touches a socket.

What each output does follows its SERVOn_FUNCTION, as `SRV_Channel` and `AP_MotorsUGV` do:

| function | source | modes |
|---|---|---|
| 73 / 74 ThrottleLeft / Right | skid mixer of MANUAL's steering, throttle | MANUAL (1) |
| 26 GroundSteering, 70 Throttle | a non-skid rover's steering, throttle (2) | MANUAL (1) |
| 51-66 RCIN1-RCIN16 | that RC channel's PWM passed through | any, armed or not (3) |
| anything else, Actuator1-6 | SERVOn_TRIM: Rover drives no actuator outputs | - |

(1) Every other mode holds the boat (the SITL has no navigation controllers); disarmed,
SERVOn_TRIM (or no pulses with MOT_SAFE_DISARM 1). (2) A factory-fresh boat's wiring.
(3) Untouched by failsafes; without a receiver the last override's PWM stays.

The RC receiver is ArduPilot SITL's simulated one, selected by SIM_RC_FAIL
(`libraries/SITL/SITL.cpp`; read by `SITL_State::_read_rc_sitl_input` in AP_HAL_SITL):
0 (the default) a receiver of 8 channels whose sticks sit at 1500 (channels 5-8 at the
SITL's 1800/1000/1000/1800), so a lapsed override hands back to them and MANUAL stays; 1
no receiver, so the last override's PWM stays, the radio failsafe follows and arming is
refused while it is on; 2 a receiver centred but for the throttle at 950 (above the
default FS_THR_VALUE 910).

The boat's wiring is fixed: SERVO1 drives the port thruster, SERVO3 the starboard one.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.rover import motors, rc_input
from sitl.rover.overrides import OverrideConfig, Overrides, millis
from sitl.rover.params import ParamTable, param_name
from sitl.rover.streams import StreamSchedule
from usv_companion.mavlink.protocol import ROVER_MODE_NAMES, ROVER_MODES

SYSID = 1
COMPID = 1
UINT16_MAX = 65535
#: The outputs wired to the port and starboard thrusters.
LEFT_SERVO = 1
RIGHT_SERVO = 3
#: SERVOn_FUNCTION values (SRV_Channel::Function).
FUNC_GROUND_STEERING = 26
FUNC_THROTTLE = 70
FUNC_THROTTLE_LEFT = 73
FUNC_THROTTLE_RIGHT = 74
FUNC_RCIN1 = 51
#: The simulated receiver's 8 channels (AP_HAL_SITL `SITL_State`'s pwm_input, as the 4.7
#: firmware reports them in RC_CHANNELS: chancount 8), and with SIM_RC_FAIL 2
#: (SITL_RCFail_Throttle950) every one centred but the throttle's; `RCInput::read` of a
#: channel beyond them is 0.
RECEIVER_PWM = (1500, 1500, 1500, 1500, 1800, 1000, 1000, 1800)
RECEIVER_THROTTLE_950 = (1500, 1500, 950, 1500, 1500, 1500, 1500, 1500)
#: Rover's main loop rate (SCHED_LOOP_RATE default), Hz.
LOOP_HZ = 50
#: `Rover::radio_failsafe_check`: no valid RC input for this long is a radio failsafe (s).
RADIO_FAILSAFE_S = 0.5
#: FS_ACTION values (Rover/defines.h, FailsafeAction) and the modes they switch to.
FS_ACTION_MODES = {1: "RTL", 2: "HOLD", 3: "RTL", 4: "HOLD", 5: "HOLD"}
#: Modes whose HEARTBEAT carries MAV_MODE_FLAG_MANUAL_INPUT_ENABLED (`has_manual_input`) or
#: MAV_MODE_FLAG_GUIDED_ENABLED (`is_autopilot_mode`), Rover/mode*.h.
MANUAL_INPUT_MODES = frozenset(("MANUAL", "ACRO", "STEERING"))
AUTOPILOT_MODES = frozenset(
    ("AUTO", "GUIDED", "RTL", "SMART_RTL", "LOITER", "FOLLOW", "CIRCLE", "DOCK")
)
#: Messages that can be asked for once with MAV_CMD_REQUEST_MESSAGE.
ON_REQUEST = frozenset(
    (
        mavlink.MAVLINK_MSG_ID_HEARTBEAT,
        mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
        mavlink.MAVLINK_MSG_ID_SYS_STATUS,
        mavlink.MAVLINK_MSG_ID_GPS_RAW_INT,
        mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
        mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
        mavlink.MAVLINK_MSG_ID_ATTITUDE,
        mavlink.MAVLINK_MSG_ID_VFR_HUD,
        mavlink.MAVLINK_MSG_ID_SYSTEM_TIME,
        mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,
        mavlink.MAVLINK_MSG_ID_RC_CHANNELS,
    )
)
#: The messages the SITL can build; others in a stream group are not sent.
SENT = ON_REQUEST | {mavlink.MAVLINK_MSG_ID_AIS_VESSEL}

Message = Any  # a pymavlink MAVLink_message


def _ack(command: int, result: int, msg: Message) -> Message:
    return mavlink.MAVLink_command_ack_message(
        command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
    )


def _statustext(severity: int, text: str) -> Message:
    return mavlink.MAVLink_statustext_message(severity, text.encode()[:50], 0, 0)


class Autopilot:
    """Parameters, modes, arming, RC overrides, failsafes, streams and outputs of the SITL.

    `handle(msg, t)` answers one message; `update(t)` runs Rover's loop up to t; `pwm(servo)`
    is an output's PWM (0: no pulses); `due(t)` lists the message ids to send at t.
    """

    def __init__(self, params: ParamTable) -> None:
        self.params = params
        self.firmware = params.firmware
        self.mode = int(params["INITIAL_MODE"])
        self.armed = False
        self.overrides = Overrides(self._override_config())
        self.radio_in: dict[int, int] = {}  # channel -> PWM; held when an override ends
        self.motors = motors.SkidMotors.from_params(params.values)
        self.schedule = StreamSchedule(self.firmware, params.stream_rates())
        self.requested: list[int] = []
        self.failsafe: set[str] = set()  # "Radio", "GCS": Rover's failsafe.bits
        self.triggered: set[str] = set()  # failsafe.triggered
        self.failsafe_since = 0.0
        self.radio_failed = False  # AP_Notify::flags.failsafe_radio, set by the radio check
        self.gcs_seen: float | None = None
        self.last_valid_rc: float | None = None
        self.texts: list[Message] = []  # STATUSTEXT the loop produced, sent with the streams
        self._new_overrides = False
        self._loops = 0  # Rover's loops run since boot: loop k ends at k / LOOP_HZ s
        self._sent_loop = -1  # the loop whose `update_send` last ran (`due`)
        self._outputs: dict[int, int] = {}
        self.handlers: dict[int, Callable[[Message, float], list[Message]]] = {
            mavlink.MAVLINK_MSG_ID_COMMAND_LONG: self._command,
            mavlink.MAVLINK_MSG_ID_COMMAND_INT: self._command,
            mavlink.MAVLINK_MSG_ID_SET_MODE: self._set_mode_msg,
            mavlink.MAVLINK_MSG_ID_RC_CHANNELS_OVERRIDE: self._rc_override,
            mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: self._param_list,
            mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ: self._param_read,
            mavlink.MAVLINK_MSG_ID_PARAM_SET: self._param_set,
            mavlink.MAVLINK_MSG_ID_REQUEST_DATA_STREAM: self._data_stream,
            mavlink.MAVLINK_MSG_ID_HEARTBEAT: self._gcs_heartbeat,
        }
        self._compute_outputs(0.0, 0.0)

    @property
    def mode_name(self) -> str:
        return ROVER_MODE_NAMES.get(self.mode, str(self.mode))

    def _override_config(self) -> OverrideConfig:
        p = self.params
        gcs, gcs_hi = p.gcs_sysid()
        return OverrideConfig(
            self.firmware, gcs_sysid=gcs, gcs_sysid_hi=gcs_hi,
            override_time_s=p["RC_OVERRIDE_TIME"], rc_options=int(p["RC_OPTIONS"]),
            has_receiver=self._receiver_pwm(1) is not None,
        )  # fmt: skip

    def _receiver_pwm(self, ch: int) -> int | None:
        """The simulated receiver's PWM on channel `ch` (0 beyond its 8), None without one
        (SIM_RC_FAIL 1: `SITL_State::_read_rc_sitl_input` adds no input)."""
        sticks = {0: RECEIVER_PWM, 2: RECEIVER_THROTTLE_950}.get(int(self.params["SIM_RC_FAIL"]))
        if sticks is None:
            return None
        return sticks[ch - 1] if ch <= len(sticks) else 0

    def state(self) -> tuple:
        """Everything a received message can change (for the fuzzer's oracle)."""
        return (
            self.armed, self.mode, tuple(self.params.values.items()), self.overrides.state(),
            self.schedule.intervals(), self.gcs_seen, self._new_overrides, tuple(self.requested),
        )  # fmt: skip

    # -- input -------------------------------------------------------------------------

    def handle(self, msg: Message, t: float) -> list[Message]:
        """Process one received message at time t since boot; return the replies."""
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
        if cmd in (
            mavlink.MAV_CMD_DO_SET_MODE,
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
            mavlink.MAV_CMD_GET_MESSAGE_INTERVAL,
            mavlink.MAV_CMD_REQUEST_MESSAGE,
        ) and not all(math.isfinite(v) for v in p[:3]):
            result = mavlink.MAV_RESULT_DENIED
        elif cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            result, extra = self._arm(p[0])
        elif cmd == mavlink.MAV_CMD_DO_SET_MODE:
            result = self._set_mode(int(p[0]), int(p[1]))
        elif cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self.schedule.set_message_interval(p[0], p[1], p[2], t)
        elif cmd == mavlink.MAV_CMD_GET_MESSAGE_INTERVAL:
            result, interval_us = self.schedule.get_message_interval(p[0])
            if result == mavlink.MAV_RESULT_ACCEPTED:
                extra = [mavlink.MAVLink_message_interval_message(int(p[0]), interval_us)]
        elif cmd == mavlink.MAV_CMD_REQUEST_MESSAGE:
            result = self._request(int(p[0]))
        elif cmd == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            result = self._request(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        else:  # DO_SET_ACTUATOR among them: Rover has no handler
            result = mavlink.MAV_RESULT_UNSUPPORTED
        return [_ack(cmd, result, msg), *extra]

    def _arm(self, value: float) -> tuple[int, list[Message]]:
        """MAV_CMD_COMPONENT_ARM_DISARM with two of Rover's checks, run as
        `AP_Arming_Rover::pre_arm_checks` runs them (each reports, `&` not `&&`):
        `AP_Arming::manual_transmitter_checks` ("Radio failsafe on" while
        AP_Notify::flags.failsafe_radio, which `Rover::radio_failsafe_check` sets; "Arm: "
        as `AP_Arming::check_failed` tags it while `running_arming_checks`), then
        `AP_MotorsUGV::pre_arm_check` (its own "PreArm: " text)."""
        if value not in (0.0, 1.0):
            return mavlink.MAV_RESULT_DENIED, []
        if value == 1.0 and not self.armed and self._checks_enabled():
            functions = [int(self.params[f"SERVO{n}_FUNCTION"]) for n in range(1, 5)]
            failures = ["Arm: Radio failsafe on"] if self.radio_failed else []
            failures += [f for f in [motors.pre_arm_check(functions)] if f is not None]
            if failures:
                return mavlink.MAV_RESULT_FAILED, [
                    _statustext(mavlink.MAV_SEVERITY_CRITICAL, f) for f in failures
                ]
        self.armed = value == 1.0
        return mavlink.MAV_RESULT_ACCEPTED, []

    def _checks_enabled(self) -> bool:
        """ARMING_CHECK != 0 (4.5); in 4.7 ARMING_SKIPCHK is a mask of checks to skip, -1 all."""
        if self.firmware == "4.5":
            return self.params["ARMING_CHECK"] != 0
        return self.params["ARMING_SKIPCHK"] != -1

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

    def _request(self, msg_id: int) -> int:
        if msg_id not in ON_REQUEST:
            return mavlink.MAV_RESULT_UNSUPPORTED
        self.requested.append(msg_id)
        return mavlink.MAV_RESULT_ACCEPTED

    def _rc_override(self, msg: Message, t: float) -> list[Message]:
        """`GCS_MAVLINK::handle_rc_channels_override`; the loop reads them (`read_radio`)."""
        result = self.overrides.apply(msg, msg.get_srcSystem(), t)
        if result.gcs_contact:
            self.gcs_seen = t
        self._new_overrides = self._new_overrides or result.accepted
        return []

    def _gcs_heartbeat(self, msg: Message, t: float) -> list[Message]:
        """GCS contact (`GCS_MAVLINK::handle_heartbeat`, `sysid_myggcs_seen`)."""
        gcs, gcs_hi = self.params.gcs_sysid()
        src = msg.get_srcSystem()
        if src == gcs or (gcs_hi > gcs and gcs <= src <= gcs_hi):
            self.gcs_seen = t
        return []

    def _data_stream(self, msg: Message, t: float) -> list[Message]:
        self.schedule.request_data_stream(
            msg.req_stream_id, msg.req_message_rate, msg.start_stop, t
        )
        return []

    # -- parameters --------------------------------------------------------------------

    def _param_list(self, msg: Message, t: float) -> list[Message]:
        return [self.params.value_message(n, i) for i, n in enumerate(self.params.values)]

    def _param_read(self, msg: Message, t: float) -> list[Message]:
        names = list(self.params.values)
        if 0 <= msg.param_index < len(names):
            return [self.params.value_message(names[msg.param_index], msg.param_index)]
        name = param_name(msg.param_id)
        return [self.params.value_message(name)] if name in self.params else []

    def _param_set(self, msg: Message, t: float) -> list[Message]:
        """PARAM_SET (`GCS_MAVLINK::handle_param_set`): unknown names get no answer."""
        name = param_name(msg.param_id)
        if name not in self.params or not math.isfinite(msg.param_value):
            return []
        self.params.set(name, msg.param_value)
        self.overrides.config = self._override_config()
        self.motors = dataclasses.replace(
            motors.SkidMotors.from_params(self.params.values),
            throttle_prev=self.motors.throttle_prev,
        )
        return [self.params.value_message(name)]

    # -- the loop ----------------------------------------------------------------------

    def update(self, t: float) -> None:
        """Run Rover's 50 Hz loop up to time t since boot (failsafes, then the outputs)."""
        while (self._loops + 1) / LOOP_HZ <= t + 1e-9:
            self._loops += 1
            now = self._loops / LOOP_HZ
            self._read_radio(now)
            self._failsafes(now)
            self._compute_outputs(now, 1.0 / LOOP_HZ)

    def _read_radio(self, t: float) -> None:
        """`Rover::read_radio`: `RC_Channels::read_input` runs after a new override or a
        receiver frame (the simulated receiver sends one every loop) and updates radio_in
        (`RC_Channel::update`): an active override, else the receiver's PWM, else (no
        receiver) the channel keeps its last PWM; if one channel updated, the valid-input
        time."""
        receiver = self.overrides.config.has_receiver
        if not (self._new_overrides or receiver):
            return
        self._new_overrides = False
        for ch in range(1, 17):
            value = self.overrides.value(ch, t)
            if value is None:
                value = self._receiver_pwm(ch)
            if value is not None:
                self.radio_in[ch] = value
        if self.overrides.rc_input_valid(t):
            self.last_valid_rc = t

    def _failsafes(self, t: float) -> None:
        """Rover's two checks in its loop's order: `Rover::radio_failsafe_check` (from
        `read_radio`, Rover/radio.cpp) then `Rover::gcs_failsafe_check` (Rover/Rover.cpp).
        A disabled check returns before `failsafe_trigger`, so it leaves its bit as it was;
        the GCS check waits for the GCS to have been seen once."""
        p = self.params
        self.radio_failed = False  # AP_Notify::flags.failsafe_radio
        if p["FS_THR_ENABLE"] != 0:
            pwm = self.radio_in.get(int(p["RCMAP_THROTTLE"]), 0)
            stale = self.last_valid_rc is None or millis(t) - millis(self.last_valid_rc) > millis(
                RADIO_FAILSAFE_S
            )
            self.radio_failed = pwm < p["FS_THR_VALUE"] or stale
            self._failsafe_trigger("Radio", self.radio_failed, t)
        if p["FS_GCS_ENABLE"] != 0 and self.gcs_seen is not None:
            lost = millis(t) - millis(self.gcs_seen) >= millis(p["FS_GCS_TIMEOUT"])
            self._failsafe_trigger("GCS", lost, t)

    def _failsafe_trigger(self, name: str, on: bool, t: float) -> None:
        """`Rover::failsafe_trigger` (Rover/failsafe.cpp): set or clear one bit; its texts
        name the check that called it, so a GCS failsafe is announced "Radio Failsafe" when
        the radio check runs first, and "Cleared" comes from the call that clears the last
        bit."""
        p = self.params
        old = set(self.failsafe)
        if on:
            self.failsafe.add(name)
        else:
            self.failsafe.discard(name)
        if not old and self.failsafe:
            self.failsafe_since = t
        if self.triggered and not self.failsafe:
            self.texts.append(_statustext(mavlink.MAV_SEVERITY_INFO, f"{name} Failsafe Cleared"))
        self.triggered &= self.failsafe
        if (
            self.triggered
            or not self.failsafe
            or millis(t) - millis(self.failsafe_since) <= millis(p["FS_TIMEOUT"])
            or self.mode_name in ("RTL", "HOLD")
        ):
            return
        self.triggered = set(self.failsafe)
        self.texts.append(_statustext(mavlink.MAV_SEVERITY_WARNING, f"{name} Failsafe"))
        self.overrides.clear()
        action = int(p["FS_ACTION"])
        if action == 5:  # Terminate
            self.armed = False
        elif action in FS_ACTION_MODES:
            self.mode = ROVER_MODES[FS_ACTION_MODES[action]]

    def _compute_outputs(self, t: float, dt: float) -> None:
        """One loop's outputs: MANUAL's `ModeManual::update` (Rover/mode_manual.cpp) into
        `AP_MotorsUGV::output`, then each SERVOn by its function (`SRV_Channel::output_ch`:
        RCINn passes the RC input through). GroundSteering and Throttle (26, 70: a factory-
        fresh boat's wiring) are approximated as angle outputs of steering and throttle, not
        ported from `AP_MotorsUGV::output_regular`: they exist so that a wrongly wired boat
        moves wrongly, as the preflight says it would."""
        p = self.params.values
        steering = throttle = 0.0
        if self.mode_name == "MANUAL":
            steer_ch, thr_ch = int(p["RCMAP_ROLL"]), int(p["RCMAP_THROTTLE"])
            s_pwm, t_pwm = self._radio(steer_ch), self._radio(thr_ch)
            steer_type = int(p["PILOT_STEER_TYPE"])
            steering, throttle = rc_input.pilot_input(
                s_pwm, t_pwm, steer_type, self._rc_channel(steer_ch), self._rc_channel(thr_ch),
                throttle_failsafe="Radio" in self.failsafe,
            )  # fmt: skip
            steering, throttle = motors.manual_update(
                self.motors, steering, throttle, dt, steer_type=steer_type,
                steering_expo=p["MANUAL_STR_EXPO"], firmware=self.firmware,
            )  # fmt: skip
        servo = {n: motors.ServoChannel.from_params(p, n) for n in range(1, 5)}
        functions = {n: int(p[f"SERVO{n}_FUNCTION"]) for n in range(1, 5)}
        by_function = {f: n for n, f in functions.items()}
        left = servo[by_function.get(FUNC_THROTTLE_LEFT, 1)]
        right = servo[by_function.get(FUNC_THROTTLE_RIGHT, 3)]
        skid = self.motors.output_pwm(steering, throttle, dt, self.armed, left, right)
        out: dict[int, int] = {}
        for n, function in functions.items():
            ch = servo[n]
            if function == FUNC_THROTTLE_LEFT:
                out[n] = skid[0]
            elif function == FUNC_THROTTLE_RIGHT:
                out[n] = skid[1]
            elif function == FUNC_GROUND_STEERING:
                out[n] = ch.pwm_from_angle(steering if self.armed else 0.0, 4500)
            elif function == FUNC_THROTTLE:
                out[n] = ch.pwm_from_angle(10.0 * throttle if self.armed else 0.0)
            elif FUNC_RCIN1 <= function < FUNC_RCIN1 + 16:
                out[n] = self.radio_in.get(function - FUNC_RCIN1 + 1, 0)
            else:
                out[n] = ch.trim
        self._outputs = out

    def _radio(self, ch: int) -> int:
        """radio_in of a channel (`RC_Channel::update`); trim before any input, since
        control_in starts at 0 until `RC_Channels::read_input` first succeeds."""
        return self.radio_in.get(ch, int(self.params[f"RC{ch}_TRIM"]) if ch <= 4 else 1500)

    def _rc_channel(self, ch: int) -> rc_input.RcChannel:
        p = self.params
        if ch > 4:
            return rc_input.RcChannel()
        return rc_input.RcChannel(
            int(p[f"RC{ch}_MIN"]), int(p[f"RC{ch}_TRIM"]), int(p[f"RC{ch}_MAX"]),
            int(p[f"RC{ch}_DZ"]), bool(p[f"RC{ch}_REVERSED"]),
        )  # fmt: skip

    def pwm(self, servo: int) -> int:
        """The PWM (us) of output SERVOn after the last loop; 0 means no pulses."""
        return self._outputs.get(servo, 0)

    # -- streams -----------------------------------------------------------------------

    def due(self, t: float, sendable: frozenset[int] = SENT) -> list[int]:
        """Ids of the messages of `sendable` that the loop running at time t (since boot)
        sends, in ``update_send``'s order: the heartbeat when due, the requested ones, then
        the streams' buckets due (`StreamSchedule.due`; the loop's STATUSTEXTs are in
        `texts`); nothing if that loop's were already given.

        ``GCS::update_send`` is a task of Rover's scheduler (Rover/Rover.cpp,
        ``scheduler_tasks``: asked for at 400 Hz, so ``AP_Scheduler::run`` runs it once a
        loop at the 50 Hz SCHED_LOOP_RATE): a message goes out at the time of a loop, and
        what falls due between two loops goes out together at the next one. So the state's
        25 ms bucket goes out 20 or 40 ms apart, and the 10 Hz HEARTBEAT and a 5 Hz bucket
        in the same burst as the state, as the firmware sends them
        (`test_conformance_firmware.py::test_streams_go_out_on_the_loop`)."""
        loop = math.floor(t * LOOP_HZ + 1e-9)
        if loop <= self._sent_loop:
            return []
        self._sent_loop = loop
        requested, self.requested = self.requested, []
        own, streamed = self.schedule.due(loop / LOOP_HZ, sendable)
        return own + requested + streamed

    def heartbeat(self) -> Message:
        """HEARTBEAT as `GCS_MAVLINK_Rover::base_mode` and `vehicle_system_status` fill it."""
        name = self.mode_name
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if name in MANUAL_INPUT_MODES:
            base |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if name in AUTOPILOT_MODES:
            base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if self.triggered:
            status = mavlink.MAV_STATE_CRITICAL
        elif name == "HOLD":
            status = mavlink.MAV_STATE_STANDBY
        else:
            status = mavlink.MAV_STATE_ACTIVE
        return mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_SURFACE_BOAT, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, base, self.mode,
            status, 3,
        )  # fmt: skip
