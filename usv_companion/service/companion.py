"""The companion service: the asyncio shell around `mavlink.session.Session`.

The receive path feeds the session each message as it is decoded, and calls `Session.timer`
at once when `Session.next_step_s()` has come: the step follows a complete new vehicle
state, and the timer is then set again from that step. One timer (an event-loop callback,
`loop.call_at`, no task per period) calls it when `next_step_s()` comes otherwise (a state
that waited for the minimum spacing, or the watchdog's step for a late one), and runs again
at least a period after it ran; while states come on time it does not run at all, except
for the systemd keep-alive when one is due (each wake-up of the event loop costs more CPU
than the work it does). Times are
the service's clock (`clock.ServiceClock`: whole microseconds, scaled by
`time_scale`; with `follow_clock`, the SITL's simulated time). Then the shutdown path
(neutral, release, flush). All decisions are the session's; this module only moves
messages, keeps time and writes the run directory (`run_logs`).

Replay. The session reads no clock and is fed only through those calls, so the same calls
with the same arguments at the same instants give the same messages: `usv-companion replay`
(`usv_companion.results.replay`) builds a fresh session from `mission.yaml` and the start row's
parameters and feeds it `inputs.csv`, taking each received message from its tlog record.
Instants are exact because the clock counts whole microseconds and the session is given
t_us / 1e6, and every call is recorded with its t_us (the tlog's stamp of a received packet
is that instant plus the start's UNIX time, so the tlog alone holds the receive instants,
and mavlogdump reads it as before). Not recorded: `Session.operator_pause` (the live page's
pause), which changes the session from outside these calls.

With `link.signing` set, every packet sent is signed and every packet received is checked
(`mavlink.signing`); rejected packets are counted in the status by reason.

Only the messages the session acts on (`session_settings.RECEIVED_IDS`) are decoded from a datagram
(`Wire` with `wanted`); the others are logged as received.

`time_scale` runs the service's clock faster than real time, for a SITL run with
`--speedup`: the controller's sample period h stays the simulated period 1 / rate_hz. The
largest lateness of the timer (how long after it was due it ran, in wall time times the
scale) is `max_late_s` in the status.

`probe` (a `ServiceProbe`, for timing the service from outside, as the benchmarks do) is
told of three moments, synchronously, on the event loop: `received(msg_id)` when a message
arrives, before the session sees it; `tick()` at the start of each timer callback, before
the session's timer; `sent(msg_id)` right after each message has been handed to the
transport. It reads its own clock and must return quickly. Without a probe (the default)
the service neither computes the ids nor makes a call.

`on_tick(session, now)` is called after every step of the session (in either path).

`observers` (callables, for a live view) are given every session event (`Send`, `Notice`,
`Sample`, `ParamsChanged`) in order, before the service acts on it; they run on the event
loop and must return quickly.

Under systemd (`Type=notify`, `usv_companion.service.systemd`; the notifier defaults to the one
`$NOTIFY_SOCKET` describes; disabled when unset, and then costs a test per tick):
`READY=1` once the autopilot's heartbeat has been heard and the preflight has passed;
`STATUS=` the engagement state (`engagement_status`) whenever it changes; `STOPPING=1` on
shutdown. `WATCHDOG=1` (every half `$WATCHDOG_USEC`) is sent from the timer only, at the
start of its callback, and only by a punctual one: a callback that runs more than
`WATCHDOG_LATE_PERIODS` periods after it was due, or after the previous callback and the
`WATCHDOG_PERIODS` it may wait (wall time times the scale), sends none, so a hung or
starved loop stops the keep-alives and systemd restarts the process. Until READY the same
callbacks also send `EXTEND_TIMEOUT_USEC=$WATCHDOG_USEC` (without a watchdog: 15 s every
`EXTEND_INTERVAL_S`): waiting for the autopilot is not a start-up timeout, a hung loop is.
The timer is set for the next keep-alive when that comes before the next step's due time.
Its lateness counts from its due time and from the previous step or callback, whichever
path ran it; a step on a state that comes after the timer was due counts as the timer's.

The event loop is the caller's (`service.event_loop`: uvloop's where installed). A timer
callback that comes before the step is due, by no more than `EARLY_TIMER_S` (uvloop's
timers can), is set again once for just after the due time, without calling the session;
from then on the timer is set `EARLY_TIMER_S` after each due time still ahead, so that it
does not come early again (each early callback was a wake-up of its own, five or more a
second on uvloop: the watchdog's steps in Rover's 40 ms gaps came early).
"""

from __future__ import annotations

import asyncio
import gc
import json
import logging
import logging.handlers
import math
import signal
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from usv_companion.mavlink.events import COMPONENT_ID, CRITICAL, WARNING, Notice, Sample, Send
from usv_companion.mavlink.params import ParamsChanged
from usv_companion.mavlink.session import Session
from usv_companion.mavlink.session_settings import RECEIVED_IDS
from usv_companion.mavlink.signing import Signing, SigningConfig, open_signing
from usv_companion.mavlink.step_clock import DUE_SLACK_S, WATCHDOG_PERIODS
from usv_companion.mavlink.transport import TlogWriter, Transport, open_transport
from usv_companion.mavlink.wire import Wire
from usv_companion.service import param_store
from usv_companion.service import record as session_record
from usv_companion.service.clock import ServiceClock
from usv_companion.service.run_logs import RunLogs
from usv_companion.service.systemd import Notifier
from usv_companion.settings.mission import Mission
from usv_companion.settings.service import LogsConfig

log = logging.getLogger("usv_companion.service")

#: A control tick that starts later than this many periods after its deadline sends no
#: WATCHDOG=1 (see the module docstring).
WATCHDOG_LATE_PERIODS = 2.0
#: Without a watchdog (no `$WATCHDOG_USEC`), how often the start timeout is extended (by three
#: times this) until READY.
EXTEND_INTERVAL_S = 5.0
#: The timer runs again not sooner than this many periods after it ran.
IDLE_WAIT_PERIODS = 1.0
#: A timer callback this little before the step is due (wall s) came early: it is set again
#: for this long after the due time, once (uvloop's timers run up to about 1.5 ms early).
EARLY_TIMER_S = 0.002
#: Messages whose time_boot_ms is the autopilot's clock (for the simulated clock).
BOOT_STAMPED = frozenset(
    (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mavlink.MAVLINK_MSG_ID_ATTITUDE)
)


def engagement_status(session: Session, endpoint: str) -> str:
    """One line for `systemctl status`: where the service stands with the autopilot."""
    if session.sysid is None:
        return f"waiting for the autopilot's heartbeat on {endpoint}"
    if not session.link.link_ok:
        return "autopilot heartbeat lost"
    pf = session.preflight
    if pf.state == "failed":
        return pf.failure or "preflight failed"
    if pf.state != "passed":
        return "preflight: reading parameters"
    if session.phase == "engaged":
        return f"engaged in {session.mode_name}"
    if session.phase == "faulted":
        return f"faulted ({session.fault}): until the pilot disarms or changes mode"
    if session.waiting:
        return f"idle: {session.waiting}"
    return f"idle: ready; engages when armed in {session.mode_name}"


class ServiceProbe(Protocol):
    """What a timing probe of the service implements (see the module docstring)."""

    def received(self, msg_id: int) -> None:
        """A message with this MAVLink id arrived; the session has not seen it yet."""

    def tick(self) -> None:
        """A timer callback starts: the session's tick comes next."""

    def sent(self, msg_id: int) -> None:
        """A message with this MAVLink id has just been written to the link (with the
        others of its datagram: `Service._dispatch`)."""


class Service:
    """One run of the companion against one autopilot link."""

    def __init__(
        self,
        session: Session,
        endpoint: str,
        out_dir: Path | None = None,
        time_scale: float = 1.0,
        on_tick: Callable[[Session, float], None] | None = None,
        baud: int = 115200,
        signing: SigningConfig | None = None,
        *,
        probe: ServiceProbe | None = None,
        notifier: Notifier | None = None,
        logs: LogsConfig | None = None,
        params_path: Path | None = None,
        observers: Sequence[Callable[[Any], None]] = (),
        mission: Mission | None = None,
        follow_clock: bool = False,
    ) -> None:
        self.endpoint = endpoint
        self.session = session
        self.rate_hz = 1.0 / session.h
        self.baud = baud
        self.signing_config = signing or SigningConfig()
        self.clock = ServiceClock(time_scale, follow_clock)
        self.out_dir = out_dir
        self.on_tick = on_tick
        self.probe = probe
        self.logs = logs or LogsConfig()
        self.params_path = params_path
        self.observers = tuple(observers)
        self.mission = mission
        self.notifier = notifier if notifier is not None else Notifier.from_environment()
        self.late_ticks = 0  # timer callbacks > WATCHDOG_LATE_PERIODS periods late
        self.max_late_s = 0.0  # the largest lateness of the timer (wall s times the scale)
        self._ready_sent = False
        self._status_sent = ""
        self._next_keepalive = -math.inf
        self.transport: Transport | None = None
        self.signing: Signing | None = None
        self._files = RunLogs()
        self._start_unix_us = int(time.time() * 1e6)
        self._call_us = 0  # the service-clock instant of the session call being served
        self._timer: asyncio.TimerHandle | None = None
        self._armed_s = math.inf  # when the timer is due, service clock
        self._armed_wall = 0.0  # and on the event loop's clock
        self._early_due = math.nan  # the due time a timer callback came early for
        self._served_wall = math.inf  # the last step or timer callback, event loop's clock
        self._notify: Notifier | None = None
        # the loop `run` serves on: asyncio.get_running_loop() costs a getpid() system call
        # each time (its fork check), two a step
        self._loop: asyncio.AbstractEventLoop | None = None

    # ------------------------------------------------------------ plumbing

    def _open_logs(self) -> TlogWriter | None:
        if self.out_dir is None:
            return None
        fp, fv = self.session.settings.fields, self.session.field
        params = {} if fp is None or fv is None else fp.overrides(fv)
        start = session_record.start_row(self._start_unix_us, params)
        return self._files.open(self.out_dir, self.logs, self.mission, start)

    def _close_logs(self) -> None:
        self._files.close()

    def _dispatch(self, events: list[Any]) -> None:
        """Carry out the session's events in order; the messages of consecutive `Send`s go
        out together (`Transport.hold`), before the next other event reaches the observers:
        a step's setpoint, followed by its sample, alone and at once, its telemetry as one
        datagram; each is logged once written."""
        tr = self.transport
        held: list[int] = []  # the ids of the messages the transport holds
        try:
            for ev in events:
                is_send = isinstance(ev, Send)
                if held and not is_send:
                    self._flush(held)
                for observe in self.observers:
                    observe(ev)
                if not is_send:
                    self._carry_out(ev)
                elif tr is not None and self.session.sysid is not None:
                    tr.set_identity(ev.system or self.session.sysid, COMPONENT_ID)
                    tr.hold(ev.msg, self._start_unix_us + self._call_us)
                    held.append(ev.msg.get_msgId())
        finally:
            if held:
                self._flush(held)

    def _flush(self, held: list[int]) -> None:
        """Write the messages held (their ids `held`), tell the probe of each, then log and
        record each (`inputs.csv`: its tlog record)."""
        assert self.transport is not None
        probe = self.probe

        def written() -> None:
            assert probe is not None
            for msg_id in held:
                probe.sent(msg_id)

        records = self.transport.flush(None if probe is None else written)
        held.clear()
        for record in records:
            self._record(session_record.SENT, record)

    def _carry_out(self, ev: Any) -> None:
        """One event other than a `Send`."""
        if isinstance(ev, Notice):
            level = logging.WARNING if ev.severity <= WARNING else logging.INFO
            if ev.severity <= CRITICAL:
                level = logging.ERROR
            log.log(level, ev.text)
        elif isinstance(ev, Sample) and self._files.controller is not None:
            self._files.controller.writerow(ev)
        elif isinstance(ev, ParamsChanged) and self.params_path is not None:
            try:
                param_store.save(self.params_path, ev.values)
            except OSError as e:
                self._dispatch(
                    self.session.announce(WARNING, f"parameters not saved: {e.strerror}")
                )

    def _record(self, call: str, arg: object = "") -> None:
        """One row of `inputs.csv` at the current call's instant."""
        if self._files.inputs is not None:
            self._files.inputs.writerow((call, self._call_us, arg))

    def _stamp(self, msg: Any) -> int:
        """The tlog stamp of a packet received now (the transport's `stamp`)."""
        boot = None  # only a clock that follows the autopilot's reads it
        if self.clock.follow and msg is not None and msg.get_msgId() in BOOT_STAMPED:
            boot = msg.time_boot_ms / 1000.0
        return self._start_unix_us + self.clock.heard(boot)

    def _on_message(self, msg: Any) -> None:
        tr = self.transport
        assert tr is not None
        if self.probe is not None:
            self.probe.received(msg.get_msgId())
        self._call_us = tr.last_us - self._start_unix_us
        self._record(session_record.RECEIVE, tr.last_record)
        now = self._call_us / 1e6
        events = self.session.receive(msg, now)
        if events:  # most messages answer nothing
            self._dispatch(events)
        due = self.session.next_step_s()
        if due <= now + DUE_SLACK_S:  # a new state: step now, and the timer waits from it
            self._lateness(self._event_loop().time())
            self._timer_call()
            self._arm()
        elif due < self._armed_s:
            self._arm()

    def _on_reject(self, reason: str) -> None:
        self._call_us = self.clock.now_us()
        self._record(session_record.REJECTED, reason)
        self._dispatch(self.session.rejected(reason))

    def _timer_call(self) -> None:
        """`Session.timer` at `_call_us` (recorded); after a step, the step's hooks."""
        self._record(session_record.TICK)
        steps = self.session.steps
        now = self._call_us / 1e6
        self._dispatch(self.session.timer(now))
        if self.session.steps == steps:
            return
        if self.on_tick is not None:
            self.on_tick(self.session, now)
        if self._notify is not None:
            self._report(self._notify)

    def status(self) -> dict[str, Any]:
        """The session's status with the packet counts of the link."""
        tr = self.transport
        return {
            **self.session.status(),
            "received": tr.received if tr is not None else 0,
            "sent": tr.sent if tr is not None else 0,
            "signing": self.signing is not None,
            "late_ticks": self.late_ticks,
            "max_late_s": round(self.max_late_s, 6),
        }

    # ----------------------------------------------------------------- run

    async def run(self, stop: asyncio.Event | None = None) -> int:
        """Serve until `stop` is set (or SIGINT/SIGTERM); neutral, flush, return 0."""
        stop = stop or asyncio.Event()
        loop = self._loop = asyncio.get_running_loop()
        installed = []
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                loop.add_signal_handler(sig, stop.set)
                installed.append(sig)
            except (NotImplementedError, RuntimeError):
                pass
        self.signing = open_signing(self.signing_config, "service")
        wire = Wire(0, 0, self.signing, self._on_reject, wanted=RECEIVED_IDS)
        tlog = self._open_logs()
        try:
            self.transport = await open_transport(
                self.endpoint, self._on_message, tlog, self.baud, wire, self._stamp
            )
        except BaseException:  # e.g. the port in use: the run's logs closed, the error shown
            if tlog is not None:
                tlog.close()
            self._close_logs()
            if self.signing is not None:
                self.signing.close()
            raise
        log.info(
            "listening on %s, control at %g Hz, engagement mode %s, signing %s",
            self.endpoint, self.rate_hz, self.session.mode_name,
            "on" if self.signing is not None else "off",
        )  # fmt: skip
        # what start-up built (with the compiled backup check, some 10^5 objects) lives as
        # long as the process: out of the collector's scans (its garbage collected first),
        # a full collection does not stall the loop for tens of milliseconds
        gc.collect()
        gc.freeze()
        try:
            await self._control_loop(stop)
        finally:
            self._shutdown()
            for sig in installed:
                loop.remove_signal_handler(sig)
            self._loop = None
        return 0

    async def _control_loop(self, stop: asyncio.Event) -> None:
        """Run the timer until `stop` is set."""
        self._notify = self.notifier if self.notifier.enabled else None
        self._arm()
        try:
            await stop.wait()
        finally:
            if self._timer is not None:
                self._timer.cancel()
                self._timer = None
            self._armed_s = math.inf

    def _arm(self, min_wait_s: float = 0.0) -> None:
        """(Re)schedule the timer for `Session.next_step_s()` (at least `min_wait_s` of wall
        time away; a due time ahead `EARLY_TIMER_S` later once a callback came early, that
        is once `_early_due` is set). A due time already past keeps its place on the wall
        clock, so that the callback's lateness counts from it."""
        loop = self._event_loop()
        if self._timer is not None:
            self._timer.cancel()
        self._armed_s = due = self.session.next_step_s()
        ahead = (due - self.clock.now()) / self.clock.scale if math.isfinite(due) else 0.0
        if ahead > 0.0 and not math.isnan(self._early_due):
            ahead += EARLY_TIMER_S
        self._armed_wall = loop.time() + (max(min_wait_s, ahead) if min_wait_s else ahead)
        if self._keepalive_pending():  # loop.time() is time.monotonic(), the keep-alive's
            keepalive = max(self._next_keepalive, loop.time() + min_wait_s)
            self._armed_wall = min(self._armed_wall, keepalive)
        self._timer = loop.call_at(self._armed_wall, self._on_timer)

    def _event_loop(self) -> asyncio.AbstractEventLoop:
        """The loop `run` serves on (the running one outside `run`)."""
        return self._loop or asyncio.get_running_loop()

    def _lateness(self, wall: float) -> bool:
        """Record how late the timer's work is at `wall` (event loop's clock): after the
        timer's due time, or too long after the previous step or callback (a due time
        already past when armed is met at once, however long the loop was starved); whether
        that is more than `WATCHDOG_LATE_PERIODS`."""
        h = self.session.h
        late_s = self.clock.scale * max(
            wall - self._armed_wall,
            wall - self._served_wall - WATCHDOG_PERIODS * h / self.clock.scale,
        )
        self._served_wall = wall
        self.max_late_s = max(self.max_late_s, late_s)
        late = late_s > WATCHDOG_LATE_PERIODS * h
        if late:
            self.late_ticks += 1
        return late

    def _on_timer(self) -> None:
        self._timer = None
        h = self.session.h
        loop = self._event_loop()
        due, now = self.session.next_step_s(), self.clock.now()
        ahead = (due - now) / self.clock.scale
        if DUE_SLACK_S < ahead <= EARLY_TIMER_S and due != self._early_due:
            # come early (uvloop's clock counts milliseconds): once more, just after the due
            self._early_due = due
            self._timer = loop.call_later(ahead + EARLY_TIMER_S, self._on_timer)
            return
        late = self._lateness(loop.time())
        if self._notify is not None:
            self._keepalive(self._notify, late)
        if self.probe is not None:
            self.probe.tick()
        self._call_us = self.clock.now_us()
        self._timer_call()
        # next when due; when nothing was (the step ran on a state meanwhile, or the clock
        # is held), not sooner than a period from now
        self._arm(IDLE_WAIT_PERIODS * h / self.clock.scale)

    def _keepalive_pending(self) -> bool:
        """Whether `_keepalive` has more to send: WATCHDOG=1 under a watchdog, else
        EXTEND_TIMEOUT_USEC until READY."""
        n = self._notify
        if n is None:
            return False
        return (n.watchdog_interval_s is not None and n.watchdog_usec is not None) or (
            not self._ready_sent
        )

    def _keepalive(self, notifier: Notifier, late: bool) -> None:
        """WATCHDOG=1 (and EXTEND_TIMEOUT_USEC until READY) when due, from a punctual tick;
        without a watchdog, only EXTEND_TIMEOUT_USEC until READY."""
        if late:
            return
        t = time.monotonic()  # systemd's timers run on wall time, whatever the time scale
        if t < self._next_keepalive:
            return
        interval, usec = notifier.watchdog_interval_s, notifier.watchdog_usec
        fields = []
        if interval is not None and usec is not None:
            fields.append("WATCHDOG=1")
        elif self._ready_sent:
            return
        else:
            interval, usec = EXTEND_INTERVAL_S, int(3e6 * EXTEND_INTERVAL_S)
        if not self._ready_sent:
            fields.append(f"EXTEND_TIMEOUT_USEC={usec}")
        if notifier.notify(*fields):
            self._next_keepalive = t + interval

    def _report(self, notifier: Notifier) -> None:
        """READY=1 once, STATUS= on change; a datagram that could not go is tried next tick."""
        s = self.session
        if not self._ready_sent and s.sysid is not None and s.preflight.state == "passed":
            self._ready_sent = notifier.ready()
            if self._ready_sent:
                log.info("systemd: ready")
        text = engagement_status(s, self.endpoint)
        if text != self._status_sent and notifier.status(text):
            self._status_sent = text

    def _shutdown(self) -> None:
        s = self.session
        if self.notifier.enabled:
            self.notifier.notify("STOPPING=1", "STATUS=stopping: neutral, release, flush")
        self._call_us = self.clock.now_us()
        self._record(session_record.SHUTDOWN)
        self._dispatch(s.shutdown())
        rej = ", ".join(f"{k}: {v}" for k, v in s.counters.rejected.items())
        tr = self.transport
        if tr is not None:
            log.info("messages received %d, sent %d; rejected %s", tr.received, tr.sent,
                     rej or "none")  # fmt: skip
            tr.close()
        if self.signing is not None:
            self.signing.close()
        if self.late_ticks:
            log.info("control ticks more than %g periods late: %d", WATCHDOG_LATE_PERIODS,
                     self.late_ticks)  # fmt: skip
        if self.out_dir is not None:
            (self.out_dir / "status.json").write_text(json.dumps(self.status(), indent=1))
        self._close_logs()
        self.notifier.close()
