"""The closed-form 2-D projection against Dykstra's alternating projections."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from usv_companion.control.halfplanes import closest_point, feasible, least_relaxed


def dykstra(z: np.ndarray, planes: list[tuple[float, float, float]], sweeps: int = 5000):
    """Projection of z onto an intersection of half-planes by Dykstra's algorithm."""
    x = z.copy()
    incs = [np.zeros(2) for _ in planes]
    for _ in range(sweeps):
        for i, (a, b, c) in enumerate(planes):
            y = x + incs[i]
            n = np.array([a, b])
            viol = n @ y - c
            proj = y - max(0.0, viol) / (n @ n) * n
            incs[i] = y - proj
            x = proj
    return x


angle = st.floats(-math.pi, math.pi)
plane_sets = st.lists(
    st.tuples(angle, st.floats(0.05, 3.0)), min_size=1, max_size=6
)  # (normal direction, distance of the line from a feasible centre)


@settings(max_examples=60, deadline=None)
@given(
    planes=plane_sets,
    centre=st.tuples(st.floats(-5, 5), st.floats(-5, 5)),
    z=st.tuples(st.floats(-10, 10), st.floats(-10, 10)),
)
def test_closest_point_is_the_projection(planes, centre, z) -> None:
    hp = []
    for th, dist in planes:
        a, b = math.cos(th), math.sin(th)
        hp.append((a, b, a * centre[0] + b * centre[1] + dist))  # centre is feasible
    q = closest_point(z, hp)
    assert q is not None
    assert feasible(q, hp, tol=1e-7)
    ref = dykstra(np.array(z, dtype=float), hp)
    assert math.dist(q, ref) < 1e-4 * (1 + math.dist(z, ref))
    assert math.dist(q, z) <= math.dist(tuple(ref), z) + 1e-6


def test_empty_intersection_gives_none_and_least_relaxed_finds_the_middle() -> None:
    planes = [(1.0, 0.0, -1.0), (-1.0, 0.0, -1.0)]  # x <= -1 and x >= 1
    assert closest_point((0.0, 0.0), planes) is None
    found = least_relaxed((0.0, 3.0), [], planes, 10.0)
    assert found is not None
    q, r = found
    assert r == pytest.approx(1.0, abs=1e-6)
    assert abs(q[0]) < 1e-6 and abs(q[1] - 3.0) < 1e-6  # keeps the free coordinate


def test_least_relaxed_respects_fixed_planes_and_is_minimal() -> None:
    fixed = [(0.0, 1.0, 0.5)]  # y <= 0.5, never relaxed
    soft = [(0.0, -1.0, -2.0), (1.0, 1.0, 0.0)]  # y >= 2 and x + y <= 0
    found = least_relaxed((0.0, 0.0), fixed, soft, 100.0)
    assert found is not None
    q, r = found
    assert q[1] <= 0.5 + 1e-9
    relaxed = [(a, b, c + (r + 1e-6) * math.hypot(a, b)) for a, b, c in soft]
    assert feasible(q, relaxed)
    tighter = [(a, b, c + (r - 1e-3) * math.hypot(a, b)) for a, b, c in soft]
    assert closest_point((0.0, 0.0), fixed + tighter) is None
