"""What the live page shows, as plain values: pure, fed by `live.feed`, read by `live.server`.

`LiveState` keeps a bounded history of control samples (the channels the page charts, from
the same rows that feed controller.csv), the latest notices (STATUSTEXTs), the engagement
and the targets with their circles. `snapshot(since)` is one JSON-ready update: every
sample after sample number `since` still held (all of them for None), and the rest whole.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

#: The channels of a sample the page gets, in order (`clearance` and `switching` derived).
CHANNELS = (
    "t", "x", "y", "psi", "tracking_error", "nearest_distance", "clearance", "switching",
    "filter_active", "guard_active", "tau_x", "tau_psi", "tau_x_cmd", "tau_psi_cmd",
)  # fmt: skip
#: Notices kept (the newest).
NOTICES_KEPT = 12


class LiveTarget(NamedTuple):
    """A target as the page draws it: NED position (m) and velocity (m/s), r_min (m), the
    1-sigma uncertainty (m), and in the robust mode the guard and plan radii (m) it keeps."""

    name: str
    kind: str  # "planned" | "interest" | "ais"
    x: float
    y: float
    vx: float
    vy: float
    r_min: float
    sigma: float = 0.0
    guard_radius: float | None = None
    plan_radius: float | None = None


def finite_or_none(v: float) -> float | None:
    """`v` to 4 decimals (mm, mN: far below what the page can show; JSON stays short), and
    inf or NaN, which JSON does not have, as null."""
    return round(v, 4) if math.isfinite(v) else None


def clearance(x: float, y: float, targets: Sequence[LiveTarget]) -> float:
    """Smallest distance from (x, y) to a target's r_min circle (negative inside; inf: none)."""
    return min((math.hypot(x - tg.x, y - tg.y) - tg.r_min for tg in targets), default=math.inf)


def switching(row: Mapping[str, float]) -> float:
    """The safety filter's switching signal I - J: the paper's filter acts when it is > 0."""
    return row["I"] - row["J"]


class LiveState:
    """The page's state: `info` (static: mission, limits, planned path), samples (at most
    `max_samples`), notices, engagement, targets."""

    def __init__(self, info: Mapping[str, Any], max_samples: int) -> None:
        if max_samples < 1:
            raise ValueError("max_samples must be at least 1")
        self.info = dict(info)
        self.samples: deque[tuple[float | None, ...]] = deque(maxlen=max_samples)
        self.count = 0  # samples received since the start
        self.notices: deque[dict[str, Any]] = deque(maxlen=NOTICES_KEPT)
        self.notice_count = 0
        self.engagement: dict[str, Any] = {}
        self.targets: list[LiveTarget] = []

    def add_sample(self, row: Mapping[str, float]) -> None:
        """One control sample (a controller.csv row); its clearance from the current targets."""
        derived = {"clearance": clearance(row["x"], row["y"], self.targets),
                   "switching": switching(row)}  # fmt: skip
        self.samples.append(
            tuple(finite_or_none(float(derived[c] if c in derived else row[c])) for c in CHANNELS)
        )
        self.count += 1

    def add_notice(self, severity: int, text: str, t: float | None) -> None:
        """One notice (a STATUSTEXT), with the trajectory time it came at (None: idle)."""
        self.notice_count += 1
        self.notices.append({"n": self.notice_count, "severity": severity, "text": text, "t": t})

    def set_engagement(self, engagement: Mapping[str, Any]) -> None:
        """The engagement as the page shows it (phase, fault, paused, status line...)."""
        self.engagement = dict(engagement)

    def set_targets(self, targets: Sequence[LiveTarget]) -> None:
        """The targets now, with their circles."""
        self.targets = list(targets)

    def snapshot(self, since: int | None = None) -> dict[str, Any]:
        """One update: samples after number `since` (all held for None; `info` then too)."""
        new = self.count if since is None else max(0, min(self.count - since, self.count))
        rows = list(self.samples)[len(self.samples) - min(new, len(self.samples)) :]
        out: dict[str, Any] = {
            "count": self.count,
            "columns": CHANNELS,
            "samples": rows,
            "notices": list(self.notices),
            "engagement": self.engagement,
            "targets": [
                {
                    k: finite_or_none(v) if isinstance(v, float) else v
                    for k, v in tg._asdict().items()
                }
                for tg in self.targets
            ],
        }
        if since is None:
            out["info"] = self.info
        return out
