"""Fault injection in lock step: the SITL (`sitl.faults`) duplicates, reorders and delays
the datagrams it sends, loses packets in a burst, jumps an AIS position, glitches the GPS
and reboots the autopilot mid-run; the service keeps r_min, or commands neutral within the
state timeout and says so.

Runs on `usv_companion.harness.lockstep.Harness`: the SITL's simulation and the service's
session stepped together in simulated time, so every bound is exact and counted in
control periods. Safety is judged on the true plant state of every physics step. The
missions are test_service_e2e's (a line past a ship reported over AIS) at 200 Hz physics
and 20 Hz control; the UDP smoke tests of the same faults are in test_faults_udp.py.
"""

from __future__ import annotations

import itertools
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from test_service_e2e import mission_file

from sitl.autopilot import LOOP_HZ
from sitl.faults import within
from usv_companion.harness.lockstep import FROM_SERVICE, NOTICE, TO_SERVICE, Harness, Seen
from usv_companion.mavlink.decode import NO_POSITION_YET
from usv_companion.mavlink.geo import geodetic_to_ned
from usv_companion.mavlink.protocol import ROVER_MODES
from usv_companion.settings.mission import load_mission

SHIP = {"name": "ship", "r_min_m": 5.0, "position_m": [0.5, -0.5], "mmsi": 235000009}
PHYSICS_HZ = 200.0
#: Where the lock-step runs end: past the closest approach to the ship (about 26 s).
END_S = 40.0
STATE_TIMEOUT = "vehicle state timeout: neutral"
NEUTRAL = (1500, 1500)
RELEASE = (0, 0)


def harness(tmp_path: Path, faults: dict[str, float], **over: Any) -> Harness:
    """The e2e mission with the ship and these faults, flown until the service drives: a
    boat without an RC receiver (SIM_RC_FAIL 1), so Rover's radio failsafe stops it."""
    path = mission_file(
        tmp_path, targets=[SHIP], sim={"physics_hz": PHYSICS_HZ},
        sitl={"faults": faults, "ais_interval_s": 1.0, "params": {"SIM_RC_FAIL": 1}}, **over,
    )  # fmt: skip
    h = Harness(load_mission(path), signed=False, seed=0, record=True)
    h.engage()
    return h


def truth(h: Harness) -> dict[str, np.ndarray]:
    """The ground truth of every physics step so far, by column."""
    g = np.array(h.truth)
    return {name: g[:, i] for i, name in enumerate(h.sim.columns)}


def distances(h: Harness) -> np.ndarray:
    """True distance to the ship at every physics step."""
    g = truth(h)
    return np.hypot(g["x"] - g["tgt0_x"], g["y"] - g["tgt0_y"])


def assert_r_min_kept_and_passed(h: Harness) -> None:
    """r_min kept at every physics step, and the boat went past the ship on its line."""
    assert distances(h).min() >= SHIP["r_min_m"]
    assert h.sim.state.x > 5.0 and h.sim.state.y > 5.0


def no_fix(m: Any) -> bool:
    """A GLOBAL_POSITION_INT of an EKF without origin (after each boot): lat = lon = 0."""
    return m.get_type() == "GLOBAL_POSITION_INT" and m.lat == 0 and m.lon == 0


def received(h: Harness) -> list[Any]:
    """The messages the service received, in order."""
    return [s.msg for s in h.log if s.direction == TO_SERVICE]


def rejected_besides_no_fix(h: Harness) -> dict[str, int]:
    """The session's rejections but those of the positions without fix, which must be one
    per such position received once the autopilot was known (none is used)."""
    rejected = dict(h.session.counters.rejected)
    msgs = received(h)
    known = next(i for i, m in enumerate(msgs) if m.get_type() == "HEARTBEAT")
    assert rejected.pop(NO_POSITION_YET, 0) == sum(map(no_fix, msgs[known:]))
    return rejected


def t_engaged(h: Harness) -> float:
    """When the service (first) engaged."""
    return next(s.t for s in h.log if s.direction == NOTICE and s.msg.text.startswith("engaged"))


def interval_requests(log: list[Seen]) -> list[tuple[int, float]]:
    """(message id, interval in us) of each SET_MESSAGE_INTERVAL the service sent."""
    return [(int(s.msg.param1), s.msg.param2) for s in log if s.direction == FROM_SERVICE
            and s.msg.get_type() == "COMMAND_LONG"
            and s.msg.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL]  # fmt: skip


def overrides(log: list[Seen]) -> list[Any]:
    return [s.msg for s in log if s.direction == FROM_SERVICE
            and s.msg.get_type() == "RC_CHANNELS_OVERRIDE"]  # fmt: skip


def pwm(m: Any) -> tuple[int, int]:
    return m.chan1_raw, m.chan3_raw


def sent_text(h: Harness, text: str) -> int:
    """Index in the log of the STATUSTEXT `text` the service sent (first one; the message
    carries a notice's first 50 bytes)."""
    for i, s in enumerate(h.log):
        kind = s.msg.get_type() if s.direction == FROM_SERVICE else None
        if kind == "STATUSTEXT" and s.msg.text == text[:50]:
            return i
    raise AssertionError(f"{text!r} not sent; notices: {h.texts()}")


def position_error(h: Harness, s: Seen) -> float:
    """How far a GLOBAL_POSITION_INT received at s.t is from the true position then."""
    m = s.msg
    x, y = geodetic_to_ned(m.lat * 1e-7, m.lon * 1e-7, h.mission.origin.lat_deg,
                           h.mission.origin.lon_deg)  # fmt: skip
    row = h.truth[round(s.t * PHYSICS_HZ)]
    assert row[0] == pytest.approx(s.t)
    return math.hypot(x - row[1], y - row[2])


def last_state(h: Harness, before: int) -> int:
    """Index in the log of the last whole plausible vehicle state the service received
    before index `before`: the older of the last true position and the last attitude."""
    last: dict[str, int] = {}
    for i, s in enumerate(h.log[:before]):
        if s.direction != TO_SERVICE:
            continue
        kind = s.msg.get_type()
        if kind == "ATTITUDE" or (kind == "GLOBAL_POSITION_INT" and position_error(h, s) < 1.0):
            last[kind] = i
    return min(last.values())


def neutral_within_timeout(
    h: Harness, until: str | None = None, text: str = STATE_TIMEOUT
) -> Seen:
    """The service said `text` ("vehicle state timeout: neutral") as a WARNING in the first
    control period after the state timeout had run out since the last plausible state, sent
    at most (timeout + one period) worth of moving setpoints after that state, and only
    neutral ones after the fault (until the notice `until` is sent). The fault's STATUSTEXT."""
    timeout = h.session.settings.state_timeout_s
    i_fault = sent_text(h, text)
    fault = h.log[i_fault]
    assert fault.msg.severity == mavlink.MAV_SEVERITY_WARNING
    assert Seen(fault.t, NOTICE, (mavlink.MAV_SEVERITY_WARNING, text)) in h.log
    i_state = last_state(h, i_fault)
    t_state = h.log[i_state].t
    assert timeout < fault.t - t_state <= timeout + h.h + 1e-9
    moving = [m for m in overrides(h.log[i_state:i_fault]) if pwm(m) != NEUTRAL]
    assert 0 < len(moving) <= round(timeout / h.h) + 1
    end = len(h.log) if until is None else sent_text(h, until)
    after = overrides(h.log[i_fault:end])
    assert after and all(pwm(m) == NEUTRAL for m in after)
    return fault


# ------------------------------------------------------------ datagram faults


@pytest.mark.parametrize(
    "faults", [{"duplicate": 0.3}, {"reorder": 0.3}, {"delay_s": 0.15}],
    ids=["duplicated", "reordered", "delayed"],
)  # fmt: skip
def test_duplicated_reordered_delayed_packets_keep_r_min(
    tmp_path: Path, faults: dict[str, float]
) -> None:
    h = harness(tmp_path, faults)
    h.run_until(END_S)
    assert (h.session.phase, h.session.fault) == ("engaged", "")
    assert h.texts().count("engaged in MANUAL") == 1  # never left
    msgs = received(h)
    rejected = rejected_besides_no_fix(h)
    if "duplicate" in faults:
        # every copy of a state message with a fix is rejected as out of order, only those
        known = next(i for i, m in enumerate(msgs) if m.get_type() == "HEARTBEAT")
        states = [
            bytes(m.get_msgbuf()) for m in msgs[known:]
            if m.get_type() in ("GLOBAL_POSITION_INT", "ATTITUDE") and not no_fix(m)
        ]  # fmt: skip
        copies = len(states) - len(set(states))  # a copy may come after the loop's others
        assert copies > 100
        assert rejected == {"out of order": copies}
    if "reorder" in faults:
        seqs = [m.get_seq() for m in msgs]
        assert sum(0 < (a - b) % 256 < 128 for a, b in itertools.pairwise(seqs)) > 100
    if "delay_s" in faults:
        # each state message arrives delay_s after it was stamped, at the first physics step
        # at or after that (float sums can make it the next one; time_boot_ms is whole ms)
        lags = [
            s.t - s.msg.time_boot_ms / 1000.0 for s in h.log if s.direction == TO_SERVICE
            and s.msg.get_type() in ("GLOBAL_POSITION_INT", "ATTITUDE")
        ]  # fmt: skip
        assert len(lags) > 1000
        late = faults["delay_s"] + 1.0 / PHYSICS_HZ + 1e-3
        assert faults["delay_s"] - 1e-9 <= min(lags) <= max(lags) <= late
    if "duplicate" not in faults:
        assert rejected == {}
    assert_r_min_kept_and_passed(h)


# ------------------------------------------------------------------ AIS jump


def test_ais_jump_of_100_m_is_rejected_and_r_min_kept(tmp_path: Path) -> None:
    # the jump is on while the boat passes closest to the ship
    faults = {"ais_jump_at_s": 22.0, "ais_jump_m": 100.0, "ais_jump_s": 6.0}
    h = harness(tmp_path, faults)
    h.run_until(END_S)
    assert (h.session.phase, h.session.fault) == ("engaged", "")
    reports = [s for s in h.log if s.direction == TO_SERVICE and s.msg.get_type() == "AIS_VESSEL"]
    ship = h.sim.targets[0].motion
    jumped = []
    for s in reports:
        x, y = geodetic_to_ned(s.msg.lat * 1e-7, s.msg.lon * 1e-7, h.mission.origin.lat_deg,
                               h.mission.origin.lon_deg)  # fmt: skip
        p = ship.sample(s.t)
        if math.hypot(x - p.x, y - p.y) > 50.0:
            jumped.append(s)
    # every jumped report was rejected (and only those): 6 s of them at 1 Hz
    assert len(jumped) == 6
    assert all(within(22.0, 6.0, s.t) for s in jumped)
    assert rejected_besides_no_fix(h) == {"ais position jump": len(jumped)}
    i = sent_text(h, "rejected: ais position jump")
    assert h.log[i].t == jumped[0].t
    # the boat was closest to the ship while the jump was on
    g = truth(h)
    assert within(22.0, 6.0, g["t"][int(np.argmin(distances(h)))])
    assert_r_min_kept_and_passed(h)


# ---------------------------------------------------- loss burst, GPS glitch


@pytest.mark.parametrize(
    "faults",
    [{"loss_at_s": 12.0, "loss_s": 1.5}, {"gps_glitch_at_s": 12.0, "gps_glitch_m": 50.0}],
    ids=["loss-burst", "gps-glitch"],
)
def test_loss_burst_and_gps_glitch_give_neutral_within_the_timeout(
    tmp_path: Path, faults: dict[str, float]
) -> None:
    fast = {"state_timeout_s": 0.5}  # shorter than the faults it must catch
    h = harness(tmp_path, faults, failsafe=fast)
    h.run_until(18.0)
    assert (h.session.phase, h.session.fault) == ("faulted", "neutral")  # latched
    text = STATE_TIMEOUT
    if "gps_glitch_at_s" in faults:
        # positions kept coming, 50 m off: the fault names the rejection, not a timeout
        text = next(t for t in h.texts() if t.endswith(": neutral"))
        found = re.fullmatch(r"rejected state: position jump (\S+) m beyond (\S+): neutral", text)
        assert found is not None, text
        jump, allowed = map(float, found.groups())
        assert 45.0 < jump < 55.0 and allowed < jump
    fault = neutral_within_timeout(h, text=text)
    assert within(12.0, 1.5, fault.t)  # during the fault
    g = truth(h)
    n = np.hypot(g["n_left"], g["n_right"])
    t = g["t"]
    # the plant: thrust while driving, none from the first neutral setpoint that arrived
    if "loss_at_s" in faults:
        # what the service sent in the burst was lost too: its first neutral setpoint
        # reaches the SITL in the control period the burst ends (Rover's own radio failsafe
        # may have zeroed the throttle before, once the overrides stopped arriving)
        end = faults["loss_at_s"] + faults["loss_s"]
        assert h.dropped > 0
        t_neutral = next(s.t for s in h.log if s.direction == FROM_SERVICE and s.t >= end)
        assert t_neutral < end + h.h + 1e-9
    else:
        assert h.dropped == 0
        t_neutral = fault.t
        first = next(
            s for s in h.log if s.direction == TO_SERVICE
            and s.msg.get_type() == "GLOBAL_POSITION_INT" and not no_fix(s.msg)
            and position_error(h, s) > 40.0
        )  # fmt: skip
        stream = 1.0 / h.session.link.settings.state_rate_hz
        assert 12.0 <= first.t < 12.0 + stream + 1.0 / PHYSICS_HZ  # the first one after 12 s
        first_text = next(t for t in h.texts() if t.startswith("rejected state: position jump"))
        assert h.log[sent_text(h, first_text)].t == first.t
        assert h.session.counters.rejected["position jump"] > 0
    # it was driving (from the control period after the first setpoint: Rover reads its RC
    # input in its own loop)
    assert np.all(n[(t > t_engaged(h) + h.h) & (t < 12.0)] > 0.0)
    assert np.all(n[t >= t_neutral + h.h] == 0.0)  # Rover's loop applies it within a period
    assert distances(h).min() >= SHIP["r_min_m"]


# -------------------------------------------------------------------- reboot


def test_autopilot_reboot_mid_run(tmp_path: Path) -> None:
    h = harness(
        tmp_path,
        {"reboot_at_s": 12.0, "reboot_s": 1.0},
        failsafe={"state_timeout_s": 0.5},  # shorter than the reboot
    )
    h.run_until(16.0)
    cleared = "failsafe cleared: pilot has control"
    fault = neutral_within_timeout(h, until=cleared)
    assert within(12.0, 1.0, fault.t)  # while the autopilot was silent
    # the rebooted autopilot is disarmed: the failsafe clears in the control period of its
    # first heartbeat, one second after it booted (its interval, set at boot: GCS_Common.cpp
    # set_ap_message_interval), and the outputs are released
    i_clear = sent_text(h, cleared)
    hb = next(s for s in h.log if s.direction == TO_SERVICE and s.msg.get_type() == "HEARTBEAT"
              and s.t >= 13.0)  # fmt: skip
    assert hb.t == pytest.approx(14.0)
    assert not hb.msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert 0.0 <= h.log[i_clear].t - hb.t <= h.h
    released = overrides(h.log[i_clear:])
    assert [pwm(m) for m in released[:3]] == [RELEASE] * 3
    assert h.session.phase == "idle"
    # the reboot is noticed on the first state message of the new boot ...
    rebooted = [s for s in h.log if s.direction == NOTICE
                and s.msg.text == "autopilot rebooted: requesting streams again"]  # fmt: skip
    assert len(rebooted) == 1
    first_state = next(s for s in h.log if s.direction == TO_SERVICE and s.t >= 13.0
                       and s.msg.get_type() in ("GLOBAL_POSITION_INT", "ATTITUDE"))  # fmt: skip
    # Rover's default streams (1 Hz) first go out one interval after boot
    assert first_state.msg.time_boot_ms == 1000
    assert rebooted[0].t == first_state.t
    # ... and the streams are asked for again: the same requests as at the first boot,
    # each once, every one acknowledged, and the rebooted autopilot streams as asked
    i_rebooted = h.log.index(rebooted[0])
    first_boot = interval_requests(h.log[:i_rebooted])
    again = interval_requests(h.log[i_rebooted:])
    assert again == first_boot and len(again) >= 3
    acks = [s for s in h.log[i_rebooted:] if s.direction == TO_SERVICE
            and s.msg.get_type() == "COMMAND_ACK"
            and s.msg.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL]  # fmt: skip
    assert [a.msg.result for a in acks] == [mavlink.MAV_RESULT_ACCEPTED] * len(again)
    assert h.session.link.pending() == []
    interval = dict(again)[mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT] / 1e6
    positions = [s.t for s in h.log if s.direction == TO_SERVICE and s.t > acks[-1].t + 0.1
                 and s.msg.get_type() == "GLOBAL_POSITION_INT"]  # fmt: skip
    gaps = np.diff(positions)
    # at the interval on average, each on one of Rover's 20 ms loops (Autopilot.due)
    assert len(gaps) > 20 and abs(float(np.mean(gaps)) - interval) < 1e-3
    assert set(np.round(gaps * LOOP_HZ, 6)) <= {1.0, 2.0}
    # the plant: disarmed from the reboot on, so no thrust
    g = truth(h)
    rebooted_on = g["t"] >= 12.0
    assert np.all(g["n_left"][rebooted_on] == 0.0) and np.all(g["n_right"][rebooted_on] == 0.0)
    assert np.all(g["armed"][rebooted_on] == 0.0)
    # the pilot arms the rebooted autopilot in the mode again: the service drives again
    ap = h.sim.autopilot
    ap.mode = ROVER_MODES[h.session.mode_name]
    ap.armed = True
    h.run_until(56.0)
    texts = h.texts()
    assert texts.count("engaged in MANUAL") == 2
    # only once the preflight of the new boot had passed (it reads the parameters again)
    second = texts.index("engaged in MANUAL", texts.index(rebooted[0].msg.text))
    assert "preflight passed" in texts[texts.index(rebooted[0].msg.text) : second]
    assert (h.session.phase, h.session.fault) == ("engaged", "")
    assert_r_min_kept_and_passed(h)


# --------------------------------------------------------------- determinism


def test_lock_step_runs_are_identical(tmp_path: Path) -> None:
    """Two runs with the same seed see the same messages at the same times."""
    runs = []
    for name in ("a", "b"):
        (tmp_path / name).mkdir()
        h = harness(tmp_path / name, {"reorder": 0.3, "duplicate": 0.3, "delay_s": 0.05})
        h.run_until(10.0)
        log = [(s.t, s.direction, s.msg.get_msgbuf() if s.direction != NOTICE else s.msg)
               for s in h.log]  # fmt: skip
        runs.append((log, h.truth))
    assert runs[0] == runs[1]
