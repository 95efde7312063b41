"""Profile the offline simulation of a mission: where does the wall time go?

    python bench/profile_sim.py [MISSION] [--safety paper|robust] [--top N]

Runs the mission once untimed (imports, caches), once timed, once under cProfile, and prints
the real-time factor and the functions with the most time of their own. Default: Case A
with the paper's law, the offline speed figure of `usv-companion bench`.
"""

from __future__ import annotations

import argparse
import cProfile
import dataclasses
import pstats
import time
from pathlib import Path

from usv_companion.assemble import run_offline
from usv_companion.settings.mission import load_mission

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    """Parse the arguments, run and print."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("mission", nargs="?", default=str(REPO / "config" / "case_a.yaml"))
    p.add_argument("--safety", choices=("paper", "robust"), default="paper")
    p.add_argument("--top", type=int, default=15)
    args = p.parse_args()
    m = load_mission(args.mission)
    m = dataclasses.replace(m, safety=dataclasses.replace(m.safety, mode=args.safety))
    run_offline(m)
    t0 = time.perf_counter()
    run_offline(m)
    wall = time.perf_counter() - t0
    print(f"{m.name}: {m.sim.duration_s:g} s in {wall:.3f} s = {m.sim.duration_s / wall:.0f}x")
    prof = cProfile.Profile()
    prof.runcall(run_offline, m)
    pstats.Stats(prof).sort_stats("tottime").print_stats(args.top)


if __name__ == "__main__":
    main()
