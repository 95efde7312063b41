"""ArduPilot's Rover firmware on the bench, for the `firmware` tests.

`Bench` starts the firmware (`sitl.firmware.process`) with its built-in skid-steer toy boat
(`-M motorboat-skid`: SERVO1/SERVO3 drive it, so the physics never matters to a servo
probe), a bench-calibrated board (`config/ardupilot/sitl-bench.param`), the shipped
`rc_skid.param` and the test's own parameters, and talks to it as the ground station
(system 255) on SERIAL0. Every time is the firmware's simulated time, read from the
`time_usec` of its SERVO_OUTPUT_RAW, which it streams at 40 Hz (25 ms, the shortest
interval Rover 4.7 accepts at its 50 Hz loop); every wait is bounded in simulated and in
wall time. Overrides set with `Bench.override` are sent every `OVERRIDE_PERIOD_S` of
simulated time while the bench pumps.

Run as a script (`python firmware_bench.py PORT CH1 CH3`) it is a stand-in companion: it
listens on UDP PORT for the firmware's SERIAL1 and sends RC_CHANNELS_OVERRIDE with these
channel 1 and 3 PWMs, as the ground station's id, 20 times a second until it is killed.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.firmware.process import BENCH_PARAMS, REPO_ROOT, FirmwareArgs, FirmwareProcess
from sitl.firmware.serve import reserve_instance
from usv_companion.harness.pilot import free_udp_port

RC_SKID = REPO_ROOT / "config" / "ardupilot" / "rc_skid.param"
GCS_SYSID = 255
#: RC_CHANNELS_OVERRIDE: channels 1-8 at UINT16_MAX are left alone.
IGNORE = 65535
#: Simulated seconds between two overrides of the bench.
OVERRIDE_PERIOD_S = 0.05
MANUAL, HOLD = 0, 4
#: The firmware's simulated time runs this much faster than the wall clock.
SPEEDUP = 3.0


def _reserve() -> tuple[int, Any]:
    """A free firmware instance, held (`sitl.firmware.serve.reserve_instance`): 4 or 5,
    else one from 7 up (6 is test_firmware_service's), so that two test runs at once (two
    engineers, one machine) never share the ports of one; the UDP ports its serials send to
    are free ones (`free_udp_port`), never a fixed port some other process may hold."""
    try:
        return reserve_instance(4, 6)
    except OSError:
        return reserve_instance(7, 40)


@dataclass(frozen=True)
class Servo:
    """One SERVO_OUTPUT_RAW: simulated time (s) and the PWMs of SERVO1..SERVO4."""

    t: float
    outputs: tuple[int, int, int, int]

    @property
    def left(self) -> int:
        return self.outputs[0]

    @property
    def right(self) -> int:
        return self.outputs[2]

    @property
    def pair(self) -> tuple[int, int]:
        """(SERVO1, SERVO3): the port and starboard thrusters."""
        return self.outputs[0], self.outputs[2]


def override_values(channels: Mapping[int, int]) -> list[int]:
    """The 18 raw fields of an RC_CHANNELS_OVERRIDE setting `channels`, the others left
    alone (UINT16_MAX on 1-8, 0 on 9-18)."""
    return [channels.get(ch, IGNORE if ch <= 8 else 0) for ch in range(1, 19)]


class Bench:
    """One firmware instance, reserved for it, in `workdir`, and the ground station's
    side of SERIAL0; with `companion`, SERIAL1 sends to UDP `companion_port` (free)."""

    def __init__(
        self,
        firmware: Path,
        workdir: Path,
        params: Mapping[str, float] | None = None,
        *,
        files: Sequence[Path] = (BENCH_PARAMS, RC_SKID),
        companion: bool = False,
    ) -> None:
        workdir.mkdir(parents=True, exist_ok=True)
        extra = workdir / "test.param"
        extra.write_text("".join(f"{k} {v:g}\n" for k, v in (params or {}).items()))
        instance, self._reserved = _reserve()
        gcs_port, self.companion_port = free_udp_port(), free_udp_port()
        serials = {0: f"udpclient:127.0.0.1:{gcs_port}"}
        if companion:
            serials[1] = f"udpclient:127.0.0.1:{self.companion_port}"
        self.conn = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{gcs_port}",
            source_system=GCS_SYSID, source_component=190, dialect="ardupilotmega",
        )  # fmt: skip
        args = FirmwareArgs(
            firmware, model="motorboat-skid", defaults=[*files, extra], serials=serials,
            speedup=SPEEDUP, instance=instance,
        )  # fmt: skip
        self.process = FirmwareProcess(args, workdir)
        self.t = 0.0
        self.servos: list[Servo] = []
        self.texts: list[tuple[float, str]] = []
        self.acks: list[tuple[float, int, int]] = []  # (t, command, result)
        self.param_values: dict[str, tuple[float, int]] = {}  # name -> (value, type)
        self.rc: Any = None  # the last RC_CHANNELS
        self.mode: int | None = None
        self.armed = False
        self.modes: list[tuple[float, int]] = []  # (t, custom_mode) of every HEARTBEAT
        self.overriding: dict[int, int] | None = None
        self.heartbeat: Any = None  # the last HEARTBEAT of the autopilot
        self.sequence: list[str] = []  # the type of every message received, in order
        self.positions: list[tuple[float, int, int]] = []  # (t, lat, lon) of GLOBAL_POSITION_INT
        self.boot_ms: list[tuple[str, int]] = []  # (type, time_boot_ms) of ATTITUDE and GPI
        self.param_order: list[str] = []  # the names of the PARAM_VALUEs, as they came
        self.intervals: dict[int, int] = {}  # message id -> interval_us of MESSAGE_INTERVALs
        self._last_override = -1.0

    # -- receiving -----------------------------------------------------------------------

    @property
    def kinds(self) -> set[str]:
        """Every message type received."""
        return set(self.sequence)

    def _handle(self, msg: Any) -> None:
        kind = msg.get_type()
        self.sequence.append(kind)
        if kind == "SERVO_OUTPUT_RAW":
            self.t = msg.time_usec / 1e6
            raw = (msg.servo1_raw, msg.servo2_raw, msg.servo3_raw, msg.servo4_raw)
            self.servos.append(Servo(self.t, raw))
        elif kind == "HEARTBEAT" and msg.get_srcSystem() == 1 and msg.get_srcComponent() == 1:
            self.heartbeat = msg
            self.mode = msg.custom_mode
            self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            self.modes.append((self.t, msg.custom_mode))
        elif kind == "STATUSTEXT":
            self.texts.append((self.t, msg.text))
        elif kind == "COMMAND_ACK":
            self.acks.append((self.t, msg.command, msg.result))
        elif kind == "PARAM_VALUE":
            self.param_values[msg.param_id] = (msg.param_value, msg.param_type)
            self.param_order.append(msg.param_id)
        elif kind == "RC_CHANNELS":
            self.rc = msg
        elif kind == "GLOBAL_POSITION_INT":
            self.positions.append((self.t, msg.lat, msg.lon))
        if kind in ("ATTITUDE", "GLOBAL_POSITION_INT"):
            self.boot_ms.append((kind, msg.time_boot_ms))
        elif kind == "MESSAGE_INTERVAL":
            self.intervals[msg.message_id] = msg.interval_us

    def pump(self, until: Callable[[], bool], sim_s: float, wall_s: float = 40.0) -> bool:
        """Receive (and override) until `until()` holds, at most `sim_s` simulated seconds
        from now and `wall_s` wall seconds; whether it held."""
        start, deadline = self.t, time.monotonic() + wall_s
        while not until():
            if self.t - start > sim_s or time.monotonic() > deadline:
                return False
            if not self.process.alive():
                raise RuntimeError("the firmware exited:\n" + self.process.console()[-2000:])
            msg = self.conn.recv_match(blocking=True, timeout=0.02)
            if msg is not None:
                self._handle(msg)
            if self.overriding is not None and self.t - self._last_override >= OVERRIDE_PERIOD_S:
                self._last_override = self.t
                self.send_override(self.overriding)
        return True

    def drain(self) -> None:
        """Take every message already received."""
        while (msg := self.conn.recv_match(blocking=False)) is not None:
            self._handle(msg)

    def run_for(self, sim_s: float) -> None:
        """Pump for `sim_s` simulated seconds."""
        end = self.t + sim_s
        assert self.pump(lambda: self.t >= end, sim_s + 1.0), "the firmware's time stalled"

    # -- sending -------------------------------------------------------------------------

    def send_override(self, channels: Mapping[int, int], sysid: int = GCS_SYSID) -> None:
        """One RC_CHANNELS_OVERRIDE from system `sysid`."""
        self.conn.mav.srcSystem = sysid
        self.conn.mav.rc_channels_override_send(1, 1, *override_values(channels))
        self.conn.mav.srcSystem = GCS_SYSID

    def send_heartbeat(self) -> None:
        """One HEARTBEAT of the ground station (MAV_TYPE_GCS)."""
        self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def override(self, channels: Mapping[int, int] | None) -> None:
        """Send `channels` (channel -> PWM) every OVERRIDE_PERIOD_S from now on; None
        stops."""
        self.overriding = None if channels is None else dict(channels)
        self._last_override = -1.0

    def until_overridden(self, channels: Mapping[int, int], sim_s: float = 1.0) -> None:
        """Pump until the firmware's RC_CHANNELS shows `channels`: the override in effect
        (a test process starved on a loaded machine reads the firmware's time late, so
        the override it sends may land well after the time it has read)."""

        def shown() -> bool:
            rc = self.rc
            return rc is not None and all(
                getattr(rc, f"chan{c}_raw") == v for c, v in channels.items()
            )

        assert self.pump(shown, sim_s), f"the override {dict(channels)} is not in effect"

    def command(self, cmd: int, *params: float) -> int:
        """COMMAND_LONG to the autopilot; the result of its ACK (bounded wait)."""
        p = [*params, *[0.0] * (7 - len(params))]
        n = len(self.acks)
        self.conn.mav.command_long_send(1, 1, cmd, 0, *p)
        got = self.pump(lambda: any(a[1] == cmd for a in self.acks[n:]), 3.0, 10.0)
        assert got, f"no COMMAND_ACK for {cmd}"
        return next(a[2] for a in self.acks[n:] if a[1] == cmd)

    def message_interval(self, msg_id: int) -> int:
        """MAV_CMD_GET_MESSAGE_INTERVAL: the MESSAGE_INTERVAL's interval_us (accepted)."""
        self.intervals.pop(msg_id, None)
        result = self.command(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, msg_id)
        assert result == mavlink.MAV_RESULT_ACCEPTED, (msg_id, result)
        assert self.pump(lambda: msg_id in self.intervals, 3.0, 10.0), f"no interval of {msg_id}"
        return self.intervals[msg_id]

    def set_param(self, name: str, value: float) -> tuple[float, int]:
        """PARAM_SET; the PARAM_VALUE echoed (value, type)."""
        self.param_values.pop(name, None)
        self.conn.mav.param_set_send(1, 1, name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32)
        assert self.pump(lambda: name in self.param_values, 3.0, 10.0), f"no echo of {name}"
        return self.param_values[name]

    def read_param(self, name: str) -> tuple[float, int] | None:
        """PARAM_REQUEST_READ by name; (value, type), None if the firmware has no such
        parameter (no answer to three requests)."""
        self.param_values.pop(name, None)
        for _ in range(3):
            self.conn.mav.param_request_read_send(1, 1, name.encode(), -1)
            if self.pump(lambda: name in self.param_values, 0.5, 5.0):
                return self.param_values[name]
        return None

    # -- the sequences the tests share -----------------------------------------------------

    def boot(self) -> None:
        """Until the firmware streams: SERVO_OUTPUT_RAW at 40 Hz, HEARTBEAT and RC_CHANNELS
        at 10 Hz, GLOBAL_POSITION_INT at 5 Hz."""
        hb = self.conn.wait_heartbeat(timeout=30)
        assert hb is not None, "no heartbeat from the firmware:\n" + self.process.console()
        for msg_id, interval_us in (
            (mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 25_000),
            (mavlink.MAVLINK_MSG_ID_HEARTBEAT, 100_000),
            (mavlink.MAVLINK_MSG_ID_RC_CHANNELS, 100_000),
            (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 200_000),
        ):
            result = self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval_us)
            assert result == mavlink.MAV_RESULT_ACCEPTED, (msg_id, result)

        def streaming() -> bool:
            return len(self.servos) > 40 and self.servos[-1].t - self.servos[-41].t < 1.5

        assert self.pump(streaming, 10.0), "SERVO_OUTPUT_RAW not at 40 Hz"

    def arm_in_manual(self, sim_s: float = 60.0) -> None:
        """MANUAL, then arm, retried every simulated second until the board's gyros have
        settled (it refuses "Gyros inconsistent" for the first ~25 s)."""
        end = self.t + sim_s
        while self.t < end:
            if self.mode != MANUAL:
                self.command(mavlink.MAV_CMD_DO_SET_MODE, 1, MANUAL)
            elif self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0:
                assert self.pump(lambda: self.armed, 2.0), "armed, but no armed HEARTBEAT"
                return
            self.run_for(1.0)
        raise AssertionError(f"did not arm: {self.texts[-5:]}")

    def servo_at(self, t: float) -> Servo:
        """The first SERVO_OUTPUT_RAW at or after t."""
        return next(s for s in self.servos if s.t >= t)

    def stop(self) -> None:
        self.conn.close()
        self.process.stop()
        self._reserved.close()


def _companion(port: int, ch1: int, ch3: int) -> None:
    conn = mavutil.mavlink_connection(
        f"udpin:127.0.0.1:{port}", source_system=GCS_SYSID, source_component=191
    )
    conn.wait_heartbeat(timeout=60)
    while True:
        conn.mav.rc_channels_override_send(1, 1, *override_values({1: ch1, 3: ch3}))
        conn.recv_match(blocking=False)
        time.sleep(0.05)


if __name__ == "__main__":
    _companion(*(int(a) for a in sys.argv[1:4]))
