"""What the session tells of its controller steps besides the setpoints, with explicit time:
a notice when a target starts or stops outpacing the plan, and the telemetry at its rate."""

from __future__ import annotations

import math
from typing import Any

from usv_companion.mavlink.control_step import telemetry
from usv_companion.mavlink.events import INFO, WARNING, Sample


class StepReport:
    """Whether the last step was outpaced, and when telemetry is next due."""

    def __init__(self) -> None:
        self.outpaced = False
        self.next_telemetry = -math.inf

    def outpaced_notice(self, outpaced: bool) -> tuple[int, str] | None:
        """The notice (severity, text) if a step's `outpaced` differs from the last's."""
        if outpaced == self.outpaced:
            return None
        self.outpaced = outpaced
        if outpaced:
            return WARNING, "target faster than the plan closing in: r_min not guaranteed"
        return INFO, "no target outpacing the plan"

    def telemetry(
        self, sample: Sample, now: float, rate_hz: float, since_start_s: float
    ) -> list[Any]:
        """The telemetry of a step's `sample` at `now` if due at `rate_hz` (0: none), stamped
        `since_start_s` after the session's start (its row is read only then)."""
        if not (rate_hz > 0 and now >= self.next_telemetry):
            return []
        self.next_telemetry = now + 1.0 / rate_hz
        return list(telemetry(sample.row, int(1000.0 * since_start_s) & 0xFFFFFFFF))
