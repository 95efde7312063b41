"""Run a randomised scenario campaign: how often does the boat get inside r_min?

Scenarios are drawn deterministically from --seed; they run in local worker processes, or
on an existing Dask cluster with --scheduler (the `cluster` extra). Writes scenarios.csv,
summary.json and plots of the five worst scenarios into --out; `--scenario ID` reruns one
scenario alone and writes its full time series and figures.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import sys
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from usv_companion.control.backup import warm_up
from usv_companion.results.metrics import summarise
from usv_companion.schema import ConfigError, load, read_yaml
from usv_companion.settings.mission import MissionError
from usv_companion.simulation.campaign import (
    CampaignSpec,
    aggregate,
    draw,
    run_scenario,
    scenario_row,
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("spec", metavar="SPEC", help="campaign spec YAML (see config/campaign.yaml)")
    p.add_argument("--scenarios", type=int, default=200, metavar="N", help="how many (200)")
    p.add_argument("--seed", type=int, default=1, metavar="S", help="seed of the draw (1)")
    p.add_argument("--workers", type=int, default=None, metavar="W",
                   help="local worker processes (default: all cores)")  # fmt: skip
    p.add_argument("--scheduler", metavar="ADDR",
                   help="run on this Dask scheduler, e.g. tcp://127.0.0.1:8786")  # fmt: skip
    p.add_argument("--safety", choices=("robust", "paper"), help="override safety.mode")
    p.add_argument("--lookahead", action=argparse.BooleanOptionalAction,
                   help="override safety.lookahead (on by default; docs/SAFETY.md)")  # fmt: skip
    p.add_argument("--out", metavar="DIR", help="output folder (default: runs/campaign-<time>)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--scenario", type=int, metavar="ID", help="rerun this scenario alone")
    p.add_argument("--no-plots", action="store_true", help="skip the figures")


def load_spec(
    path: str, safety: str | None = None, lookahead: bool | None = None
) -> CampaignSpec:
    """Read a campaign spec; errors name the file and key like mission errors. `safety`
    overrides safety.mode, `lookahead` (unless None) safety.lookahead."""
    data = read_yaml(path)
    try:
        spec = load(CampaignSpec, data)
    except ConfigError as e:
        raise MissionError(f"{path}: {e}") from None
    if safety is not None:
        spec = dataclasses.replace(spec, safety=dataclasses.replace(spec.safety, mode=safety))
    if lookahead is not None:
        spec = dataclasses.replace(
            spec, safety=dataclasses.replace(spec.safety, lookahead=lookahead)
        )
    return spec


def _progress(done: int, total: int, bad: int, t0: float) -> None:
    if not sys.stderr.isatty() and done not in (total,) and done % max(1, total // 10):
        return
    width = 30
    fill = width * done // max(1, total)
    rate = done / max(1e-9, time.perf_counter() - t0)
    sys.stderr.write(f"\r[{'#' * fill}{'.' * (width - fill)}] {done}/{total}  "
                     f"violations {bad}  {rate:.1f}/s ")  # fmt: skip
    if done == total:
        sys.stderr.write("\n")
    sys.stderr.flush()


def _local(spec: CampaignSpec, seed: int, n: int, workers: int | None) -> Iterator[dict[str, Any]]:
    warm_up()  # compiled once here, not in every worker: a forked worker inherits it
    with ProcessPoolExecutor(workers) as ex:
        yield from ex.map(scenario_row, [spec] * n, [seed] * n, range(n), chunksize=4)


def _dask(spec: CampaignSpec, seed: int, n: int, address: str) -> Iterator[dict[str, Any]]:
    try:
        from distributed import Client
    except ImportError:
        raise MissionError(
            "--scheduler needs the cluster extra: pip install -e '.[cluster]'"
        ) from None
    with Client(address) as client:
        futures = client.map(scenario_row, [spec] * n, [seed] * n, range(n), pure=False)
        yield from client.gather(futures, asynchronous=False)  # keeps the submission order


def run_campaign(
    spec: CampaignSpec,
    seed: int,
    n: int,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: Callable[[int, int, int, float], None] | None = None,
) -> list[dict[str, Any]]:
    """Rows of every scenario, in id order."""
    source = _dask(spec, seed, n, scheduler) if scheduler else _local(spec, seed, n, workers)
    rows, bad, t0 = [], 0, time.perf_counter()
    for row in source:
        rows.append(row)
        bad += row["violation"]
        if progress is not None:
            progress(len(rows), n, bad, t0)
    return rows


def write_rows(path: Path, rows: list[dict[str, Any]]) -> None:
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]) if rows else ["id"])
        w.writeheader()
        w.writerows(rows)


def rerun(spec: CampaignSpec, seed: int, index: int, out: Path, plots: bool) -> dict[str, Any]:
    """Run one scenario again with its full time series and figures in `out`."""
    from usv_companion.results.report import write_csv

    sc = draw(spec, seed, index)
    res = run_scenario(spec, sc, seed)
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "timeseries.csv", res.series)
    summary = summarise(res, f"{spec.name} #{index}")
    summary["scenario"] = sc.description | {
        "rate_hz": sc.rate_hz,
        "realism": dataclasses.asdict(sc.realism),
    }
    if plots:
        from usv_companion.results.plots import write_figures

        write_figures(out, res.series, res.target_paths, res.r_min, res.limits, summary["mission"])
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def main(args: argparse.Namespace) -> int:
    spec = load_spec(args.spec, args.safety, args.lookahead)
    mode = spec.safety.mode
    out = (
        Path(args.out) if args.out else Path("runs") / f"campaign-{time.strftime('%Y%m%d-%H%M%S')}"
    )
    if args.scenario is not None:
        summary = rerun(spec, args.seed, args.scenario, out / f"scenario-{args.scenario}",
                        not args.no_plots)  # fmt: skip
        if args.json:
            print(json.dumps(summary))
        else:
            print(f"scenario {args.scenario}: min distance {summary['min_distance_m']} m "
                  f"(clearance {summary['min_clearance_m']} m), written to {out}")  # fmt: skip
        return 0
    t0 = time.perf_counter()
    rows = run_campaign(spec, args.seed, args.scenarios, args.workers, args.scheduler,
                        None if args.json else _progress)  # fmt: skip
    wall = time.perf_counter() - t0
    out.mkdir(parents=True, exist_ok=True)
    write_rows(out / "scenarios.csv", rows)
    summary = {"campaign": spec.name, "safety": mode, "lookahead": spec.safety.lookahead,
               "seed": args.seed, **aggregate(rows),
               "wall_time_s": round(wall, 2),
               "scenarios_per_minute": round(60.0 * len(rows) / max(wall, 1e-9), 1),
               "out_dir": str(out)}  # fmt: skip
    if not args.no_plots:
        worst = sorted(rows, key=lambda r: r["min_clearance_m"])[:5]
        for r in worst:
            rerun(spec, args.seed, r["id"], out / f"worst-{r['id']}", True)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    if args.json:
        print(json.dumps(summary))
    else:
        v = summary["violations"]
        c = summary["clearance_m"]
        o = summary["uncovered"]
        print(
            f"{spec.name} ({mode}): {summary['scenarios']} scenarios, "
            f"{summary['covered_scenarios']} covered by the guarantee: {v['count']} inside r_min, "
            f"{summary['non_finite']} non-finite"
        )
        if c:
            print(
                f"  clearance (min distance - r_min): min {c['min']:.3f} m, p1 {c['p1']:.3f} m, "
                f"median {c['median']:.3f} m; worst scenario {v['worst']['id']}"
            )
        print(
            f"  {o['scenarios']} not covered (no checked escape at the start): "
            f"{o['entered']} entered, {o['reported_before_entry']} of them flagged before"
        )
        print(f"  {summary['scenarios_per_minute']:.0f} scenarios/min; written to {out}/")
        if v["count"]:
            print(
                f"  rerun one: usv-companion campaign {args.spec} --seed {args.seed} "
                f"--scenario {v['ids'][0]}"
            )
    return 0
