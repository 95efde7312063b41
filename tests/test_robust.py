"""The robust mode's terms, each against an independent computation."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from usv_companion.control.allocation import allocate, combine
from usv_companion.control.barrier import FilterResult, TargetState, safety_filter
from usv_companion.control.controller import Controller
from usv_companion.control.gains import Gains
from usv_companion.control.guard import (
    _FAST_AHEAD_MPS,
    actuator_halfplanes,
    enforce,
    guard_rows,
)
from usv_companion.control.robust import (
    SafetyConfig,
    heading_demand,
    heading_stage,
    keep_moving,
    per_target_filter,
    predict,
    radii,
)
from usv_companion.control.trajectory import LineTrajectory
from usv_companion.model import VesselParams, VesselState, rk4_step

P = VesselParams()
LAM = 0.8

states = st.builds(
    VesselState,
    st.floats(-6, 6), st.floats(-6, 6), st.floats(-math.pi, math.pi),
    st.floats(-1.5, 2.5), st.floats(-0.5, 0.5), st.floats(-0.4, 0.4),
)  # fmt: skip
targets = st.builds(
    TargetState,
    st.floats(-20, 20), st.floats(-20, 20), st.floats(-1.5, 1.5), st.floats(-1.5, 1.5),
    st.just(5.0),
)  # fmt: skip


def distance_along(s: VesselState, tg: TargetState, tau: tuple[float, float], t: float) -> float:
    """||p(t) - p0(t)|| after integrating (15) for t seconds under a held input."""
    n = 200
    for _ in range(n):
        s = rk4_step(P, s, tau[0], tau[1], t / n)
    return math.hypot(s.x - (tg.x + tg.vx * t), s.y - (tg.y + tg.vy * t))


@settings(max_examples=60, deadline=None)
@given(s=states, tg=targets, z=st.tuples(st.floats(-1, 1), st.floats(-1, 1)))
def test_guard_row_is_the_second_order_barrier_of_the_model(s, tg, z) -> None:
    """a . z - c = h'' + 2 lam h' + lam^2 h, with h'' and h' by finite differences of (15)."""
    d0 = math.hypot(s.x - tg.x, s.y - tg.y)
    if not 5.5 < d0 < 18.0:
        return
    rows = guard_rows(P, s, [tg], LAM, horizon_m=1e9)
    assert len(rows) == 1
    a, b, c = rows[0]
    tau = (z[0] * P.tau_x_max_n, z[1] * P.tau_psi_max_nm)
    dt = 1e-3
    hp, hm = distance_along(s, tg, tau, dt), distance_along(s, tg, tau, -dt)
    h_dot = (hp - hm) / (2 * dt)
    h_ddot = (hp - 2 * d0 + hm) / dt**2
    expected = h_ddot + 2 * LAM * h_dot + LAM**2 * (d0 - tg.radius)
    assert a * z[0] + b * z[1] - c == pytest.approx(expected, abs=2e-3, rel=1e-3)


def _psi_and_rate(s: VesselState, tg: TargetState, tau: tuple[float, float]) -> tuple[float, float]:
    """psi = h'' + 2 lam h' + lam^2 h and its time derivative under a held input, from
    finite differences of the integrated distance."""
    def at(dt: float) -> list[float]:
        return [distance_along(s, tg, tau, k * dt) - tg.radius for k in (-2, -1, 0, 1, 2)]

    dt, wide = 1e-3, 5e-3  # the third derivative needs the wider stencil
    hs, hw = at(dt), at(wide)
    h1 = (hs[3] - hs[1]) / (2 * dt)
    h2 = (hs[3] - 2 * hs[2] + hs[1]) / dt**2
    h3 = (hw[4] - 2 * hw[3] + 2 * hw[1] - hw[0]) / (2 * wide**3)
    return h2 + 2 * LAM * h1 + LAM**2 * hs[2], h3 + 2 * LAM * h2 + LAM**2 * h1


@settings(max_examples=40, deadline=None)
@given(
    s=st.builds(
        VesselState,
        st.floats(-6, 6), st.floats(-6, 6), st.floats(-math.pi, math.pi),
        st.floats(-5, 5), st.floats(-0.5, 0.5), st.floats(-0.4, 0.4),
    ),
    tg=targets,
    z=st.tuples(st.floats(-1, 1), st.floats(-1, 1)),
)  # fmt: skip
def test_guard_row_astern_or_fast_judges_the_yaw_moment_ahead(s, tg, z) -> None:
    """Going astern or fast ahead, the row is psi + delta * (the yaw moment's part of
    psi-dot), both by finite differences of (15); slow ahead, the look-ahead changes
    nothing."""
    d0 = math.hypot(s.x - tg.x, s.y - tg.y)
    if not 5.5 < d0 < 18.0:
        return
    delta = 0.3
    (row,) = guard_rows(P, s, [tg], LAM, 1e9, lookahead_s=delta)
    if 0 <= s.u <= _FAST_AHEAD_MPS:
        assert [row] == guard_rows(P, s, [tg], LAM, 1e9)
        return
    tau = (z[0] * P.tau_x_max_n, z[1] * P.tau_psi_max_nm)
    psi, _ = _psi_and_rate(s, tg, tau)
    with_moment = _psi_and_rate(s, tg, (tau[0], P.tau_psi_max_nm))[1]
    without = _psi_and_rate(s, tg, (tau[0], 0.0))[1]
    expected = psi + delta * z[1] * (with_moment - without)
    a, b, c = row
    assert a * z[0] + b * z[1] - c == pytest.approx(expected, abs=5e-3, rel=2e-3)


HALF = actuator_halfplanes(P)


def reachable(tau_x: float, tau_psi: float) -> bool:
    made = combine(P, *allocate(P, tau_x, tau_psi))
    in_box = abs(tau_x) <= P.tau_x_max_n + 1e-6 and abs(tau_psi) <= P.tau_psi_max_nm + 1e-6
    return math.dist(made, (tau_x, tau_psi)) < 1e-6 and in_box


def test_actuator_halfplanes_are_exactly_what_the_two_thrusters_can_make() -> None:
    """z inside every half-plane <=> allocate() reproduces the (normalised) input."""
    rng = np.random.default_rng(7)
    for params in (P, dataclasses.replace(P, thruster_max_n=4500.0)):
        half = actuator_halfplanes(params)
        for zx, zp in rng.uniform(-1.3, 1.3, (2000, 2)):
            tau = (zx * params.tau_x_max_n, zp * params.tau_psi_max_nm)
            inside = all(a * zx + b * zp <= 1.0 + 1e-12 for a, b in half)
            made = combine(params, *allocate(params, *tau))
            exact = math.dist(made, tau) < 1e-6 and abs(zx) <= 1 and abs(zp) <= 1
            assert inside == exact


@settings(max_examples=40, deadline=None)
@given(s=states, tg=targets, z=st.tuples(st.floats(-1, 1), st.floats(-1, 1)))
def test_enforce_returns_the_closest_reachable_input_meeting_the_rows(s, tg, z) -> None:
    rows = guard_rows(P, s, [tg], LAM, horizon_m=1e9)
    if not rows:
        return
    zx, zp = z[0] * 0.5, z[1] * 0.5  # a reachable nominal (inside the diamond)
    tau = (zx * P.tau_x_max_n, zp * P.tau_psi_max_nm)
    g = enforce(P, HALF, *tau, rows)
    q = (g.tau_x / P.tau_x_max_n, g.tau_psi / P.tau_psi_max_nm)
    assert reachable(g.tau_x, g.tau_psi)
    a, b, c = rows[0]
    grid = np.linspace(-1, 1, 201)
    gx, gp = np.meshgrid(grid, grid)
    ok = (np.abs(gx) + np.abs(gp) <= 1.0) & (a * gx + b * gp >= c)
    if g.feasible:
        assert a * q[0] + b * q[1] >= c - 1e-9
        if ok.any():
            best = np.min(np.hypot(gx[ok] - zx, gp[ok] - zp))
            assert math.hypot(q[0] - zx, q[1] - zp) <= best + 1e-9
    else:
        assert not ok.any()


def test_enforce_splits_the_difference_between_targets_fore_and_aft() -> None:
    """Rows asking for opposite surge cannot both hold: both are relaxed equally (no surge,
    all the yaw moment that helps both); a slightly lopsided pair shifts the surge."""
    rows = [(20.0, 0.5, 1.0), (-20.0, 0.5, 1.0)]
    g = enforce(P, HALF, 0.0, 0.0, rows)
    assert not g.feasible
    assert abs(g.tau_x) < 1.0
    assert g.tau_psi == pytest.approx(P.tau_psi_max_nm, rel=1e-3)
    rows = [(20.0, 0.0, 2.0), (-20.0, 0.0, 1.0)]  # z_x >= 0.1 and z_x <= -0.05
    g = enforce(P, HALF, 0.0, 0.0, rows)
    assert g.tau_x / P.tau_x_max_n == pytest.approx(0.025, abs=1e-4)  # equal violations


def test_per_target_filter_is_the_paper_filter_for_one_target() -> None:
    rng = np.random.default_rng(3)
    cfg = SafetyConfig(boundary_speed_mps=0.0, max_speed_mps=100.0, tracking_relaxation=True)
    g = Gains()
    checked = 0
    for _ in range(1500):
        x, y, ex, ey = rng.uniform(-8, 8, 4)
        cmd = tuple(rng.uniform(-2, 2, 2))
        vd = tuple(rng.uniform(-1.5, 1.5, 2))
        tg = TargetState(*rng.uniform(-3, 3, 2), *rng.uniform(-1, 1, 2), 5.0)
        if math.hypot(x - tg.x, y - tg.y) < 5.2:
            continue
        ref = safety_filter(x, y, ex, ey, *cmd, *vd, [tg], g.alpha, g.beta, g.k)
        got = per_target_filter(x, y, ex, ey, cmd, vd, [tg], g, cfg)
        assert got.active == ref.active
        assert (got.vx, got.vy) == pytest.approx((ref.vx, ref.vy), abs=1e-9)
        checked += ref.active
    assert checked > 40


def test_without_relaxation_a_large_tracking_error_does_not_loosen_the_constraint() -> None:
    """The paper's J grows with x~.x~/2; the robust per-target constraint does not."""
    g, cfg = Gains(), SafetyConfig(boundary_speed_mps=0.0)
    tg = [TargetState(0.0, 0.0, 0.0, 0.0, 5.0)]
    towards = (-1.0, 0.0)  # at 6 m north of the target, 1 m/s straight at it
    small = per_target_filter(6.0, 0.0, 0.1, 0.0, towards, (0.0, 0.0), tg, g, cfg)
    large = per_target_filter(6.0, 0.0, 30.0, 0.0, towards, (0.0, 0.0), tg, g, cfg)
    assert small.active and large.active
    assert (large.vx, large.vy) == pytest.approx((small.vx, small.vy))
    paper = safety_filter(6.0, 0.0, 30.0, 0.0, *towards, 0.0, 0.0, tg, g.alpha, g.beta, g.k)
    assert not paper.active


@settings(max_examples=200, deadline=None)
@given(
    gx=st.floats(-5, 5), gy=st.floats(-5, 5), v=st.tuples(st.floats(-2, 2), st.floats(-2, 2)),
    nominal=st.tuples(st.floats(-2, 2), st.floats(-2, 2)),
    v0=st.tuples(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5)), speed=st.floats(0.05, 1.5),
)  # fmt: skip
def test_keep_moving_leaves_b_dot_alone_and_moves_along_the_boundary(
    gx, gy, v, nominal, v0, speed
) -> None:
    g = math.hypot(gx, gy)
    if g < 1e-3:
        return
    filt = FilterResult(v[0], v[1], 1.0, 2.0, 1.0, True, 0.0, g, gx, gy)
    vx, vy = keep_moving(filt, nominal, speed, v0)
    assert gx * vx + gy * vy == pytest.approx(gx * v[0] + gy * v[1], abs=1e-9)
    tx, ty = -gy / g, gx / g
    if tx * (nominal[0] - v0[0]) + ty * (nominal[1] - v0[1]) < 0:
        tx, ty = -tx, -ty  # the sense of the nominal command's tangential part
    along = tx * (vx - v0[0]) + ty * (vy - v0[1])
    assert along >= speed - 1e-9


def test_heading_demand_goes_astern_and_back_with_hysteresis() -> None:
    cfg = SafetyConfig(reverse_angle_deg=120.0)
    psi = 0.0
    # ahead: the bow follows the command
    d, astern = heading_demand(0.0, psi, 1.0, 0.2, False, cfg)
    assert not astern and d == pytest.approx(math.atan2(0.2, 1.0))
    # 150 deg off the bow: made astern, stern towards the command
    cmd = (math.cos(math.radians(150)), math.sin(math.radians(150)))
    d, astern = heading_demand(0.0, psi, *cmd, False, cfg)
    assert astern and d == pytest.approx(math.radians(150) - math.pi)
    # 100 deg off the bow while astern (80 deg off the stern): stays astern
    cmd = (math.cos(math.radians(100)), math.sin(math.radians(100)))
    assert heading_demand(d, psi, *cmd, True, cfg)[1]
    # 50 deg off the bow (130 deg off the stern): forward again
    cmd = (math.cos(math.radians(50)), math.sin(math.radians(50)))
    assert not heading_demand(d, psi, *cmd, True, cfg)[1]
    # a command too slow to have a direction keeps the demand; demands unwrap
    assert heading_demand(1.234, psi, 0.01, 0.0, False, cfg) == (1.234, False)
    d, _ = heading_demand(3.1, 3.1, -1.0, -0.05, False, cfg)
    assert d == pytest.approx(math.pi + math.atan2(0.05, 1.0))


def test_a_released_boat_goes_bow_first_whatever_the_command() -> None:
    """The encounter over (`released`): astern ends, and a command right behind the boat
    turns it round instead of backing it."""
    cfg = SafetyConfig(reverse_angle_deg=120.0)
    behind = (-1.0, 0.0)
    d, astern = heading_demand(0.0, 0.0, *behind, False, cfg)
    assert astern and d == pytest.approx(0.0)  # not released: backed, stern first
    d, astern = heading_demand(0.0, 0.0, *behind, True, cfg, released=True)
    assert not astern and abs(d) == pytest.approx(math.pi)
    d, astern = heading_demand(0.0, 0.0, *behind, False, cfg, released=True)
    assert not astern and abs(d) == pytest.approx(math.pi)
    assert heading_demand(1.234, 0.0, 0.01, 0.0, True, cfg, released=True) == (1.234, False)


def test_heading_stage_turns_the_boat_within_its_rate_and_lateral_limits() -> None:
    cfg = SafetyConfig()
    s = VesselState(0, 0, 0.0, 1.5, 0, 0)
    target = math.radians(90)
    h = 0.02
    peak = 0.0
    for _ in range(int(20 / h)):
        tx, tp = heading_stage(P, cfg, s, 1.5, 0.0, target, 0.0)
        tau = combine(P, *allocate(P, tx, tp))
        for _ in range(20):
            s = rk4_step(P, s, tau[0], tau[1], h / 20)
        peak = max(peak, abs(s.r))
    assert s.psi == pytest.approx(target, abs=math.radians(2))
    assert abs(s.u - 1.5) < 0.05
    limit = min(math.radians(cfg.max_yaw_rate_dps), cfg.lateral_accel_mps2 / 1.4)
    assert peak <= limit * 1.15


def test_radii_widen_by_the_declared_uncertainty_and_drop_far_targets() -> None:
    cfg = SafetyConfig(nav_accuracy_m=0.3, confidence_sigmas=3.0, guard_margin_m=0.05,
                       plan_margin_m=0.1, reaction_s=2.0, relevance_m=20.0)  # fmt: skip
    s = VesselState(0, 0, 0, 1, 0, 0)
    near = TargetState(10, 0, -0.5, 0, 5.0, 0.4)  # 0.5 m/s straight at the boat
    far = TargetState(100, 0, 0, 0, 5.0, 0.0)
    guard, plan = radii(cfg, s, [near, far])
    assert len(guard) == len(plan) == 1
    rho = 5.0 + 3.0 * math.hypot(0.3, 0.4) + 0.05
    assert guard[0].radius == pytest.approx(rho)
    assert plan[0].radius == pytest.approx(rho + 0.1 + 2.0 * 0.5)


def test_predict_moves_the_state_by_the_model_and_targets_by_their_velocity() -> None:
    s = VesselState(1, 2, 0.3, 1.2, 0.1, 0.05)
    tg = TargetState(5, 5, 1.0, -0.5, 5.0)
    s2, (t2,) = predict(P, s, [tg], (300.0, -200.0), 0.08)
    fine = s
    for _ in range(800):
        fine = rk4_step(P, fine, 300.0, -200.0, 1e-4)
    assert tuple(s2) == pytest.approx(tuple(fine), abs=1e-6)
    assert (t2.x, t2.y) == pytest.approx((5.08, 4.96))
    assert predict(P, s, [tg], (0, 0), 0.0) == (s, [tg])


def test_robust_controller_keeps_r_min_with_a_late_noisy_boat() -> None:
    """Case A geometry at 10 Hz with 100 ms delay and noise: the paper's law enters the
    circle; the robust mode does not (truth checked at every physics step)."""
    from usv_companion.control.targets import PlannedTarget
    from usv_companion.simulation.offline import simulate
    from usv_companion.simulation.realism import RealismConfig

    traj = LineTrajectory(-25, -25, 1, 1)
    s0 = VesselState(-25, -25, math.pi / 4, math.sqrt(2), 0, 0)
    tgt = [PlannedTarget("buoy", LineTrajectory(0.5, -0.5, 0, 0), 5.0)]
    real = RealismConfig(position_noise_m=0.05, heading_noise_deg=0.3, sensor_delay_s=0.1)
    out = {}
    for mode in ("paper", "robust"):
        c = Controller(P, Gains(filter_start="command"), traj, SafetyConfig(mode=mode,
                       nav_accuracy_m=0.05))  # fmt: skip
        out[mode] = simulate(P, c, s0, tgt, 45.0, 10.0, 200.0, real, seed=4).min_distance
    assert out["paper"] < 5.0 <= out["robust"] < 5.7


def _run(targets, duration: float, traj=None, rate: float = 20.0):
    from usv_companion.simulation.offline import simulate

    traj = traj or LineTrajectory(-25, 0, 1.0, 0.0)  # north along y = 0 at 1 m/s
    d0 = traj.sample(0.0)
    s0 = VesselState(d0.x, d0.y, math.atan2(d0.vy, d0.vx), math.hypot(d0.vx, d0.vy), 0, 0)
    c = Controller(P, Gains(filter_start="command"), traj, SafetyConfig())
    return simulate(P, c, s0, targets, duration, rate, 200.0)


def test_blocked_plan_holds_outside_without_spinning() -> None:
    """Two overlapping circles across the path: no way through. The boat stays outside,
    settles, and does not spin."""
    from usv_companion.control.targets import PlannedTarget

    wall = [
        PlannedTarget(f"t{i}", LineTrajectory(0.0, y, 0, 0), 5.0) for i, y in enumerate((-4, 4))
    ]
    res = _run(wall, 70.0)
    s = res.series
    assert res.min_clearance >= 0.0
    late = s["t"] > 50.0
    assert np.all(s["x"][late] < -3.0)  # still on the near side
    assert np.max(np.abs(s["r"][late])) < 0.2  # rad/s: holding, not spinning
    assert np.ptp(np.unwrap(s["psi"][late])) < math.pi  # no full turns


def test_a_target_parked_on_the_path_is_passed_and_the_plan_resumed() -> None:
    """A slow target sitting across the path: the boat goes round it and is back on the
    plan (below 0.2 m) once past."""
    from usv_companion.control.targets import PlannedTarget

    res = _run([PlannedTarget("parked", LineTrajectory(0.0, 0.3, 0.0, 0.1), 5.0)], 70.0)
    s = res.series
    assert res.min_clearance >= 0.0
    assert s["tracking_error"][-1] < 0.2
    assert s["filter_active"].any()


def test_a_faster_target_closing_in_is_reported_before_it_gets_in() -> None:
    """A 15 m/s boat crossing at right angles towards a boat planned at 1 m/s: outside the
    guarantee, so the step output says so (outpaced) before the closest approach (the
    robust boat brakes hard enough to stay out here, but nothing promises it)."""
    from usv_companion.control.targets import PlannedTarget

    chaser = PlannedTarget("chaser", LineTrajectory(-15.0, -150.0, 0.0, 15.0), 5.0)
    res = _run([chaser], 20.0)
    s = res.series
    flagged = np.flatnonzero(s["outpaced"] > 0)
    assert len(flagged)
    closest = s["t"][np.argmin(s["nearest_distance"])]
    assert s["t"][flagged[0]] < min(closest, res.first_inside_s or math.inf)
    slow = PlannedTarget("slow", LineTrajectory(-45.0, 0.0, 0.8, 0.0), 5.0)
    assert not np.any(_run([slow], 30.0).series["outpaced"] > 0)
