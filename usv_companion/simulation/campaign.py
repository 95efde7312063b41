"""Randomised scenario campaigns: does the controller keep r_min on a real loop?

A spec gives ranges; scenario `i` of seed `s` is drawn from `random.Random(f"{s}:{i}")`
alone, so any scenario can be rerun by its id, in any process, on any machine. Each
scenario is an offline simulation (`simulate.simulate`) with sampling, delay, noise,
target position errors within their declared accuracy, model mismatch and thruster lag;
safety is judged on the true positions at every physics step.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, replace
from typing import Any, NamedTuple

import numpy as np

from usv_companion.control.backup import escape_exists
from usv_companion.control.controller import Controller
from usv_companion.control.gains import Gains
from usv_companion.control.robust import SafetyConfig
from usv_companion.control.targets import (
    AIS_DELAY_S,
    AIS_DELAY_SIGMA_S,
    PlannedTarget,
    TrackingRule,
)
from usv_companion.control.trajectory import LineTrajectory, Trajectory, waypoint_path
from usv_companion.model import VesselParams, VesselState
from usv_companion.schema import ConfigError, spec
from usv_companion.simulation.offline import SimResult, simulate, substeps
from usv_companion.simulation.realism import RealismConfig
from usv_companion.simulation.reports import AIS_SPEED_STEP_MPS, TargetReports

Range = tuple[float, float]


@dataclass(frozen=True)
class AisSpec:
    """Scenarios whose targets are seen only through AIS reports (`simulation/reports.py`):
    in slots, each late by an untold delay, speeds in 0.1 kn; predicted between reports by
    the service's target table with the rule declared here."""

    fraction: float = spec(0.0, doc="share of scenarios with AIS reports", ge=0, le=1)
    interval_s: Range = spec(
        (2.0, 10.0), doc="time between reports (ITU-R M.1371: 10 s for a Class A vessel "
        "underway below 14 kn, 2-3.3 s turning or faster)", unit="s",
    )  # fmt: skip
    untold_delay_s: Range = spec(
        (0.1, 0.4), doc="each report's delay beyond its told age (the firmware's AP_AIS: "
        "0.15-0.26 s in real time, 0.31-0.43 s at speedup 5)", unit="s",
    )  # fmt: skip
    speed_sigma_mps: float = spec(
        0.05, doc="the table's tracking.speed_sigma_mps", unit="m/s", ge=0
    )
    delay_s: float = spec(
        AIS_DELAY_S, doc="the table's tracking.ais_delay_s", unit="s", ge=0
    )
    delay_sigma_s: float = spec(
        AIS_DELAY_SIGMA_S, doc="the table's tracking.ais_delay_sigma_s", unit="s", ge=0
    )

    @property
    def rule(self) -> TrackingRule:
        """The target table's rule the scenarios' controller is given."""
        return TrackingRule(
            speed_sigma_mps=self.speed_sigma_mps,
            ais_delay_s=self.delay_s,
            ais_delay_sigma_s=self.delay_sigma_s,
        )


@dataclass(frozen=True)
class CampaignSpec:
    """Ranges scenarios are drawn from (uniformly unless said otherwise)."""

    name: str = spec("campaign", doc="label of the campaign")
    plan_speed_mps: Range = spec((0.5, 2.0), doc="speed of the planned path", unit="m/s")
    curved_fraction: float = spec(
        0.3, doc="share of plans with a turn (waypoints joined by an arc)", ge=0, le=1
    )
    turn_deg: Range = spec((20.0, 90.0), doc="turn of a curved plan at the encounter", unit="deg")
    offset_m: Range = spec(
        (-3.0, 3.0), doc="closest distance of the plan from a target's centre", unit="m"
    )
    targets: tuple[int, int] = spec((1, 3), doc="number of targets (inclusive range)")
    target_speed_mps: Range = spec((0.0, 1.5), doc="target speed", unit="m/s")
    stationary_fraction: float = spec(0.3, doc="share of targets that do not move", ge=0, le=1)
    r_min_m: Range = spec((5.0, 5.0), doc="stand-off radius", unit="m")
    spread_m: float = spec(
        6.0, doc="extra targets meet the plan within this distance of the first", unit="m", ge=0
    )
    rates_hz: list[float] = spec([10.0, 20.0, 50.0], doc="controller rates drawn from")
    delay_s: Range = spec((0.0, 0.1), doc="measurement delay (state and targets)", unit="s")
    position_noise_m: float = spec(0.1, doc="largest 1-sigma position noise", unit="m", ge=0)
    heading_noise_deg: float = spec(0.5, doc="largest 1-sigma heading noise", unit="deg", ge=0)
    target_accuracy_m: Range = spec(
        (0.0, 1.0), doc="declared 1-sigma accuracy of target positions", unit="m"
    )
    mismatch: float = spec(
        0.1, doc="plant masses and drag differ from the model by up to this fraction", ge=0, lt=0.5
    )
    thruster_lag_fraction: float = spec(0.3, doc="share of scenarios with thruster lag", ge=0, le=1)
    thruster_lag_s: Range = spec((0.05, 0.3), doc="thruster time constant when lagging", unit="s")
    encounter_s: float = spec(
        25.0, doc="time at which the plan meets the first target", unit="s", gt=0
    )
    after_s: float = spec(30.0, doc="simulated time after the encounter", unit="s", gt=0)
    physics_hz: float = spec(200.0, doc="plant integration rate", unit="Hz", gt=0)
    vehicle: VesselParams = spec(VesselParams(), doc="the controller's vessel model")
    gains: Gains = spec(Gains(filter_start="command"), doc="controller gains")
    safety: SafetyConfig = spec(SafetyConfig(), doc="safety law and its settings")
    ais: AisSpec = spec(AisSpec(), doc="targets seen through AIS reports in some scenarios")

    def check(self) -> None:
        ranges = {key: getattr(self, key) for key in (
            "plan_speed_mps", "offset_m", "target_speed_mps", "r_min_m", "delay_s",
            "target_accuracy_m", "thruster_lag_s", "turn_deg", "targets")}  # fmt: skip
        ranges["ais.interval_s"] = self.ais.interval_s
        ranges["ais.untold_delay_s"] = self.ais.untold_delay_s
        for key, (lo, hi) in ranges.items():
            if lo > hi:
                raise ConfigError(key, f"range [{lo:g}, {hi:g}] is empty")
        if self.ais.interval_s[0] <= 0:
            raise ConfigError("ais.interval_s", "intervals must be positive")
        if self.ais.untold_delay_s[0] < 0:
            raise ConfigError("ais.untold_delay_s", "delays cannot be negative")
        if self.plan_speed_mps[0] <= 0:
            raise ConfigError("plan_speed_mps", "speeds must be positive")
        if self.r_min_m[0] <= 0:
            raise ConfigError("r_min_m", "radii must be positive")
        if self.targets[0] < 1:
            raise ConfigError("targets", "at least one target")
        if not self.rates_hz:
            raise ConfigError("rates_hz", "give at least one rate")
        for i, r in enumerate(self.rates_hz):
            try:
                substeps(self.physics_hz, r)
            except ValueError as e:
                raise ConfigError(f"rates_hz[{i}]", str(e)) from None


class Scenario(NamedTuple):
    """One drawn scenario, everything needed to simulate it."""

    id: int
    rate_hz: float
    trajectory: Trajectory
    initial: VesselState
    targets: list[PlannedTarget]
    realism: RealismConfig
    nav_sigma_m: float
    duration_s: float
    description: dict[str, Any]
    #: The targets' AIS reports; None: their state at every step (less the sensor delay).
    reports: TargetReports | None = None


#: Corner radius of a curved plan, m: smaller only where the first leg (plan speed times
#: `encounter_s`) is too short to hold a corner of this radius.
TURN_RADIUS_M = 8.0


def _unit(angle: float) -> tuple[float, float]:
    return math.cos(angle), math.sin(angle)


def draw(spec_: CampaignSpec, seed: int, index: int) -> Scenario:
    """Scenario `index` of `seed`: a plan through or near 1-3 targets, and a loop to run it."""
    rng = random.Random(f"{seed}:{index}")
    u = rng.uniform
    speed = u(*spec_.plan_speed_mps)
    heading = u(-math.pi, math.pi)
    tc = spec_.encounter_s
    meet = (0.0, 0.0)
    hx, hy = _unit(heading)
    curved = rng.random() < spec_.curved_fraction
    if curved:
        turn = math.radians(u(*spec_.turn_deg)) * rng.choice((-1.0, 1.0))
        out_x, out_y = _unit(heading + turn)
        leg = speed * (tc + spec_.after_s) + 20.0
        start = (meet[0] - hx * speed * tc, meet[1] - hy * speed * tc)
        radius = min(TURN_RADIUS_M, speed * tc / math.tan(abs(turn) / 2.0))
        traj: Trajectory = waypoint_path(
            [start, meet, (meet[0] + out_x * leg, meet[1] + out_y * leg)], radius, speed
        )
    else:
        turn = 0.0
        start = (meet[0] - hx * speed * tc, meet[1] - hy * speed * tc)
        traj = LineTrajectory(start[0], start[1], hx * speed, hy * speed)
    d0 = traj.sample(0.0)
    initial = VesselState(d0.x, d0.y, math.atan2(d0.vy, d0.vx), math.hypot(d0.vx, d0.vy), 0, 0)
    n_targets = rng.randint(*spec_.targets)
    r_min = u(*spec_.r_min_m)
    targets = []
    desc_targets = []
    for k in range(n_targets):
        t_meet = tc if k == 0 else tc + u(-4.0, 4.0)
        p = traj.sample(t_meet)
        nx, ny = -p.vy / speed, p.vx / speed  # left normal of the plan there
        off = u(*spec_.offset_m)
        along = 0.0 if k == 0 else u(-spec_.spread_m, spec_.spread_m)
        tx = p.x + nx * off + p.vx / speed * along
        ty = p.y + ny * off + p.vy / speed * along
        moving = rng.random() >= spec_.stationary_fraction
        v = u(*spec_.target_speed_mps) if moving else 0.0
        course = u(-math.pi, math.pi)
        vx, vy = v * math.cos(course), v * math.sin(course)
        sigma = u(*spec_.target_accuracy_m)
        bias = _bounded_bias(rng, sigma, spec_.safety.confidence_sigmas)
        motion = LineTrajectory(tx - vx * t_meet, ty - vy * t_meet, vx, vy)
        targets.append(PlannedTarget(f"t{k}", motion, r_min, sigma, bias))
        desc_targets.append({"speed_mps": round(v, 3), "course_deg": round(math.degrees(course), 1),
                             "offset_m": round(off, 2), "sigma_m": round(sigma, 2)})  # fmt: skip
    nav_sigma = u(0.0, spec_.position_noise_m)
    lagging = rng.random() < spec_.thruster_lag_fraction
    realism = RealismConfig(
        position_noise_m=nav_sigma,
        heading_noise_deg=u(0.0, spec_.heading_noise_deg),
        sensor_delay_s=u(*spec_.delay_s),
        thruster_lag_s=u(*spec_.thruster_lag_s) if lagging else 0.0,
        mass_scale=1.0 + u(-spec_.mismatch, spec_.mismatch),
        drag_scale=1.0 + u(-spec_.mismatch, spec_.mismatch),
    )
    rate = rng.choice(spec_.rates_hz)
    # Start outside every unsafe circle: push targets that would start on the boat away.
    cleared = [_clear_of_start(tg, initial) for tg in targets]
    desc = {
        "plan": "curved" if curved else "straight",
        "plan_speed_mps": round(speed, 3),
        "turn_deg": round(math.degrees(turn), 1),
        "targets": desc_targets,
        "r_min_m": round(r_min, 3),
        "moved_at_start": [
            k for k, (a, b) in enumerate(zip(targets, cleared, strict=True)) if a != b
        ],
    }
    # Drawn last, so that a spec without AIS draws every scenario as it did before.
    reports = None
    if spec_.ais.fraction > 0 and rng.random() < spec_.ais.fraction:
        reports = TargetReports(
            interval_s=u(*spec_.ais.interval_s),
            untold_delay_s=u(*spec_.ais.untold_delay_s),
            speed_step_mps=AIS_SPEED_STEP_MPS,
        )
    return Scenario(index, rate, traj, initial, cleared, realism, nav_sigma,
                    tc + spec_.after_s, desc, reports)  # fmt: skip


def _bounded_bias(rng: random.Random, sigma: float, bound_sigmas: float) -> tuple[float, float]:
    """A report error drawn from N(0, sigma^2 I), redrawn until within the declared bound."""
    if sigma <= 0:
        return (0.0, 0.0)
    while True:
        bx, by = rng.gauss(0.0, sigma), rng.gauss(0.0, sigma)
        if math.hypot(bx, by) <= bound_sigmas * sigma:
            return (bx, by)


def _clear_of_start(tg: PlannedTarget, s0: VesselState) -> PlannedTarget:
    """The target, moved straight away from the boat if it would start within 2 r_min."""
    p = tg.motion.sample(0.0)
    if math.hypot(p.x - s0.x, p.y - s0.y) >= 2.0 * tg.r_min + 3.0 * tg.sigma:
        return tg
    dx, dy = p.x - s0.x, p.y - s0.y
    d = math.hypot(dx, dy) or 1.0
    push = 2.0 * tg.r_min + 3.0 * tg.sigma - d
    assert isinstance(tg.motion, LineTrajectory)
    m = tg.motion
    return replace(tg, motion=replace(m, x0=m.x0 + dx / d * push, y0=m.y0 + dy / d * push))


def _declared_safety(spec_: CampaignSpec, sc: Scenario) -> SafetyConfig:
    """The safety settings a scenario's controller is given: the spec's, with the
    navigation accuracy the scenario drew declared."""
    return replace(spec_.safety, nav_accuracy_m=sc.nav_sigma_m)


def run_scenario(spec_: CampaignSpec, sc: Scenario, seed: int) -> SimResult:
    """Simulate one scenario."""
    safety = _declared_safety(spec_, sc)
    declared = replace(spec_.vehicle, thruster_time_constant_s=sc.realism.thruster_lag_s)
    controller = Controller(declared, spec_.gains, sc.trajectory, safety)
    return simulate(
        spec_.vehicle, controller, sc.initial, sc.targets, sc.duration_s, sc.rate_hz,
        spec_.physics_hz, sc.realism, seed * 1_000_003 + sc.id, sc.reports, spec_.ais.rule,
    )  # fmt: skip


def is_covered(spec_: CampaignSpec, sc: Scenario) -> bool:
    """The coverage condition, before the scenario runs: from the start, with the targets
    as first reported and their declared accuracy, a backup manoeuvre is checked
    (`backup.escape_exists`; docs/SAFETY.md). The paper's law claims nothing: never."""
    if not spec_.safety.robust:
        return False
    safety = _declared_safety(spec_, sc)
    declared = replace(spec_.vehicle, thruster_time_constant_s=sc.realism.thruster_lag_s)
    reported = [tg.reported(0.0) for tg in sc.targets]
    return escape_exists(declared, safety, sc.initial, reported)


def scenario_row(spec_: CampaignSpec, seed: int, index: int) -> dict[str, Any]:
    """Draw, run and summarise scenario `index`: one row of the campaign table."""
    sc = draw(spec_, seed, index)
    res = run_scenario(spec_, sc, seed)
    err = res.series["tracking_error"]
    n = len(err)
    sat_x = float(np.mean(np.abs(res.series["tau_x_cmd"]) >= spec_.vehicle.tau_x_max_n)) if n else 0
    sat_p = (
        float(np.mean(np.abs(res.series["tau_psi_cmd"]) >= spec_.vehicle.tau_psi_max_nm))
        if n
        else 0
    )
    r = sc.realism
    flagged = np.flatnonzero((res.series["outpaced"] > 0) | (res.series["trapped"] > 0))
    entered_s = res.first_inside_s
    reported_s = float(res.series["t"][flagged[0]]) if len(flagged) else None
    return {
        "id": index,
        "rate_hz": sc.rate_hz,
        "targets": len(sc.targets),
        "plan": sc.description["plan"],
        "plan_speed_mps": sc.description["plan_speed_mps"],
        "max_target_speed_mps": max(t["speed_mps"] for t in sc.description["targets"]),
        "r_min_m": sc.description["r_min_m"],
        "delay_s": round(r.sensor_delay_s, 4),
        "ais_interval_s": round(sc.reports.interval_s, 3) if sc.reports else None,
        "ais_untold_delay_s": round(sc.reports.untold_delay_s, 4) if sc.reports else None,
        "position_noise_m": round(r.position_noise_m, 4),
        "heading_noise_deg": round(r.heading_noise_deg, 3),
        "thruster_lag_s": round(r.thruster_lag_s, 3),
        "mass_scale": round(r.mass_scale, 4),
        "drag_scale": round(r.drag_scale, 4),
        "min_distance_m": round(res.min_distance, 4),
        "min_clearance_m": round(res.min_clearance, 4),
        "violation": bool(res.min_clearance < 0),
        "covered": is_covered(spec_, sc),
        "entered_s": entered_s,
        "reported_s": reported_s,
        "max_tracking_error_m": round(float(err.max()), 3) if n else math.nan,
        "final_tracking_error_m": round(float(err[-1]), 3) if n else math.nan,
        "saturation_tau_x": round(sat_x, 4),
        "saturation_tau_psi": round(sat_p, 4),
        "finite": res.finite,
    }


def aggregate(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The campaign summary (the `--json` object).

    `violations` counts the scenarios the guarantee covers (`is_covered`) in which the boat
    came inside r_min; `uncovered` reports the others, and how many of their entries were
    flagged (outpaced or trapped) before they happened.
    """
    covered = [r for r in rows if r["covered"]]
    clear = np.array([r["min_clearance_m"] for r in covered])
    err = np.array([r["max_tracking_error_m"] for r in rows])
    viol = [r for r in covered if r["violation"]]
    worst = min(covered, key=lambda r: r["min_clearance_m"]) if covered else None
    other = [r for r in rows if not r["covered"]]
    entered = [r for r in other if r["violation"]]
    return {
        "scenarios": len(rows),
        "covered_scenarios": len(covered),
        "violations": {
            "count": len(viol),
            "ids": sorted(r["id"] for r in viol)[:50],
            "worst": {
                "id": worst["id"],
                "min_clearance_m": worst["min_clearance_m"],
                "min_distance_m": worst["min_distance_m"],
            }
            if worst
            else None,
        },
        "clearance_m": _dist(clear, (0, 1, 50)),
        "max_tracking_error_m": _dist(err, (50, 99, 100)),
        "saturation_fraction_mean": {
            "tau_x": round(float(np.mean([r["saturation_tau_x"] for r in rows])), 4) if rows else 0,
            "tau_psi": round(float(np.mean([r["saturation_tau_psi"] for r in rows])), 4)
            if rows
            else 0,
        },
        "non_finite": sum(1 for r in rows if not r["finite"]),
        "within_0_5_m": sum(1 for r in covered if r["min_clearance_m"] <= 0.5),
        "ais": _ais_summary([r for r in covered if r.get("ais_interval_s") is not None]),
        "uncovered": {
            "scenarios": len(other),
            "entered": len(entered),
            "reported_before_entry": sum(
                1
                for r in entered
                if r["reported_s"] is not None and r["reported_s"] <= r["entered_s"]
            ),
            "ids": sorted(r["id"] for r in entered)[:50],
        },
    }


def _ais_summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The covered scenarios whose targets were seen through AIS reports: how many, how
    many came inside r_min, their clearance."""
    worst = min(rows, key=lambda r: r["min_clearance_m"]) if rows else None
    return {
        "covered_scenarios": len(rows),
        "violations": sum(1 for r in rows if r["violation"]),
        "clearance_m": _dist(np.array([r["min_clearance_m"] for r in rows]), (0, 1, 50)),
        "worst_id": worst["id"] if worst else None,
    }


def _dist(a: np.ndarray, pcts: tuple[int, ...]) -> dict[str, float]:
    a = a[np.isfinite(a)]
    if len(a) == 0:
        return {}
    names = {0: "min", 50: "median", 100: "max"}
    return {names.get(p, f"p{p}"): round(float(np.percentile(a, p)), 4) for p in pcts}
