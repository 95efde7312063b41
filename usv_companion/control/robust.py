"""The robust safety mode: what it adds to the paper's law to keep r_min on a real loop.

See docs/SAFETY.md for the reasoning. In short, on top of the paper's stages:
1. kept radii widened by the declared navigation and target uncertainty (`radii`);
2. the measured state and targets predicted forward over the measurement age (`predict`);
3. the kinematic filter (8) run on a slightly larger "plan" circle, with a minimum speed
   along the boundary while it is active (`keep_moving`), so the boat does not stall in
   the heading-unstable slow crawl;
4. the DSC time constant no shorter than a few sample periods (noise gain);
5. the dynamic-level guard of `guard.py` on (tau_x, tau_psi), on the guard circle.
With `lookahead` (on by default), the tracking command before 3. follows the plan detoured
round every predicted circle (`lookahead.py`); nothing after it changes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

from usv_companion.control.barrier import FilterResult, TargetState, target_gradient
from usv_companion.control.gains import Gains
from usv_companion.control.halfplanes import Plane, closest_point, least_relaxed
from usv_companion.jit import jitable
from usv_companion.model import (
    VesselParams,
    VesselState,
    hydro_accel,
    rk4_step,
    wrap_angle,
)
from usv_companion.schema import spec


@dataclass(frozen=True)
class SafetyConfig:
    """Which safety law runs, and the robust mode's settings."""

    mode: Literal["robust", "paper"] = spec(
        "robust",
        doc="`robust`: keeps r_min under sampling, delay, noise, saturation and mismatch "
        "(docs/SAFETY.md); `paper`: the law of the paper exactly as written",
    )
    paper_k_sigma: float = spec(
        0.0,
        doc="paper: the barrier keeps r_min + paper_k_sigma * sigma from each target, sigma "
        "its 1-sigma position uncertainty (grown with the report's age in the service); 0 is "
        "the paper as written",
        ge=0,
        le=6,
    )
    nav_accuracy_m: float = spec(
        0.0, doc="1-sigma horizontal accuracy of the vessel's own position", unit="m", ge=0
    )
    confidence_sigmas: float = spec(
        3.0, doc="robust: uncertainty is covered out to this many sigmas", ge=0, le=6
    )
    guard_margin_m: float = spec(
        0.1, doc="robust: guard radius = r_min + uncertainty + this", unit="m", ge=0
    )
    plan_margin_m: float = spec(
        0.05, doc="robust: the kinematic filter hugs guard radius + this", unit="m", ge=0
    )
    guard_rate: float = spec(
        1.3, doc="robust: rate lambda of the dynamic guard (h'' + 2 lam h' + lam^2 h >= 0)",
        unit="1/s", gt=0, le=10,
    )  # fmt: skip
    guard_lookahead_s: float = spec(
        0.3, doc="robust: astern and above 3 m/s ahead, the guard judges the yaw moment's "
        "effect this far ahead, through the turn it starts", unit="s", ge=0, le=2,
    )  # fmt: skip
    boundary_speed_mps: float = spec(
        0.6, doc="robust: minimum speed along the boundary while the filter is active",
        unit="m/s", ge=0, le=3,
    )  # fmt: skip
    filter_periods: float = spec(
        2.0, doc="robust: DSC time constant at least this many sample periods", ge=0, le=50
    )
    heading_filter_s: float = spec(
        0.1, doc="robust: DSC time constant of the heading demand at least this (its rate "
        "is the yaw-rate reference)", unit="s", ge=0, le=2,
    )  # fmt: skip
    predict_delay: bool = spec(
        True, doc="robust: predict the state and targets forward over the measurement age"
    )
    state_latency_s: float = spec(
        0.0,
        doc="robust, service: declared latency of the vehicle state before it reaches the "
        "companion (estimator and link), added to the time since it arrived",
        unit="s", ge=0, le=1,
    )  # fmt: skip
    speed_gain: float = spec(0.5, doc="robust: surge speed gain", unit="1/s", gt=0, le=10)
    heading_gain: float = spec(4.0, doc="robust: heading gain", unit="1/s^2", gt=0, le=20)
    yaw_damping: float = spec(3.5, doc="robust: yaw rate gain", unit="1/s", gt=0, le=20)
    max_yaw_rate_dps: float = spec(
        45.0, doc="robust: largest yaw rate the heading stage asks for", unit="deg/s", gt=0
    )
    lateral_accel_mps2: float = spec(
        1.5, doc="robust: largest turn rate times surge speed asked for", unit="m/s^2", gt=0
    )
    max_speed_mps: float = spec(
        5.0,
        doc="robust: command cap on the tracking command's speed and on the filter's north and "
        "east speeds",
        unit="m/s",
        gt=0,
    )
    tracking_relaxation: bool = spec(
        False, doc="robust: let the tracking error relax each target's constraint as in (34)"
    )
    relevance_m: float = spec(
        20.0, doc="robust: targets farther than this beyond their circle are ignored", unit="m",
        gt=0,
    )  # fmt: skip
    reaction_s: float = spec(
        1.0, doc="robust: the plan circle grows by this times the target's speed towards "
        "the boat", unit="s",
        ge=0, le=10,
    )  # fmt: skip
    reverse_angle_deg: float = spec(
        120.0, doc="robust: a command this far off the bow is made going astern", unit="deg",
        gt=90, le=180,
    )  # fmt: skip
    astern_release_m: float = spec(
        1.0, doc="robust: with the safety filter inactive and the tracking error below this, "
        "the boat goes bow first (it turns round if it was astern); 0: astern until the "
        "command swings back", unit="m", ge=0,
    )  # fmt: skip
    min_gap_m: float = spec(
        3.0, doc="robust: two plan circles closer than this (now or within gap_horizon_s) "
        "are planned around as one obstacle", unit="m", ge=0,
    )  # fmt: skip
    gap_horizon_s: float = spec(
        8.0, doc="robust: how far ahead closing gaps between targets are foreseen", unit="s",
        ge=0, le=60,
    )  # fmt: skip
    hold_speed_mps: float = spec(
        0.1, doc="robust: below this commanded speed the heading demand is held", unit="m/s",
        gt=0,
    )  # fmt: skip
    lookahead: bool = spec(
        True, doc="robust: track the plan detoured round every predicted circle "
        "(`control/lookahead.py`, docs/SAFETY.md); false: the plan itself. The filter, the "
        "guard and the backup layer are the same either way",
    )  # fmt: skip
    lookahead_margin_m: float = spec(
        0.0, doc="robust, lookahead: the detour's radius is the guard radius + this (the "
        "filter's rate limit holds the boat 0.1-0.2 m outside its plan circle on the way in)",
        unit="m", ge=0, le=5,
    )  # fmt: skip
    lookahead_fillet_m: float = spec(
        40.0, doc="robust, lookahead: radius of the arcs that leave and rejoin the plan (a "
        "larger one leaves earlier and closes in more slowly)", unit="m", gt=0, le=200,
    )  # fmt: skip
    lookahead_astern_s: float = spec(
        1.0, doc="robust, lookahead: a plan through a moving target's centre is detoured "
        "astern of it; the side is biased by this times the target's speed across",
        unit="s", ge=0, le=10,
    )  # fmt: skip
    backup: bool = spec(
        True, doc="robust: send a command only while a checked backup manoeuvre follows it "
        "(docs/SAFETY.md, `control/backup.py`)",
    )  # fmt: skip
    backup_margin_m: float = spec(
        0.05, doc="robust: backup radius = r_min + uncertainty + this", unit="m", ge=0
    )
    backup_speed_mps: float = spec(
        2.5, doc="robust: speed of the escape manoeuvres", unit="m/s", gt=0, le=10
    )
    backup_accept_m: float = spec(
        0.1, doc="robust: a command is sent only if a manoeuvre after it is checked with "
        "this to spare (noise and mismatch then eat the spare, not the circle)", unit="m",
        ge=0, le=2,
    )  # fmt: skip
    backup_growth_mps: float = spec(
        0.05, doc="robust: a manoeuvre predicted t s ahead must clear each circle by this "
        "times t more (the model's error growth)", unit="m/s", ge=0, le=1,
    )  # fmt: skip
    backup_speed_gain: float = spec(
        2.0, doc="robust: surge speed gain of the backup manoeuvres", unit="1/s", gt=0, le=5
    )
    backup_lateral_accel_mps2: float = spec(
        1.0, doc="robust: largest turn rate times surge speed of the backup manoeuvres (the "
        "check's Euler step is optimistic through fast turns, docs/SAFETY.md)",
        unit="m/s^2", gt=0,
    )  # fmt: skip
    backup_directions: int = spec(
        8, doc="robust: escape courses tried (each bow first and stern first)", ge=1, le=64
    )
    backup_horizon_s: float = spec(
        8.0, doc="robust: a manoeuvre must settle within this", unit="s", gt=0, le=60
    )
    backup_step_s: float = spec(
        0.25, doc="robust: step of the manoeuvre simulation", unit="s", gt=0, le=1
    )
    backup_mismatch: float = spec(
        0.1, doc="robust: the vessel model's declared mass and drag error (fraction): each "
        "manoeuvre is also checked on the four plants with mass and drag off by this either "
        "way (0: the nominal model only, at about half the cost, docs/SAFETY.md)", ge=0, lt=0.5,
    )  # fmt: skip

    @property
    def robust(self) -> bool:
        return self.mode == "robust"


def radii(
    cfg: SafetyConfig, s: VesselState, targets: Sequence[TargetState]
) -> tuple[list[TargetState], list[TargetState]]:
    """(guard targets, plan targets): r_min widened by uncertainty and the margins.

    Targets farther than `relevance_m` (plus 5 s of their own speed) beyond their circle are
    left out: their constraints cannot bind, and leaving them out keeps a step with
    100 AIS vessels in range cheap.

    The plan circle also grows by `reaction_s` times the speed at which the target itself
    moves towards the boat, so the filter turns away from a target bearing down on it
    early enough for the boat, which needs seconds to turn, to follow.
    """
    guard, plan = [], []
    k, nav2 = cfg.confidence_sigmas, cfg.nav_accuracy_m**2
    for tg in targets:
        rho = tg.radius + k * math.sqrt(nav2 + tg.sigma * tg.sigma) + cfg.guard_margin_m
        dx, dy = s.x - tg.x, s.y - tg.y
        d = math.hypot(dx, dy) or 1.0
        if d - rho > cfg.relevance_m + 5.0 * math.hypot(tg.vx, tg.vy):
            continue
        guard.append(tg.with_radius(rho))
        closing = (dx * tg.vx + dy * tg.vy) / d
        plan_radius = rho + cfg.plan_margin_m + cfg.reaction_s * max(0.0, closing)
        plan.append(tg.with_radius(plan_radius))
    return guard, plan


def is_outpaced(s: VesselState, plan_targets: Sequence[TargetState], plan_speed: float) -> bool:
    """Whether a target faster than the boat's planned speed closes in on it within twice
    its plan radius: the guarantee assumes targets slower than the plan."""
    for tg in plan_targets:
        speed = math.hypot(tg.vx, tg.vy)
        if speed <= plan_speed:
            continue
        dx, dy = s.x - tg.x, s.y - tg.y
        d = math.hypot(dx, dy)
        if d < 2.0 * tg.radius and dx * tg.vx + dy * tg.vy > 0:
            return True
    return False


def predict(
    p: VesselParams,
    s: VesselState,
    targets: Sequence[TargetState],
    tau: tuple[float, float],
    age: float,
) -> tuple[VesselState, Sequence[TargetState]]:
    """State and targets `age` seconds after they were measured, under the held input."""
    if age <= 0:
        return s, targets
    moved = [tg.moved(age) for tg in targets]
    return rk4_step(p, s, tau[0], tau[1], age), moved


def keep_moving(
    filt: FilterResult,
    nominal: tuple[float, float],
    speed: float,
    target_velocity: tuple[float, float] = (0.0, 0.0),
) -> tuple[float, float]:
    """The filtered NED velocity with at least `speed`, relative to the target, along the
    barrier's level set.

    The added component is perpendicular to grad(B), so B-dot and the constraint (3b) are
    unchanged; its sense follows the unfiltered command's tangential part (relative to
    the target's motion).
    """
    g = filt.grad_norm
    if not filt.active or g < 1e-12 or speed <= 0:
        return filt.vx, filt.vy
    tx, ty = -filt.gy / g, filt.gx / g
    vx0, vy0 = target_velocity
    if tx * (nominal[0] - vx0) + ty * (nominal[1] - vy0) < 0:
        tx, ty = -tx, -ty
    along = tx * (filt.vx - vx0) + ty * (filt.vy - vy0)
    if along >= speed:
        return filt.vx, filt.vy
    return filt.vx + (speed - along) * tx, filt.vy + (speed - along) * ty


def heading_demand(
    psi_d_prev: float,
    psi: float,
    vx: float,
    vy: float,
    astern: bool,
    cfg: SafetyConfig,
    released: bool = False,
) -> tuple[float, bool]:
    """Heading demand for the NED velocity command, unwrapped next to the previous demand,
    and whether the boat should make that velocity going astern.

    The bow follows the command's direction; a command more than `reverse_angle_deg` off
    the bow (an escape backwards) is made astern, with the stern towards it, until it
    swings back the same amount: the WAM-V brakes and reverses at about 24 m/s^2 but turns
    round in seconds. `released` (the encounter over: `astern_release_m`): bow first,
    whatever the command's direction, so that a boat that backed out of an encounter does
    not follow its plan astern. Below `hold_speed_mps` a command's direction means little
    (noise turns it around), so the previous demand is kept.
    """
    astern = astern and not released
    if math.hypot(vx, vy) < cfg.hold_speed_mps:
        return psi_d_prev, astern
    direction = math.atan2(vy, vx)
    limit = math.radians(cfg.reverse_angle_deg)
    off_bow = abs(wrap_angle(direction - psi))
    if astern and math.pi - off_bow > limit:
        astern = False
    elif not astern and not released and off_bow > limit:
        astern = True
    axis = direction + math.pi if astern else direction
    return psi_d_prev + wrap_angle(axis - psi_d_prev), astern


def heading_stage(
    p: VesselParams,
    cfg: SafetyConfig,
    s: VesselState,
    u_d: float,
    u_d_dot: float,
    psi_d: float,
    r_d: float,
    accel: tuple[float, float, float] | None = None,
) -> tuple[float, float]:
    """(tau_x, tau_psi) that make the boat point along the velocity command and match its
    speed along the bow: the robust mode's replacement for the sway channel of (56).

    tau_x = m11 [-k_s (u - u_d) - f_x + u_d-dot] as in (56) with u_d the command's bow
    component; tau_psi = (m33 / a_psi) [-k_d (r - r_ref) - f_psi] from the yaw row of
    (15), with r_ref = r_d - (k_h / k_d)(psi - psi_d) limited to `max_yaw_rate_dps` and to
    `lateral_accel_mps2` / u: a fast turn skids the hull outwards (the sway balance of
    (21) settles at v = -(m11 u + drag_v_r) r / drag_v_v), towards a target the boat is
    turning away from. Regulating the heading removes the yaw instability of the paper's
    law below about 0.46 m/s and when the command points astern (PAPER-NOTES).
    """
    f_x, _, f_psi = accel if accel is not None else hydro_accel(p, s.u, s.v, s.r)
    law = heading_law(p, cfg)
    return heading_command(law, s.psi, s.u, s.r, f_x, f_psi, u_d, u_d_dot, psi_d, r_d)


#: What `heading_command` needs of a vessel and a heading stage (`heading_law`): m11,
#: m33 / a_psi, the speed, heading and yaw-rate gains, the yaw-rate limit (rad/s) and the
#: lateral acceleration limit.
HeadingLaw = tuple[float, float, float, float, float, float, float]


def heading_law(p: VesselParams, cfg: SafetyConfig) -> HeadingLaw:
    """The constants of `heading_stage` for vessel `p` and settings `cfg`."""
    return (
        p.m11, p.m33 / p.coefficients.a_psi, cfg.speed_gain, cfg.heading_gain,
        cfg.yaw_damping, math.radians(cfg.max_yaw_rate_dps), cfg.lateral_accel_mps2,
    )  # fmt: skip


@jitable
def heading_command(
    law: HeadingLaw,
    psi: float,
    u: float,
    r: float,
    f_x: float,
    f_psi: float,
    u_d: float,
    u_d_dot: float,
    psi_d: float,
    r_d: float,
) -> tuple[float, float]:
    """`heading_stage` in plain floats, with the constants `law` (`heading_law`) and the
    unforced accelerations f_x, f_psi."""
    m11, m33_a, speed_gain, heading_gain, yaw_damping, max_rate, lateral = law
    tau_x = m11 * (-speed_gain * (u - u_d) - f_x + u_d_dot)
    e_psi = wrap_angle(psi - psi_d)
    limit = min(max_rate, lateral / max(abs(u), 0.1))
    r_ref = max(-limit, min(limit, r_d - heading_gain / yaw_damping * e_psi))
    return tau_x, m33_a * (-yaw_damping * (r - r_ref) - f_psi)


def per_target_filter(
    x: float,
    y: float,
    ex: float,
    ey: float,
    cmd: tuple[float, float],
    vd: tuple[float, float],
    targets: Sequence[TargetState],
    gains: Gains,
    cfg: SafetyConfig,
    gaps: Sequence[TargetState] = (),
) -> FilterResult:
    """The filter (8) with one constraint (3b) per target instead of one summed barrier.

    Target i has B_i = its term of (34), plus x~.x~/2 with `tracking_relaxation`; its
    constraint is the paper's, grad(B_i) . v <= alpha B_i + beta + x~ . xdot_d +
    dB_i/dx0~ . xdot_0. With the relaxation and one target this is exactly (8). Without
    it the constraint no longer loosens as the tracking error grows (alpha x~.x~/2 in J):
    with a large error the paper's filter switches off in front of a target it has been
    held back by, and aims the boat straight at it again. With several targets the
    summed barrier of the paper has a saddle
    between overlapping circles where its gradient vanishes; separate constraints keep
    each circle's own push. The NED command closest to the tracking command that meets
    every constraint and |v_n|, |v_e| <= max_speed_mps is found by
    `halfplanes.closest_point`, then `keep_moving` is applied and the result projected
    again; if no command meets every constraint, all are relaxed by the same least
    amount. `gaps` are the capsules of `gaps.merged`, constrained the same way; when one
    of them binds most, the boat is held against it rather than moved along it (a flat
    face across the path has no preferred side). Diagnostics are those of the most
    binding constraint.
    """
    a, b0 = gains.alpha, gains.beta
    if not cfg.tracking_relaxation:
        ex = ey = 0.0
    track = 0.5 * (ex * ex + ey * ey)
    xd_dot = ex * vd[0] + ey * vd[1]
    planes: list[Plane] = []
    worst = None
    for i, tg in enumerate((*targets, *gaps)):
        term, tgx, tgy, tdot = target_gradient(x, y, tg, gains.k)
        gx, gy = ex + tgx, ey + tgy
        b_i = track + term
        rhs = a * b_i + b0 + xd_dot + tdot
        planes.append((gx, gy, rhs))
        excess = gx * cmd[0] + gy * cmd[1] - rhs
        if worst is None or excess > worst[0]:
            worst = (excess, b_i, gx, gy, (tg.vx, tg.vy), i >= len(targets))
    if worst is None:
        return FilterResult(cmd[0], cmd[1], track, 0.0, a * track + b0, False, 0.0, 0.0)
    excess, b_i, gx, gy, v0, at_gap = worst
    g = math.hypot(gx, gy)
    i_val = excess + a * b_i + b0
    j_val = a * b_i + b0
    if excess <= 0:
        return FilterResult(cmd[0], cmd[1], b_i, i_val, j_val, False, 0.0, g, gx, gy)
    vmax = cfg.max_speed_mps
    planes += [(1.0, 0.0, vmax), (-1.0, 0.0, vmax), (0.0, 1.0, vmax), (0.0, -1.0, vmax)]
    q = closest_point(cmd, planes)
    lam = 2.0 * excess / (g * g) if g > 1e-12 else math.inf
    first = FilterResult(q[0], q[1], b_i, i_val, j_val, True, lam, g, gx, gy) if q else None
    if first is not None and at_gap:
        return first
    if first is not None:
        moved = keep_moving(first, cmd, cfg.boundary_speed_mps, v0)
        q2 = closest_point(moved, planes)
        return first._replace(vx=q2[0], vy=q2[1]) if q2 else first
    found = least_relaxed(cmd, planes[-4:], planes[:-4], 1e6)
    q = found[0] if found is not None else (0.0, 0.0)
    return FilterResult(q[0], q[1], b_i, i_val, j_val, True, lam, g, gx, gy)
