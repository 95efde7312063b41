"""The scenario campaign: deterministic draws, the safety claim on a small campaign, rerun
by id, and the same results on a Dask cluster."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import pytest

from usv_companion.commands.campaign import load_spec, run_campaign
from usv_companion.schema import ConfigError
from usv_companion.simulation.campaign import AisSpec, CampaignSpec, aggregate, draw, scenario_row

SPEC_FILE = Path(__file__).resolve().parents[1] / "config" / "campaign.yaml"
CROWDED_FILE = SPEC_FILE.with_name("campaign-crowded.yaml")


@pytest.fixture(scope="module")
def spec() -> CampaignSpec:
    return load_spec(str(SPEC_FILE))


def test_scenarios_depend_only_on_seed_and_id(spec: CampaignSpec) -> None:
    a = [draw(spec, 5, i).description for i in (3, 1, 2)]
    b = [draw(spec, 5, i).description for i in (1, 2, 3)]
    assert a == [b[2], b[0], b[1]]
    assert draw(spec, 5, 1).description != draw(spec, 6, 1).description


def test_drawn_scenarios_stay_in_the_spec_ranges(spec: CampaignSpec) -> None:
    for i in range(200):
        sc = draw(spec, 1, i)
        r = sc.realism
        assert spec.plan_speed_mps[0] <= sc.description["plan_speed_mps"] <= spec.plan_speed_mps[1]
        assert spec.targets[0] <= len(sc.targets) <= spec.targets[1]
        assert sc.rate_hz in spec.rates_hz
        assert spec.delay_s[0] <= r.sensor_delay_s <= spec.delay_s[1]
        assert r.position_noise_m <= spec.position_noise_m
        assert abs(r.mass_scale - 1) <= spec.mismatch and abs(r.drag_scale - 1) <= spec.mismatch
        for tg in sc.targets:
            assert math.hypot(*tg.bias) <= spec.safety.confidence_sigmas * tg.sigma + 1e-12
            p = tg.motion.sample(0.0)
            assert math.hypot(p.x - sc.initial.x, p.y - sc.initial.y) > tg.r_min
            assert math.hypot(p.vx, p.vy) <= spec.target_speed_mps[1] + 1e-9
        if 0 in sc.description["moved_at_start"] or sc.description["plan"] == "curved":
            continue  # pushed clear of the start, or met on the corner arc
        first = sc.targets[0].motion.sample(spec.encounter_s)
        plan = sc.trajectory.sample(spec.encounter_s)
        limit = max(map(abs, spec.offset_m)) + 1e-9
        assert math.hypot(first.x - plan.x, first.y - plan.y) <= limit


def test_every_slow_curved_plan_of_the_crowded_spec_can_be_drawn() -> None:
    crowded = load_spec(str(CROWDED_FILE))
    # a 0.303 m/s plan meets its corner 7.6 m after the start: too short a first leg for the
    # 8 m corner of an 88-degree turn (seed 2 #71 once stopped the campaign); it turns tighter
    sc = draw(crowded, 2, 71)
    d = sc.description
    speed, turn = d["plan_speed_mps"], math.radians(d["turn_deg"])
    assert d["plan"] == "curved" and speed * crowded.encounter_s < 8.0 * math.tan(abs(turn) / 2)
    before, after = sc.trajectory.sample(0.0), sc.trajectory.sample(crowded.encounter_s + 20.0)
    for p in (before, after):
        assert math.hypot(p.vx, p.vy) == pytest.approx(speed, abs=5e-4)  # speed rounded
    course = math.atan2(after.vy, after.vx) - math.atan2(before.vy, before.vx)
    assert math.remainder(course - turn, math.tau) == pytest.approx(0.0, abs=2e-3)
    for i in range(600):
        draw(crowded, 2, i)


def test_small_campaign_keeps_r_min_in_every_covered_scenario(spec: CampaignSpec) -> None:
    rows = run_campaign(spec, seed=11, n=48, workers=2)
    assert [r["id"] for r in rows] == list(range(48))
    covered = [r for r in rows if r["covered"]]
    assert len(covered) > 30
    assert all(r["finite"] for r in rows)
    assert min(r["min_clearance_m"] for r in covered) >= 0.0
    # and it hugs: some covered scenario comes within 0.75 m of r_min (0.600 m here; on the
    # held-out campaigns of docs/SAFETY.md 3.4-4.9 % of the covered scenarios within 0.5 m)
    assert min(r["min_clearance_m"] for r in covered) < 0.75


@pytest.mark.parametrize(
    ("seed", "index"),
    [(1, 217), (2, 373), (2, 732), (2, 1886), (3, 59), (3, 1149), (4, 1546), (7, 1878),
     (10, 1515)],
)  # fmt: skip
def test_scenarios_that_once_got_in_keep_r_min(spec: CampaignSpec, seed: int, index: int) -> None:
    """Covered scenarios of earlier designs that came inside r_min (docs/SAFETY.md): two
    targets squeezing the boat between them, 0.19-0.29 s of thruster lag, a guard that
    spun the boat up while it fled astern or fast ahead; and seed 10 #1515, 2 mm outside
    with the escapes checked on the nominal model alone (the design of 109bd9d). They were
    drawn before the spec had AIS scenarios: their targets are seen at every step."""
    row = scenario_row(replace(spec, ais=AisSpec()), seed, index)
    assert row["covered"]
    assert row["min_clearance_m"] >= 0.0


def test_model_error_does_not_carry_the_boat_in_when_it_is_declared() -> None:
    """Crowded seed 2 #944: the mismatch, lag, delay and noise together carry a layer that
    checks its escapes on the nominal model alone (`backup_mismatch` 0) inside r_min;
    with the spec's 10 % mismatch declared (the default), it keeps r_min. Drawn before the
    look-ahead and the spec's AIS scenarios: the plan itself tracked, its targets seen at
    every step."""
    seed, index = 2, 944
    crowded = load_spec(str(SPEC_FILE.parent / "campaign-crowded.yaml"), lookahead=False)
    declared = replace(crowded, ais=AisSpec())
    assert declared.safety.backup_mismatch == declared.mismatch
    exact = replace(declared, safety=replace(declared.safety, backup_mismatch=0.0))
    nominal = scenario_row(exact, seed, index)
    row = scenario_row(declared, seed, index)
    assert nominal["covered"] and row["covered"]
    assert nominal["min_clearance_m"] < 0.0
    assert row["min_clearance_m"] >= 0.05


def test_the_paper_law_enters_the_circle_in_the_same_campaign(spec: CampaignSpec) -> None:
    paper = load_spec(str(SPEC_FILE), safety="paper")
    rows = [scenario_row(paper, 11, i) for i in range(6)]
    assert sum(r["violation"] for r in rows) >= 3


def test_cli_summary_and_rerun_by_id(run_cli, tmp_path: Path) -> None:
    res = run_cli("campaign", str(SPEC_FILE), "--scenarios", "4", "--seed", "2", "--workers",
                  "1", "--json", "--no-plots", "--out", str(tmp_path / "c"))  # fmt: skip
    assert res.code == 0
    summary = json.loads(res.out)
    keys = ("scenarios", "covered_scenarios", "violations", "clearance_m",
            "max_tracking_error_m", "non_finite", "uncovered", "scenarios_per_minute")  # fmt: skip
    assert set(keys) <= set(summary)
    assert summary["scenarios"] == 4
    csv_rows = (tmp_path / "c" / "scenarios.csv").read_text().splitlines()
    assert len(csv_rows) == 5
    one = run_cli("campaign", str(SPEC_FILE), "--seed", "2", "--scenario", "3", "--json",
                  "--no-plots", "--out", str(tmp_path / "r"))  # fmt: skip
    again = json.loads(one.out)
    header = csv_rows[0].split(",")
    row = dict(zip(header, csv_rows[4].split(","), strict=True))
    assert again["min_distance_m"] == pytest.approx(float(row["min_distance_m"]), abs=1e-4)
    assert (tmp_path / "r" / "scenario-3" / "timeseries.csv").exists()


def test_a_broken_spec_is_one_line_naming_the_key(run_cli, tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("plan_speed_mps: [2.0, 0.5]\n")
    res = run_cli("campaign", str(bad), "--scenarios", "1")
    assert res.code == 2
    assert f"{bad}: plan_speed_mps: range [2, 0.5] is empty" in res.err


def test_dask_cluster_gives_the_same_rows(spec: CampaignSpec) -> None:
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None,
        processes=True,
    ) as cluster:  # fmt: skip
        rows = run_campaign(spec, seed=3, n=4, scheduler=cluster.scheduler_address)
    local = [scenario_row(spec, 3, i) for i in range(4)]
    assert rows == local


def test_ais_scenarios_are_drawn_last_and_leave_the_rest_of_the_draw_as_it_was(
    spec: CampaignSpec,
) -> None:
    """The AIS share is drawn after everything else: with it, each scenario is the one drawn
    without it (the same plan, targets, loop), some of them seen through AIS reports in the
    spec's ranges, at about the spec's share."""
    plain = replace(spec, ais=AisSpec())
    half = replace(spec, ais=AisSpec(fraction=0.5))
    n_ais = 0
    for i in range(200):
        a, b = draw(plain, 3, i), draw(half, 3, i)
        assert a.reports is None
        assert (a.description, a.realism, a.rate_hz, a.targets) == (
            b.description, b.realism, b.rate_hz, b.targets)  # fmt: skip
        if b.reports is not None:
            n_ais += 1
            lo, hi = half.ais.interval_s
            assert lo <= b.reports.interval_s <= hi
            lo, hi = half.ais.untold_delay_s
            assert lo <= b.reports.untold_delay_s <= hi
            assert b.reports.speed_step_mps == pytest.approx(0.0514444, abs=1e-6)
    assert 70 <= n_ais <= 130


def test_an_ais_scenario_sees_its_targets_only_through_the_reports() -> None:
    """A target seen through AIS reports every 10 s, 0.4 s late: the controller's view is
    the table's prediction, so the run differs from the same scenario seen at every step,
    keeps r_min, and the summary counts it among the AIS scenarios."""
    spec_ = replace(load_spec(str(SPEC_FILE)), ais=AisSpec(fraction=1.0, interval_s=(10.0, 10.0),
                                                            untold_delay_s=(0.4, 0.4)))  # fmt: skip
    rows = [scenario_row(spec_, 3, i) for i in range(4)]
    plain = [scenario_row(replace(spec_, ais=AisSpec()), 3, i) for i in range(4)]
    assert all(r["ais_interval_s"] == 10.0 and r["ais_untold_delay_s"] == 0.4 for r in rows)
    assert all(p["ais_interval_s"] is None for p in plain)
    assert [r["min_distance_m"] for r in rows] != [p["min_distance_m"] for p in plain]
    covered = [r for r in rows if r["covered"]]
    assert covered and all(r["min_clearance_m"] >= 0.0 for r in covered)
    summary = aggregate(rows)["ais"]
    assert summary["covered_scenarios"] == len(covered)
    assert summary["violations"] == 0


def test_an_empty_ais_range_is_named() -> None:
    with pytest.raises(ConfigError, match=r"ais\.untold_delay_s"):
        replace(CampaignSpec(), ais=AisSpec(untold_delay_s=(0.3, 0.1))).check()
