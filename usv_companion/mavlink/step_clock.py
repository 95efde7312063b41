"""When the session steps, with explicit time.

The step follows the state. One step is the housekeeping (heartbeat, stream requests,
watchdogs, engagement) and one controller step. `next_step_s()` says when the next is due,
and `timer(now)` runs it then (and returns nothing before): as soon as a complete new
vehicle state has arrived (a position and an attitude both received after the last step),
but not sooner than `MIN_SPACING_PERIODS` periods after the last step; without one,
`WATCHDOG_PERIODS` periods after the last step (a late or lost state, or no autopilot yet).
A deadline caps the due time: while engaged the session gives the instant just after the
state's timeout runs out, so the state-timeout failsafe does not wait for the watchdog.
So the caller calls `timer` after each message it gives `receive` when `next_step_s()` has
come, and from a timer set for `next_step_s()`. The controller predicts over the state's
true age at the step (now - the older source's receive time, plus `state_latency_s`).
"""

from __future__ import annotations

import math

#: A complete new state steps at once, but not sooner than this many periods after the last
#: step (the controller runs at its mission's rate, not at the state stream's: at 0.5 a
#: 20 Hz mission stepped on every state of Rover's 40 Hz stream, with half the period it
#: was tuned and checked at); without one, `timer` steps this many periods after the last.
MIN_SPACING_PERIODS = 0.9
WATCHDOG_PERIODS = 1.5
#: Slack (s) of the step's due times against float rounding of the caller's clock.
DUE_SLACK_S = 1e-6


class StepClock:
    """When the last step ran (None: none yet), how many have, and when the next is due."""

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self.last_step_s: float | None = None
        self.steps = 0

    def next_step_s(self, state_s: float, deadline_s: float = math.inf) -> float:
        """When the next step is due (-inf: now), the newest complete vehicle state received
        at `state_s`: the spacing's end if it is newer than the last step, else the
        watchdog's; never after `deadline_s` (a timeout running out then)."""
        last = self.last_step_s
        if last is None:
            return -math.inf
        periods = MIN_SPACING_PERIODS if state_s > last else WATCHDOG_PERIODS
        return min(last + periods * self.period_s, deadline_s)

    def due(self, now: float, state_s: float, deadline_s: float = math.inf) -> bool:
        """Whether a step is due at `now` (see `next_step_s`)."""
        return not now < self.next_step_s(state_s, deadline_s) - DUE_SLACK_S

    def stepped(self, now: float) -> None:
        """A step ran at `now`."""
        self.last_step_s = now
        self.steps += 1
