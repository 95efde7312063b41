"""The companion's view of its autopilot: who it is, whether it is heard, what it streams.

Pure: fed the autopilot's heartbeats, acks and timestamps with the time, it keeps the
autopilot's system id (`link.autopilot_sysid` or the first autopilot heartbeat heard,
component 1), its arming and mode, the heartbeat watchdog, the reboot detector (time_boot_ms
stepping back) and the queue of SET_MESSAGE_INTERVAL requests, each sent again until its
COMMAND_ACK arrives.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from usv_companion.mavlink.decode import REBOOT_BACKSTEP_S
from usv_companion.mavlink.events import CRITICAL, INFO, NOTICE, WARNING, Event, Notice, Send

#: Seconds between our heartbeats.
HEARTBEAT_PERIOD_S = 1.0


@dataclass(frozen=True)
class LinkSettings:
    """What the link asks of the autopilot and how long it waits (see `LinkConfig`)."""

    autopilot_sysid: int | None = None
    state_rate_hz: float = 50.0
    heartbeat_rate_hz: float = 10.0
    request_retry_s: float = 1.0
    heartbeat_timeout_s: float = 3.0
    wants_system_time: bool = False


@dataclass
class _Request:
    """A SET_MESSAGE_INTERVAL waiting for its COMMAND_ACK."""

    msg_id: int
    interval_us: float
    sent_at: float | None = None


class AutopilotLink:
    """Identity, heartbeat watchdog and stream requests of one autopilot."""

    def __init__(self, settings: LinkSettings) -> None:
        self.settings = settings
        self.sysid: int | None = None
        self.t_heartbeat = -math.inf
        self.armed = False
        self.custom_mode = -1
        self.boot_s = -math.inf
        self.link_ok = False
        self._requests: list[_Request] = []
        self._next_heartbeat = -math.inf

    def is_autopilot_heartbeat(self, msg: Any) -> bool:
        """Whether a HEARTBEAT comes from an autopilot at all (not a GCS or a companion)."""
        return msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID and msg.type not in (
            mavlink.MAV_TYPE_GCS,
            mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
        )

    def accepts(self, src: tuple[int, int]) -> bool:
        """Whether an autopilot heartbeat from `src` is from our autopilot."""
        expected = self.sysid or self.settings.autopilot_sysid
        return src[1] == 1 and (expected is None or src[0] == expected)

    def heartbeat(self, msg: Any, src: tuple[int, int], now: float) -> list[Event]:
        """Take one heartbeat of our autopilot (`accepts(src)` is true)."""
        events: list[Event] = []
        if self.sysid is None:
            self.sysid = src[0]
            events.append(Notice(INFO, f"autopilot found: system {self.sysid}"))
            self.queue_requests()
        if not self.link_ok and self.t_heartbeat > -math.inf:
            events.append(Notice(NOTICE, "autopilot heartbeat back"))
            self.queue_requests()
        self.link_ok = True
        self.t_heartbeat = now
        self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        self.custom_mode = msg.custom_mode
        return events

    def rebooted(self, boot_s: float) -> bool:
        """Take a time_boot_ms (s); True if it stepped back: the autopilot rebooted."""
        if boot_s < self.boot_s - REBOOT_BACKSTEP_S:
            self.boot_s = boot_s
            self.queue_requests()
            return True
        self.boot_s = max(self.boot_s, boot_s)
        return False

    def queue_requests(self) -> None:
        """(Re)start asking for the streams the service uses."""
        st = self.settings
        state_us = 1e6 / st.state_rate_hz
        self._requests = [
            _Request(mavlink.MAVLINK_MSG_ID_HEARTBEAT, 1e6 / st.heartbeat_rate_hz),
            _Request(mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, state_us),
            _Request(mavlink.MAVLINK_MSG_ID_ATTITUDE, state_us),
        ]
        if st.wants_system_time:
            self._requests.append(_Request(mavlink.MAVLINK_MSG_ID_SYSTEM_TIME, 1e6))

    def pending(self) -> list[int]:
        """Message ids whose interval request is not yet acknowledged, in order."""
        return [r.msg_id for r in self._requests]

    def ack(self, msg: Any) -> list[Event]:
        """Take a COMMAND_ACK from the autopilot: the answer to the request in flight."""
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

    def watch(self, now: float) -> list[Event]:
        """The heartbeat watchdog: one CRITICAL notice when the autopilot falls silent."""
        if self.link_ok and now - self.t_heartbeat > self.settings.heartbeat_timeout_s:
            self.link_ok = False
            return [Notice(CRITICAL, "autopilot heartbeat lost")]
        return []

    def send_requests(self, now: float) -> list[Event]:
        """The request in flight, when it is due (first time or after the retry time)."""
        if not self._requests or not self.link_ok:
            return []
        req = self._requests[0]
        if req.sent_at is not None and now - req.sent_at < self.settings.request_retry_s:
            return []
        req.sent_at = now
        return [
            Send(
                mavlink.MAVLink_command_long_message(
                    self.sysid, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                    float(req.msg_id), float(req.interval_us), 0.0, 0.0, 0.0, 0.0, 0.0,
                )
            )
        ]  # fmt: skip

    def own_heartbeat(self, now: float, engaged: bool) -> list[Event]:
        """Our HEARTBEAT once a second (ACTIVE while driving, STANDBY otherwise)."""
        if now < self._next_heartbeat:
            return []
        self._next_heartbeat = now + HEARTBEAT_PERIOD_S
        status = mavlink.MAV_STATE_ACTIVE if engaged else mavlink.MAV_STATE_STANDBY
        return [
            Send(
                mavlink.MAVLink_heartbeat_message(
                    mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                    status, 3,
                )
            )
        ]  # fmt: skip
