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

The search over manoeuvres and plants is the compiled kernel of `backup_flight`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from functools import lru_cache
from typing import NamedTuple

import numpy as np

from usv_companion.control.allocation import Actuation, actuate, limits
from usv_companion.control.backup_flight import (
    FLIGHT_SIZE,
    PLANT_SIZE,
    Columns,
    Constants,
    DragGap,
    Near,
    search,
    settled_speed,
)
from usv_companion.control.barrier import TargetState
from usv_companion.control.robust import (
    SafetyConfig,
    heading_law,
    heading_stage,
)
from usv_companion.jit import available
from usv_companion.model import (
    VesselParams,
    VesselState,
    derivative,
    steady_surge_speed,
)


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
        tg.with_radius(tg.radius + k * math.sqrt(nav2 + tg.sigma**2) + cfg.backup_margin_m)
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
    return settled_speed(p.m11 * gain, _drag_gap(p, plant, _full_speed(p, plant)), speed)


def _drag_gap(p: VesselParams, plant: VesselParams, full: float) -> DragGap:
    return plant.drag_u_quad - p.drag_u_quad, plant.drag_u_lin, p.drag_u_lin, full


def _floats(values: Sequence[float]) -> list[float]:
    return [float(value) for value in values]


@lru_cache(maxsize=64)
def _setup(p: VesselParams, cfg: SafetyConfig) -> Constants:
    """The kernel's `Constants` of model `p` and settings `cfg`: every number a float (a
    setting read as an integer would compile the kernel again); an array when the kernel
    is compiled."""
    fly = _flying(cfg)
    dt = float(cfg.backup_step_s)
    constants = [
        *_floats(p.coefficients), *_floats(limits(p)), float(p.thruster_time_constant_s),
        *_floats(heading_law(p, fly)), float(p.m11 * fly.speed_gain), dt,
        float(math.ceil(cfg.backup_horizon_s / dt)), float(cfg.backup_growth_mps),
    ]  # fmt: skip
    if len(constants) != FLIGHT_SIZE:
        raise ValueError(f"a flight has {FLIGHT_SIZE} constants, not {len(constants)}")
    for plant in models(p, cfg.backup_mismatch):
        constants += _motion(p, plant)
    return np.array(constants) if available() else constants


def _motion(p: VesselParams, plant: VesselParams) -> list[float]:
    """`plant`'s row of the kernel's constants, with model `p`: its input columns are its
    rates at rest under a unit tau_x and a unit tau_psi (eq. 15 is affine in the input)."""
    per_tau_x, per_tau_psi = (
        _floats(derivative(plant, VesselState(0, 0, 0, 0, 0, 0), *unit)[3:])
        for unit in ((1.0, 0.0), (0.0, 1.0))
    )
    row = [
        *_floats(plant.coefficients), *per_tau_x, *per_tau_psi, float(plant is p),
        *_floats(_drag_gap(p, plant, _full_speed(p, plant))),
    ]  # fmt: skip
    if len(row) != PLANT_SIZE:
        raise ValueError(f"a plant has {PLANT_SIZE} constants, not {len(row)}")
    return row


@lru_cache(maxsize=1)
def warm_up() -> None:
    """Compile the check's kernel now (`jit.py`; one signature, for any number of plants
    and circles): the first call of a compiled kernel takes seconds, so a controller calls
    this when it is built, not in its loop. Nothing to do without numba."""
    cfg = SafetyConfig()
    s = VesselState(0.0, 0.0, 0.0, 1.0, 0.0, 0.0)
    circle = [TargetState(20.0, 0.0, 0.0, 0.0, 5.0)]
    best(VesselParams(), cfg, s, (0.0, 0.0), circle, manoeuvres(cfg))


@lru_cache(maxsize=64)
def _columns(family: tuple[Manoeuvre, ...]) -> Columns:
    """Manoeuvres as the search takes them: whether each is a brake, its course (0 for a
    brake), signed bow speed and bow axis (`_axis`; 0 for a brake); arrays when the
    kernel is compiled. A plain tuple, as every argument of the kernel: numba types a
    named tuple's fields in Python at every call, a plain one in C."""
    columns = (
        [m.course is None for m in family],
        [0.0 if m.course is None else float(m.course) for m in family],
        [float(m.speed) for m in family],
        [0.0 if (a := _axis(m)) is None else a for m in family],
    )
    if available():
        return tuple(np.array(c) for c in columns)  # type: ignore[return-value]
    return columns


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
    """`best` with every argument made the plain floats, tuples and arrays `search`
    takes (the same types at every call: a compiled kernel is not compiled again)."""
    if not family:
        raise ValueError("no manoeuvre to check")
    lead_of = (0.0, 0.0, 0.0) if lead is None else tuple(map(float, lead))
    start = (
        tuple(map(float, s)), (float(thrust[0]), float(thrust[1])), lead is not None,
        lead_of,
    )  # fmt: skip
    near = _near(s, circles)
    if near is None or not all(map(math.isfinite, (*start[0], *start[1], *lead_of))):
        return Check(-math.inf, 0)  # nothing is checked from a state nobody knows
    constants, columns = _prepared(p, cfg, family)
    if not available():
        margin, index = search(constants, columns, start, near, float(spare))
        return Check(margin, int(index))
    rows, fastest, least = near
    held = _ROW_ARRAYS.take(rows)
    try:
        margin, index = search(constants, columns, start, (held[0], fastest, least), float(spare))
    finally:
        _ROW_ARRAYS.give(held)
    return Check(margin, int(index))


def _gap(row: tuple[float, ...]) -> float:
    return row[0]


def _near(s: VesselState, circles: Sequence[TargetState]) -> Near | None:
    """The circles of a check with what prunes them: rows (gap now, x, y, vx, vy, radius)
    nearest first, the fastest target's speed (m/s) and the least radius (m); None if a
    circle's position, velocity or radius is not finite. One pass over the circles: this
    runs at every step."""
    rows = []
    fastest, least = 0.0, math.inf
    for tg in circles:
        tx, ty, tvx, tvy, radius = tg[:5]
        if not all(map(math.isfinite, (tx, ty, tvx, tvy, radius))):
            return None
        rows.append((math.hypot(s.x - tx, s.y - ty) - radius, tx, ty, tvx, tvy, radius))
        fastest, least = max(fastest, math.hypot(tvx, tvy)), min(least, radius)
    rows.sort(key=_gap)
    return rows, fastest, float(least)


#: The last `_prepared`: (p, cfg, family, their constants, their columns).
_last_prepared: list[
    tuple[VesselParams, SafetyConfig, tuple[Manoeuvre, ...], Constants, Columns]
] = []


def _prepared(
    p: VesselParams, cfg: SafetyConfig, family: tuple[Manoeuvre, ...]
) -> tuple[Constants, Columns]:
    """`_setup(p, cfg)` and `_columns(family)`; the last call's again while the same
    objects come (a controller's, every step): their caches hash every field of `p`, `cfg`
    and the family at each call, some 25 µs a step in the service's loop (issue 26)."""
    if _last_prepared:
        last_p, last_cfg, last_family, setup, columns = _last_prepared[0]
        if p is last_p and cfg is last_cfg and family is last_family:
            return setup, columns
    setup, columns = _setup(p, cfg), _columns(family)
    _last_prepared[:] = [(p, cfg, family, setup, columns)]
    return setup, columns


class _RowArrays:
    """The compiled kernel's circle rows, in arrays kept for reuse and written in place
    through a memoryview. Building a new array every step runs numpy's array construction,
    and a step in the service's loop runs with cold caches, where that costs some 50 µs
    (issue 26); a memoryview's stores are the interpreter's own code. A check takes an
    array of its count and gives it back when done, so checks running at once (threads)
    never share one."""

    def __init__(self) -> None:
        self._free: dict[int, list[tuple[np.ndarray, memoryview]]] = {}

    def take(self, rows: Sequence[tuple[float, ...]]) -> tuple[np.ndarray, memoryview]:
        """An array (and its memoryview) of `len(rows)` rows, holding `rows`."""
        try:  # one pop: atomic, so two threads never take the same array
            held = self._free[len(rows)].pop()
        except (KeyError, IndexError):  # a count not seen, or all its arrays in use
            self._free.setdefault(len(rows), [])
            values = np.zeros(6 * len(rows))
            held = (values.reshape(-1, 6), memoryview(values))
        flat, i = held[1], 0
        for row in rows:
            for value in row:
                flat[i] = value
                i += 1
        return held

    def give(self, held: tuple[np.ndarray, memoryview]) -> None:
        """Back for the next check of its count."""
        self._free[len(held[0])].append(held)


_ROW_ARRAYS = _RowArrays()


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
