"""The 3-DOF model (15)-(22), drag (59), RK4 and the thrust split, against independent math."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from usv_companion.control.allocation import actuate, allocate, combine
from usv_companion.model import (
    VesselParams,
    VesselState,
    body_to_ned,
    derivative,
    ned_to_body,
    rk4_step,
    steady_surge_speed,
)

#: Section V.B of the paper, typed in here rather than read from the defaults.
PAPER_MASSES = {"m11": 189.0, "m22": 1036.4, "m33": 2411.1, "m23": -543.5, "m32": -543.5}

speed = st.floats(-3.0, 3.0)
rate = st.floats(-1.0, 1.0)
angle = st.floats(-math.pi, math.pi)
force = st.floats(-4500.0, 4500.0)


def paper_drag(u: float, v: float, r: float) -> np.ndarray:
    """Eq. (59) as printed."""
    return np.array([50 * u + 70 * u * abs(u), 948.2 * v + 385.4 * r, 385.4 * v + 1926.9 * r])


def newton_euler_accel(nu: np.ndarray, tau_x: float, tau_psi: float) -> np.ndarray:
    """Solve M nu_dot = -C(nu) nu - d(nu) + tau with the Fossen 3-DOF M and C of the paper."""
    m11, m22, m33 = PAPER_MASSES["m11"], PAPER_MASSES["m22"], PAPER_MASSES["m33"]
    m23, m32 = PAPER_MASSES["m23"], PAPER_MASSES["m32"]
    u, v, r = nu
    mass = np.array([[m11, 0.0, 0.0], [0.0, m22, m23], [0.0, m32, m33]])
    c13 = -m22 * v - 0.5 * (m23 + m32) * r
    coriolis = np.array([[0.0, 0.0, c13], [0.0, 0.0, m11 * u], [-c13, -m11 * u, 0.0]])
    rhs = -coriolis @ nu - paper_drag(u, v, r) + np.array([tau_x, 0.0, tau_psi])
    return np.linalg.solve(mass, rhs)


def test_defaults_are_the_paper_wamv16() -> None:
    p = VesselParams()
    for name, value in PAPER_MASSES.items():
        assert getattr(p, name) == value
    assert (p.tau_x_max_n, p.tau_psi_max_nm) == (4500.0, 4500.0)
    assert (p.thruster_max_n, p.thruster_separation_m) == (2250.0, 2.0)


def test_coupling_terms_of_eq16_match_the_paper() -> None:
    p = VesselParams(**PAPER_MASSES)
    assert round(p.a_y, 3) == 0.595
    assert round(p.a_psi, 3) == 1.134


def test_coupling_terms_vanish_without_added_mass_coupling() -> None:
    p = VesselParams(m23=0.0, m32=0.0)
    assert (p.a_psi, p.a_y) == (1.0, 0.0)


@settings(max_examples=200, deadline=None)
@given(angle, speed, speed, rate, force, force)
def test_model_15_equals_an_independent_newton_euler_solve(
    psi: float, u: float, v: float, r: float, tau_x: float, tau_psi: float
) -> None:
    s = VesselState(3.0, -2.0, psi, u, v, r)
    got = derivative(VesselParams(), s, tau_x, tau_psi)
    expected = newton_euler_accel(np.array([u, v, r]), tau_x, tau_psi)
    np.testing.assert_allclose(got[3:], expected, rtol=1e-9, atol=1e-9)
    # kinematics of (15): body velocity rotated by psi from north, clockwise
    np.testing.assert_allclose(
        got[:3],
        [u * math.cos(psi) - v * math.sin(psi), u * math.sin(psi) + v * math.cos(psi), r],
        atol=1e-12,
    )


def test_ned_frame_heading_east_moves_east() -> None:
    d = derivative(VesselParams(), VesselState(0, 0, math.pi / 2, 1.0, 0, 0), 0, 0)
    assert d.x == pytest.approx(0.0, abs=1e-12)
    assert d.y == pytest.approx(1.0)
    # positive sway is to starboard: heading north, sway moves the boat east
    d = derivative(VesselParams(), VesselState(0, 0, 0.0, 0.0, 1.0, 0), 0, 0)
    assert d.y == pytest.approx(1.0)


@given(angle, speed, speed)
def test_body_ned_rotations_are_inverse(psi: float, u: float, v: float) -> None:
    back = ned_to_body(psi, *body_to_ned(psi, u, v))
    np.testing.assert_allclose(back, (u, v), atol=1e-12)


@pytest.mark.parametrize("tau_x", [300.0, 2000.0, 4500.0, -1500.0])
def test_steady_surge_speed_balances_drag_59(tau_x: float) -> None:
    p = VesselParams()
    s = VesselState(0.0, 0.0, 0.7, 0.0, 0.0, 0.0)
    for _ in range(3000):  # 60 s at 50 Hz: many surge time constants
        s = rk4_step(p, s, tau_x, 0.0, 0.02)
    # independent root of 70 u|u| + 50 u = tau_x with the sign of tau_x
    sign = math.copysign(1.0, tau_x)
    roots = np.roots([70.0 * sign, 50.0, -tau_x])
    u_star = next(x.real for x in roots if abs(x.imag) < 1e-12 and x.real * sign > 0)
    assert s.u == pytest.approx(u_star, rel=1e-6)
    assert steady_surge_speed(p, tau_x) == pytest.approx(u_star, rel=1e-12)
    assert (s.v, s.r) == (0.0, 0.0)
    # straight along the heading
    assert math.atan2(s.y, s.x) == pytest.approx(0.7 if tau_x > 0 else 0.7 - math.pi)


def _trajectory(h: float, t_end: float = 4.0, every_s: float = 0.2) -> np.ndarray:
    """States every `every_s` seconds of a turning, accelerating run with step h."""
    p = VesselParams()
    s = VesselState(1.0, 2.0, 0.3, 1.5, 0.4, 0.2)
    stride = round(every_s / h)
    samples = []
    for i in range(round(t_end / h)):
        s = rk4_step(p, s, 900.0, 1500.0, h)
        if (i + 1) % stride == 0:
            samples.append(s)
    return np.array(samples)


def test_rk4_is_fourth_order() -> None:
    reference = _trajectory(0.2 / 256)
    errors = [
        np.max(np.linalg.norm(_trajectory(h) - reference, axis=1)) for h in (0.1, 0.05, 0.025)
    ]
    ratios = [errors[0] / errors[1], errors[1] / errors[2]]
    for ratio in ratios:  # 2^4 = 16 for a fourth-order method
        assert 13.0 < ratio < 20.0, ratios


def test_more_port_thrust_turns_to_starboard() -> None:
    p = VesselParams()
    tau_x, tau_psi = combine(p, 1200.0, 800.0)  # port (left) thrust larger
    assert tau_x == 2000.0
    assert tau_psi == pytest.approx(400.0)  # (T_left - T_right) * b / 2
    s = VesselState(0.0, 0.0, 0.0, 1.0, 0.0, 0.0)  # heading north
    for _ in range(200):
        s = rk4_step(p, s, tau_x, tau_psi, 0.01)
    assert s.r > 0
    assert s.psi > 0  # heading increases: clockwise seen from above
    assert s.y > 0  # a boat heading north turning to starboard goes east


thrust = st.floats(-2250.0, 2250.0)


@given(thrust, thrust)
def test_allocation_inverts_combine_inside_the_reachable_set(t_left: float, t_right: float) -> None:
    p = VesselParams()
    got = allocate(p, *combine(p, t_left, t_right))
    np.testing.assert_allclose(got, (t_left, t_right), atol=1e-9)


@given(st.floats(-2e4, 2e4), st.floats(-2e4, 2e4))
def test_actuation_respects_every_limit(tau_x: float, tau_psi: float) -> None:
    p = VesselParams()
    a = actuate(p, tau_x, tau_psi)
    assert abs(a.t_left) <= p.thruster_max_n + 1e-9
    assert abs(a.t_right) <= p.thruster_max_n + 1e-9
    assert abs(a.tau_x) <= p.tau_x_max_n + 1e-9
    assert abs(a.tau_psi) <= p.tau_psi_max_nm + 1e-9
    assert (a.tau_x, a.tau_psi) == pytest.approx(combine(p, a.t_left, a.t_right))
    # the yaw moment keeps priority: it is met whenever one thruster pair can make it alone
    wanted_psi = max(-p.tau_psi_max_nm, min(p.tau_psi_max_nm, tau_psi))
    if abs(wanted_psi) <= p.thruster_max_n * p.thruster_separation_m:
        assert a.tau_psi == pytest.approx(wanted_psi, abs=1e-6)
