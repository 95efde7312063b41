"""The mission's `sitl:` section: how the built-in SITL autopilot behaves on the wire.

Realism switches (noise, delay, packet loss, thruster lag, model mismatch) are the shared
`RealismConfig`, nested under `sitl.realism`; everything is off by default. The other keys
are the SITL's own: report intervals of targets, default telemetry rate, seed and the
autopilot parameters it boots with.
"""

from __future__ import annotations

from dataclasses import dataclass

from usv_companion.realism import RealismConfig
from usv_companion.schema import spec


@dataclass(frozen=True)
class SitlConfig:
    """Settings of `usv-companion sitl` (ignored by `sim`)."""

    realism: RealismConfig = spec(
        RealismConfig(),
        doc="corruptions of what the SITL reports and how its plant responds (all off)",
    )
    stream_rate_hz: float = spec(
        1.0,
        doc="default rate of every streamed telemetry message but HEARTBEAT (ArduPilot "
        "Rover's SRx_* default); MAV_CMD_SET_MESSAGE_INTERVAL changes it per message",
        unit="Hz",
        ge=0,
        le=500,
    )
    ais_interval_s: float = spec(
        3.0, doc="interval of AIS_VESSEL reports of each target with an mmsi", unit="s", gt=0
    )
    radar_interval_s: float = spec(
        2.5,
        doc="interval of FOLLOW_TARGET radar tracks of each target with a track_id "
        "(one 24 rpm antenna sweep)",
        unit="s",
        gt=0,
    )
    rc_override_time_s: float = spec(
        3.0,
        doc="RC_OVERRIDE_TIME: an RC override expires this long after its last message; "
        "-1 never, 0 ignores overrides",
        unit="s",
        ge=-1,
        le=120,
    )
    gcs_sysid: int = spec(
        255,
        doc="SYSID_MYGCS: RC_CHANNELS_OVERRIDE is accepted only from this system id, "
        "as in ArduPilot",
        ge=1,
        le=255,
    )
    seed: int = spec(0, doc="seed of the noise and packet-loss generator (--seed overrides)", ge=0)
