"""The backup layer: the last word on every command, a gatekeeper over checked escapes.

A command is sent only if, from the state it leads to one period later, one of a small set
of backup manoeuvres is *checked*: simulated with the vessel model (eq. 15, the one copy in
`model.py`), the thrusters' declared lag and the actuator limits, against every target's
constant-velocity prediction, it keeps each target's backup circle for the whole transient
and then ends holding a constant velocity whose closest approach to every target lies
outside that circle. Otherwise the command of the manoeuvre checked at the previous step
is sent instead. (The backup-set idea of Gurriet et al., "Towards a framework for
realizable safety critical control through active set invariance", ICCPS 2018; the
committed-trajectory form of Agrawal and Panagou's gatekeeper, 2023; a predictive safety
filter in the sense of Wabersich and Zeilinger, 2021, with a horizon that ends in an
invariant set.)

Why it holds, with any number of targets: with targets at constant velocity and the boat
holding a constant velocity, the distance to each target is a convex function of time
whose minimum is the closest approach. A checked manoeuvre is therefore safe for all
future time, not only over the horizon. The command sent at step k either is one whose
continuation by a checked manoeuvre was found, or is the continuation itself; so at
every step the boat is on a trajectory (what it was sent, then a checked manoeuvre) that
keeps every circle forever. By induction, a boat that starts where a checked manoeuvre
exists never enters a circle: that start condition is the coverage condition
(`escape_exists`), evaluated before a scenario runs. The argument is exact for the model;
the circles add the declared uncertainty (r_min + k sigma) and the margins cover what the
model is not (sampling of the check, mass and drag mismatch).

Manoeuvres (`manoeuvres`): brake and hold heading; and, for each of `backup_directions`
courses, make `backup_speed_mps` along it, bow first or stern first (the WAM-V brakes and
reverses faster than it turns). Each is flown by the robust mode's heading stage
(`robust.heading_stage`) with a fixed heading and speed demand.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from functools import lru_cache
from typing import NamedTuple

from usv_companion.control.allocation import Actuation, actuate
from usv_companion.control.barrier import TargetState
from usv_companion.control.robust import SafetyConfig, heading_stage
from usv_companion.model import (
    VesselParams,
    VesselState,
    derivative,
    hydro_accel,
    steady_surge_speed,
    unforced_rates,
    wrap_angle,
)

#: A manoeuvre's simulation stops once its residual (`_residual`, m/s) is below this; the
#: remaining transient is charged as the residual times `_SETTLE_TIME_S` (the slowest of
#: the model's velocity time constants, s).
_SETTLED = 0.1
_SETTLE_TIME_S = 2.0
#: A course manoeuvre that needs a turn larger than this (rad) is not checked: near a
#: half turn the side it turns to flips with the smallest disturbance, and so would its
#: path. Its twin along the same course, made the other way round, needs less than
#: pi - this.
_MAX_TURN = math.radians(150.0)
#: What the pruning of far circles allows for the rounding of its bound (m).
_ROUNDING = 1e-6


class Manoeuvre(NamedTuple):
    """A backup manoeuvre: hold `course` (rad, NED) at signed bow speed `speed` (m/s, < 0
    stern first); `course` None is a brake (speed 0, yaw rate damped)."""

    course: float | None
    speed: float


class Check(NamedTuple):
    """How a manoeuvre fared: the least margin (m, >= 0: checked) to any backup circle
    over the transient and at the closest approach that follows, and the index."""

    margin: float
    index: int


def manoeuvres(cfg: SafetyConfig) -> tuple[Manoeuvre, ...]:
    """Brake, then each of `backup_directions` courses bow first and stern first."""
    n = cfg.backup_directions
    out = [Manoeuvre(None, 0.0)]
    for k in range(n):
        course = -math.pi + 2.0 * math.pi * k / n
        out += [Manoeuvre(course, cfg.backup_speed_mps), Manoeuvre(course, -cfg.backup_speed_mps)]
    return tuple(out)


def backup_circles(cfg: SafetyConfig, targets: Sequence[TargetState]) -> list[TargetState]:
    """Each target with its backup radius r_min + k sqrt(sigma_nav^2 + sigma^2) + margin:
    the guard's circle less the guard's own margin, so the backup is a backstop to it."""
    k, nav2 = cfg.confidence_sigmas, cfg.nav_accuracy_m**2
    return [
        tg._replace(radius=tg.radius + k * math.sqrt(nav2 + tg.sigma**2) + cfg.backup_margin_m)
        for tg in targets
    ]


def _axis(m: Manoeuvre) -> float | None:
    """The heading (rad) manoeuvre `m` holds its bow on: its course, or the reverse stern
    first; None for a brake."""
    if m.course is None:
        return None
    return m.course + (0.0 if m.speed >= 0 else math.pi)


def _fly(
    p: VesselParams,
    fly: SafetyConfig,
    m: Manoeuvre,
    s: VesselState,
    accel: tuple[float, float, float] | None = None,
) -> Actuation:
    """The actuation of manoeuvre `m` at `s` by the heading stage with settings `fly`
    (`_flying`); `accel` the unforced accelerations at `s` when the caller has them."""
    axis = _axis(m)
    tau_x, tau_psi = heading_stage(
        p, fly, s, m.speed, 0.0, s.psi if axis is None else axis, 0.0, accel
    )
    return actuate(p, tau_x, tau_psi)


def manoeuvre_input(p: VesselParams, cfg: SafetyConfig, m: Manoeuvre, s: VesselState) -> Actuation:
    """The actuation of manoeuvre `m` at state `s`, within the actuator limits (a brake
    demands the present heading: it damps the yaw rate)."""
    return _fly(p, _flying(cfg), m, s)


def _closest_approach(px: float, py: float, vx: float, vy: float) -> float:
    """The least future distance of a point at relative position p moving at relative
    velocity v (both constant): |p| if it is opening, else the miss distance."""
    along = px * vx + py * vy
    if along >= 0.0:
        return math.hypot(px, py)
    return abs(px * vy - py * vx) / math.hypot(vx, vy)


@lru_cache(maxsize=64)
def _flying(cfg: SafetyConfig) -> SafetyConfig:
    """The heading stage's settings for a manoeuvre: its speed gain `backup_speed_gain`
    (a brake brakes at the thrusters' limit, not at the tracking's gentle rate)."""
    return replace(cfg, speed_gain=cfg.backup_speed_gain)


class _Plant(NamedTuple):
    """A plant a manoeuvre is checked on, with what its check needs of it once: (u-dot,
    v-dot, r-dot) per unit tau_x and per unit tau_psi (eq. 15 is affine in the input, so
    the model's rates at rest under a unit input are its input columns), whether it is
    the model itself, and its surge speed (m/s) at the thrusters' limit (`_full_speed`)."""

    params: VesselParams
    per_tau_x: tuple[float, float, float]
    per_tau_psi: tuple[float, float, float]
    nominal: bool
    full: float


@lru_cache(maxsize=64)
def models(p: VesselParams, mismatch: float) -> tuple[VesselParams, ...]:
    """The plants a manoeuvre is checked on: the four with mass and drag each off by
    `mismatch` (the heavy, low-drag one first: it brakes and turns the slowest, so a
    manoeuvre that fails mostly fails there, early), then the nominal model `p`."""
    if mismatch <= 0.0:
        return (p,)
    hi, lo = 1.0 + mismatch, 1.0 - mismatch
    corners = [(hi, lo), (hi, hi), (lo, lo), (lo, hi)]
    return (*(p.scaled(mass, drag) for mass, drag in corners), p)


@lru_cache(maxsize=64)
def _plants(p: VesselParams, mismatch: float) -> tuple[_Plant, ...]:
    """`models(p, mismatch)`, each with its input columns."""
    out = []
    for plant in models(p, mismatch):
        tau_x, tau_psi = (
            tuple(derivative(plant, VesselState(0, 0, 0, 0, 0, 0), *unit)[3:])
            for unit in ((1.0, 0.0), (0.0, 1.0))
        )
        out.append(_Plant(plant, tau_x, tau_psi, plant is p, _full_speed(p, plant)))
    return tuple(out)


def _full_speed(p: VesselParams, plant: VesselParams) -> float:
    """The surge speed (m/s) `plant` settles at under the largest surge force model `p`
    commands (the thrusters' limit)."""
    return steady_surge_speed(plant, actuate(p, math.inf, 0.0).tau_x)


def held_speed(
    p: VesselParams, plant: VesselParams, gain: float, speed: float, full: float | None = None
) -> float:
    """The surge speed (m/s) at which a manoeuvre demanding `speed` settles on `plant`,
    flown by the heading stage with model `p` and speed gain `gain`: in straight running
    the stage commands tau_x = m11 gain (speed - u) + d(u), with d the surge drag (59) of
    `p`, and the plant settles where that equals its own drag, or, if the command reaches
    the thrusters' limit first, where the limit does. `speed` itself on `p`; on a plant
    with less drag a little faster, with more a little slower (10 % of drag at 2.5 m/s is
    0.15 m/s, more than `_SETTLED`). `full`: `_full_speed(p, plant)`, when the caller has it.
    """
    mk = p.m11 * gain
    quad = plant.drag_u_quad - p.drag_u_quad
    lin = mk + plant.drag_u_lin - p.drag_u_lin
    demand = abs(speed)  # the drag is odd in u: solve bow first, then restore the sign
    full = _full_speed(p, plant) if full is None else full
    # the first u >= 0 where mk (u - demand) + (plant's drag - p's drag)(u) = 0, in its
    # stable form; none (less drag than the command makes up for): the limit is reached
    disc = lin * lin + 4.0 * quad * mk * demand
    held = 2.0 * mk * demand / (lin + math.sqrt(disc)) if lin > 0.0 and disc >= 0.0 else full
    return math.copysign(min(held, full), speed)


def check(
    p: VesselParams,
    cfg: SafetyConfig,
    s: VesselState,
    thrust: tuple[float, float],
    circles: Sequence[TargetState],
    m: Manoeuvre,
    lead: tuple[float, float, float] | None = None,
) -> float:
    """The least margin (m) to any circle of manoeuvre `m` flown from `s`, the thrusters
    making `thrust` (tau_x, tau_psi) now; with `lead` = (tau_x, tau_psi, t) that command is
    held for t seconds first. Negative: not checked (it enters a circle, or, from where
    it has got to when it settles or at `backup_horizon_s`, holding its velocity would).

    The manoeuvre is flown as the controller flies it, its commands computed with the
    nominal model `p`, on each plant of `models(p, backup_mismatch)`: the least margin
    over them (the first negative one ends the check).
    """
    worst = math.inf
    fly = _flying(cfg)
    near = _Circles.around(s, circles)
    for plant in _plants(p, cfg.backup_mismatch):
        worst = min(worst, _check_on(p, plant, cfg, fly, s, thrust, near, m, lead))
        if worst < 0.0:
            break
    return worst


class _Circles(NamedTuple):
    """The circles of a check with what prunes them: (gap now, circle) nearest first, the
    fastest target's speed (m/s) and the least radius (m)."""

    by_gap: list[tuple[float, TargetState]]
    fastest: float
    least_radius: float

    @staticmethod
    def around(s: VesselState, circles: Sequence[TargetState]) -> _Circles:
        gaps = [(math.hypot(s.x - tg.x, s.y - tg.y) - tg.radius, tg) for tg in circles]
        gaps.sort(key=lambda gap: gap[0])
        return _Circles(
            gaps,
            max((math.hypot(tg.vx, tg.vy) for tg in circles), default=0.0),
            min((tg.radius for tg in circles), default=math.inf),
        )


def _check_on(
    p: VesselParams,
    plant: _Plant,
    cfg: SafetyConfig,
    fly: SafetyConfig,
    s: VesselState,
    thrust: tuple[float, float],
    near: _Circles,
    m: Manoeuvre,
    lead: tuple[float, float, float] | None,
) -> float:
    """`check` on one plant: the commands from model `p` (the heading stage with settings
    `fly`), the motion from `plant`, against the circles of `near`.

    Euler steps of `backup_step_s` (the lead in one step); the distance between two
    samples can dip below the sampled ones by at most (relative speed x step)^2 / (8 r),
    which is charged to the margin. The circles grow by `backup_growth_mps` per second
    of prediction (the settled part is charged at its start): a prediction s seconds
    ahead is trusted to that much, so the manoeuvre checked one step earlier is still
    checked from where the boat really got to, unless the model was off by more.

    A circle's gap at time t is at least its gap now less the path the boat has flown,
    the fastest target's travel, the growth and the largest sampling dip: once that is no
    less than the margin so far, neither is this circle's gap nor any farther one's, and
    the step stops looking (the same margin, to the bit, at a cost in the circles near).
    """
    lag = p.thruster_time_constant_s
    dt = cfg.backup_step_s
    growth = cfg.backup_growth_mps
    params, (gxu, gxv, gxr), (gpu, gpv, gpr), nominal, full = plant
    x, y, psi, u, v, r = s
    zx, zp = thrust
    t = 0.0
    by_gap, fastest, least_radius = near
    worst = by_gap[0][0] if by_gap else math.inf
    flown = 0.0
    steps = math.ceil(cfg.backup_horizon_s / dt)
    axis = _axis(m)
    held = held_speed(p, params, fly.speed_gain, m.speed, full)
    if axis is not None and abs(wrap_angle(axis - psi)) > _MAX_TURN:
        return -math.inf  # the way the boat turns would flip with noise: not a certificate
    w_dt = 1.0 - math.exp(-dt / lag) if lag > 0 else 1.0
    for i in range(-1 if lead is not None else 0, steps):
        free = unforced_rates(params, psi, u, v, r)
        if i < 0:
            assert lead is not None
            cx, cp, step = lead
            w = 1.0 - math.exp(-step / lag) if lag > 0 else 1.0
        else:
            accel = free[3:] if nominal else hydro_accel(p, u, v, r)
            act = _fly(p, fly, m, VesselState(x, y, psi, u, v, r), accel)
            cx, cp, step, w = act.tau_x, act.tau_psi, dt, w_dt
        zx += (cx - zx) * w
        zp += (cp - zp) * w
        vn, ve, _, du, dv, dr = free
        x, y, psi = x + step * vn, y + step * ve, psi + step * r
        u += step * (du + gxu * zx + gpu * zp)
        v += step * (dv + gxv * zx + gpv * zp)
        r += step * (dr + gxr * zx + gpr * zp)
        t += step
        grown = growth * t
        moved = math.hypot(vn, ve) * step  # the boat's displacement is at most its path
        flown += moved
        dip = (moved + fastest * step) ** 2 / (8.0 * least_radius)
        closed = flown + (fastest + growth) * t + dip + _ROUNDING
        for gap_now, tg in by_gap:
            if gap_now - closed >= worst:
                break
            rx, ry = x - (tg.x + tg.vx * t), y - (tg.y + tg.vy * t)
            rel = math.hypot(vn - tg.vx, ve - tg.vy) * step
            gap = math.hypot(rx, ry) - tg.radius - grown - rel * rel / (8.0 * tg.radius)
            if gap < worst:
                worst = gap
        if worst < 0.0:
            return worst
        if i >= 0 and _residual(axis, held, psi, u, v, r) < _SETTLED:
            break
    return min(worst, _terminal(m, held, x, y, psi, u, v, r, t, by_gap, growth))


def _residual(axis: float | None, held: float, psi: float, u: float, v: float, r: float) -> float:
    """How far the boat is from holding a manoeuvre's velocity (m/s): bow on `axis` (None:
    a brake) at surge speed `held` (`held_speed`). The velocity error in the body frame,
    plus the speed times the heading still to turn and the turn the yaw rate still sweeps
    (|r| x `_SETTLE_TIME_S`)."""
    if axis is None:
        return math.hypot(u, v)
    turn = abs(wrap_angle(axis - psi)) + abs(r) * _SETTLE_TIME_S
    return math.hypot(u - held, v) + abs(held) * turn


def _terminal(
    m: Manoeuvre,
    held: float,
    x: float,
    y: float,
    psi: float,
    u: float,
    v: float,
    r: float,
    t: float,
    by_gap: Sequence[tuple[float, TargetState]],
    growth: float,
) -> float:
    """The least margin from time t on, the boat holding the manoeuvre's velocity (surge
    speed `held` along the bow, NED) against each target's constant velocity (the circles
    of `_Circles.by_gap`): the closest approach less the circle, the growth to t, and
    `_SETTLE_TIME_S` x the residual (the most the remaining transient can move the boat, at
    the model's slowest velocity time constant). Continuous in the state, so a margin does
    not jump where a manoeuvre is judged settled."""
    if m.course is None:
        hx = hy = 0.0
    else:  # the held velocity, NED: the course's, made bow or stern first
        hx, hy = abs(held) * math.cos(m.course), abs(held) * math.sin(m.course)
    slack = _SETTLE_TIME_S * _residual(_axis(m), held, psi, u, v, r) + growth * t
    worst = math.inf
    for _, tg in by_gap:
        rx, ry = x - (tg.x + tg.vx * t), y - (tg.y + tg.vy * t)
        cpa = _closest_approach(rx, ry, hx - tg.vx, hy - tg.vy)
        worst = min(worst, cpa - tg.radius - slack)
    return worst


def best(
    p: VesselParams,
    cfg: SafetyConfig,
    s: VesselState,
    thrust: tuple[float, float],
    circles: Sequence[TargetState],
    family: Sequence[Manoeuvre],
    lead: tuple[float, float, float] | None = None,
    spare: float = 0.0,
) -> Check:
    """The first manoeuvre checked with `spare` (m) to spare, the brake first and then by
    the turn each needs (the cheapest to check, and the least disruptive); when none is,
    the one with the largest margin."""

    def turn(m: Manoeuvre) -> float:  # -cos of the turn: in the order of the turn's size
        axis = _axis(m)
        return -2.0 if axis is None else -math.cos(axis - s.psi)

    order = sorted(range(len(family)), key=lambda i: turn(family[i]))
    top = Check(-math.inf, order[0])
    for i in order:
        margin = check(p, cfg, s, thrust, circles, family[i], lead)
        if margin >= spare:
            return Check(margin, i)
        if margin > top.margin:
            top = Check(margin, i)
    return top


def escape_exists(
    p: VesselParams,
    cfg: SafetyConfig,
    s: VesselState,
    targets: Sequence[TargetState],
) -> bool:
    """The coverage condition: from `s` (thrust at rest) some manoeuvre is checked against
    `targets` (their r_min and declared sigma). Checkable before a scenario runs; the
    layer's guarantee starts from it."""
    circles = backup_circles(cfg, targets)
    return best(p, cfg, s, (0.0, 0.0), circles, manoeuvres(cfg)).margin >= 0.0
