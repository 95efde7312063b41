"""The report of a run: the Markdown tables with every target marked met or missed, and
the benchmarks document (docs/BENCHMARKS.md) around them.

The prose of the document is fixed here; only the figures and the machine come from the
run.
"""

from __future__ import annotations

from typing import Any

from usv_companion.benchmarks.missions import CONTROLLERS
from usv_companion.benchmarks.steps import PYTHON_CHECK

#: The targets the report marks (figures, not tests).
TARGETS = {
    "compute_ratio_min": 100.0,
    "step_1_target_mean_us": 10.0,
    "step_100_targets_mean_us": 100.0,
    "robust_step_3_targets_p99_us": 2000.0,
    "robust_step_20_targets_p99_us": 10000.0,
    "compiled_step_3_targets_p99_us": 300.0,
    "offline_realtime_factor_min": 100.0,
    "loop_latency_p99_ms": 2.0,
    "loop_latency_p50_ms": 0.5,
    "service_cpu_percent_max": 3.0,
    "service_cpu_with_controller_percent_max": 4.5,
    "campaign_2_workers_per_min": 300.0,
    "warm_start_s": 3.0,
}


def _fmt(v: Any, digits: int = 2) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    return str(v)


def _verdict(ok: bool | None) -> str:
    return "n/a" if ok is None else ("met" if ok else "**missed**")


def report(r: dict[str, Any]) -> str:
    """The markdown tables of a `run()` result, with the targets marked."""
    sim_s = {f["sim_s"] for c in r["cases"].values() for f in c["controllers"].values() if f}
    span = "/".join(f"{s:g}" for s in sorted(sim_s))
    lines = [f"### 1. Paper cases A and B (50 Hz control, 1 kHz physics, {span} s)", ""]
    lines += [
        "| case | controller | compute ms / sim s | step mean µs | step p99 µs "
        "| max / final track. err. m | min distance m | sat. tau_x / tau_psi |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for case, c in r["cases"].items():
        for label, _ in CONTROLLERS:
            f = c["controllers"].get(label)  # a row a saved report lacks: n/a
            if f is None:
                lines.append(f"| {case[-1].upper()} | {label} | n/a | | | | | |")
                continue
            sat = f["saturation_fraction"]
            lines.append(
                f"| {case[-1].upper()} | {label} | {_fmt(f['compute_ms_per_sim_s'], 3)} "
                f"| {_fmt(f['step_us']['mean'], 1)} | {_fmt(f['step_us']['p99'], 1)} "
                f"| {_fmt(f['max_tracking_error_m'])} / {_fmt(f['final_tracking_error_m'])} "
                f"| {_fmt(f['min_distance_m'], 3)} | {_fmt(sat['tau_x'], 3)} / "
                f"{_fmt(sat['tau_psi'], 3)} |"
            )
    ratio_lines = []
    for case, c in r["cases"].items():
        ratio = c["ratio_mpc_over_rcbf"]
        ok = None if ratio is None else ratio >= TARGETS["compute_ratio_min"]
        ratio_lines.append(
            f"- Case {case[-1].upper()}: MPC-CBF / rCBF (paper law) compute per simulated "
            f"second = {_fmt(ratio, 1)}× (target ≥ {TARGETS['compute_ratio_min']:g}×: "
            f"{_verdict(ok)}); per control update (one solve every Ts against one step every "
            f"control period) = {_fmt(c.get('ratio_per_update'), 1)}×"
        )
    lines += ["", *ratio_lines, ""]
    lines += ["### 2. One controller step vs number of targets (µs, mean / p99)", ""]
    counts = ["1", "3", "10", "20", "100"]
    lines += ["| controller | " + " | ".join(f"{c} target(s)" for c in counts) + " |"]
    lines += ["|---|" + "---|" * len(counts)]
    for label, row in r["step_vs_targets"].items():
        cells = [
            "n/a" if row is None or row.get(c) is None else
            f"{row[c]['mean']:.1f} / {row[c]['p99']:.1f}"
            for c in counts
        ]  # fmt: skip
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    paper = r["step_vs_targets"].get("rCBF (paper law)") or {}
    one, hundred = paper.get("1"), paper.get("100")
    lines += [
        "",
        "MPC-CBF: the step that solves (every Ts = 0.2 s); it holds the input in between.",
        "",
        f"- rCBF (paper law), 1 target: {_fmt(one and one['mean'], 1)} µs mean "
        f"(target ≤ {TARGETS['step_1_target_mean_us']:g}: "
        f"{_verdict(None if one is None else one['mean'] <= TARGETS['step_1_target_mean_us'])})",
        f"- rCBF (paper law), 100 targets: {_fmt(hundred and hundred['mean'], 1)} µs mean "
        f"(target ≤ {TARGETS['step_100_targets_mean_us']:g}: "
        f"{_verdict(None if hundred is None else hundred['mean'] <= TARGETS['step_100_targets_mean_us'])})",  # noqa: E501
    ]
    robust = r["step_vs_targets"].get("rCBF (robust)") or {}
    for n in ("3", "20"):
        cell, limit = robust.get(n), TARGETS[f"robust_step_{n}_targets_p99_us"]
        lines.append(
            f"- rCBF (robust, with the backup layer), {n} targets: "
            f"{_fmt(cell and cell['p99'], 1)} µs p99 (target ≤ {limit:g}: "
            f"{_verdict(None if cell is None else cell['p99'] <= limit)})"
        )
    python = r["step_vs_targets"].get(PYTHON_CHECK)
    if python is not None:  # numba installed: the robust row is the compiled path
        cell, limit = robust.get("3"), TARGETS["compiled_step_3_targets_p99_us"]
        slow = python.get("3")
        lines.append(
            f"- the same, 3 targets, check compiled: {_fmt(cell and cell['p99'], 1)} µs p99 "
            f"(target ≤ {limit:g}: {_verdict(None if cell is None else cell['p99'] <= limit)}); "
            f"as Python: {_fmt(slow and slow['p99'], 1)} µs p99"
        )
    lines.append("")
    o = r["offline_speed"]
    ok = o["realtime_factor"] >= TARGETS["offline_realtime_factor_min"]
    lines += [
        "### 3. Offline simulation speed",
        "",
        f"Case A, rCBF (paper law), {o['control_hz']:g} Hz control, {o['physics_hz']:g} Hz RK4: "
        f"{o['sim_s']:g} s simulated in {o['wall_s']:.3f} s wall = **{o['realtime_factor']:g}× "
        f"real time** (target ≥ {TARGETS['offline_realtime_factor_min']:g}×: {_verdict(ok)})",
        "",
        "### 4. Service loop over loopback (SITL at 50 Hz)",
        "",
        *_service_lines(r["service_loop"]),
        "",
        *_profile_lines(r.get("service_profile")),
        "### 5. Campaign throughput",
        "",
        *_campaign_lines(r["campaign"]),
        "",
    ]
    if "pi" in r:
        lines += ["### 6. On a Raspberry Pi 4 core (emulated)", "", *_pi_lines(r["pi"]), ""]
    if "startup" in r:
        lines += ["### 7. Start-up (a new process: imports, the check compiled or loaded)", "",
                  *_startup_lines(r["startup"]), *_ready_lines(r.get("ready")), ""]  # fmt: skip
    return "\n".join(lines)


def _cold_warm(s: dict[str, Any]) -> str:
    """A start's figures against the warm-start target."""
    limit = TARGETS["warm_start_s"]
    return (
        f"cold cache {_fmt(s['cold_s'])} s, warm cache {_fmt(s['warm_s'])} s (median of "
        f"{s['warm_runs']}; target ≤ {limit:g} s: {_verdict(s['warm_s'] <= limit)})"
    )


def _startup_lines(s: dict[str, Any]) -> list[str]:
    how = "compiled (numba)" if s["compiled"] else "Python (numba not installed)"
    return [
        f"- the check {how}: {_cold_warm(s)}. READY also waits for the autopilot's first "
        "heartbeat.",
    ]


def _ready_lines(s: dict[str, Any] | None) -> list[str]:
    if s is None:
        return []
    if not s["measured"]:
        return [f"- time to READY: {s['note']}"]
    return [
        f"- time to READY (`usv-companion run` under a `$NOTIFY_SOCKET`, the SITL already "
        f"running: imports, the check, the autopilot's heartbeat, the preflight's reads): "
        f"{_cold_warm(s)}",
    ]


def _pi_lines(pi: dict[str, Any]) -> list[str]:
    if not pi["measured"]:
        return [pi["note"]]
    lines = [
        f"The companion in a CPU cgroup of {pi['core_fraction']:g} of one core (quota enforced "
        f"every {pi['period_us'] / 1000:g} ms), the SITL outside it "
        "(`usv_companion/benchmarks/pi.py` says why that fraction). One step, µs mean / p99:",
        "",
        "| controller | " + " | ".join(f"{n} target(s)" for n in (1, 3, 10, 20)) + " |",
        "|---|---|---|---|---|",
    ]
    for label, row in pi["step_vs_targets"].items():
        cells = [
            "n/a" if row is None or row.get(str(n)) is None
            else f"{row[str(n)]['mean']:.1f} / {row[str(n)]['p99']:.1f}"
            for n in (1, 3, 10, 20)
        ]  # fmt: skip
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    loop = pi["service_loop"]
    lines += ["", "Service loop:", "", *_service_lines(loop), ""]
    if loop["measured"]:
        k = 1.0 / pi["core_fraction"]
        lines.append(
            "A quota limits throughput, not speed: a burst shorter than the 1 ms quota runs at "
            "this machine's speed, so the loop's latencies above are this machine's under a "
            "Pi's CPU budget, and a step's p99 above includes the waits for the next quota. "
            f"Scaled by 1 / {pi['core_fraction']:g}: control tick -> setpoint p99 "
            f"{loop['processing_ms']['p99'] * k:.2f} ms, service CPU "
            f"{loop['cpu_percent'] * k:.0f} % of a Pi 4 core."
        )
    return lines


def _campaign_lines(c: dict[str, Any]) -> list[str]:
    if not c["measured"]:
        return [c["note"]]
    cells = ", ".join(f"{w} worker(s): {v:g}" for w, v in c["per_minute"].items())
    two, limit = c["per_minute"].get("2"), TARGETS["campaign_2_workers_per_min"]
    lines = [
        f"`config/campaign.yaml`, first {c['scenarios']} scenarios: {cells} scenarios/min "
        f"(2 workers: target ≥ {limit:g}: {_verdict(None if two is None else two >= limit)})."
    ]
    if not c.get("compiled"):
        return [*lines, "", "The backup check ran as Python: numba (the `fast` extra) is absent."]
    python = c.get("python_per_minute")
    ratio = f" (compiled / Python: {two / python:.2f}×)" if python and two else ""
    return [
        *lines,
        "",
        f"The backup check compiled by numba (the `fast` extra; a fresh process compiles it "
        f"in {_fmt(c.get('compile_s'), 1)} s, once). The same scenarios with it run as Python "
        f"(`USV_COMPANION_JIT=0`, the campaign command, 2 workers): "
        f"{_fmt(python, 1)} scenarios/min{ratio}.",
    ]


def _service_lines(s: dict[str, Any]) -> list[str]:
    if not s["measured"]:
        return [s["note"]]
    lat, cpu = s["latency_ms"], s["cpu_percent"]
    bare, ctrl = s["latency_without_controller_ms"], s["controller_ms"]
    service_cpu = cpu - s["controller_cpu_percent"]

    def target(fig: dict[str, Any]) -> str:
        p50, p99 = TARGETS["loop_latency_p50_ms"], TARGETS["loop_latency_p99_ms"]
        ok = fig["p50"] <= p50 and fig["p99"] <= p99
        return f"p50 ≤ {p50:g}, p99 ≤ {p99:g}: {_verdict(ok)}"

    def verdict_cpu(v: float, limit: str = "service_cpu_percent_max") -> str:
        return f"≤ {TARGETS[limit]:g}: " + _verdict(v <= TARGETS[limit])

    runs = s.get("each_run", [])
    pooled = (
        [
            f"Pooled over {len(runs)} runs, each the service in a new process (as "
            "`usv-companion run` is) against a new SITL; each run's state → setpoint p50 "
            + ", ".join(f"{r['latency_ms']['p50']:.3f}" for r in runs)
            + " ms, service CPU without the controller "
            + ", ".join(f"{r['cpu_percent'] - r['controller_cpu_percent']:.2f}" for r in runs)
            + " %"
            + (
                ", the machine's floor "
                + ", ".join(f"{r['floor_cpu_percent']:.2f}" for r in runs)
                + " %."
                if all("floor_cpu_percent" in r for r in runs)
                else "."
            ),
            "",
        ]
        if runs
        else []
    )
    return [
        f"Case B, rCBF (robust), {s.get('steps', s['setpoints'])} steps in {s['seconds']:g} s "
        f"({s['rate_hz']:g} Hz: the step follows the SITL's state stream, Rover's 25 ms on "
        f"its 20 ms loop, and the watchdog's steps fill its 40 ms gaps), engaged, writing "
        "its run folder as `usv-companion run` does (mavlink.tlog, inputs.csv, "
        f"controller.csv), on {s.get('event_loop', 'asyncio')}'s event loop; the "
        f"{s['setpoints']} on a new state are timed from it.",
        "",
        *pooled,
        "| figure | p50 | p99 | target |",
        "|---|---|---|---|",
        f"| state arrival → setpoint sent, ms | {lat['p50']:.3f} | {lat['p99']:.3f} "
        f"| {target(lat)} |",
        f"| the same without the controller's step, ms | {bare['p50']:.3f} "
        f"| {bare['p99']:.3f} | {target(bare)} |",
        f"| the controller's step (`controller.step`), ms | {ctrl['p50']:.3f} "
        f"| {ctrl['p99']:.3f} | |",
        f"| session call → setpoint sent, ms | {s['processing_ms']['p50']:.3f} "
        f"| {s['processing_ms']['p99']:.3f} | |",
        f"| CPU, % of one core | {cpu:.2f} | | "
        f"{verdict_cpu(cpu, 'service_cpu_with_controller_percent_max')} |",
        f"| of which the controller's step | {s['controller_cpu_percent']:.2f} | | |",
        f"| service CPU without the controller | {service_cpu:.2f} | | "
        f"{verdict_cpu(service_cpu)} |",
        *_floor_rows(s, service_cpu),
    ]


def _floor_rows(s: dict[str, Any], service_cpu: float) -> list[str]:
    """The machine's floor (`benchmarks.floor`), and the service above it, where measured;
    why not, where it failed."""
    floor = s.get("floor_cpu_percent")
    if floor is None:
        note = s.get("floor_note")
        return [] if note is None else [f"| the machine's floor | {note} | | |"]
    return [
        f"| the machine's floor: the same datagrams taken and answered, nothing else "
        f"(`benchmarks/floor.py`) | {floor:.2f} | | |",
        f"| service CPU without the controller, above that floor | {service_cpu - floor:.2f} "
        "| | |",
    ]


def _profile_lines(p: dict[str, Any] | None) -> list[str]:
    if p is None:
        return []
    if not p["measured"]:
        return [f"Profile: {p['note']}", ""]
    lines = [
        f"Where the CPU goes: cProfile of a second run, {p['seconds']:g} s engaged; of "
        f"{p['cpu_s']:g} s of CPU on the event loop (all but its wait in epoll; cProfile "
        "slows Python calls, so read the shares):",
        "",
        "| part | s | share |",
        "|---|---|---|",
    ]
    lines += [f"| {q['part']} | {q['s']:.3f} | {100 * (q['share'] or 0):.0f} % |"
              for q in p["parts"]]  # fmt: skip
    return [*lines, ""]


def machine_lines(info: dict[str, Any]) -> str:
    """The machine block of the report."""
    return "\n".join(f"- {k}: {v}" for k, v in info.items())


def document(r: dict[str, Any], table: str) -> str:
    """docs/BENCHMARKS.md: how to regenerate, the machine, the tables."""
    return f"""# Benchmarks

Every figure below comes from one run of one command, on the machine listed:

```sh
pip install -e ".[dev,mpc]"
usv-companion bench --json runs/bench.json --doc docs/BENCHMARKS.md
```

It takes about {max(1, round(r["bench_wall_s"] / 60))} minute(s) on the machine below
(the run-time target is under 10 minutes on 2 cores). Without the `mpc` extra the MPC-CBF rows
read n/a. Controller compute is the sum of the wall time of `controller.step` calls in the
offline simulator, divided by the simulated time; the min distance is checked at every
1 kHz physics step. The targets are marked met or missed; they are figures, not tests.

## Machine

{machine_lines(r["machine"])}

## Results

{table}
## Why the missed targets are missed

- Compute ratio: the baseline is a good MPC-CBF, not the paper's MATLAB `nlmpc`
  (163 s for 30 s, about 5 s per simulated second): CasADi builds the NLP once with exact
  derivatives and IPOPT, warm-started, solves it in about 3 ms. It solves at 5 Hz while
  the rCBF controller steps at 50 Hz, so per simulated second the gap is ten times smaller
  than per control update (one solve against one step): the figures of section 1.
- Loop latency and CPU (section 4): the step runs when the state arrives, so state arrival
  → setpoint is the step's own time, and the service's CPU is its work on the messages and
  the step. Where the targets are missed, the profile under section 4 says why: about a
  quarter is the controller's step (shown apart, the controller's to make cheaper), and the
  rest is Python spread thin: the event loop's wake-ups (a datagram wakes it unless the
  next is already waiting: the SITL sends ATTITUDE and GLOBAL_POSITION_INT at 40 Hz,
  Rover's cap of 0.8 × its 50 Hz loop, in datagrams of their own but back to back, as
  ArduPilot's buckets send one interval's messages; since session 14 the built-in SITL
  does too, and the service wakes about 56 times a second for 106 datagrams, where it
  woke 100 times when the SITL sent each message on its own clock: CPU 5.5 -> 4.2 %,
  state -> setpoint p50 0.67 -> 0.58 ms), the decode of those two messages
  (framed from the header and unpacked with the layout of pymavlink's own message classes,
  `mavlink/fast_decode.py`), the session's housekeeping each step, and the pack and send of
  the setpoint. No one part holds the missing share. Timed part by part inside the loop
  (issue 26, session 12, p50 per call): the setpoint's `sendto` about 250 µs, most of it
  the kernel running the SITL it wakes on the service's own core before `sendto` returns
  (one run with the SITL pinned to the other core: the send 283 -> 65 µs, state ->
  setpoint 0.904 -> 0.605 ms; on the boat the autopilot is another computer); the
  controller's step about 260 µs, against 60-80 µs for the same step in a hot loop (section
  2), so most of it is each wake-up's cold caches; a datagram's decode 60 µs, the
  freshness check before the step 19 µs, the work after it 41 µs, the encode 35 µs. The
  setpoint now goes out before its CSV row and its tlog record are made (the same
  content). Session 15 (the same timing, in the loop) found the backup check's Python to
  cost more cold than its kernel: 160 µs p50 a step, of which building the circles' array
  with numpy 52 µs, hashing every field of the settings for two caches 26 µs, and numba
  unboxing the kernel's 161 shared numbers from nested tuples some 20 µs. Now the rows are
  written in place into arrays kept for reuse, the last call's settings are recognised by
  identity, and the shared numbers are one flat array (`backup_flight.Constants`): the
  check 160 -> 80 µs, the controller's step 0.33 -> 0.24 ms p50 in the loop, the same
  decisions to the bit. The loop's figures are now three runs, each the service in a new
  process, pooled: one run's p50 moves by a tenth from run to run here. They sit at their
  targets, not below them: of six pooled runs of the same code in session 15, one met p50
  and CPU (0.492 ms and 2.91 %), five missed them (0.512-0.548 ms, 3.08-3.33 %), and four
  had a p99 over 2 ms (waits of the whole process, 2-54 ms, not work). Session 16 put the
  built-in SITL's sends on Rover's 50 Hz loop, as the firmware sends them (measured on its
  SERIAL1: one message a datagram, ATTITUDE 20 or 40 ms apart, and the 10 Hz HEARTBEAT and
  the 5 Hz EKF_STATUS_REPORT and GPS_RAW_INT in the state's burst, where the port had sent
  each bucket at its own millisecond: the service had woken 15 more times a second for
  them). The 40 ms gap that loop leaves every 100 ms is a late state for a 50 Hz mission:
  the watchdog steps 30 ms into it, and the state after it now steps on arrival (counted
  from the watchdog's step, the spacing had held it 8 ms and the steps drifted onto the
  timer, 10 ms from state to setpoint). So the loop now runs at its mission's 50 Hz, 1500
  steps in 30 s, where before it ran at the stream's 40 Hz: the service CPU is that of 50
  steps a second, the latency that of the 40 on a new state. It wakes about 63 times a
  second: 40 state bursts, 10 watchdog steps, and 8 timer callbacks that came early
  (uvloop's clock counts milliseconds) and are set again. The setpoint's `sendto` is about
  80 µs of its latency: a first `sendto` after 20 ms asleep takes 80 µs on this machine,
  a second one right after it 7 µs (a plain socket, no receiver woken), the kernel's send
  path gone cold. Session 17: the built-in SITL waited on its sockets (`select`), so each
  datagram the service sent woke the SITL's process and the service's `sendto` paid for
  it; the firmware sleeps on its clock and polls its serial ports (strace: only
  `clock_nanosleep` and zero-timeout `pselect6`), and the port now does too: `sendto` 64-70
  -> 44 µs a send on average. Once a timer callback has come early, the timer is set 2 ms
  after each due time: timer callbacks 15-16.6 -> 10.5 a second. What is left is this
  machine's floor and each wake-up's cold caches: a receiver that only takes the same
  bursts (40 a second, 90 datagrams), answers each with one datagram and runs the same
  timer costs 0.9-1.0 % of a core on uvloop here; and what runs first after a wake-up pays
  for the caches (a burst's first decode 107 µs p50, the next one 23 µs; the controller's
  step 232 µs on a first call, 89 µs called again at once on a copy), so fewer instructions
  gain little. Session 18: the messages of consecutive sends go out in one write, so a
  step's telemetry (six NAMED_VALUE_FLOAT, 4 Hz) and the heartbeat leave as one datagram,
  the setpoint still alone and at once: 74 -> 55 datagrams a second (without any telemetry
  the service's CPU was 0.23 % of a core lower, medians of 8 interleaved runs; the batching
  takes off less than the noise shows). The loop's figures move with the machine more than
  with such changes: the same code gave 3.17 % without the controller at 08:05 and 3.88 %
  at 08:30 (medians of 8 and 5 runs), so each run now measures the machine's floor right
  after the service, on the same SITL and port (`benchmarks/floor.py`: a receiver that
  only answers each complete state, and a late one as the watchdog does, with the
  service's setpoint): read the service above it as well as against the target. A wake-up
  itself costs what runs first after it about 50 µs here: a compiled loop of 12 µs took
  58-60 µs as the first thing after a 20 ms sleep, 37 µs after 20 ms of spinning instead,
  12 µs run again at once; this machine's idle driver (cpuidle haltpoll with
  guest_halt_poll_ns=0) hands an idle virtual CPU to the host at once. Session 19: the
  loop writes its run folder, as the service on the boat always does; before, it wrote
  none, and the logs cost about a point of a core (4.0 -> 5.2 %, medians of 4
  interleaved runs). controller.csv's rows are now made 25 at a time after the step's
  setpoint (78 -> 38 µs a row in the loop) and a sent message is logged after its write.
  Timed inside the loop, the step's path outside the controller is about 20 parts of
  3-35 µs each (the target feed's prediction 33 µs, the setpoint's message 28 µs, the
  state 12 µs), each paying for cold caches: the setpoint's pymavlink constructor takes
  1.9 µs called again at once and 28 µs in the loop, so there is no one part to cut.
  The event loop is uvloop's where the `uvloop` extra is installed
  (`service/event_loop.py`; the bench says which ran): a wake-up by a datagram costs the
  service about half the CPU on it, the latency no less (an earlier measurement,
  alternated in one process, had found no gain; each in a process of its own, uvloop's
  took about a fifth of the service's CPU off). What would help: a compiled
  MAVLink codec, which the core's three dependencies exclude; one state message instead of
  two (the autopilot's link batching them into one datagram, or a single message carrying
  position and attitude); or a controller step compiled whole, not only its backup check.
  On a Raspberry Pi, section 6 shows the same loop under a quarter of a core.
- The machine is shared (see the load average): p99 figures and the 2-worker campaign
  suffer most from other work on the two cores; a p99 of a few ms is a scheduling delay of
  the process, not work. The loop is the other way round: on this virtual machine it is
  slower when the machine is idle than when the other core is busy (the same run, minutes
  apart, gave p50 0.49 ms and 3.5 % of a core for the service with the other core busy,
  0.89 ms and 3.9 % idle): an idle virtual CPU is given back to the host, and each wake-up
  (of the service by a datagram, of the SITL by the setpoint) then costs a return to the
  guest and cold caches. Read the load average above: at a load of 2 or more the loop's
  figures are the better ones. A Raspberry Pi with its `ondemand` CPU governor behaves
  alike, `performance` avoids it.

## What issue 16 changed in the loop

Before it, the loop ran on its own 50 Hz timer, a task per period, every packet decoded
through pymavlink's byte-wise parser; a cProfile then gave the controller 43 % of the
event loop's CPU, receiving 15 %, sending 8 %, asyncio's per-period `wait_for` 5 %, the
rest of the event loop 18 %. Now the step runs when a complete new state has arrived
(`mavlink.session`: the wait for the timer, up to a period, is gone; a timer steps for a
late state); one timer callback (`loop.call_at`) replaces the task per period, and it is
set again from each step on a state, so that while states come on time it does not wake
the event loop at all (it woke once a period to find nothing due, and a wake-up costs more
than that work); a datagram's packets are framed from their headers, those the session
does not use are logged without being decoded, and those it uses are decoded by
pymavlink's `MAVLink.decode` directly, skipping its byte-wise parser (ArduPilot's default
streams, SYS_STATUS, VFR_HUD, GPS_RAW_INT and more, are then not decoded at all).

## Notes

- The MPC-CBF is the re-implementation of Sec. VI in `usv_companion/control/mpc.py`
  (CasADi + IPOPT, warm-started, RK4 prediction, N = 10, Ts = 0.2 s). The paper's Case B
  max tracking error is 7.62 m and its MATLAB run took 163 s for 30 s simulated.
- Per-step times of the MPC-CBF mix solving steps (every 10th at 50 Hz) with holding
  steps; the compute per simulated second is the fair comparison.
- `bench/profile_sim.py` profiles the offline simulation (cProfile, top functions).
"""
