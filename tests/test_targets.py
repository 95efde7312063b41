"""The target table: prediction, ageing, sigma growth, staleness and other traffic."""

from __future__ import annotations

import math

import pytest

from usv_companion.control.targets import Interest, Report, TargetTable, TrackingRule

SHIP = Interest("ship", "ais", 1001, r_min_m=5.0, accuracy_m=3.0, max_age_s=10.0)
BUOY = Interest("buoy", "radar", 7, r_min_m=4.0, accuracy_m=0.0, max_age_s=5.0)


def table(**rule: float) -> TargetTable:
    return TargetTable([SHIP, BUOY], TrackingRule(**rule))


def test_constant_velocity_prediction_and_growing_sigma() -> None:
    tt = table(speed_sigma_mps=0.5)
    tt.update(Report("ais", 1001, 10.0, 100.0, 50.0, 1.0, -2.0, 0.0))
    v = tt.interest_view(SHIP, 14.0)
    assert v is not None
    assert (v.state.x, v.state.y) == pytest.approx((104.0, 42.0))
    assert (v.state.vx, v.state.vy) == (1.0, -2.0)
    assert v.age_s == 4.0
    # sigma(4 s) = sqrt(3^2 + (0.5 * 4)^2) = sqrt(13); the radius stays r_min (the
    # controller decides how far beyond it an uncertain target is kept)
    assert v.sigma_m == pytest.approx(math.sqrt(13.0))
    assert (v.state.radius, v.state.sigma) == pytest.approx((5.0, math.sqrt(13.0)))
    fresh = tt.interest_view(SHIP, 10.0)
    assert fresh is not None and fresh.state.sigma == pytest.approx(3.0)


def test_radar_sigma_is_used_when_larger_than_the_mission_accuracy() -> None:
    tt = table(speed_sigma_mps=0.0)
    tt.update(Report("radar", 7, 0.0, 0.0, 0.0, 0.0, 0.0, 2.5))
    v = tt.interest_view(BUOY, 3.0)
    assert v is not None and (v.state.radius, v.state.sigma) == pytest.approx((4.0, 2.5))


def test_older_reports_do_not_replace_newer_ones() -> None:
    tt = table()
    assert tt.update(Report("ais", 1001, 5.0, 1.0, 1.0, 0.0, 0.0, 0.0))
    assert not tt.update(Report("ais", 1001, 4.0, 9.0, 9.0, 0.0, 0.0, 0.0))
    v = tt.interest_view(SHIP, 5.0)
    assert v is not None and (v.state.x, v.state.y) == (1.0, 1.0)


def test_missing_and_stale_targets() -> None:
    tt = table()
    assert tt.missing() == [SHIP, BUOY]
    tt.update(Report("ais", 1001, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    tt.update(Report("radar", 7, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    assert tt.missing() == []
    assert tt.stale(5.0) == []
    assert tt.stale(5.5) == [BUOY]  # max_age 5 s
    assert tt.stale(10.5) == [SHIP, BUOY]


def test_other_vessels_only_with_r_avoid_and_forgotten_when_old() -> None:
    tt = table()
    assert not tt.update(Report("ais", 55, 0.0, 20.0, 0.0, 0.0, 0.0, 0.0))
    assert tt.others(0.0) == []
    tt = table(r_avoid_m=15.0, other_max_age_s=30.0, other_accuracy_m=1.0,
               speed_sigma_mps=0.0)  # fmt: skip
    assert tt.update(Report("ais", 55, 0.0, 20.0, 0.0, 0.0, 0.0, 0.0))
    assert not tt.update(Report("radar", 99, 0.0, 20.0, 0.0, 0.0, 0.0, 0.0))  # unknown track
    (v,) = tt.others(10.0)
    assert v.name == "mmsi 55" and not v.of_interest
    assert (v.state.radius, v.state.sigma) == pytest.approx((15.0, 1.0))
    assert tt.others(31.0) == []
    assert tt.others(0.0) == []  # forgotten, not just hidden


def test_max_age_defaults_by_source_when_unset() -> None:
    from usv_companion.control.targets import DEFAULT_MAX_AGE_S

    ais = Interest("a", "ais", 1, r_min_m=1.0, accuracy_m=0.0, max_age_s=None)
    radar = Interest("r", "radar", 2, r_min_m=1.0, accuracy_m=0.0)
    assert (ais.max_age_s, radar.max_age_s) == (200.0, 10.0) == (
        DEFAULT_MAX_AGE_S["ais"], DEFAULT_MAX_AGE_S["radar"])  # fmt: skip
    assert SHIP.max_age_s == 10.0  # an explicit value is kept
    tt = TargetTable([ais, radar], TrackingRule())
    tt.update(Report("ais", 1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    tt.update(Report("radar", 2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    assert tt.stale(180.0) == [radar]


def test_a_report_without_velocity_grows_sigma_at_its_own_speed_sigma() -> None:
    tt = table(speed_sigma_mps=0.5, r_avoid_m=10.0, other_accuracy_m=0.0)
    unknown = Report("ais", 1001, 0.0, 10.0, 0.0, 0.0, 0.0, 0.0, speed_sigma_mps=2.0)
    assert not unknown.velocity_known and Report("ais", 1, 0, 0, 0, 0, 0, 0).velocity_known
    tt.update(unknown)
    v = tt.interest_view(SHIP, 4.0)
    assert v is not None and (v.state.x, v.state.y) == (10.0, 0.0)
    assert v.sigma_m == pytest.approx(math.hypot(3.0, 2.0 * 4.0))
    # never slower than the rule's speed sigma; other traffic the same
    tt.update(Report("ais", 55, 0.0, 20.0, 0.0, 0.0, 0.0, 0.0, speed_sigma_mps=0.1))
    (other,) = tt.others(4.0)
    assert other.sigma_m == pytest.approx(0.5 * 4.0)


def test_an_ais_report_is_predicted_its_untold_delay_older_its_spread_in_sigma() -> None:
    """tracking.ais_delay_s / ais_delay_sigma_s: an AIS report told 3 s old is predicted as
    3.2 s old, and its sigma_0 gains speed x 0.07 s, worked out by hand."""
    tt = table(speed_sigma_mps=0.5, ais_delay_s=0.2, ais_delay_sigma_s=0.07)
    tt.update(Report("ais", 1001, 10.0, 100.0, 50.0, 3.0, -4.0, 0.0))  # 5 m/s
    v = tt.interest_view(SHIP, 13.0)
    assert v is not None
    assert (v.state.x, v.state.y) == pytest.approx((100.0 + 3.0 * 3.2, 50.0 - 4.0 * 3.2))
    assert v.age_s == 3.0  # the told age: staleness is judged on it
    # sqrt(3^2 + (5 * 0.07)^2 + (0.5 * 3.2)^2)
    assert v.sigma_m == pytest.approx(math.sqrt(9.0 + 0.35**2 + 1.6**2))
    assert v.state.sigma == v.sigma_m


def test_the_untold_delay_is_the_ais_paths_only() -> None:
    tt = table(speed_sigma_mps=0.0, ais_delay_s=0.2, ais_delay_sigma_s=0.07)
    tt.update(Report("radar", 7, 0.0, 0.0, 0.0, 2.0, 0.0, 1.0))
    v = tt.interest_view(BUOY, 1.0)
    assert v is not None and (v.state.x, v.state.sigma) == pytest.approx((2.0, 1.0))


def test_an_ais_report_without_velocity_spreads_its_delay_at_its_speed_sigma() -> None:
    """No velocity: the target stays where it was seen; the delay's spread counts at the
    report's speed sigma (0.8 m/s), the growth over the told age plus the mean delay."""
    tt = table(speed_sigma_mps=0.05, ais_delay_s=0.2, ais_delay_sigma_s=0.1)
    tt.update(Report("ais", 1001, 0.0, 10.0, 20.0, 0.0, 0.0, 0.0, speed_sigma_mps=0.8))
    v = tt.interest_view(SHIP, 1.0)
    assert v is not None and (v.state.x, v.state.y) == (10.0, 20.0)
    assert v.sigma_m == pytest.approx(math.sqrt(9.0 + 0.08**2 + (0.8 * 1.2) ** 2))


def test_other_ais_traffic_is_predicted_with_the_same_delay() -> None:
    tt = table(speed_sigma_mps=0.0, r_avoid_m=20.0, ais_delay_s=0.3, ais_delay_sigma_s=0.0)
    tt.update(Report("ais", 42, 0.0, 0.0, 0.0, 0.0, 10.0, 0.0))
    (v,) = tt.others(1.0)
    assert v.state.y == pytest.approx(13.0)
