"""The bench command: one run gives the JSON and the markdown; targets are marked, not tested.

No test here asserts a time: the figures are whatever the machine gives.
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from usv_companion import benchmarks, jit
from usv_companion.benchmarks.steps import PYTHON_CHECK


@pytest.mark.e2e  # part 4 runs the SITL and the service over UDP loopback
def test_quick_bench_writes_json_and_prints_every_part(
    run_cli: Callable[..., object], tmp_path: Path
) -> None:
    out = tmp_path / "bench.json"
    doc = tmp_path / "BENCHMARKS.md"
    res = run_cli("bench", "--quick", "--json", str(out), "--doc", str(doc))
    assert res.code == 0
    r = json.loads(out.read_text())
    assert r["quick"] is True
    assert set(r) >= {"machine", "cases", "step_vs_targets", "offline_speed", "service_loop"}
    paper = r["cases"]["case_a"]["controllers"]["rCBF (paper law)"]
    assert paper["finite"] and paper["compute_ms_per_sim_s"] > 0
    assert set(r["step_vs_targets"]["rCBF (paper law)"]) == {"1", "3", "10", "20", "100"}
    if jit.available():  # the robust step also timed with the check run as Python
        assert set(r["step_vs_targets"][PYTHON_CHECK]) == {"1", "3", "10", "20"}
    assert r["offline_speed"]["realtime_factor"] > 0
    loop = r["service_loop"]
    assert loop["measured"] and loop["engaged"] and loop["setpoints"] > 0
    assert loop["floor_cpu_percent"] > 0  # the floor's receiver answered the SITL's states
    assert r["campaign"]["measured"] and set(r["campaign"]["per_minute"]) == {"1", "2"}
    start = r["startup"]
    assert start["warm_s"] > 0 and start["cold_s"] > 0 and start["warm_runs"] == 1
    ready = r["ready"]  # READY=1 came from the real service, after the imports it times
    assert ready["measured"] and ready["warm_runs"] == 1
    assert ready["warm_s"] > 0 and ready["cold_s"] > 0
    for part in ("### 1.", "### 2.", "### 3.", "### 4.", "### 5.", "### 7."):
        assert part in res.out
    text = doc.read_text()
    assert "usv-companion bench" in text and "## Machine" in text and "### 1." in text


def test_report_marks_missed_targets_and_missing_rows() -> None:
    figures = {
        "compute_ms_per_sim_s": 1.0,
        "step_us": {"mean": 20.0, "p99": 40.0},
        "max_tracking_error_m": 8.0,
        "final_tracking_error_m": 0.1,
        "min_distance_m": 5.0,
        "saturation_fraction": {"tau_x": 0.0, "tau_psi": 0.1},
        "finite": True,
        "sim_s": 50.0,
        "rate_hz": 50.0,
    }
    case = {
        "controllers": {"rCBF (paper law)": figures, "rCBF (robust)": figures, "MPC-CBF": None},
        "ratio_mpc_over_rcbf": None,
    }
    step = {"1": {"mean": 20.0, "p99": 30.0}, "10": None, "100": {"mean": 50.0, "p99": 90.0}}
    r = {
        "cases": {"case_a": case, "case_b": case},
        "step_vs_targets": {
            "rCBF (paper law)": step, "MPC-CBF": None,
            "rCBF (robust)": {"3": {"mean": 90.0, "p99": 120.0}},
            PYTHON_CHECK: {"3": {"mean": 250.0, "p99": 400.0}},
        },
        "offline_speed": {
            "sim_s": 50.0,
            "physics_hz": 1000.0,
            "control_hz": 50.0,
            "wall_s": 1.0,
            "realtime_factor": 50.0,
        },
        "service_loop": {
            "measured": False,
            "note": "not measured (the service did not engage within 20 s)",
        },
        "campaign": {"measured": True, "scenarios": 4, "per_minute": {"1": 300.0, "2": 550.0}},
        "startup": {"compiled": True, "cold_s": 6.9, "warm_s": 3.4, "warm_runs": 3},
        "ready": {"measured": True, "compiled": True, "cold_s": 8.0, "warm_s": 2.5,
                  "warm_runs": 3},
    }
    text = benchmarks.report(r)
    assert ("the same, 3 targets, check compiled: 120.0 µs p99 (target ≤ 300: met); "
            "as Python: 400.0 µs p99") in text  # fmt: skip
    assert "cold cache 8.00 s, warm cache 2.50 s (median of 3; target ≤ 3 s: met)" in text
    assert "cold cache 6.90 s, warm cache 3.40 s (median of 3; target ≤ 3 s: **missed**)" in text
    assert "| A | MPC-CBF | n/a |" in text
    assert "1 target: 20.0 µs mean (target ≤ 10: **missed**)" in text
    assert "100 targets: 50.0 µs mean (target ≤ 100: met)" in text
    assert "50× real time** (target ≥ 100×: **missed**)" in text
    assert "second = n/a× (target ≥ 100×: n/a)" in text
    assert "not measured (the service did not engage within 20 s)" in text
    assert "first 4 scenarios: 1 worker(s): 300, 2 worker(s): 550 scenarios/min" in text


def test_setpoint_timer_times_setpoints_from_state_and_call_while_recording() -> None:
    from usv_companion.benchmarks.service_loop import SETPOINT_ID, STATE_IDS, SetpointTimer
    from usv_companion.mavlink.events import Sample

    now = iter([100, 150, 300, 400, 420, 460, 500])
    timer = SetpointTimer(clock=lambda: next(now))
    state, other = next(iter(STATE_IDS)), 0  # 0: HEARTBEAT, not a state message
    timer.sent(SETPOINT_ID)  # no state yet, not recording: ignored, no clock read
    timer.recording = True
    timer.received(state)  # 100: the state arrives, the session steps on it
    timer.received(other)  # ignored
    timer.sent(SETPOINT_ID)  # 150
    timer.observe(Sample({"step_ns": 30.0}))
    timer.sent(other)  # not a setpoint: ignored
    timer.received(state)  # 300: a state the spacing holds back
    timer.tick()  # 400: the timer's step on it
    timer.sent(SETPOINT_ID)  # 420
    timer.observe(Sample({"step_ns": 10.0}))
    timer.tick()  # 460: the watchdog's step, no new state
    timer.sent(SETPOINT_ID)  # no state to time from: not timed, no clock read
    timer.observe(Sample({"step_ns": 99.0}))  # its sample: a step, not a timed one
    timer.recording = False
    timer.tick()  # 500
    timer.sent(SETPOINT_ID)  # not recording: ignored
    assert timer.latency_ns == [50, 120]
    assert timer.processing_ns == [50, 20]
    assert timer.controller_ns == [30, 10]
    assert timer.every_step_ns == [30, 10, 99]


def test_profile_parts_split_the_event_loops_cpu_without_counting_twice() -> None:
    from types import SimpleNamespace

    from usv_companion.benchmarks.service_loop import IDLE_FUNCTION, profile_parts

    def entry(tt: float, ct: float) -> tuple[int, int, float, float, dict]:
        return (1, 1, tt, ct, {})

    root = "/x/usv_companion/"
    stats = SimpleNamespace(stats={
        ("~", 0, IDLE_FUNCTION): entry(9.0, 9.0),  # the wait: not CPU
        (root + "control/controller.py", 174, "step"): entry(0.1, 0.3),
        (root + "control/backup.py", 258, "best"): entry(0.05, 0.1),
        (root + "mavlink/wire.py", 101, "decode"): entry(0.05, 0.2),
        (root + "mavlink/session.py", 251, "receive"): entry(0.1, 0.1),
        (root + "mavlink/session.py", 506, "timer"): entry(0.0, 0.5),  # holds the controller
        (root + "mavlink/transport.py", 82, "hold"): entry(0.02, 0.04),
        (root + "mavlink/transport.py", 92, "flush"): entry(0.03, 0.06),
        ("/lib/asyncio/base_events.py", 1845, "_run_once"): entry(0.65, 10.0),
    })  # fmt: skip
    p = profile_parts(stats)  # type: ignore[arg-type]
    assert p["cpu_s"] == 1.0  # every tottime but the wait's
    parts = {q["part"].split(" (")[0].split(",")[0]: q["s"] for q in p["parts"]}
    assert parts["the controller's step"] == 0.3
    assert parts["the session's `timer`"] == 0.2  # 0.5 less the controller's 0.3
    assert parts["sending: pack"] == 0.04 and parts["sending: sendto"] == 0.06
    # the rest: 1.0 - 0.3 - 0.2 - 0.1 - 0.2 - 0.04 - 0.06 (the backup is within the controller)
    assert parts["the event loop"] == pytest.approx(0.1)
    shares = [q["share"] for q in p["parts"] if "of which" not in q["part"]]
    assert sum(shares) == pytest.approx(1.0)


def test_pooled_runs_take_percentiles_over_every_sample_and_cpu_over_all_their_time() -> None:
    from usv_companion.benchmarks.service_loop import pooled

    def run(latency: list[float], controller: list[float], seconds: float, cpu_s: float) -> dict:
        without = [a - b for a, b in zip(latency, controller, strict=False)]
        samples = {"latency": latency, "processing": latency, "controller": controller,
                   "without_controller": without, "every_step": controller}  # fmt: skip
        return {
            "measured": True, "event_loop": "asyncio", "wall_s": seconds, "cpu_s": cpu_s,
            "samples_ms": samples, "latency_ms": {"p50": float(np.median(latency))},
            "latency_without_controller_ms": {}, "controller_ms": {},
            "cpu_percent": 100 * cpu_s / seconds, "controller_cpu_percent": 0.0,
        }  # fmt: skip

    a = run([0.4] * 30, [0.1] * 30, 10.0, 0.3)  # 3 % of a core
    b = run([0.6] * 10, [0.3] * 10, 5.0, 0.3)  # 6 %
    assert "floor_cpu_percent" not in pooled([a, b])  # runs without a floor
    a.update(floor_wall_s=10.0, floor_cpu_s=0.1, floor_cpu_percent=1.0)
    failed = dict(b, floor_note="not measured (the floor's receiver got no state)")
    assert pooled([a, failed])["floor_note"] == failed["floor_note"]  # said, not dropped
    assert "floor_cpu_percent" not in pooled([a, failed])
    b.update(floor_wall_s=5.0, floor_cpu_s=0.2, floor_cpu_percent=4.0)
    p = pooled([a, b])
    assert p["floor_cpu_percent"] == 2.0  # 0.3 s of CPU over 15 s
    assert [r["floor_cpu_percent"] for r in p["each_run"]] == [1.0, 4.0]
    assert p["measured"] and p["runs"] == 2 and p["setpoints"] == 40
    assert p["latency_ms"]["p50"] == 0.4  # 30 of the 40 samples, not the mean of two runs' 0.5
    assert p["latency_without_controller_ms"]["p50"] == 0.3
    assert p["cpu_percent"] == 4.0  # 0.6 s of CPU over 15 s
    assert p["controller_cpu_percent"] == round(100 * (30 * 0.1 + 10 * 0.3) / 1e3 / 15, 2)
    assert [r["latency_ms"]["p50"] for r in p["each_run"]] == [0.4, 0.6]
    broken = {"measured": False, "note": "not measured (the service did not engage)"}
    assert pooled([a, broken]) == {"measured": False, "note": broken["note"]}


async def test_the_floor_answers_each_complete_state_and_a_late_one_as_the_watchdog() -> None:
    """The floor's receiver makes the service's wake-ups and sends: one answer per complete
    state (both messages, in either order, whatever else the burst holds), and one more
    when none came for WATCHDOG_PERIODS periods. The order of the loop's timers makes the
    count exact, however late the loop runs."""
    from pymavlink.dialects.v20 import ardupilotmega as mav

    from usv_companion.benchmarks.floor import FloorReceiver
    from usv_companion.mavlink.step_clock import WATCHDOG_PERIODS
    from usv_companion.mavlink.wire import Wire

    sent: list[tuple[bytes, object]] = []

    class Socket:
        def sendto(self, buf: bytes, addr: object) -> None:
            sent.append((buf, addr))

        def close(self) -> None:
            pass

    wire = Wire(1, 1)
    att = wire.encode(mav.MAVLink_attitude_message(0, 0, 0, 0, 0, 0, 0))
    pos = wire.encode(mav.MAVLink_global_position_int_message(0, 0, 0, 0, 0, 0, 0, 0, 0))
    beat = wire.encode(mav.MAVLink_heartbeat_message(10, 3, 0, 0, 0, 3))
    period = 0.02
    floor = FloorReceiver(b"answer", period)
    floor.connection_made(Socket())
    addr = ("127.0.0.1", 9)
    for data in (att, beat, b""):
        floor.datagram_received(data, addr)
    assert sent == []  # half a state, a heartbeat, an empty datagram: no answer
    floor.datagram_received(pos, addr)
    assert sent == [(b"answer", addr)]
    floor.datagram_received(pos, addr)
    assert len(sent) == 1  # a position alone again
    await asyncio.sleep(1.5 * WATCHDOG_PERIODS * period)  # the watchdog's answer comes first
    assert len(sent) == 2
    floor.datagram_received(att, addr)  # the position came before the watchdog's answer
    assert len(sent) == 2
    floor.datagram_received(pos, addr)
    assert len(sent) == 3 and floor.datagrams == 7 and floor.answers == 3
    floor.close()
    assert floor.timer is None


def test_the_loops_report_shows_the_floor_and_the_service_above_it() -> None:
    from usv_companion.benchmarks.report import _service_lines

    fig = {"p50": 0.4, "p99": 0.9}
    run = {"latency_ms": fig, "cpu_percent": 4.0, "controller_cpu_percent": 1.0}
    loop = {
        "measured": True, "seconds": 30.0, "setpoints": 1200, "steps": 1500, "rate_hz": 50.0,
        "latency_ms": fig, "latency_without_controller_ms": fig, "controller_ms": fig,
        "processing_ms": fig, "cpu_percent": 4.0, "controller_cpu_percent": 1.0,
        "each_run": [run, run],
    }  # fmt: skip
    text = "\n".join(_service_lines(loop))
    assert "service CPU without the controller | 3.00 | | ≤ 3: met |" in text
    assert "floor" not in text  # not asked for: no row
    loop["floor_note"] = "not measured (UDP port 9 is still taken after the service stopped)"
    assert "| the machine's floor | not measured (UDP port 9 is still taken" in "\n".join(
        _service_lines(loop)
    )
    del loop["floor_note"]
    loop["floor_cpu_percent"] = 1.25
    loop["each_run"] = [dict(run, floor_cpu_percent=1.0), dict(run, floor_cpu_percent=1.5)]
    text = "\n".join(_service_lines(loop))
    assert "nothing else (`benchmarks/floor.py`) | 1.25 | | |" in text
    assert "| service CPU without the controller, above that floor | 1.75 | | |" in text
    assert "without the controller 3.00, 3.00 %, the machine's floor 1.00, 1.50 %." in text
