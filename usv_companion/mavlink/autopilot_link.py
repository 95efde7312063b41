"""The companion's view of its autopilot: who it is, whether it is heard, what it streams.

Pure: fed the autopilot's heartbeats, acks and timestamps with the time, it keeps the
autopilot's system id (`link.autopilot_sysid` or the first autopilot heartbeat heard,
component 1), its arming and mode, the heartbeat watchdog, the reboot detector (time_boot_ms
stepping back) and the queue of requests (SET_MESSAGE_INTERVAL, and MAV_CMD_REQUEST_MESSAGE
for AUTOPILOT_VERSION when `LinkSettings.request_version`), each sent again until its
COMMAND_ACK arrives, and the autopilot's firmware version once AUTOPILOT_VERSION is heard.

Acks. The requests go from the autopilot's system id and our component (191,
MAV_COMP_ID_ONBOARD_COMPUTER), and ArduPilot addresses its COMMAND_ACK to the sender, so
an ack counts only when its target is (autopilot system, 191) or (0, 0) (autopilots that
leave the target empty): behind a router the service also hears the acks meant for the
ground station, and one of those must not stand in for a lost request of ours, which would
then never be sent again. The ack's command must be the command of the request in flight; a
SET_MESSAGE_INTERVAL ack carries no message id, so only one request is in flight at a time
and an ack completes that one.
(A late duplicate ack of a request sent twice can still complete the next one: not
distinguishable on the wire.) MAV_RESULT_IN_PROGRESS is not an answer yet; any result but
ACCEPTED is a WARNING notice naming the stream and the MAV_RESULT.

Streams. HEARTBEAT, GLOBAL_POSITION_INT and ATTITUDE, EKF_STATUS_REPORT and GPS_RAW_INT
(what the autopilot trusts of its navigation, `nav_trust`), SYSTEM_TIME when wanted, then
`LinkSettings.extra_streams` (e.g. `AIS_STREAM`: Rover's SRn_ADSB defaults to 0, so
AIS_VESSEL does not flow until asked for).

Version. With `LinkSettings.request_version` AUTOPILOT_VERSION is asked for once (again
after a reboot) before the extra streams; `autopilot_version(msg)` keeps its
flight_sw_version and `ais_velocity_unit_mps` is the unit its AIS_VESSEL.velocity is in
(0.1 knot before ArduPilot 4.7, cm/s from 4.7; None until the version is known).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from usv_companion.mavlink import nav_trust
from usv_companion.mavlink.decode import REBOOT_BACKSTEP_S
from usv_companion.mavlink.events import (
    COMPONENT_ID,
    CRITICAL,
    INFO,
    NOTICE,
    WARNING,
    Event,
    Notice,
    Send,
)
from usv_companion.mavlink.protocol import ais_velocity_unit_mps, firmware_version

#: Seconds between our heartbeats.
HEARTBEAT_PERIOD_S = 1.0
#: AIS_VESSEL at 10 Hz, as (message id, interval in µs) for `LinkSettings.extra_streams`.
#: ArduPilot sends at most one vessel per interval, the next one updated since its last send
#: (or unsent for 30 s), and nothing else (AP_AIS::send): a fast interval costs nothing while
#: nothing changes. Its `tslc` is whole seconds (truncated), so a report's age is known only
#: through how soon it is sent: at 1 Hz a fresh report was up to 1 s older than it said, and
#: a 1 m/s vessel up to 1 m further on than the service predicted (on the firmware, Case B).
AIS_STREAM: tuple[int, float] = (mavlink.MAVLINK_MSG_ID_AIS_VESSEL, 1e5)


def result_name(result: int) -> str:
    """The MAV_RESULT enum name of a result (the number if unknown)."""
    entry = mavlink.enums["MAV_RESULT"].get(result)
    return entry.name if entry is not None else str(result)


def message_name(msg_id: int) -> str:
    """A message id's name (the number if not in the dialect)."""
    m = mavlink.mavlink_map.get(msg_id)
    return m.msgname if m is not None else str(msg_id)


@dataclass(frozen=True)
class LinkSettings:
    """What the link asks of the autopilot and how long it waits (see `LinkConfig`)."""

    autopilot_sysid: int | None = None
    state_rate_hz: float = 50.0
    heartbeat_rate_hz: float = 10.0
    request_retry_s: float = 1.0
    heartbeat_timeout_s: float = 3.0
    wants_system_time: bool = False
    #: More streams to request after the service's own: (message id, interval µs) pairs.
    extra_streams: tuple[tuple[int, float], ...] = ()
    #: Ask for AUTOPILOT_VERSION (MAV_CMD_REQUEST_MESSAGE) after the service's own streams.
    request_version: bool = False


@dataclass
class _Request:
    """A command waiting for its COMMAND_ACK: SET_MESSAGE_INTERVAL of `msg_id` at
    `interval_us`, or MAV_CMD_REQUEST_MESSAGE of `msg_id`."""

    msg_id: int
    interval_us: float
    sent_at: float | None = None
    command: int = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL

    def message(self, target_system: int) -> Any:
        """The COMMAND_LONG of this request (REQUEST_MESSAGE's param2 is 0: `interval_us`)."""
        return mavlink.MAVLink_command_long_message(
            target_system, 1, self.command, 0,
            float(self.msg_id), float(self.interval_us), 0.0, 0.0, 0.0, 0.0, 0.0,
        )  # fmt: skip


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
        #: AUTOPILOT_VERSION.flight_sw_version, once heard.
        self.flight_sw_version: int | None = None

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
            _Request(mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT, nav_trust.INTERVAL_US),
            _Request(mavlink.MAVLINK_MSG_ID_GPS_RAW_INT, nav_trust.INTERVAL_US),
        ]
        if st.wants_system_time:
            self._requests.append(_Request(mavlink.MAVLINK_MSG_ID_SYSTEM_TIME, 1e6))
        if st.request_version:
            self._requests.append(_Request(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0.0,
                                           command=mavlink.MAV_CMD_REQUEST_MESSAGE))  # fmt: skip
        self._requests += [_Request(int(i), float(us)) for i, us in st.extra_streams]

    def pending(self) -> list[int]:
        """Message ids whose request (interval, or AUTOPILOT_VERSION) is not yet
        acknowledged, in order."""
        return [r.msg_id for r in self._requests]

    def autopilot_version(self, msg: Any) -> list[Event]:
        """Take an AUTOPILOT_VERSION of our autopilot; an INFO notice when the version is new."""
        version = int(msg.flight_sw_version)
        if version == self.flight_sw_version:
            return []
        self.flight_sw_version = version
        major, minor, patch, kind = firmware_version(version)
        kinds = {0: "dev", 64: "alpha", 128: "beta", 192: "rc", 255: "official"}
        label = kinds.get(kind, str(kind))
        return [Notice(INFO, f"autopilot firmware {major}.{minor}.{patch} ({label})")]

    @property
    def ais_velocity_unit_mps(self) -> float | None:
        """The unit (m/s) of this autopilot's AIS_VESSEL.velocity; None before its version."""
        if self.flight_sw_version is None:
            return None
        return ais_velocity_unit_mps(self.flight_sw_version)

    def addressed_to_us(self, msg: Any) -> bool:
        """Whether a COMMAND_ACK is addressed to the service: target (autopilot system, 191),
        or (0, 0) from an autopilot that leaves the target empty."""
        target = (getattr(msg, "target_system", 0), getattr(msg, "target_component", 0))
        return target == (0, 0) or (self.sysid is not None and target == (self.sysid, COMPONENT_ID))

    def ack(self, msg: Any) -> list[Event]:
        """Take a COMMAND_ACK from the autopilot: the answer to the request in flight when it
        is addressed to us and for that request's command (see the module docstring)."""
        if not self._requests:
            return []
        req = self._requests[0]
        if req.sent_at is None or msg.command != req.command or not self.addressed_to_us(msg):
            return []
        if msg.result == mavlink.MAV_RESULT_IN_PROGRESS:
            return []
        self._requests.pop(0)
        if msg.result != mavlink.MAV_RESULT_ACCEPTED:
            name, result = message_name(req.msg_id), result_name(msg.result)
            what = "stream" if req.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL else "request"
            return [Notice(WARNING, f"{what} {name} refused: {result}")]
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
        assert self.sysid is not None
        return [Send(req.message(self.sysid))]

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
