"""Desired trajectories: eq. (58), the Table I inspection path, waypoints joined by arcs."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from usv_companion.control.trajectory import (
    Arc,
    Line,
    LineTrajectory,
    PathBuilder,
    PathTrajectory,
    Trajectory,
    inspection_path,
    waypoint_path,
)

Q = 1.0 / math.sqrt(2.0)


def table_i(r_t: float) -> list[tuple[str, tuple[float, float], tuple[float, float] | float]]:
    """Table I of the paper, row by row: (type, start point or centre, end point or turn)."""
    return [
        ("line", (-25 - 0.5 * Q, -25 + 0.5 * Q), (25 - 0.5 * Q, 25 + 0.5 * Q)),
        ("arc", (25 - (r_t + 0.5) * Q, 25 + (r_t + 0.5) * Q), math.pi / 2),
        ("arc", (25 + (r_t - 0.5) * Q, 25 + (3 * r_t + 0.5) * Q), math.pi),
        (
            "line",
            (25 + (2 * r_t - 0.5) * Q, 25 + (4 * r_t + 0.5) * Q),
            (25 + (4 * r_t + 0.5) * Q, 25 + (2 * r_t - 0.5) * Q),
        ),
        ("arc", (25 + (3 * r_t + 0.5) * Q, 25 + (r_t - 0.5) * Q), math.pi),
        ("arc", (25 + (r_t + 0.5) * Q, 25 - (r_t + 0.5) * Q), math.pi / 2),
        ("line", (25 + 0.5 * Q, 25 - 0.5 * Q), (-25 + 0.5 * Q, -25 - 0.5 * Q)),
    ]


def joint_times(path: PathTrajectory) -> list[float]:
    lengths = [seg.length for seg in path.segments]
    return [path.t0 + s / path.speed for s in itertools.accumulate(lengths[:-1])]


def inner_times(path: PathTrajectory, per_segment: int = 7) -> list[float]:
    """Times strictly inside each segment, away from the joints."""
    bounds = [path.t0, *joint_times(path), path.t0 + path.duration]
    out = []
    for a, b in itertools.pairwise(bounds):
        out += list(np.linspace(a, b, per_segment + 2)[1:-1])
    return out


def assert_kinematically_consistent(path: Trajectory, times: list[float]) -> None:
    """Velocity and acceleration equal central differences of position and velocity."""
    h = 1e-5
    for t in times:
        p, before, after = path.sample(t), path.sample(t - h), path.sample(t + h)
        np.testing.assert_allclose(
            [(after.x - before.x) / (2 * h), (after.y - before.y) / (2 * h)],
            [p.vx, p.vy],
            atol=1e-7,
        )
        np.testing.assert_allclose(
            [(after.vx - before.vx) / (2 * h), (after.vy - before.vy) / (2 * h)],
            [p.ax, p.ay],
            atol=1e-6,
        )


def test_line_is_eq_58() -> None:
    line = LineTrajectory(-25.0, -25.0, 1.0, 1.0)
    for t in (0.0, 12.5, 50.0):
        assert line.sample(t) == (t - 25.0, t - 25.0, 1.0, 1.0, 0.0, 0.0)


@pytest.mark.parametrize("r_t", [5.0, 7.5])
def test_inspection_path_is_table_i(r_t: float) -> None:
    path = inspection_path(r_t=r_t)
    rows = table_i(r_t)
    assert len(path.segments) == len(rows)
    # arcs 2 and 6 turn to starboard, 3 and 5 to port (tangency fixes them)
    turn_signs = {1: 1.0, 2: -1.0, 4: -1.0, 5: 1.0}
    for i, (seg, (kind, a, b)) in enumerate(zip(path.segments, rows, strict=True)):
        if kind == "line":
            assert isinstance(seg, Line)
            np.testing.assert_allclose([seg.x0, seg.y0, seg.x1, seg.y1], [*a, *b], atol=1e-9)
        else:
            assert isinstance(seg, Arc)
            np.testing.assert_allclose([seg.cx, seg.cy], a, atol=1e-9)
            assert seg.radius == r_t
            assert seg.sweep == pytest.approx(turn_signs[i] * b)


def test_inspection_lines_pass_half_a_metre_from_the_target() -> None:
    path = inspection_path()
    for seg in (path.segments[0], path.segments[6]):
        # distance from the origin to the infinite line through the segment
        cross = seg.x0 * seg.y1 - seg.y0 * seg.x1
        assert abs(cross) / seg.length == pytest.approx(0.5)
    assert path.speed == pytest.approx(math.sqrt(2.0))
    assert path.sample(0.0)[:2] == pytest.approx(table_i(5.0)[0][1])


def test_inspection_path_is_c1_at_the_joints() -> None:
    path = inspection_path()
    eps = 1e-7
    for t in joint_times(path):
        a, b = path.sample(t - eps), path.sample(t + eps)
        assert math.hypot(b.x - a.x, b.y - a.y) < 1e-5
        assert math.hypot(b.vx - a.vx, b.vy - a.vy) < 1e-5


def test_inspection_path_speed_is_constant_and_arcs_are_circular() -> None:
    path = inspection_path()
    for t in np.linspace(0.0, path.duration + 10.0, 2001):
        p = path.sample(float(t))
        assert math.hypot(p.vx, p.vy) == pytest.approx(math.sqrt(2.0))
    for t in inner_times(path):
        p = path.sample(t)
        i = int(np.searchsorted(joint_times(path), t))
        seg = path.segments[i]
        if isinstance(seg, Arc):
            assert math.hypot(p.x - seg.cx, p.y - seg.cy) == pytest.approx(seg.radius)
            # centripetal: |a| = v^2 / R, pointing at the centre
            assert math.hypot(p.ax, p.ay) == pytest.approx(2.0 / seg.radius)
            assert p.ax * (seg.cx - p.x) + p.ay * (seg.cy - p.y) > 0
        else:
            assert (p.ax, p.ay) == (0.0, 0.0)


def test_inspection_path_derivatives_match_finite_differences() -> None:
    path = inspection_path()
    assert_kinematically_consistent(path, inner_times(path))


def test_path_continues_along_the_last_tangent_and_waits_before_t0() -> None:
    path = PathBuilder(0.0, 0.0, 0.0).line(10.0).arc(5.0, math.pi / 2).build(1.0, t0=2.0)
    assert path.sample(0.0)[:4] == pytest.approx((0.0, 0.0, 1.0, 0.0))
    end = path.sample(2.0 + path.duration)
    later = path.sample(2.0 + path.duration + 3.0)
    # after a quarter turn to starboard from north the boat heads east
    assert (later.x - end.x, later.y - end.y) == pytest.approx((0.0, 3.0), abs=1e-9)
    assert (later.vx, later.vy) == pytest.approx((0.0, 1.0), abs=1e-12)


WAYPOINTS = [(0.0, 0.0), (40.0, 0.0), (40.0, 30.0), (10.0, 50.0), (-10.0, 80.0)]


def test_waypoint_path_has_tangent_corners_and_hits_its_ends() -> None:
    radius = 6.0
    path = waypoint_path(WAYPOINTS, radius, 1.5)
    eps = 1e-7
    for t in joint_times(path):
        a, b = path.sample(t - eps), path.sample(t + eps)
        assert math.hypot(b.vx - a.vx, b.vy - a.vy) < 1e-5
        assert math.hypot(b.x - a.x, b.y - a.y) < 1e-5
    assert path.sample(0.0)[:2] == pytest.approx(WAYPOINTS[0])
    end = path.segments[-1].end
    assert end == pytest.approx(WAYPOINTS[-1])
    # each arc is tangent to both legs of its corner: the centre is `radius` from both lines
    arcs = [seg for seg in path.segments if isinstance(seg, Arc)]
    assert len(arcs) == len(WAYPOINTS) - 2
    corners = zip(WAYPOINTS, WAYPOINTS[1:], WAYPOINTS[2:], strict=False)
    for arc, (p0, p1, p2) in zip(arcs, corners, strict=True):
        for a, b in ((p0, p1), (p1, p2)):
            ux, uy = (b[0] - a[0]) / math.dist(a, b), (b[1] - a[1]) / math.dist(a, b)
            off = abs((arc.cx - a[0]) * uy - (arc.cy - a[1]) * ux)
            assert off == pytest.approx(radius)
        assert arc.radius == radius
    assert arcs[0].sweep == pytest.approx(math.pi / 2)  # north -> east: starboard
    assert arcs[1].sweep > 0  # east -> south-east: starboard
    assert arcs[2].sweep < 0  # then back towards east: port
    assert_kinematically_consistent(path, inner_times(path))


def test_waypoint_path_heading_matches_its_legs() -> None:
    path = waypoint_path(WAYPOINTS, 6.0, 1.5)
    first, last = path.sample(0.1), path.sample(path.duration - 0.1)
    assert math.atan2(first.vy, first.vx) == pytest.approx(0.0, abs=1e-12)
    heading_last = math.atan2(
        WAYPOINTS[-1][1] - WAYPOINTS[-2][1], WAYPOINTS[-1][0] - WAYPOINTS[-2][0]
    )
    assert math.atan2(last.vy, last.vx) == pytest.approx(heading_last)


def test_waypoint_leg_too_short_for_the_turn_radius_is_an_error() -> None:
    # a right angle with radius 6 cuts 6 m from each leg: a 10 m leg between two corners is short
    wps = [(0.0, 0.0), (20.0, 0.0), (20.0, 10.0), (0.0, 10.0)]
    with pytest.raises(ValueError, match=r"leg 2 is 10\.00 m, too short for turn radius 6"):
        waypoint_path(wps, 6.0, 1.0)
    waypoint_path(wps, 5.0, 1.0)  # exactly fits: two 5 m cuts


def test_waypoint_path_refuses_bad_legs() -> None:
    with pytest.raises(ValueError, match="at least two"):
        waypoint_path([(0.0, 0.0)], 5.0, 1.0)
    with pytest.raises(ValueError, match="repeat"):
        waypoint_path([(0.0, 0.0), (0.0, 0.0), (5.0, 0.0)], 5.0, 1.0)
    with pytest.raises(ValueError, match="speed"):
        waypoint_path([(0.0, 0.0), (5.0, 0.0)], 5.0, 0.0)
