"""The flight of a backup manoeuvre: the inner loop of the backup layer's check (`backup`).

`search` tries a family of manoeuvres on each plant; `_flight` flies one on one plant and
charges what the sampling and the prediction cannot see to its margin; `_terminal` is the
closest approach that follows, holding the settled velocity (the convexity argument of
`backup`'s docstring).

The search over manoeuvres and plants (`search`) is a `jit.kernel`: written once here in
plain floats, compiled by numba when the `fast` extra is installed, run as Python when
it is not. Margins may differ in the last bit (numba's hypot is the C library's,
Python's its own), so the two make the same decisions except where a value lies within
a bit of a threshold.
"""

from __future__ import annotations

import math

import numpy as np

from usv_companion.control.allocation import actuated
from usv_companion.control.robust import heading_command
from usv_companion.jit import jitable, kernel
from usv_companion.model import rates, wrap_angle

#: Manoeuvres as `search` takes them (`backup._columns`): whether each is a brake, its
#: course, signed bow speed and bow axis; arrays when the kernel is compiled.
Columns = tuple[
    list[bool] | np.ndarray, list[float] | np.ndarray, list[float] | np.ndarray,
    list[float] | np.ndarray,
]  # fmt: skip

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


#: How a plant's surge drag differs from the model's (`_drag_gap`): the quadratic
#: coefficients' difference, the plant's and the model's linear coefficients, and the
#: plant's surge speed at the thrusters' limit.
DragGap = tuple[float, float, float, float]


#: The numbers every flight of one check shares (`backup._setup`), in one flat sequence (an
#: array when the kernel is compiled, a list when it runs as Python): numba unboxes an
#: array at once, where the nested tuples of the same 161 numbers cost it some 20 µs a call
#: with cold caches (issue 26). First the flight's: the model's coefficients
#: (`model.Coefficients`, in their order), the actuator limits (`allocation.limits`), the
#: thruster time constant, the heading stage's constants (`robust.heading_law`), m11 x the
#: speed gain (`settled_speed`), the Euler step, the number of steps and the growth; then a
#: row of `PLANT_SIZE` per plant: its coefficients, its rates at rest under a unit tau_x and
#: under a unit tau_psi, 1.0 if it is the model itself (else 0.0), and its `_drag_gap`.
Constants = list[float] | np.ndarray
_MODEL, _LIMITS, _LAG, _LAW, _MK, _DT, _STEPS, _GROWTH = 0, 15, 19, 20, 27, 28, 29, 30
FLIGHT_SIZE = 31
_COEFFICIENTS, _PER_TAU_X, _PER_TAU_PSI, _NOMINAL, _DRAG_GAP = 0, 15, 18, 21, 22
PLANT_SIZE = 26


#: Circle rows (`backup._near`): gap now, x, y, vx, vy, radius.
Rows = list[tuple[float, float, float, float, float, float]] | np.ndarray
#: Where a flight starts: the state, the thrust (tau_x, tau_psi) the thrusters make,
#: whether a lead is held first, and the lead (tau_x, tau_psi, t).
Start = tuple[
    tuple[float, float, float, float, float, float], tuple[float, float], bool,
    tuple[float, float, float],
]  # fmt: skip
#: The circles as a flight takes them (`backup._near`): rows, fastest speed, least radius.
Near = tuple[Rows, float, float]


@jitable
def closest_approach(px: float, py: float, vx: float, vy: float) -> float:
    """The least future distance of a point at relative position p moving at relative
    velocity v (both constant): |p| if it is opening, else the miss distance."""
    along = px * vx + py * vy
    if along >= 0.0:
        return math.hypot(px, py)
    return abs(px * vy - py * vx) / math.hypot(vx, vy)


@jitable
def settled_speed(mk: float, gap: DragGap | Constants, speed: float) -> float:
    """`held_speed` with mk = m11 x gain and the plant's `_drag_gap`."""
    quad, plant_lin, model_lin, full = gap
    lin = mk + plant_lin - model_lin
    demand = abs(speed)  # the drag is odd in u: solve bow first, then restore the sign
    # the first u >= 0 where mk (u - demand) + (plant's drag - p's drag)(u) = 0, in its
    # stable form; none (less drag than the command makes up for): the limit is reached
    disc = lin * lin + 4.0 * quad * mk * demand
    held = 2.0 * mk * demand / (lin + math.sqrt(disc)) if lin > 0.0 and disc >= 0.0 else full
    return math.copysign(min(held, full), speed)


@kernel
def search(
    constants: Constants,
    family: Columns,
    start: Start,
    near: Near,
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
    plants = (len(constants) - FLIGHT_SIZE) // PLANT_SIZE
    for i in order:
        margin = -math.inf
        if brakes[i] or abs(wrap_angle(axes[i] - psi)) <= _MAX_TURN:
            margin = math.inf
            for j in range(plants):
                at = FLIGHT_SIZE + j * PLANT_SIZE
                margin = min(
                    margin,
                    _flight(constants, at, brakes[i], courses[i], speeds[i], axes[i], start, near),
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
    constants: Constants,
    at: int,
    brake: bool,
    course: float,
    speed: float,
    axis: float,
    start: Start,
    near: Near,
) -> float:
    """`check` on the plant whose row starts at `at` in `constants`: the commands from the
    model (the heading stage holding `axis`, or the present heading for a `brake`, at
    signed bow speed `speed`: `course` bow or stern first), the motion from the plant, from `start`
    (the state, the thrust the thrusters make now, and a lead (tau_x, tau_psi, t) held
    first if there is one) against the circles of `near`. Settled, the plant holds
    `settled_speed`'s speed.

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
    model, lim, law = constants[_MODEL:_LIMITS], constants[_LIMITS:_LAG], constants[_LAW:_MK]
    lag, mk, dt = constants[_LAG], constants[_MK], constants[_DT]
    steps, growth = int(constants[_STEPS]), constants[_GROWTH]
    plant = constants[at + _COEFFICIENTS : at + _PER_TAU_X]
    gxu, gxv, gxr = constants[at + _PER_TAU_X : at + _PER_TAU_PSI]
    gpu, gpv, gpr = constants[at + _PER_TAU_PSI : at + _NOMINAL]
    nominal = constants[at + _NOMINAL] != 0.0
    drag_gap = constants[at + _DRAG_GAP : at + PLANT_SIZE]
    (x, y, psi, u, v, r), (zx, zp), has_lead, lead = start
    rows, fastest, least_radius = near
    held = settled_speed(mk, drag_gap, speed)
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
    rows: Rows,
    growth: float,
) -> float:
    """The least margin from time t on, the boat holding the manoeuvre's velocity (surge
    speed `held` along the bow on `axis`: |held| along `course`, NED) against each
    target's constant velocity (the circles `rows` of `backup._near`): the closest approach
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
        cpa = closest_approach(rx, ry, hx - tvx, hy - tvy)
        worst = min(worst, cpa - row[5] - slack)
    return worst
