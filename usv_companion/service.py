"""The companion service: the asyncio shell around `mavlink.session.Session`.

Tasks: the transport's receive path (feeds the session), the control loop at the control
rate on the monotonic clock (drift-free: deadlines are k * h from the start), and the
shutdown path (neutral, release, flush). All decisions are the session's; this module only
moves messages, keeps time and writes the run directory:

- `mavlink.tlog`: every packet in both directions (pymavlink .tlog, read with mavlogdump),
  up to `logs.tlog_max_mb` (then one warning, and the rest of the run is not logged);
- `controller.csv`: one row of controller internals per engaged control period, up to
  `logs.csv_max_mb` likewise;
- `service.log`: the log lines (each session notice is one line), rotated at
  `logs.service_log_mb` into `logs.service_log_backups` copies;
- `status.json`: at the end, the session's `status()` and the packet counts;
- `mission.yaml`: at the start, the mission in force (`mission`, when given), which
  `load_mission` reads back to the same mission.

With `link.signing` set, every packet sent is signed and every packet received is checked
(`mavlink.signing`); rejected packets are counted in the status by reason.

`time_scale` runs the service's clock faster than real time, for a SITL run with
`--speedup`: the controller's sample period h stays the simulated period 1 / rate_hz.

`probe` (a `ServiceProbe`, for timing the service from outside, as the benchmarks do) is
told of three moments, synchronously, on the event loop: `received(msg_id)` when a message
arrives, before the session sees it; `tick()` at the start of each control tick, before the
session steps; `sent(msg_id)` right after each message has been handed to the transport. It
reads its own clock and must return quickly. Without a probe (the default) the service
neither computes the ids nor makes a call.

`observers` (callables, for a live view) are given every session event (`Send`, `Notice`,
`Sample`, `ParamsChanged`) in order, before the service acts on it; they run on the event
loop and must return quickly.

Under systemd (`Type=notify`, `usv_companion.systemd`; the notifier defaults to the one
`$NOTIFY_SOCKET` describes; disabled when unset, and then costs a test per tick):
`READY=1` once the autopilot's heartbeat has been heard and the preflight has passed;
`STATUS=` the engagement state (`engagement_status`) whenever it changes; `STOPPING=1` on
shutdown. `WATCHDOG=1` (every half `$WATCHDOG_USEC`) is sent from the control loop only, at
the start of a tick, and only by a tick that keeps the period: a tick that starts more than
`WATCHDOG_LATE_PERIODS` periods after its deadline (the previous tick's deadline + h, on the
service's clock, before any catch-up) sends none, so a hung or starved loop stops the
keep-alives and systemd restarts the process. Until READY the same ticks also send
`EXTEND_TIMEOUT_USEC=$WATCHDOG_USEC` (without a watchdog: 15 s every `EXTEND_INTERVAL_S`):
waiting for the autopilot is not a start-up timeout, a hung loop is.
"""

from __future__ import annotations

import asyncio
import contextlib
import csv
import json
import logging
import logging.handlers
import math
import signal
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Protocol, TextIO

import yaml

from usv_companion import param_store, schema
from usv_companion.mavlink.control_step import SAMPLE_COLUMNS
from usv_companion.mavlink.events import COMPONENT_ID, CRITICAL, WARNING, Notice, Sample, Send
from usv_companion.mavlink.params import ParamsChanged
from usv_companion.mavlink.session import Session
from usv_companion.mavlink.signing import Signing, SigningConfig, open_signing
from usv_companion.mavlink.transport import TlogWriter, Transport, open_transport
from usv_companion.mavlink.wire import Wire
from usv_companion.mission import Mission
from usv_companion.retention import MB
from usv_companion.service_settings import LogsConfig
from usv_companion.systemd import Notifier

log = logging.getLogger("usv_companion.service")

#: A control tick that starts later than this many periods after its deadline sends no
#: WATCHDOG=1 (see the module docstring).
WATCHDOG_LATE_PERIODS = 2.0
#: Without a watchdog (no `$WATCHDOG_USEC`), how often the start timeout is extended (by three
#: times this) until READY.
EXTEND_INTERVAL_S = 5.0


class ScaledClock:
    """Monotonic seconds since creation, times `scale`."""

    def __init__(self, scale: float = 1.0) -> None:
        if not scale > 0:
            raise ValueError("time scale must be positive")
        self.scale = scale
        self._m0 = time.monotonic()

    def now(self) -> float:
        return (time.monotonic() - self._m0) * self.scale

    def wall_delay(self, until: float) -> float:
        """Wall seconds until the clock reads `until` (0 if past)."""
        return max(0.0, (until - self.now()) / self.scale)


class CappedTlog(TlogWriter):
    """A .tlog that stops at `max_bytes` (whole records: 8-byte time + packet): from the
    first record that does not fit, nothing more is written; `on_full` is called then, once."""

    def __init__(self, path: Path, max_bytes: int, on_full: Callable[[], None]) -> None:
        self._left = max_bytes - (path.stat().st_size if path.exists() else 0)
        super().__init__(path)
        self._on_full: Callable[[], None] | None = on_full
        self.dropped = 0

    def write(self, packet: bytes) -> None:
        size = 8 + len(packet)
        if size > self._left:  # full: this record and every later one are dropped
            self._left = -1
            self.dropped += 1
            if self._on_full is not None:
                self._on_full()
                self._on_full = None
            return
        self._left -= size
        super().write(packet)


class CappedText:
    """A text file (for `csv.writer`) that stops at `max_bytes` characters (whole writes: whole
    rows): from the first write that does not fit, nothing more is written; `on_full` is
    called then, once."""

    def __init__(self, f: TextIO, max_bytes: int, on_full: Callable[[], None]) -> None:
        self._f = f
        self._left = max_bytes
        self._on_full: Callable[[], None] | None = on_full

    def write(self, text: str) -> int:
        if len(text) > self._left:  # full: this write and every later one are dropped
            self._left = -1
            if self._on_full is not None:
                self._on_full()
                self._on_full = None
            return 0
        self._left -= len(text)
        return self._f.write(text)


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
        """A control tick starts: the session steps next."""

    def sent(self, msg_id: int) -> None:
        """A message with this MAVLink id has just been handed to the transport."""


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
    ) -> None:
        self.endpoint = endpoint
        self.session = session
        self.rate_hz = 1.0 / session.h
        self.baud = baud
        self.signing_config = signing or SigningConfig()
        self.clock = ScaledClock(time_scale)
        self.out_dir = out_dir
        self.on_tick = on_tick
        self.probe = probe
        self.logs = logs or LogsConfig()
        self.params_path = params_path
        self.observers = tuple(observers)
        self.mission = mission
        self.notifier = notifier if notifier is not None else Notifier.from_environment()
        self.late_ticks = 0  # ticks that started > WATCHDOG_LATE_PERIODS periods late
        self._ready_sent = False
        self._status_sent = ""
        self._next_keepalive = -math.inf
        self.transport: Transport | None = None
        self.signing: Signing | None = None
        self._csv_file: TextIO | None = None
        self._csv: Any = None
        self._log_handler: logging.Handler | None = None

    # ------------------------------------------------------------ plumbing

    def _open_logs(self) -> TlogWriter | None:
        if self.out_dir is None:
            return None
        self.out_dir.mkdir(parents=True, exist_ok=True)
        cfg = self.logs
        handler = logging.handlers.RotatingFileHandler(
            self.out_dir / "service.log",
            maxBytes=int(cfg.service_log_mb * MB),
            backupCount=cfg.service_log_backups,
        )
        handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
        log.addHandler(handler)
        log.setLevel(logging.INFO)
        self._log_handler = handler
        if self.mission is not None:
            (self.out_dir / "mission.yaml").write_text(
                "# the mission in force for this run (after command-line overrides)\n"
                + yaml.safe_dump(schema.dump(self.mission), sort_keys=False)
            )

        def full(name: str, limit_mb: float, key: str) -> Callable[[], None]:
            return lambda: log.warning(
                "%s reached %g MB (logs.%s): the rest of this run is not written to it",
                name, limit_mb, key,
            )  # fmt: skip

        self._csv_file = (self.out_dir / "controller.csv").open("w", newline="")
        capped = CappedText(self._csv_file, int(cfg.csv_max_mb * MB),
                            full("controller.csv", cfg.csv_max_mb, "csv_max_mb"))  # fmt: skip
        self._csv = csv.writer(capped)
        self._csv.writerow(SAMPLE_COLUMNS)
        return CappedTlog(self.out_dir / "mavlink.tlog", int(cfg.tlog_max_mb * MB),
                          full("mavlink.tlog", cfg.tlog_max_mb, "tlog_max_mb"))  # fmt: skip

    def _close_logs(self) -> None:
        if self._csv_file is not None:
            self._csv_file.close()
            self._csv_file = None
        if self._log_handler is not None:
            log.removeHandler(self._log_handler)
            self._log_handler.close()
            self._log_handler = None

    def _dispatch(self, events: list[Any]) -> None:
        tr, probe = self.transport, self.probe
        for ev in events:
            for observe in self.observers:
                observe(ev)
            if isinstance(ev, Send):
                if tr is not None and self.session.sysid is not None:
                    tr.set_identity(ev.system or self.session.sysid, COMPONENT_ID)
                    tr.send(ev.msg)
                    if probe is not None:
                        probe.sent(ev.msg.get_msgId())
            elif isinstance(ev, Notice):
                level = logging.WARNING if ev.severity <= WARNING else logging.INFO
                if ev.severity <= CRITICAL:
                    level = logging.ERROR
                log.log(level, ev.text)
            elif isinstance(ev, Sample) and self._csv is not None:
                self._csv.writerow(f"{ev.row[c]:.6g}" for c in SAMPLE_COLUMNS)
            elif isinstance(ev, ParamsChanged) and self.params_path is not None:
                try:
                    param_store.save(self.params_path, ev.values)
                except OSError as e:
                    self._dispatch(
                        self.session.announce(WARNING, f"parameters not saved: {e.strerror}")
                    )

    def _on_message(self, msg: Any) -> None:
        if self.probe is not None:
            self.probe.received(msg.get_msgId())
        self._dispatch(self.session.receive(msg, self.clock.now()))

    def _on_reject(self, reason: str) -> None:
        self._dispatch(self.session.rejected(reason))

    def status(self) -> dict[str, Any]:
        """The session's status with the packet counts of the link."""
        tr = self.transport
        return {
            **self.session.status(),
            "received": tr.received if tr is not None else 0,
            "sent": tr.sent if tr is not None else 0,
            "signing": self.signing is not None,
            "late_ticks": self.late_ticks,
        }

    # ----------------------------------------------------------------- run

    async def run(self, stop: asyncio.Event | None = None) -> int:
        """Serve until `stop` is set (or SIGINT/SIGTERM); neutral, flush, return 0."""
        stop = stop or asyncio.Event()
        loop = asyncio.get_running_loop()
        installed = []
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                loop.add_signal_handler(sig, stop.set)
                installed.append(sig)
            except (NotImplementedError, RuntimeError):
                pass
        self.signing = open_signing(self.signing_config, "service")
        wire = Wire(0, 0, self.signing, self._on_reject)
        tlog = self._open_logs()
        self.transport = await open_transport(
            self.endpoint, self._on_message, tlog, self.baud, wire
        )
        log.info(
            "listening on %s, control at %g Hz, engagement mode %s, signing %s",
            self.endpoint, self.rate_hz, self.session.mode_name,
            "on" if self.signing is not None else "off",
        )  # fmt: skip
        try:
            await self._control_loop(stop)
        finally:
            self._shutdown()
            for sig in installed:
                loop.remove_signal_handler(sig)
        return 0

    async def _control_loop(self, stop: asyncio.Event) -> None:
        h = self.session.h
        notifier = self.notifier if self.notifier.enabled else None
        deadline = due = self.clock.now()  # due: this tick's deadline before any catch-up
        while not stop.is_set():
            now = self.clock.now()
            late = now - due > WATCHDOG_LATE_PERIODS * h
            if late:
                self.late_ticks += 1
            if notifier is not None:
                self._keepalive(notifier, late)
            if self.probe is not None:
                self.probe.tick()
            self._dispatch(self.session.tick(now))
            if self.on_tick is not None:
                self.on_tick(self.session, now)
            if notifier is not None:
                self._report(notifier)
            deadline += h
            due = deadline
            if deadline < self.clock.now() - h:  # fell behind by more than a period: skip
                deadline = h * math.ceil(self.clock.now() / h)
            with contextlib.suppress(asyncio.TimeoutError):
                await asyncio.wait_for(stop.wait(), self.clock.wall_delay(deadline))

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
