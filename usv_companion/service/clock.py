"""The service's clock: monotonic seconds since its start, times a scale, in whole
microseconds (so that a run's instants can be written down and fed again exactly).

With `follow` (the soak: a SITL run with `--speedup`, never a boat) it keeps the SITL's
simulated time, so that the failsafe timeouts are judged in it and not in wall-clock
hiccups of a loaded machine multiplied by the scale. The autopilot's time_boot_ms in the
messages it sends (`heard`), mapped to this clock by their offset at the first one, is the
simulated time last heard; the clock runs on the monotonic clock times the scale, but stays
between that time and `LEAD_S` past it. A SITL that is not scheduled does not advance its
simulation, and then neither does this clock (by more than `LEAD_S`); after the service
itself was not scheduled, the clock catches up with the simulation as the queued messages
are read. An autopilot time that steps back by more than `REANCHOR_S` (a reboot) maps anew.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

#: Following: how far (its own s) the clock may run past the simulated time last heard.
LEAD_S = 0.1
#: Following: a step back of the autopilot's time by more than this (s) maps it anew.
REANCHOR_S = 2.0


class ServiceClock:
    """Monotonic seconds since creation, times `scale`, in whole microseconds."""

    def __init__(
        self,
        scale: float = 1.0,
        follow: bool = False,
        monotonic: Callable[[], float] = time.monotonic,
    ) -> None:
        if not scale > 0:
            raise ValueError("time scale must be positive")
        self.scale = scale
        self.follow = follow
        self._monotonic = monotonic
        self._m_last = monotonic()
        self._us = 0
        self._offset_us: int | None = None  # this clock minus the autopilot's
        self._boot_us = 0  # the autopilot's time last heard
        self._lead_us = round(LEAD_S * 1e6)

    def now_us(self) -> int:
        """The time in whole microseconds (never decreasing)."""
        m = self._monotonic()
        us = self._us + max(0, round((m - self._m_last) * self.scale * 1e6))
        self._m_last = m
        if self._offset_us is not None:
            sim = self._boot_us + self._offset_us
            us = max(self._us, min(max(us, sim), sim + self._lead_us))
        self._us = us
        return us

    def now(self) -> float:
        """The time in seconds."""
        return self.now_us() / 1e6

    def heard(self, boot_s: float | None = None) -> int:
        """A message was received now (`boot_s`: the autopilot's time_boot_ms in it, s, when
        it has one); the time it was received at (µs)."""
        if self.follow and boot_s is not None and math.isfinite(boot_s):
            boot_us = round(boot_s * 1e6)
            if self._offset_us is None or boot_us < self._boot_us - REANCHOR_S * 1e6:
                self._offset_us = self.now_us() - boot_us
                self._boot_us = boot_us
            self._boot_us = max(self._boot_us, boot_us)
        return self.now_us()
