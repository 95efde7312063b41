"""Targets as the service sees them over AIS: reported in slots, late, their speed quantised.

The offline simulator otherwise hands the controller every target's state at every step
(less the realism's sensor delay, told as the measurement's age). Through an AIS receiver
and ArduPilot's AP_AIS a target is seen otherwise, as measured on the firmware
(docs/SAFETY.md, "Looking ahead"):

- one report every `interval_s` (ITU-R M.1371-5 Table 1: 10 s for a Class A vessel
  underway below 14 kn), in slots counted from the scenario's start, as both SITLs send
  them;
- each reaching the service `untold_delay_s` after its position was true but told as
  fresh: Rover's scheduler decodes AIS at 5 Hz (`AP_AIS::update`, `Rover/Rover.cpp`
  `scheduler_tasks`) and AIS_VESSEL's `tslc` counts whole seconds from the decode
  (0.2 s at speedup 1, 0.37 s at speedup 5 on the SITL firmware);
- its speed rounded to a multiple of `speed_step_mps` (AIS sends 0.1 kn, 0.0514 m/s;
  ArduPilot 4.7 then truncates it to whole cm/s, which this does not model), its course
  exact.

Between reports each target is predicted as the service predicts it, by its target table
(`control.targets.TargetTable`, the one copy of that rule): at constant velocity, its sigma
grown with the age the service knows. Pure but for the table it fills: time is explicit.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from usv_companion.control.barrier import TargetState
from usv_companion.control.targets import (
    Interest,
    PlannedTarget,
    Report,
    TargetTable,
    TrackingRule,
)
from usv_companion.schema import spec

#: AIS's speed resolution, 0.1 knot (m/s).
AIS_SPEED_STEP_MPS = 0.1 * 1852.0 / 3600.0


@dataclass(frozen=True)
class TargetReports:
    """How the offline simulator reports its targets (`interval_s` 0: every step, exact)."""

    interval_s: float = spec(
        0.0, doc="one report of every target this often, in slots from the start (AIS: 10 s "
        "for a Class A vessel underway); 0: the true state at every step", unit="s", ge=0,
        le=600,
    )  # fmt: skip
    untold_delay_s: float = spec(
        0.0, doc="a report reaches the controller this long after its position was true, "
        "told as fresh (AP_AIS on the SITL firmware: 0.2-0.4 s); needs interval_s",
        unit="s", ge=0, le=5,
    )  # fmt: skip
    speed_step_mps: float = spec(
        0.0, doc="reported speeds rounded to a multiple of this (AIS: 0.0514, 0.1 kn); 0: "
        "exact; needs interval_s", unit="m/s", ge=0, le=1,
    )  # fmt: skip

    @property
    def slotted(self) -> bool:
        return self.interval_s > 0.0


def quantised(vx: float, vy: float, step: float) -> tuple[float, float]:
    """The velocity with its speed rounded to a multiple of `step` (0: as it is), its
    course kept."""
    speed = math.hypot(vx, vy)
    if step <= 0.0 or speed == 0.0:
        return vx, vy
    scale = round(speed / step) * step / speed
    return vx * scale, vy * scale


class SlottedReports:
    """The targets' reports in slots, late and quantised, predicted by a target table."""

    def __init__(
        self, cfg: TargetReports, targets: Sequence[PlannedTarget], rule: TrackingRule
    ) -> None:
        if not cfg.slotted:
            raise ValueError("target reports in slots need interval_s > 0")
        self.cfg = cfg
        self.targets = list(targets)
        self.interests = [
            Interest(tg.name, "ais", i, tg.r_min, tg.sigma) for i, tg in enumerate(self.targets)
        ]
        self.table = TargetTable(self.interests, rule)
        self._slot = 0  # the next slot to arrive

    def seen(self, t: float) -> list[TargetState]:
        """Every target reported so far, predicted at t (s from the scenario's start)."""
        period, delay = self.cfg.interval_s, self.cfg.untold_delay_s
        while self._slot * period + delay <= t + 1e-9:
            at = self._slot * period
            for i, tg in enumerate(self.targets):
                st = tg.reported(at)
                vx, vy = quantised(st.vx, st.vy, self.cfg.speed_step_mps)
                self.table.update(Report("ais", i, at + delay, st.x, st.y, vx, vy, 0.0))
            self._slot += 1
        views = (self.table.interest_view(i, t) for i in self.interests)
        return [v.state for v in views if v is not None]
