"""The benchmark of issue 6: every figure measured in one run, on one machine.

1. Cases A and B (Sec. V.A) for the rCBF controller (the paper's law and the robust mode)
   and the MPC-CBF baseline of Sec. VI: controller compute per simulated second, per-step
   mean / p99, max and final tracking error, min distance on the 1 kHz ground truth,
   saturation fractions, and the compute ratio MPC / rCBF.
2. One controller step against the number of targets (1, 10, 100).
3. Offline simulation speed: simulated seconds per wall second, Case A, 1 kHz physics.
4. The service loop over loopback against the SITL, when the service exists.
5. Campaign throughput, when the campaign exists.

`run()` returns the figures as a JSON-ready dict; `report()` renders them as markdown.
Benchmarks print figures; no test asserts a time.
"""

from __future__ import annotations

import asyncio
import contextlib
import copy
import dataclasses
import functools
import math
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from usv_companion import assemble
from usv_companion.control.barrier import TargetState
from usv_companion.control.mpc import MpcSettings
from usv_companion.metrics import step_stats_us, summarise
from usv_companion.mission import Mission, MissionError, parse_mission

#: The mission files of the paper's cases, in the repository.
CONFIG_DIR = Path(__file__).resolve().parent.parent / "config"

#: (label, mission keys overridden) for the controllers compared in part 1.
CONTROLLERS: tuple[tuple[str, dict[str, Any]], ...] = (
    ("rCBF (paper law)", {"safety": {"mode": "paper"}}),
    ("rCBF (robust)", {"safety": {"mode": "robust"}}),
    ("MPC-CBF", {"controller": "mpc_cbf"}),
)

#: The targets of issue 6 (figures, not tests).
TARGETS = {
    "compute_ratio_min": 100.0,
    "step_1_target_mean_us": 10.0,
    "step_100_targets_mean_us": 100.0,
    "offline_realtime_factor_min": 100.0,
    "loop_latency_p99_ms": 1.0,
    "service_cpu_percent_max": 3.0,
}


def mission_variant(path: Path, overrides: dict[str, Any]) -> Mission | None:
    """The mission file with top-level keys overridden; None where the schema rejects them
    (a mode or controller this build does not have)."""
    data = yaml.safe_load(path.read_text(encoding="utf-8"))
    data.update(copy.deepcopy(overrides))
    try:
        return parse_mission(data, str(path))
    except MissionError:
        return None


def has_casadi() -> bool:
    """Whether the `mpc` extra is installed (and imports)."""
    try:
        import casadi  # noqa: F401
    except ImportError:
        return False
    return True


def case_figures(m: Mission) -> dict[str, Any]:
    """Part 1 for one mission and controller."""
    res = assemble.run_offline(m)
    summ = summarise(res, m.name)
    compute_s = float(res.step_ns.sum()) / 1e9
    return {
        "compute_ms_per_sim_s": round(1e3 * compute_s / res.duration_s, 3),
        "step_us": summ["controller_step_us"],
        "max_tracking_error_m": summ["max_tracking_error_m"],
        "final_tracking_error_m": summ["final_tracking_error_m"],
        "min_distance_m": summ["min_distance_m"],
        "saturation_fraction": summ["saturation_fraction"],
        "finite": summ["finite"],
        "sim_s": res.duration_s,
        "rate_hz": res.rate_hz,
    }


def cases(config_dir: Path = CONFIG_DIR, duration_s: float | None = None) -> dict[str, Any]:
    """Part 1: Cases A and B for each controller; a controller this build lacks is None."""
    out: dict[str, Any] = {}
    for case in ("a", "b"):
        rows: dict[str, Any] = {}
        for label, overrides in CONTROLLERS:
            m = mission_variant(config_dir / f"case_{case}.yaml", overrides)
            if m is None or ("controller" in overrides and not has_casadi()):
                rows[label] = None
                continue
            if duration_s is not None:
                m = m.with_sim(dataclasses.replace(m.sim, duration_s=duration_s))
            rows[label] = case_figures(m)
        mpc, paper = rows.get("MPC-CBF"), rows.get("rCBF (paper law)")
        ratio = per_update = None
        if mpc and paper and paper["compute_ms_per_sim_s"] > 0:
            ratio = mpc["compute_ms_per_sim_s"] / paper["compute_ms_per_sim_s"]
            # one MPC update (a solve every Ts) against one rCBF update (a step every 1/rate)
            per_update = ratio * MpcSettings().ts * paper["rate_hz"]
        out[f"case_{case}"] = {
            "controllers": rows,
            "ratio_mpc_over_rcbf": None if ratio is None else round(ratio, 1),
            "ratio_per_update": None if per_update is None else round(per_update, 1),
        }
    return out


def ring_targets(n: int, radius_m: float = 30.0) -> list[TargetState]:
    """n stationary targets on a circle about the origin, r_min 5 m: a fixed, fair layout."""
    angles = [2.0 * math.pi * i / n for i in range(n)]
    return [
        TargetState(radius_m * math.cos(a), radius_m * math.sin(a), 0.0, 0.0, 5.0) for a in angles
    ]


def time_steps(
    controller: Any, targets: list[TargetState], n_steps: int, h: float
) -> dict[str, float]:
    """Mean and p99 (µs) of `n_steps` controller steps along the plan, from its start."""
    traj = controller.trajectory
    controller.reset()
    ns = np.empty(n_steps, dtype=np.int64)
    clock = time.perf_counter_ns
    state_at = _plan_state(traj)
    for i in range(n_steps):
        t = i * h
        s = state_at(t)
        t0 = clock()
        controller.step(t, s, targets, h)
        ns[i] = clock() - t0
    return step_stats_us(ns)


def _plan_state(traj: Any) -> Callable[[float], Any]:
    """The state on the plan at time t, 0.5 m to port of it (so the tracking law works)."""
    from usv_companion.model import VesselState

    def at(t: float) -> VesselState:
        d = traj.sample(t)
        psi = math.atan2(d.vy, d.vx)
        return VesselState(
            d.x - 0.5 * math.sin(psi), d.y + 0.5 * math.cos(psi), psi, math.hypot(d.vx, d.vy),
            0.0, 0.0,
        )  # fmt: skip

    return at


def step_scaling(
    config_dir: Path = CONFIG_DIR, counts: tuple[int, ...] = (1, 10, 100), n_steps: int = 3000
) -> dict[str, Any]:
    """Part 2: one step against the number of targets, Case A's plan at 50 Hz.

    The MPC-CBF row times one solve (the step that solves; it holds between solves) with
    the NLP built beforehand, at 1 and 10 targets.
    """
    out: dict[str, Any] = {}
    for label, overrides in CONTROLLERS:
        m = mission_variant(config_dir / "case_a.yaml", overrides)
        is_mpc = "controller" in overrides
        if m is None or (is_mpc and not has_casadi()):
            out[label] = None
            continue
        c = assemble.controller(m, assemble.plan(m).trajectory)
        row: dict[str, Any] = {}
        for n in counts:
            if is_mpc and n > 10:
                row[str(n)] = None
                continue
            targets = ring_targets(n)
            if is_mpc:
                c.prepare(n)
                row[str(n)] = time_steps(c, targets, max(n_steps // 30, 20), c.settings.ts)
            else:
                row[str(n)] = time_steps(c, targets, n_steps, 1.0 / m.sim.rate_hz)
        out[label] = row
    return out


def offline_speed(config_dir: Path = CONFIG_DIR, repeats: int = 3) -> dict[str, Any]:
    """Part 3: Case A (paper law, 50 Hz control, 1 kHz physics), simulated s per wall s;
    the median of `repeats` runs."""
    m = mission_variant(config_dir / "case_a.yaml", {"safety": {"mode": "paper"}})
    assert m is not None
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        assemble.run_offline(m)
        walls.append(time.perf_counter() - t0)
    wall = statistics.median(walls)
    return {
        "sim_s": m.sim.duration_s,
        "physics_hz": m.sim.physics_hz,
        "control_hz": m.sim.rate_hz,
        "wall_s": round(wall, 4),
        "realtime_factor": round(m.sim.duration_s / wall, 1),
    }


def service_loop(config_dir: Path = CONFIG_DIR, seconds: float = 10.0) -> dict[str, Any]:
    """Part 4: the service (in this process, rCBF robust) against the SITL (a child
    process, wall clock) over loopback UDP at 50 Hz, Case B, once engaged.

    Latency: from the arrival of the newest state message (GLOBAL_POSITION_INT or
    ATTITUDE, timed in the receive callback) to the RC override leaving through the
    transport; processing: from the control tick's start to that send. CPU: this
    process's CPU time over wall time while engaged (the service is all it runs then).
    """
    try:
        from pymavlink.dialects.v20 import ardupilotmega as mav

        from sitl.launch import start_sitl, stop_sitl
        from usv_companion.harness.pilot import Pilot, free_udp_port, until_bound
        from usv_companion.mavlink.events import Send
        from usv_companion.service import Service
    except ImportError:
        return {"measured": False, "note": "not measured (service not yet available)"}
    path = config_dir / "case_b.yaml"
    m = mission_variant(path, {})
    assert m is not None
    p_service, p_pilot = free_udp_port(), free_udp_port()
    outs = [f"udpout:127.0.0.1:{p_service}", f"udpout:127.0.0.1:{p_pilot}"]
    procs: list[Any] = []
    svc = Service(assemble.session(m), f"udpin:127.0.0.1:{p_service}")
    state_ids = {mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mav.MAVLINK_MSG_ID_ATTITUDE}
    override_id = mav.MAVLINK_MSG_ID_RC_CHANNELS_OVERRIDE
    clock = time.perf_counter_ns
    marks = {"state": 0, "tick": 0}
    latency: list[int] = []
    processing: list[int] = []
    on_message, tick, dispatch = svc._on_message, svc.session.tick, svc._dispatch

    def timed_message(msg: Any) -> None:
        if msg.get_msgId() in state_ids:
            marks["state"] = clock()
        on_message(msg)

    def timed_tick(now: float) -> Any:
        marks["tick"] = clock()
        return tick(now)

    def timed_dispatch(events: list[Any]) -> None:
        dispatch(events)
        sent = any(isinstance(e, Send) and e.msg.get_msgId() == override_id for e in events)
        if sent and marks["state"]:
            t = clock()
            latency.append(t - marks["state"])
            processing.append(t - marks["tick"])

    svc._on_message = timed_message  # type: ignore[method-assign]
    svc.session.tick = timed_tick  # type: ignore[method-assign]
    svc._dispatch = timed_dispatch  # type: ignore[method-assign]

    async def engage(pilot: Pilot) -> None:
        """The demo's pilot arms and sets the mode, then leaves: only the service runs."""
        pilot_stop = asyncio.Event()
        flying = asyncio.create_task(pilot.fly(pilot_stop))
        try:
            for _ in range(400):
                if svc.session.phase == "engaged":
                    break
                await asyncio.sleep(0.05)
            else:
                raise RuntimeError("the service did not engage within 20 s")
        finally:
            pilot_stop.set()
            await flying
            pilot.transport.close()

    async def serve() -> tuple[float, float, bool]:
        stop = asyncio.Event()
        task = asyncio.create_task(svc.run(stop))
        pilot = await Pilot.listen(svc.session.mode, p_pilot)
        await until_bound(svc, task)
        procs.append(start_sitl(path, outs, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        try:
            await engage(pilot)
            await asyncio.sleep(0.5)  # settle the streams
            latency.clear()
            processing.clear()
            w0, c0 = time.perf_counter(), time.process_time()
            await asyncio.sleep(seconds)
            w1, c1 = time.perf_counter(), time.process_time()
            engaged = svc.session.phase == "engaged"
        finally:
            stop.set()
            await task
        return w1 - w0, c1 - c0, engaged

    try:
        wall, cpu, engaged = asyncio.run(serve())
    except (RuntimeError, OSError) as e:
        return {"measured": False, "note": f"not measured ({e})"}
    finally:
        for proc in procs:
            stop_sitl(proc)
    lat_ms, proc_ms = np.array(latency) / 1e6, np.array(processing) / 1e6
    return {
        "measured": bool(engaged and len(lat_ms)),
        "engaged": engaged,
        "seconds": round(wall, 2),
        "setpoints": len(lat_ms),
        "rate_hz": round(len(lat_ms) / wall, 1),
        "latency_ms": {"p50": _pct(lat_ms, 50), "p99": _pct(lat_ms, 99)},
        "processing_ms": {"p50": _pct(proc_ms, 50), "p99": _pct(proc_ms, 99)},
        "cpu_percent": round(100.0 * cpu / wall, 2),
        "note": "",
    }


def _pct(a: np.ndarray, q: float) -> float | None:
    return round(float(np.percentile(a, q)), 3) if len(a) else None


def campaign(
    config_dir: Path = CONFIG_DIR, n: int = 40, workers: tuple[int, ...] = (1, 2)
) -> dict[str, Any]:
    """Part 5: scenarios per minute of `config/campaign.yaml` (seed 1, the first `n`),
    in this process and with local worker pools (pool start-up included)."""
    try:
        from usv_companion.campaign import CampaignSpec, scenario_row
        from usv_companion.schema import load
    except ImportError:
        return {"measured": False, "note": "n/a (campaign not yet available)"}
    path = config_dir / "campaign.yaml"
    spec_ = load(CampaignSpec, yaml.safe_load(path.read_text())) if path.exists() else None
    spec_ = spec_ or CampaignSpec()
    job = functools.partial(scenario_row, spec_, 1)
    per_minute: dict[str, float] = {}
    for w in workers:
        t0 = time.perf_counter()
        if w == 1:
            rows = [job(i) for i in range(n)]
        else:
            with ProcessPoolExecutor(w) as pool:
                rows = list(pool.map(job, range(n)))
        assert len(rows) == n
        per_minute[str(w)] = round(60.0 * n / (time.perf_counter() - t0), 1)
    return {"measured": True, "scenarios": n, "per_minute": per_minute, "note": ""}


def machine() -> dict[str, Any]:
    """What the figures ran on."""
    info: dict[str, Any] = {
        "python": platform.python_version(),
        "implementation": platform.python_implementation(),
        "platform": platform.platform(),
        "numpy": np.__version__,
        "load average at start (1/5/15 min)": " / ".join(f"{x:.2f}" for x in os.getloadavg()),
    }
    if has_casadi():
        import casadi

        info["casadi"] = casadi.__version__
    try:
        lscpu = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=5).stdout
    except (OSError, subprocess.SubprocessError):
        lscpu = ""
    for line in lscpu.splitlines():
        key, _, value = line.partition(":")
        if key.strip() in ("Model name", "CPU(s)", "Thread(s) per core", "CPU max MHz"):
            info[key.strip()] = value.strip()
    with contextlib.suppress(OSError, subprocess.SubprocessError):
        info["commit"] = subprocess.run(
            ["git", "describe", "--always", "--dirty"],
            capture_output=True, text=True, timeout=5, cwd=Path(__file__).parent,
        ).stdout.strip()  # fmt: skip
    return info


def run(
    config_dir: Path = CONFIG_DIR,
    quick: bool = False,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """All parts; `quick` shortens every run (for tests: the figures are then not the
    benchmark's)."""
    say = progress or (lambda _msg: None)
    t0 = time.perf_counter()
    say("cases A and B")
    results: dict[str, Any] = {
        "machine": machine(),
        "quick": quick,
        "targets": TARGETS,
        "cases": cases(config_dir, 2.0 if quick else None),
    }
    say("step vs number of targets")
    results["step_vs_targets"] = step_scaling(config_dir, n_steps=60 if quick else 3000)
    say("offline simulation speed")
    results["offline_speed"] = offline_speed(config_dir, 1 if quick else 3)
    say("service loop against the SITL")
    results["service_loop"] = service_loop(config_dir, 2.0 if quick else 10.0)
    say("campaign throughput")
    results["campaign"] = campaign(config_dir, 4 if quick else 40)
    results["bench_wall_s"] = round(time.perf_counter() - t0, 1)
    return results


def _fmt(v: Any, digits: int = 2) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    return str(v)


def _verdict(ok: bool | None) -> str:
    return "n/a" if ok is None else ("met" if ok else "**missed**")


def report(r: dict[str, Any]) -> str:
    """The markdown tables of a `run()` result, with the issue's targets marked."""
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
            f = c["controllers"][label]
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
    counts = ["1", "10", "100"]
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
        "",
    ]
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
        "### 5. Campaign throughput",
        "",
        *_campaign_lines(r["campaign"]),
        "",
    ]
    return "\n".join(lines)


def _campaign_lines(c: dict[str, Any]) -> list[str]:
    if not c["measured"]:
        return [c["note"]]
    cells = ", ".join(f"{w} worker(s): {v:g}" for w, v in c["per_minute"].items())
    return [f"`config/campaign.yaml`, first {c['scenarios']} scenarios: {cells} scenarios/min"]


def _service_lines(s: dict[str, Any]) -> list[str]:
    if not s["measured"]:
        return [s["note"]]
    lat, cpu = s["latency_ms"], s["cpu_percent"]
    ok_lat = lat["p99"] <= TARGETS["loop_latency_p99_ms"]
    ok_cpu = cpu <= TARGETS["service_cpu_percent_max"]
    return [
        f"Case B, rCBF (robust), {s['setpoints']} setpoints in {s['seconds']:g} s "
        f"({s['rate_hz']:g} Hz), engaged.",
        "",
        "| figure | p50 | p99 | target |",
        "|---|---|---|---|",
        f"| state arrival → setpoint sent, ms | {lat['p50']:.3f} | {lat['p99']:.3f} "
        f"| p99 ≤ {TARGETS['loop_latency_p99_ms']:g}: {_verdict(ok_lat)} |",
        f"| control tick → setpoint sent, ms | {s['processing_ms']['p50']:.3f} "
        f"| {s['processing_ms']['p99']:.3f} | |",
        f"| service CPU, % of one core | {cpu:.2f} | | ≤ "
        f"{TARGETS['service_cpu_percent_max']:g}: {_verdict(ok_cpu)} |",
    ]


def machine_lines(info: dict[str, Any]) -> str:
    """The machine block of the report."""
    return "\n".join(f"- {k}: {v}" for k, v in info.items())


def main(json_path: Path | None, doc_path: Path | None, quick: bool = False) -> dict[str, Any]:
    """Run, print the tables, write the JSON and (optionally) the benchmarks document."""
    import json

    r = run(quick=quick, progress=lambda msg: print(f"bench: {msg} ...", file=sys.stderr))
    table = report(r)
    print(table)
    print(f"bench: {r['bench_wall_s']} s", file=sys.stderr)
    if json_path is not None:
        json_path.parent.mkdir(parents=True, exist_ok=True)
        json_path.write_text(json.dumps(r, indent=2) + "\n")
    if doc_path is not None:
        doc_path.write_text(document(r, table))
    return r


def document(r: dict[str, Any], table: str) -> str:
    """docs/BENCHMARKS.md: how to regenerate, the machine, the tables."""
    return f"""# Benchmarks

Every figure below comes from one run of one command, on the machine listed:

```sh
pip install -e ".[dev,mpc]"
usv-companion bench --json runs/bench.json --doc docs/BENCHMARKS.md
```

It takes about {max(1, round(r["bench_wall_s"] / 60))} minute(s) on the machine below
(the issue asks for under 10 minutes on 2 cores). Without the `mpc` extra the MPC-CBF rows
read n/a. Controller compute is the sum of the wall time of `controller.step` calls in the
offline simulator, divided by the simulated time; the min distance is checked at every
1 kHz physics step. The targets are those of issue 6; they are figures, not tests.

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
- Loop latency: the service runs its control step on its own 50 Hz timer, not on the
  arrival of the state. State arrival → setpoint is then the phase between the SITL's
  stream and that timer (anything from 0 to 20 ms, fixed within a run); the processing
  itself (control tick → setpoint on the socket) is well under 1 ms at p99.
- Service CPU (section 4): at 50 Hz it goes to asyncio's per-period `wait_for` (a task
  each period) and pymavlink decoding of the streams, more than to the controller (the
  robust step of section 2, tens of µs).
- The machine is shared (see the load average): p99 figures and the 2-worker campaign
  suffer most from other work on the two cores.

## Notes

- The MPC-CBF is the re-implementation of Sec. VI in `usv_companion/control/mpc.py`
  (CasADi + IPOPT, warm-started, RK4 prediction, N = 10, Ts = 0.2 s). The paper's Case B
  max tracking error is 7.62 m and its MATLAB run took 163 s for 30 s simulated.
- Per-step times of the MPC-CBF mix solving steps (every 10th at 50 Hz) with holding
  steps; the compute per simulated second is the fair comparison.
- `bench/profile_sim.py` profiles the offline simulation (cProfile, top functions).
"""
