"""Export a service run's records for standard tools: --mcap writes one MCAP file.

RUN_DIR is a service run folder or a demo run's top folder. The MCAP file (default
RUN_DIR/run.mcap) holds every decoded MAVLink message of mavlink.tlog, one channel per
message type and direction (`/mavlink/to_service/ATTITUDE`, `/mavlink/from_service/...`),
and the controller's samples from controller.csv on `/controller`; JSON-encoded, each
message type with its JSON schema, logged at its tlog stamp. Foxglove and PlotJuggler open
it. Needs the `export` extra (the `mcap` package).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from usv_companion.results.folder import open_run
from usv_companion.schema import SetupError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_dir", metavar="RUN_DIR", help="service run folder or demo run folder")
    p.add_argument("--mcap", action="store_true", required=True, help="write an MCAP file")
    p.add_argument("--out", metavar="FILE", help="output file (default: RUN_DIR/run.mcap)")
    p.add_argument("--json", action="store_true", help="print what was written as one JSON object")


def main(args: argparse.Namespace) -> int:
    try:
        from usv_companion.results.mcap import write_mcap
    except ModuleNotFoundError as e:
        if e.name != "mcap" and not (e.name or "").startswith("mcap."):
            raise
        raise SetupError(
            "export --mcap needs the mcap package: pip install 'usv-companion[export]'"
        ) from None
    run = open_run(args.run_dir)
    out = Path(args.out) if args.out else Path(args.run_dir) / "run.mcap"
    written = write_mcap(run, out)
    for note in run.notes:
        print(f"note: {note}", file=sys.stderr)
    if args.json:
        json.dump(written, sys.stdout)
        sys.stdout.write("\n")
    else:
        print(
            f"{out}: {written['mavlink_messages']} MAVLink messages on {written['channels'] - 1} "
            f"channels, {written['controller_samples']} controller samples"
        )
    return 0
