"""The benchmarks: every figure measured in one run, on one machine.

1. `cases`: the paper's Cases A and B for the rCBF controller (the paper's law and the
   robust mode) and the MPC-CBF baseline: compute, tracking error, min distance,
   saturation, and the compute ratio MPC-CBF / rCBF.
2. `steps`: one controller step against the number of targets (1, 3, 10, 20, 100).
3. `simulator`: offline simulation speed (simulated seconds per wall second).
4. `service_loops`: the service's state → setpoint latency and CPU over loopback against
   the SITL, three runs each in a new process, pooled; `service_profile`: where that CPU
   goes (cProfile of another run).
5. `campaign`: campaign throughput (scenarios per minute).
6. `pi`: the step and the service loop on an emulated Raspberry Pi 4 core (not in quick runs).
7. `startup`: a new process importing the service and warming the check up, cache cold and warm;
   `ready`: the real service's time to READY against a running SITL, cache cold and warm.

`machine` says what they ran on; `report` renders the figures as Markdown and writes the
benchmarks document. `run()` returns the figures as a JSON-ready dict; `main()` is the
`usv-companion bench` command. Benchmarks print figures; no test asserts a time.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from usv_companion.benchmarks.campaign import campaign
from usv_companion.benchmarks.cases import cases
from usv_companion.benchmarks.machine import machine
from usv_companion.benchmarks.missions import CONFIG_DIR
from usv_companion.benchmarks.pi import pi_figures
from usv_companion.benchmarks.report import TARGETS, document, report
from usv_companion.benchmarks.service_loop import service_loops, service_profile
from usv_companion.benchmarks.simulator import offline_speed
from usv_companion.benchmarks.startup import ready, startup
from usv_companion.benchmarks.steps import step_scaling

__all__ = ["TARGETS", "document", "main", "report", "run"]


def run(
    config_dir: Path = CONFIG_DIR,
    quick: bool = False,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Every part; `quick` shortens every run (for tests: the figures are then not the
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
    results["service_loop"] = service_loops(config_dir, 2.0 if quick else 10.0, 1 if quick else 3)
    say("service loop profile")
    results["service_profile"] = service_profile(config_dir, 2.0 if quick else 10.0)
    say("campaign throughput")
    results["campaign"] = campaign(config_dir, 4 if quick else 40)
    if not quick:
        say("step and service loop on an emulated Raspberry Pi 4 core")
        results["pi"] = pi_figures(config_dir)
    say("start-up, the compiled check's cache cold and warm")
    results["startup"] = startup(1 if quick else 3)
    say("time to READY of the service, the cache cold and warm")
    results["ready"] = ready(1 if quick else 3)
    results["bench_wall_s"] = round(time.perf_counter() - t0, 1)
    return results


def main(json_path: Path | None, doc_path: Path | None, quick: bool = False) -> dict[str, Any]:
    """Run, print the tables, write the JSON and (optionally) the benchmarks document."""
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
