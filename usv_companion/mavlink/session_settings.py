"""What the session is built with and answers with: its settings as plain values, the
messages it takes, and its events (`mavlink.session`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from usv_companion.control.targets import Interest, PlannedTarget, TrackingRule
from usv_companion.mavlink.autopilot_link import LinkSettings
from usv_companion.mavlink.decode import NO_POSITION_YET, Limits
from usv_companion.mavlink.events import Event
from usv_companion.mavlink.params import REQUESTS, FieldParams, ParamsChanged
from usv_companion.mavlink.preflight import PreflightSettings
from usv_companion.mavlink.target_feed import AIS_UNIT_UNKNOWN

#: Rejections that are a wait at every start, not bad data: positions before the EKF has an
#: origin, AIS before the autopilot's version gives the unit of its speeds.
WAITS = frozenset((NO_POSITION_YET, AIS_UNIT_UNKNOWN))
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
