"""Target reports from the wire into the target table, and the targets the controller sees.

Pure. AIS_VESSEL and FOLLOW_TARGET (radar tracks) are taken only from the configured
sources, decoded into reports in the mission's NED frame, checked for plausibility (a
position the target cannot have reached since its last report is rejected) and stored in
the `TargetTable`. `current(t_plan, now)` lists every target the controller keeps clear of:
the mission's planned targets (no reports, a known motion), the reported targets of
interest and other AIS traffic, each with its stand-off radius and 1-sigma uncertainty.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from usv_companion.control.barrier import TargetState
from usv_companion.mavlink.decode import (
    Limits,
    Rejected,
    SenderClock,
    ais_report,
    radar_report,
)
from usv_companion.targets import PlannedTarget, Report, TargetTable


class TargetFeed:
    """The target table fed from the wire, with the planned targets beside it."""

    def __init__(
        self,
        table: TargetTable,
        planned: Sequence[PlannedTarget],
        origin: tuple[float, float],
        limits: Limits,
        sources: Sequence[tuple[int, int]],
    ) -> None:
        self.table = table
        self.planned = list(planned)
        self.origin = origin
        self.limits = limits
        self.sources = list(sources)
        self._radar_clocks: dict[tuple[int, int], SenderClock] = {}

    def from_source(self, src: tuple[int, int], autopilot_sysid: int | None) -> bool:
        """Whether reports from `src` are taken (default: the autopilot's system)."""
        if not self.sources:
            return autopilot_sysid is not None and src[0] == autopilot_sysid
        return any(src[0] == sy and comp in (0, src[1]) for sy, comp in self.sources)

    def reset_clocks(self) -> None:
        """Forget the radar senders' clocks (after an autopilot reboot)."""
        self._radar_clocks.clear()

    def ais(self, msg: Any, now: float) -> str | None:
        """Take one AIS_VESSEL; the rejection reason, or None if it was used."""
        return self._report(ais_report(msg, now, self.origin, self.limits))

    def radar(self, msg: Any, src: tuple[int, int], now: float) -> str | None:
        """Take one radar FOLLOW_TARGET; its timestamp is mapped through the sender's clock."""
        stamp = msg.timestamp / 1000.0
        clock = self._radar_clocks.setdefault(src, SenderClock())
        if clock.future(stamp, now):
            return "radar timestamp from the future"
        r = radar_report(msg, stamp + min(clock.offset, now - stamp), self.origin, self.limits)
        if not isinstance(r, Rejected):
            clock.update(stamp, now)
        return self._report(r)

    def _report(self, r: Report | Rejected) -> str | None:
        if isinstance(r, Rejected):
            return r.reason
        if self.table.implausible(r):
            return f"{r.source} position jump"
        self.table.update(r)
        return None

    def current(self, t_plan: float, now: float) -> list[TargetState]:
        """Every target at plan time `t_plan` (planned ones) and service time `now` (reported)."""
        out = [tg.state(t_plan) for tg in self.planned]
        for i in self.table.interests:
            view = self.table.interest_view(i, now)
            if view is not None:
                out.append(view.state)
        out += [v.state for v in self.table.others(now)]
        return out
