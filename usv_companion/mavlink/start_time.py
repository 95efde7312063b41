"""The mission's start time on the caller's clock, from the autopilot's UTC (SYSTEM_TIME).

With `engagement.start_utc` the session does not engage before that time, nor without a UTC
time from the autopilot, and the trajectory clock is 0 at the start time, not at the
engagement. Pure: fed SYSTEM_TIME with the time it was received.
"""

from __future__ import annotations

from typing import Any


class StartTime:
    """The offset of the autopilot's UTC from the caller's clock, and the start it gives."""

    def __init__(self, epoch_s: float | None, utc: str | None) -> None:
        self.epoch_s = epoch_s
        self.utc = utc
        self.utc_minus_now: float | None = None

    def system_time(self, msg: Any, now: float) -> None:
        """Take a SYSTEM_TIME of our autopilot received at `now`."""
        if msg.time_unix_usec > 0:  # 0: the autopilot has no GNSS time yet
            self.utc_minus_now = msg.time_unix_usec / 1e6 - now

    def blocker(self, now: float) -> str:
        """Why the session may not engage at `now` for the start time ('' if it may)."""
        if self.epoch_s is None:
            return ""
        if self.utc_minus_now is None:
            return "no UTC time from the autopilot (SYSTEM_TIME)"
        if now + self.utc_minus_now < self.epoch_s:
            return f"waiting for the start time {self.utc}"
        return ""

    def t_zero(self, now: float) -> float:
        """Where the trajectory clock's 0 is, on the caller's clock, for an engagement at
        `now`: the start time if known, else `now`."""
        if self.epoch_s is None or self.utc_minus_now is None:
            return now
        return self.epoch_s - self.utc_minus_now
