"""The demo: the built-in SITL and the companion service on loopback, flown as a pilot would.

Starts the SITL as a child process (with --firmware PATH, ArduPilot's own Rover firmware
flying the plant as its JSON physics: `sitl --firmware`), the service and a pilot (a ground
station that arms and switches mode) in this process, shows one live status line, then
prints the summary (`sim`'s JSON keys, from the SITL's ground truth) and writes the figures
into --out
(default runs/<mission>-demo-<time>/). Everything it started is stopped before it exits.

While it flies it serves the live page (map and charts, `usv_companion.live`) on the
mission's `live.address`, on --live-port (default: any free port), and prints its URL on
stderr first ("live page: http://..."); --no-live serves none.
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import json
import sys
import time
from pathlib import Path

from sitl.firmware.process import find_firmware
from usv_companion.demo import StatusLine, fly_mission, ground_truth_result
from usv_companion.results.folder import read_controller_csv
from usv_companion.results.report import print_summary, write_run
from usv_companion.schema import SetupError
from usv_companion.settings.mission import load_mission

DEFAULT_MISSION = Path(__file__).resolve().parents[2] / "config" / "case_b.yaml"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "mission", nargs="?", default=str(DEFAULT_MISSION), metavar="MISSION",
        help="mission YAML file (default config/case_b.yaml)",
    )  # fmt: skip
    p.add_argument(
        "--speedup", type=float, default=2.0, metavar="X",
        help="simulated seconds per wall second (default 2)",
    )  # fmt: skip
    p.add_argument("--out", metavar="DIR", help="output folder (default: a new one under runs/)")
    p.add_argument("--json", action="store_true", help="print one JSON object as the summary")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--safety", choices=("robust", "paper"), help="override safety.mode")
    p.add_argument(
        "--live-port", type=int, default=0, metavar="PORT",
        help="TCP port of the live page (default 0: any free port)",
    )  # fmt: skip
    p.add_argument("--no-live", action="store_true", help="do not serve the live page")
    p.add_argument(
        "--firmware", metavar="PATH",
        help="fly on ArduPilot's own Rover firmware (an `ardurover` built for the SITL board) "
        "with the plant as its JSON physics, instead of the built-in SITL",
    )  # fmt: skip


def main(args: argparse.Namespace) -> int:
    path = Path(args.mission)
    mission = load_mission(path)
    mission = mission.with_safety_mode(args.safety)
    out = (
        Path(args.out)
        if args.out
        else Path("runs") / (f"{mission.name}-demo-{time.strftime('%Y%m%d-%H%M%S')}")
    )
    status = StatusLine()
    firmware = None
    if args.firmware is not None:
        firmware = find_firmware(args.firmware)
        if firmware is None:
            raise SetupError(f"--firmware {args.firmware}: not an executable file")
    if not 0 <= args.live_port <= 65535:
        raise SetupError(f"--live-port: a TCP port is 0..65535, got {args.live_port}")
    live = None if args.no_live else dataclasses.replace(mission.live, port=args.live_port)
    try:
        service, wall = asyncio.run(
            fly_mission(
                path, mission, out, args.speedup, status, before_stop=status.end, live=live,
                on_live=lambda url: print(f"live page: {url}", file=sys.stderr, flush=True),
                firmware=firmware,
            )
        )  # fmt: skip
    except TimeoutError:
        status.end()
        print("error: the service did not fly the mission in time", file=sys.stderr)
        return 1
    except RuntimeError as e:
        status.end()
        print(f"error: {e}", file=sys.stderr)
        return 1
    status.end()
    ctrl, notes = read_controller_csv(out / "service" / "controller.csv")
    for note in notes:
        print(f"note: {note}", file=sys.stderr)
    trajectory = service.session.controller.trajectory
    result = ground_truth_result(
        mission.vehicle, trajectory, out / "sitl", ctrl, service.rate_hz, wall
    )
    summary = write_run(out, mission, result, plots=not args.no_plots)
    summary["speedup"] = args.speedup
    summary["autopilot"] = "built-in SITL" if firmware is None else f"ArduPilot firmware {firmware}"
    if args.json:
        json.dump(summary, sys.stdout)
        sys.stdout.write("\n")
    else:
        print_summary(summary, out)
    return 0 if summary["finite"] else 1
