"""What the session core answers with: messages to send, notices, control samples.

Each `Notice` is one log line, and also one STATUSTEXT once the autopilot is known.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, NamedTuple

from pymavlink.dialects.v20 import ardupilotmega as mavlink

#: Our component id: MAV_COMP_ID_ONBOARD_COMPUTER.
COMPONENT_ID = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
#: STATUSTEXT severities used.
INFO, NOTICE, WARNING, CRITICAL = (
    mavlink.MAV_SEVERITY_INFO,
    mavlink.MAV_SEVERITY_NOTICE,
    mavlink.MAV_SEVERITY_WARNING,
    mavlink.MAV_SEVERITY_CRITICAL,
)


class Send(NamedTuple):
    """A message for the autopilot (a pymavlink message object, not yet packed).

    `system` is the source system id to send it from (None: the vehicle's own).
    """

    msg: Any
    system: int | None = None


class Notice(NamedTuple):
    """A transition or warning: one log line; also sent as STATUSTEXT when possible."""

    severity: int
    text: str


class Sample:
    """The controller internals of one control period (one CSV row): the `row` given, or
    made by `build` when first read, once (so that a step's setpoint goes out before its
    row is made); the controller's time `step_ns` without making it."""

    __slots__ = ("_build", "_row", "_step_ns")

    def __init__(
        self,
        row: dict[str, float] | None = None,
        build: Callable[[], dict[str, float]] | None = None,
        step_ns: int | None = None,
    ) -> None:
        if (row is None) == (build is None):
            raise ValueError("a Sample takes a row or a build, one of them")
        self._row = row
        self._build = build
        self._step_ns = step_ns

    @property
    def step_ns(self) -> int:
        """The controller's step time (ns): the row's, read without making the row when it
        was given."""
        return int(self.row["step_ns"]) if self._step_ns is None else self._step_ns

    @property
    def row(self) -> dict[str, float]:
        """The row (made now if it was not yet)."""
        if self._row is None:
            assert self._build is not None
            self._row, self._build = self._build(), None
        return self._row

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Sample) and self.row == other.row

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"Sample({self.row!r})"


Event = Send | Notice | Sample


def statustext(severity: int, text: str) -> Any:
    """STATUSTEXT of one notice (cut to the field's 50 bytes)."""
    return mavlink.MAVLink_statustext_message(severity, text.encode()[:50], 0, 0)


@dataclass
class Counters:
    """Rejected and ignored messages, by reason."""

    rejected: dict[str, int] = field(default_factory=dict)

    def count(self, reason: str) -> bool:
        """Count one rejection; True if it is the first of its kind."""
        n = self.rejected.get(reason, 0)
        self.rejected[reason] = n + 1
        return n == 0
