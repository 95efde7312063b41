"""The one place that turns a mission into the parts that run it.

A `Mission` is configuration; the simulator, the service's session, the SITL, the demo,
the soak and the fuzzer take parts: the trajectory, the targets with their motions, the
start state, the control and physics rates, the controller, the output encoder and the
session's settings, with the table of the service's own MAVLink parameters
(`field_params`). Each is built here, once per run, and nowhere else.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TypeVar

from usv_companion.control.controller import Controller
from usv_companion.control.mpc import MpcCbfController
from usv_companion.control.robust import SafetyConfig
from usv_companion.control.targets import Interest, PlannedTarget, TrackingRule
from usv_companion.control.trajectory import Trajectory
from usv_companion.mavlink import params as field
from usv_companion.mavlink.autopilot_link import AIS_STREAM, LinkSettings
from usv_companion.mavlink.decode import Limits
from usv_companion.mavlink.output import OutputEncoder
from usv_companion.mavlink.preflight import PreflightSettings
from usv_companion.mavlink.session import Session
from usv_companion.mavlink.session_settings import SessionSettings
from usv_companion.model import VesselState
from usv_companion.settings.mission import Mission, MissionError, TargetConfig
from usv_companion.settings.service import DEFAULT_MODE, FailsafeConfig, LinkConfig
from usv_companion.simulation.offline import SimResult, simulate, substeps

#: A kind of session (`session`'s `kind`).
S = TypeVar("S", bound=Session)


@dataclass(frozen=True)
class Rates:
    """The control rate (Hz) and the physics rate (Hz), a whole multiple of it."""

    control_hz: float
    physics_hz: float

    @property
    def period_s(self) -> float:
        """The control period h."""
        return 1.0 / self.control_hz

    @property
    def substeps(self) -> int:
        """Physics steps per control period."""
        return substeps(self.physics_hz, self.control_hz)


def rates(m: Mission, control_hz: float | None = None) -> Rates:
    """The run's rates: `control_hz` if given, else `engagement.rate_hz`, else `sim.rate_hz`."""
    return Rates(control_hz or m.engagement.rate_hz or m.sim.rate_hz, m.sim.physics_hz)


@dataclass(frozen=True)
class Plan:
    """The mission's geometry: trajectory, start state and targets with their motions."""

    trajectory: Trajectory
    initial: VesselState
    targets: tuple[PlannedTarget, ...]


def plan(m: Mission) -> Plan:
    """The trajectory, the start state and every target's motion, built once."""
    traj = m.trajectory.build()
    targets = tuple(
        PlannedTarget(t.name, t.motion(), t.r_min_m, t.position_accuracy_m) for t in m.targets
    )
    return Plan(traj, m.initial_state.resolve(traj), targets)


def controller(m: Mission, trajectory: Trajectory) -> Controller | MpcCbfController:
    """The controller a mission asks for, with its own copy of the vessel model.

    `controller: mpc_cbf` builds the MPC-CBF baseline (imports CasADi) with its NLP ready
    for the mission's number of targets.
    """
    if m.controller == "mpc_cbf":
        try:
            return MpcCbfController(m.vehicle, trajectory, n_targets=len(m.targets))
        except ImportError:
            raise MissionError(
                "controller: mpc_cbf needs CasADi: pip install -e '.[mpc]'"
            ) from None
    return Controller(m.vehicle, m.gains, trajectory, m.safety)


def interests(m: Mission) -> tuple[Interest, ...]:
    """The mission's targets that are reported on the wire (by MMSI or radar track id)."""
    out = []
    for tg in m.targets:
        for source, ident in (("ais", tg.mmsi), ("radar", tg.track_id)):
            if ident is not None:
                out.append(
                    Interest(
                        tg.name, source, ident, tg.r_min_m, tg.position_accuracy_m,
                        tg.resolved_max_age_s,
                    )
                )
                break
    return tuple(out)


def field_params(m: Mission) -> field.FieldParams:
    """The service's own MAVLink parameters for a mission (`mavlink.params`): its targets, its
    values as defaults, the ranges of the mission fields they stand for. USV_SPEED_MAX
    (`safety.max_speed_mps`) only where it applies: the rcbf controller in robust mode."""
    targets = tuple(field.FieldTarget(t.name, t.mmsi, t.r_min_m) for t in m.targets)
    toi = field.default_target(targets)
    robust = m.controller == "rcbf" and m.safety.robust
    defaults = field.FieldValues(
        engage=True,
        rmin_margin_m=0.0,
        target=None if toi is None else toi.name,
        standoff_m=None if toi is None else toi.r_min_m,
        max_speed_mps=m.safety.max_speed_mps if robust else None,
        target_lost=m.failsafe.target_lost,
        gcs_lost=m.failsafe.gcs_lost,
        telemetry_rate_hz=m.link.telemetry_rate_hz,
    )
    owners = {
        "telemetry_rate_hz": (LinkConfig, "telemetry_rate_hz"),
        "target_lost": (FailsafeConfig, "target_lost"),
        "gcs_lost": (FailsafeConfig, "gcs_lost"),
        "r_min_m": (TargetConfig, "r_min_m"),
        "mmsi": (TargetConfig, "mmsi"),
        "max_speed_mps": (SafetyConfig, "max_speed_mps"),
    }
    return field.field_params(targets, defaults, owners)


def tracking_rule(m: Mission) -> TrackingRule:
    """The target table's uncertainty rule and treatment of other traffic."""
    fs, tr = m.failsafe, m.tracking
    return TrackingRule(
        speed_sigma_mps=tr.speed_sigma_mps,
        unknown_speed_sigma_mps=tr.unknown_speed_sigma_mps,
        r_avoid_m=tr.r_avoid_m,
        other_max_age_s=tr.other_max_age_s,
        other_accuracy_m=tr.other_accuracy_m,
        plausible_speed_mps=fs.plausible_speed_mps,
        jump_margin_m=fs.jump_margin_m,
        ais_delay_s=tr.ais_delay_s,
        ais_delay_sigma_s=tr.ais_delay_sigma_s,
    )


def session_settings(m: Mission, r: Rates, p: Plan) -> SessionSettings:
    """The session's settings: link, failsafes, tracking, engagement, preflight, as plain
    values."""
    fs, tr, link, eng, out = m.failsafe, m.tracking, m.link, m.engagement, m.output
    limits = Limits(fs.plausible_speed_mps, math.radians(fs.plausible_yaw_rate_dps),
                    fs.jump_margin_m)  # fmt: skip
    reported = {t.name for t in m.targets if t.mmsi is not None or t.track_id is not None}
    start = eng.start_epoch_s()
    wants_ais = any(t.mmsi is not None for t in m.targets) or tr.r_avoid_m is not None
    return SessionSettings(
        origin=(m.origin.lat_deg, m.origin.lon_deg),
        period_s=r.period_s,
        mode_name=eng.mode or DEFAULT_MODE,
        link=LinkSettings(
            autopilot_sysid=link.autopilot_sysid,
            state_rate_hz=link.state_rate_hz,
            heartbeat_rate_hz=link.heartbeat_rate_hz,
            request_retry_s=link.request_retry_s,
            heartbeat_timeout_s=fs.heartbeat_timeout_s,
            wants_system_time=start is not None,
            extra_streams=(AIS_STREAM,) if wants_ais else (),
            request_version=True,
        ),
        limits=limits,
        interests=interests(m),
        tracking=tracking_rule(m),
        planned=tuple(t for t in p.targets if t.name not in reported),
        target_sources=tuple(tuple(s) for s in tr.sources),  # type: ignore[misc]
        gcs_sysids=tuple(link.gcs_sysids),
        rc_sysid=link.rc_sysid,
        telemetry_rate_hz=link.telemetry_rate_hz,
        state_timeout_s=fs.state_timeout_s,
        target_lost=fs.target_lost,
        release_repeats=eng.release_repeats,
        start_epoch_s=start,
        start_utc=eng.start_utc,
        state_latency_s=m.safety.state_latency_s,
        preflight=PreflightSettings(
            output_mode=out.mode,
            port_channel=out.port_channel,
            starboard_channel=out.starboard_channel,
            pwm_min=out.thrusters.pwm_min,
            pwm_trim=out.thrusters.pwm_trim,
            pwm_max=out.thrusters.pwm_max,
            rc_sysid=link.rc_sysid,
        ),
        gcs_timeout_s=fs.gcs_timeout_s,
        gcs_lost=fs.gcs_lost,
        rc_receiver=out.rc_receiver,
        fields=field_params(m),
    )


def session(
    m: Mission,
    control_hz: float | None = None,
    kind: type[S] = Session,
    params: Mapping[str, float] | None = None,
) -> S:
    """A service session for the mission, with a fresh controller (`kind`: a subclass of
    `Session` taking the same arguments, e.g. the `preflight` command's); `params`: the
    persisted values of its own parameters (`param_store.load`), applied over the
    mission's."""
    r = rates(m, control_hz)
    p = plan(m)
    ctrl = controller(m, p.trajectory)
    encoder = OutputEncoder(m.output, m.vehicle.thruster_max_n)
    s = kind(session_settings(m, r, p), ctrl, encoder)  # type: ignore[arg-type]
    if params:
        s.load_params(dict(params))
    return s


def run_offline(m: Mission) -> SimResult:
    """Simulate a mission offline with its `sim` settings."""
    p = plan(m)
    r = rates(m, m.sim.rate_hz)
    return simulate(
        plant=m.vehicle,
        controller=controller(m, p.trajectory),  # type: ignore[arg-type]
        initial=p.initial,
        targets=p.targets,
        duration_s=m.sim.duration_s,
        rate_hz=r.control_hz,
        physics_hz=r.physics_hz,
        realism=m.sim.realism,
        seed=m.sim.seed,
        reports=m.sim.target_reports,
        tracking=tracking_rule(m),
    )
