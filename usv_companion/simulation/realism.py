"""What makes a simulated loop look like a real one: sensor noise and delay, lost packets,
thruster lag, a plant that differs from the controller's model.

Used by the offline simulator (campaign scenarios) and by the SITL, so both corrupt
measurements the same way. All switches are off by default. Pure: randomness comes from
a `random.Random` the caller seeds.
"""

from __future__ import annotations

import math
import random
from collections import deque
from dataclasses import dataclass
from typing import Generic, TypeVar

from usv_companion.model import VesselParams, VesselState
from usv_companion.schema import spec

T = TypeVar("T")


@dataclass(frozen=True)
class RealismConfig:
    """Corruptions between the true plant and what the controller sees or commands."""

    position_noise_m: float = spec(0.0, doc="1-sigma noise on north/east position", unit="m", ge=0)
    heading_noise_deg: float = spec(0.0, doc="1-sigma noise on heading", unit="deg", ge=0)
    velocity_noise_mps: float = spec(0.0, doc="1-sigma noise on velocity", unit="m/s", ge=0)
    yaw_rate_noise_dps: float = spec(0.0, doc="1-sigma noise on yaw rate", unit="deg/s", ge=0)
    sensor_delay_s: float = spec(
        0.0, doc="age of every measurement when it is used", unit="s", ge=0, le=2
    )
    packet_loss: float = spec(0.0, doc="fraction of messages dropped at random", ge=0, lt=1)
    thruster_lag_s: float = spec(
        0.0, doc="first-order time constant between commanded and actual thrust", unit="s", ge=0
    )
    mass_scale: float = spec(1.0, doc="plant inertia = controller model's times this", gt=0.5, lt=2)
    drag_scale: float = spec(1.0, doc="plant drag = controller model's times this", gt=0.5, lt=2)

    def plant(self, model: VesselParams) -> VesselParams:
        """The plant's parameters given the controller's model."""
        if self.mass_scale == 1.0 and self.drag_scale == 1.0:
            return model
        return model.scaled(mass=self.mass_scale, drag=self.drag_scale)


def noisy_state(cfg: RealismConfig, s: VesselState, rng: random.Random) -> VesselState:
    """The state with the configured Gaussian measurement noise added."""
    if not (cfg.position_noise_m or cfg.heading_noise_deg or cfg.velocity_noise_mps
            or cfg.yaw_rate_noise_dps):  # fmt: skip
        return s
    g = rng.gauss
    pn, vn = cfg.position_noise_m, cfg.velocity_noise_mps
    return VesselState(
        s.x + g(0.0, pn) if pn else s.x,
        s.y + g(0.0, pn) if pn else s.y,
        s.psi + g(0.0, math.radians(cfg.heading_noise_deg)) if cfg.heading_noise_deg else s.psi,
        s.u + g(0.0, vn) if vn else s.u,
        s.v + g(0.0, vn) if vn else s.v,
        s.r + g(0.0, math.radians(cfg.yaw_rate_noise_dps)) if cfg.yaw_rate_noise_dps else s.r,
    )


class DelayLine(Generic[T]):
    """Hands out each sample `delay` seconds after it was pushed (the newest old-enough one)."""

    def __init__(self, delay: float) -> None:
        self.delay = delay
        self._queue: deque[tuple[float, T]] = deque()
        self._current: T | None = None

    def push(self, t: float, value: T) -> None:
        self._queue.append((t, value))

    def get(self, t: float) -> T | None:
        """The newest sample pushed at or before t - delay (None before the first one)."""
        q = self._queue
        while q and q[0][0] <= t - self.delay + 1e-12:
            self._current = q.popleft()[1]
        return self._current


class ThrusterLag:
    """First-order lag of each thruster: dT/dt = (T_cmd - T) / time_constant, exact update."""

    def __init__(self, time_constant: float) -> None:
        self.time_constant = time_constant
        self.left = 0.0
        self.right = 0.0

    def update(self, left_cmd: float, right_cmd: float, h: float) -> tuple[float, float]:
        if self.time_constant <= 0:
            self.left, self.right = left_cmd, right_cmd
        else:
            a = math.exp(-h / self.time_constant)
            self.left = left_cmd + (self.left - left_cmd) * a
            self.right = right_cmd + (self.right - right_cmd) * a
        return self.left, self.right


def lost(cfg: RealismConfig, rng: random.Random) -> bool:
    """Whether one message is dropped, with probability `packet_loss`."""
    return cfg.packet_loss > 0 and rng.random() < cfg.packet_loss
