"""Closed-form 2-D projection onto an intersection of half-planes (a small exact QP).

min ||q - z||^2 subject to a_i . q <= c_i, i = 1..m, in two dimensions. If z is not
feasible, the optimum lies on the line of a constraint that z violates (were it strictly
inside every violated one, a point nearer z would still be feasible); on that line the
feasible set is a segment (the other constraints clip it), and the closest point of the
segment is the clamped projection. Trying each violated line gives the exact solution in
O(v m) for v violated constraints, cheaper than any iterative solver at these sizes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

#: A half-plane a_x q_x + a_y q_y <= c.
Plane = tuple[float, float, float]

_EPS = 1e-12


def feasible(q: tuple[float, float], planes: Sequence[Plane], tol: float = 1e-9) -> bool:
    """Whether q meets every constraint (within tol)."""
    return all(a * q[0] + b * q[1] <= c + tol for a, b, c in planes)


def _segment(
    q0: tuple[float, float], d: tuple[float, float], planes: Sequence[Plane], skip: int
) -> tuple[float, float] | None:
    """Range of s for which q0 + s d meets every plane but `skip`; None if empty."""
    lo, hi = -math.inf, math.inf
    for j, (a, b, c) in enumerate(planes):
        if j == skip:
            continue
        slope = a * d[0] + b * d[1]
        rest = c + _EPS - (a * q0[0] + b * q0[1])
        if abs(slope) < 1e-15:
            if rest < 0:
                return None
        elif slope > 0:
            hi = min(hi, rest / slope)
        else:
            lo = max(lo, rest / slope)
    return (lo, hi) if lo <= hi else None


def closest_point(z: tuple[float, float], planes: Sequence[Plane]) -> tuple[float, float] | None:
    """The point of the intersection closest to z, or None when the intersection is empty."""
    if feasible(z, planes):
        return z
    best, best_d2 = None, math.inf
    for i, (a, b, c) in enumerate(planes):
        n2 = a * a + b * b
        if n2 < 1e-18 or a * z[0] + b * z[1] <= c:
            continue
        k = (c - a * z[0] - b * z[1]) / n2
        q0 = (z[0] + k * a, z[1] + k * b)
        span = _segment(q0, (-b, a), planes, i)
        if span is None:
            continue
        s = min(max(0.0, span[0]), span[1])
        q = (q0[0] - s * b, q0[1] + s * a)
        d2 = (q[0] - z[0]) ** 2 + (q[1] - z[1]) ** 2
        if d2 < best_d2:
            best, best_d2 = q, d2
    return best


def least_relaxed(
    z: tuple[float, float],
    fixed: Sequence[Plane],
    soft: Sequence[Plane],
    max_relax: float,
    iterations: int = 30,
) -> tuple[tuple[float, float], float] | None:
    """Closest point to z meeting `fixed` and every `soft` plane relaxed by the same
    normalised amount r (a.q <= c + r |a|), with r as small as possible (bisection).

    Returns (point, r), or None when even `max_relax` is not enough.
    """

    def relaxed(r: float) -> list[Plane]:
        return [*fixed, *((a, b, c + r * math.hypot(a, b)) for a, b, c in soft)]

    if closest_point(z, relaxed(max_relax)) is None:
        return None
    lo, hi = 0.0, max_relax
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if closest_point(z, relaxed(mid)) is None:
            lo = mid
        else:
            hi = mid
    q = closest_point(z, relaxed(hi))
    assert q is not None
    return q, hi
