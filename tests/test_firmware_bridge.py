"""The firmware bridge's pure parts: ArduPilot's JSON physics packets, the specific force an
IMU measures, and the NMEA AIS sentences AP_AIS decodes (no firmware needed)."""

from __future__ import annotations

import dataclasses
import json
import math
import struct
from collections.abc import Callable
from pathlib import Path

import pytest
from conftest import CliResult
from pyais import decode

from sitl.firmware.nmea import Report, position_sentences, report_interval_s, static_sentences
from sitl.firmware.physics import (
    GRAVITY_MSS,
    MAGIC_16,
    MAGIC_32,
    FirmwarePhysics,
    parse_servo_frame,
    sensor_line,
)
from sitl.firmware.process import FirmwareArgs
from sitl.plant import Plant
from usv_companion.model import VesselState, body_to_ned
from usv_companion.settings.mission import parse_mission

MISSION = {
    "name": "bridge",
    "origin": {"lat_deg": 50.36, "lon_deg": -4.14},
    "trajectory": {"type": "line", "start_m": [3.0, 4.0], "velocity_mps": [1.0, 0.0]},
    "targets": [{"name": "buoy", "r_min_m": 5.0, "position_m": [50.0, 0.0]}],
}


def frame(pwm: list[int], count: int, rate: int = 400, magic: int = MAGIC_16) -> bytes:
    n = 16 if magic == MAGIC_16 else 32
    return struct.pack(f"<HHI{n}H", magic, rate, count, *(pwm + [0] * (n - len(pwm))))


def test_servo_packets_of_16_and_32_channels_and_garbage() -> None:
    f = parse_servo_frame(frame([1500, 1100, 1900], 7))
    assert f is not None
    assert (f.frame_rate_hz, f.frame_count, f.pwm[:3]) == (400, 7, (1500, 1100, 1900))
    f32 = parse_servo_frame(frame([1600] * 20, 8, magic=MAGIC_32))
    assert f32 is not None and len(f32.pwm) == 32 and f32.pwm[19] == 1600
    assert parse_servo_frame(b"\x00" * 40) is None  # wrong magic
    assert parse_servo_frame(frame([1500], 1)[:-2]) is None  # short
    assert parse_servo_frame(frame([1500], 1, rate=0)) is None


def test_the_reply_is_compact_json_in_the_interface_frame() -> None:
    s = VesselState(13.0, 24.0, math.radians(30.0), 2.0, 0.5, 0.1)
    line = sensor_line(12.5, s, (0.3, -0.2, 0.0), home=(3.0, 4.0))
    assert line.startswith(b"\n") and line.endswith(b"\n")
    assert b": " not in line and b", " not in line  # SIM_JSON steps over `"key":` by length
    d = json.loads(line)
    vn, ve = body_to_ned(s.psi, s.u, s.v)
    assert d["timestamp"] == 12.5
    assert d["position"] == [10.0, 20.0, 0.0]  # NED from home (the firmware's -O point)
    assert d["velocity"] == pytest.approx([vn, ve, 0.0])
    assert d["attitude"] == pytest.approx([0.0, 0.0, s.psi])
    assert d["imu"]["gyro"] == [0.0, 0.0, 0.1]
    assert d["imu"]["accel_body"] == [0.3, -0.2, -GRAVITY_MSS]  # gravity: -g on z, level


def test_specific_force_is_the_hulls_acceleration_in_body_axes() -> None:
    """Against a finite difference of the NED velocity over a short step, rotated into the
    body frame: the rotating frame's terms (-v r, u r) are there."""
    plant = Plant(parse_mission(MISSION), VesselState(0.0, 0.0, 0.3, 0.0, 0.0, 0.0))
    plant.started_at = 0.0  # moving already
    plant.state = VesselState(0.0, 0.0, 0.3, 2.0, 0.3, 0.2)
    h = 1e-5
    s0 = plant.state
    applied = plant.step(1800, 1550, h, 0.0, armed=True)
    ax, ay, _ = plant.body_acceleration(applied.tau_x, applied.tau_psi)
    s1 = plant.state
    v0, v1 = body_to_ned(s0.psi, s0.u, s0.v), body_to_ned(s1.psi, s1.u, s1.v)
    an, ae = (v1[0] - v0[0]) / h, (v1[1] - v0[1]) / h
    c, s = math.cos(s0.psi), math.sin(s0.psi)
    assert ax == pytest.approx(an * c + ae * s, rel=1e-3)
    assert ay == pytest.approx(-an * s + ae * c, rel=1e-3)
    du, dv = (s1.u - s0.u) / h, (s1.v - s0.v) / h
    assert abs(ay - dv) == pytest.approx(s0.u * s0.r, rel=1e-2)  # the rotating frame's terms
    assert abs(ax - du) == pytest.approx(s0.v * s0.r, rel=1e-2)


def test_the_boat_waits_at_its_start_until_it_is_armed_and_driven() -> None:
    mission = parse_mission(MISSION)
    phys = FirmwarePhysics(Plant(mission, VesselState(3.0, 4.0, 0.0, 1.0, 0.0, 0.0)))
    assert phys.plant.state[3:] == (0.0, 0.0, 0.0)  # at rest on its mooring
    _, row = phys.answer(parse_servo_frame(frame([1100, 0, 1900], 1)), armed=False)
    assert row is not None and phys.plant.state.x == 3.0 and phys.plant.started_at is None
    _, row = phys.answer(parse_servo_frame(frame([1700, 0, 1700], 2)), armed=True)
    assert phys.plant.started_at == pytest.approx(1 / 400) and phys.plant.state.u > 0
    again, none = phys.answer(parse_servo_frame(frame([1700, 0, 1700], 2)), armed=True)
    assert none is None and phys.repeats == 1  # a resent frame: no step
    assert json.loads(again)["timestamp"] == pytest.approx(2 / 400)


def test_position_reports_decode_to_what_was_sent_in_ap_ais_lengths() -> None:
    r = Report(235000001, 50.3601, -4.1402, 1.0, 90.0, 90.0, True, 17)
    (sentence,) = position_sentences(r, "A")
    assert sentence.startswith("!AIVDM,1,1,,A,")
    payload = sentence.split(",")[5]
    assert len(payload) == 28  # AP_AIS::decode_position_report rejects any other length
    m = decode(sentence)
    assert (m.msg_type, m.mmsi, m.second, m.accuracy) == (1, 235000001, 17, True)
    assert m.lat == pytest.approx(50.3601, abs=1e-6) and m.lon == pytest.approx(-4.1402, abs=1e-6)
    assert m.speed == pytest.approx(1.9)  # 1 m/s is 1.94 kn: AIS carries 0.1 kn
    assert (m.course, m.heading) == (90.0, 90)
    at_rest = dataclasses.replace(r, sog_mps=0.0, cog_deg=None, heading_deg=None)
    m0 = decode(*position_sentences(at_rest, "A"))
    assert (m0.heading, m0.course, m0.status) == (511, 360.0, 1)  # not available; at anchor
    b = decode(*position_sentences(r, "B"))
    assert (b.msg_type, b.mmsi) == (18, 235000001)
    static = static_sentences(235000001, "vessel", 5, 5, 2, 2)
    assert len(static) == 2 and len(static[0].split(",")[5]) + len(static[1].split(",")[5]) == 71
    s5 = decode(*static)
    assert (s5.msg_type, s5.shipname, s5.to_bow, s5.to_starboard) == (5, "VESSEL", 5, 2)


@pytest.mark.parametrize(
    ("ais_class", "mps", "interval"),
    [("A", 0.0, 180.0), ("A", 1.0, 10.0), ("A", 7.3, 6.0), ("A", 12.0, 2.0),
     ("B", 0.5, 180.0), ("B", 1.5, 30.0)],
)  # fmt: skip
def test_reporting_intervals_of_itu_r_m1371(ais_class: str, mps: float, interval: float) -> None:
    assert report_interval_s(ais_class, mps) == interval


def test_sitl_firmware_options_are_checked_before_anything_starts(
    run_cli: Callable[..., CliResult], repo_root: Path, tmp_path: Path
) -> None:
    mission = str(repo_root / "config" / "case_b.yaml")
    missing = run_cli("sitl", mission, "--firmware", str(tmp_path / "ardurover"))
    assert missing.code == 2 and "not an executable file" in missing.err
    alone = run_cli("sitl", mission, "--gcs", "udpout:127.0.0.1:14560")
    assert alone.code == 2 and "--firmware" in alone.err
    fake = tmp_path / "fw"
    fake.write_text("#!/bin/sh\nexit 1\n")
    fake.chmod(0o755)
    bad = run_cli("sitl", mission, "--firmware", str(fake), "--companion", "udpin:0.0.0.0:1")
    assert bad.code == 2 and "udpout:HOST:PORT or tcp:PORT" in bad.err
    gone = run_cli("sitl", mission, "--firmware", str(fake), "--log", str(tmp_path / "log"))
    assert gone.code == 1 and "the firmware stopped sending servo frames" in gone.err


def test_the_firmware_and_its_parameter_files_are_named_by_absolute_paths(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The firmware starts in a working directory of its own (it writes eeprom.bin and logs/
    there), so a relative `--firmware ../shared/...` or `--params config/...` must reach its
    command line resolved from where the command was given."""
    monkeypatch.chdir(tmp_path)
    argv = FirmwareArgs(Path("bin/ardurover"), defaults=[Path("cfg/a.param")]).argv()
    assert argv[0] == str(tmp_path / "bin" / "ardurover")
    assert argv[argv.index("--defaults") + 1] == str(tmp_path / "cfg" / "a.param")


def test_a_demo_whose_firmware_stops_at_once_ends_with_an_error(
    run_cli: Callable[..., CliResult], repo_root: Path, tmp_path: Path
) -> None:
    """The SITL exits (its firmware died before the first servo frame): the demo says so and
    exits 1; it waited for ever for an autopilot's heartbeat before."""
    fake = tmp_path / "fw"
    fake.write_text("#!/bin/sh\nexit 1\n")
    fake.chmod(0o755)
    res = run_cli("demo", str(repo_root / "config" / "case_b.yaml"), "--firmware", str(fake),
                  "--no-plots", "--no-live", "--out", str(tmp_path / "out"))  # fmt: skip
    assert res.code == 1 and "the SITL exited (code 1) before the end" in res.err
