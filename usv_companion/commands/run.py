"""Run the companion service against an autopilot: `run MISSION [--connect ENDPOINT]`.

Listens (or connects) with MAVLink 2, waits until the pilot arms the vehicle and switches
into the engagement mode, then drives the mission's trajectory. Logs go to --out (default
runs/<mission>-service-<time>/): mavlink.tlog, controller.csv, service.log. Ctrl-C or
SIGTERM sends neutral, flushes the logs and exits 0.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import time
from pathlib import Path

from usv_companion import assemble
from usv_companion.mission import load_mission
from usv_companion.service import Service


def add_link_arguments(p: argparse.ArgumentParser) -> None:
    """MISSION, --connect and --baud, as `run` and `preflight` take them."""
    p.add_argument("mission", metavar="MISSION", help="mission YAML file")
    p.add_argument(
        "--connect",
        metavar="ENDPOINT",
        help="udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT or a serial device "
        "(default: link.connect of the mission, udpin:0.0.0.0:14550)",
    )
    p.add_argument("--baud", type=int, help="serial baud rate (default: link.baud)")


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_link_arguments(p)
    p.add_argument("--out", metavar="DIR", help="run directory for the logs")
    p.add_argument(
        "--time-scale",
        type=float,
        default=1.0,
        metavar="X",
        help="run the service's clock X times faster than real time (for a SITL with "
        "--speedup X; never on a boat)",
    )


def main(args: argparse.Namespace) -> int:
    mission = load_mission(args.mission)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
    out = (
        Path(args.out)
        if args.out
        else Path("runs") / (f"{mission.name}-service-{time.strftime('%Y%m%d-%H%M%S')}")
    )
    service = Service(
        assemble.session(mission),
        args.connect or mission.link.connect,
        out,
        time_scale=args.time_scale,
        baud=args.baud or mission.link.baud,
        signing=mission.link.signing,
    )
    return asyncio.run(service.run())
