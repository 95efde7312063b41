"""Closing gaps between targets (gaps.py) and the guard through the thrusters' lag, each
against an independent computation; and the campaign scenarios that found them."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from usv_companion.control.allocation import allocate, combine
from usv_companion.control.barrier import TargetState
from usv_companion.control.gaps import capsule_point, closest_gap, merged
from usv_companion.control.guard import actuator_halfplanes, enforce, through_lag
from usv_companion.model import VesselParams
from usv_companion.simulation.realism import ThrusterLag

P = VesselParams()

moving = st.builds(
    TargetState,
    st.floats(-30, 30), st.floats(-30, 30), st.floats(-1.5, 1.5), st.floats(-1.5, 1.5),
    st.floats(2.0, 8.0),
)  # fmt: skip


def _position(tg: TargetState, t: float) -> np.ndarray:
    return np.array([tg.x + tg.vx * t, tg.y + tg.vy * t])


@settings(max_examples=80, deadline=None)
@given(a=moving, b=moving, horizon=st.floats(0.0, 20.0))
def test_closest_gap_is_the_least_gap_over_the_horizon(a, b, horizon) -> None:
    """Against the gap sampled densely in time."""
    ts = np.linspace(0.0, horizon, 4001)
    gaps = [np.linalg.norm(_position(b, t) - _position(a, t)) - a.radius - b.radius for t in ts]
    assert closest_gap(a, b, horizon) == pytest.approx(min(gaps), abs=2e-3)


@settings(max_examples=80, deadline=None)
@given(a=moving, b=moving, x=st.floats(-40, 40), y=st.floats(-40, 40))
def test_capsule_point_is_the_nearest_point_of_the_moving_segment(a, b, x, y) -> None:
    """Its position against a dense sampling of the segment; its velocity by the
    distance's finite-difference derivative (the segment moves and turns)."""
    if math.hypot(b.x - a.x, b.y - a.y) < 0.5:
        return
    p = np.array([x, y])

    def nearest(t: float) -> tuple[float, np.ndarray]:
        f = np.linspace(0.0, 1.0, 20001)[:, None]
        pts = (1 - f) * _position(a, t) + f * _position(b, t)
        d = np.linalg.norm(pts - p, axis=1)
        return float(d.min()), pts[int(d.argmin())]

    c = capsule_point(x, y, a, b)
    dist, point = nearest(0.0)
    assert (c.x, c.y) == pytest.approx(tuple(point), abs=5e-3)
    if dist < 0.5:
        return
    dt = 1e-4
    slope = (nearest(dt)[0] - nearest(-dt)[0]) / (2 * dt)
    e = (p - point) / dist
    assert -(e[0] * c.vx + e[1] * c.vy) == pytest.approx(slope, abs=2e-2)
    f = math.hypot(c.x - a.x, c.y - a.y) / math.hypot(b.x - a.x, b.y - a.y)
    assert c.radius == pytest.approx(a.radius + f * (b.radius - a.radius), abs=1e-6)


def test_merged_pairs_only_the_targets_whose_gap_closes() -> None:
    still = [TargetState(0, -6, 0, 0, 5.0), TargetState(0, 6, 0, 0, 5.0)]  # 2 m gap
    assert len(merged(-20, 0, still, 3.0, 8.0, 4)) == 1
    assert merged(-20, 0, still, 1.5, 8.0, 4) == []
    # 30 m apart, closing at 2 m/s: the gap is 20 m now, 4 m after 8 s, 0 after 10 s.
    closing = [TargetState(0, -15, 0, 1, 5.0), TargetState(0, 15, 0, -1, 5.0)]
    assert merged(-20, 0, closing, 3.0, 8.0, 4) == []
    assert len(merged(-20, 0, closing, 3.0, 10.0, 4)) == 1
    parting = [TargetState(0, -6, 0, -1, 5.0), TargetState(0, 6, 0, 1, 5.0)]
    assert len(merged(-20, 0, parting, 3.0, 8.0, 4)) == 1  # narrow now, though opening
    row = [TargetState(0, 10.5 * i, 0, 0, 5.0) for i in range(6)]  # a wall of six
    assert len(merged(0, -20, row, 3.0, 8.0, 4)) == 3  # neighbours among the 4 nearest


@settings(max_examples=60, deadline=None)
@given(
    row=st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-0.8, 0.8)),
    z0=st.tuples(st.floats(-0.9, 0.9), st.floats(-0.9, 0.9)),
    nominal=st.tuples(st.floats(-1, 1), st.floats(-1, 1)),
    tc=st.floats(0.05, 0.5),
    h=st.sampled_from([0.02, 0.05, 0.1]),
)
def test_through_lag_makes_the_thrust_after_the_reach_time_meet_the_row(
    row, z0, nominal, tc, h
) -> None:
    """The command the guard picks, held and fed through the plant's own thruster lag
    (per thruster, exact), gives after t = max(h, T) a thrust that meets the row."""
    a, b, c = row
    box = actuator_halfplanes(P)
    reachable = all(n0 * z[0] + n1 * z[1] <= 1 + 1e-9 for n0, n1 in box for z in (z0, nominal))
    if math.hypot(a, b) < 0.1 or not reachable:
        return
    reach = max(h, tc)
    w = 1.0 - math.exp(-reach / tc)
    sx, sp = P.tau_x_max_n, P.tau_psi_max_nm
    gr = enforce(P, box, nominal[0] * sx, nominal[1] * sp,
                 through_lag([row], z0, w))  # fmt: skip
    if not gr.feasible:
        return
    lag = ThrusterLag(tc)
    lag.left, lag.right = allocate(P, z0[0] * sx, z0[1] * sp)
    cmd = allocate(P, gr.tau_x, gr.tau_psi)
    for _ in range(10):
        thrust = lag.update(*cmd, reach / 10)
    tau_x, tau_psi = combine(P, *thrust)
    zx, zp = tau_x / sx, tau_psi / sp
    assert a * zx + b * zp >= c - 1e-6
    if gr.active:  # met with equality: no stronger than needed
        assert a * zx + b * zp == pytest.approx(c, abs=1e-6)
    assert through_lag([row], z0, 1.0) == [row]
