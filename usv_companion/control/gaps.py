"""Closing gaps: two targets whose plan circles come within a boat's width of each other
are planned around as one obstacle.

Separate constraints (one per target) let the kinematic filter thread the boat between two
circles. That is right while the gap is wide and stays so; it is a trap when the two
targets close on each other (or sit with a narrow gap across the path): the boat waits in
the gap, the gap narrows, and no input keeps it clear of both. Here each such pair becomes
a capsule, the union of the discs centred on the segment between the two centres with the
radius interpolated between theirs. Its constraint for the filter is the paper's (3b) on
the point of the segment nearest the boat, moving with the interpolated velocity (the
derivative of the distance to a moving segment is the one at the nearest point). Inside
the capsule, that constraint pushes the boat out across the segment: out of the gap.

This shapes only the plan. The dynamic guard keeps each target's own circle.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Sequence

from usv_companion.control.barrier import TargetState


def closest_gap(a: TargetState, b: TargetState, horizon_s: float) -> float:
    """The least gap between the two circles over the next `horizon_s` seconds, both
    targets at constant velocity (negative when they overlap)."""
    dx, dy = b.x - a.x, b.y - a.y
    wx, wy = b.vx - a.vx, b.vy - a.vy
    w2 = wx * wx + wy * wy
    t = 0.0 if w2 < 1e-12 else min(max(-(dx * wx + dy * wy) / w2, 0.0), horizon_s)
    return math.hypot(dx + wx * t, dy + wy * t) - a.radius - b.radius


def capsule_point(x: float, y: float, a: TargetState, b: TargetState) -> TargetState:
    """The capsule of a and b seen from (x, y): the nearest point of the segment between
    their centres, its velocity and the interpolated radius, as a target."""
    sx, sy = b.x - a.x, b.y - a.y
    s2 = sx * sx + sy * sy
    f = 0.0 if s2 < 1e-12 else min(max(((x - a.x) * sx + (y - a.y) * sy) / s2, 0.0), 1.0)
    return TargetState(
        a.x + f * sx,
        a.y + f * sy,
        a.vx + f * (b.vx - a.vx),
        a.vy + f * (b.vy - a.vy),
        a.radius + f * (b.radius - a.radius),
        0.0,
    )


def merged(
    x: float,
    y: float,
    targets: Sequence[TargetState],
    min_gap_m: float,
    horizon_s: float,
    max_pairs_of: int,
) -> list[TargetState]:
    """Capsule points for every pair, among the `max_pairs_of` targets nearest their
    circle, whose gap is or will be within `horizon_s` narrower than `min_gap_m`."""
    if len(targets) < 2:
        return []
    near = heapq.nsmallest(
        max_pairs_of, targets, key=lambda tg: math.hypot(x - tg.x, y - tg.y) - tg.radius
    )
    out = []
    for i, a in enumerate(near):
        for b in near[i + 1 :]:
            if closest_gap(a, b, horizon_s) < min_gap_m:
                out.append(capsule_point(x, y, a, b))
    return out
