"""When the session steps, with explicit time.

The step follows the state. One step is the housekeeping (heartbeat, stream requests,
watchdogs, engagement) and one controller step. `next_step_s()` says when the next is due,
and `timer(now)` runs it then (and returns nothing before): as soon as a complete new
vehicle state has arrived (a position and an attitude both received after the last step),
but not sooner than `MIN_SPACING_PERIODS` periods after the last step that had a new state;
without one, `WATCHDOG_PERIODS` periods after the last step (a late or lost state, or no
autopilot yet). A watchdog step stands in for a late state, so it does not hold the state
back when it comes: Rover sends a 25 ms stream on its 20 ms loop, 20, 20, 20 then 40 ms
apart (`sitl.autopilot.Autopilot.due`, as the firmware does), and at a 50 Hz mission the
watchdog steps 30 ms into each 40 ms gap; counted from that step, the spacing held the
state 8 ms back, and the steps drifted onto the timer (10 ms from state to setpoint).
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
    """When the last step ran (None: none yet) and the last with a new state, how many
    have, and when the next is due."""

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self.last_step_s: float | None = None
        self.last_new_state_step_s: float | None = None
        self.steps = 0

    def next_step_s(self, state_s: float, deadline_s: float = math.inf) -> float:
        """When the next step is due (-inf: now), the newest complete vehicle state received
        at `state_s`: if it is newer than the last step, the spacing's end after the last
        step that had a new state, else the watchdog's after the last step; never after
        `deadline_s` (a timeout running out then)."""
        last = self.last_step_s
        if last is None:
            return -math.inf
        if state_s > last:
            spaced = self.last_new_state_step_s
            due = -math.inf if spaced is None else spaced + MIN_SPACING_PERIODS * self.period_s
        else:
            due = last + WATCHDOG_PERIODS * self.period_s
        return min(due, deadline_s)

    def due(self, now: float, state_s: float, deadline_s: float = math.inf) -> bool:
        """Whether a step is due at `now` (see `next_step_s`)."""
        return not now < self.next_step_s(state_s, deadline_s) - DUE_SLACK_S

    def stepped(self, now: float, state_s: float) -> None:
        """A step ran at `now`, the newest complete state received at `state_s`."""
        if self.last_step_s is None or state_s > self.last_step_s:
            self.last_new_state_step_s = now
        self.last_step_s = now
        self.steps += 1
