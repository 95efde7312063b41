"""The look-ahead nominal stage: the plan detoured round each predicted circle (issue 27).

The paper's tracking command (23)-(24) follows x_d(t) of (58) or Table I, and the filter
(4)-(8) on the barrier (34) bends it only once the boat is at the boundary; the boat is
then held back and turns round to regain its plan. This stage gives the tracking command
a reference x_r(t) that already goes round every circle it can see, so that (23)-(24) are
applied to x_r and xdot_r instead of x_d and xdot_d. It is nominal only: the filter, the
guard and the backup layer of the robust mode see its command as they see the plan's
(docs/SAFETY.md, "Looking ahead").

Geometry, per target, in the target's frame (constant velocity v_0, as the filter's
dB/dx0~ . xdot_0 term of (35) assumes): the plan point relative to the target,
q = x_d - x_0, moves with w = xdot_d - v_0. Along the line through q with direction w,
a = q . w/|w| is the signed distance to the closest approach and b the line's offset
from the target on the side the detour takes. The detour leaves that line on a fillet
arc of radius `fillet` tangent to it, runs on the circle of radius R round the target,
and rejoins the line on a second fillet: a C^1 curve, the graph of l(a) >= 0 with

    l = R - b at a = 0,  l = 0 for |a| >= a_1,  a_1^2 = (R - b)(R + b + 2 fillet).

The reference is x_r = x_d + l(a) n, n the unit normal of w on the detour's side; its
velocity xdot_r = xdot_d + d/dt (l n) is exact (the plan's acceleration gives the
turning of w). The deviation from the plan is l, at most R - b: the least any path that
keeps R can have where the plan passes b from the target's centre. The side: the one the
relative line already passes on, biased astern of a moving target and towards the side
the boat already is on, so that a line through the centre (Case B) does not flip with
noise.

Several targets: the detours are composed in turn, in the order in which the plan meets
them. The k-th is built on the line through the reference the ones before it made,
x_d + o (o their summed offsets), in the direction of w_k: a and b are those of q_k + o,
so a target whose circle an earlier detour already cleared adds only what is missing.
Where the circles lie on one side of one straight relative line (stationary targets on a
straight plan), l_1 + l_2(a, b_2 + l_1) >= max(l_1, l_2) since b + l(a, b) grows with b:
every circle is kept, and the largest deviation is the largest single detour's, not the
sum of the detours (adding the offsets, up to 2a9397f, went round two neighbouring
buoys by that sum). Of a shift towards a target's circle (the detours push opposite
ways) only `_TOWARDS_M` / 2 is counted: composing it in full would let the later detour
undo the earlier one (built on a line pushed past its centre, it is the detour from the
far side, up to R + fillet / 2), so the two share the shortfall instead, each cut by the
other's fillet where they overlap, as when the offsets were added. The velocity stays the
exact derivative: each stage's a, b and their rates are those of q_k + o, with o's rate
from the stages before it. The order (the time to the plan's closest approach to each
target, then the position) makes the reference a function of the set of targets, not
of the order of the list; on a straight plan these times all fall at 1 s/s and the order
never changes, on a bend it changes where two targets are met at the same instant.

Pure: the plan point, the boat's position and the predicted targets in, the reference
out; no clock, no state.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

from usv_companion.control.barrier import TargetState
from usv_companion.control.trajectory import TrajectoryPoint

#: Below this relative speed (m/s) the line of relative motion has no direction: the
#: target moves with the plan, and no detour is made round it.
_MIN_RELATIVE_SPEED = 1e-3

#: How much of an earlier detour's shift towards a target's circle its own detour is built
#: on, at most (m): half of this, reached through a quadratic ramp over this much shift.
_TOWARDS_M = 1.0


def profile(a: float, b: float, radius: float, fillet: float) -> tuple[float, float, float]:
    """(l, dl/da, dl/db): the detour's offset from the relative line at signed distance a
    past the closest approach, for a line passing b from the centre of a circle of
    `radius`, the fillets of radius `fillet`.

    Fillet, circle, fillet; l = 0 outside |a| < a_1. C^1 in a: the fillet and the circle
    meet on the line joining their centres, with the same tangent. A line passing more
    than half a fillet beyond the centre (b < -fillet / 2: the side is the boat's, not
    the line's) is detoured as if it passed there (dl/db = 0): with b <= -fillet the
    construction has no joint.
    """
    held = b < -0.5 * fillet
    if held:
        b = -0.5 * fillet
    if b >= radius:
        return 0.0, 0.0, 0.0
    a1 = math.sqrt((radius - b) * (radius + b + 2.0 * fillet))
    if abs(a) >= a1:
        return 0.0, 0.0, 0.0
    joint = a1 * radius / (radius + fillet)
    if abs(a) <= joint:
        root = math.sqrt(radius * radius - a * a)
        return root - b, -a / root, 0.0 if held else -1.0
    side = 1.0 if a > 0 else -1.0
    u = a - side * a1
    root = math.sqrt(max(fillet * fillet - u * u, 1e-18))
    slope = u / root
    return fillet - root, slope, 0.0 if held else slope * side * (b + fillet) / a1


class _Frame(NamedTuple):
    """One target's constant-velocity frame at this instant, first the time until the
    plan's closest approach to it and the plan point relative to it (qx, qy), so that
    frames sort in the order the plan meets the targets, then by position; then the
    line's a and b_+, the unit tangent (tx, ty) and normal (nx, ny) of the plan's relative
    velocity w, |w|, the rate at which w turns (rad/s), the detour's side (+-1 along n)
    and its radius."""

    meets_in: float
    qx: float
    qy: float
    a: float
    b_plus: float
    tx: float
    ty: float
    nx: float
    ny: float
    speed: float
    turn: float
    side: float
    radius: float


def _frame(
    d: TrajectoryPoint, x: float, y: float, tg: TargetState, clearance: float, astern_bias_s: float
) -> _Frame | None:
    """The frame of target `tg` for the plan point `d`, the boat at (x, y); None for a
    target that moves with the plan."""
    wx, wy = d.vx - tg.vx, d.vy - tg.vy
    speed = math.hypot(wx, wy)
    if speed < _MIN_RELATIVE_SPEED:
        return None
    tx, ty = wx / speed, wy / speed
    nx, ny = -ty, tx
    qx, qy = d.x - tg.x, d.y - tg.y
    a = qx * tx + qy * ty
    b_plus = qx * nx + qy * ny
    score = b_plus + (x - d.x) * nx + (y - d.y) * ny - astern_bias_s * (tg.vx * nx + tg.vy * ny)
    return _Frame(
        -a / speed, qx, qy, a, b_plus, tx, ty, nx, ny, speed, (nx * d.ax + ny * d.ay) / speed,
        1.0 if score >= 0.0 else -1.0, tg.radius + clearance,
    )  # fmt: skip


def _counted(c: float) -> tuple[float, float]:
    """(phi(c), phi'(c)): how much of the shift c of the reference so far, along a
    target's detour direction, its detour is built on. All of a shift away from the
    circle (c >= 0); of a shift towards it, at most `_TOWARDS_M` / 2, through a quadratic
    ramp so that the reference's velocity stays continuous."""
    if c >= 0.0:
        return c, 1.0
    if c <= -_TOWARDS_M:
        return -0.5 * _TOWARDS_M, 0.0
    return c + c * c / (2.0 * _TOWARDS_M), 1.0 + c / _TOWARDS_M


def detour(
    d: TrajectoryPoint,
    x: float,
    y: float,
    targets: Sequence[TargetState],
    clearance: float,
    fillet: float,
    astern_bias_s: float,
) -> TrajectoryPoint:
    """The plan point `d` moved onto the detour round every target of `targets`, each
    kept at its radius + `clearance`; (x, y) the boat's position.

    The detours are composed in turn, in the order in which the plan meets the targets
    (the time to its closest approach to each, then the position): each is built on the
    line through the reference the ones before it made, in the direction of the plan's
    relative velocity, the part of the earlier shift towards its circle counted only up
    to `_TOWARDS_M` / 2 (`_counted`). The result depends on the set of targets, not on
    the order of the list.

    The returned point's position and velocity are the detour's; its acceleration, which
    the robust mode's tracking command does not read, is the plan's. A side is chosen per
    target by the sign of b_+ + o - astern_bias_s * (v_0 . n_+) (b_+ the offset of the
    plan's relative line, o the boat's offset from the plan, both along n_+, the normal
    of w turned +90 degrees).
    """
    frames = [f for tg in targets if (f := _frame(d, x, y, tg, clearance, astern_bias_s))]
    frames.sort()
    off_x = off_y = vel_x = vel_y = 0.0
    for _, _, _, a_plan, b_plus, tx, ty, nx, ny, speed, turn, side, radius in frames:
        along = off_x * tx + off_y * ty  # the shift of the reference so far, along w
        across = off_x * nx + off_y * ny  # and along n
        shift, shift_rate = _counted(side * across)
        b = side * b_plus + shift
        if abs(b) >= radius:  # the line through the reference so far misses the circle
            continue
        offset, l_a, l_b = profile(a_plan + along, b, radius, fillet)
        if offset == 0.0 and l_a == 0.0:
            continue
        # the rates of a and b: the plan's line turns at `turn`, the shift moves at vel
        a_dot = speed + b_plus * turn + (vel_x * tx + vel_y * ty + turn * across)
        across_dot = vel_x * nx + vel_y * ny - turn * along
        b_dot = side * (-a_plan * turn) + shift_rate * side * across_dot
        l_dot = l_a * a_dot + l_b * b_dot
        off_x += side * offset * nx
        off_y += side * offset * ny
        vel_x += side * (l_dot * nx - offset * turn * tx)  # d/dt (l n), n' = -turn w/|w|
        vel_y += side * (l_dot * ny - offset * turn * ty)
    if off_x == 0.0 and off_y == 0.0 and vel_x == 0.0 and vel_y == 0.0:
        return d
    return d._replace(x=d.x + off_x, y=d.y + off_y, vx=d.vx + vel_x, vy=d.vy + vel_y)
