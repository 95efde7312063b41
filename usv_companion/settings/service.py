"""Mission sections of the companion service: link, engagement, failsafes, target tracking.

Each section is a typed dataclass loaded by `schema.load`; every key documents its unit and
default, and the README's config reference is generated from these declarations.
"""

from __future__ import annotations

import ipaddress
from dataclasses import dataclass
from datetime import datetime
from typing import Literal

from usv_companion.control.targets import AIS_DELAY_S, AIS_DELAY_SIGMA_S
from usv_companion.mavlink.protocol import ROVER_MODES, parse_endpoint
from usv_companion.mavlink.signing import SigningConfig
from usv_companion.schema import ConfigError, spec

#: The engagement mode of `rc_skid`: Rover applies throttle/steering overrides in MANUAL.
DEFAULT_MODE = "MANUAL"


@dataclass(frozen=True)
class LinkConfig:
    """The MAVLink link to the autopilot and what the service asks it to stream."""

    connect: str = spec(
        "udpin:0.0.0.0:14550",
        doc="pymavlink endpoint: `udpin:HOST:PORT`, `udpout:HOST:PORT`, `tcp:HOST:PORT`, "
        "or a serial device such as `/dev/serial0` (overridden by `run --connect`)",
    )
    baud: int = spec(115200, doc="serial baud rate (serial devices only)", unit="bit/s", gt=0)
    rc_sysid: int = spec(
        255,
        doc="system id RC_CHANNELS_OVERRIDE is sent from: ArduPilot takes overrides only from "
        "its ground station, SYSID_MYGCS (Rover 4.5) or MAV_GCS_SYSID..MAV_GCS_SYSID_HI (4.7), "
        "default 255 (the preflight checks it); every other message uses the vehicle's "
        "system id",
        ge=1,
        le=255,
    )
    state_rate_hz: float = spec(
        40.0,
        doc="rate requested for GLOBAL_POSITION_INT and ATTITUDE (SET_MESSAGE_INTERVAL); "
        "Rover serves at most 0.8 x its 50 Hz loop (4.7 denies a faster request)",
        unit="Hz",
        gt=0,
        le=400,
    )
    heartbeat_rate_hz: float = spec(
        10.0,
        doc="rate requested for the autopilot's HEARTBEAT, so that disarming and mode "
        "changes are seen within a fraction of a second",
        unit="Hz",
        gt=0,
        le=100,
    )
    telemetry_rate_hz: float = spec(
        4.0, doc="rate of the NAMED_VALUE_FLOAT telemetry", unit="Hz", ge=0, le=50
    )
    request_retry_s: float = spec(
        1.0,
        doc="an unacknowledged SET_MESSAGE_INTERVAL, or a preflight PARAM_REQUEST_READ left "
        "unanswered, is sent again after this time",
        unit="s",
        gt=0,
    )
    autopilot_sysid: int | None = spec(
        None,
        doc="system id of the autopilot (SYSID_THISMAV); unset: the first autopilot heartbeat "
        "heard (component 1) decides",
        ge=1,
        le=255,
    )
    gcs_sysids: list[int] = spec(
        [255],
        doc="system ids whose commands to the service (COMMAND_LONG to component 191) are "
        "obeyed (commands from any other system are counted and ignored), and whose "
        "MAV_TYPE_GCS heartbeats the ground-station watch follows (`failsafe.gcs_lost`)",
    )
    signing: SigningConfig = spec(SigningConfig(), doc="MAVLink 2 signing (off by default)")

    def check(self) -> None:
        try:
            parse_endpoint(self.connect)
        except ValueError as e:
            raise ConfigError("connect", str(e)) from None
        for i, sysid in enumerate(self.gcs_sysids):
            if not 1 <= sysid <= 255:
                raise ConfigError(f"gcs_sysids[{i}]", f"a system id is 1..255, got {sysid}")


@dataclass(frozen=True)
class EngagementConfig:
    """When the service drives: armed and in `mode`; the trajectory clock starts then."""

    mode: str | None = spec(
        None,
        doc="autopilot mode in which the service drives (Rover mode name); default "
        "MANUAL (ArduPilot applies throttle/steering overrides only in MANUAL)",
    )
    rate_hz: float | None = spec(
        None, doc="control rate (default: `sim.rate_hz`)", unit="Hz", gt=0, le=400
    )
    release_repeats: int = spec(
        3,
        doc="on disengaging, the release (or neutral, for `actuator`) message is sent this "
        "many control periods in a row",
        ge=1,
        le=50,
    )
    start_utc: str | None = spec(
        None,
        doc="start the trajectory clock at this UTC time (ISO 8601, e.g. "
        "`2026-12-15T10:00:00Z`, from the autopilot's SYSTEM_TIME) instead of at engagement; "
        "the service does not engage before it",
    )

    def check(self) -> None:
        if self.mode is not None and self.mode not in ROVER_MODES:
            known = ", ".join(sorted(ROVER_MODES))
            raise ConfigError("mode", f"unknown Rover mode {self.mode!r} (known: {known})")
        if self.start_utc is not None:
            self.start_epoch_s()

    def start_epoch_s(self) -> float | None:
        """`start_utc` as seconds since 1970-01-01 UTC (None if not set)."""
        if self.start_utc is None:
            return None
        try:
            when = datetime.fromisoformat(self.start_utc.replace("Z", "+00:00"))
        except ValueError:
            raise ConfigError("start_utc", f"not an ISO 8601 time: {self.start_utc!r}") from None
        if when.tzinfo is None:
            raise ConfigError("start_utc", "give the time zone, e.g. a trailing Z for UTC")
        return when.timestamp()


@dataclass(frozen=True)
class FailsafeConfig:
    """Watchdogs and plausibility limits; every transition is one STATUSTEXT and one log line."""

    state_timeout_s: float = spec(
        0.5, doc="vehicle state older than this -> neutral output and a warning", unit="s", gt=0
    )
    heartbeat_timeout_s: float = spec(
        3.0, doc="no autopilot HEARTBEAT for this long -> link lost, stop commanding", unit="s",
        gt=0,
    )  # fmt: skip
    target_lost: Literal["neutral", "release", "continue"] = spec(
        "neutral",
        doc="a target of interest older than its `max_age_s`: `neutral` (neutral thrust until "
        "the pilot takes over), `release` (stop commanding, hand back to the autopilot), "
        "`continue` (keep its prediction, with the radius growing with age)",
    )
    gcs_timeout_s: float = spec(
        5.0,
        doc="no ground-station HEARTBEAT (MAV_TYPE_GCS from `link.gcs_sysids`) for this long, "
        "once one has been heard, while driving -> `gcs_lost`; as Rover's FS_GCS_TIMEOUT, "
        "whose own failsafe the service's overrides mask",
        unit="s",
        gt=0,
    )
    gcs_lost: Literal["neutral", "release", "continue"] = spec(
        "neutral",
        doc="the ground station's heartbeat lost: `neutral` (neutral thrust until the pilot "
        "takes over), `release` (hand back to the autopilot), `continue` (a warning only); "
        "not `continue`: no engaging while it is lost",
    )
    plausible_speed_mps: float = spec(
        15.0,
        doc="plausibility limit: vehicle or target speeds above this are rejected as bad data",
        unit="m/s",
        gt=0,
    )
    plausible_yaw_rate_dps: float = spec(
        180.0, doc="plausibility limit: yaw rates above this are rejected", unit="deg/s", gt=0
    )
    jump_margin_m: float = spec(
        5.0,
        doc="a position further than plausible_speed_mps * dt + this from the last one is rejected",
        unit="m",
        gt=0,
    )


@dataclass(frozen=True)
class TrackingConfig:
    """How reports become targets: uncertainty growth and the traffic to keep clear of."""

    speed_sigma_mps: float = spec(
        0.05,
        doc="1-sigma error of a target's reported velocity: sigma(age) = "
        "sqrt(sigma_0^2 + (speed_sigma_mps * age)^2)",
        unit="m/s",
        ge=0,
    )
    unknown_speed_sigma_mps: float = spec(
        1.0,
        doc="in place of speed_sigma_mps for an AIS report whose speed is not flagged valid "
        "(its position is used, its velocity taken as zero)",
        unit="m/s",
        ge=0,
    )
    ais_delay_s: float = spec(
        AIS_DELAY_S,
        doc="mean delay of an AIS report beyond the age its tslc tells (whole seconds from "
        "the autopilot's decode; Rover decodes at 5 Hz): reports are predicted this much older",
        unit="s",
        ge=0,
        le=5,
    )
    ais_delay_sigma_s: float = spec(
        AIS_DELAY_SIGMA_S,
        doc="1-sigma spread of that delay: a target moving at v gets v * this more position "
        "sigma",
        unit="s",
        ge=0,
        le=5,
    )
    r_avoid_m: float | None = spec(
        None,
        doc="keep this distance from every AIS vessel that is not a target of interest "
        "(unset: ignore other vessels)",
        unit="m",
        gt=0,
    )
    other_max_age_s: float = spec(
        60.0, doc="other AIS vessels not heard from for this long are forgotten", unit="s", gt=0
    )
    other_accuracy_m: float = spec(
        10.0, doc="1-sigma position accuracy assumed for other AIS vessels", unit="m", ge=0
    )
    sources: list[tuple[int, int]] = spec(
        [],
        doc="[system, component] pairs AIS_VESSEL and FOLLOW_TARGET reports are taken from "
        "(component 0: any); empty: any component of the autopilot's system",
    )

    def check(self) -> None:
        for i, (system, component) in enumerate(self.sources):
            if not 1 <= system <= 255 or not 0 <= component <= 255:
                raise ConfigError(
                    f"sources[{i}]",
                    f"expected [system 1..255, component 0..255], got [{system}, {component}]",
                )


@dataclass(frozen=True)
class LogsConfig:
    """Bounded run logs on the companion's SD card: run folders kept, free space, file sizes."""

    keep_runs: int = spec(
        50,
        doc="at start, `run` keeps at most this many run folders under its runs root "
        "(`run --runs`, default `runs/`), the new one included, deleting the oldest",
        ge=1,
    )
    min_free_mb: float = spec(
        2048.0,
        doc="at start, `run` deletes the oldest run folders under its runs root (never the new "
        "one) until this much space is free on that filesystem (0: no limit)",
        unit="MB",
        ge=0,
    )
    service_log_mb: float = spec(
        10.0,
        doc="`service.log` is rotated at this size (to `service.log.1` ... "
        "`service.log.<service_log_backups>`, the oldest dropped)",
        unit="MB",
        gt=0,
    )
    service_log_backups: int = spec(3, doc="rotated copies of `service.log` kept", ge=1, le=100)
    tlog_max_mb: float = spec(
        512.0,
        doc="`mavlink.tlog` stops growing at this size: later packets of the run are not "
        "logged (one warning in `service.log`); the start of the run is kept",
        unit="MB",
        gt=0,
    )
    csv_max_mb: float = spec(
        512.0,
        doc="`controller.csv` stops growing at this size, as `tlog_max_mb`",
        unit="MB",
        gt=0,
    )


@dataclass(frozen=True)
class LiveConfig:
    """The live page (`usv_companion.live`): a map and strip charts in the browser."""

    enabled: bool = spec(False, doc="`run` serves the live page (`demo` always does)")
    address: str = spec(
        "127.0.0.1",
        doc="IP address the page is served on; `0.0.0.0` to reach it from the network (and "
        "for BlueOS, whose helper lists only servers on 0.0.0.0)",
    )
    port: int = spec(8470, doc="TCP port of the page (0: any free port)", ge=0, le=65535)
    rate_hz: float = spec(10.0, doc="updates pushed to the page", unit="Hz", ge=4, le=50)
    history_s: float = spec(
        120.0, doc="the page's charts and trail keep this much of the run", unit="s", gt=0,
        le=3600,
    )  # fmt: skip
    token: str | None = spec(
        None,
        doc="operator token: who gives it may pause and continue from the page (as "
        "MAV_CMD_DO_PAUSE_CONTINUE); unset (and no `token_file`): the page is read-only",
    )
    token_file: str | None = spec(
        None, doc="file holding the operator token (first line), instead of `token`"
    )

    def check(self) -> None:
        try:
            ipaddress.ip_address(self.address)
        except ValueError:
            raise ConfigError("address", f"not an IP address: {self.address!r}") from None
        if self.token is not None and self.token_file is not None:
            raise ConfigError("token_file", "give either token or token_file, not both")
        if self.token is not None and len(self.token.strip()) < 8:
            raise ConfigError("token", "an operator token has at least 8 characters")
