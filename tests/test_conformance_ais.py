"""AIS_VESSEL from the built-in SITL's port of AP_AIS and from the firmware's own AP_AIS, for
the same vessel: the firmware hears it as NMEA sentences on its AIS serial port
(`sitl --firmware`, `sitl/firmware/nmea.py`), the port fills its list directly. The boat is
never driven, so the vessel waits at its start on both (`sitl.plant`): the same position,
course and speed. A ground station on each asks for AIS_VESSEL and keeps the last one with
the vessel's static data (name, dimensions) in it.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pytest
import yaml

from sitl.launch import start_sitl, stop_sitl
from usv_companion.harness.pilot import free_udp_port

pytestmark = pytest.mark.firmware

MISSION = {
    "name": "ais-conformance",
    "origin": {"lat_deg": 50.36, "lon_deg": -4.14},
    "trajectory": {"type": "line", "start_m": [0.0, 0.0], "velocity_mps": [1.0, 0.0]},
    "targets": [
        {"name": "ferry", "r_min_m": 10.0, "position_m": [140.0, -60.0],
         "velocity_mps": [0.6, 1.2], "mmsi": 235000042},
    ],
    "sitl": {"firmware": "4.7", "ais_interval_s": 2.0},
}  # fmt: skip
#: Compared field by field (tslc, the seconds since the report, depends on when it is read).
FIELDS = ("MMSI", "lat", "lon", "COG", "heading", "velocity", "turn_rate",
          "navigational_status", "type", "dimension_bow", "dimension_stern",
          "dimension_port", "dimension_starboard", "callsign", "name", "flags")  # fmt: skip


def last_vessel(mission: Path, tmp: Path, firmware: Path | None) -> Any:
    """The last AIS_VESSEL with the vessel's name, from one SITL (bounded: 90 s wall)."""
    from pymavlink import mavutil

    port = free_udp_port()
    conn = mavutil.mavlink_connection(
        f"udpin:127.0.0.1:{port}", source_system=255, dialect="ardupilotmega"
    )
    gcs = f"udpout:127.0.0.1:{port}"
    proc = start_sitl(mission, outs=[gcs], speedup=5.0, log_dir=tmp, firmware=firmware,
                      gcs=gcs, companion=f"udpout:127.0.0.1:{free_udp_port()}")  # fmt: skip
    try:
        asked_at, found = 0.0, []
        deadline = time.monotonic() + 90.0
        while time.monotonic() < deadline and len(found) < 3:
            msg = conn.recv_match(blocking=True, timeout=0.5)
            if msg is None or msg.get_srcSystem() != 1 or msg.get_srcComponent() != 1:
                continue
            if msg.get_type() == "HEARTBEAT" and time.monotonic() - asked_at > 2.0:
                conn.mav.command_long_send(1, 1, 511, 0, 301, 100000, 0, 0, 0, 0, 0)
                asked_at = time.monotonic()
            if msg.get_type() == "AIS_VESSEL" and msg.name:
                found.append(msg)
        assert found, "no AIS_VESSEL with the vessel's name"
        return found[-1]
    finally:
        stop_sitl(proc)
        conn.close()


def test_ais_vessel_of_the_port_is_the_firmwares(ardurover: Path, tmp_path: Path) -> None:
    mission = tmp_path / "mission.yaml"
    mission.write_text(yaml.safe_dump(MISSION))
    port = last_vessel(mission, tmp_path / "port", None)
    firmware = last_vessel(mission, tmp_path / "firmware", ardurover)
    differ = {f: (getattr(port, f), getattr(firmware, f)) for f in FIELDS
              if getattr(port, f) != getattr(firmware, f)}  # fmt: skip
    assert differ == {}
