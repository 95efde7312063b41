"""The WAM-V plant as the JSON physics of ArduPilot's SITL: servo frames in, sensor state out.

ArduPilot's JSON interface (`libraries/SITL/examples/JSON/readme.md`, parsed by
`libraries/SITL/SIM_JSON.cpp`, `JSON::recv_fdm` and `parse_sensors`): each physics frame the
firmware sends a binary servo packet (magic 18458: frame rate, frame count, 16 PWMs; magic
29569 with SERVO_32_ENABLE: 32 PWMs) and waits for one line of compact JSON with the absolute
physics `timestamp` (s), `imu.gyro` (rad/s, body), `imu.accel_body` (m/s², body: specific
force, what an accelerometer measures, so −g on z at rest), `position` and `velocity` (m, m/s,
NED from home) and `attitude` (roll, pitch, yaw in rad). Its time advances by the difference
of two timestamps, so the run is lock-step: nothing moves until the physics answers.

`FirmwarePhysics.answer(frame)` steps the plant by exactly that frame's period, 1/frame_rate,
and returns the reply and the ground-truth row of the step (`sitl.simulation.COLUMNS`). No
sockets here: `sitl.firmware.serve` is the shell.
"""

from __future__ import annotations

import json
import struct
from typing import NamedTuple

from usv_companion.model import VesselState, body_to_ned

from ..plant import Plant

#: Magic numbers of the servo packet with 16 and 32 channels (SIM_JSON.h `servo_packet_16/32`).
MAGIC_16 = 18458
MAGIC_32 = 29569
#: Standard gravity (AP_Math GRAVITY_MSS).
GRAVITY_MSS = 9.80665
#: SERVO1 (port, ThrottleLeft) and SERVO3 (starboard, ThrottleRight) as packet indices.
LEFT, RIGHT = 0, 2


class ServoFrame(NamedTuple):
    """One servo packet: the physics rate the firmware asks for, its frame count, the PWMs."""

    frame_rate_hz: int
    frame_count: int
    pwm: tuple[int, ...]


def parse_servo_frame(data: bytes) -> ServoFrame | None:
    """A servo packet decoded; None if it is not one (wrong magic or length)."""
    if len(data) < 8:
        return None
    magic, rate, count = struct.unpack_from("<HHI", data)
    channels = {MAGIC_16: 16, MAGIC_32: 32}.get(magic)
    if channels is None or len(data) != 8 + 2 * channels or rate == 0:
        return None
    return ServoFrame(rate, count, struct.unpack_from(f"<{channels}H", data, 8))


def sensor_line(
    timestamp_s: float,
    state: VesselState,
    accel_body: tuple[float, float, float],
    home: tuple[float, float] = (0.0, 0.0),
) -> bytes:
    """The JSON reply for a boat level on the water in this state: attitude (0, 0, psi), gyro
    (0, 0, r), velocity NED, position NED from `home` (the firmware's -O point, in the
    plant's frame; down 0) and the specific force in body axes (the hull's acceleration
    minus gravity: z is −g). Compact (no space after a colon: the parser steps over
    `"key":` by length) and framed by newlines."""
    x, y, psi, u, v, r = state
    x, y = x - home[0], y - home[1]
    vn, ve = body_to_ned(psi, u, v)
    ax, ay, _ = accel_body
    fields = {
        "timestamp": timestamp_s,
        "imu": {"gyro": [0.0, 0.0, r], "accel_body": [ax, ay, -GRAVITY_MSS]},
        "position": [x, y, 0.0],
        "attitude": [0.0, 0.0, psi],
        "velocity": [vn, ve, 0.0],
    }
    return b"\n" + json.dumps(fields, separators=(",", ":")).encode() + b"\n"


class FirmwarePhysics:
    """The plant answering servo frames; `t` is the physics time of its state."""

    def __init__(self, plant: Plant) -> None:
        self.plant = plant
        self.home = (plant.state.x, plant.state.y)  # the firmware's home: where the boat starts
        self.t = 0.0
        self.frames = 0
        self.last_count: int | None = None
        self.repeats = 0  # frames the firmware resent without a new count (lost replies)

    def answer(
        self, frame: ServoFrame, armed: bool
    ) -> tuple[bytes, tuple[float, ...] | None]:
        """Step by 1/frame_rate under the frame's SERVO1/SERVO3 (`armed`: as the firmware
        last said) and reply with the new state; (reply, (t, state..., applied...)) of the
        step. A resent frame (the same count, sent again when a reply was lost) is answered
        with the current state, without a step, and gives no row."""
        if frame.frame_count == self.last_count:
            self.repeats += 1
            return sensor_line(self.t, self.plant.state, (0.0, 0.0, 0.0), self.home), None
        self.last_count = frame.frame_count
        h = 1.0 / frame.frame_rate_hz
        t0, s0 = self.t, self.plant.state
        applied = self.plant.step(frame.pwm[LEFT], frame.pwm[RIGHT], h, t0, armed)
        self.t = t0 + h
        self.frames += 1
        accel = self.plant.body_acceleration(applied.tau_x, applied.tau_psi)
        return sensor_line(self.t, self.plant.state, accel, self.home), (t0, *s0, *applied)
