"""On ArduPilot's own Rover firmware: the boat stops when the companion dies, and at a disarm.

A stand-in companion (`firmware_bench.py` run as a process, on the firmware's SERIAL1, as
the ground station's id) drives the firmware's skid-steer toy boat in MANUAL at 1700/1700
µs; it is killed with SIGKILL. Everything asserted is what the firmware reports on SERIAL0:
SERVO_OUTPUT_RAW (its `time_usec` is the simulated clock), HEARTBEAT, STATUSTEXT,
RC_CHANNELS. `rc_skid.param` sets RC_OVERRIDE_TIME 1 s. Without a receiver (SIM_RC_FAIL 1)
the boat arms only while overrides flow (the ground station sends neutral ones, as the
service does for such a boat), the radio failsafe zeroes MANUAL's input and FS_ACTION 2
holds the boat; with the simulated receiver (SIM_RC_FAIL 0) the override lapses to its
sticks at trim and MANUAL stays.
"""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import pytest
from firmware_bench import HOLD, MANUAL, Bench, gcs_port
from pymavlink.dialects.v20 import ardupilotmega as mavlink

pytestmark = pytest.mark.firmware

INSTANCE = 4
COMPANION_PORT = gcs_port(INSTANCE) + 1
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
         str(COMPANION_PORT), *map(str, DRIVE)],
    )  # fmt: skip
    bench.override(None)
    assert bench.pump(lambda: bench.servos[-1].pair == DRIVE, 10.0)
    bench.run_for(1.0)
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
    bench = Bench(ardurover, tmp_path, INSTANCE, {"SIM_RC_FAIL": 0 if receiver else 1},
                  companion_port=COMPANION_PORT)  # fmt: skip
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
    bench = Bench(ardurover, tmp_path, INSTANCE, {"SIM_RC_FAIL": 1},
                  companion_port=COMPANION_PORT)  # fmt: skip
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
