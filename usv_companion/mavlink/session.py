"""The companion's MAVLink session with no I/O: fed decoded messages and the time, it returns
events — messages to send, notices (each one STATUSTEXT and one log line), control samples.

In the spirit of h11: the caller owns the clock and the sockets. `receive(msg, now)` takes
one decoded message, `timer(now)` is the caller's timer, `tick(now)` one step whether due or
not. Times are seconds on the caller's clock.

The step follows the state. One step is the housekeeping (heartbeat, stream requests,
watchdogs, engagement) and one controller step. `next_step_s()` says when the next is due,
and `timer(now)` runs it then (and returns nothing before): as soon as a complete new
vehicle state has arrived (a position and an attitude both received after the last step),
but not sooner than `MIN_SPACING_PERIODS` periods after the last step; without one,
`WATCHDOG_PERIODS` periods after the last step (a late or lost state, or no autopilot yet).
So the caller calls `timer` after each message it gives `receive` when `next_step_s()` has
come, and from a timer set for `next_step_s()`. The controller predicts over the state's
true age at the step (now - the older source's receive time, plus `state_latency_s`).

The session is put together from parts (`usv_companion.assemble`); its jobs live beside it:
the autopilot's identity and streams in `autopilot_link`, target reports in `target_feed`,
the controller's step and its row in `control_step`. This module holds the engagement.

Engagement. The controller drives only while the autopilot's heartbeat is fresh, it is
armed and in the engagement mode, its parameters have passed the preflight
(`mavlink.preflight`: read once the autopilot is found and again after it reboots), it
trusts its own navigation (`mavlink.nav_trust`: EKF_STATUS_REPORT and GPS_RAW_INT), the
vehicle state is fresh and every target of interest has been reported. The pilot hands
over by arming or switching into the mode while the service runs: after a failsafe, or
when the service starts with the vehicle already armed in the mode, it waits until it has
seen the vehicle disarmed or in another mode. The trajectory clock starts and the
controller is reset at each engagement.

Failsafes latch until the pilot takes over (disarms or leaves the mode). While latched the
service sends neutral thrust (state timeout, or a run of rejected states named as what they
were; the autopilot's navigation no longer trusted; a preflight requirement broken by a
parameter change; target lost or ground station lost with policy `neutral`), hands back the outputs
(policy `release`) or, when the autopilot's heartbeat is lost, sends nothing; it sends no
heartbeat of its own.

The ground station. The overrides the service sends as the ground station (`link.rc_sysid`)
refresh Rover's own GCS failsafe, so Rover no longer notices when the operator's link is
lost; the session watches instead, as Rover does: once a MAV_TYPE_GCS heartbeat from one of
`link.gcs_sysids` (not the service's own) has been heard, no such heartbeat for
`failsafe.gcs_timeout_s` while engaged is a failsafe (`failsafe.gcs_lost`: `neutral`,
`release`, or `continue` with a warning only); while it is lost (not `continue`) the session
does not engage.

Senders. Vehicle state, heartbeats, acks and parameter values are taken only from the
autopilot (its system id, component 1; `link.autopilot_sysid` or the first autopilot
heartbeat heard), target reports only from `tracking.sources` (default: the autopilot's
system), and commands to the service (COMMAND_LONG to component 191) only from
`link.gcs_sysids`; anything else of those kinds is counted and ignored, as is every message
with a bad field (ground-station heartbeats from other ids are ignored uncounted). The first of
each kind of rejection is one notice (log line and STATUSTEXT); `status()` has the counts.

Commands. MAV_CMD_DO_PAUSE_CONTINUE: param1 0 stops driving (outputs released) and keeps
the service from engaging; 1 lets it engage again (the trajectory clock restarts). Any
other command is answered MAV_RESULT_UNSUPPORTED.

Parameters (`SessionSettings.fields`, `mavlink.params`): PARAM_REQUEST_LIST (to component
191 or to every component), PARAM_REQUEST_READ and PARAM_SET (to component 191) of the
service's own parameters are answered with PARAM_VALUE from component 191; reads from
anyone. A write is taken only from `link.gcs_sysids` (others: counted and ignored, as
commands), and not while engaged (USV_ENGAGE excepted: 0 stops driving at once, as a
pause); a refused write (range, whole number, engaged) is echoed with the value in force and
one WARNING notice naming the parameter, the value and the range. An accepted one is a
PARAM_VALUE of each parameter it changed, one INFO notice, and a `ParamsChanged` event with
every value that differs from the mission's, for the shell to persist. The values apply at
once to the session's settings (telemetry rate, failsafe policies, targets' r_min: the
mission's r_min, the target of interest's replaced by USV_STANDOFF, plus USV_RMIN_MARGIN)
and, for USV_SPEED_MAX, to the controller rebuilt with the new SafetyConfig at the next
engagement. `load_params` applies persisted values at start (before the first message).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Literal

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from usv_companion.control.barrier import TargetState
from usv_companion.control.controller import Controller
from usv_companion.control.targets import Interest, PlannedTarget, TargetTable, TrackingRule
from usv_companion.mavlink.autopilot_link import AutopilotLink, LinkSettings
from usv_companion.mavlink.control_step import ControlStep, telemetry
from usv_companion.mavlink.decode import NO_POSITION_YET, Limits, StateDecoder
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
from usv_companion.mavlink.idle_neutral import streams_neutral
from usv_companion.mavlink.nav_trust import NavTrust
from usv_companion.mavlink.output import OutputEncoder
from usv_companion.mavlink.params import (
    ENGAGE,
    REQUESTS,
    FieldParams,
    FieldValues,
    ParamsChanged,
    addressed,
    number,
    read,
)
from usv_companion.mavlink.preflight import Preflight, PreflightSettings
from usv_companion.mavlink.protocol import (
    AIS_VELOCITY_CM_S,
    ROVER_MODE_NAMES,
    ROVER_MODES,
    ais_position_scale,
)
from usv_companion.mavlink.target_feed import AIS_UNIT_UNKNOWN, TargetFeed

#: Rejections that are a wait at every start, not bad data: positions before the EKF has an
#: origin, AIS before the autopilot's version gives the unit of its speeds.
WAITS = frozenset((NO_POSITION_YET, AIS_UNIT_UNKNOWN))
#: A complete new state steps at once, but not sooner than this many periods after the last
#: step (the controller runs at its mission's rate, not at the state stream's: at 0.5 a
#: 20 Hz mission stepped on every state of Rover's 40 Hz stream, with half the period it
#: was tuned and checked at); without one, `timer` steps this many periods after the last.
MIN_SPACING_PERIODS = 0.9
WATCHDOG_PERIODS = 1.5
#: Slack (s) of the step's due times against float rounding of the caller's clock.
DUE_SLACK_S = 1e-6
#: Messages only the autopilot may send us.
AUTOPILOT_KINDS = frozenset(
    (
        "GLOBAL_POSITION_INT", "ATTITUDE", "COMMAND_ACK", "SYSTEM_TIME", "PARAM_VALUE",
        "AUTOPILOT_VERSION", "EKF_STATUS_REPORT", "GPS_RAW_INT",
    )
)
#: Every message id `receive` acts on (the shell need not decode any other), and RC_CHANNELS,
#: which the `preflight` command's session reads.
RECEIVED_IDS = frozenset(
    mavlink.__dict__[f"MAVLINK_MSG_ID_{kind}"]
    for kind in (
        *AUTOPILOT_KINDS, *REQUESTS, "HEARTBEAT", "AIS_VESSEL", "FOLLOW_TARGET", "COMMAND_LONG",
        "RC_CHANNELS",
    )
)
#: What the session answers with: `Event`s, and `ParamsChanged` for the shell to persist.
SessionEvent = Event | ParamsChanged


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
    preflight: PreflightSettings = PreflightSettings()
    gcs_timeout_s: float = 5.0
    gcs_lost: Literal["neutral", "release", "continue"] = "neutral"
    #: False: no RC receiver, neutral overrides while idle and ready (`idle_neutral`).
    rc_receiver: bool = True
    #: The service's own parameters (None: it serves none).
    fields: FieldParams | None = None


class Session:
    """One link to one autopilot: identity, streams, state, targets, engagement, control.

    With `drive=False` the session never engages (the `preflight` command's checks).
    """

    def __init__(
        self,
        settings: SessionSettings,
        controller: Controller,
        encoder: OutputEncoder,
        *,
        drive: bool = True,
    ) -> None:
        self.settings = settings
        self.drive = drive
        self.controller = controller
        self.h = settings.period_s
        self.mode_name = settings.mode_name
        self.mode = ROVER_MODES[settings.mode_name]
        self.link = AutopilotLink(settings.link)
        self.preflight = Preflight(settings.preflight, settings.link.request_retry_s)
        self.decoder = StateDecoder(*settings.origin, settings.limits)
        self.nav = NavTrust()
        self.targets = TargetTable(settings.interests, settings.tracking)
        # the unit of AIS_VESSEL.velocity is the autopilot's version's (4.5: 0.1 knot)
        unit = None if settings.link.request_version else AIS_VELOCITY_CM_S
        self.feed = TargetFeed(
            self.targets, settings.planned, settings.origin, settings.limits,
            settings.target_sources, velocity_unit_mps=unit,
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
        #: When the last step ran (None: none yet), and how many have.
        self.last_step_s: float | None = None
        self.steps = 0
        self._utc_minus_now: float | None = None
        self._t_gcs: float | None = None  # last ground-station heartbeat
        self._gcs_lost = False  # its loss has been reported
        self.last_sample: dict[str, float] | None = None
        #: The operator's settings in force (None without `settings.fields`).
        self.field: FieldValues | None = (
            None if settings.fields is None else settings.fields.defaults
        )
        self._queued: list[SessionEvent] = []  # of `load_params`, `operator_pause`: next tick

    def load_params(self, values: dict[str, float]) -> None:
        """Apply persisted parameter values over the mission's (at start, before the first
        message); a value refused or unknown is left at the mission's, with a notice."""
        fp = self.settings.fields
        if fp is None or not values:
            return
        fv, problems = fp.load(values)
        self._queued += [Notice(WARNING, f"parameter file: {p}") for p in problems]
        applied = ", ".join(f"{n} {number(v)}" for n, v in fp.overrides(fv).items())
        if applied:
            self._queued.append(Notice(NOTICE, f"parameters from file: {applied}"))
        self._queued += self._apply_field(fv)

    @property
    def sysid(self) -> int | None:
        """The autopilot's system id, once heard."""
        return self.link.sysid

    # ----------------------------------------------------------------- inputs

    def receive(self, msg: Any, now: float) -> list[SessionEvent]:
        """Take one decoded message received at `now`."""
        if self._t0 is None:
            self._t0 = now
        kind = msg.get_type()
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "HEARTBEAT":
            if msg.type == mavlink.MAV_TYPE_GCS:
                return self._gcs_heartbeat(src, now)
            if not self.link.is_autopilot_heartbeat(msg):
                return []
            if not self.link.accepts(src):
                return self.rejected("HEARTBEAT not from the autopilot")
            found = self.sysid is None
            events = self.link.heartbeat(msg, src, now)
            if found:
                events += self._preflight_events(self.preflight.start())
            return events
        if kind in ("AIS_VESSEL", "FOLLOW_TARGET"):
            if not self.feed.from_source(src, self.sysid, kind):
                return self.rejected("target report from an unconfigured source")
            if kind == "AIS_VESSEL":
                return self._reject(self.feed.ais(msg, now))
            return self._reject(self.feed.radar(msg, src, now))
        if kind == "COMMAND_LONG":
            return self._command(msg, src)
        if kind in REQUESTS:
            return self._param(msg, src)
        if kind not in AUTOPILOT_KINDS:
            return []
        if self.sysid is None:
            return []  # nobody to compare with yet
        if src != (self.sysid, 1):
            return self.rejected(f"{kind} not from the autopilot")
        if kind == "COMMAND_ACK":
            return self.link.ack(msg)
        if kind == "AUTOPILOT_VERSION":
            events = self.link.autopilot_version(msg)
            self.feed.velocity_unit_mps = self.link.ais_velocity_unit_mps
            self.feed.position_scale = ais_position_scale(self.link.flight_sw_version)
            return events
        if kind == "PARAM_VALUE":
            return self._preflight_events(self.preflight.receive(msg))
        if kind == "SYSTEM_TIME":
            if msg.time_unix_usec > 0:  # 0: the autopilot has no GNSS time yet
                self._utc_minus_now = msg.time_unix_usec / 1e6 - now
            return []
        if kind == "EKF_STATUS_REPORT":
            self.nav.ekf(msg, now)
            return []
        if kind == "GPS_RAW_INT":
            self.nav.gps(msg, now)
            return []
        boot_s = msg.time_boot_ms / 1000.0
        source = "position" if kind == "GLOBAL_POSITION_INT" else "attitude"
        if (r := self.decoder.future(source, boot_s, now)) is not None:
            return self.rejected(r.reason, f"rejected state: {r.text}")
        events: list[SessionEvent] = []
        if self.link.rebooted(boot_s):
            self.decoder.reset()
            self.nav.reset()
            self.feed.reset_clocks()
            events.append(Notice(WARNING, "autopilot rebooted: requesting streams again"))
            events += self._preflight_events(self.preflight.start())
        decode = self.decoder.position if kind == "GLOBAL_POSITION_INT" else self.decoder.attitude
        r = decode(msg, now)
        return events + ([] if r is None else self.rejected(r.reason, f"rejected state: {r.text}"))

    def _gcs_heartbeat(self, src: tuple[int, int], now: float) -> list[Event]:
        """A MAV_TYPE_GCS heartbeat: refreshes the ground-station watch if from a GCS id."""
        if src[0] not in self.settings.gcs_sysids or src == (self.sysid, COMPONENT_ID):
            return []
        self._t_gcs = now
        if not self._gcs_lost:
            return []
        self._gcs_lost = False
        return self._notice(NOTICE, "ground station heartbeat back")

    def _gcs_stale(self, now: float) -> bool:
        """Heard once, and silent for longer than `gcs_timeout_s`."""
        return self._t_gcs is not None and now - self._t_gcs > self.settings.gcs_timeout_s

    def _preflight_events(self, events: list[Event]) -> list[Event]:
        """The preflight's events, its notices also as STATUSTEXT; a failure while engaged
        is then the failsafe (neutral until the pilot takes over)."""
        out: list[Event] = []
        for ev in events:
            if not isinstance(ev, Notice):
                out.append(ev)
                continue
            out += self._notice(ev.severity, ev.text)
            if self.phase == "engaged" and self.preflight.state == "failed":
                out += self._fail("preflight failed: neutral", "neutral")
        return out

    def rejected(self, reason: str, text: str = "") -> list[Event]:
        """Count one rejected message; the first of each reason is a warning notice (`text`,
        else "rejected: REASON"), but for the `WAITS` (counted only: a normal start, not bad
        data)."""
        if self.counters.count(reason) and reason not in WAITS:
            return self._notice(WARNING, text or f"rejected: {reason}")
        return []

    def _reject(self, reason: str | None) -> list[Event]:
        return [] if reason is None else self.rejected(reason)

    def _command(self, msg: Any, src: tuple[int, int]) -> list[SessionEvent]:
        if self.sysid is None or (msg.target_system, msg.target_component) != (
            self.sysid,
            COMPONENT_ID,
        ):
            return []  # for someone else
        if src[0] not in self.settings.gcs_sysids:
            return self.rejected("command not from a ground station")
        result = mavlink.MAV_RESULT_UNSUPPORTED
        events: list[SessionEvent] = []
        if msg.command == mavlink.MAV_CMD_DO_PAUSE_CONTINUE:
            result = mavlink.MAV_RESULT_DENIED
            if msg.param1 in (0.0, 1.0):
                result = mavlink.MAV_RESULT_ACCEPTED
                self.commands_accepted += 1
                events = self._pause_or_continue(msg.param1 == 0.0)
        ack = mavlink.MAVLink_command_ack_message(msg.command, result, 0, 0, *src)
        return [Send(ack), *events]

    # ------------------------------------------------------------- parameters

    def _param(self, msg: Any, src: tuple[int, int]) -> list[SessionEvent]:
        """PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET (see the module docstring)."""
        fp, fv = self.settings.fields, self.field
        if fp is None or fv is None or self.sysid is None:
            return []
        if not addressed(msg, self.sysid, COMPONENT_ID):
            return []  # for someone else
        if msg.get_type() != "PARAM_SET":
            return [Send(m) for m in read(fp, fv, msg)]
        name = msg.param_id
        if fp.param(name) is None:
            return []  # not ours: no answer, as ArduPilot
        echo: list[SessionEvent] = [Send(fp.message(fv, name))]
        if src[0] not in self.settings.gcs_sysids:
            return echo + self.rejected("parameter set not from a ground station")
        if self.phase == "engaged" and name != ENGAGE:
            return echo + self._notice(WARNING, f"{name} not changed while driving")
        new = fp.write(fv, name, float(msg.param_value))
        if isinstance(new, str):
            return echo + self._notice(WARNING, new)
        if new == fv:
            return echo
        toi = fp.target_named(new.target)
        if new.target != fv.target and toi is not None:
            text = f"target of interest {toi.name} (MMSI {toi.mmsi})"
        else:
            text = f"{name} set to {number(fp.values(new)[name])}"
        applied = self._apply_field(new)
        return self._changed(fv) + self._notice(INFO, text) + applied

    def _changed(self, old: FieldValues) -> list[SessionEvent]:
        """PARAM_VALUE of each parameter whose value `self.field` changed from `old`, and the
        values to persist."""
        fp, new = self.settings.fields, self.field
        assert fp is not None and new is not None
        before, after = fp.values(old), fp.values(new)
        events: list[SessionEvent] = [
            Send(fp.message(new, n)) for n in fp.names() if before[n] != after[n]
        ]
        return [*events, ParamsChanged(fp.overrides(new))]

    def _apply_field(self, fv: FieldValues) -> list[Event]:
        """Make `fv` the settings in force: the session's settings and targets at once, the
        pause as USV_ENGAGE says (the controller: at the next engagement)."""
        fp, old = self.settings.fields, self.field
        assert fp is not None and old is not None
        self.field = fv
        base = {t.name: t.r_min_m for t in fp.targets}

        def r_min(name: str, r: float) -> float:
            if name not in base:
                return r
            own = fv.standoff_m if name == fv.target and fv.standoff_m is not None else base[name]
            return own + fv.rmin_margin_m

        table, feed = self.targets, self.feed
        table.interests[:] = [replace(i, r_min_m=r_min(i.name, i.r_min_m)) for i in table.interests]
        feed.planned[:] = [replace(t, r_min=r_min(t.name, t.r_min)) for t in feed.planned]
        self.settings = replace(
            self.settings, interests=tuple(table.interests), planned=tuple(feed.planned),
            telemetry_rate_hz=fv.telemetry_rate_hz, target_lost=fv.target_lost,
            gcs_lost=fv.gcs_lost,
        )  # fmt: skip
        if fv.engage == old.engage:
            return []
        return self._continue() if fv.engage else self._pause()

    def _refresh_controller(self) -> None:
        """At engagement: the controller rebuilt if USV_SPEED_MAX changed its SafetyConfig."""
        fv, c = self.field, self.controller
        if fv is None or fv.max_speed_mps is None or not isinstance(c, Controller):
            return
        if c.safety.max_speed_mps == fv.max_speed_mps:
            return
        safety = replace(c.safety, max_speed_mps=fv.max_speed_mps)
        self.controller = type(c)(c.params, c.gains, c.trajectory, safety)
        self.stepper = ControlStep(self.controller, self.encoder, self.h)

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

    def operator_pause(self, pause: bool) -> None:
        """Pause (True) or continue (False) as MAV_CMD_DO_PAUSE_CONTINUE does, for an operator
        outside MAVLink (the live page); the events come with the next step."""
        self._queued += self._pause_or_continue(pause)

    def _pause_or_continue(self, pause: bool) -> list[SessionEvent]:
        """Pause or continue, and USV_ENGAGE set to match (its PARAM_VALUE, persisted)."""
        events: list[SessionEvent] = [*(self._pause() if pause else self._continue())]
        if self.field is not None and self.field.engage == self.paused:  # USV_ENGAGE
            old, self.field = self.field, replace(self.field, engage=not self.paused)
            events += self._changed(old)
        return events

    def status(self) -> dict[str, Any]:
        """Phase, autopilot, preflight (state, failure, table), ground-station watch,
        commands obeyed, rejected messages by reason and the parameters' values."""
        gcs = "unheard" if self._t_gcs is None else ("lost" if self._gcs_lost else "heard")
        fp = self.settings.fields
        return {
            "phase": self.phase,
            "fault": self.fault,
            "paused": self.paused,
            "autopilot_sysid": self.sysid,
            "preflight": self.preflight.status(),
            "ground_station": gcs,
            "commands_accepted": self.commands_accepted,
            "rejected": dict(self.counters.rejected),
            "params": {} if fp is None or self.field is None else fp.values(self.field),
        }

    # ------------------------------------------------------------------ ticks

    def _fresh(self) -> bool:
        """A complete vehicle state newer than the last step."""
        last = self.last_step_s
        return self.decoder.state_s > (-math.inf if last is None else last)

    def next_step_s(self) -> float:
        """When `timer` is next due (-inf: now): the spacing's end if a fresh state waits,
        else the watchdog's."""
        if self.last_step_s is None:
            return -math.inf
        periods = MIN_SPACING_PERIODS if self._fresh() else WATCHDOG_PERIODS
        return self.last_step_s + periods * self.h

    def timer(self, now: float) -> list[SessionEvent]:
        """The caller's timer at `now`: a step if one is due (see the module docstring),
        else nothing."""
        if now < self.next_step_s() - DUE_SLACK_S:
            return []
        return self.tick(now)

    def tick(self, now: float) -> list[SessionEvent]:
        """One step at `now`, due or not: housekeeping, engagement, one controller step."""
        self.last_step_s = now
        self.steps += 1
        if self._t0 is None:
            self._t0 = now
        queued, self._queued = self._queued, []
        if self.sysid is None:
            return queued
        events = queued + self.link.watch(now)
        events += self.link.send_requests(now)
        if self.link.link_ok:
            events += self._preflight_events(self.preflight.tick(now, self.sysid))
        events += self._engagement(now)
        if self.phase != "faulted":
            events += self.link.own_heartbeat(now, self.phase == "engaged")
        return events

    def announce(self, severity: int, text: str) -> list[Event]:
        """One notice from the shell (e.g. the parameter file could not be written): a log
        line, and a STATUSTEXT once the autopilot is known."""
        return self._notice(severity, text)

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
        if not self.drive:
            return "checking only (preflight command)"
        why = self.preflight.blocker()
        if why:
            return why
        if self._gcs_stale(now) and self.settings.gcs_lost != "continue":
            return "no ground station heartbeat"
        nav = self.nav.problem(now)
        if nav:
            return nav
        if not self._state_fresh(now):
            run = self.decoder.rejected_run(now, self.settings.state_timeout_s)
            if run is not None:
                return f"rejected state: {run}"
            if self.decoder.current() is None and NO_POSITION_YET in self.counters.rejected:
                return "waiting for the autopilot's EKF origin"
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
        events = self._idle_output()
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
        self._refresh_controller()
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
            run = self.decoder.rejected_run(now, self.settings.state_timeout_s)
            if run is not None:
                return self._fail(f"rejected state: {run}: neutral", "neutral")
            return self._fail("vehicle state timeout: neutral", "neutral")
        nav = self.nav.problem(now)
        if nav:
            return self._fail(f"{nav}: neutral", "neutral")
        events: list[Event] = []
        if self._gcs_stale(now) and not self._gcs_lost:
            self._gcs_lost = True
            action = self.settings.gcs_lost
            if action != "continue":
                return self._fail(f"ground station heartbeat lost: {action}", action)
            events += self._notice(WARNING, "ground station heartbeat lost: continuing")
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

    def _idle_output(self) -> list[Event]:
        """The releases still due, or for a boat without a receiver neutral instead."""
        s = self.settings
        if not streams_neutral(s.rc_receiver, self.link.link_ok, self.preflight.state, self.drive):
            return self._releasing()
        self._release_left = 0
        return [self._output(self.encoder.neutral(self.sysid))]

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
