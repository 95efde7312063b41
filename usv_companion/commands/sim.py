"""Run a mission offline: controller and plant in one process, simulated clock, no network.

Writes a CSV time series and PNG figures into --out (default runs/<mission>-<time>/) and
prints a short summary, or with --json exactly one JSON object.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

from usv_companion.assemble import run_offline
from usv_companion.results.report import print_summary, write_run
from usv_companion.settings.mission import Mission, load_mission


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("mission", metavar="MISSION", help="mission YAML file")
    p.add_argument(
        "--rate", type=float, metavar="HZ", help="controller rate (overrides sim.rate_hz)"
    )
    p.add_argument(
        "--duration", type=float, metavar="S", help="simulated time (overrides sim.duration_s)"
    )
    p.add_argument("--out", metavar="DIR", help="output folder (default: a new folder under runs/)")
    p.add_argument(
        "--json", action="store_true", help="print one JSON object instead of the summary"
    )
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--safety", choices=("robust", "paper"), help="override safety.mode")
    p.add_argument("--controller", choices=("rcbf", "mpc_cbf"), help="override controller")
    p.add_argument(
        "--lookahead",
        action=argparse.BooleanOptionalAction,
        help="override safety.lookahead (on by default): track the plan detoured round the "
        "circles it foresees, or with --no-lookahead the plan itself",
    )


def apply_overrides(m: Mission, rate: float | None, duration: float | None) -> Mission:
    """The mission with --rate / --duration applied, validated again."""
    sim = m.sim
    if rate is not None:
        sim = dataclasses.replace(sim, rate_hz=rate)
    if duration is not None:
        sim = dataclasses.replace(sim, duration_s=duration)
    return m.with_sim(sim)


def default_out_dir(name: str) -> Path:
    return Path("runs") / f"{name}-{time.strftime('%Y%m%d-%H%M%S')}"


def main(args: argparse.Namespace) -> int:
    mission = apply_overrides(load_mission(args.mission), args.rate, args.duration)
    mission = mission.with_safety_mode(args.safety)
    if args.lookahead is not None:
        mission = dataclasses.replace(
            mission, safety=dataclasses.replace(mission.safety, lookahead=args.lookahead)
        )
    if args.controller:
        mission = dataclasses.replace(mission, controller=args.controller)
    result = run_offline(mission)
    out = Path(args.out) if args.out else default_out_dir(mission.name)
    summary = write_run(out, mission, result, plots=not args.no_plots)
    if args.json:
        json.dump(summary, sys.stdout)
        sys.stdout.write("\n")
    else:
        print_summary(summary, out)
    return 0 if summary["finite"] else 1
