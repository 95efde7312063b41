"""Figures and summary of a service run, from its own records.

RUN_DIR is a service run folder (`usv-companion run`) or a demo run's top folder (its
`service/` is read). Draws `sim`'s figures (trajectory.png, timeseries.png) from
controller.csv and mission.yaml, the targets as the service saw them from mavlink.tlog,
writes timeseries.csv and summary.json into --out (default RUN_DIR/report/, beside the
service's files) and prints the summary, or with --json one JSON object. The distances are
the controller's, at its samples, not a ground truth. A file cut short is read up to its
last whole record, with a note.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from usv_companion.results.folder import open_run
from usv_companion.results.report import print_summary, write_run
from usv_companion.results.service_run import run_facts, run_result


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_dir", metavar="RUN_DIR", help="service run folder or demo run folder")
    p.add_argument("--out", metavar="DIR", help="output folder (default: RUN_DIR/report/)")
    p.add_argument(
        "--json", action="store_true", help="print one JSON object instead of the summary"
    )
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")


def main(args: argparse.Namespace) -> int:
    run = open_run(args.run_dir)
    result = run_result(run)
    out = Path(args.out) if args.out else Path(args.run_dir) / "report"
    summary = write_run(out, run.mission, result, not args.no_plots, run_facts(run))
    if args.json:
        for note in run.notes:
            print(f"note: {note}", file=sys.stderr)
        json.dump(summary, sys.stdout)
        sys.stdout.write("\n")
    else:
        print_summary(summary, out)
    return 0 if summary["finite"] else 1
