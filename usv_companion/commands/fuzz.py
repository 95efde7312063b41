"""Fuzz the service's session core and the SITL's receive path (no sockets): random bytes
and mutated packets re-framed with correct CRCs and signatures, between genuine traffic.

Reports inputs tried, rejected and crashes (an exception, an unauthenticated packet that
changed state, a command obeyed that should not have been, a bad setpoint); exit status 1
if there was a crash, printing the first one with its input in hex.
"""

from __future__ import annotations

import argparse
import json
import time

from usv_companion.harness.fuzz import Fuzzer


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--inputs", type=int, default=100_000, help="inputs in all (default 100000)")
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.add_argument(
        "--signing",
        choices=("both", "on", "off"),
        default="both",
        help="fuzz with signing on, off, or half the inputs each (default)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")


def main(args: argparse.Namespace) -> int:
    modes = {"both": (True, False), "on": (True,), "off": (False,)}[args.signing]
    results = {}
    crashes = 0
    for signed in modes:
        t0 = time.perf_counter()
        report = Fuzzer(signed=signed, seed=args.seed).run(args.inputs // len(modes))
        wall = time.perf_counter() - t0
        name = "signing on" if signed else "signing off"
        crashes += report.crashes
        results[name] = {
            "inputs": report.inputs,
            "rejected": report.rejected,
            "crashes": report.crashes,
            "commands_obeyed": report.commands_obeyed,
            "inputs_per_s": round(report.inputs / wall),
            "reasons": dict(report.reasons.most_common()),
        }
        if not args.json:
            print(f"{name}: {report.line()} ({wall:.1f} s)")
            for reason, n in report.reasons.most_common():
                print(f"  {n:8d}  {reason}")
        if report.first_crash:
            print(f"first crash ({name}):\n{report.first_crash}")
    if args.json:
        print(json.dumps(results))
    return 1 if crashes else 0
