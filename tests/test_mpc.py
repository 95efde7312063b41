"""The MPC-CBF baseline of Sec. VI: the NLP's solution honours (61b)-(61f), the controller
plugs into the simulator, and CasADi stays optional.

The solver tests need the `mpc` extra and are skipped without it (CI installs `.[dev]`).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import subprocess
import sys
from pathlib import Path

import pytest

from usv_companion.control.barrier import TargetState
from usv_companion.control.targets import PlannedTarget
from usv_companion.control.trajectory import LineTrajectory
from usv_companion.model import VesselParams, VesselState, rk4_step
from usv_companion.settings.mission import Mission, MissionError, load_mission
from usv_companion.simulation.offline import simulate

REPO = Path(__file__).resolve().parents[1]

#: Case B (Sec. V.A): plan x_d = y_d = t - 25, target on x0 = 0, y0 = t - 25.
PLAN = LineTrajectory(-25.0, -25.0, 1.0, 1.0)
PARAMS = VesselParams(thruster_max_n=4500.0)


@pytest.fixture
def mpc() -> object:
    pytest.importorskip("casadi")
    from usv_companion.control.mpc import MpcCbfController

    return MpcCbfController(PARAMS, PLAN, n_targets=1)


def on_plan(t: float, lateral_m: float = 0.0) -> VesselState:
    """The Case B start state at time t, `lateral_m` to port of the plan."""
    d = PLAN.sample(t)
    q = math.sqrt(0.5)
    return VesselState(d.x + lateral_m * q, d.y - lateral_m * q, math.pi / 4, math.sqrt(2), 0, 0)


def crossing_target(t: float) -> TargetState:
    return TargetState(0.0, t - 25.0, 0.0, 1.0, 5.0)


def test_casadi_is_imported_only_when_an_mpc_is_built() -> None:
    code = (
        "import sys, usv_companion.assemble, usv_companion.control.mpc, usv_companion.benchmarks;"
        "print('casadi' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_one_solve_near_the_target_honours_every_constraint(mpc: object) -> None:
    t = 19.0  # the target is 7 m away and closing: the CBF rows matter
    s = on_plan(t)
    out = mpc.step(t, s, [crossing_target(t)], 0.02)
    plan = mpc.plan
    assert plan is not None and plan.success
    st = mpc.settings
    # (61f): h(x_{n+1}) >= (1 - gamma) h(x_n) along the predicted horizon, target moving.
    h = [row[0] for row in plan.h]
    assert len(h) == st.horizon + 1
    for now, nxt in itertools.pairwise(h):
        assert nxt >= (1.0 - st.gamma) * now - 1e-5
    assert min(h) > 0  # the whole predicted path stays outside the circle
    # (65b) on every input, (65a) on every predicted state.
    for tau_x, tau_psi in plan.inputs:
        assert abs(tau_x) <= PARAMS.tau_x_max_n * (1 + 1e-6)
        assert abs(tau_psi) <= PARAMS.tau_psi_max_nm * (1 + 1e-6)
    for x in plan.states[1:]:
        assert abs(x[0]) <= 100 and abs(x[1]) <= 100
        assert -math.pi / 4 - 1e-6 <= x[2] <= 3 * math.pi / 4 + 1e-6
    # (61b)/(61d): the prediction starts at the measured state and is the plant's RK4.
    assert plan.states[0] == tuple(s)
    for x, u, nxt in zip(plan.states, plan.inputs, plan.states[1:], strict=False):
        ref = rk4_step(PARAMS, VesselState(*x), *u, st.ts)
        assert max(abs(a - b) for a, b in zip(ref, nxt, strict=True)) < 1e-6
    # The command is the first input; the report reads like a filter result.
    assert (out.tau_x_cmd, out.tau_psi_cmd) == plan.inputs[0]
    assert pytest.approx(h[0]) == out.safety.B
    assert out.safety.I <= out.safety.J + 1e-5


def test_input_is_held_between_solves(mpc: object) -> None:
    t = 10.0
    first = mpc.step(t, on_plan(t), [crossing_target(t)], 0.02)
    for k in range(1, 10):
        tk = t + 0.02 * k
        out = mpc.step(tk, on_plan(tk, 0.1), [crossing_target(tk)], 0.02)
        assert (out.tau_x, out.tau_psi) == (first.tau_x, first.tau_psi)
        assert out.ex != first.ex  # the tracking error is of the state given now
    assert mpc.solves == 1
    mpc.step(t + 0.2, on_plan(t + 0.2), [crossing_target(t + 0.2)], 0.02)
    assert mpc.solves == 2
    mpc.reset()
    assert mpc.plan is None and mpc.solves == 0


def test_closed_loop_tracking_improves_from_an_offset(mpc: object) -> None:
    start = on_plan(0.0, lateral_m=3.0)
    far = PlannedTarget("far", LineTrajectory(80.0, -80.0, 0.0, 0.0), 5.0)
    res = simulate(PARAMS, mpc, start, [far], duration_s=6.0, rate_hz=50.0, physics_hz=1000.0)
    err = res.series["tracking_error"]
    assert res.finite and mpc.failures == 0
    assert err[0] == pytest.approx(3.0)
    assert err[-1] < 0.5 * err[0]


def test_closed_loop_keeps_r_min_from_the_moving_target() -> None:
    pytest.importorskip("casadi")
    from usv_companion.control.mpc import MpcCbfController

    t0 = 16.0  # Case B from t = 16 s: the approach and the run along the moving circle
    plan = LineTrajectory(-25.0 + t0, -25.0 + t0, 1.0, 1.0)
    target = PlannedTarget("vessel", LineTrajectory(0.0, -25.0 + t0, 0.0, 1.0), 5.0)
    c = MpcCbfController(PARAMS, plan, n_targets=1)
    start = VesselState(*plan.sample(0.0)[:2], math.pi / 4, math.sqrt(2), 0.0, 0.0)
    res = simulate(PARAMS, c, start, [target], duration_s=8.0, rate_hz=50.0)
    assert res.finite and c.failures == 0
    assert res.series["filter_active"].any()
    assert res.min_distance > 4.99  # on the 1 kHz ground truth, between the 0.2 s samples


def test_mission_key_selects_the_mpc() -> None:
    from usv_companion.assemble import controller, plan

    def build_controller(m: Mission) -> object:
        return controller(m, plan(m).trajectory)

    m = load_mission(REPO / "config" / "case_b.yaml")
    assert m.controller == "rcbf"
    mpc_mission = dataclasses.replace(m, controller="mpc_cbf")
    try:
        import casadi  # noqa: F401
    except ImportError:
        with pytest.raises(MissionError, match="pip install"):
            build_controller(mpc_mission)
        return
    from usv_companion.control.mpc import MpcCbfController

    c = build_controller(mpc_mission)
    assert isinstance(c, MpcCbfController)
    assert type(build_controller(m)).__name__ == "Controller"
