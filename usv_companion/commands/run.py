"""Run the companion service against an autopilot: `run MISSION [--connect ENDPOINT]`.

Listens (or connects) with MAVLink 2, waits until the pilot arms the vehicle and switches
into the engagement mode, then drives the mission's trajectory. Logs go to --out DIR, or to
a new folder <mission>-service-<YYYYmmdd-HHMMSS> under --runs ROOT (default runs/):
mavlink.tlog, controller.csv, service.log. Under a runs root, old run folders are deleted at
start as the mission's `logs` section says (keep_runs, min_free_mb). Ctrl-C or SIGTERM sends
neutral, flushes the logs and exits 0. Under systemd (Type=notify) it reports READY, STATUS,
WATCHDOG and STOPPING (see deploy/usv-companion.service).
"""

from __future__ import annotations

import argparse
import functools
import logging
import time
from pathlib import Path

from usv_companion import assemble
from usv_companion.live.view import LiveView, serve_with
from usv_companion.service import event_loop, param_store, retention
from usv_companion.service.companion import Service
from usv_companion.service.systemd import Notifier
from usv_companion.settings.mission import Mission, load_mission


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
    where = p.add_mutually_exclusive_group()
    where.add_argument("--out", metavar="DIR", help="run directory for the logs")
    where.add_argument(
        "--runs",
        metavar="ROOT",
        help="make a new run directory <mission>-service-<time> under ROOT (default: runs), "
        "deleting the oldest ones there as the mission's logs section says",
    )
    p.add_argument(
        "--params-dir",
        metavar="DIR",
        help="where the parameters set from the ground station (component 191) are kept, "
        "as MISSION.params (default: beside the mission file)",
    )
    p.add_argument(
        "--time-scale",
        type=float,
        default=1.0,
        metavar="X",
        help="run the service's clock X times faster than real time (for a SITL with "
        "--speedup X; never on a boat)",
    )


def new_run_dir(root: Path, mission: str, when: time.struct_time | None = None) -> Path:
    """Create and return a new run folder under `root`, named after `mission` and the time
    (with -2, -3, ... when a run of the same second exists)."""
    root.mkdir(parents=True, exist_ok=True)
    when = time.localtime() if when is None else when
    for seq in (0, *range(2, 1000)):
        path = root / retention.run_folder_name(mission, when, seq)
        try:
            path.mkdir()
        except FileExistsError:
            continue
        return path
    raise FileExistsError(f"{root}: no free run folder name for {mission} at this time")


def run_dir(args: argparse.Namespace, mission: Mission) -> Path:
    """--out as given, or a new folder under --runs (default runs/), old ones deleted."""
    if args.out:
        return Path(args.out)
    out = new_run_dir(Path(args.runs or "runs"), mission.name)
    cfg = mission.logs
    retention.apply(out.parent, out.name, cfg.keep_runs, int(cfg.min_free_mb * retention.MB))
    return out


def main(args: argparse.Namespace) -> int:
    mission = load_mission(args.mission)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
    out = run_dir(args, mission)
    params_path = param_store.path_for(args.mission, args.params_dir)
    session = assemble.session(mission, params=param_store.load(params_path))
    endpoint = args.connect or mission.link.connect
    live = None
    if mission.live.enabled:  # the live page reads the service's clock
        live = LiveView(session, mission, lambda: service.clock.now(), endpoint)
    service = Service(
        session,
        endpoint,
        out,
        time_scale=args.time_scale,
        baud=args.baud or mission.link.baud,
        signing=mission.link.signing,
        notifier=Notifier.from_environment(),
        logs=mission.logs,
        params_path=params_path,
        mission=mission,
        observers=() if live is None else (live.feed,),
    )
    announce = functools.partial(logging.info, "live page: %s")
    return event_loop.run(serve_with(live, service.run(), announce))
