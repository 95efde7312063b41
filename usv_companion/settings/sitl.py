"""The mission's `sitl:` section: how the built-in SITL autopilot behaves on the wire.

Realism switches (noise, delay, packet loss, thruster lag, model mismatch) are the shared
`RealismConfig`, nested under `sitl.realism`; everything is off by default. The other keys
are the SITL's own: report intervals of targets, default telemetry rate, seed and the
autopilot parameters it boots with.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from usv_companion.mavlink.signing import SigningConfig
from usv_companion.schema import spec
from usv_companion.simulation.realism import RealismConfig


@dataclass(frozen=True)
class FaultConfig:
    """Faults the SITL injects to test the service (all off). Times are simulated seconds."""

    loss_at_s: float | None = spec(
        None, doc="start of a burst in which every packet, in and out, is lost", unit="s", ge=0
    )
    loss_s: float = spec(1.5, doc="length of the loss burst", unit="s", gt=0)
    duplicate: float = spec(0.0, doc="fraction of sent datagrams sent twice", ge=0, le=1)
    reorder: float = spec(
        0.0, doc="fraction of sent datagrams held back and sent after the next one", ge=0, le=1
    )
    delay_s: float = spec(
        0.0, doc="every sent datagram leaves this much later", unit="s", ge=0, le=5
    )
    ais_jump_at_s: float | None = spec(
        None, doc="from this time AIS_VESSEL positions are off by ais_jump_m north", unit="s", ge=0
    )
    ais_jump_m: float = spec(100.0, doc="size of the AIS position jump", unit="m")
    ais_jump_s: float = spec(6.0, doc="how long the AIS positions are off", unit="s", gt=0)
    gps_glitch_at_s: float | None = spec(
        None, doc="from this time the reported own position is off by gps_glitch_m north",
        unit="s", ge=0,
    )  # fmt: skip
    gps_glitch_m: float = spec(50.0, doc="size of the GPS glitch", unit="m")
    gps_glitch_s: float = spec(3.0, doc="how long the GPS glitch lasts", unit="s", gt=0)
    reboot_at_s: float | None = spec(
        None,
        doc="the autopilot reboots at this time: silent for reboot_s, then disarmed in MANUAL "
        "with time_boot_ms from 0 (the boat drifts on)",
        unit="s",
        ge=0,
    )
    reboot_s: float = spec(1.0, doc="how long the rebooting autopilot is silent", unit="s", gt=0)


@dataclass(frozen=True)
class SitlConfig:
    """Settings of `usv-companion sitl` (ignored by `sim`)."""

    realism: RealismConfig = spec(
        RealismConfig(),
        doc="corruptions of what the SITL reports and how its plant responds (all off)",
    )
    firmware: Literal["4.5", "4.7"] = spec(
        "4.5",
        doc="the ArduPilot Rover release imitated: parameter names (4.7 renames SYSID_MYGCS "
        "to MAV_GCS_SYSID, SR0_ to MAV1_), SET_MESSAGE_INTERVAL's rules, AIS_VESSEL's units",
    )
    params: dict[str, float] = spec(
        {},
        doc="autopilot parameters set at boot, after Rover's defaults and any `sitl --params` "
        "file (a factory-fresh boat when empty)",
    )
    ekf_startup_s: float = spec(
        2.0,
        doc="after each boot, GLOBAL_POSITION_INT reports lat = lon = 0 and EKF_STATUS_REPORT "
        "no absolute position this long, as Rover does until its EKF has an origin and uses GPS",
        unit="s",
        ge=0,
        le=600,
    )
    ais_interval_s: float = spec(
        3.0,
        doc="interval of the AIS position reports each target with an mmsi transmits (what "
        "the autopilot's AIS receiver hears; it sends AIS_VESSEL only when asked)",
        unit="s",
        gt=0,
    )
    radar_interval_s: float = spec(
        2.5,
        doc="interval of FOLLOW_TARGET radar tracks of each target with a track_id "
        "(one 24 rpm antenna sweep), sent by a radar driver: the autopilot's system, "
        "component MAV_COMP_ID_PERIPHERAL (158)",
        unit="s",
        gt=0,
    )
    seed: int = spec(0, doc="seed of the noise and packet-loss generator (--seed overrides)", ge=0)
    faults: FaultConfig = spec(FaultConfig(), doc="injected faults (all off)")
    signing: SigningConfig = spec(
        SigningConfig(), doc="MAVLink 2 signing of the SITL, as ArduPilot's (off by default)"
    )
