"""The companion service on ArduPilot's own Rover firmware (`../shared/ardupilot/ardurover`).

- `preflight` against a factory-fresh board (only the bench calibration,
  `config/ardupilot/sitl-bench.param`) exits 2 naming SERVO1_FUNCTION, and against one with
  `config/ardupilot/rc_skid.param` exits 0. No physics matters to a parameter read or an
  override echo: the firmware's built-in skid-steer toy boat (`-M motorboat-skid`).
- The WAM-V (`usv-companion sitl MISSION --firmware PATH`: the firmware with the WAM-V plant
  as its JSON physics; `--gcs` its SERIAL0, `--companion` its SERIAL1) armed in MANUAL before
  EKF3 uses GPS: the service waits, and drives only once the firmware's EKF_STATUS_REPORT
  has an absolute position; the ground station's heartbeat stops: neutral; a parameter set
  from MAVProxy on SERIAL0 reaches component 191 on SERIAL1 and is echoed.

What is asserted is what the firmware reports on SERIAL0, the ground station's port:
SERVO_OUTPUT_RAW (its `time_usec` is the simulated clock), EKF_STATUS_REPORT, STATUSTEXT
(the service's, component 191, carried by the firmware's routing), PARAM_VALUE. Every wait is
bounded in simulated and in wall time, every process started here is stopped here, and no
assertion is on a wall-clock time. Each test has UDP ports of its own (free ones).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml

from sitl.firmware.process import BENCH_PARAMS, REPO_ROOT, FirmwareArgs, FirmwareProcess
from usv_companion.harness.pilot import free_udp_port

pytestmark = pytest.mark.firmware

RC_SKID = REPO_ROOT / "config" / "ardupilot" / "rc_skid.param"
#: The firmware's instance for the motorboat-skid tests (ports of its own: 5760 + 10·N).
INSTANCE = 6
GCS_SYSID = 255
ORIGIN = (50.36, -4.14)


def mission_file(tmp: Path, **over: Any) -> Path:
    """A line past a buoy (a known position: no AIS needed), for Rover 4.7."""
    data: dict[str, Any] = {
        "name": "firmware",
        "origin": {"lat_deg": ORIGIN[0], "lon_deg": ORIGIN[1]},
        "vehicle": {"thruster_max_n": 4500.0},
        "trajectory": {"type": "line", "start_m": [0.0, 0.0], "velocity_mps": [1.0, 0.0]},
        "targets": [{"name": "buoy", "r_min_m": 5.0, "position_m": [40.0, 30.0]}],
        "sim": {"rate_hz": 20.0, "duration_s": 600.0},
        "sitl": {"firmware": "4.7"},
    }
    for key, value in over.items():
        data[key] = {**data[key], **value} if isinstance(data.get(key), dict) else value
    path = tmp / "mission.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def preflight(mission: Path, port: int, timeout_s: float) -> subprocess.CompletedProcess[str]:
    """`usv-companion preflight` listening for the firmware's SERIAL1 on `port`."""
    argv = [sys.executable, "-m", "usv_companion", "preflight", str(mission),
            "--connect", f"udpin:127.0.0.1:{port}", "--timeout", f"{timeout_s:g}"]  # fmt: skip
    return subprocess.run(argv, capture_output=True, text=True, timeout=timeout_s + 30.0)


@pytest.mark.parametrize(
    ("files", "code", "named"),
    [((BENCH_PARAMS,), 2, "SERVO1_FUNCTION"), ((BENCH_PARAMS, RC_SKID), 0, None)],
    ids=["factory-fresh", "rc_skid.param"],
)
def test_preflight_on_the_firmware(
    ardurover: Path, tmp_path: Path, files: tuple[Path, ...], code: int, named: str | None
) -> None:
    port, gcs = free_udp_port(), free_udp_port()
    # SERIAL0 given (to a port nobody reads): by default the firmware waits for a TCP client
    # there before it starts
    args = FirmwareArgs(
        ardurover, model="motorboat-skid", home=(*ORIGIN, 0.0, 0.0), defaults=files,
        serials={0: f"udpclient:127.0.0.1:{gcs}", 1: f"udpclient:127.0.0.1:{port}"},
        instance=INSTANCE,
    )  # fmt: skip
    with FirmwareProcess(args, tmp_path / "firmware"):
        done = preflight(mission_file(tmp_path), port, 40.0)
    assert done.returncode == code, done.stdout + done.stderr
    table = done.stdout
    if named is not None:
        # Rover's default SERVO1_FUNCTION is 26 (GroundSteering); the boat needs 73
        row = next(line for line in table.splitlines() if line.startswith(named))
        assert row.split()[1:3] == ["26", "73"], table
        assert "preflight: SERVO1_FUNCTION is 26, needs 73" in done.stdout + done.stderr
    else:
        assert "SERVO1_FUNCTION" in table
