"""Desired trajectories x_d(t) with velocity and acceleration (NED, metres, seconds).

- `LineTrajectory`: constant velocity, eq. (58).
- `PathTrajectory`: lines and circular arcs travelled at constant speed (Table I / Fig. 3).
- `inspection_path`: the Table I path of Case C; `waypoint_path`: waypoints joined by arcs.

Beyond its end a path continues along the tangent of its last segment at the same speed,
as the line of eq. (58) does.
"""

from __future__ import annotations

import bisect
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple, Protocol


class TrajectoryPoint(NamedTuple):
    """Desired position (m), velocity (m/s) and acceleration (m/s^2), all NED."""

    x: float
    y: float
    vx: float
    vy: float
    ax: float
    ay: float


class Trajectory(Protocol):
    """A desired trajectory: `sample(t)` gives x_d, xdot_d and xddot_d at time t (s)."""

    def sample(self, t: float) -> TrajectoryPoint: ...


@dataclass(frozen=True)
class LineTrajectory:
    """x_d(t) = start + velocity * t, eq. (58)."""

    x0: float
    y0: float
    vx: float
    vy: float

    def sample(self, t: float) -> TrajectoryPoint:
        return TrajectoryPoint(self.x0 + self.vx * t, self.y0 + self.vy * t, self.vx, self.vy, 0, 0)


@dataclass(frozen=True)
class Line:
    """A straight segment from (x0, y0) to (x1, y1)."""

    x0: float
    y0: float
    x1: float
    y1: float

    @property
    def length(self) -> float:
        return math.hypot(self.x1 - self.x0, self.y1 - self.y0)

    @property
    def end_heading(self) -> float:
        return math.atan2(self.y1 - self.y0, self.x1 - self.x0)

    @property
    def end(self) -> tuple[float, float]:
        return self.x1, self.y1

    def at(self, s: float, speed: float) -> TrajectoryPoint:
        ex, ey = (self.x1 - self.x0) / self.length, (self.y1 - self.y0) / self.length
        return TrajectoryPoint(self.x0 + ex * s, self.y0 + ey * s, ex * speed, ey * speed, 0, 0)


@dataclass(frozen=True)
class Arc:
    """A circular arc about (cx, cy), starting at polar angle `start_angle` (rad from north).

    `sweep` is the signed turn angle: positive turns to starboard (clockwise in NED).
    """

    cx: float
    cy: float
    radius: float
    start_angle: float
    sweep: float

    @property
    def length(self) -> float:
        return self.radius * abs(self.sweep)

    @property
    def end(self) -> tuple[float, float]:
        a = self.start_angle + self.sweep
        return self.cx + self.radius * math.cos(a), self.cy + self.radius * math.sin(a)

    @property
    def end_heading(self) -> float:
        return self.start_angle + self.sweep + math.copysign(math.pi / 2, self.sweep)

    def at(self, s: float, speed: float) -> TrajectoryPoint:
        turn = 1.0 if self.sweep > 0 else -1.0
        a = self.start_angle + turn * s / self.radius
        ca, sa = math.cos(a), math.sin(a)
        w = turn * speed / self.radius
        acc = speed * speed / self.radius
        return TrajectoryPoint(
            self.cx + self.radius * ca,
            self.cy + self.radius * sa,
            -self.radius * sa * w,
            self.radius * ca * w,
            -acc * ca,
            -acc * sa,
        )


Segment = Line | Arc


class PathBuilder:
    """Chains tangent lines and arcs from a start point and heading."""

    def __init__(self, x: float, y: float, heading: float) -> None:
        self.x, self.y, self.heading = x, y, heading
        self.segments: list[Segment] = []

    def line(self, length: float) -> PathBuilder:
        x1 = self.x + length * math.cos(self.heading)
        y1 = self.y + length * math.sin(self.heading)
        self._push(Line(self.x, self.y, x1, y1))
        return self

    def arc(self, radius: float, sweep: float) -> PathBuilder:
        """Turn by `sweep` rad (positive to starboard) on a circle of `radius` m."""
        side = math.copysign(math.pi / 2, sweep)
        cx = self.x + radius * math.cos(self.heading + side)
        cy = self.y + radius * math.sin(self.heading + side)
        start = math.atan2(self.y - cy, self.x - cx)
        self._push(Arc(cx, cy, radius, start, sweep))
        return self

    def _push(self, seg: Segment) -> None:
        self.segments.append(seg)
        self.x, self.y = seg.end
        self.heading = seg.end_heading

    def build(self, speed: float, t0: float = 0.0) -> PathTrajectory:
        return PathTrajectory(tuple(self.segments), speed, t0)


@dataclass(frozen=True)
class PathTrajectory:
    """Segments travelled back to back at constant `speed` (m/s), starting at time `t0` (s)."""

    segments: tuple[Segment, ...]
    speed: float
    t0: float = 0.0

    def __post_init__(self) -> None:
        if not self.segments:
            raise ValueError("a path needs at least one segment")
        if self.speed <= 0:
            raise ValueError("path speed must be positive")
        starts, total = [], 0.0
        for seg in self.segments:
            starts.append(total)
            total += seg.length
        object.__setattr__(self, "_starts", tuple(starts))
        object.__setattr__(self, "length", total)

    @property
    def duration(self) -> float:
        """Time to travel the whole path (s)."""
        return self.length / self.speed

    def sample(self, t: float) -> TrajectoryPoint:
        s = max(0.0, (t - self.t0) * self.speed)
        if s >= self.length:
            last = self.segments[-1]
            ex, ey = last.end
            h = last.end_heading
            extra = s - self.length
            c, sn = math.cos(h), math.sin(h)
            return TrajectoryPoint(
                ex + extra * c, ey + extra * sn, self.speed * c, self.speed * sn, 0, 0
            )
        i = bisect.bisect_right(self._starts, s) - 1
        return self.segments[i].at(s - self._starts[i], self.speed)


def inspection_path(
    r_t: float = 5.0, offset: float = 0.5, speed: float = math.sqrt(2.0)
) -> PathTrajectory:
    """The 360-degree inspection path of Table I / Fig. 3 around the origin.

    Lines 1 and 7 pass `offset` m from the origin; the four arcs have radius `r_t`.
    Table I's "arclengths" are turn angles; tangency fixes arcs 2 and 6 to starboard and
    arcs 3 and 5 to port.
    """
    q = 1.0 / math.sqrt(2.0)
    leg = 50.0 * math.sqrt(2.0)
    return (
        PathBuilder(-25.0 - offset * q, -25.0 + offset * q, math.pi / 4)
        .line(leg)
        .arc(r_t, math.pi / 2)
        .arc(r_t, -math.pi)
        .line(2.0 * r_t + 2.0 * offset)
        .arc(r_t, -math.pi)
        .arc(r_t, math.pi / 2)
        .line(leg)
        .build(speed)
    )


def waypoint_path(
    waypoints: Sequence[tuple[float, float]], radius: float, speed: float
) -> PathTrajectory:
    """Straight legs between waypoints, each corner rounded by a tangent arc of `radius` m."""
    if len(waypoints) < 2:
        raise ValueError("need at least two waypoints")
    pts = [(float(x), float(y)) for x, y in waypoints]
    headings, lengths = [], []
    for (xa, ya), (xb, yb) in itertools.pairwise(pts):
        d = math.hypot(xb - xa, yb - ya)
        if d == 0:
            raise ValueError(f"waypoints repeat at ({xa}, {ya})")
        headings.append(math.atan2(yb - ya, xb - xa))
        lengths.append(d)
    turns = [
        math.atan2(math.sin(h1 - h0), math.cos(h1 - h0)) for h0, h1 in itertools.pairwise(headings)
    ]
    cut = [radius * math.tan(abs(a) / 2.0) for a in turns]
    builder = PathBuilder(pts[0][0], pts[0][1], headings[0])
    for i, length in enumerate(lengths):
        before = cut[i - 1] if i > 0 else 0.0
        after = cut[i] if i < len(turns) else 0.0
        straight = length - before - after
        if straight < -1e-9:
            raise ValueError(f"leg {i + 1} is {length:.2f} m, too short for turn radius {radius} m")
        if straight > 1e-9:
            builder.line(straight)
        if i < len(turns) and abs(turns[i]) > 1e-9:
            builder.arc(radius, turns[i])
    return builder.build(speed)
