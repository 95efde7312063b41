"""The step follows the state: one setpoint per complete new vehicle state, none on a repeated
or half one, the watchdog's step for a late one (the session alone, then the lock-step
harness, which steps it as the service does)."""

from __future__ import annotations

from pathlib import Path

from test_faults import harness
from test_session import Driver, attitude, heartbeat, make_session, position, sent

from usv_companion.harness.lockstep import FROM_SERVICE, TO_SERVICE
from usv_companion.mavlink.session import MIN_SPACING_PERIODS, WATCHDOG_PERIODS

OVERRIDE = "RC_CHANNELS_OVERRIDE"
STATE = ("GLOBAL_POSITION_INT", "ATTITUDE")


def test_one_setpoint_per_new_state_none_on_a_repeated_or_half_one() -> None:
    s = make_session()
    d = Driver(s)
    d.engage()
    assert s.phase == "engaged"
    h, t = s.h, d.t
    s.receive(heartbeat(True), t)
    # half a state: a position alone is not a complete new state
    s.receive(position(t, t - 10, t - 10), t)
    assert s.next_step_s() > t
    assert s.timer(t) == []
    # the attitude completes it: a step, now
    s.receive(attitude(t), t)
    assert s.next_step_s() <= t
    assert len(sent(s.timer(t), OVERRIDE)) == 1
    assert s.timer(t) == []  # once
    # the same state again (a duplicated datagram): rejected as out of order, no step
    later = t + MIN_SPACING_PERIODS * h
    s.receive(position(t, t - 10, t - 10), later)
    s.receive(attitude(t), later)
    assert s.counters.rejected["out of order"] == 2
    assert s.timer(later) == []
    # no new state: the watchdog steps once, WATCHDOG_PERIODS after the last step
    due = t + WATCHDOG_PERIODS * h
    assert s.next_step_s() == due
    assert s.timer(due - 0.1 * h) == []
    assert len(sent(s.timer(due), OVERRIDE)) == 1
    assert s.timer(due) == []


def test_a_new_state_sooner_than_the_spacing_waits_for_it() -> None:
    s = make_session()
    d = Driver(s)
    d.engage()
    t, h = d.t, s.h
    s.receive(heartbeat(True), t)
    s.receive(position(t, t - 10, t - 10), t)
    s.receive(attitude(t), t)
    assert len(sent(s.timer(t), OVERRIDE)) == 1
    soon = t + 0.2 * h
    s.receive(position(soon, soon - 10, soon - 10), soon)
    s.receive(attitude(soon), soon)
    assert s.next_step_s() == t + MIN_SPACING_PERIODS * h
    assert s.timer(soon) == []
    assert len(sent(s.timer(t + MIN_SPACING_PERIODS * h), OVERRIDE)) == 1


def test_in_lock_step_each_setpoint_follows_a_complete_new_state(tmp_path: Path) -> None:
    h = harness(tmp_path, {})  # engaged
    h.log.clear()
    h.captured.clear()
    for _ in range(round(5.0 / h.h)):
        h.period(capture=True)
    seen: set[str] | None = None  # from the first setpoint on
    setpoints = 0
    for s in h.log:
        if s.direction == TO_SERVICE and s.msg.get_type() in STATE and seen is not None:
            seen.add(s.msg.get_type())
        elif s.direction == FROM_SERVICE and s.msg.get_type() == OVERRIDE:
            setpoints += 1
            assert seen in (None, set(STATE))  # a position and an attitude since the last
            seen = set()
    states = sum(1 for s in h.log if s.direction == TO_SERVICE and s.msg.get_type() == STATE[0])
    assert setpoints >= states - 1  # and (the stream is steady) one for each
    # a duplicate of the last state datagrams: no setpoint
    before = len(h.setpoints)
    last = [buf for buf in h.captured if buf[7] in (33, 30)][-2:]  # GPI, ATTITUDE ids
    assert len(last) == 2
    for buf in last:
        h.to_service(buf)
    assert len(h.setpoints) == before
