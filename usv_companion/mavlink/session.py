"""The companion's MAVLink session with no I/O: fed decoded messages and the time, it returns
events — messages to send, notices (each one STATUSTEXT and one log line), control samples.

In the spirit of h11: the caller owns the clock and the sockets. `receive(msg, now)` takes
one decoded message, `tick(now)` runs one control period (heartbeat, stream requests,
watchdogs, engagement, one controller step). Times are seconds on the caller's clock. The
session is put together from parts (`usv_companion.assemble`); its jobs live beside it:
the autopilot's identity and streams in `autopilot_link`, target reports in `target_feed`,
the controller's step and its row in `control_step`. This module holds the engagement.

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
from dataclasses import dataclass
from typing import Any, Literal

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from usv_companion.control.barrier import TargetState
from usv_companion.control.controller import Controller
from usv_companion.mavlink.autopilot_link import AutopilotLink, LinkSettings
from usv_companion.mavlink.control_step import ControlStep, telemetry
from usv_companion.mavlink.decode import Limits, StateDecoder
from usv_companion.mavlink.events import (
    COMPONENT_ID,
    INFO,
    NOTICE,
    WARNING,
    Counters,
    Event,
    Notice,
    Sample,
    Send,
    statustext,
)
from usv_companion.mavlink.output import OutputEncoder
from usv_companion.mavlink.protocol import ROVER_MODE_NAMES, ROVER_MODES
from usv_companion.mavlink.target_feed import TargetFeed
from usv_companion.targets import Interest, PlannedTarget, TargetTable, TrackingRule

#: Messages only the autopilot may send us.
AUTOPILOT_KINDS = frozenset(("GLOBAL_POSITION_INT", "ATTITUDE", "COMMAND_ACK", "SYSTEM_TIME"))


@dataclass(frozen=True)
class SessionSettings:
    """Everything the session needs, as plain values (built by `assemble.session_settings`)."""

    origin: tuple[float, float]
    period_s: float
    mode_name: str
    link: LinkSettings
    limits: Limits
    interests: tuple[Interest, ...]
    tracking: TrackingRule
    planned: tuple[PlannedTarget, ...] = ()
    target_sources: tuple[tuple[int, int], ...] = ()
    gcs_sysids: tuple[int, ...] = (255,)
    rc_sysid: int = 255
    telemetry_rate_hz: float = 4.0
    state_timeout_s: float = 0.5
    target_lost: Literal["neutral", "release", "continue"] = "neutral"
    release_repeats: int = 3
    start_epoch_s: float | None = None
    start_utc: str | None = None
    state_latency_s: float = 0.0


class Session:
    """One link to one autopilot: identity, streams, state, targets, engagement, control."""

    def __init__(
        self, settings: SessionSettings, controller: Controller, encoder: OutputEncoder
    ) -> None:
        self.settings = settings
        self.controller = controller
        self.h = settings.period_s
        self.mode_name = settings.mode_name
        self.mode = ROVER_MODES[settings.mode_name]
        self.link = AutopilotLink(settings.link)
        self.decoder = StateDecoder(*settings.origin, settings.limits)
        self.targets = TargetTable(settings.interests, settings.tracking)
        self.feed = TargetFeed(
            self.targets, settings.planned, settings.origin, settings.limits,
            settings.target_sources,
        )  # fmt: skip
        self.encoder = encoder
        self.stepper = ControlStep(controller, encoder, settings.period_s)
        self.counters = Counters()
        self.commands_accepted = 0
        self.paused = False
        self.phase = "idle"  # idle | engaged | faulted
        self.fault = ""
        self.waiting = ""
        self._outpaced = False
        self._handover_seen = False
        self._t_engage = 0.0
        self._release_left = 0
        self._next_telemetry = -math.inf
        self._lost_warned: set[str] = set()
        self._t0: float | None = None
        self._utc_minus_now: float | None = None
        self.last_sample: dict[str, float] | None = None

    @property
    def sysid(self) -> int | None:
        """The autopilot's system id, once heard."""
        return self.link.sysid

    # ----------------------------------------------------------------- inputs

    def receive(self, msg: Any, now: float) -> list[Event]:
        """Take one decoded message received at `now`."""
        if self._t0 is None:
            self._t0 = now
        kind = msg.get_type()
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "HEARTBEAT":
            if not self.link.is_autopilot_heartbeat(msg):
                return []
            if not self.link.accepts(src):
                return self.rejected("HEARTBEAT not from the autopilot")
            return self.link.heartbeat(msg, src, now)
        if kind in ("AIS_VESSEL", "FOLLOW_TARGET"):
            if not self.feed.from_source(src, self.sysid):
                return self.rejected("target report from an unconfigured source")
            if kind == "AIS_VESSEL":
                return self._reject(self.feed.ais(msg, now))
            return self._reject(self.feed.radar(msg, src, now))
        if kind == "COMMAND_LONG":
            return self._command(msg, src)
        if kind not in AUTOPILOT_KINDS:
            return []
        if self.sysid is None:
            return []  # nobody to compare with yet
        if src != (self.sysid, 1):
            return self.rejected(f"{kind} not from the autopilot")
        if kind == "COMMAND_ACK":
            return self.link.ack(msg)
        if kind == "SYSTEM_TIME":
            if msg.time_unix_usec > 0:  # 0: the autopilot has no GNSS time yet
                self._utc_minus_now = msg.time_unix_usec / 1e6 - now
            return []
        boot_s = msg.time_boot_ms / 1000.0
        if self.decoder.from_future(boot_s, now):
            return self.rejected("timestamp from the future")
        events: list[Event] = []
        if self.link.rebooted(boot_s):
            self.decoder.reset()
            self.feed.reset_clocks()
            events.append(Notice(WARNING, "autopilot rebooted: requesting streams again"))
        decode = self.decoder.position if kind == "GLOBAL_POSITION_INT" else self.decoder.attitude
        r = decode(msg, now)
        return events + ([] if r is None else self.rejected(r.reason))

    def rejected(self, reason: str) -> list[Event]:
        """Count one rejected message; the first of each reason is a warning notice."""
        if self.counters.count(reason):
            return self._notice(WARNING, f"rejected: {reason}")
        return []

    def _reject(self, reason: str | None) -> list[Event]:
        return [] if reason is None else self.rejected(reason)

    def _command(self, msg: Any, src: tuple[int, int]) -> list[Event]:
        if self.sysid is None or (msg.target_system, msg.target_component) != (
            self.sysid,
            COMPONENT_ID,
        ):
            return []  # for someone else
        if src[0] not in self.settings.gcs_sysids:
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
        self.waiting = ""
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

    # ------------------------------------------------------------------ ticks

    def tick(self, now: float) -> list[Event]:
        """One control period at `now`: housekeeping, engagement, and one controller step."""
        if self._t0 is None:
            self._t0 = now
        if self.sysid is None:
            return []
        events = self.link.watch(now)
        events += self.link.send_requests(now)
        events += self._engagement(now)
        if self.phase != "faulted":
            events += self.link.own_heartbeat(now, self.phase == "engaged")
        return events

    def _notice(self, severity: int, text: str) -> list[Event]:
        events: list[Event] = [Notice(severity, text)]
        if self.sysid is not None:
            events.append(Send(statustext(severity, text)))
        return events

    def pilot_ready(self) -> bool:
        """Autopilot heard from, armed and in the engagement mode."""
        ap = self.link
        return ap.link_ok and ap.armed and ap.custom_mode == self.mode

    def _state_fresh(self, now: float) -> bool:
        cur = self.decoder.current()
        return cur is not None and now - cur.t <= self.settings.state_timeout_s

    def _blocker(self, now: float) -> str:
        """Why the service cannot drive now ('' if it can)."""
        if not self._state_fresh(now):
            return "no fresh vehicle state"
        missing = self.targets.missing()
        if missing:
            return f"no report of target {missing[0].name}"
        if self.paused:
            return "paused by ground station"
        start = self.settings.start_epoch_s
        if start is not None:
            if self._utc_minus_now is None:
                return "no UTC time from the autopilot (SYSTEM_TIME)"
            if now + self._utc_minus_now < start:
                return f"waiting for the start time {self.settings.start_utc}"
        return ""

    def _engagement(self, now: float) -> list[Event]:
        ready = self.pilot_ready()
        if self.link.link_ok and not ready:
            self._handover_seen = True
            self.waiting = ""
        if self.phase == "engaged":
            return self._engaged(now, ready)
        if self.phase == "faulted":
            return self._faulted()
        return self._idle(now, ready)

    def _wait(self, why: str) -> list[Event]:
        if why == self.waiting:
            return []
        self.waiting = why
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
        self.waiting = ""
        start = self.settings.start_epoch_s
        self._t_engage = (
            now if start is None or self._utc_minus_now is None else start - self._utc_minus_now
        )
        self._release_left = 0
        self._lost_warned.clear()
        self.controller.reset()
        events += self._notice(INFO, f"engaged in {self.mode_name}")
        return events + self._control(now)

    def _engaged(self, now: float, ready: bool) -> list[Event]:
        ap = self.link
        if not ap.link_ok:
            return self._fail("autopilot heartbeat lost: stop commanding", "link")
        if not ready:
            mode = ROVER_MODE_NAMES.get(ap.custom_mode, str(ap.custom_mode))
            reason = "disarmed" if not ap.armed else f"mode {mode}"
            return self._leave("idle", f"released: {reason}")
        if not self._state_fresh(now):
            return self._fail("vehicle state timeout: neutral", "neutral")
        events: list[Event] = []
        policy = self.settings.target_lost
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
        self._release_left = self.settings.release_repeats
        events = self._notice(severity, text)
        return events + (self._faulted() if phase == "faulted" else self._releasing())

    def shutdown(self) -> list[Event]:
        """Events for stopping the service: neutral then release if it was driving."""
        if self.sysid is None or not self.link.link_ok or self.phase == "idle":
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
            return Send(msg, self.settings.rc_sysid)
        return Send(msg)

    def _releasing(self) -> list[Event]:
        if self._release_left <= 0 or not self.link.link_ok:
            return []
        self._release_left -= 1
        return [self._output(self.encoder.release(self.sysid))]

    def _faulted(self) -> list[Event]:
        if not self.link.link_ok:
            return []
        if not self.pilot_ready():
            self.phase = "idle"
            self.fault = ""
            self._release_left = self.settings.release_repeats
            return self._notice(NOTICE, "failsafe cleared: pilot has control") + self._releasing()
        if self.fault == "neutral":
            return [self._output(self.encoder.neutral(self.sysid))]
        return self._releasing()

    # ---------------------------------------------------------------- control

    def current_targets(self, t_traj: float, now: float) -> list[TargetState]:
        """Every target the controller keeps clear of, with its r_min and sigma."""
        return self.feed.current(t_traj, now)

    def _control(self, now: float) -> list[Event]:
        cur = self.decoder.current()
        assert cur is not None and self.sysid is not None
        t = now - self._t_engage
        # the robust controller predicts state and targets over the age of the state
        age = max(0.0, now - cur.t) + self.settings.state_latency_s
        targets = self.current_targets(t - age, now - age)
        try:
            out = self.stepper.step(
                t, now, cur, self.decoder.position_boot_s, targets, age, self.sysid
            )
        except (ArithmeticError, ValueError) as e:  # e.g. a target reported on the boat
            return self._fail(f"controller error ({type(e).__name__}): neutral", "neutral")
        self.last_sample = out.row
        events: list[Event] = [self._output(out.setpoint), Sample(out.row)]
        if out.outpaced != self._outpaced:
            self._outpaced = out.outpaced
            events += self._notice(
                WARNING if out.outpaced else INFO,
                "target faster than the plan closing in: r_min not guaranteed"
                if out.outpaced
                else "no target outpacing the plan",
            )
        rate = self.settings.telemetry_rate_hz
        if rate > 0 and now >= self._next_telemetry:
            self._next_telemetry = now + 1.0 / rate
            ms = int(1000.0 * (now - (self._t0 or 0.0))) & 0xFFFFFFFF
            events += [Send(m) for m in telemetry(out.row, ms)]
        return events
