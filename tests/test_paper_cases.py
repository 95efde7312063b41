"""The paper's Cases A, B and C on the robust mode at 10, 20 and 50 Hz: the figures the
safety layer must keep (issue 12): min distance in [r_min, r_min + 0.3 m], back on the plan
at the end, bow first; and with the look-ahead (the default) issue 27's tracking: a max
tracking error of 5.0 m in A and C (the MPC-CBF baseline's 4.58 m in A) and 7.3 m in B
(its 7.60 m), at every rate."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from usv_companion import assemble
from usv_companion.settings.mission import load_mission
from usv_companion.simulation.offline import SimResult

CONFIG = Path(__file__).resolve().parents[1] / "config"
R_MIN = 5.0
RATES_HZ = (10, 20, 50)


@pytest.fixture(scope="module")
def runs() -> dict[tuple[str, int], SimResult]:
    out = {}
    for case in "abc":
        m = load_mission(CONFIG / f"case_{case}.yaml")
        assert m.safety.robust
        for rate in RATES_HZ:
            out[(case, rate)] = assemble.run_offline(
                m.with_sim(dataclasses.replace(m.sim, rate_hz=float(rate)))
            )
    return out


@pytest.mark.parametrize("rate", RATES_HZ)
@pytest.mark.parametrize("case", "abc")
def test_the_boat_comes_within_0_3_m_of_r_min_and_no_closer(
    runs: dict[tuple[str, int], SimResult], case: str, rate: int
) -> None:
    assert R_MIN <= runs[(case, rate)].min_distance <= R_MIN + 0.3


@pytest.mark.parametrize("rate", RATES_HZ)
@pytest.mark.parametrize(("case", "bound_m"), [("a", 5.0), ("b", 7.3), ("c", 5.0)])
def test_the_tracking_error_is_within_issue_27s_bound(
    runs: dict[tuple[str, int], SimResult], case: str, bound_m: float, rate: int
) -> None:
    assert np.max(runs[(case, rate)].series["tracking_error"]) <= bound_m


@pytest.mark.parametrize("rate", RATES_HZ)
@pytest.mark.parametrize("case", "abc")
def test_after_the_encounter_the_boat_is_back_on_its_plan_bow_first(
    runs: dict[tuple[str, int], SimResult], case: str, rate: int
) -> None:
    """The last 5 s: on the plan to 5 cm, going ahead at the plan's 1.41 m/s (a boat that
    backed out of the encounter turns round rather than follow its plan astern)."""
    s = runs[(case, rate)].series
    late = s["t"] > s["t"][-1] - 5.0
    assert np.all(s["tracking_error"][late] < 0.05)
    assert np.all(s["u"][late] > 1.3)
