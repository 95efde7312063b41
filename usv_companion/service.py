"""The companion service: the asyncio shell around `mavlink.session.Session`.

Tasks: the transport's receive path (feeds the session), the control loop at the control
rate on the monotonic clock (drift-free: deadlines are k * h from the start), and the
shutdown path (neutral, release, flush). All decisions are the session's; this module only
moves messages, keeps time and writes the run directory:

- `mavlink.tlog`: every packet in both directions (pymavlink .tlog, read with mavlogdump);
- `controller.csv`: one row of controller internals per engaged control period;
- `service.log`: the log lines (each session notice is one line);
- `status.json`: at the end, the session's `status()` and the packet counts.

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
"""

from __future__ import annotations

import asyncio
import contextlib
import csv
import json
import logging
import math
import signal
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol, TextIO

from usv_companion.mavlink.control_step import SAMPLE_COLUMNS
from usv_companion.mavlink.events import COMPONENT_ID, CRITICAL, WARNING, Notice, Sample, Send
from usv_companion.mavlink.session import Session
from usv_companion.mavlink.signing import Signing, SigningConfig, open_signing
from usv_companion.mavlink.transport import TlogWriter, Transport, open_transport
from usv_companion.mavlink.wire import Wire

log = logging.getLogger("usv_companion.service")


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
        self._csv_file = (self.out_dir / "controller.csv").open("w", newline="")
        self._csv = csv.writer(self._csv_file)
        self._csv.writerow(SAMPLE_COLUMNS)
        handler = logging.FileHandler(self.out_dir / "service.log")
        handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
        log.addHandler(handler)
        log.setLevel(logging.INFO)
        self._log_handler = handler
        return TlogWriter(self.out_dir / "mavlink.tlog")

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
        deadline = self.clock.now()
        while not stop.is_set():
            now = self.clock.now()
            if self.probe is not None:
                self.probe.tick()
            self._dispatch(self.session.tick(now))
            if self.on_tick is not None:
                self.on_tick(self.session, now)
            deadline += h
            if deadline < self.clock.now() - h:  # fell behind by more than a period: skip
                deadline = h * math.ceil(self.clock.now() / h)
            with contextlib.suppress(asyncio.TimeoutError):
                await asyncio.wait_for(stop.wait(), self.clock.wall_delay(deadline))

    def _shutdown(self) -> None:
        s = self.session
        self._dispatch(s.shutdown())
        rej = ", ".join(f"{k}: {v}" for k, v in s.counters.rejected.items())
        tr = self.transport
        if tr is not None:
            log.info("messages received %d, sent %d; rejected %s", tr.received, tr.sent,
                     rej or "none")  # fmt: skip
            tr.close()
        if self.signing is not None:
            self.signing.close()
        if self.out_dir is not None:
            (self.out_dir / "status.json").write_text(json.dumps(self.status(), indent=1))
        self._close_logs()
