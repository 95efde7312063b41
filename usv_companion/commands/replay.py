"""Replay a service run: its recorded session inputs fed to a fresh session, at the same
instants and in the same order, and its setpoints compared with the ones the run sent.

RUN_DIR is a service run folder (`usv-companion run`) or a demo run's top folder (its
`service/` is read): mission.yaml, inputs.csv and mavlink.tlog. With the run's own mission
the replay reproduces every setpoint exactly ("diverged": 0). With --mission OTHER.yaml
(other gains, say) it writes the alternative's control samples beside the run's own as
replay.csv and replay.png (tau_x, tau_psi, tracking error) into --out (default
RUN_DIR/replay/). Prints samples, diverged and the first divergence (s since the service
started), or with --json one JSON object. Exits 0; a folder that is not a run, or a tlog
cut short of the inputs, is one line and exit 2.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from usv_companion.results import replay


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_dir", metavar="RUN_DIR", help="service run folder or demo run folder")
    p.add_argument("--mission", metavar="OTHER.yaml", help="replay with this mission instead")
    p.add_argument("--out", metavar="DIR", help="output folder (default: RUN_DIR/replay/)")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def main(args: argparse.Namespace) -> int:
    run_dir = Path(args.run_dir)
    own = replay.replay(run_dir)
    result = {"mission": "recorded", **own.summary()}
    if args.mission:
        alt = replay.replay(run_dir, replay.load(Path(args.mission)))
        out = Path(args.out) if args.out else run_dir / "replay"
        csv_path, png = replay.write_alternative(own, alt, out)
        result = {
            "mission": args.mission,
            **alt.summary(),
            "recorded_diverged": own.summary()["diverged"],
            "csv": str(csv_path),
            "figure": None if png is None else str(png),
        }
    if args.json:
        print(json.dumps(result))
        return 0
    first = result["first_divergence_s"]
    print(f"replay of {run_dir} with the {'run' if not args.mission else 'given'} mission: "
          f"{result['samples']} samples, {result['diverged']} diverged"
          + ("" if first is None else f", the first at {first:.3f} s"))  # fmt: skip
    for key in ("csv", "figure"):
        if result.get(key):
            print(f"{key}: {result[key]}")
    return 0
