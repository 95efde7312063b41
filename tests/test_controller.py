"""The controller: frames of (23)-(24)/(33), the dynamic stage (56), r_c, and closed-loop
tracking on a line and a circle at the loop rates of a real boat and at 1 kHz."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from usv_companion.control.barrier import TargetState
from usv_companion.control.controller import Controller, dynamic_stage
from usv_companion.control.gains import Gains
from usv_companion.control.trajectory import LineTrajectory, PathBuilder, Trajectory
from usv_companion.model import VesselParams, VesselState, derivative
from usv_companion.simulation.offline import SimResult, simulate

RATES_HZ = (10, 20, 50, 100, 1000)

speed = st.floats(-3.0, 3.0)
yaw_rate = st.floats(-1.0, 1.0)


@settings(max_examples=200, deadline=None)
@given(
    st.floats(-math.pi, math.pi),
    st.tuples(speed, speed, yaw_rate),
    st.tuples(speed, speed, yaw_rate),
    st.tuples(st.floats(-5.0, 5.0), st.floats(-5.0, 5.0)),
)
def test_dynamic_stage_gives_the_error_dynamics_of_theorem_3(
    psi: float,
    nu: tuple[float, float, float],
    command: tuple[float, float, float],
    command_rate: tuple[float, float],
) -> None:
    """(56) in the model (15): u~' = -k_u u~ and r~' = -k_r r~ as in (52); the sway error
    is a cascade, v~' = -k_v v~ - (a_y / a_psi) k_r r~ by (50), which (51) drops by
    putting r-dot = r_c-dot."""
    p, g = VesselParams(), Gains()
    s = VesselState(0.0, 0.0, psi, *nu)
    u_c, v_c, r_c = command
    u_c_dot, v_c_dot = command_rate
    r_c_dot, tau_x, tau_psi = dynamic_stage(p, g, s, u_c, v_c, r_c, u_c_dot, v_c_dot)
    acc = derivative(p, s, tau_x, tau_psi)
    assert acc.u - u_c_dot == pytest.approx(-g.ku * (s.u - u_c), abs=1e-9)
    coupling = -p.m23 / p.m22  # a_y / a_psi from (16)
    assert acc.v - v_c_dot == pytest.approx(
        -g.kv * (s.v - v_c) - coupling * g.kr * (s.r - r_c), abs=1e-9
    )
    assert acc.r - r_c_dot == pytest.approx(-g.kr * (s.r - r_c), abs=1e-9)


def body_command(psi: float, vx: float, vy: float) -> tuple[float, float]:
    """(33) written out."""
    return vx * math.cos(psi) + vy * math.sin(psi), -vx * math.sin(psi) + vy * math.cos(psi)


def test_first_step_feeds_back_u_minus_u_c_with_the_dsc_feedforward() -> None:
    """(56) with the paper's zero filter start: feedback on u - u_c, not u - u^_c."""
    p, h = VesselParams(), 0.05
    g = Gains(filter_start="zero")
    traj = LineTrajectory(-25.0, -25.0, 1.0, 1.0)
    s = VesselState(-24.0, -26.5, 0.6, 1.2, 0.1, 0.05)
    out = Controller(p, g, traj).step(0.0, s, [], h)
    ex, ey = s.x + 25.0, s.y + 25.0
    assert (out.ex, out.ey) == pytest.approx((ex, ey))
    u_c, v_c = body_command(s.psi, -g.kx * ex + 1.0, -g.ky * ey + 1.0)  # (23), (24), (33)
    assert (out.u_c, out.v_c) == pytest.approx((u_c, v_c))
    # exact zero-order-hold filter from u^ = 0; derivative = mean slope over the step
    gain = (1.0 - math.exp(-h / g.t_d)) / h
    acc = derivative(p, s, out.tau_x_cmd, out.tau_psi_cmd)
    assert acc.u == pytest.approx(gain * u_c - g.ku * (s.u - u_c))
    assert acc.v == pytest.approx(gain * v_c - g.kv * (s.v - v_c))
    assert out.r_c == s.r  # r_c starts at the measured yaw rate


def test_command_start_gives_no_derivative_kick() -> None:
    p, g = VesselParams(), Gains(filter_start="command")
    s = VesselState(-24.0, -26.5, 0.6, 1.2, 0.1, 0.05)
    out = Controller(p, g, LineTrajectory(-25.0, -25.0, 1.0, 1.0)).step(0.0, s, [], 0.05)
    acc = derivative(p, s, out.tau_x_cmd, out.tau_psi_cmd)
    assert acc.u == pytest.approx(-g.ku * (s.u - out.u_c))
    assert acc.v == pytest.approx(-g.kv * (s.v - out.v_c))


def test_r_c_is_integrated_from_r_c_dot() -> None:
    p, g, h = VesselParams(), Gains(), 0.1
    ctrl = Controller(p, g, LineTrajectory(-25.0, -25.0, 1.0, 1.0))
    s = VesselState(-24.0, -26.5, 0.6, 1.2, 0.1, 0.05)
    first = ctrl.step(0.0, s, [], h)
    # r = r_c on the first step, so the commanded r-dot is r_c-dot itself (52)
    r_c_dot = derivative(p, s, first.tau_x_cmd, first.tau_psi_cmd).r
    second = ctrl.step(h, s._replace(r=-0.2), [], h)
    assert second.r_c == pytest.approx(s.r + h * r_c_dot)
    ctrl.reset()
    assert ctrl.step(2 * h, s._replace(r=0.3), [], h).r_c == 0.3


def test_filtered_command_is_rotated_to_the_body_frame() -> None:
    p, g = VesselParams(), Gains()
    ctrl = Controller(p, g, LineTrajectory(-25.0, -25.0, 1.0, 1.0))
    s = VesselState(-3.9, -3.6, 1.1, 1.0, 0.0, 0.0)  # 5.38 m from the target
    out = ctrl.step(20.0, s, [TargetState(0.5, -0.5, 0.0, 0.0, 5.0)], 0.02)
    assert out.safety.active
    # g(psi) [u_c, v_c] is the filter's NED velocity (36)
    c, sn = math.cos(s.psi), math.sin(s.psi)
    world = (out.u_c * c - out.v_c * sn, out.u_c * sn + out.v_c * c)
    assert world == pytest.approx((out.safety.vx, out.safety.vy))


def test_applied_forces_respect_the_actuator_limits() -> None:
    p = VesselParams()
    ctrl = Controller(p, Gains(filter_start="zero"), LineTrajectory(-25.0, -25.0, 1.0, 1.0))
    out = ctrl.step(0.0, VesselState(30.0, 40.0, -2.0, -1.0, 0.5, 0.4), [], 0.001)
    assert abs(out.tau_x_cmd) > p.tau_x_max_n or abs(out.tau_psi_cmd) > p.tau_psi_max_nm
    assert abs(out.t_left) <= p.thruster_max_n and abs(out.t_right) <= p.thruster_max_n
    assert out.tau_x == pytest.approx(out.t_left + out.t_right)
    assert out.tau_psi == pytest.approx((out.t_left - out.t_right) * p.thruster_separation_m / 2)


# --- tracking alone ----------------------------------------------------------------------

LINE = LineTrajectory(-25.0, -25.0, 1.0, 1.0)
CIRCLE = PathBuilder(0.0, 0.0, 0.0).arc(15.0, 6 * math.pi).build(1.0)  # 1 m/s, R = 15 m
STARTS = {
    "line": (LINE, VesselState(-27.0, -23.0, math.pi / 4, 1.0, 0.0, 0.0)),
    "circle": (CIRCLE, VesselState(-2.0, 1.0, 0.0, 1.0, 0.0, 0.0)),
}
CHECK_TIMES_S = (10.0, 20.0, 30.0, 40.0, 50.0, 59.0)


def track(path: str, rate_hz: int) -> SimResult:
    traj, start = STARTS[path]
    p = VesselParams()
    ctrl = Controller(p, Gains(), traj)
    return simulate(p, ctrl, start, [], 60.0, rate_hz, physics_hz=max(100, rate_hz))


def true_error(traj: Trajectory, res: SimResult, t: float) -> float:
    i = int(np.searchsorted(res.series["t"], t))
    d = traj.sample(float(res.series["t"][i]))
    return math.hypot(res.series["x"][i] - d.x, res.series["y"][i] - d.y)


@pytest.fixture(scope="module")
def tracking_runs() -> dict[tuple[str, int], SimResult]:
    return {(path, rate): track(path, rate) for path in STARTS for rate in RATES_HZ}


@pytest.mark.parametrize("rate_hz", RATES_HZ)
@pytest.mark.parametrize("path", sorted(STARTS))
def test_tracking_alone_converges(
    tracking_runs: dict[tuple[str, int], SimResult], path: str, rate_hz: int
) -> None:
    res = tracking_runs[(path, rate_hz)]
    traj = STARTS[path][0]
    assert np.all(np.isfinite(res.series["x"])) and np.all(np.isfinite(res.series["u"]))
    errors = [true_error(traj, res, t) for t in CHECK_TIMES_S]
    assert true_error(traj, res, 0.0) > 2.0
    # exponential decay: at least a third less every 10 s, and small at the end
    for before, after in itertools.pairwise(errors):
        assert after < 0.67 * before, errors
    assert errors[-1] < 0.06
    assert not np.any(res.series["filter_active"])
    # the same closed loop at every rate: within 2 cm of the 1 kHz run
    reference = tracking_runs[(path, 1000)]
    for t in CHECK_TIMES_S:
        assert true_error(traj, res, t) == pytest.approx(true_error(traj, reference, t), abs=0.02)


def test_tracking_on_the_circle_keeps_the_boat_turning_to_starboard(
    tracking_runs: dict[tuple[str, int], SimResult],
) -> None:
    res = tracking_runs[("circle", 20)]
    late = res.series["t"] > 30.0
    # clockwise circle of 15 m at 1 m/s: r = 1/15 rad/s
    assert np.mean(res.series["r"][late]) == pytest.approx(1.0 / 15.0, rel=0.05)
