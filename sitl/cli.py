"""Run the built-in SITL: the mission's vessel as an ArduPilot-Rover-like MAVLink 2 autopilot
over UDP (system 1, component 1), in real time or --speedup times faster.

By default it sends to udpout:127.0.0.1:14550, where the companion service listens
(udpin:0.0.0.0:14550); repeat --out to serve a ground station as well. Ctrl-C or SIGTERM
stops it cleanly; --log DIR writes the ground truth (ground_truth.csv / .json).
"""

from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Sequence
from pathlib import Path

from sitl.firmware.process import find_firmware
from sitl.firmware.serve import firmware_endpoint, serve_firmware
from sitl.links import DEFAULT_OUT, parse_udp_endpoint
from sitl.server import banner, serve
from usv_companion.schema import SetupError
from usv_companion.settings.mission import load_mission
from usv_companion.settings.param_file import read_param_file


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("mission", metavar="MISSION", help="mission YAML file")
    p.add_argument(
        "--out",
        action="append",
        metavar="ENDPOINT",
        help="udpout:HOST:PORT or udpin:HOST:PORT, repeatable (default udpout:127.0.0.1:14550)",
    )
    p.add_argument(
        "--speedup", type=float, default=1.0, metavar="X", help="simulated seconds per wall second"
    )
    p.add_argument("--seed", type=int, metavar="N", help="random seed (overrides sitl.seed)")
    p.add_argument("--log", metavar="DIR", help="write the ground-truth log into this folder")
    p.add_argument(
        "--duration", type=float, metavar="S", help="stop after S simulated seconds (default: run)"
    )
    p.add_argument(
        "--params",
        action="append",
        metavar="FILE",
        help="load a parameter file at boot (MAVProxy, Mission Planner or QGroundControl "
        "format), as onto the boat; repeatable, later files win; sitl.params win over them",
    )
    p.add_argument(
        "--firmware",
        metavar="PATH",
        help="fly ArduPilot's own Rover firmware (an `ardurover` built for the SITL board) "
        "with this plant as its JSON physics, instead of the built-in Rover port",
    )
    p.add_argument(
        "--gcs",
        metavar="ENDPOINT",
        help="with --firmware: its SERIAL0, the ground station's port (udpout:HOST:PORT or "
        "tcp:PORT; default tcp:5760 + 10 x instance)",
    )
    p.add_argument(
        "--companion",
        metavar="ENDPOINT",
        help="with --firmware: its SERIAL1 (TELEM2 on a boat), the companion's port "
        "(udpout:HOST:PORT or tcp:PORT; default udpout:127.0.0.1:14550)",
    )


def main(args: argparse.Namespace) -> int:
    if args.firmware is not None:
        return firmware_main(args)
    if args.gcs is not None or args.companion is not None:
        print("error: --gcs and --companion are ports of --firmware", file=sys.stderr)
        return 2
    mission = load_mission(args.mission)
    params: dict[str, float] = {}
    for path in args.params or []:
        params.update(read_param_file(path))
    endpoints = args.out or [DEFAULT_OUT]
    try:
        for e in endpoints:
            parse_udp_endpoint(e)
        if not args.speedup > 0:
            raise ValueError(f"--speedup must be positive, got {args.speedup:g}")
        if args.duration is not None and not args.duration > 0:
            raise ValueError(f"--duration must be positive, got {args.duration:g}")
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    stop = []

    def request_stop(signum: int, frame: object) -> None:
        stop.append(signum)

    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)
    banner(mission, endpoints, args.speedup)
    try:
        stats = serve(
            mission,
            endpoints,
            speedup=args.speedup,
            seed=args.seed,
            log_dir=args.log,
            duration_s=args.duration,
            stopping=lambda: bool(stop),
            params=params,
        )
    except OSError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    except ValueError as e:  # a parameter the firmware does not have
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(
        f"sitl: stopped at t = {stats.sim_time_s:.3f} s after {stats.wall_time_s:.2f} s wall "
        f"(largest lag {stats.max_lag_s:.3f} s); rejected "
        f"{', '.join(f'{k}: {v}' for k, v in stats.rejected.items()) or 'none'}",
        file=sys.stderr,
    )
    return 0


def firmware_main(args: argparse.Namespace) -> int:
    """`sitl MISSION --firmware PATH`: the firmware flies the plant (`sitl.firmware.serve`)."""
    mission = load_mission(args.mission)
    firmware = find_firmware(args.firmware)
    if firmware is None:
        print(f"error: --firmware {args.firmware}: not an executable file", file=sys.stderr)
        return 2
    try:
        for e in (args.gcs, args.companion):
            if e is not None:
                firmware_endpoint(e)
        if not args.speedup > 0:
            raise ValueError(f"--speedup must be positive, got {args.speedup:g}")
        if args.out:
            raise ValueError("--out is the built-in SITL's: use --gcs and --companion")
        for path in args.params or []:
            read_param_file(path)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    stop = []
    signal.signal(signal.SIGINT, lambda signum, frame: stop.append(signum))
    signal.signal(signal.SIGTERM, lambda signum, frame: stop.append(signum))
    companion = args.companion or DEFAULT_OUT
    print(
        f"sitl: {mission.name} on {firmware} (JSON physics), speedup {args.speedup:g}, "
        f"SERIAL0 {args.gcs or 'tcp:5760'}, SERIAL1 {companion}",
        file=sys.stderr,
        flush=True,
    )
    try:
        stats = serve_firmware(
            mission, firmware, gcs=args.gcs, companion=companion, speedup=args.speedup,
            seed=args.seed, log_dir=args.log, duration_s=args.duration,
            stopping=lambda: bool(stop), params_files=[Path(p) for p in args.params or []],
        )  # fmt: skip
    except (OSError, RuntimeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(
        f"sitl: stopped at t = {stats.sim_time_s:.3f} s after {stats.wall_time_s:.2f} s wall",
        file=sys.stderr,
    )
    return 0


def run(argv: Sequence[str] | None = None) -> int:
    """`python -m sitl MISSION ...`: the same options as `usv-companion sitl`."""
    parser = argparse.ArgumentParser(prog="python -m sitl", description=(__doc__ or "").strip())
    add_arguments(parser)
    try:
        return main(parser.parse_args(argv))
    except SetupError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
