"""The companion's MAVLink session with no I/O: fed decoded messages and the time, it returns
events — messages to send, notices (each one STATUSTEXT and one log line), control samples.

In the spirit of h11: the caller owns the clock and the sockets. `receive(msg, now)` takes
one decoded message, `timer(now)` is the caller's timer, `tick(now)` one step whether due or
not, `next_step_s()` when `timer` is next due (`step_clock`). Times are seconds on the
caller's clock.

The session is put together from parts (`usv_companion.assemble`); its jobs live beside it:
the messages' senders and the parts they feed in `session_inputs`, the autopilot's identity
and streams in `autopilot_link`, target reports in `target_feed`, the ground-station watch
in `gcs_watch`, the start time in `start_time`, the step's timing in `step_clock`, the
controller's step and its row in `control_step` and what it reports in `step_report`,
neutral and the releases in `session_output`, commands in `session_commands`, the service's
own parameters in `session_params`, the settings in `session_settings`. This module holds
the engagement.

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
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

from usv_companion.control.barrier import TargetState
from usv_companion.control.controller import Controller
from usv_companion.mavlink.control_step import ControlStep
from usv_companion.mavlink.decode import NO_POSITION_YET
from usv_companion.mavlink.events import INFO, NOTICE, WARNING, Event, Notice, Sample, Send
from usv_companion.mavlink.idle_neutral import streams_neutral
from usv_companion.mavlink.output import OutputEncoder
from usv_companion.mavlink.params import REQUESTS, FieldValues
from usv_companion.mavlink.protocol import ROVER_MODE_NAMES, ROVER_MODES
from usv_companion.mavlink.session_commands import command
from usv_companion.mavlink.session_inputs import Inputs, notice
from usv_companion.mavlink.session_output import Outputs
from usv_companion.mavlink.session_params import answer, changed, loaded, rebuilt, with_r_min
from usv_companion.mavlink.session_settings import SessionEvent, SessionSettings
from usv_companion.mavlink.step_clock import DUE_SLACK_S, StepClock
from usv_companion.mavlink.step_report import StepReport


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
        i = self.inputs = Inputs(settings, self._preflight_events)
        # the parts the wire feeds, as `inputs` holds them
        self.link, self.preflight, self.decoder, self.nav = i.link, i.preflight, i.decoder, i.nav
        self.targets, self.feed, self.gcs, self.start_time = i.targets, i.feed, i.gcs, i.start_time
        self.counters = i.counters
        self.encoder = encoder
        self.out = Outputs(encoder, settings.rc_sysid, settings.release_repeats)
        self.stepper = ControlStep(controller, encoder, settings.period_s)
        self.commands_accepted = 0
        self.paused = False
        self.phase = "idle"  # idle | engaged | faulted
        self.fault = ""
        self.waiting = ""
        self.report = StepReport()
        self._handover_seen = False
        self._t_engage = 0.0
        self._lost_warned: set[str] = set()
        self._t0: float | None = None
        self.clock = StepClock(settings.period_s)
        self._last_sample: Sample | None = None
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
        fv, notices = loaded(fp, values)
        self._queued += [*notices, *self._apply_field(fv)]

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
        header = msg.get_header()
        src = (header.srcSystem, header.srcComponent)
        if kind == "COMMAND_LONG":
            return self._command(msg, src)
        if kind in REQUESTS:
            return self._param(msg, src)
        return self.inputs.receive(msg, kind, src, now)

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
        """Count one rejected message (`Inputs.rejected`)."""
        return self.inputs.rejected(reason, text)

    def _command(self, msg: Any, src: tuple[int, int]) -> list[SessionEvent]:
        """A COMMAND_LONG (`session_commands`)."""
        a = command(msg, src, self.sysid, self.settings.gcs_sysids)
        if a.rejected:
            return self.rejected(a.rejected)
        if a.ack is None:
            return []
        events: list[SessionEvent] = []
        if a.pause is not None:
            self.commands_accepted += 1
            events = self._pause_or_continue(a.pause)
        return [Send(a.ack), *events]

    # ------------------------------------------------------------- parameters

    def _param(self, msg: Any, src: tuple[int, int]) -> list[SessionEvent]:
        """PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET (`session_params`)."""
        fp, fv = self.settings.fields, self.field
        if fp is None or fv is None or self.sysid is None:
            return []
        from_gcs = src[0] in self.settings.gcs_sysids
        a = answer(fp, fv, msg, self.sysid, from_gcs, self.phase == "engaged")
        echo: list[SessionEvent] = [Send(m) for m in a.sends]
        if a.rejected:
            return echo + self.rejected(a.rejected)
        if a.refused:
            return echo + self._notice(WARNING, a.refused)
        if a.accepted is None:
            return echo
        applied = self._apply_field(a.accepted)
        return changed(fp, fv, a.accepted) + self._notice(INFO, a.text) + applied

    def _apply_field(self, fv: FieldValues) -> list[Event]:
        """Make `fv` the settings in force: the session's settings and targets at once, the
        pause as USV_ENGAGE says (the controller: at the next engagement)."""
        fp, old = self.settings.fields, self.field
        assert fp is not None and old is not None
        self.field = fv
        table, feed = self.targets, self.feed
        table.interests[:], feed.planned[:] = with_r_min(fp, fv, table.interests, feed.planned)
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
        c = rebuilt(self.controller, self.field)
        if c is not None:
            self.controller = c
            self.stepper = ControlStep(c, self.encoder, self.h)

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
        fp, old = self.settings.fields, self.field
        if fp is not None and old is not None and old.engage == self.paused:  # USV_ENGAGE
            self.field = replace(old, engage=not self.paused)
            events += changed(fp, old, self.field)
        return events

    def status(self) -> dict[str, Any]:
        """Phase, autopilot, preflight (state, failure, table), ground-station watch,
        commands obeyed, rejected messages by reason and the parameters' values."""
        fp = self.settings.fields
        return {
            "phase": self.phase,
            "fault": self.fault,
            "paused": self.paused,
            "autopilot_sysid": self.sysid,
            "preflight": self.preflight.status(),
            "ground_station": self.gcs.status(),
            "commands_accepted": self.commands_accepted,
            "rejected": dict(self.counters.rejected),
            "params": {} if fp is None or self.field is None else fp.values(self.field),
        }

    # ------------------------------------------------------------------ ticks

    @property
    def steps(self) -> int:
        """How many steps have run."""
        return self.clock.steps

    def next_step_s(self) -> float:
        """When `timer` is next due (-inf: now; see `step_clock`)."""
        return self.clock.next_step_s(self.decoder.state_s, self._state_deadline_s())

    def timer(self, now: float) -> list[SessionEvent]:
        """The caller's timer at `now`: a step if one is due (`step_clock`), else nothing."""
        if not self.clock.due(now, self.decoder.state_s, self._state_deadline_s()):
            return []
        return self.tick(now)

    def _state_deadline_s(self) -> float:
        """While engaged, just after the state's timeout runs out: the state-timeout failsafe
        acts then, not at the watchdog's next step (up to `WATCHDOG_PERIODS` later)."""
        if self.phase != "engaged":
            return math.inf
        return self.decoder.state_s + self.settings.state_timeout_s + 2.0 * DUE_SLACK_S

    def tick(self, now: float) -> list[SessionEvent]:
        """One step at `now`, due or not: housekeeping, engagement, one controller step."""
        self.clock.stepped(now, self.decoder.state_s)
        if self._t0 is None:
            self._t0 = now
        queued, self._queued = self._queued, []
        sysid = self.link.sysid
        if sysid is None:
            return queued
        events = queued + self.link.watch(now)
        events += self.link.send_requests(now)
        if self.link.link_ok and (pf_events := self.preflight.tick(now, sysid)):
            events += self._preflight_events(pf_events)
        events += self._engagement(now)
        if self.phase != "faulted":
            events += self.link.own_heartbeat(now, self.phase == "engaged")
        return events

    def announce(self, severity: int, text: str) -> list[Event]:
        """One notice from the shell (e.g. the parameter file could not be written): a log
        line, and a STATUSTEXT once the autopilot is known."""
        return self._notice(severity, text)

    def _notice(self, severity: int, text: str) -> list[Event]:
        return notice(severity, text, self.sysid)

    def pilot_ready(self) -> bool:
        """Autopilot heard from, armed and in the engagement mode."""
        ap = self.link
        return ap.link_ok and ap.armed and ap.custom_mode == self.mode

    @property
    def last_sample(self) -> dict[str, float] | None:
        """The row of the last control sample (None before one)."""
        return None if self._last_sample is None else self._last_sample.row

    def _state_fresh(self, now: float) -> bool:
        """A state received within the timeout (`state_s`: -inf before one, never fresh)."""
        return now - self.decoder.state_s <= self.settings.state_timeout_s

    def _blocker(self, now: float) -> str:
        """Why the service cannot drive now ('' if it can)."""
        if not self.drive:
            return "checking only (preflight command)"
        why = self.preflight.blocker()
        if why:
            return why
        if self.gcs.stale(now) and self.settings.gcs_lost != "continue":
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
        return self.start_time.blocker(now)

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
        self._t_engage = self.start_time.t_zero(now)
        self.out.cancel()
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
        if self.gcs.newly_lost(now):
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
        self.out.hand_back()
        events = self._notice(severity, text)
        return events + (self._faulted() if phase == "faulted" else self._releasing())

    def shutdown(self) -> list[Event]:
        """Events for stopping the service: neutral then release if it was driving."""
        if self.sysid is None or not self.link.link_ok or self.phase == "idle":
            return []
        self.phase = "idle"
        return [
            Notice(INFO, "stopping: neutral, outputs released"),
            self.out.neutral(self.sysid),
            self.out.release(self.sysid),
        ]

    def _idle_output(self) -> list[Event]:
        """The releases still due, or for a boat without a receiver neutral instead."""
        s = self.settings
        if not streams_neutral(s.rc_receiver, self.link.link_ok, self.preflight.state, self.drive):
            return self._releasing()
        self.out.cancel()
        return [self.out.neutral(self.sysid)]

    def _releasing(self) -> list[Event]:
        return self.out.releasing(self.link.link_ok, self.sysid)

    def _faulted(self) -> list[Event]:
        if not self.link.link_ok:
            return []
        if not self.pilot_ready():
            self.phase = "idle"
            self.fault = ""
            self.out.hand_back()
            return self._notice(NOTICE, "failsafe cleared: pilot has control") + self._releasing()
        if self.fault == "neutral":
            return [self.out.neutral(self.sysid)]
        return self._releasing()

    # ---------------------------------------------------------------- control

    def current_targets(self, t_traj: float, now: float) -> list[TargetState]:
        """Every target the controller keeps clear of, with its r_min and sigma."""
        return self.feed.current(t_traj, now)

    def _control(self, now: float) -> list[Event]:
        cur, sysid = self.decoder.current(), self.link.sysid
        assert cur is not None and sysid is not None
        t = now - self._t_engage
        # the robust controller predicts state and targets over the age of the state
        age = max(0.0, now - cur.t) + self.settings.state_latency_s
        targets = self.current_targets(t - age, now - age)
        try:
            out = self.stepper.step(t, now, cur, self.decoder.position_boot_s, targets, age, sysid)
        except (ArithmeticError, ValueError) as e:  # e.g. a target reported on the boat
            return self._fail(f"controller error ({type(e).__name__}): neutral", "neutral")
        self._last_sample = out.sample
        events: list[Event] = [self.out.send(out.setpoint), out.sample]
        if (outpaced := self.report.outpaced_notice(out.outpaced)) is not None:
            events += self._notice(*outpaced)
        since = now - (self._t0 or 0.0)
        rate = self.settings.telemetry_rate_hz
        return events + [Send(m) for m in self.report.telemetry(out.sample, now, rate, since)]
