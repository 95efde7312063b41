"""The session's inputs, without I/O: the parts the wire feeds, and each message checked for
its sender and given to the part it is for (`mavlink.session` decides on what they hold).

Senders. Vehicle state, heartbeats, acks and parameter values are taken only from the
autopilot (its system id, component 1; `link.autopilot_sysid` or the first autopilot
heartbeat heard), target reports only from `tracking.sources` (default: the autopilot's
system), and commands to the service (COMMAND_LONG to component 191) only from
`link.gcs_sysids`; anything else of those kinds is counted and ignored, as is every message
with a bad field (ground-station heartbeats from other ids are ignored uncounted). The first of
each kind of rejection is one notice (log line and STATUSTEXT); `Session.status()` has the
counts.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from usv_companion.control.targets import TargetTable
from usv_companion.mavlink.autopilot_link import AutopilotLink
from usv_companion.mavlink.decode import StateDecoder
from usv_companion.mavlink.events import (
    COMPONENT_ID,
    NOTICE,
    WARNING,
    Counters,
    Event,
    Notice,
    Send,
    statustext,
)
from usv_companion.mavlink.gcs_watch import GcsWatch
from usv_companion.mavlink.nav_trust import NavTrust
from usv_companion.mavlink.preflight import Preflight
from usv_companion.mavlink.protocol import AIS_VELOCITY_CM_S, ais_position_scale
from usv_companion.mavlink.session_settings import AUTOPILOT_KINDS, WAITS, SessionSettings
from usv_companion.mavlink.start_time import StartTime
from usv_companion.mavlink.target_feed import TargetFeed


def notice(severity: int, text: str, sysid: int | None) -> list[Event]:
    """One notice: a log line, and a STATUSTEXT once the autopilot (`sysid`) is known."""
    events: list[Event] = [Notice(severity, text)]
    if sysid is not None:
        events.append(Send(statustext(severity, text)))
    return events


class Inputs:
    """What the wire tells the session: the autopilot's identity and streams, its parameters'
    preflight, the vehicle state, its navigation trust and UTC, the targets, the ground
    station, and the rejected messages' counts."""

    def __init__(
        self, settings: SessionSettings, preflight_events: Callable[[list[Event]], list[Event]]
    ) -> None:
        """`preflight_events`: the session's handling of the preflight's events."""
        s = settings
        self.link = AutopilotLink(s.link)
        self.preflight = Preflight(s.preflight, s.link.request_retry_s)
        self.decoder = StateDecoder(*s.origin, s.limits)
        self.nav = NavTrust()
        self.start_time = StartTime(s.start_epoch_s, s.start_utc)
        self.targets = TargetTable(s.interests, s.tracking)
        # the unit of AIS_VESSEL.velocity is the autopilot's version's (4.5: 0.1 knot)
        unit = None if s.link.request_version else AIS_VELOCITY_CM_S
        self.feed = TargetFeed(
            self.targets, s.planned, s.origin, s.limits, s.target_sources, velocity_unit_mps=unit
        )
        self.gcs = GcsWatch(s.gcs_sysids, s.gcs_timeout_s)
        self.counters = Counters()
        self._preflight_events = preflight_events

    def rejected(self, reason: str, text: str = "") -> list[Event]:
        """Count one rejected message; the first of each reason is a warning notice (`text`,
        else "rejected: REASON"), but for the `WAITS` (counted only: a normal start, not bad
        data)."""
        if self.counters.count(reason) and reason not in WAITS:
            return notice(WARNING, text or f"rejected: {reason}", self.link.sysid)
        return []

    def _reject(self, reason: str | None) -> list[Event]:
        return [] if reason is None else self.rejected(reason)

    def receive(self, msg: Any, kind: str, src: tuple[int, int], now: float) -> list[Event]:
        """Take one decoded message of type `kind` from `src` received at `now`: heartbeats,
        target reports and the autopilot's messages (`AUTOPILOT_KINDS`); any other kind is
        ignored."""
        sysid = self.link.sysid
        if kind == "HEARTBEAT":
            return self._heartbeat(msg, src, now)
        if kind in ("AIS_VESSEL", "FOLLOW_TARGET"):
            if not self.feed.from_source(src, sysid, kind):
                return self.rejected("target report from an unconfigured source")
            if kind == "AIS_VESSEL":
                return self._reject(self.feed.ais(msg, now))
            return self._reject(self.feed.radar(msg, src, now))
        if kind not in AUTOPILOT_KINDS or sysid is None:
            return []  # not ours, or nobody to compare with yet
        if src != (sysid, 1):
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
            self.start_time.system_time(msg, now)
        elif kind == "EKF_STATUS_REPORT":
            self.nav.ekf(msg, now)
        elif kind == "GPS_RAW_INT":
            self.nav.gps(msg, now)
        else:
            return self._state(kind, msg, now)
        return []

    def _heartbeat(self, msg: Any, src: tuple[int, int], now: float) -> list[Event]:
        if msg.type == mavlink.MAV_TYPE_GCS:
            if not self.gcs.heartbeat(src, (self.link.sysid, COMPONENT_ID), now):
                return []
            return notice(NOTICE, "ground station heartbeat back", self.link.sysid)
        if not self.link.is_autopilot_heartbeat(msg):
            return []
        if not self.link.accepts(src):
            return self.rejected("HEARTBEAT not from the autopilot")
        found = self.link.sysid is None
        events = self.link.heartbeat(msg, src, now)
        if found:
            events += self._preflight_events(self.preflight.start())
        return events

    def _state(self, kind: str, msg: Any, now: float) -> list[Event]:
        """GLOBAL_POSITION_INT or ATTITUDE; an autopilot reboot restarts its streams' clocks
        and the preflight."""
        boot_s = msg.time_boot_ms / 1000.0
        source = "position" if kind == "GLOBAL_POSITION_INT" else "attitude"
        if (r := self.decoder.future(source, boot_s, now)) is not None:
            return self.rejected(r.reason, f"rejected state: {r.text}")
        events: list[Event] = []
        if self.link.rebooted(boot_s):
            self.decoder.reset()
            self.nav.reset()
            self.feed.reset_clocks()
            events.append(Notice(WARNING, "autopilot rebooted: requesting streams again"))
            events += self._preflight_events(self.preflight.start())
        decode = self.decoder.position if kind == "GLOBAL_POSITION_INT" else self.decoder.attitude
        r = decode(msg, now)
        return events + ([] if r is None else self.rejected(r.reason, f"rejected state: {r.text}"))
