"""On ArduPilot's own Rover firmware: the boat stops when the companion dies, and at a disarm.

A stand-in companion (`firmware_bench.py` run as a process, on the firmware's SERIAL1, as
the ground station's id) drives the firmware's skid-steer toy boat in MANUAL at 1700/1700
µs; it is killed with SIGKILL. Everything asserted is what the firmware reports on SERIAL0:
SERVO_OUTPUT_RAW (its `time_usec` is the simulated clock), HEARTBEAT, STATUSTEXT,
RC_CHANNELS. `rc_skid.param` sets RC_OVERRIDE_TIME 1 s. Without a receiver (SIM_RC_FAIL 1)
the boat arms only while overrides flow (the ground station sends neutral ones, as the
service does for such a boat), the radio failsafe zeroes MANUAL's input and FS_ACTION 2
holds the boat; with the simulated receiver (SIM_RC_FAIL 0) the override lapses to its
sticks at trim and MANUAL stays. The last test runs the service itself (`usv-companion run`,
`output.rc_receiver: false`) on a boat without a receiver: its idle neutral overrides let
the pilot arm, and killed, the radio failsafe holds the boat.
"""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import pytest
from firmware_bench import HOLD, MANUAL, SPEEDUP, Bench
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from test_firmware_service import mission_file

pytestmark = pytest.mark.firmware

TRIM = (1500, 1500)
DRIVE = (1700, 1700)
RC_OVERRIDE_TIME_S = 1.0  # rc_skid.param


def _driving(bench: Bench) -> subprocess.Popen:
    """Armed in MANUAL (neutral overrides from the ground station meanwhile), then driven
    at DRIVE by the stand-in companion alone."""
    bench.boot()
    bench.override({1: TRIM[0], 3: TRIM[1]})
    bench.arm_in_manual()
    companion = subprocess.Popen(
        [sys.executable, str(Path(__file__).with_name("firmware_bench.py")),
         str(bench.companion_port), *map(str, DRIVE)],
    )  # fmt: skip
    try:  # the ground station's neutral overrides until the companion's come (its start
        # can take seconds on a loaded machine), then the companion's alone
        assert bench.pump(lambda: bench.servos[-1].pair == DRIVE, 120.0, 60.0)
        bench.override(None)
        bench.run_for(1.0)
        assert bench.servos[-1].pair == DRIVE
    except BaseException:
        companion.kill()
        companion.wait(5)
        raise
    return companion


def _kill(bench: Bench, companion: subprocess.Popen) -> float:
    """SIGKILL the companion while it drives; the simulated time it was killed at (the
    last SERVO_OUTPUT_RAW before it, still driving)."""
    bench.drain()
    assert bench.servos[-1].pair == DRIVE
    killed_at = bench.t
    companion.send_signal(signal.SIGKILL)
    companion.wait(5)
    return killed_at


def _first_trim_after(bench: Bench, t0: float) -> float:
    assert bench.pump(lambda: bench.servos[-1].pair == TRIM, 3.0)
    return next(s.t for s in bench.servos if s.t > t0 and s.pair == TRIM)


@pytest.mark.parametrize("receiver", [False, True], ids=["no receiver", "receiver"])
def test_the_companion_killed_while_driving(
    ardurover: Path, tmp_path: Path, receiver: bool
) -> None:
    bench = Bench(ardurover, tmp_path, {"SIM_RC_FAIL": 0 if receiver else 1}, companion=True)
    companion = None
    try:
        companion = _driving(bench)
        killed_at = _kill(bench, companion)
        trim_at = _first_trim_after(bench, killed_at)
        assert trim_at - killed_at <= RC_OVERRIDE_TIME_S + 0.5
        bench.run_for(5.0)
        after = [s for s in bench.servos if s.t >= trim_at]
        assert all(s.pair == TRIM for s in after)
        if receiver:  # the transmitter's sticks, at trim, are in charge; MANUAL stays
            assert bench.mode == MANUAL and bench.armed
            assert all(mode == MANUAL for t, mode in bench.modes if t >= killed_at)
            assert (bench.rc.chan1_raw, bench.rc.chan3_raw) == TRIM
            assert not any(text == "Radio Failsafe" for t, text in bench.texts if t >= killed_at)
        else:  # the radio failsafe, then FS_ACTION 2: HOLD
            assert bench.mode == HOLD and bench.armed
            hold_at = next(t for t, mode in bench.modes if t >= killed_at and mode == HOLD)
            assert hold_at - killed_at <= RC_OVERRIDE_TIME_S + 1.5 + 1.0
            assert any(text == "Radio Failsafe" for t, text in bench.texts if t >= killed_at)
    finally:
        if companion is not None and companion.poll() is None:
            companion.kill()
            companion.wait(5)
        bench.stop()


def test_a_disarm_from_the_ground_station_gives_trim_at_once(
    ardurover: Path, tmp_path: Path
) -> None:
    bench = Bench(ardurover, tmp_path, {"SIM_RC_FAIL": 1}, companion=True)
    companion = None
    try:
        companion = _driving(bench)
        bench.drain()
        sent_at = bench.t
        assert bench.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0) == 0
        trim_at = _first_trim_after(bench, sent_at)
        assert trim_at - sent_at <= 0.1  # the next loops: a 50 Hz stream sample or two
        bench.run_for(1.0)
        assert not bench.armed and bench.servos[-1].pair == TRIM
        assert companion.poll() is None  # still sending: the disarm alone stopped the boat
    finally:
        if companion is not None and companion.poll() is None:
            companion.kill()
            companion.wait(5)
        bench.stop()


def test_the_service_lets_a_boat_without_a_receiver_arm_and_its_death_holds_it(
    ardurover: Path, tmp_path: Path
) -> None:
    bench = Bench(ardurover, tmp_path / "firmware", {"SIM_RC_FAIL": 1}, companion=True)
    mission = mission_file(tmp_path, output={"rc_receiver": False})
    service = subprocess.Popen(
        [sys.executable, "-m", "usv_companion", "run", str(mission),
         "--connect", f"udpin:127.0.0.1:{bench.companion_port}", "--out", str(tmp_path / "run"),
         "--time-scale", f"{SPEEDUP:g}"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        bench.boot()
        bench.arm_in_manual()  # refused ("Arm: Radio failsafe on") until the service's overrides
        assert bench.pump(lambda: bench.rc is not None and bench.rc.chan3_raw == 1500, 5.0)
        bench.run_for(2.0)
        assert bench.armed and bench.mode == MANUAL and bench.servos[-1].pair == TRIM
        assert "Arm: Radio failsafe on" in [text for _, text in bench.texts]  # before them
        bench.drain()
        killed_at = bench.t
        service.send_signal(signal.SIGKILL)
        service.wait(5)
        assert bench.pump(lambda: bench.mode == HOLD, RC_OVERRIDE_TIME_S + 2.5)
        hold_at = next(t for t, mode in bench.modes if t >= killed_at and mode == HOLD)
        assert hold_at - killed_at <= 0.5 + 1.5 + 0.5  # 0.5 s, FS_TIMEOUT, the stream's slack
        bench.run_for(0.5)  # the STATUSTEXT of that loop may come after its HEARTBEAT
        assert "Radio Failsafe" in [text for t, text in bench.texts if t >= killed_at]
        assert bench.servos[-1].pair == TRIM
    finally:
        if service.poll() is None:
            service.kill()
            service.wait(5)
        bench.stop()
