"""The lock-step simulator: controller sampling, zero-order hold, RK4 plant, ground truth."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pytest

from usv_companion.control.barrier import TargetState
from usv_companion.control.controller import Controller, StepResult
from usv_companion.control.gains import Gains
from usv_companion.control.targets import PlannedTarget
from usv_companion.control.trajectory import LineTrajectory
from usv_companion.model import VesselParams, VesselState, rk4_step
from usv_companion.simulation.offline import COLUMNS, SimResult, simulate

PLAN = LineTrajectory(-25.0, -25.0, 1.0, 1.0)  # eq. (58)
START = VesselState(-25.0, -25.0, math.pi / 4, math.sqrt(2.0), 0.0, 0.0)
BUOY = PlannedTarget("buoy", LineTrajectory(0.5, -0.5, 0.0, 0.0), 5.0)
CROSSING = PlannedTarget("vessel", LineTrajectory(0.0, -25.0, 0.0, 1.0), 5.0)


class RecordingController(Controller):
    """The paper's controller, remembering when it was called and with what period."""

    def __init__(self, params: VesselParams) -> None:
        super().__init__(params, Gains(), PLAN)
        self.calls: list[tuple[float, float]] = []

    def step(
        self,
        t: float,
        s: VesselState,
        targets: Sequence[TargetState],
        h: float,
        age: float = 0.0,
    ) -> StepResult:
        self.calls.append((t, h))
        return super().step(t, s, targets, h, age)


def run(rate_hz: float, duration_s: float = 30.0, physics_hz: float = 1000.0) -> SimResult:
    p = VesselParams()
    return simulate(p, Controller(p, Gains(), PLAN), START, [BUOY], duration_s, rate_hz, physics_hz)


def test_controller_is_sampled_at_its_rate_with_its_period() -> None:
    p = VesselParams()
    ctrl = RecordingController(p)
    res = simulate(p, ctrl, START, [BUOY], 3.0, 20.0, 1000.0)
    assert len(ctrl.calls) == 60
    np.testing.assert_allclose([t for t, _ in ctrl.calls], np.arange(60) / 20.0, atol=1e-12)
    assert all(h == pytest.approx(0.05) for _, h in ctrl.calls)
    np.testing.assert_allclose(res.series["t"], np.arange(60) / 20.0, atol=1e-12)
    assert set(res.series) == set(COLUMNS)


def test_plant_is_rk4_at_physics_rate_with_the_command_held() -> None:
    """Re-integrating each control interval with its logged forces held reproduces the next
    logged state exactly: zero-order hold, `physics_hz / rate_hz` RK4 sub-steps."""
    res = run(10.0, 40.0)
    s = res.series
    p = VesselParams()
    assert np.any(s["filter_active"])  # covers the safety manoeuvre
    for n in range(len(s["t"]) - 1):
        state = VesselState(*(float(s[k][n]) for k in ("x", "y", "psi", "u", "v", "r")))
        for _ in range(100):
            state = rk4_step(p, state, float(s["tau_x"][n]), float(s["tau_psi"][n]), 1e-3)
        expected = [s[k][n + 1] for k in ("x", "y", "psi", "u", "v", "r")]
        np.testing.assert_allclose(state, expected, rtol=0, atol=1e-9)


def test_runs_are_deterministic() -> None:
    p = VesselParams()
    a = simulate(p, Controller(p, Gains(), PLAN), START, [CROSSING], 30.0, 20.0)
    b = simulate(p, Controller(p, Gains(), PLAN), START, [CROSSING], 30.0, 20.0)
    for name in COLUMNS:
        np.testing.assert_array_equal(a.series[name], b.series[name])
    assert a.min_distance == b.min_distance


def test_ground_truth_distance_is_checked_between_control_samples() -> None:
    res = run(10.0)
    sampled = float(np.min(res.series["nearest_distance"]))
    assert res.min_distance <= sampled
    # the boat moves at most ~2 m/s: between samples it cannot get 0.2 m closer than sampled
    assert res.min_distance > sampled - 2.0 * 0.1
    assert res.min_clearance == pytest.approx(res.min_distance - 5.0)


def test_moving_target_is_logged_along_its_motion() -> None:
    p = VesselParams()
    res = simulate(p, Controller(p, Gains(), PLAN), START, [CROSSING], 10.0, 20.0)
    t = res.series["t"]
    np.testing.assert_allclose(res.target_paths["vessel"][:, 0], 0.0)
    np.testing.assert_allclose(res.target_paths["vessel"][:, 1], t - 25.0)


def test_physics_rate_must_be_a_multiple_of_the_control_rate() -> None:
    with pytest.raises(ValueError, match="whole multiple"):
        run(30.0, 1.0)


def test_divergence_stops_the_run_and_is_reported() -> None:
    class Broken(Controller):
        def step(
            self,
            t: float,
            s: VesselState,
            targets: Sequence[TargetState],
            h: float,
            age: float = 0.0,
        ) -> StepResult:
            out = super().step(t, s, targets, h, age)
            return out._replace(t_left=math.nan, tau_x=math.nan) if t >= 1.0 else out

    p = VesselParams()
    res = simulate(p, Broken(p, Gains(), PLAN), START, [BUOY], 10.0, 10.0)
    assert not res.finite
    assert len(res.series["t"]) == 11  # stopped after the first bad interval


def test_run_without_targets_is_finite() -> None:
    """No target: nearest_distance is inf, which must not make the run count as diverged."""
    p = VesselParams()
    res = simulate(p, Controller(p, Gains(), PLAN), START, [], 5.0, 20.0)
    assert np.all(np.isfinite(res.series["x"]))
    assert res.finite
