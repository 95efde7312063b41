"""The paper's Cases A and B flown on ArduPilot's own Rover firmware, the WAM-V plant as its
JSON physics (`sitl --firmware`), the service on its SERIAL1 and a pilot on its SERIAL0.

Asserted on what the plant and the firmware report, not on the service's view: the minimum
distance from the plant's ground truth (every physics frame), and in Case B the vessel's
AIS_VESSEL messages as the firmware's AP_AIS sent them to the service (its MAVLink log),
decoded from NMEA sentences the bridge wrote into the AIS receiver's serial port: the
service has no other source of the vessel.
"""

from __future__ import annotations

import asyncio
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil

from sitl.groundtruth import load_ground_truth
from usv_companion.demo import fly_mission
from usv_companion.settings.mission import load_mission

pytestmark = pytest.mark.firmware

#: Simulated seconds per wall second: the firmware paces itself to it (lock-step physics).
SPEEDUP = 5.0


def fly(repo_root: Path, name: str, firmware: Path, out: Path) -> np.ndarray:
    """Fly a case on the firmware; the boat's distance to the target at every physics frame
    from the first thrust on (the scenario's start)."""
    path = repo_root / "config" / f"{name}.yaml"
    mission = load_mission(path)
    asyncio.run(fly_mission(path, mission, out, SPEEDUP, firmware=firmware))
    gt = load_ground_truth(out / "sitl")
    g = gt.series
    started = (np.abs(g["n_left"]) > 0) | (np.abs(g["n_right"]) > 0)
    first = int(np.argmax(started & (g["armed"] > 0)))
    (path_xy,) = gt.target_paths.values()
    return np.hypot(g["x"] - path_xy[:, 0], g["y"] - path_xy[:, 1])[first:]


@pytest.mark.parametrize("case", ["case_a", "case_b"])
def test_the_paper_case_keeps_r_min_on_the_firmware(
    case: str, ardurover: Path, repo_root: Path, tmp_path: Path
) -> None:
    d = fly(repo_root, case, ardurover, tmp_path)
    assert len(d) > 0.9 * 50.0 * 400  # the whole mission flown, at the firmware's 400 Hz
    # Case B's vessel is known only from AIS position reports 10 s apart (M.1371, class A at
    # 2 kn), the last one about 5 s old at the closest approach, and the service keeps 3 sigma
    # of its growing uncertainty beyond r_min (tracking.speed_sigma_mps 0.02 m/s: 0.3 m then),
    # the reports predicted 0.2 s older than their tslc says with 0.07 s of spread
    # (tracking.ais_delay_s / ais_delay_sigma_s: AP_AIS decodes at 5 Hz, tslc is whole
    # seconds). The look-ahead passes the vessel astern, where what the estimate still
    # lags the vessel by is extra distance: at this speedup the reports arrive 0.31-0.43 s
    # late (0.15-0.26 s in real time) and the speed is 0.97 m/s for 1. Measured
    # 5.65-5.90 m (four runs; the plan itself tracked: 5.61-5.62 m; sim 5.21 m with exact
    # reports). Case A's buoy is known exactly: 5.21 m.
    upper = 5.5 if case == "case_a" else 6.1
    print(f"{case} on the firmware: min distance {d.min():.3f} m")  # shown by pytest -rP
    assert 5.0 <= d.min() <= upper, f"min distance {d.min():.3f} m"
    if case == "case_b":
        log = mavutil.mavlink_connection(str(tmp_path / "service" / "mavlink.tlog"))
        vessels = []
        while (m := log.recv_match(type="AIS_VESSEL")) is not None:
            vessels.append(m)
        assert vessels, "no AIS_VESSEL from the firmware"
        assert {(m.get_srcSystem(), m.get_srcComponent(), m.MMSI) for m in vessels} == {
            (1, 1, 235000001)
        }
        meta = load_ground_truth(tmp_path / "sitl").meta
        assert meta["ais_sentences"] >= 5  # position reports every 10 s (M.1371 class A)
