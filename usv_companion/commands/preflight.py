"""Check an autopilot before a run: `preflight MISSION [--connect ENDPOINT] [--timeout S]`.

Connects as `run` does (the same transport and session, which never engages here), reads
and checks the parameters the mission's output path depends on (the session's preflight,
`usv_companion.mavlink.preflight`) and prints them as a table (parameter, value, needed,
ok). Then it proves the command path without moving the boat: with the vehicle disarmed it
sends neutral RC overrides from `link.rc_sysid`, asks for RC_CHANNELS with
MAV_CMD_REQUEST_MESSAGE until they echo the neutral PWM on the steering and throttle
channels, and releases the channels. Exit 0 when ready, 2 when not (with a one-line error
when no autopilot, or no parameter, answers within --timeout).
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import sys
from typing import Any, Literal

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from usv_companion import assemble
from usv_companion.commands.run import add_link_arguments
from usv_companion.control.controller import Controller
from usv_companion.mavlink.events import INFO, WARNING, Event, Notice, Send
from usv_companion.mavlink.output import OutputEncoder
from usv_companion.mavlink.preflight import fmt
from usv_companion.mavlink.session import Session
from usv_companion.mavlink.session_settings import SessionSettings
from usv_companion.service.companion import Service
from usv_companion.settings.mission import load_mission

#: RC_CHANNELS requests (one per `link.request_retry_s`) without the echo: the check fails.
ECHO_REQUESTS = 5


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_link_arguments(p)
    p.add_argument(
        "--timeout",
        type=float,
        default=30.0,
        metavar="S",
        help="give up after S seconds (default 30)",
    )


class CommandPath:
    """Neutral overrides that RC_CHANNELS must echo, then released. Pure: `tick` returns
    what to send, `receive` takes RC_CHANNELS of the autopilot.

    state: waiting (for the vehicle to be disarmed) -> sending (neutral overrides every
    period, RC_CHANNELS asked for every `retry_s`) -> releasing (`release_repeats` releases)
    -> done. `echoed` is set when RC_CHANNELS showed the neutral PWM on both channels;
    `failure` says why not.
    """

    def __init__(
        self, encoder: OutputEncoder, rc_sysid: int, retry_s: float, release_repeats: int
    ) -> None:
        self.encoder = encoder
        self.rc_sysid = rc_sysid
        self.retry_s = retry_s
        self.release_repeats = release_repeats
        self.state: Literal["waiting", "sending", "releasing", "done"] = "waiting"
        self.echoed = False
        self.failure = ""
        self.note = ""  # why it has not started
        self.seen: dict[int, int] = {}  # the last RC_CHANNELS values of the two channels
        self.want: dict[int, int] = {}
        self.sent_override = False
        self._requests = 0
        self._t_request = -float("inf")
        self._release_left = 0

    def receive(self, msg: Any) -> list[Event]:
        """Take an RC_CHANNELS of the autopilot."""
        if self.state != "sending":
            return []
        self.seen = {ch: getattr(msg, f"chan{ch}_raw") for ch in self.want}
        if self.seen != self.want:
            return []
        self.echoed = True
        return self._release(Notice(INFO, f"command path: echoed {self.values()}"))

    def values(self, which: dict[int, int] | None = None) -> str:
        """'ch1 1500, ch3 1500' of the wanted (or given) channel values."""
        values = self.want if which is None else which
        return ", ".join(f"ch{ch} {v}" for ch, v in values.items())

    def tick(self, now: float, sysid: int, armed: bool) -> list[Event]:
        """One period: the overrides, the requests, the releases that are due."""
        if self.state == "waiting":
            if armed:
                self.note = "vehicle armed: disarm it to check the command path"
                return []
            self.note = ""
            self.state = "sending"
            neutral = self.encoder.neutral(sysid)
            self.want = {ch: getattr(neutral, f"chan{ch}_raw") for ch in self.encoder.channels()}
        if self.state == "sending":
            if armed:
                self.failure = "vehicle armed during the check"
                return self._release(Notice(WARNING, f"command path: {self.failure}"))
            events: list[Event] = [Send(self.encoder.neutral(sysid), self.rc_sysid)]
            self.sent_override = True
            if now - self._t_request >= self.retry_s:
                if self._requests >= ECHO_REQUESTS:
                    self.failure = self._no_echo()
                    return self._release(Notice(WARNING, "command path: no echo of the override"))
                self._requests += 1
                self._t_request = now
                events.append(Send(request_message(sysid, mavlink.MAVLINK_MSG_ID_RC_CHANNELS)))
            return events
        if self.state == "releasing":
            self._release_left -= 1
            if self._release_left <= 0:
                self.state = "done"
            return [Send(self.encoder.release(sysid), self.rc_sysid)]
        return []

    def _no_echo(self) -> str:
        if not self.seen:
            return "no RC_CHANNELS from the autopilot"
        return (
            f"RC_CHANNELS shows {self.values(self.seen)}, not {self.values()}: "
            "the overrides are not applied"
        )

    def _release(self, notice: Notice) -> list[Event]:
        self.state = "releasing"
        self._release_left = self.release_repeats
        return [notice]

    def shutdown(self, sysid: int | None) -> list[Event]:
        """Releases still owed when the command stops early."""
        if sysid is None or not self.sent_override or self.state == "done":
            return []
        self.state = "done"
        return [Send(self.encoder.release(sysid), self.rc_sysid)] * self.release_repeats


def request_message(sysid: int, msg_id: int) -> Any:
    """MAV_CMD_REQUEST_MESSAGE of one message."""
    return mavlink.MAVLink_command_long_message(
        sysid, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, float(msg_id), 0, 0, 0, 0, 0, 0
    )


class PreflightSession(Session):
    """The service's session that never engages, with the command-path check once the
    preflight has passed and the stream requests are answered (so that the REQUEST_MESSAGE
    ack is not taken for theirs)."""

    def __init__(
        self, settings: SessionSettings, controller: Controller, encoder: OutputEncoder
    ) -> None:
        super().__init__(settings, controller, encoder, drive=False)
        self.path = CommandPath(
            encoder, settings.rc_sysid, settings.link.request_retry_s, settings.release_repeats
        )

    def receive(self, msg: Any, now: float) -> list[Event]:
        events = super().receive(msg, now)
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if msg.get_type() == "RC_CHANNELS" and self.sysid is not None and src == (self.sysid, 1):
            events += self._notices(self.path.receive(msg))
        return events

    def tick(self, now: float) -> list[Event]:
        events = super().tick(now)
        ap = self.link
        if self.sysid is None or not ap.link_ok or self.preflight.state != "passed":
            return events
        if ap.pending():
            self.path.note = "waiting for the stream requests to be acknowledged"
            return events
        return events + self._notices(self.path.tick(now, self.sysid, ap.armed))

    def _notices(self, events: list[Event]) -> list[Event]:
        out: list[Event] = []
        for ev in events:
            out += self._notice(ev.severity, ev.text) if isinstance(ev, Notice) else [ev]
        return out

    def shutdown(self) -> list[Event]:
        return super().shutdown() + self.path.shutdown(self.sysid)

    @property
    def done(self) -> bool:
        """Nothing more to find out: the preflight failed, or the command path is checked."""
        return self.preflight.state == "failed" or self.path.state == "done"


def table(rows: list[dict[str, Any]]) -> str:
    """The preflight table as aligned text: parameter, value, needed, ok."""
    lines = [("parameter", "value", "needed", "ok")]
    for r in rows:
        value = "-" if r["value"] is None else fmt(r["value"])
        lines.append((r["name"], value, r["needs"], r["status"]))
    widths = [max(len(line[i]) for line in lines) for i in range(3)]
    return "\n".join(
        f"{a:<{widths[0]}}  {b:<{widths[1]}}  {c:<{widths[2]}}  {d}".rstrip()
        for a, b, c, d in lines
    )


def report(s: PreflightSession, endpoint: str, timeout_s: float) -> tuple[int, str, str]:
    """(exit status, text for stdout, one-line error for stderr) of a finished check."""
    if s.sysid is None:
        return 2, "", f"error: no autopilot heartbeat on {endpoint} within {timeout_s:g} s"
    pre = s.preflight
    if not pre.values and pre.state == "running":
        return 2, "", (
            f"error: the autopilot (system {s.sysid}) answered no PARAM_REQUEST_READ "
            f"within {timeout_s:g} s"
        )  # fmt: skip
    lines = [f"autopilot: system {s.sysid}", table(pre.table())]
    why = ""
    if pre.state == "running":
        n = sum(1 for r in pre.table() if r["status"] == "waiting")
        why = f"preflight incomplete: {n} parameter(s) unanswered within {timeout_s:g} s"
    elif pre.state == "failed":
        why = pre.failure
    path = s.path
    if path.echoed:
        released = "released" if path.state == "done" else "release pending"
        lines.append(f"command path: RC_CHANNELS echoed the neutral override "
                     f"({path.values()}); channels {released}")  # fmt: skip
    elif path.failure:
        lines.append(f"command path: {path.failure}")
        why = why or f"command path: {path.failure}"
    else:
        note = path.note or ("not checked" if pre.state != "passed" else "no echo in time")
        lines.append(f"command path: {note}")
        why = why or f"command path: {note}"
    lines.append(f"not ready: {why}" if why else "ready")
    return (2 if why else 0), "\n".join(lines), ""


def main(args: argparse.Namespace) -> int:
    mission = load_mission(args.mission)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
    endpoint = args.connect or mission.link.connect
    session = assemble.session(mission, kind=PreflightSession)
    stop = asyncio.Event()

    def on_tick(s: Session, now: float) -> None:
        if session.done or now >= args.timeout:
            stop.set()

    service = Service(
        session, endpoint, None, on_tick=on_tick, baud=args.baud or mission.link.baud,
        signing=mission.link.signing,
    )  # fmt: skip
    asyncio.run(service.run(stop))
    code, out, err = report(session, endpoint, args.timeout)
    if out:
        print(out)
    if err:
        print(err, file=sys.stderr)
    return code
