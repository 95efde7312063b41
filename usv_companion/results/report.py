"""What a run leaves behind: timeseries.csv, summary.json, figures, and the console summary."""

from __future__ import annotations

import json
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from usv_companion.results.metrics import summarise
from usv_companion.settings.mission import Mission
from usv_companion.simulation.offline import SimResult


def write_csv(path: Path, series: dict[str, np.ndarray]) -> None:
    """One row per control sample, one column per series, with a header line."""
    names = list(series)
    data = np.column_stack([series[n] for n in names]) if names else np.empty((0, 0))
    np.savetxt(path, data, delimiter=",", header=",".join(names), comments="", fmt="%.6g")


def write_run(
    out: Path,
    mission: Mission,
    result: SimResult,
    plots: bool = True,
    facts: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Write the run folder and return the summary (the `--json` object); `facts` are set
    over the summary's keys (e.g. what a service run's report knows of its source)."""
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "timeseries.csv", result.series)
    summary = {**summarise(result, mission.name), **(facts or {})}
    summary["out_dir"] = str(out)
    if plots:
        try:
            from usv_companion.results.plots import write_figures
        except ImportError:  # pragma: no cover - depends on the install
            print(
                "note: matplotlib is not installed, no figures (pip install '.[plot]')",
                file=sys.stderr,
            )
        else:
            files = write_figures(
                out, result.series, result.target_paths, result.r_min, result.limits, mission.name
            )
            summary["figures"] = [str(f) for f in files]
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def print_summary(summary: dict[str, Any], out: Path) -> None:
    """A few human lines about a run."""
    md, rmin = summary["min_distance_m"], summary["r_min_m"]
    verdict = ""
    if md is not None and rmin is not None:
        verdict = "  (kept r_min)" if summary["min_clearance_m"] >= 0 else "  (INSIDE r_min)"
    intervals = ", ".join(f"{a:.1f}-{b:.1f} s" for a, b in summary["filter_active_intervals_s"])
    print(
        f"{summary['mission']}: {summary['sim_time_s']:.1f} s at {summary['control_rate_hz']:g} Hz"
    )
    if md is not None:
        print(f"  min distance     {md:.3f} m (r_min {rmin:g} m){verdict}")
    print(f"  filter active    {intervals or 'never'}")
    print(
        f"  tracking error   max {summary['max_tracking_error_m']:.2f} m, "
        f"final {summary['final_tracking_error_m']:.3f} m"
    )
    sat = summary["saturation_fraction"]
    print(
        f"  saturated        tau_x {100 * sat['tau_x']:.1f} %, tau_psi {100 * sat['tau_psi']:.1f} %"
    )
    st = summary["controller_step_us"]
    wall = summary["wall_time_s"]
    print(
        f"  controller step  {st['mean']:.1f} us mean, {st['p99']:.1f} us p99"
        + ("" if wall is None else f"; wall time {wall:.2f} s")
    )
    if not summary["finite"]:
        print("  the run DIVERGED (non-finite state)")
    for note in summary.get("notes", ()):
        print(f"  note: {note}")
    print(f"  written to       {out}/")
