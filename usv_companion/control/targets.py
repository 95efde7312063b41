"""The target table: AIS vessels by MMSI and radar tracks by id, predicted between reports.

Pure: every method takes the time explicitly (seconds on the service's clock); no I/O.

Uncertainty rule. A report observed at time t_obs with 1-sigma position accuracy sigma_0
is predicted at constant velocity; its 1-sigma position error at age a = t - t_obs is
sigma(a) = sqrt(sigma_0^2 + (speed_sigma * a)^2). The table hands the controller r_min and
sigma(a); how far beyond r_min an uncertain target is kept is the controller's rule.

Untold delay. An AIS report reaches the service later than its age says: AIS_VESSEL's `tslc`
counts whole seconds from the autopilot's decode, and the decode itself runs on a schedule
(Rover: `AP_AIS::update` at 5 Hz, `Rover/Rover.cpp` `scheduler_tasks`). The rule's
`ais_delay_s` is the mean of that untold delay and `ais_delay_sigma_s` its 1-sigma spread:
an AIS report is predicted as `ais_delay_s` older than told, and a target moving at speed v
(its report's speed sigma where the velocity is unknown) gets v * ais_delay_sigma_s more
sigma_0 (in quadrature):
sigma = sqrt(sigma_0^2 + (v * delay_sigma)^2 + (speed_sigma * (a + delay))^2).
The age the table reports (`TrackView.age_s`, staleness) stays the told one.

Unknown velocity. A report that gives no velocity (an AIS_VESSEL whose COG or speed is not
flagged valid) is kept with zero velocity and its own `speed_sigma_mps`: the prediction
stays where the target was seen and its sigma grows at max(rule speed_sigma, the report's)
instead: the AIS speed when only the course is missing, else the rule's
`unknown_speed_sigma_mps`. A target that reports a speed of zero has a known velocity.

Staleness. A target of interest is lost when its last report is older than its
`max_age_s`; unset, that is `DEFAULT_MAX_AGE_S` of its source: 200 s for AIS (a Class A
vessel at anchor or moored reports every 3 minutes, ITU-R M.1371; ArduPilot re-sends an
unchanged vessel only every 30 s and with its time since the report, so the age is the
report's) and 10 s for radar tracks.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, NamedTuple

from usv_companion.control.barrier import TargetState
from usv_companion.control.trajectory import Trajectory

Source = Literal["ais", "radar"]


#: `max_age_s` of a target of interest that does not set one, by source (s).
DEFAULT_MAX_AGE_S: dict[str, float] = {"ais": 200.0, "radar": 10.0}
#: 1-sigma speed of a target whose report gives no velocity (m/s; see the module docstring).
UNKNOWN_SPEED_SIGMA_MPS = 1.0


def default_max_age_s(source: Source) -> float:
    """The staleness limit of a target of interest of `source` that sets none (s)."""
    return DEFAULT_MAX_AGE_S[source]


class Report(NamedTuple):
    """One target report in mission NED: position (m), velocity (m/s), sigma_0 (m).

    `speed_sigma_mps` None: the velocity is the reported one. A number: the report gives no
    velocity (vx = vy = 0 stand in) and its position error grows at this speed (m/s).
    """

    source: Source
    ident: int
    t_obs: float
    x: float
    y: float
    vx: float
    vy: float
    sigma_m: float
    speed_sigma_mps: float | None = None

    @property
    def velocity_known(self) -> bool:
        """Whether vx, vy are the target's reported velocity (not zeros for "unknown")."""
        return self.speed_sigma_mps is None


@dataclass(frozen=True)
class PlannedTarget:
    """A target whose motion is known in advance: its path (NED), stand-off r_min (m), and how
    it is reported.

    `sigma` (m) is the declared 1-sigma accuracy of its reported position; `bias` (m, NED)
    the actual error of the reports, constant over the run.
    """

    name: str
    motion: Trajectory
    r_min: float
    sigma: float = 0.0
    bias: tuple[float, float] = (0.0, 0.0)

    def state(self, t: float) -> TargetState:
        """The true state at time t."""
        p = self.motion.sample(t)
        return TargetState(p.x, p.y, p.vx, p.vy, self.r_min, self.sigma)

    def reported(self, t: float) -> TargetState:
        """What a report of the state at time t says."""
        p = self.motion.sample(t)
        return TargetState(
            p.x + self.bias[0], p.y + self.bias[1], p.vx, p.vy, self.r_min, self.sigma
        )


@dataclass(frozen=True)
class Interest:
    """A target the mission names: its key, stand-off radius and staleness limit.

    `max_age_s` None is replaced by the source's default (`default_max_age_s`).
    """

    name: str
    source: Source
    ident: int
    r_min_m: float
    accuracy_m: float
    max_age_s: float = None  # type: ignore[assignment]  # None: the source's default

    def __post_init__(self) -> None:
        if self.max_age_s is None:
            object.__setattr__(self, "max_age_s", default_max_age_s(self.source))


class TrackView(NamedTuple):
    """A tracked target at one instant: prediction (radius r_min), age and sigma."""

    name: str
    state: TargetState
    age_s: float
    sigma_m: float
    of_interest: bool


#: The service's default untold AIS delay and its spread, s (`tracking.ais_delay_s`,
#: `ais_delay_sigma_s`): AP_AIS decodes at 5 Hz and the 10 Hz stream adds its own wait
#: (measured on the firmware, 0.15-0.26 s in real time; uniform waits give 0.065 s of spread).
AIS_DELAY_S = 0.2
AIS_DELAY_SIGMA_S = 0.07


@dataclass(frozen=True)
class TrackingRule:
    """Uncertainty growth and the treatment of other traffic (see the module docstring)."""

    speed_sigma_mps: float = 0.05
    unknown_speed_sigma_mps: float = UNKNOWN_SPEED_SIGMA_MPS
    r_avoid_m: float | None = None
    other_max_age_s: float = 60.0
    other_accuracy_m: float = 10.0
    plausible_speed_mps: float = 15.0
    jump_margin_m: float = 5.0
    ais_delay_s: float = 0.0
    ais_delay_sigma_s: float = 0.0


class TargetTable:
    """Latest report per (source, id); the mission's targets of interest and other AIS traffic."""

    def __init__(self, interests: Sequence[Interest], rule: TrackingRule) -> None:
        self.interests = list(interests)
        self.rule = rule
        self._by_key = {(i.source, i.ident): i for i in self.interests}
        self._reports: dict[tuple[Source, int], Report] = {}

    def clear(self) -> None:
        """Forget every report."""
        self._reports.clear()

    def update(self, report: Report) -> bool:
        """Store a report unless an equally new one is already held; True if stored.

        Reports of radar tracks and of AIS vessels that are neither of interest nor to be
        avoided (no `r_avoid_m`) are not kept.
        """
        key = (report.source, report.ident)
        if key not in self._by_key and (report.source != "ais" or self.rule.r_avoid_m is None):
            return False
        old = self._reports.get(key)
        if old is not None and old.t_obs >= report.t_obs:
            return False
        self._reports[key] = report
        return True

    def implausible(self, report: Report) -> bool:
        """Whether a report is further from the last one of its target than the target can
        have gone (plausible_speed_mps over the time between them, plus jump_margin_m and three
        sigma of both positions)."""
        old = self._reports.get((report.source, report.ident))
        if old is None:
            return False
        interest = self._by_key.get((report.source, report.ident))
        accuracy = interest.accuracy_m if interest is not None else self.rule.other_accuracy_m
        sigma = max(accuracy, old.sigma_m) + max(accuracy, report.sigma_m)
        reach = self.rule.plausible_speed_mps * abs(report.t_obs - old.t_obs)
        return math.hypot(report.x - old.x, report.y - old.y) > (
            reach + self.rule.jump_margin_m + 3.0 * sigma
        )

    def speed_sigma(self, report: Report) -> float:
        """How fast (m/s, 1-sigma) the position error of `report` grows with its age."""
        if report.speed_sigma_mps is None:
            return self.rule.speed_sigma_mps
        return max(self.rule.speed_sigma_mps, report.speed_sigma_mps)

    def sigma(self, sigma_0: float, age_s: float, speed_sigma_mps: float | None = None) -> float:
        """1-sigma position error of a report `age_s` old (growing at the rule's speed sigma
        unless `speed_sigma_mps` is given)."""
        rate = self.rule.speed_sigma_mps if speed_sigma_mps is None else speed_sigma_mps
        return math.hypot(sigma_0, rate * max(0.0, age_s))

    def _view(self, name: str, rep: Report, t: float, r_min: float, sigma_0: float,
              of_interest: bool) -> TrackView:  # fmt: skip
        age = t - rep.t_obs
        rate = self.speed_sigma(rep)
        if rep.source == "ais":
            delay = self.rule.ais_delay_s
            speed = math.hypot(rep.vx, rep.vy) if rep.velocity_known else rate
            sigma_0 = math.hypot(sigma_0, speed * self.rule.ais_delay_sigma_s)
        else:
            delay = 0.0
        dt = max(0.0, age) + delay
        sig = self.sigma(sigma_0, dt, rate)
        state = TargetState(rep.x + rep.vx * dt, rep.y + rep.vy * dt, rep.vx, rep.vy, r_min, sig)
        return TrackView(name, state, age, sig, of_interest)

    def interest_view(self, interest: Interest, t: float) -> TrackView | None:
        """The prediction of one target of interest at t, or None before its first report."""
        rep = self._reports.get((interest.source, interest.ident))
        if rep is None:
            return None
        sigma_0 = max(interest.accuracy_m, rep.sigma_m)
        return self._view(interest.name, rep, t, interest.r_min_m, sigma_0, True)

    def others(self, t: float) -> list[TrackView]:
        """Other AIS vessels to keep r_avoid from, forgetting those older than their limit."""
        r_avoid = self.rule.r_avoid_m
        out = []
        for key, rep in list(self._reports.items()):
            if key in self._by_key:
                continue
            if r_avoid is None or t - rep.t_obs > self.rule.other_max_age_s:
                del self._reports[key]
                continue
            sigma_0 = max(self.rule.other_accuracy_m, rep.sigma_m)
            out.append(self._view(f"mmsi {rep.ident}", rep, t, r_avoid, sigma_0, False))
        return out

    def missing(self) -> list[Interest]:
        """Targets of interest never reported."""
        return [i for i in self.interests if (i.source, i.ident) not in self._reports]

    def stale(self, t: float) -> list[Interest]:
        """Targets of interest whose last report is older than their `max_age_s` at t."""
        return [
            i
            for i in self.interests
            if (rep := self._reports.get((i.source, i.ident))) is not None
            and t - rep.t_obs > i.max_age_s
        ]
