"""`usv-companion` command line: one subcommand per module, dispatched here.

Each command module exposes `add_arguments(parser)` and `main(args) -> int`; this file only
lists them. A mission that fails validation prints one line and exits with status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from usv_companion.schema import SetupError

#: (subcommand, module, one-line help)
COMMANDS: tuple[tuple[str, str, str], ...] = (
    ("sim", "usv_companion.commands.sim", "offline simulation of a mission (no network)"),
    ("check", "usv_companion.commands.check", "validate a mission file"),
    ("sitl", "sitl.cli", "built-in SITL: the vessel as a MAVLink autopilot"),
    ("run", "usv_companion.commands.run", "the companion service against an autopilot"),
    ("preflight", "usv_companion.commands.preflight", "check the autopilot before a run"),
    ("demo", "usv_companion.commands.demo", "SITL + service on loopback, flown as a pilot would"),
    ("campaign", "usv_companion.commands.campaign", "randomised scenario campaign (safety check)"),
    ("bench", "usv_companion.commands.bench", "benchmarks: controllers, simulator, loop"),
    ("fuzz", "usv_companion.commands.fuzz", "fuzz the MAVLink receive paths"),
    ("soak", "usv_companion.commands.soak", "two simulated hours: memory and loop drift"),
    ("key", "usv_companion.commands.key", "create a MAVLink 2 signing key file"),
    ("install", "usv_companion.commands.install", "install the service on a Raspberry Pi"),
    ("report", "usv_companion.commands.report", "figures and summary of a service or demo run"),
    ("export", "usv_companion.commands.export", "a service run's tlog and controller log as MCAP"),
    ("replay", "usv_companion.commands.replay", "a service run fed again, setpoints compared"),
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="usv-companion",
        description="Closest safe approach for differential-thrust USVs.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module, help_text in COMMANDS:
        mod = importlib.import_module(module)
        p = sub.add_parser(name, help=help_text, description=(mod.__doc__ or "").strip())
        mod.add_arguments(p)
        p.set_defaults(_main=mod.main)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args._main(args))
    except SetupError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
