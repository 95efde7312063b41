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

The search over manoeuvres and plants (`_search`) is a `jit.kernel`: written once here in
plain floats, compiled by numba when the `fast` extra is installed, run as Python when
it is not. Margins may differ in the last bit (numba's hypot is the C library's,
Python's its own), so the two make the same decisions except where a value lies within
a bit of a threshold.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from functools import lru_cache
from typing import NamedTuple

import numpy as np

from usv_companion.control.allocation import Actuation, Limits, actuate, actuated, limits
from usv_companion.control.barrier import TargetState
from usv_companion.control.robust import (
    HeadingLaw,
    SafetyConfig,
    heading_command,
    heading_law,
    heading_stage,
)
from usv_companion.jit import available, jitable, kernel
from usv_companion.model import (
    Coefficients,
    VesselParams,
    VesselState,
    derivative,
    rates,
    steady_surge_speed,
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


def _fly(p: VesselParams, fly: SafetyConfig, m: Manoeuvre, s: VesselState) -> Actuation:
    """The actuation of manoeuvre `m` at `s` by the heading stage with settings `fly`
    (`_flying`)."""
    axis = _axis(m)
    tau_x, tau_psi = heading_stage(p, fly, s, m.speed, 0.0, s.psi if axis is None else axis, 0.0)
    return actuate(p, tau_x, tau_psi)


def manoeuvre_input(p: VesselParams, cfg: SafetyConfig, m: Manoeuvre, s: VesselState) -> Actuation:
    """The actuation of manoeuvre `m` at state `s`, within the actuator limits (a brake
    demands the present heading: it damps the yaw rate)."""
    return _fly(p, _flying(cfg), m, s)


@jitable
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
    (a brake brakes at the thrusters' limit, not at the tracking's gentle rate) and its
    turn limit `backup_lateral_accel_mps2`."""
    return replace(
        cfg, speed_gain=cfg.backup_speed_gain, lateral_accel_mps2=cfg.backup_lateral_accel_mps2
    )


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


def _full_speed(p: VesselParams, plant: VesselParams) -> float:
    """The surge speed (m/s) `plant` settles at under the largest surge force model `p`
    commands (the thrusters' limit)."""
    return steady_surge_speed(plant, actuate(p, math.inf, 0.0).tau_x)


def held_speed(p: VesselParams, plant: VesselParams, gain: float, speed: float) -> float:
    """The surge speed (m/s) at which a manoeuvre demanding `speed` settles on `plant`,
    flown by the heading stage with model `p` and speed gain `gain`: in straight running
    the stage commands tau_x = m11 gain (speed - u) + d(u), with d the surge drag (59) of
    `p`, and the plant settles where that equals its own drag, or, if the command reaches
    the thrusters' limit first, where the limit does. `speed` itself on `p`; on a plant
    with less drag a little faster, with more a little slower (10 % of drag at 2.5 m/s is
    0.15 m/s, more than `_SETTLED`).
    """
    return _held(p.m11 * gain, _drag_gap(p, plant, _full_speed(p, plant)), speed)


#: How a plant's surge drag differs from the model's (`_drag_gap`): the quadratic
#: coefficients' difference, the plant's and the model's linear coefficients, and the
#: plant's surge speed at the thrusters' limit.
_DragGap = tuple[float, float, float, float]


def _drag_gap(p: VesselParams, plant: VesselParams, full: float) -> _DragGap:
    return plant.drag_u_quad - p.drag_u_quad, plant.drag_u_lin, p.drag_u_lin, full


@jitable
def _held(mk: float, gap: _DragGap, speed: float) -> float:
    """`held_speed` with mk = m11 x gain and the plant's `_drag_gap`."""
    quad, plant_lin, model_lin, full = gap
    lin = mk + plant_lin - model_lin
    demand = abs(speed)  # the drag is odd in u: solve bow first, then restore the sign
    # the first u >= 0 where mk (u - demand) + (plant's drag - p's drag)(u) = 0, in its
    # stable form; none (less drag than the command makes up for): the limit is reached
    disc = lin * lin + 4.0 * quad * mk * demand
    held = 2.0 * mk * demand / (lin + math.sqrt(disc)) if lin > 0.0 and disc >= 0.0 else full
    return math.copysign(min(held, full), speed)


#: A flight's model and settings (`_Setup`): the model's coefficients, actuator limits,
#: thruster time constant, heading-stage constants, m11 x the speed gain (`_held`),
#: Euler step, steps and growth.
_Flight = tuple[Coefficients, Limits, float, HeadingLaw, float, float, int, float]
#: A plant as a flight needs it (`_motion`): coefficients, input columns, whether it is
#: the model, and its `_drag_gap`.
_Motion = tuple[
    Coefficients, tuple[float, float, float], tuple[float, float, float], bool, _DragGap
]


#: Circle rows (`_Circles.rows`): gap now, x, y, vx, vy, radius.
_Rows = list[tuple[float, float, float, float, float, float]] | np.ndarray
#: Where a flight starts: the state, the thrust (tau_x, tau_psi) the thrusters make,
#: whether a lead is held first, and the lead (tau_x, tau_psi, t).
_Start = tuple[
    tuple[float, float, float, float, float, float], tuple[float, float], bool,
    tuple[float, float, float],
]  # fmt: skip
#: The circles as a flight takes them (`_Circles`): rows, fastest speed, least radius.
_Near = tuple[_Rows, float, float]


class _Setup(NamedTuple):
    """What every check with model `p` and settings `cfg` shares (`_setup`)."""

    flight: _Flight
    plants: tuple[_Motion, ...]


def _floats(values: Sequence[float]) -> tuple[float, ...]:
    return tuple(float(value) for value in values)


@lru_cache(maxsize=64)
def _setup(p: VesselParams, cfg: SafetyConfig) -> _Setup:
    """Every number a float (a setting read as an integer would compile the kernel again)."""
    fly = _flying(cfg)
    dt = float(cfg.backup_step_s)
    flight = (
        Coefficients(*_floats(p.coefficients)), _floats(limits(p)),
        float(p.thruster_time_constant_s), _floats(heading_law(p, fly)),
        float(p.m11 * fly.speed_gain), dt, math.ceil(cfg.backup_horizon_s / dt),
        float(cfg.backup_growth_mps),
    )  # fmt: skip
    plants = tuple(_motion(p, plant) for plant in models(p, cfg.backup_mismatch))
    return _Setup(flight, plants)  # type: ignore[arg-type]


def _motion(p: VesselParams, plant: VesselParams) -> _Motion:
    """`plant` as a flight needs it, with model `p`: its input columns are its rates at
    rest under a unit tau_x and a unit tau_psi (eq. 15 is affine in the input)."""
    per_tau_x, per_tau_psi = (
        _floats(derivative(plant, VesselState(0, 0, 0, 0, 0, 0), *unit)[3:])
        for unit in ((1.0, 0.0), (0.0, 1.0))
    )
    return (
        Coefficients(*_floats(plant.coefficients)), per_tau_x, per_tau_psi, plant is p,
        _floats(_drag_gap(p, plant, _full_speed(p, plant))),
    )  # type: ignore[return-value]  # fmt: skip


@lru_cache(maxsize=1)
def warm_up() -> None:
    """Compile the check's kernel now (`jit.py`), for one plant and for five: the first
    call of a compiled kernel takes seconds, so a controller calls this when it is built,
    not in its loop. Nothing to do without numba."""
    cfg = SafetyConfig()
    s = VesselState(0.0, 0.0, 0.0, 1.0, 0.0, 0.0)
    circle = [TargetState(20.0, 0.0, 0.0, 0.0, 5.0)]
    for mismatch in (0.0, 0.1):
        best(VesselParams(), replace(cfg, backup_mismatch=mismatch), s, (0.0, 0.0), circle,
             manoeuvres(cfg))  # fmt: skip


class _Family(NamedTuple):
    """Manoeuvres as the search takes them: whether each is a brake, its course (0 for a
    brake), signed bow speed and bow axis (`_axis`; 0 for a brake); arrays when the
    kernel is compiled."""

    brake: list[bool] | np.ndarray
    course: list[float] | np.ndarray
    speed: list[float] | np.ndarray
    axis: list[float] | np.ndarray

    @staticmethod
    @lru_cache(maxsize=64)
    def of(family: tuple[Manoeuvre, ...]) -> _Family:
        columns = (
            [m.course is None for m in family],
            [0.0 if m.course is None else float(m.course) for m in family],
            [float(m.speed) for m in family],
            [0.0 if (a := _axis(m)) is None else a for m in family],
        )
        if available():
            return _Family(*(np.array(c) for c in columns))
        return _Family(*columns)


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
    return _searched(p, cfg, s, thrust, circles, (m,), lead, -math.inf).margin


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
    return _searched(p, cfg, s, thrust, circles, tuple(family), lead, spare)


def _searched(
    p: VesselParams,
    cfg: SafetyConfig,
    s: VesselState,
    thrust: tuple[float, float],
    circles: Sequence[TargetState],
    family: tuple[Manoeuvre, ...],
    lead: tuple[float, float, float] | None,
    spare: float,
) -> Check:
    """`best` with every argument made the plain floats, tuples and arrays `_search`
    takes (the same types at every call: a compiled kernel is not compiled again)."""
    if not family:
        raise ValueError("no manoeuvre to check")
    numbers = (*s, *thrust, *(lead or ()), *(v for tg in circles for v in tg[:5]))
    if not all(math.isfinite(x) for x in numbers):
        return Check(-math.inf, 0)  # nothing is checked from a state nobody knows
    setup, near = _setup(p, cfg), _Circles.around(s, circles)
    lead_of = (0.0, 0.0, 0.0) if lead is None else tuple(float(x) for x in lead)
    start = (
        tuple(float(x) for x in s), (float(thrust[0]), float(thrust[1])), lead is not None,
        lead_of,
    )  # fmt: skip
    margin, index = _search(
        setup.flight, setup.plants, _Family.of(family), start, tuple(near), float(spare)
    )
    return Check(margin, int(index))


class _Circles(NamedTuple):
    """The circles of a check with what prunes them: rows (gap now, x, y, vx, vy, radius)
    nearest first (an array when the kernel is compiled), the fastest target's speed (m/s)
    and the least radius (m)."""

    rows: _Rows
    fastest: float
    least_radius: float

    @staticmethod
    def around(s: VesselState, circles: Sequence[TargetState]) -> _Circles:
        rows = [
            (math.hypot(s.x - tg.x, s.y - tg.y) - tg.radius, tg.x, tg.y, tg.vx, tg.vy, tg.radius)
            for tg in circles
        ]
        rows.sort(key=lambda row: row[0])
        return _Circles(
            np.array(rows, dtype=float).reshape(-1, 6) if available() else rows,
            float(max((math.hypot(tg.vx, tg.vy) for tg in circles), default=0.0)),
            float(min((tg.radius for tg in circles), default=math.inf)),
        )


@kernel
def _search(
    flight: _Flight,
    plants: tuple[_Motion, ...],
    family: _Family,
    start: _Start,
    near: _Near,
    spare: float,
) -> tuple[float, int]:
    """`best`: (margin, index) of the first manoeuvre of `family` whose margin on every
    plant is at least `spare`, tried in the order of the turn each needs (a brake first),
    else of the one with the largest margin. A course manoeuvre that needs a turn larger
    than `_MAX_TURN` is not checked (margin -inf): near a half turn the side the boat
    turns to would flip with noise."""
    brakes, courses, speeds, axes = family
    psi = start[0][2]
    keys = np.empty(len(brakes))
    for i in range(len(brakes)):  # -cos of the turn: in the order of the turn's size
        keys[i] = -2.0 if brakes[i] else -math.cos(axes[i] - psi)
    order = np.argsort(keys, kind="mergesort")
    top_margin, top_index = -math.inf, order[0]
    for i in order:
        margin = -math.inf
        if brakes[i] or abs(wrap_angle(axes[i] - psi)) <= _MAX_TURN:
            margin = math.inf
            for plant in plants:
                margin = min(
                    margin,
                    _flight(flight, plant, brakes[i], courses[i], speeds[i], axes[i], start, near),
                )
                if margin < 0.0:
                    break
        if margin >= spare:
            return margin, i
        if margin > top_margin:
            top_margin, top_index = margin, i
    return top_margin, top_index


@jitable
def _flight(
    flight: _Flight,
    motion: _Motion,
    brake: bool,
    course: float,
    speed: float,
    axis: float,
    start: _Start,
    near: _Near,
) -> float:
    """`check` on one plant (`motion`): the commands from the model of `flight` (the
    heading stage holding `axis`, or the present heading for a `brake`, at signed bow
    speed `speed`: `course` bow or stern first), the motion from the plant, from `start`
    (the state, the thrust the thrusters make now, and a lead (tau_x, tau_psi, t) held
    first if there is one) against the circles of `near`. Settled, the plant holds
    `_held`'s speed.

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
    model, lim, lag, law, mk, dt, steps, growth = flight
    plant, (gxu, gxv, gxr), (gpu, gpv, gpr), nominal, drag_gap = motion
    (x, y, psi, u, v, r), (zx, zp), has_lead, lead = start
    rows, fastest, least_radius = near
    held = _held(mk, drag_gap, speed)
    t = 0.0
    worst = rows[0][0] if len(rows) > 0 else math.inf
    flown = 0.0
    w_dt = 1.0 - math.exp(-dt / lag) if lag > 0 else 1.0
    for i in range(-1 if has_lead else 0, steps):
        free = rates(plant, math.cos(psi), math.sin(psi), u, v, r, 0.0, 0.0)
        if i < 0:
            cx, cp, step = lead
            w = 1.0 - math.exp(-step / lag) if lag > 0 else 1.0
        else:
            f = free if nominal else rates(model, 1.0, 0.0, u, v, r, 0.0, 0.0)
            tau_x, tau_psi = heading_command(
                law, psi, u, r, f[3], f[5], speed, 0.0, psi if brake else axis, 0.0
            )
            cx, cp, _, _ = actuated(lim, tau_x, tau_psi)
            step, w = dt, w_dt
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
        reach = moved + fastest * step
        dip = reach * reach / (8.0 * least_radius)
        closed = flown + (fastest + growth) * t + dip + _ROUNDING
        for k in range(len(rows)):
            row = rows[k]  # gap now, x, y, vx, vy, radius
            if row[0] - closed >= worst:
                break
            tvx, tvy, radius = row[3], row[4], row[5]
            rx, ry = x - (row[1] + tvx * t), y - (row[2] + tvy * t)
            rel = math.hypot(vn - tvx, ve - tvy) * step
            gap = math.hypot(rx, ry) - radius - grown - rel * rel / (8.0 * radius)
            if gap < worst:
                worst = gap
        if worst < 0.0:
            return worst
        if i >= 0 and _residual(brake, axis, held, psi, u, v, r) < _SETTLED:
            break
    return min(worst, _terminal(brake, course, axis, held, x, y, psi, u, v, r, t, rows, growth))


@jitable
def _residual(
    brake: bool, axis: float, held: float, psi: float, u: float, v: float, r: float
) -> float:
    """How far the boat is from holding a manoeuvre's velocity (m/s): bow on `axis` (or a
    `brake`) at surge speed `held` (`held_speed`). The velocity error in the body frame,
    plus the speed times the heading still to turn and the turn the yaw rate still sweeps
    (|r| x `_SETTLE_TIME_S`)."""
    if brake:
        return math.hypot(u, v)
    turn = abs(wrap_angle(axis - psi)) + abs(r) * _SETTLE_TIME_S
    return math.hypot(u - held, v) + abs(held) * turn


@jitable
def _terminal(
    brake: bool,
    course: float,
    axis: float,
    held: float,
    x: float,
    y: float,
    psi: float,
    u: float,
    v: float,
    r: float,
    t: float,
    rows: _Rows,
    growth: float,
) -> float:
    """The least margin from time t on, the boat holding the manoeuvre's velocity (surge
    speed `held` along the bow on `axis`: |held| along `course`, NED) against each
    target's constant velocity (the circles `rows` of `_Circles`): the closest approach
    less the circle, the growth to t, and `_SETTLE_TIME_S` x the residual (the most the
    remaining transient can move the boat, at the model's slowest velocity time
    constant). Continuous in the state, so a margin does not jump where a manoeuvre is
    judged settled."""
    if brake:
        hx = hy = 0.0
    else:  # the held velocity, NED: the course's, made bow or stern first
        hx, hy = abs(held) * math.cos(course), abs(held) * math.sin(course)
    slack = _SETTLE_TIME_S * _residual(brake, axis, held, psi, u, v, r) + growth * t
    worst = math.inf
    for k in range(len(rows)):
        row = rows[k]  # gap now, x, y, vx, vy, radius
        tvx, tvy = row[3], row[4]
        rx, ry = x - (row[1] + tvx * t), y - (row[2] + tvy * t)
        cpa = _closest_approach(rx, ry, hx - tvx, hy - tvy)
        worst = min(worst, cpa - row[5] - slack)
    return worst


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
