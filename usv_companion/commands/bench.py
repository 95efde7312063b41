"""Benchmark the controllers, the offline simulator and the service loop, against their targets.

Prints markdown tables (Cases A and B for the rCBF controller and the MPC-CBF baseline,
one step against the number of targets, offline simulation speed, service loop and
campaign) and writes every figure as JSON; --doc also rewrites docs/BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from usv_companion import benchmarks


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--json",
        metavar="PATH",
        default="runs/bench.json",
        help="where to write the figures (default runs/bench.json)",
    )
    p.add_argument("--doc", metavar="PATH", help="also write the report there (docs/BENCHMARKS.md)")
    p.add_argument(
        "--quick", action="store_true", help="short runs only: checks the bench, not a benchmark"
    )


def main(args: argparse.Namespace) -> int:
    benchmarks.main(Path(args.json), Path(args.doc) if args.doc else None, quick=args.quick)
    return 0
