"""The companion's MAVLink session with no I/O: fed decoded messages and the time, it returns
events — messages to send, notices (each one STATUSTEXT and one log line), control samples.

In the spirit of h11: the caller owns the clock and the sockets. `receive(msg, now)` takes
one decoded message, `tick(now)` runs one control period (heartbeat, stream requests,
watchdogs, engagement, one controller step). Times are seconds on the caller's clock.

Engagement. The controller drives only while the autopilot's heartbeat is fresh, it is
armed and in the engagement mode, the vehicle state is fresh and every target of interest
has been reported. The pilot hands over by arming or switching into the mode while the
service runs: after a failsafe, or when the service starts with the vehicle already armed
in the mode, it waits until it has seen the vehicle disarmed or in another mode. The
trajectory clock starts and the controller is reset at each engagement.

Failsafes latch until the pilot takes over (disarms or leaves the mode). While latched the
service sends neutral thrust (state timeout, target lost with policy `neutral`), hands back
the outputs (target lost with policy `release`) or, when the autopilot's heartbeat is lost,
sends nothing; it sends no heartbeat of its own.

Senders. Vehicle state, heartbeats and acks are taken only from the autopilot (its system
id, component 1; `link.autopilot_sysid` or the first autopilot heartbeat heard), target
reports only from `tracking.sources` (default: the autopilot's system), and commands to the
service (COMMAND_LONG to component 191) only from `link.gcs_sysids`; anything else of
those kinds is counted and ignored, as is every message with a bad field. The first of
each kind of rejection is one notice (log line and STATUSTEXT); `status()` has the counts.

Commands. MAV_CMD_DO_PAUSE_CONTINUE: param1 0 stops driving (outputs released) and keeps
the service from engaging; 1 lets it engage again (the trajectory clock restarts). Any
other command is answered MAV_RESULT_UNSUPPORTED.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from usv_companion.control.barrier import TargetState
from usv_companion.control.controller import Controller
from usv_companion.mavlink.decode import (
    REBOOT_BACKSTEP_S,
    Limits,
    Rejected,
    SenderClock,
    StateDecoder,
    ais_report,
    radar_report,
)
from usv_companion.mavlink.output import OutputEncoder
from usv_companion.mavlink.protocol import ROVER_MODE_NAMES, ROVER_MODES
from usv_companion.mission import Mission
from usv_companion.service_config import DEFAULT_MODES
from usv_companion.targets import Interest, TargetTable, TrackingRule

#: Our component id: MAV_COMP_ID_ONBOARD_COMPUTER.
COMPONENT_ID = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
#: Seconds between our heartbeats.
HEARTBEAT_PERIOD_S = 1.0
#: Messages only the autopilot may send us.
AUTOPILOT_KINDS = frozenset(("GLOBAL_POSITION_INT", "ATTITUDE", "COMMAND_ACK", "SYSTEM_TIME"))
#: STATUSTEXT severities used.
INFO, NOTICE, WARNING, CRITICAL = (
    mavlink.MAV_SEVERITY_INFO,
    mavlink.MAV_SEVERITY_NOTICE,
    mavlink.MAV_SEVERITY_WARNING,
    mavlink.MAV_SEVERITY_CRITICAL,
)


class Send(NamedTuple):
    """A message for the autopilot (a pymavlink message object, not yet packed).

    `system` is the source system id to send it from (None: the vehicle's own).
    """

    msg: Any
    system: int | None = None


class Notice(NamedTuple):
    """A transition or warning: one log line; also sent as STATUSTEXT when possible."""

    severity: int
    text: str


class Sample(NamedTuple):
    """The controller internals of one control period (one CSV row)."""

    row: dict[str, float]


Event = Send | Notice | Sample

#: Columns of `Sample.row`, in order.
SAMPLE_COLUMNS = (
    "t", "vehicle_time_s", "x", "y", "psi", "u", "v", "r", "x_d", "y_d", "tracking_error",
    "tau_x", "tau_psi", "tau_x_cmd", "tau_psi_cmd", "t_left", "t_right", "n_left", "n_right",
    "u_c", "v_c", "r_c", "filter_active", "B", "I", "J", "multiplier", "nearest_distance",
    "guard_active", "guard_infeasible", "outpaced", "state_age_s", "step_ns",
)  # fmt: skip


@dataclass
class _Request:
    """A SET_MESSAGE_INTERVAL waiting for its COMMAND_ACK."""

    msg_id: int
    interval_us: float
    sent_at: float | None = None


@dataclass
class _Autopilot:
    """What the autopilot's heartbeats said."""

    t_heartbeat: float = -math.inf
    armed: bool = False
    custom_mode: int = -1
    boot_s: float = -math.inf
    link_ok: bool = False


@dataclass
class Counters:
    """Rejected and ignored messages, by reason."""

    rejected: dict[str, int] = field(default_factory=dict)

    def count(self, reason: str) -> bool:
        """Count one rejection; True if it is the first of its kind."""
        n = self.rejected.get(reason, 0)
        self.rejected[reason] = n + 1
        return n == 0


def _statustext(severity: int, text: str) -> Any:
    return mavlink.MAVLink_statustext_message(severity, text.encode()[:50], 0, 0)


def interests(m: Mission) -> list[Interest]:
    """The mission's targets that are reported on the wire (by MMSI or radar track id)."""
    out = []
    for tg in m.targets:
        for source, ident in (("ais", tg.mmsi), ("radar", tg.track_id)):
            if ident is not None:
                out.append(
                    Interest(
                        tg.name, source, ident, tg.r_min_m, tg.position_accuracy_m, tg.max_age_s
                    )
                )
                break
    return out


class Session:
    """One link to one autopilot: identity, streams, state, targets, engagement, control."""

    def __init__(self, mission: Mission, controller: Controller, rate_hz: float) -> None:
        self.mission = mission
        self.controller = controller
        self.h = 1.0 / rate_hz
        self._outpaced = False
        fs = mission.failsafe
        self.limits = Limits(fs.max_speed_mps, math.radians(fs.max_yaw_rate_dps), fs.jump_margin_m)
        self.origin = (mission.origin.lat_deg, mission.origin.lon_deg)
        self.decoder = StateDecoder(*self.origin, self.limits)
        tr = mission.tracking
        # the robust mode widens radii itself from each target's sigma (robust.radii)
        self._k_sigma = 0.0 if mission.safety.robust else tr.k_sigma
        self.targets = TargetTable(
            interests(mission),
            TrackingRule(
                tr.speed_sigma_mps,
                self._k_sigma,
                tr.r_avoid_m,
                tr.other_max_age_s,
                tr.other_accuracy_m,
                fs.max_speed_mps,
                fs.jump_margin_m,
            ),
        )
        self._fixed = [tg for tg in mission.targets if tg.mmsi is None and tg.track_id is None]
        self._fixed_motion = [tg.motion() for tg in self._fixed]
        self.encoder = OutputEncoder(mission.output)
        mode = mission.engagement.mode or DEFAULT_MODES[mission.output.mode]
        self.mode_name = mode
        self.mode = ROVER_MODES[mode]
        self.sysid: int | None = None
        self.ap = _Autopilot()
        self.counters = Counters()
        self.commands_accepted = 0
        self.paused = False
        self.phase = "idle"  # idle | engaged | faulted
        self.fault = ""
        self._handover_seen = False
        self._waiting = ""
        self._t_engage = 0.0
        self._release_left = 0
        self._requests: list[_Request] = []
        self._next_heartbeat = -math.inf
        self._next_telemetry = -math.inf
        self._radar_clocks: dict[tuple[int, int], SenderClock] = {}
        self._lost_warned: set[str] = set()
        self._t0: float | None = None
        self._start_epoch = mission.engagement.start_epoch_s()
        self._utc_minus_now: float | None = None
        self.last_sample: dict[str, float] | None = None

    # ----------------------------------------------------------------- inputs

    def receive(self, msg: Any, now: float) -> list[Event]:
        """Take one decoded message received at `now`."""
        if self._t0 is None:
            self._t0 = now
        kind = msg.get_type()
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "HEARTBEAT":
            return self._heartbeat(msg, src, now)
        if kind in ("AIS_VESSEL", "FOLLOW_TARGET"):
            if not self._target_source(src):
                return self.rejected("target report from an unconfigured source")
            if kind == "AIS_VESSEL":
                return self._report(ais_report(msg, now, self.origin, self.limits))
            return self._radar(msg, src, now)
        if kind == "COMMAND_LONG":
            return self._command(msg, src)
        if kind not in AUTOPILOT_KINDS:
            return []
        if self.sysid is None:
            return []  # nobody to compare with yet
        if src != (self.sysid, 1):
            return self.rejected(f"{kind} not from the autopilot")
        if kind == "COMMAND_ACK":
            return self._ack(msg)
        if kind == "SYSTEM_TIME":
            if msg.time_unix_usec > 0:  # 0: the autopilot has no GNSS time yet
                self._utc_minus_now = msg.time_unix_usec / 1e6 - now
            return []
        boot_s = msg.time_boot_ms / 1000.0
        if self.decoder.from_future(boot_s, now):
            return self.rejected("timestamp from the future")
        events = self._check_reboot(boot_s, now)
        decode = self.decoder.position if kind == "GLOBAL_POSITION_INT" else self.decoder.attitude
        return events + self._reject(decode(msg, now))

    def rejected(self, reason: str) -> list[Event]:
        """Count one rejected message; the first of each reason is a warning notice."""
        if self.counters.count(reason):
            return self._notice(WARNING, f"rejected: {reason}")
        return []

    def _reject(self, r: Rejected | None) -> list[Event]:
        return [] if r is None else self.rejected(r.reason)

    def _target_source(self, src: tuple[int, int]) -> bool:
        sources = self.mission.tracking.sources
        if not sources:
            return self.sysid is not None and src[0] == self.sysid
        return any(src[0] == sy and comp in (0, src[1]) for sy, comp in sources)

    def _radar(self, msg: Any, src: tuple[int, int], now: float) -> list[Event]:
        stamp = msg.timestamp / 1000.0
        clock = self._radar_clocks.setdefault(src, SenderClock())
        if clock.future(stamp, now):
            return self.rejected("radar timestamp from the future")
        r = radar_report(msg, stamp + min(clock.offset, now - stamp), self.origin, self.limits)
        if not isinstance(r, Rejected):
            clock.update(stamp, now)
        return self._report(r)

    def _report(self, r: Any) -> list[Event]:
        if isinstance(r, Rejected):
            return self._reject(r)
        if self.targets.implausible(r):
            return self.rejected(f"{r.source} position jump")
        self.targets.update(r)
        return []

    def _command(self, msg: Any, src: tuple[int, int]) -> list[Event]:
        if self.sysid is None or (msg.target_system, msg.target_component) != (
            self.sysid,
            COMPONENT_ID,
        ):
            return []  # for someone else
        if src[0] not in self.mission.link.gcs_sysids:
            return self.rejected("command not from a ground station")
        result = mavlink.MAV_RESULT_UNSUPPORTED
        events: list[Event] = []
        if msg.command == mavlink.MAV_CMD_DO_PAUSE_CONTINUE:
            result = mavlink.MAV_RESULT_DENIED
            if msg.param1 in (0.0, 1.0):
                result = mavlink.MAV_RESULT_ACCEPTED
                self.commands_accepted += 1
                events = self._pause() if msg.param1 == 0.0 else self._continue()
        ack = mavlink.MAVLink_command_ack_message(msg.command, result, 0, 0, *src)
        return [Send(ack), *events]

    def _pause(self) -> list[Event]:
        self.paused = True
        if self.phase != "engaged":
            return self._notice(NOTICE, "paused by ground station")
        events = self._leave("idle", "paused by ground station: outputs released")
        self._handover_seen = True
        return events

    def _continue(self) -> list[Event]:
        if not self.paused:
            return []
        self.paused = False
        self._waiting = ""
        return self._notice(NOTICE, "continue: engaging when armed in the mode")

    def status(self) -> dict[str, Any]:
        """Phase, autopilot, commands obeyed and rejected messages by reason."""
        return {
            "phase": self.phase,
            "fault": self.fault,
            "paused": self.paused,
            "autopilot_sysid": self.sysid,
            "commands_accepted": self.commands_accepted,
            "rejected": dict(self.counters.rejected),
        }

    def _heartbeat(self, msg: Any, src: tuple[int, int], now: float) -> list[Event]:
        if msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID or msg.type in (
            mavlink.MAV_TYPE_GCS,
            mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
        ):
            return []
        expected = self.sysid or self.mission.link.autopilot_sysid
        if src[1] != 1 or (expected is not None and src[0] != expected):
            return self.rejected("HEARTBEAT not from the autopilot")
        events: list[Event] = []
        if self.sysid is None:
            self.sysid = src[0]
            events.append(Notice(INFO, f"autopilot found: system {self.sysid}"))
            self._queue_requests()
        ap = self.ap
        if not ap.link_ok and ap.t_heartbeat > -math.inf:
            events.append(Notice(NOTICE, "autopilot heartbeat back"))
            self._queue_requests()
        ap.link_ok = True
        ap.t_heartbeat = now
        ap.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        ap.custom_mode = msg.custom_mode
        return events

    def _check_reboot(self, boot_s: float, now: float) -> list[Event]:
        ap = self.ap
        if boot_s < ap.boot_s - REBOOT_BACKSTEP_S:
            ap.boot_s = boot_s
            self.decoder.reset()
            self._radar_clocks.clear()
            self._queue_requests()
            return [Notice(WARNING, "autopilot rebooted: requesting streams again")]
        ap.boot_s = max(ap.boot_s, boot_s)
        return []

    def _queue_requests(self) -> None:
        link = self.mission.link
        state_us = 1e6 / link.state_rate_hz
        self._requests = [
            _Request(mavlink.MAVLINK_MSG_ID_HEARTBEAT, 1e6 / link.heartbeat_rate_hz),
            _Request(mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, state_us),
            _Request(mavlink.MAVLINK_MSG_ID_ATTITUDE, state_us),
        ]
        if self._start_epoch is not None:
            self._requests.append(_Request(mavlink.MAVLINK_MSG_ID_SYSTEM_TIME, 1e6))

    def _ack(self, msg: Any) -> list[Event]:
        if msg.command != mavlink.MAV_CMD_SET_MESSAGE_INTERVAL or not self._requests:
            return []
        req = self._requests[0]
        if req.sent_at is None:
            return []
        self._requests.pop(0)
        if msg.result != mavlink.MAV_RESULT_ACCEPTED:
            name = mavlink.mavlink_map[req.msg_id].msgname
            return [Notice(WARNING, f"stream {name} refused (result {msg.result})")]
        return []

    # ------------------------------------------------------------------ ticks

    def tick(self, now: float) -> list[Event]:
        """One control period at `now`: housekeeping, engagement, and one controller step."""
        if self._t0 is None:
            self._t0 = now
        events: list[Event] = []
        if self.sysid is None:
            return events
        events += self._watch_link(now)
        events += self._send_requests(now)
        events += self._engagement(now)
        if self.phase != "faulted" and now >= self._next_heartbeat:
            self._next_heartbeat = now + HEARTBEAT_PERIOD_S
            events.append(Send(self._own_heartbeat()))
        return events

    def _own_heartbeat(self) -> Any:
        status = mavlink.MAV_STATE_ACTIVE if self.phase == "engaged" else mavlink.MAV_STATE_STANDBY
        return mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, status, 3
        )

    def _watch_link(self, now: float) -> list[Event]:
        ap = self.ap
        if ap.link_ok and now - ap.t_heartbeat > self.mission.failsafe.heartbeat_timeout_s:
            ap.link_ok = False
            return [Notice(CRITICAL, "autopilot heartbeat lost")]
        return []

    def _send_requests(self, now: float) -> list[Event]:
        if not self._requests or not self.ap.link_ok:
            return []
        req = self._requests[0]
        if req.sent_at is not None and now - req.sent_at < self.mission.link.request_retry_s:
            return []
        req.sent_at = now
        return [
            Send(
                mavlink.MAVLink_command_long_message(
                    self.sysid,
                    1,
                    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                    0,
                    float(req.msg_id),
                    float(req.interval_us),
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                )
            )
        ]

    def _notice(self, severity: int, text: str) -> list[Event]:
        events: list[Event] = [Notice(severity, text)]
        if self.sysid is not None:
            events.append(Send(_statustext(severity, text)))
        return events

    def pilot_ready(self) -> bool:
        """Autopilot heard from, armed and in the engagement mode."""
        ap = self.ap
        return ap.link_ok and ap.armed and ap.custom_mode == self.mode

    def _blocker(self, now: float) -> str:
        """Why the service cannot drive now ('' if it can)."""
        cur = self.decoder.current()
        if cur is None or now - cur.t > self.mission.failsafe.state_timeout_s:
            return "no fresh vehicle state"
        missing = self.targets.missing()
        if missing:
            return f"no report of target {missing[0].name}"
        if self.paused:
            return "paused by ground station"
        if self._start_epoch is not None:
            if self._utc_minus_now is None:
                return "no UTC time from the autopilot (SYSTEM_TIME)"
            if now + self._utc_minus_now < self._start_epoch:
                return f"waiting for the start time {self.mission.engagement.start_utc}"
        return ""

    def _engagement(self, now: float) -> list[Event]:
        ready = self.pilot_ready()
        if self.ap.link_ok and not ready:
            self._handover_seen = True
            self._waiting = ""
        if self.phase == "engaged":
            return self._engaged(now, ready)
        if self.phase == "faulted":
            return self._faulted()
        return self._idle(now, ready)

    def _wait(self, why: str) -> list[Event]:
        if why == self._waiting:
            return []
        self._waiting = why
        return self._notice(NOTICE, f"not engaging: {why}")

    def _idle(self, now: float, ready: bool) -> list[Event]:
        events = self._releasing()
        if not ready:
            return events
        if not self._handover_seen:
            return events + self._wait("disarm or change mode to hand over")
        why = self._blocker(now)
        if why:
            return events + self._wait(why)
        self.phase = "engaged"
        self._waiting = ""
        self._t_engage = (
            now
            if self._start_epoch is None or self._utc_minus_now is None
            else self._start_epoch - self._utc_minus_now
        )
        self._release_left = 0
        self._lost_warned.clear()
        self.controller.reset()
        events += self._notice(INFO, f"engaged in {self.mode_name}")
        return events + self._control(now)

    def _engaged(self, now: float, ready: bool) -> list[Event]:
        ap = self.ap
        if not ap.link_ok:
            return self._fail("autopilot heartbeat lost: stop commanding", "link")
        if not ready:
            mode = ROVER_MODE_NAMES.get(ap.custom_mode, str(ap.custom_mode))
            reason = "disarmed" if not ap.armed else f"mode {mode}"
            return self._leave("idle", f"released: {reason}")
        cur = self.decoder.current()
        if cur is None or now - cur.t > self.mission.failsafe.state_timeout_s:
            return self._fail("vehicle state timeout: neutral", "neutral")
        events: list[Event] = []
        policy = self.mission.failsafe.target_lost
        for i in self.targets.stale(now):
            if policy == "continue":
                if i.name not in self._lost_warned:
                    self._lost_warned.add(i.name)
                    events += self._notice(WARNING, f"target {i.name} lost: predicting")
                continue
            return self._fail(f"target {i.name} lost: {policy}", policy)
        return events + self._control(now)

    def _fail(self, text: str, fault: str) -> list[Event]:
        self.fault = fault
        return self._leave("faulted", text, WARNING)

    def _leave(self, phase: str, text: str, severity: int = NOTICE) -> list[Event]:
        self.phase = phase
        self._handover_seen = False
        self._release_left = self.mission.engagement.release_repeats
        events = self._notice(severity, text)
        return events + (self._faulted() if phase == "faulted" else self._releasing())

    def shutdown(self) -> list[Event]:
        """Events for stopping the service: neutral then release if it was driving."""
        if self.sysid is None or not self.ap.link_ok or self.phase == "idle":
            return []
        self.phase = "idle"
        return [
            Notice(INFO, "stopping: neutral, outputs released"),
            self._output(self.encoder.neutral(self.sysid)),
            self._output(self.encoder.release(self.sysid)),
        ]

    def _output(self, msg: Any) -> Send:
        """A setpoint message, RC overrides from `link.rc_sysid`."""
        if msg.get_type() == "RC_CHANNELS_OVERRIDE":
            return Send(msg, self.mission.link.rc_sysid)
        return Send(msg)

    def _releasing(self) -> list[Event]:
        if self._release_left <= 0 or not self.ap.link_ok:
            return []
        self._release_left -= 1
        return [self._output(self.encoder.release(self.sysid))]

    def _faulted(self) -> list[Event]:
        ap = self.ap
        if not ap.link_ok:
            return []
        if not self.pilot_ready():
            self.phase = "idle"
            self.fault = ""
            self._release_left = self.mission.engagement.release_repeats
            return self._notice(NOTICE, "failsafe cleared: pilot has control") + self._releasing()
        if self.fault == "neutral":
            return [self._output(self.encoder.neutral(self.sysid))]
        return self._releasing()

    # ---------------------------------------------------------------- control

    def current_targets(self, t_traj: float, now: float) -> list[TargetState]:
        """Every target the controller keeps clear of: in paper mode with its radius
        enlarged by k_sigma sigma, in robust mode with sigma for the controller to use."""
        k = self._k_sigma
        out = []
        for tg, motion in zip(self._fixed, self._fixed_motion, strict=True):
            p = motion.sample(t_traj)
            sig = tg.position_accuracy_m
            out.append(TargetState(p.x, p.y, p.vx, p.vy, tg.r_min_m + k * sig, 0.0 if k else sig))
        for i in self.targets.interests:
            view = self.targets.interest_view(i, now)
            if view is not None:
                out.append(view.state)
        out += [v.state for v in self.targets.others(now)]
        return out

    def _control(self, now: float) -> list[Event]:
        cur = self.decoder.current()
        assert cur is not None and self.sysid is not None
        s = cur.state
        t = now - self._t_engage
        # the robust controller predicts state and targets over the age of the state
        age = max(0.0, now - cur.t) + self.mission.safety.state_latency_s
        targets = self.current_targets(t - age, now - age)
        t0 = time.perf_counter_ns()  # timing only: the control law reads no clock
        try:
            out = self.controller.step(t, s, targets, self.h, age)
        except (ArithmeticError, ValueError) as e:  # e.g. a target reported on the boat
            return self._fail(f"controller error ({type(e).__name__}): neutral", "neutral")
        step_ns = time.perf_counter_ns() - t0
        left, right = self.encoder.normalised(out.t_left, out.t_right)
        f = out.safety
        nearest = min((math.hypot(s.x - g.x, s.y - g.y) for g in targets), default=math.inf)
        pos_boot = self.decoder.position_boot_s
        row = {
            "t": t, "vehicle_time_s": pos_boot + (now - cur.t_position),
            "x": s.x, "y": s.y, "psi": s.psi, "u": s.u, "v": s.v, "r": s.r,
            "x_d": s.x - out.ex, "y_d": s.y - out.ey, "tracking_error": math.hypot(out.ex, out.ey),
            "tau_x": out.tau_x, "tau_psi": out.tau_psi, "tau_x_cmd": out.tau_x_cmd,
            "tau_psi_cmd": out.tau_psi_cmd, "t_left": out.t_left, "t_right": out.t_right,
            "n_left": left, "n_right": right, "u_c": out.u_c, "v_c": out.v_c, "r_c": out.r_c,
            "filter_active": float(f.active), "B": f.B, "I": f.I, "J": f.J,
            "multiplier": f.multiplier, "nearest_distance": nearest,
            "guard_active": float(out.guard_active),
            "guard_infeasible": float(not out.guard_feasible), "outpaced": float(out.outpaced),
            "state_age_s": now - cur.t, "step_ns": step_ns,
        }  # fmt: skip
        self.last_sample = row
        events: list[Event] = [
            self._output(self.encoder.setpoint(self.sysid, left, right)),
            Sample(row),
        ]
        if out.outpaced != self._outpaced:
            self._outpaced = out.outpaced
            events += self._notice(
                WARNING if out.outpaced else INFO,
                "target faster than the plan closing in: r_min not guaranteed"
                if out.outpaced
                else "no target outpacing the plan",
            )
        rate = self.mission.link.telemetry_rate_hz
        if rate > 0 and now >= self._next_telemetry:
            self._next_telemetry = now + 1.0 / rate
            events += [Send(m) for m in self.telemetry(row, now)]
        return events

    def telemetry(self, row: dict[str, float], now: float) -> Sequence[Any]:
        """NAMED_VALUE_FLOAT messages of one sample: B, I-J, filter on, nearest, error,
        and the robust mode's outpaced flag."""
        ms = int(1000.0 * (now - (self._t0 or 0.0))) & 0xFFFFFFFF
        values = {
            "cbf_B": row["B"],
            "cbf_I_J": row["I"] - row["J"],
            "filter_on": row["filter_active"],
            "near_m": row["nearest_distance"],
            "track_err": row["tracking_error"],
            "outpaced": row["outpaced"],
        }
        return [
            mavlink.MAVLink_named_value_float_message(ms, name.encode(), float(v))
            for name, v in values.items()
        ]
