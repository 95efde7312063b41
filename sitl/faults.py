"""Link faults of the SITL (`sitl.faults`): duplicated, reordered and delayed datagrams.

Pure: `Shaper.push(t, buf)` takes one datagram at simulated time t and returns those to
send now; `Shaper.due(t)` releases delayed ones. Randomness comes from a seeded
`random.Random`, so a run is reproducible.
"""

from __future__ import annotations

import heapq
import random

from usv_companion.settings.sitl import FaultConfig


def within(start_s: float | None, length_s: float, t: float) -> bool:
    """Whether t lies in the window [start_s, start_s + length_s) (never if start_s is None)."""
    return start_s is not None and start_s <= t < start_s + length_s


class Shaper:
    """Duplicates, reorders and delays the datagrams of one link as `FaultConfig` says."""

    def __init__(self, faults: FaultConfig, rng: random.Random) -> None:
        self.faults = faults
        self.rng = rng
        self._held: bytes | None = None
        self._delayed: list[tuple[float, int, bytes]] = []
        self._n = 0

    def push(self, t: float, buf: bytes) -> list[bytes]:
        """The datagrams to send at t once `buf` is queued."""
        f = self.faults
        if self._held is not None:
            bufs, self._held = [buf, self._held], None
        elif f.reorder > 0 and self.rng.random() < f.reorder:
            bufs, self._held = [], buf
        else:
            bufs = [buf]
        if f.duplicate > 0:
            bufs = [b for b in bufs for _ in range(2 if self.rng.random() < f.duplicate else 1)]
        if f.delay_s <= 0:
            return bufs
        for b in bufs:
            self._n += 1
            heapq.heappush(self._delayed, (t + f.delay_s, self._n, b))
        return self.due(t)

    def due(self, t: float) -> list[bytes]:
        """Delayed datagrams whose time has come."""
        out = []
        while self._delayed and self._delayed[0][0] <= t:
            out.append(heapq.heappop(self._delayed)[2])
        return out
