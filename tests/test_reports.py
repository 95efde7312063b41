"""Targets reported in AIS-like slots in the offline simulator (`simulation/reports.py`).

The expectations are worked out by hand from the target's straight path, the slot times
and the uncertainty rule of `control/targets.py`, not by calling the module's helpers.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from usv_companion.assemble import run_offline
from usv_companion.control.targets import PlannedTarget, TrackingRule
from usv_companion.control.trajectory import LineTrajectory
from usv_companion.settings.mission import load_mission
from usv_companion.simulation.reports import (
    AIS_SPEED_STEP_MPS,
    SlottedReports,
    TargetReports,
    quantised,
)

CONFIG = Path(__file__).resolve().parents[1] / "config"
#: Case B's vessel: x = 0, y = t - 25, east at 1 m/s.
VESSEL = PlannedTarget("vessel", LineTrajectory(0.0, -25.0, 0.0, 1.0), 5.0, sigma=0.3)


def test_ais_speed_step_is_a_tenth_of_a_knot() -> None:
    assert pytest.approx(0.051444, abs=1e-6) == AIS_SPEED_STEP_MPS


@given(vx=st.floats(-20, 20), vy=st.floats(-20, 20), step=st.sampled_from([0.0, 0.01, 0.0514444]))
def test_a_quantised_speed_is_a_multiple_of_the_step_within_half_of_it_course_kept(
    vx: float, vy: float, step: float
) -> None:
    qx, qy = quantised(vx, vy, step)
    speed, q = math.hypot(vx, vy), math.hypot(qx, qy)
    if step == 0.0 or speed == 0.0:
        assert (qx, qy) == (vx, vy)
        return
    assert abs(q - speed) <= 0.5 * step + 1e-9
    assert q / step == pytest.approx(round(q / step), abs=1e-6)
    if q > 0:
        assert qx * vy - qy * vx == pytest.approx(0.0, abs=1e-9 * max(1.0, speed * q))
        assert qx * vx + qy * vy > 0


def test_1_m_s_is_reported_as_19_tenths_of_a_knot() -> None:
    qx, qy = quantised(0.0, 1.0, AIS_SPEED_STEP_MPS)
    assert (qx, qy) == pytest.approx((0.0, 19 * 1852.0 / 36000.0))


def test_a_slot_arrives_late_told_as_fresh_and_is_predicted_with_the_tables_sigma() -> None:
    cfg = TargetReports(interval_s=10.0, untold_delay_s=0.4, speed_step_mps=AIS_SPEED_STEP_MPS)
    feed = SlottedReports(cfg, [VESSEL], TrackingRule(speed_sigma_mps=0.02))
    assert feed.seen(0.39) == []  # the first report is still on its way
    speed = 19 * 1852.0 / 36000.0  # 1 m/s in 0.1 kn steps
    for t, slot in ((0.4, 0.0), (5.0, 0.0), (10.39, 0.0), (10.4, 10.0), (27.0, 20.0)):
        (seen,) = feed.seen(t)
        age = t - (slot + 0.4)  # the age the service knows: from the arrival
        assert seen.x == pytest.approx(0.0)
        assert seen.y == pytest.approx(slot - 25.0 + speed * age), t
        assert (seen.vx, seen.vy) == pytest.approx((0.0, speed))
        assert seen.radius == 5.0
        assert seen.sigma == pytest.approx(math.hypot(0.3, 0.02 * age)), t


def test_slots_need_an_interval() -> None:
    with pytest.raises(ValueError, match="interval_s"):
        SlottedReports(TargetReports(), [VESSEL], TrackingRule())


def test_case_b_with_ais_slots_keeps_r_min_and_further_out_than_with_exact_reports() -> None:
    """Case B with the vessel seen as through AP_AIS (10 s slots, 0.37 s untold, 0.1 kn):
    r_min kept on the plant's ground truth, and further out than with exact reports every
    step (the sigma grows with the age between slots; docs/SAFETY.md, "Looking ahead")."""
    m = load_mission(CONFIG / "case_b.yaml")
    reports = TargetReports(interval_s=10.0, untold_delay_s=0.37, speed_step_mps=AIS_SPEED_STEP_MPS)
    slotted = run_offline(
        dataclasses.replace(m, sim=dataclasses.replace(m.sim, target_reports=reports))
    )
    exact = run_offline(m)
    assert slotted.min_distance >= 5.0
    assert slotted.min_distance > exact.min_distance + 0.1
    s = slotted.series
    assert 15.0 < s["t"][int(s["nearest_distance"].argmin())] < 35.0


@given(delay=st.floats(0.0, 2.0), t=st.floats(3.0, 59.0))
def test_a_table_told_the_untold_delay_predicts_the_vessel_exactly(delay: float, t: float) -> None:
    """Exact speeds and the table's `ais_delay_s` equal to the path's untold delay: the
    prediction is the vessel's true position at every instant after the first report."""
    cfg = TargetReports(interval_s=10.0, untold_delay_s=delay)
    rule = TrackingRule(speed_sigma_mps=0.02, ais_delay_s=delay)
    feed = SlottedReports(cfg, [VESSEL], rule)
    if t < delay:
        return
    (seen,) = feed.seen(t)
    assert (seen.x, seen.y) == pytest.approx((0.0, t - 25.0), abs=1e-9)
