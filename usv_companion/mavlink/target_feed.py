"""Target reports from the wire into the target table, and the targets the controller sees.

Pure. AIS_VESSEL and FOLLOW_TARGET (radar tracks) are taken only from the configured
sources, decoded into reports in the mission's NED frame, checked for plausibility (a
position the target cannot have reached since its last report is rejected) and stored in
the `TargetTable`. `current(t_plan, now)` lists every target the controller keeps clear of:
the mission's planned targets (no reports, a known motion), the reported targets of
interest and other AIS traffic, each with its stand-off radius and 1-sigma uncertainty.

Sources. With `tracking.sources` configured, reports are taken from those (system,
component) pairs only (component 0: any component of the system). Without, AIS_VESSEL is
taken from any component of the autopilot's system (ArduPilot's AP_AIS sends it from the
autopilot itself), FOLLOW_TARGET only from a component of the autopilot's system other
than 1: ArduPilot never sends FOLLOW_TARGET (AP_Follow only consumes it), so a radar track
comes from a radar driver, another component, never from the autopilot.

AIS units. `velocity_unit_mps` is the unit of AIS_VESSEL.velocity (cm/s unless the session
sets it from the autopilot's version: `protocol.ais_velocity_unit_mps`, or
`AutopilotLink.ais_velocity_unit_mps`). None means "not known yet": AIS_VESSEL is then
refused (`AIS_UNIT_UNKNOWN`) rather than read 5 times too slow or too fast.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Literal

from usv_companion.control.barrier import TargetState
from usv_companion.control.targets import PlannedTarget, Report, TargetTable
from usv_companion.mavlink.decode import (
    Limits,
    Rejected,
    SenderClock,
    ais_report,
    radar_report,
)
from usv_companion.mavlink.protocol import AIS_VELOCITY_CM_S

#: The autopilot's own component (MAV_COMP_ID_AUTOPILOT1).
AUTOPILOT_COMPONENT = 1
#: Why a report from a sender that is not a configured (or default) source is not used.
UNCONFIGURED_SOURCE = "target report from an unconfigured source"

#: Why an AIS_VESSEL is not used while the velocity unit is unknown.
AIS_UNIT_UNKNOWN = "AIS_VESSEL before the autopilot's version (velocity unit unknown)"

TargetKind = Literal["AIS_VESSEL", "FOLLOW_TARGET"]


class TargetFeed:
    """The target table fed from the wire, with the planned targets beside it."""

    def __init__(
        self,
        table: TargetTable,
        planned: Sequence[PlannedTarget],
        origin: tuple[float, float],
        limits: Limits,
        sources: Sequence[tuple[int, int]],
        velocity_unit_mps: float | None = AIS_VELOCITY_CM_S,
        low_accuracy_sigma_m: float = 0.0,
    ) -> None:
        self.table = table
        self.planned = list(planned)
        self.origin = origin
        self.limits = limits
        self.sources = list(sources)
        #: Unit of AIS_VESSEL.velocity (m/s); the session may set it once it knows the
        #: autopilot's version (`protocol.ais_velocity_unit_mps`).
        self.velocity_unit_mps = velocity_unit_mps
        #: what AIS_VESSEL positions are multiplied by (`protocol.ais_position_scale`).
        self.position_scale = 1.0
        #: sigma_0 (m) of an AIS report without AIS_FLAGS_POSITION_ACCURACY (0: none).
        self.low_accuracy_sigma_m = low_accuracy_sigma_m
        self._radar_clocks: dict[tuple[int, int], SenderClock] = {}

    def from_source(
        self, src: tuple[int, int], autopilot_sysid: int | None, kind: TargetKind | None = None
    ) -> bool:
        """Whether reports of `kind` from `src` are taken (see the module docstring).

        Without configured sources: the autopilot's system; FOLLOW_TARGET only from a
        component other than the autopilot's (1). `kind` None checks the system only (the
        rule common to both kinds; `radar` still refuses component 1).
        """
        if not self.sources:
            if autopilot_sysid is None or src[0] != autopilot_sysid:
                return False
            return kind != "FOLLOW_TARGET" or src[1] != AUTOPILOT_COMPONENT
        return any(src[0] == sy and comp in (0, src[1]) for sy, comp in self.sources)

    def reset_clocks(self) -> None:
        """Forget the radar senders' clocks (after an autopilot reboot)."""
        self._radar_clocks.clear()

    def ais(self, msg: Any, now: float) -> str | None:
        """Take one AIS_VESSEL; the rejection reason, or None if it was used."""
        if self.velocity_unit_mps is None:
            return AIS_UNIT_UNKNOWN
        return self._report(
            ais_report(
                msg, now, self.origin, self.limits, self.velocity_unit_mps,
                self.table.rule.unknown_speed_sigma_mps, self.low_accuracy_sigma_m,
                self.position_scale,
            )
        )  # fmt: skip

    def radar(self, msg: Any, src: tuple[int, int], now: float) -> str | None:
        """Take one radar FOLLOW_TARGET; its timestamp is mapped through the sender's clock.

        Without configured sources, one from the autopilot's component (1) is refused.
        """
        if not self.sources and src[1] == AUTOPILOT_COMPONENT:
            return UNCONFIGURED_SOURCE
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
