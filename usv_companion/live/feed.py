"""The service's observer for the live page: session events and session state into `LiveState`.

`LiveFeed(session, state, clock, safety)` is given to `Service(observers=...)`: every
`Sample` becomes a sample of the page and every `Notice` one of its notices; at most every
`targets_period_s` of trajectory time, on a sample, the targets the controller sees are
read from the session (`Session.current_targets`, the same call the control step makes)
with their names, and in the robust mode the guard and plan radii `robust.radii` widens
them to. `refresh()` (the server calls it before each push) reads the engagement.
`page_info` is the static part of the page: mission, limits, the planned path. An error
in the feed stops the feed, logged once, and never the service it observes.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from usv_companion.control.robust import SafetyConfig, radii
from usv_companion.control.trajectory import Trajectory
from usv_companion.live.state import LiveState, LiveTarget
from usv_companion.mavlink.events import Notice, Sample
from usv_companion.mavlink.session import Session
from usv_companion.model import VesselState
from usv_companion.service.companion import engagement_status
from usv_companion.settings.mission import Mission

log = logging.getLogger("usv_companion.live")

#: Points of the planned path sent to the page, at most.
PATH_POINTS = 400


def page_info(mission: Mission, trajectory: Trajectory, control: bool) -> dict[str, Any]:
    """The static part of the page: names, limits, r_min, the planned path over
    `sim.duration_s` (NED m), whether the operator may pause (`control`)."""
    duration = mission.sim.duration_s
    n = PATH_POINTS
    path = [(p.x, p.y) for p in (trajectory.sample(duration * i / (n - 1)) for i in range(n))]
    return {
        "mission": mission.name,
        "description": mission.description,
        "safety": mission.safety.mode if mission.controller == "rcbf" else mission.controller,
        "tau_x_max_n": mission.vehicle.tau_x_max_n,
        "tau_psi_max_nm": mission.vehicle.tau_psi_max_nm,
        "r_min_m": {t.name: t.r_min_m for t in mission.targets},
        "duration_s": duration,
        "history_s": mission.live.history_s,
        "rate_hz": mission.live.rate_hz,
        "path": path,
        "control": control,
    }


def robust_safety(mission: Mission) -> SafetyConfig | None:
    """The safety settings whose enlarged circles the page draws (None: not the robust mode)."""
    robust = mission.controller == "rcbf" and mission.safety.mode == "robust"
    return mission.safety if robust else None


class LiveFeed:
    """Session events and state into a `LiveState` (see the module docstring)."""

    def __init__(
        self,
        session: Session,
        state: LiveState,
        clock: Callable[[], float],
        safety: SafetyConfig | None = None,
        targets_period_s: float = 0.1,
        endpoint: str = "",
    ) -> None:
        self.session = session
        self.state = state
        self.clock = clock
        self.safety = safety
        self.targets_period_s = targets_period_s
        self.endpoint = endpoint
        self._next_targets = float("-inf")
        self._t: float | None = None  # trajectory time of the last sample while engaged
        self.failed = False

    def __call__(self, event: Any) -> None:
        """Take one session event; an error stops the feed (logged once), never the service."""
        if self.failed:
            return
        try:
            self._take(event)
        except Exception:  # the page must never stop the controller
            self.failed = True
            log.exception("live page: the feed failed and stops; the service goes on")

    def _take(self, event: Any) -> None:
        if isinstance(event, Sample):
            row = event.row
            self._t = row["t"]
            if row["t"] >= self._next_targets:
                self._next_targets = row["t"] + self.targets_period_s
                self.state.set_targets(self.targets(row))
            self.state.add_sample(row)
        elif isinstance(event, Notice):
            t = self._t if self.session.phase == "engaged" else None
            self.state.add_notice(event.severity, event.text, t)

    def targets(self, row: dict[str, float]) -> list[LiveTarget]:
        """The controller's targets at the sample `row`, named, with their circles."""
        s, now, t = self.session, self.clock(), row["t"]
        feed, table = s.feed, s.targets
        named = [(tg.name, "planned", tg.state(t)) for tg in feed.planned]
        for i in table.interests:
            view = table.interest_view(i, now)
            if view is not None:
                named.append((i.name, "interest", view.state))
        named += [(v.name, "ais", v.state) for v in table.others(now)]
        vessel = VesselState(*(row[c] for c in ("x", "y", "psi", "u", "v", "r")))
        out = []
        for name, kind, tg in named:
            guard_r = plan_r = None
            if self.safety is not None:
                guard, plan = radii(self.safety, vessel, [tg])
                if guard:
                    guard_r, plan_r = guard[0].radius, plan[0].radius
            out.append(LiveTarget(name, kind, tg.x, tg.y, tg.vx, tg.vy, tg.radius, tg.sigma,
                                  guard_r, plan_r))  # fmt: skip
        return out

    def refresh(self) -> None:
        """Read the engagement from the session into the state."""
        s = self.session
        self.state.set_engagement(
            {
                "phase": s.phase,
                "fault": s.fault,
                "paused": s.paused,
                "waiting": s.waiting,
                "armed": s.link.armed,
                "link_ok": s.link.link_ok,
                "mode": s.mode_name,
                "preflight": s.preflight.state,
                "status": engagement_status(s, self.endpoint),
            }
        )
