"""The look-ahead nominal stage (`safety.lookahead`, issue 27, off by default).

Its geometry checked independently of how it is built (the detour keeps its circle, is
tangent where it changes arcs, the reference and its velocity are continuous and the
velocity is the reference's derivative); the composition of several targets' detours
against what each alone gives (one target: the single detour; far apart: each its own;
on one side of a straight plan: every circle kept, the largest deviation the largest
single one's; pushing opposite ways: close to their sum; the order of the list
irrelevant); the paper's Cases A, B and C with the setting on at 10, 20 and 50 Hz: min
distance in [5.0, 5.3] m, max tracking error against the original plan at most 5.0 m in
A and C and 7.3 m in B, back on the plan bow first; and three hand-made missions with
two and three buoys, whose tracking error is that of the one path round them all.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest

from usv_companion import assemble
from usv_companion.commands.campaign import load_spec
from usv_companion.control.barrier import TargetState
from usv_companion.control.lookahead import _TOWARDS_M, detour, profile
from usv_companion.control.robust import SafetyConfig, radii
from usv_companion.control.trajectory import (
    LineTrajectory,
    PathBuilder,
    Trajectory,
    TrajectoryPoint,
)
from usv_companion.model import VesselState
from usv_companion.settings.mission import TargetConfig, load_mission
from usv_companion.simulation.offline import SimResult

CONFIG = Path(__file__).resolve().parents[1] / "config"
R_MIN = 5.0
RATES_HZ = (10, 20, 50)
MAX_ERROR_M = {"a": 5.0, "b": 7.3, "c": 5.0}
FILLET = 40.0


def test_on_by_default() -> None:
    assert SafetyConfig().lookahead is True
    for case in "abc":
        assert load_mission(CONFIG / f"case_{case}.yaml").safety.lookahead is True


# --- geometry -----------------------------------------------------------------------------


@pytest.mark.parametrize("b", [-1.0, 0.0, 0.5, 0.707, 3.0, 5.0])
@pytest.mark.parametrize("fillet", [2.0, 10.0, FILLET])
def test_the_detour_keeps_its_circle_and_deviates_by_r_minus_b_at_most(
    b: float, fillet: float
) -> None:
    radius = 5.1
    a = np.linspace(-80.0, 80.0, 40001)
    lat = np.array([profile(x, b, radius, fillet)[0] for x in a])
    assert np.all(lat >= 0.0)
    # the circle is centred b below the line: the detour's points keep its radius
    assert np.all(np.hypot(a, b + lat) >= radius - 1e-9)
    assert np.max(lat) == pytest.approx(max(radius - b, 0.0), abs=1e-9)
    assert profile(0.0, b, radius, fillet)[0] == pytest.approx(max(radius - b, 0.0))


@pytest.mark.parametrize("b", [0.0, 0.707, 3.0])
def test_the_detour_is_c1_and_tangent_to_its_circle_where_it_meets_it(b: float) -> None:
    radius, fillet = 5.1, 10.0
    a1 = math.sqrt((radius - b) * (radius + b + 2 * fillet))
    joint = a1 * radius / (radius + fillet)
    eps = 1e-7
    for x in (-a1, -joint, joint, a1):
        lo, hi = profile(x - eps, b, radius, fillet), profile(x + eps, b, radius, fillet)
        assert lo[0] == pytest.approx(hi[0], abs=1e-6)  # the offset is continuous
        assert lo[1] == pytest.approx(hi[1], abs=1e-4)  # so is its slope
    # at the joint the curve touches the circle: on it, its tangent normal to the radius
    lat, slope, _ = profile(joint, b, radius, fillet)
    assert math.hypot(joint, b + lat) == pytest.approx(radius, abs=1e-9)
    assert joint * 1.0 + (b + lat) * slope == pytest.approx(0.0, abs=1e-9)
    # the slope is the offset's derivative, and its derivative in b too
    for x in np.linspace(-a1 + 0.01, a1 - 0.01, 97):
        lat, slope, d_b = profile(x, b, radius, fillet)
        num_a = profile(x + 1e-6, b, radius, fillet)[0] - profile(x - 1e-6, b, radius, fillet)[0]
        num_b = profile(x, b + 1e-6, radius, fillet)[0] - profile(x, b - 1e-6, radius, fillet)[0]
        assert slope == pytest.approx(num_a / 2e-6, rel=1e-4, abs=1e-5)
        assert d_b == pytest.approx(num_b / 2e-6, rel=1e-4, abs=1e-5)


@pytest.mark.parametrize("b", [-5.0, -2.0, -1.0001])
def test_a_line_far_beyond_the_centre_is_detoured_as_if_half_a_fillet_beyond(b: float) -> None:
    radius, fillet = 5.1, 2.0
    for a in np.linspace(-20.0, 20.0, 4001):
        assert profile(a, b, radius, fillet) == (*profile(a, -1.0, radius, fillet)[:2], 0.0)


def test_a_plan_whose_relative_line_misses_the_circle_is_left_alone() -> None:
    """Even with the boat far off its plan on the target's side."""
    d = LineTrajectory(0.0, 0.0, 1.0, 0.0).sample(0.0)
    tg = TargetState(3.0, 8.0, 0.0, 0.0, 5.0)
    assert detour(d, 0.0, 30.0, [tg], 0.0, FILLET, 1.0) == d
    assert detour(d, 0.0, 30.0, [tg._replace(y=4.0)], 0.0, FILLET, 1.0) != d


def _curved() -> Trajectory:
    return PathBuilder(-30.0, -4.0, 0.0).line(20.0).arc(25.0, 1.2).line(30.0).build(1.5)


def _at(along: float, across: float) -> tuple[float, float]:
    """A point of Case A's plan frame: `along` past the origin in the plan's direction
    (north-east), `across` to its left (north-west)."""
    r = math.sqrt(0.5)
    return (along - across) * r, (along + across) * r


def _buoy(along: float, across: float, radius: float = 5.1) -> TargetState:
    return TargetState(*_at(along, across), 0.0, 0.0, radius)


CASE_A_LINE = LineTrajectory(-25.0, -25.0, 1.0, 1.0)

CASES: dict[str, tuple[Trajectory, list[TargetState]]] = {
    "line, buoy": (CASE_A_LINE, [TargetState(0.5, -0.5, 0, 0, 5.1)]),
    "line, crossing": (CASE_A_LINE, [TargetState(0, -25, 0, 1, 5.1)]),
    "arc, buoy": (_curved(), [TargetState(4.0, 4.0, 0.0, 0.0, 5.1)]),
    "arc, moving": (_curved(), [TargetState(-5.0, 10.0, 0.2, -0.3, 5.1)]),
    "line, two buoys on one side": (CASE_A_LINE, [_buoy(0.0, -2.0), _buoy(8.0, -2.0)]),
    "line, buoys either side": (CASE_A_LINE, [_buoy(0.0, -2.0), _buoy(12.0, 3.5)]),
    "arc, two moving": (
        _curved(),
        [TargetState(-5.0, 10.0, 0.2, -0.3, 5.1), TargetState(10.0, 0.0, -0.3, 0.1, 5.1)],
    ),
    "line, buoy and crossing": (
        CASE_A_LINE,
        [TargetState(0.5, -0.5, 0, 0, 5.1), TargetState(8.0, -20.0, 0.0, 1.0, 5.1)],
    ),
}


def _moved(targets: list[TargetState], t: float) -> list[TargetState]:
    return [tg._replace(x=tg.x + tg.vx * t, y=tg.y + tg.vy * t) for tg in targets]


@pytest.mark.parametrize("name", list(CASES))
def test_the_reference_and_its_velocity_are_continuous_and_consistent(name: str) -> None:
    """Sampled every millisecond over the encounter, with the boat on the reference: no
    jump in the reference or its velocity, and the velocity is the reference's own
    derivative (central differences), on lines, arcs and past the joints between them."""
    traj, tgs = CASES[name]
    dt = 1e-3
    ts = np.arange(0.0, 50.0, dt)
    pos, vel = np.empty((len(ts), 2)), np.empty((len(ts), 2))
    boat = (traj.sample(0.0).x, traj.sample(0.0).y)
    moved = False
    for i, t in enumerate(ts):
        ref = detour(traj.sample(t), boat[0], boat[1], _moved(tgs, t), 0.0, FILLET, 1.0)
        pos[i], vel[i] = (ref.x, ref.y), (ref.vx, ref.vy)
        moved |= ref != traj.sample(t)
        boat = (ref.x, ref.y)
    assert moved
    step = np.hypot(*np.diff(pos, axis=0).T)
    assert np.max(step) < 5.0 * dt * np.max(np.hypot(*vel.T))
    assert np.max(np.hypot(*np.diff(vel, axis=0).T)) < 0.01
    central = (pos[2:] - pos[:-2]) / (2 * dt)
    assert np.max(np.hypot(*(central - vel[1:-1]).T)) < 1e-3


@pytest.mark.parametrize("name", ["line, buoy", "line, crossing"])
def test_on_a_straight_plan_the_reference_keeps_the_circle(name: str) -> None:
    traj, tgs = CASES[name]
    for t in np.arange(0.0, 50.0, 0.01):
        (target,) = _moved(tgs, t)
        d = traj.sample(t)
        ref = detour(d, d.x, d.y, [target], 0.0, FILLET, 1.0)
        assert math.hypot(ref.x - target.x, ref.y - target.y) >= target.radius - 1e-9


def test_a_plan_through_a_moving_target_is_detoured_astern_of_it() -> None:
    """Case B's geometry: the plan meets the target's centre; the reference passes behind
    it (west of a target going east), on the same side at every instant."""
    traj, (tg,) = CASES["line, crossing"]
    for t in np.arange(10.0, 40.0, 0.5):
        target = tg._replace(y=tg.y + tg.vy * t)
        d = traj.sample(t)
        ref = detour(d, d.x, d.y, [target], 0.0, FILLET, 1.0)
        assert ref.y - d.y <= 0.0
    d = traj.sample(25.0)
    ref = detour(d, d.x, d.y, [tg._replace(y=0.0)], 0.0, FILLET, 1.0)
    assert ref.y == pytest.approx(-tg.radius)


def test_far_targets_and_targets_moving_with_the_plan_leave_it_alone() -> None:
    d = LineTrajectory(0.0, 0.0, 1.0, 0.0).sample(0.0)
    assert detour(d, 0.0, 0.0, [TargetState(0.0, 90.0, 0.0, 0.0, 5.0)], 0.0, FILLET, 1.0) == d
    assert detour(d, 0.0, 0.0, [TargetState(3.0, 0.0, 1.0, 0.0, 5.0)], 0.0, FILLET, 1.0) == d


# --- several targets: the detours composed ------------------------------------------------


def _single(d: TrajectoryPoint, x: float, y: float, tg: TargetState) -> tuple[float, float]:
    """The single detour's position, built here from `profile` alone: the plan point
    moved l(a, b) along the normal of its velocity relative to `tg`, on the boat's side."""
    wx, wy = d.vx - tg.vx, d.vy - tg.vy
    speed = math.hypot(wx, wy)
    tx, ty, nx, ny = wx / speed, wy / speed, -wy / speed, wx / speed
    b_plus = (d.x - tg.x) * nx + (d.y - tg.y) * ny
    if abs(b_plus) >= tg.radius:
        return d.x, d.y
    side = 1.0 if (x - tg.x) * nx + (y - tg.y) * ny - (tg.vx * nx + tg.vy * ny) >= 0 else -1.0
    lat = profile((d.x - tg.x) * tx + (d.y - tg.y) * ty, side * b_plus, tg.radius, FILLET)[0]
    return d.x + side * lat * nx, d.y + side * lat * ny


@pytest.mark.parametrize("name", ["line, buoy", "line, crossing", "arc, buoy", "arc, moving"])
def test_with_one_target_the_reference_is_its_single_detour(name: str) -> None:
    traj, tgs = CASES[name]
    for t in np.arange(0.0, 50.0, 0.05):
        d = traj.sample(t)
        (tg,) = _moved(tgs, t)
        ref = detour(d, d.x + 0.3, d.y - 0.2, [tg], 0.0, FILLET, 1.0)
        assert (ref.x, ref.y) == pytest.approx(_single(d, d.x + 0.3, d.y - 0.2, tg), abs=1e-12)


def test_far_apart_targets_get_each_its_own_detour() -> None:
    """Two buoys 60 m apart along the plan and a vessel crossing it 117 m further on: at
    every instant the reference is, to the bit, the single detour of the one target the
    plan is passing, or the plan."""
    tgs = [_buoy(0.0, -2.0), _buoy(60.0, 1.0), TargetState(20.0, 231.0, 0.7071, -0.7071, 5.1)]
    active = set()
    for t in np.arange(0.0, 200.0, 0.05):
        d = CASE_A_LINE.sample(t)
        now = _moved(tgs, t)
        singles = [detour(d, d.x, d.y, [tg], 0.0, FILLET, 1.0) for tg in now]
        moved = [i for i, one in enumerate(singles) if one != d]
        assert len(moved) <= 1
        active.update(moved)
        assert detour(d, d.x, d.y, now, 0.0, FILLET, 1.0) == (singles[moved[0]] if moved else d)
    assert active == {0, 1, 2}


def test_on_one_side_of_a_straight_plan_every_circle_is_kept_at_the_largest_detour() -> None:
    """Two or three buoys whose circles the plan crosses, all on its right and passed on
    its left, in 200 random draws: the composed reference keeps every circle, is nowhere
    nearer the plan than any single detour, and deviates from it at most as far as the
    largest single detour does (adding the offsets deviated by their sum)."""
    rng = np.random.default_rng(27)
    traj = LineTrajectory(-60.0, 0.0, 1.0, 0.0)
    for _ in range(200):
        tgs = [
            TargetState(rng.uniform(-15.0, 15.0), -rng.uniform(0.0, 4.5), 0.0, 0.0, 5.1)
            for _ in range(rng.integers(2, 4))
        ]
        peak = peak_single = 0.0
        for t in np.arange(0.0, 120.0, 0.1):
            d = traj.sample(t)
            ref = detour(d, d.x, d.y, tgs, 0.0, FILLET, 1.0)
            single = max(detour(d, d.x, d.y, [tg], 0.0, FILLET, 1.0).y for tg in tgs)
            for tg in tgs:
                assert math.hypot(ref.x - tg.x, ref.y - tg.y) >= tg.radius - 1e-9
            assert ref.x == d.x
            assert ref.y >= single - 1e-12
            peak, peak_single = max(peak, ref.y), max(peak_single, single)
        assert peak == pytest.approx(peak_single, abs=1e-9)


def test_detours_pushing_opposite_ways_are_near_their_sum() -> None:
    """A buoy right of the plan passed on its left, then one left of it passed on its
    right, their detours overlapping: the composed offset stays within _TOWARDS_M / 2 of
    the sum of the two single offsets; neither detour undoes the other."""
    tgs = [_buoy(0.0, -2.0), _buoy(12.0, 3.0)]
    overlap = 0
    for t in np.arange(0.0, 60.0, 0.05):
        d = CASE_A_LINE.sample(t)
        singles = [detour(d, d.x, d.y, [tg], 0.0, FILLET, 1.0) for tg in tgs]
        total = sum(one.x - d.x for one in singles), sum(one.y - d.y for one in singles)
        ref = detour(d, d.x, d.y, tgs, 0.0, FILLET, 1.0)
        gap = math.hypot(ref.x - d.x - total[0], ref.y - d.y - total[1])
        assert gap <= 0.5 * _TOWARDS_M + 1e-9
        overlap += all(one != d for one in singles)
    assert overlap > 100


def test_the_order_of_the_targets_does_not_matter() -> None:
    """Three targets, two moving, on the curved plan: every order of the list gives the
    same reference, to the bit."""
    tgs = [
        TargetState(-5.0, 10.0, 0.2, -0.3, 5.1),
        TargetState(4.0, 4.0, 0.0, 0.0, 5.1),
        TargetState(10.0, 0.0, -0.3, 0.1, 5.1),
    ]
    traj = _curved()
    moved = 0
    for t in np.arange(0.0, 50.0, 0.1):
        d, now = traj.sample(t), _moved(tgs, t)
        refs = {detour(d, d.x, d.y, list(p), 0.0, FILLET, 1.0) for p in itertools.permutations(now)}
        assert len(refs) == 1
        moved += refs != {d}
    assert moved > 100


# --- the paper's cases with the setting on ---------------------------------------------------


@pytest.fixture(scope="module", params=[(c, r) for c in "abc" for r in RATES_HZ], ids=str)
def run(request: pytest.FixtureRequest) -> tuple[str, SimResult]:
    """(case, the run of that case at that rate with `safety.lookahead: true`)."""
    case, rate = request.param
    m = load_mission(CONFIG / f"case_{case}.yaml")
    safety = dataclasses.replace(m.safety, lookahead=True)
    sim = dataclasses.replace(m.sim, rate_hz=float(rate))
    return case, assemble.run_offline(dataclasses.replace(m, safety=safety).with_sim(sim))


def test_with_the_lookahead_the_boat_keeps_5_0_to_5_3_m(run: tuple[str, SimResult]) -> None:
    assert R_MIN <= run[1].min_distance <= R_MIN + 0.3


def test_with_the_lookahead_the_tracking_error_meets_issue_27(run: tuple[str, SimResult]) -> None:
    """Against the original plan: A and C within 5.0 m (the MPC-CBF: 4.58 m in A), B
    within 7.3 m."""
    case, res = run
    assert np.max(res.series["tracking_error"]) <= MAX_ERROR_M[case]


def test_with_the_lookahead_the_boat_ends_on_its_plan_bow_first(run: tuple[str, SimResult]) -> None:
    s = run[1].series
    late = s["t"] > s["t"][-1] - 5.0
    assert np.all(s["tracking_error"][late] < 0.05)
    assert np.all(s["u"][late] > 1.3)


def test_with_the_lookahead_the_boat_never_backs_out_nor_needs_the_backup(
    run: tuple[str, SimResult],
) -> None:
    """The nominal command already goes round: surge stays ahead through the encounter
    and the backup layer never has to send its manoeuvre (it still checks every step)."""
    s = run[1].series
    assert np.min(s["u"]) > 0.5
    assert not np.any(s["backup"])


#: Case A's plan past buoys of r_min 5 m at (along, across) of it (`_at`), all passed on
#: their left: no path round them on that side deviates less than the top of the highest
#: circle, its centre's `across` + R (docs/SAFETY.md, "Looking ahead").
MISSIONS = {
    "same side": [(0.0, -2.0), (8.0, -2.0)],
    "staggered": [(0.0, -2.0), (12.0, 2.5)],
    "three": [(-5.0, -1.0), (6.0, 3.0), (16.0, -2.0)],
}


@pytest.mark.parametrize("name", list(MISSIONS))
def test_round_several_buoys_the_deviation_is_that_of_the_one_path_round_them(name: str) -> None:
    """At 20 Hz: the tracking error is the least any path round the buoys on the boat's
    side has, plus what the boat's own tracking adds to a single detour (0.22-0.25 m);
    with the offsets added it was 4.23 / 7.93 / 9.45 m, and the boat kept 5.36-5.48 m."""
    m = load_mission(CONFIG / "case_a.yaml")
    buoys = MISSIONS[name]
    targets = [
        TargetConfig(name=f"buoy{i}", r_min_m=R_MIN, position_m=_at(*p))
        for i, p in enumerate(buoys)
    ]
    safety = dataclasses.replace(m.safety, lookahead=True)
    m = dataclasses.replace(m, targets=targets, safety=safety)
    sim = dataclasses.replace(m.sim, duration_s=60.0, rate_hz=20.0)
    res = assemble.run_offline(m.with_sim(sim))
    still = VesselState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    radius = radii(safety, still, [TargetState(0.0, 0.0, 0.0, 0.0, R_MIN)])[0][0].radius
    least = max(across for _, across in buoys) + radius
    assert least < np.max(res.series["tracking_error"]) <= least + 0.3
    assert R_MIN <= res.min_distance <= R_MIN + 0.35


def test_the_campaign_flag_turns_it_off() -> None:
    assert load_spec(str(CONFIG / "campaign.yaml")).safety.lookahead is True
    assert load_spec(str(CONFIG / "campaign.yaml"), lookahead=False).safety.lookahead is False


def test_the_sim_flag_turns_it_off(tmp_path: Path) -> None:
    """Case A at 50 Hz: 4.61 m of tracking error by default (issue 27: at most 5.0), 6.98 m
    with the plan itself tracked."""
    errors = {}
    for flag in ("--lookahead", "--no-lookahead"):
        cmd = [sys.executable, "-m", "usv_companion", "sim", str(CONFIG / "case_a.yaml")]
        cmd += ["--json", "--no-plots", flag, "--out", str(tmp_path / flag)]
        out = subprocess.run(cmd, capture_output=True, text=True, check=True)
        errors[flag] = json.loads(out.stdout)["max_tracking_error_m"]
    assert errors["--lookahead"] <= 5.0 < 6.5 < errors["--no-lookahead"]


def test_the_safety_layers_do_not_rely_on_the_detour(monkeypatch: pytest.MonkeyPatch) -> None:
    """A look-ahead stage gone wrong, whose reference sits on the buoy's centre: the
    filter, the guard and the backup layer still keep r_min (they see its command as any
    other nominal command)."""

    def into_the_buoy(
        d: TrajectoryPoint, x: float, y: float, targets: Sequence[TargetState], *_: float
    ) -> TrajectoryPoint:
        return d._replace(x=targets[0].x, y=targets[0].y, vx=0.0, vy=0.0) if targets else d

    monkeypatch.setattr("usv_companion.control.controller.detour", into_the_buoy)
    m = load_mission(CONFIG / "case_a.yaml")
    m = dataclasses.replace(m, safety=dataclasses.replace(m.safety, lookahead=True))
    res = assemble.run_offline(m.with_sim(dataclasses.replace(m.sim, rate_hz=20.0)))
    assert np.mean(res.series["nearest_distance"] < 6.0) > 0.5  # it held the boat at the buoy
    assert res.min_distance >= R_MIN
