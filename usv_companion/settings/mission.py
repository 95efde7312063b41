"""Mission files: YAML -> typed, validated dataclasses, and the objects they describe.

Every key is declared once here (or in the section class it loads into) with its unit,
default and range; `usv-companion check --reference` prints the table the README carries.
Errors name the file, the key path and the reason on one line.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from usv_companion.control.gains import Gains
from usv_companion.control.robust import SafetyConfig
from usv_companion.control.targets import default_max_age_s
from usv_companion.control.trajectory import (
    Line,
    LineTrajectory,
    PathBuilder,
    PathTrajectory,
    Trajectory,
    inspection_path,
    waypoint_path,
)
from usv_companion.mavlink.output import OutputConfig
from usv_companion.model import VesselParams, VesselState
from usv_companion.schema import ConfigError, SetupError, dump, load, read_yaml, spec
from usv_companion.settings.service import (
    EngagementConfig,
    FailsafeConfig,
    LinkConfig,
    LiveConfig,
    LogsConfig,
    TrackingConfig,
)
from usv_companion.settings.sitl import SitlConfig
from usv_companion.simulation.offline import substeps
from usv_companion.simulation.realism import RealismConfig
from usv_companion.simulation.reports import TargetReports

Pair = tuple[float, float]


class MissionError(SetupError):
    """A mission file that cannot be used; the message is one line for the user."""


@dataclass(frozen=True)
class Origin:
    """Geodetic origin of the mission's local NED frame."""

    lat_deg: float = spec(doc="latitude of the NED origin", unit="deg", ge=-90, le=90)
    lon_deg: float = spec(doc="longitude of the NED origin", unit="deg", ge=-180, le=180)


@dataclass(frozen=True)
class SegmentConfig:
    """One piece of a `segments` trajectory: a straight line or a circular arc."""

    kind: Literal["line", "arc"] = spec(doc="`line` or `arc`")
    length_m: float | None = spec(None, doc="length of a line", unit="m", gt=0)
    radius_m: float | None = spec(None, doc="radius of an arc", unit="m", gt=0)
    turn_deg: float | None = spec(
        None, doc="turn of an arc, positive to starboard (clockwise)", unit="deg"
    )

    def check(self) -> None:
        if self.kind == "line" and self.length_m is None:
            raise ConfigError("length_m", "a line needs length_m")
        if self.kind == "arc" and (self.radius_m is None or self.turn_deg is None):
            raise ConfigError("", "an arc needs radius_m and turn_deg")
        if self.kind == "arc" and self.turn_deg == 0:
            raise ConfigError("turn_deg", "an arc must turn (turn_deg is 0)")


_TRAJECTORY_KEYS = {
    "line": {"start_m", "velocity_mps"},
    "waypoints": {"waypoints_m", "turn_radius_m", "speed_mps"},
    "inspection": {"arc_radius_m", "offset_m", "speed_mps"},
    "segments": {"start_m", "heading_deg", "segments", "speed_mps"},
}


@dataclass(frozen=True)
class TrajectoryConfig:
    """The desired trajectory x_d(t); which keys apply depends on `type`."""

    type: Literal["line", "waypoints", "inspection", "segments"] = spec(
        doc="`line` (eq. 58), `waypoints` (legs joined by arcs), `inspection` (Table I), "
        "`segments` (lines and arcs)"
    )
    start_m: Pair | None = spec(
        None, doc="line/segments: position at t = 0 [north, east]", unit="m"
    )
    velocity_mps: Pair | None = spec(None, doc="line: constant velocity [north, east]", unit="m/s")
    waypoints_m: list[Pair] | None = spec(None, doc="waypoints: [north, east] points", unit="m")
    turn_radius_m: float = spec(5.0, doc="waypoints: radius of the corner arcs", unit="m", ge=0)
    speed_mps: float = spec(
        math.sqrt(2.0), doc="waypoints/inspection/segments: speed along the path", unit="m/s", gt=0
    )
    arc_radius_m: float = spec(5.0, doc="inspection: radius r_t of the four arcs", unit="m", gt=0)
    offset_m: float = spec(0.5, doc="inspection: distance of the lines from the origin", unit="m")
    heading_deg: float = spec(0.0, doc="segments: heading at the start", unit="deg")
    segments: list[SegmentConfig] | None = spec(None, doc="segments: the pieces, in order")

    def check(self) -> None:
        given = {k for k in _TRAJECTORY_KEYS_ALL if getattr(self, k) != _DEFAULTS[k]}
        extra = given - _TRAJECTORY_KEYS[self.type]
        if extra:
            raise ConfigError(sorted(extra)[0], f"not used by trajectory type {self.type!r}")
        if self.type == "line":
            for key in ("start_m", "velocity_mps"):
                if getattr(self, key) is None:
                    raise ConfigError(key, "a line trajectory needs this key")
        if self.type == "waypoints":
            if not self.waypoints_m or len(self.waypoints_m) < 2:
                raise ConfigError("waypoints_m", "needs at least two waypoints")
            try:
                waypoint_path(self.waypoints_m, self.turn_radius_m, self.speed_mps)
            except ValueError as e:
                raise ConfigError("waypoints_m", str(e)) from None
        if self.type == "segments":
            if self.start_m is None:
                raise ConfigError("start_m", "a segments trajectory needs this key")
            if not self.segments:
                raise ConfigError("segments", "needs at least one segment")

    def build(self) -> Trajectory:
        """The trajectory object this section describes."""
        if self.type == "line":
            assert self.start_m is not None and self.velocity_mps is not None
            return LineTrajectory(*self.start_m, *self.velocity_mps)
        if self.type == "waypoints":
            assert self.waypoints_m is not None
            return waypoint_path(self.waypoints_m, self.turn_radius_m, self.speed_mps)
        if self.type == "inspection":
            return inspection_path(self.arc_radius_m, self.offset_m, self.speed_mps)
        assert self.start_m is not None and self.segments is not None
        b = PathBuilder(*self.start_m, math.radians(self.heading_deg))
        for seg in self.segments:
            if seg.kind == "line":
                assert seg.length_m is not None
                b.line(seg.length_m)
            else:
                assert seg.radius_m is not None and seg.turn_deg is not None
                b.arc(seg.radius_m, math.radians(seg.turn_deg))
        return b.build(self.speed_mps)


_TRAJECTORY_KEYS_ALL = set().union(*_TRAJECTORY_KEYS.values())
_DEFAULTS = {f.name: f.default for f in TrajectoryConfig.__dataclass_fields__.values()}


@dataclass(frozen=True)
class TargetConfig:
    """A target to keep r_min from: stationary, at constant velocity, or along a polyline."""

    name: str = spec(doc="label used in logs and plots")
    r_min_m: float = spec(doc="stand-off radius: the boat never comes closer", unit="m", gt=0)
    position_m: Pair = spec(doc="position at t = 0 [north, east]", unit="m")
    velocity_mps: Pair = spec((0.0, 0.0), doc="constant velocity [north, east]", unit="m/s")
    waypoints_m: list[Pair] | None = spec(
        None,
        doc="polyline after position_m, travelled at speed_mps (instead of velocity)",
        unit="m",
    )
    speed_mps: float = spec(1.0, doc="speed along waypoints_m", unit="m/s", gt=0)
    position_accuracy_m: float = spec(
        0.0, doc="1-sigma accuracy of the target's reported position", unit="m", ge=0
    )
    mmsi: int | None = spec(None, doc="AIS MMSI the target is reported under", ge=0, le=999999999)
    ais_class: Literal["A", "B"] = spec(
        "A",
        doc="SITL on the firmware: the AIS class the vessel transmits as (A: types 1 and 5; "
        "B: type 18, which ArduPilot's AP_AIS does not decode)",
    )
    track_id: int | None = spec(None, doc="radar track id the target is reported under", ge=0)
    max_age_s: float | None = spec(
        None,
        doc="service: a report older than this is lost (failsafe.target_lost); unset: 200 s "
        "for an `mmsi` target (a moored or anchored Class A vessel reports every 3 min, "
        "ArduPilot re-sends an unchanged vessel every 30 s), 10 s for a radar `track_id`",
        unit="s",
        gt=0,
    )

    def check(self) -> None:
        if self.waypoints_m is not None and self.velocity_mps != (0.0, 0.0):
            raise ConfigError("waypoints_m", "give either velocity_mps or waypoints_m, not both")

    @property
    def resolved_max_age_s(self) -> float:
        """`max_age_s`, or the default of the target's source when unset: AIS (`mmsi`, which
        wins when both are given, as in `assemble.interests`) 200 s, radar 10 s; a planned
        target (neither) gets the radar value, unused."""
        if self.max_age_s is not None:
            return self.max_age_s
        return default_max_age_s("ais" if self.mmsi is not None else "radar")

    def motion(self) -> Trajectory:
        """The target's path in NED as a trajectory."""
        if not self.waypoints_m:
            return LineTrajectory(*self.position_m, *self.velocity_mps)
        pts = [self.position_m, *self.waypoints_m]
        lines = tuple(Line(*a, *b) for a, b in itertools.pairwise(pts) if a != b)
        return PathTrajectory(lines, self.speed_mps)


@dataclass(frozen=True)
class InitialState:
    """Start state; a key left out is taken from the trajectory at t = 0."""

    x_m: float | None = spec(None, doc="north position (default x_d(0))", unit="m")
    y_m: float | None = spec(None, doc="east position (default y_d(0))", unit="m")
    heading_deg: float | None = spec(
        None, doc="heading from north, clockwise (default: direction of xdot_d(0))", unit="deg"
    )
    u_mps: float | None = spec(None, doc="surge speed (default ||xdot_d(0)||)", unit="m/s")
    v_mps: float = spec(0.0, doc="sway speed", unit="m/s")
    r_dps: float = spec(0.0, doc="yaw rate", unit="deg/s")

    def resolve(self, trajectory: Trajectory) -> VesselState:
        d = trajectory.sample(0.0)
        heading = math.atan2(d.vy, d.vx)
        return VesselState(
            d.x if self.x_m is None else self.x_m,
            d.y if self.y_m is None else self.y_m,
            heading if self.heading_deg is None else math.radians(self.heading_deg),
            math.hypot(d.vx, d.vy) if self.u_mps is None else self.u_mps,
            self.v_mps,
            math.radians(self.r_dps),
        )


@dataclass(frozen=True)
class SimConfig:
    """The offline simulation: duration and rates."""

    duration_s: float = spec(50.0, doc="simulated time", unit="s", gt=0, le=86400)
    rate_hz: float = spec(50.0, doc="controller rate", unit="Hz", gt=0, le=1000)
    physics_hz: float = spec(1000.0, doc="plant integration rate (RK4)", unit="Hz", gt=0, le=10000)
    realism: RealismConfig = spec(
        RealismConfig(), doc="corruptions between plant and controller (all off)"
    )
    seed: int = spec(0, doc="seed of the noise and packet-loss generator", ge=0)
    target_reports: TargetReports = spec(
        TargetReports(), doc="how the targets are reported: every step, exact (the default), "
        "or in AIS-like slots, late and quantised (`simulation/reports.py`)",
    )  # fmt: skip

    def check(self) -> None:
        tr = self.target_reports
        if not tr.slotted and (tr.untold_delay_s or tr.speed_step_mps):
            raise ConfigError(
                "target_reports", "untold_delay_s and speed_step_mps need interval_s > 0"
            )
        if self.rate_hz > self.physics_hz:
            raise ConfigError("rate_hz", f"controller rate {self.rate_hz:g} Hz is above physics_hz")
        try:
            substeps(self.physics_hz, self.rate_hz)
        except ValueError as e:
            raise ConfigError("rate_hz", str(e)) from None


@dataclass(frozen=True)
class Mission:
    """A whole mission file."""

    name: str = spec(doc="mission name, used in output folders and the JSON summary")
    origin: Origin = spec(doc="geodetic origin of the local NED frame")
    trajectory: TrajectoryConfig = spec(doc="desired trajectory")
    description: str = spec("", doc="free text")
    vehicle: VesselParams = spec(VesselParams(), doc="vessel model (WAM-V 16 defaults)")
    gains: Gains = spec(Gains(), doc="controller gains (Table II defaults)")
    safety: SafetyConfig = spec(SafetyConfig(), doc="safety law")
    controller: Literal["rcbf", "mpc_cbf"] = spec(
        "rcbf",
        doc="`rcbf`: the relaxed-CBF / DSC controller; `mpc_cbf`: the MPC-CBF baseline of "
        "Sec. VI (needs the `mpc` extra; `safety` does not apply to it)",
    )
    targets: list[TargetConfig] = spec([], doc="targets to keep clear of")
    initial_state: InitialState = spec(InitialState(), doc="start state of the vessel")
    sim: SimConfig = spec(SimConfig(), doc="offline simulation settings")
    output: OutputConfig = spec(OutputConfig(), doc="thrust setpoints to the autopilot")
    sitl: SitlConfig = spec(SitlConfig(), doc="built-in SITL: telemetry, targets, realism")
    link: LinkConfig = spec(LinkConfig(), doc="service: MAVLink link and requested streams")
    engagement: EngagementConfig = spec(
        EngagementConfig(), doc="service: when it drives and at what rate"
    )
    failsafe: FailsafeConfig = spec(FailsafeConfig(), doc="service: watchdogs and value checks")
    tracking: TrackingConfig = spec(
        TrackingConfig(), doc="service: target reports, uncertainty, other traffic"
    )
    logs: LogsConfig = spec(
        LogsConfig(), doc="service: run folders kept, free space left, log file sizes"
    )
    live: LiveConfig = spec(
        LiveConfig(), doc="service: the live page (map, charts) served to a browser"
    )

    def check(self) -> None:
        names = [t.name for t in self.targets]
        for i, n in enumerate(names):
            if n in names[:i]:
                raise ConfigError(f"targets[{i}].name", f"name {n!r} is used twice")
        start = self.initial_state.resolve(self.trajectory.build())
        for i, tg in enumerate(self.targets):
            p = tg.motion().sample(0.0)
            d = math.hypot(start.x - p.x, start.y - p.y)
            if d <= tg.r_min_m:
                raise ConfigError(
                    f"targets[{i}].r_min_m",
                    f"{tg.r_min_m:g} m covers the vessel's start, {d:.1f} m from {tg.name!r}: "
                    "the boat must start outside every stand-off circle",
                )

    def with_sim(self, sim: SimConfig) -> Mission:
        """The mission with other simulation settings (checked like the file's: ranges too)."""
        try:
            checked = load(SimConfig, dump(sim), "sim")
        except ConfigError as e:
            raise MissionError(str(e)) from None
        return dataclasses.replace(self, sim=checked)

    def with_safety_mode(self, mode: str | None) -> Mission:
        """The mission with `safety.mode` overridden (a --safety flag); None keeps it."""
        if mode is None:
            return self
        return dataclasses.replace(self, safety=dataclasses.replace(self.safety, mode=mode))



def parse_mission(data: object, source: str = "<mission>") -> Mission:
    """Validate parsed YAML; raises MissionError("source: key.path: reason")."""
    try:
        return load(Mission, data)
    except ConfigError as e:
        raise MissionError(f"{source}: {e}") from None


def load_mission(path: str | Path) -> Mission:
    """Read and validate a mission file."""
    try:
        data = read_yaml(path)
    except SetupError as e:
        raise MissionError(str(e)) from None
    return parse_mission(data, str(Path(path)))
