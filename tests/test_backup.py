"""The backup layer (`control/backup.py`): closest approach, the checked manoeuvres against
an independent fine simulation, the invariance a check promises, the gatekeeper, and the
coverage condition."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from usv_companion.commands.campaign import load_spec
from usv_companion.control import backup, backup_flight
from usv_companion.control.backup import (
    Manoeuvre,
    backup_circles,
    check,
    escape_exists,
    manoeuvre_input,
    manoeuvres,
)
from usv_companion.control.barrier import TargetState
from usv_companion.control.robust import SafetyConfig
from usv_companion.model import VesselParams, VesselState, rk4_step
from usv_companion.simulation.campaign import AisSpec, draw, run_scenario

P = VesselParams()
CFG = SafetyConfig(backup_mismatch=0.0)  # the model taken as exact: the nominal plant only
MISMATCH = SafetyConfig()  # the default: also the four plants 10 % off in mass and drag


def fly(
    s: VesselState,
    m: Manoeuvre,
    targets: list[TargetState],
    seconds: float,
    lead: tuple[float, float, float] | None = None,
    rate_hz: float = 50.0,
    physics_hz: float = 1000.0,
    plant: VesselParams = P,
) -> float:
    """Least distance minus radius over `seconds` of manoeuvre `m` flown at `rate_hz` on a
    1 kHz RK4 `plant` (no lag), after `lead`: an independent fine simulation. The
    commands come from the nominal model, as on the boat."""
    sub = round(physics_hz / rate_hz)
    h = 1.0 / physics_hz
    t, worst = 0.0, math.inf
    lead_left = lead[2] if lead is not None else 0.0
    for _ in range(round(seconds * rate_hz)):
        if lead_left > 1e-12:
            assert lead is not None
            tau = lead[:2]
            lead_left -= 1.0 / rate_hz
        else:
            tau = manoeuvre_input(P, CFG, m, s)
        for _ in range(sub):
            s = rk4_step(plant, s, tau[0], tau[1], h)
            t += h
            for tg in targets:
                d = math.hypot(s.x - tg.x - tg.vx * t, s.y - tg.y - tg.vy * t)
                worst = min(worst, d - tg.radius)
    return worst


def moving_targets(
    extent_m: float, most: int
) -> st.SearchStrategy[list[tuple[float, float, float, float]]]:
    """1 to `most` targets (x, y, vx, vy) within `extent_m` of the boat, up to 1.5 m/s."""
    xy, speed = st.floats(-extent_m, extent_m), st.floats(-1.5, 1.5)
    return st.lists(st.tuples(xy, xy, speed, speed), min_size=1, max_size=most)


def test_closest_approach_is_the_least_sampled_distance() -> None:
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 400.0, 400_001)
    for _ in range(50):
        px, py, vx, vy = rng.uniform(-20, 20), rng.uniform(-20, 20), *rng.uniform(-2, 2, 2)
        sampled = np.hypot(px + vx * t, py + vy * t).min()
        assert abs(backup_flight.closest_approach(px, py, vx, vy) - sampled) < 2e-3


def test_the_family_is_a_brake_and_every_course_both_ways() -> None:
    fam = manoeuvres(CFG)
    assert fam[0] == Manoeuvre(None, 0.0)
    assert len(fam) == 1 + 2 * CFG.backup_directions
    courses = sorted({round(m.course, 9) for m in fam[1:] if m.course is not None})
    assert np.allclose(np.diff(courses), 2 * math.pi / CFG.backup_directions)


def test_a_brake_stops_short_of_a_buoy_ahead_as_a_fine_simulation_says() -> None:
    s = VesselState(0.0, 0.0, 0.0, 2.0, 0.0, 0.0)
    brake = Manoeuvre(None, 0.0)
    for x0 in (8.0, 10.0, 14.0):
        buoy = [TargetState(x0, 0.0, 0.0, 0.0, 5.0)]
        margin = check(P, CFG, s, (0.0, 0.0), buoy, brake)
        fine = fly(s, brake, buoy, 8.0)
        # the check charges its sampling to the margin: never more optimistic than the truth
        assert margin <= fine + 0.02
        assert margin > fine - 0.25
    # and it says no when the stopping distance is not there
    assert check(P, CFG, s, (0.0, 0.0), [TargetState(5.6, 0.0, 0.0, 0.0, 5.0)], brake) < 0


def test_a_target_crossing_where_the_boat_stops_fails_the_brake_but_not_an_escape() -> None:
    s = VesselState(0.0, 0.0, 0.0, 1.0, 0.0, 0.0)
    ship = [TargetState(0.0, 30.0, 0.0, -1.2, 5.0)]  # heading straight at the boat, from the east
    assert check(P, CFG, s, (0.0, 0.0), ship, Manoeuvre(None, 0.0)) < 0  # it would be run over
    astern_west = Manoeuvre(0.0, -2.5)  # stern first... along north: sideways to the ship
    away = Manoeuvre(-math.pi / 2, 2.5)  # bow first, due west, away from the ship
    assert max(check(P, CFG, s, (0.0, 0.0), ship, m) for m in (astern_west, away)) >= 0
    assert escape_exists(P, CFG, s, [TargetState(0.0, 30.0, 0.0, -1.2, 5.0)])


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    u=st.floats(-1.0, 3.0),
    psi=st.floats(-math.pi, math.pi),
    targets=moving_targets(30.0, 4),
)
def test_a_checked_manoeuvre_keeps_every_circle_long_after_its_horizon(
    u: float, psi: float, targets: list[tuple[float, float, float, float]]
) -> None:
    """The invariance a check promises: flown on a fine plant for 60 s (five times the
    horizon), a checked manoeuvre stays outside every circle, to within the check's own
    sampling error (Euler steps of 0.25 s through a turn: up to 0.17 m optimistic over 300
    random starts, docs/SAFETY.md), which the layer leaves to its spare and growth."""
    s = VesselState(0.0, 0.0, psi, u, 0.0, 0.0)
    circles = [TargetState(x, y, vx, vy, 5.0) for x, y, vx, vy in targets]
    for m in manoeuvres(CFG):
        if check(P, CFG, s, (0.0, 0.0), circles, m) >= 0.0:
            assert fly(s, m, circles, 60.0, rate_hz=20.0, physics_hz=200.0) >= -0.2
            return


#: The plants of the declared mismatch (MISMATCH's): mass and drag each 10 % off, either way.
CORNERS = [P.scaled(mass, drag) for mass in (0.9, 1.1) for drag in (0.9, 1.1)]


def test_a_brake_checked_on_the_declared_mismatch_is_never_more_optimistic_than_any_plant() -> None:
    """A buoy ahead of a boat at 2.5 m/s: on a fine simulation, the boat 10 % heavier with
    10 % less drag stops closer to it than the nominal one. The check on the nominal model
    alone is more optimistic than that plant's truth; the check on the declared mismatch
    is never more optimistic than any plant's (no growth: the margins compare directly)."""
    s = VesselState(0.0, 0.0, 0.0, 2.5, 0.0, 0.0)
    brake = Manoeuvre(None, 0.0)
    nominal = replace(CFG, backup_growth_mps=0.0)
    mismatch = replace(MISMATCH, backup_growth_mps=0.0)
    heavy = P.scaled(1.1, 0.9)
    assert backup.models(P, 0.1)[0] == heavy  # the first plant flown, where a brake fails first
    for x0 in (6.5, 7.0, 8.0, 9.0):
        buoy = [TargetState(x0, 0.0, 0.0, 0.0, 5.0)]
        fine = [fly(s, brake, buoy, 8.0, plant=plant) for plant in CORNERS]
        assert fine[CORNERS.index(heavy)] < fly(s, brake, buoy, 8.0) - 0.1
        assert check(P, nominal, s, (0.0, 0.0), buoy, brake) > min(fine) + 0.02
        assert check(P, mismatch, s, (0.0, 0.0), buoy, brake) <= min(fine) + 0.02


@pytest.mark.parametrize("plant", [P, *CORNERS])
@pytest.mark.parametrize("demand", [2.5, -2.5, 1.0])
def test_a_course_settles_at_the_held_speed_a_long_fine_flight_reaches(
    plant: VesselParams, demand: float
) -> None:
    """Flown on the nominal model's commands, each plant settles at `held_speed`: the
    demand on the nominal plant, faster with less drag, slower with more (30 s of RK4)."""
    m = Manoeuvre(0.0, demand)
    s = VesselState(0.0, 0.0, 0.3 if demand > 0 else math.pi - 0.3, 0.0, 0.0, 0.0)
    for _ in range(600):
        tau = manoeuvre_input(P, MISMATCH, m, s)
        for _ in range(5):
            s = rk4_step(plant, s, tau[0], tau[1], 0.01)
    held = backup.held_speed(P, plant, MISMATCH.backup_speed_gain, demand)
    assert s.u == pytest.approx(held, abs=1e-4)
    assert abs(s.v) < 1e-4 and abs(s.r) < 1e-4
    if plant.drag_u_lin != P.drag_u_lin:
        assert (abs(held) > abs(demand)) == (plant.drag_u_lin < P.drag_u_lin)


def test_a_plant_with_far_less_drag_than_the_model_runs_to_the_thrusters_limit() -> None:
    """A gentle speed gain and 40 % less drag: the nominal model's command outgrows the
    plant's drag at every speed, so the boat speeds up until the thrusters saturate and
    settles where their limit meets its drag, as a long RK4 flight shows."""
    cfg = SafetyConfig(backup_speed_gain=0.5)
    plant = P.scaled(1.0, 0.6)
    m = Manoeuvre(0.0, 5.0)
    s = VesselState(0.0, 0.0, 0.0, 5.0, 0.0, 0.0)
    for _ in range(1500):
        tau = manoeuvre_input(P, cfg, m, s)
        for _ in range(4):
            s = rk4_step(plant, s, tau[0], tau[1], 0.025)
    held = backup.held_speed(P, plant, cfg.backup_speed_gain, m.speed)
    assert held > 9.0
    assert s.u == pytest.approx(held, abs=1e-3)


def test_pruning_far_circles_leaves_every_margin_the_same_to_the_bit(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Up to 24 targets within 60 m: the margins of every manoeuvre with the far circles
    pruned are exactly those of a check that looks at every circle at every step (the
    check's Python source, which reads `_ROUNDING` when it runs)."""
    monkeypatch.setattr(backup, "search", backup.search.py_func)
    rng = np.random.default_rng(5)
    cases = []
    for _ in range(40):
        s = VesselState(0.0, 0.0, rng.uniform(-math.pi, math.pi), rng.uniform(-1, 3), 0.0, 0.0)
        circles = [
            TargetState(*rng.uniform(-60, 60, 2), *rng.uniform(-1.5, 1.5, 2), 5.0)
            for _ in range(rng.integers(5, 25))
        ]
        lead = (*rng.uniform(-3000, 3000, 2), 0.05)
        cases.append((s, (float(rng.uniform(-2000, 2000)), 0.0), circles, lead))

    def margins() -> list[float]:
        return [check(P, MISMATCH, s, z, c, m, lead) for s, z, c, lead in cases
                for m in manoeuvres(MISMATCH)]  # fmt: skip

    pruned = margins()
    monkeypatch.setattr(backup_flight, "_ROUNDING", math.inf)  # every circle looked at
    assert margins() == pruned
    assert sum(0.0 <= x < 5.0 for x in pruned) > 20  # near misses among them, not only far


def test_a_ring_of_closing_targets_leaves_no_escape_and_one_far_target_does() -> None:
    s = VesselState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    ring = []
    for k in range(10):
        a = 2 * math.pi * k / 10
        ring.append(TargetState(14 * math.cos(a), 14 * math.sin(a), -1.5 * math.cos(a),
                                -1.5 * math.sin(a), 5.0))  # fmt: skip
    assert not escape_exists(P, CFG, s, ring)
    assert escape_exists(P, CFG, s, ring[:1])


def test_nothing_is_checked_from_a_state_nobody_knows() -> None:
    """A NaN in the state, the thrust or a target: no manoeuvre is checked (a brake's
    distances would all be NaN, which no comparison rejects); no family is an error."""
    s = VesselState(0.0, 0.0, 0.0, 1.0, 0.0, 0.0)
    far = [TargetState(40.0, 0.0, 0.0, 0.0, 5.0)]
    fam = manoeuvres(CFG)
    assert backup.best(P, CFG, s, (0.0, 0.0), far, fam).margin > 0.0
    assert backup.best(P, CFG, s._replace(psi=math.nan), (0.0, 0.0), far, fam).margin < 0.0
    assert backup.best(P, CFG, s, (math.nan, 0.0), far, fam).margin < 0.0
    assert check(P, CFG, s, (0.0, 0.0), [far[0]._replace(vx=math.inf)], fam[0]) < 0.0
    with pytest.raises(ValueError):
        backup.best(P, CFG, s, (0.0, 0.0), far, ())


def test_circles_add_the_declared_uncertainty_and_the_margin() -> None:
    cfg = SafetyConfig(nav_accuracy_m=0.3, confidence_sigmas=3.0, backup_margin_m=0.05)
    (c,) = backup_circles(cfg, [TargetState(0, 0, 0, 0, 5.0, 0.4)])
    assert c.radius == 5.0 + 3.0 * 0.5 + 0.05


def test_the_layer_takes_over_where_the_guard_once_let_two_targets_in() -> None:
    """Seed 6, scenario 609 of config/campaign.yaml came 0.65 m inside r_min before this
    layer (two targets, 50 Hz, a 1.9 m/s plan): now the backup flies part of it, and it
    keeps r_min. Drawn before the look-ahead and the spec's AIS scenarios: the plan itself
    tracked, the targets seen at every step; with the look-ahead (the default) the layer is
    not needed there, and r_min is kept too."""
    spec = load_spec(str(Path(__file__).resolve().parents[1] / "config" / "campaign.yaml"))
    spec = replace(spec, ais=AisSpec())
    plan = load_spec(str(Path(__file__).resolve().parents[1] / "config" / "campaign.yaml"),
                     lookahead=False)  # fmt: skip
    res = run_scenario(replace(plan, ais=AisSpec()), draw(spec, 6, 609), 6)
    assert res.series["backup"].sum() > 0
    assert res.min_clearance >= 0.0
    assert run_scenario(spec, draw(spec, 6, 609), 6).min_clearance >= 0.0


def test_the_kernels_constants_hold_each_number_where_the_flight_reads_it(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """`backup_flight.Constants`: the model's coefficients, limits, lag, heading law, gain,
    step, steps and growth at the offsets `_flight` reads, then one row per plant of
    `backup.models` (the nominal last, flagged 1.0), each with its own coefficients."""
    from usv_companion.control.allocation import limits
    from usv_companion.control.robust import heading_law

    monkeypatch.setattr(backup, "available", lambda: False)  # the list, not the array
    backup._setup.cache_clear()
    try:
        p = replace(P, thruster_time_constant_s=0.15)
        c = backup._setup(p, MISMATCH)
    finally:
        backup._setup.cache_clear()
    f = backup_flight
    fly = backup._flying(MISMATCH)
    assert c[f._MODEL : f._LIMITS] == list(p.coefficients)
    assert c[f._LIMITS : f._LAG] == list(limits(p))
    assert c[f._LAG] == 0.15
    assert c[f._LAW : f._MK] == list(heading_law(p, fly))
    assert c[f._MK] == p.m11 * fly.speed_gain
    assert c[f._DT] == MISMATCH.backup_step_s
    assert c[f._STEPS] == math.ceil(MISMATCH.backup_horizon_s / MISMATCH.backup_step_s)
    assert c[f._GROWTH] == MISMATCH.backup_growth_mps
    plants = backup.models(p, MISMATCH.backup_mismatch)
    assert len(c) == f.FLIGHT_SIZE + len(plants) * f.PLANT_SIZE and len(plants) == 5
    for j, plant in enumerate(plants):
        at = f.FLIGHT_SIZE + j * f.PLANT_SIZE
        assert c[at + f._COEFFICIENTS : at + f._PER_TAU_X] == list(plant.coefficients)
        assert c[at + f._NOMINAL] == (1.0 if plant is p else 0.0)
        assert c[at + f._DRAG_GAP : at + f.PLANT_SIZE][:3] == [
            plant.drag_u_quad - p.drag_u_quad, plant.drag_u_lin, p.drag_u_lin,
        ]  # fmt: skip
