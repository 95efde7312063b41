"""The barrier (34), its gradients (35), (38) and the closed-form filter (8) of the QP (3).

The expectations are independent of the code under test: central finite differences of B,
the KKT conditions of the QP written in the body frame, and a brute-force search for a
better feasible point.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from usv_companion.control.barrier import (
    FilterResult,
    TargetState,
    barrier,
    reciprocal_term,
    safety_filter,
)

SETTINGS = settings(max_examples=200, deadline=None)

coord = st.floats(-30.0, 30.0)
vel = st.floats(-3.0, 3.0)
err = st.floats(-10.0, 10.0)
shape_k = st.floats(0.5, 10.0)


@st.composite
def targets_near(draw: st.DrawFn, x: float, y: float) -> list[TargetState]:
    """1-3 targets, possibly moving, each outside its own unsafe circle around (x, y)."""
    out = []
    for _ in range(draw(st.integers(1, 3))):
        r_min = draw(st.floats(1.0, 8.0))
        dist = r_min * draw(st.floats(1.02, 6.0))
        bearing = draw(st.floats(-math.pi, math.pi))
        out.append(
            TargetState(
                x - dist * math.cos(bearing),
                y - dist * math.sin(bearing),
                draw(vel),
                draw(vel),
                r_min,
            )
        )
    return out


@dataclass(frozen=True)
class Case:
    """One instant of the filter's inputs, world frame."""

    x: float
    y: float
    ex: float
    ey: float
    cmd: tuple[float, float]  # g(psi) u_t
    vd: tuple[float, float]  # xdot_d
    targets: list[TargetState]
    psi: float
    alpha: float
    beta: float
    k: float


@st.composite
def cases(draw: st.DrawFn) -> Case:
    x, y = draw(coord), draw(coord)
    return Case(
        x,
        y,
        draw(err),
        draw(err),
        (draw(vel), draw(vel)),
        (draw(vel), draw(vel)),
        draw(targets_near(x, y)),
        draw(st.floats(-math.pi, math.pi)),
        draw(st.floats(0.0, 2.0)),
        draw(st.floats(0.0, 2.0)),
        draw(shape_k),
    )


def run_filter(c: Case) -> FilterResult:
    return safety_filter(c.x, c.y, c.ex, c.ey, *c.cmd, *c.vd, c.targets, c.alpha, c.beta, c.k)


def paper_b(
    ex: float, ey: float, x: float, y: float, targets: Sequence[TargetState], k: float
) -> float:
    """Eq. (34) as printed, with the reciprocal term summed over the targets."""
    total = 0.5 * (ex * ex + ey * ey)
    for t in targets:
        total += 0.5 / (math.hypot(x - t.x, y - t.y) ** (1 / k) - t.radius ** (1 / k))
    return total


def paper_grad_x0(dx: float, dy: float, r_min: float, k: float) -> np.ndarray:
    """Eq. (35) as printed: -x0~ ||x0~||^((1-2k)/k) / (2k [||x0~||^(1/k) - r_min^(1/k)]^2)."""
    n = math.hypot(dx, dy)
    return (
        -np.array([dx, dy])
        * n ** ((1 - 2 * k) / k)
        / (2 * k * (n ** (1 / k) - r_min ** (1 / k)) ** 2)
    )


def rotation(psi: float) -> np.ndarray:
    """g(psi) of eq. (37)."""
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, -s], [s, c]])


def body_constraint(c: Case) -> tuple[np.ndarray, float, np.ndarray]:
    """QP (3) in the body frame: min ||u - u_t||^2 s.t. a . u <= b; returns (a, b, u_t).

    Built from (4), (7), (34), (35) and (38) as printed, not from the code under test.
    """
    grad_xt = np.array([c.ex, c.ey])  # (38)
    grad_x0 = [paper_grad_x0(c.x - t.x, c.y - t.y, t.radius, c.k) for t in c.targets]
    a_world = grad_xt + sum(grad_x0)
    g = rotation(c.psi)
    a = g.T @ a_world  # L_g B, f = 0
    drift = grad_xt @ np.array(c.vd) + sum(
        gr @ np.array([t.vx, t.vy]) for gr, t in zip(grad_x0, c.targets, strict=True)
    )
    b = c.alpha * paper_b(c.ex, c.ey, c.x, c.y, c.targets, c.k) + c.beta + drift
    return a, b, g.T @ np.array(c.cmd)


# --- (34), (35), (38) -------------------------------------------------------------------


@SETTINGS
@given(st.floats(1.0, 10.0), st.floats(1.02, 8.0), shape_k)
def test_reciprocal_term_is_eq34_and_eq35(r_min: float, ratio: float, k: float) -> None:
    dist = r_min * ratio
    term, c = reciprocal_term(dist, r_min, k)
    assert term == pytest.approx(0.5 / (dist ** (1 / k) - r_min ** (1 / k)), rel=1e-12)
    # (35) for x0~ = (dist, 0)
    assert c * dist == pytest.approx(paper_grad_x0(dist, 0.0, r_min, k)[0], rel=1e-10)


@SETTINGS
@given(cases())
def test_gradient_35_equals_central_difference_of_34(c: Case) -> None:
    h = 1e-6 * max(1.0, abs(c.x), abs(c.y))

    def b_at(x: float, y: float) -> float:
        return barrier(c.ex, c.ey, x, y, c.targets, c.k)

    fd = np.array(
        [
            (b_at(c.x + h, c.y) - b_at(c.x - h, c.y)) / (2 * h),
            (b_at(c.x, c.y + h) - b_at(c.x, c.y - h)) / (2 * h),
        ]
    )
    analytic = np.zeros(2)
    for t in c.targets:
        dx, dy = c.x - t.x, c.y - t.y
        _, factor = reciprocal_term(math.hypot(dx, dy), t.radius, c.k)
        analytic += factor * np.array([dx, dy])
    scale = max(1.0, float(np.max(np.abs(analytic))))
    np.testing.assert_allclose(fd, analytic, rtol=1e-5, atol=1e-6 * scale)


@SETTINGS
@given(cases())
def test_gradient_38_equals_central_difference_of_34(c: Case) -> None:
    h = 1e-5
    fd_x = (
        barrier(c.ex + h, c.ey, c.x, c.y, c.targets, c.k)
        - barrier(c.ex - h, c.ey, c.x, c.y, c.targets, c.k)
    ) / (2 * h)
    fd_y = (
        barrier(c.ex, c.ey + h, c.x, c.y, c.targets, c.k)
        - barrier(c.ex, c.ey - h, c.x, c.y, c.targets, c.k)
    ) / (2 * h)
    np.testing.assert_allclose([fd_x, fd_y], [c.ex, c.ey], rtol=1e-6, atol=1e-7)


@SETTINGS
@given(cases())
def test_barrier_sums_reciprocal_terms_once_with_one_tracking_term(c: Case) -> None:
    assert barrier(c.ex, c.ey, c.x, c.y, c.targets, c.k) == pytest.approx(
        paper_b(c.ex, c.ey, c.x, c.y, c.targets, c.k), rel=1e-12
    )
    b_val = run_filter(c).B
    assert b_val == pytest.approx(paper_b(c.ex, c.ey, c.x, c.y, c.targets, c.k), rel=1e-12)


# --- (4), (7) along the motion ----------------------------------------------------------


def b_along(c: Case, vel_world: tuple[float, float], t: float) -> float:
    """B at time t when the boat moves at vel_world, x_d at xdot_d and each target at its own
    velocity, all from the state of `c` at t = 0."""
    x, y = c.x + vel_world[0] * t, c.y + vel_world[1] * t
    ex = c.ex + (vel_world[0] - c.vd[0]) * t
    ey = c.ey + (vel_world[1] - c.vd[1]) * t
    moved = [tg._replace(x=tg.x + tg.vx * t, y=tg.y + tg.vy * t) for tg in c.targets]
    return barrier(ex, ey, x, y, moved, c.k)


def b_dot(c: Case, vel_world: tuple[float, float]) -> float:
    h = 1e-6
    return (b_along(c, vel_world, h) - b_along(c, vel_world, -h)) / (2 * h)


def b_dot_tolerance(c: Case, f: FilterResult) -> float:
    """Finite-difference accuracy of B-dot: relative to the terms that make it up."""
    speeds = 1.0 + max(map(abs, (*c.cmd, *c.vd, f.vx, f.vy)))
    speeds += max(abs(v) for t in c.targets for v in (t.vx, t.vy))
    return 1e-6 * (abs(f.I) + abs(f.J) + f.grad_norm * speeds + f.B)


@SETTINGS
@given(cases())
def test_I_is_the_time_derivative_of_B_under_the_tracking_command(c: Case) -> None:
    f = run_filter(c)
    i_val, j_val = f.I, f.J
    assert i_val == pytest.approx(b_dot(c, c.cmd), abs=b_dot_tolerance(c, f))
    assert j_val == pytest.approx(c.alpha * f.B + c.beta, rel=1e-12)
    assert f.active == (i_val > j_val)


@SETTINGS
@given(cases())
def test_filtered_command_holds_the_relaxed_barrier_condition(c: Case) -> None:
    f = run_filter(c)
    bd = b_dot(c, (f.vx, f.vy))
    tol = b_dot_tolerance(c, f)
    if f.active:  # (13): the constraint is met with equality
        assert bd == pytest.approx(c.alpha * f.B + c.beta, abs=tol)
    else:
        assert (f.vx, f.vy) == c.cmd
        assert bd <= c.alpha * f.B + c.beta + tol


# --- (8) solves the QP (3) --------------------------------------------------------------


@SETTINGS
@given(cases())
def test_closed_form_8_satisfies_the_kkt_conditions_of_qp_3(c: Case) -> None:
    f = run_filter(c)
    a, b, u_t = body_constraint(c)
    u_c = rotation(c.psi).T @ np.array([f.vx, f.vy])  # back to body frame, (33)
    scale = max(1.0, float(np.linalg.norm(a)) * (1.0 + float(np.linalg.norm(u_t))), abs(b))
    slack = float(a @ u_c - b)
    assert slack <= 1e-8 * scale  # primal feasibility (3b) with <=
    # stationarity 2 (u_c - u_t) + lambda a = 0, lambda by least squares
    lam = float(-2.0 * (u_c - u_t) @ a / (a @ a))
    np.testing.assert_allclose(2.0 * (u_c - u_t) + lam * a, 0.0, atol=1e-8 * scale)
    assert lam >= -1e-9  # dual feasibility
    assert abs(lam * slack) <= 1e-7 * scale * max(1.0, lam)  # complementary slackness
    # the multiplier of (41)
    assert f.multiplier == pytest.approx(lam, rel=1e-6, abs=1e-9)


@SETTINGS
@given(cases(), st.integers(0, 2**32 - 1))
def test_no_feasible_point_is_closer_to_the_tracking_command(c: Case, seed: int) -> None:
    f = run_filter(c)
    a, b, u_t = body_constraint(c)
    u_c = rotation(c.psi).T @ np.array([f.vx, f.vy])
    best = float(np.linalg.norm(u_c - u_t))
    rng = np.random.default_rng(seed)
    spread = max(0.1, 2.0 * best)
    candidates = u_c + rng.uniform(-spread, spread, size=(400, 2))
    candidates = np.vstack([candidates, u_t])
    feasible = candidates[candidates @ a <= b]
    if len(feasible):
        distances = np.linalg.norm(feasible - u_t, axis=1)
        assert distances.min() >= best - 1e-9 * max(1.0, best)


def test_filter_is_passive_far_from_the_target() -> None:
    tg = [TargetState(0.0, 0.0, 0.0, 0.0, 5.0)]
    f = safety_filter(-40.0, -40.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0, tg, 0.75, 1.0, 5.0)
    assert not f.active
    assert (f.vx, f.vy, f.multiplier) == (1.0, 1.0, 0.0)


def test_filter_slows_the_approach_at_the_boundary() -> None:
    # heading straight at the target, 5.2 m away: the radial speed must be cut
    tg = [TargetState(0.0, 0.0, 0.0, 0.0, 5.0)]
    f = safety_filter(-5.2, 0.0, 0.0, 0.0, 1.4, 0.0, 1.4, 0.0, tg, 0.75, 1.0, 5.0)
    assert f.active
    assert f.vx < 1.4
    assert f.multiplier > 0


def test_moving_target_closing_in_activates_the_filter_for_a_stationary_boat() -> None:
    still = safety_filter(
        -6.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, [TargetState(0, 0, 0, 0, 5.0)], 0.75, 1.0, 5.0
    )
    closing = safety_filter(
        -6.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, [TargetState(0, 0, -2.0, 0, 5.0)], 0.75, 1.0, 5.0
    )
    assert not still.active
    assert closing.active
    assert closing.vx < 0  # backs away from the approaching target


def test_symmetric_targets_with_zero_gradient_give_a_zero_command() -> None:
    # Remark 1 fails for (34): grad(B) = 0 at the midpoint of two closing targets
    tg = [TargetState(0.0, 5.5, 0.0, -3.0, 5.0), TargetState(0.0, -5.5, 0.0, 3.0, 5.0)]
    f = safety_filter(0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0, tg, 0.75, 1.0, 5.0)
    assert f.active
    assert f.grad_norm == 0.0
    assert (f.vx, f.vy) == (0.0, 0.0)
    assert math.isinf(f.multiplier)
