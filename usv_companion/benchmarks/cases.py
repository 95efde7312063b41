"""The paper's Cases A and B (Sec. V.A) for each controller: the rCBF controller (the
paper's law and the robust mode) and the MPC-CBF baseline of Sec. VI.

Per case and controller: controller compute per simulated second, per-step mean / p99, max
and final tracking error, min distance on the 1 kHz ground truth and saturation fractions;
per case, the compute ratio MPC-CBF / rCBF (paper law).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from usv_companion import assemble
from usv_companion.benchmarks.missions import CONFIG_DIR, CONTROLLERS, available
from usv_companion.control.mpc import MpcSettings
from usv_companion.results.metrics import summarise
from usv_companion.settings.mission import Mission


def case_figures(m: Mission) -> dict[str, Any]:
    """The figures of one offline run of one mission and controller."""
    res = assemble.run_offline(m)
    summ = summarise(res, m.name)
    compute_s = float(res.step_ns.sum()) / 1e9
    return {
        "compute_ms_per_sim_s": round(1e3 * compute_s / res.duration_s, 3),
        "step_us": summ["controller_step_us"],
        "max_tracking_error_m": summ["max_tracking_error_m"],
        "final_tracking_error_m": summ["final_tracking_error_m"],
        "min_distance_m": summ["min_distance_m"],
        "saturation_fraction": summ["saturation_fraction"],
        "finite": summ["finite"],
        "sim_s": res.duration_s,
        "rate_hz": res.rate_hz,
    }


def cases(config_dir: Path = CONFIG_DIR, duration_s: float | None = None) -> dict[str, Any]:
    """Cases A and B for each controller; a controller this build lacks is None."""
    out: dict[str, Any] = {}
    for case in ("a", "b"):
        rows: dict[str, Any] = {}
        for label, overrides in CONTROLLERS:
            m = available(config_dir / f"case_{case}.yaml", overrides)
            if m is None:
                rows[label] = None
                continue
            if duration_s is not None:
                m = m.with_sim(dataclasses.replace(m.sim, duration_s=duration_s))
            rows[label] = case_figures(m)
        mpc, paper = rows.get("MPC-CBF"), rows.get("rCBF (paper law)")
        ratio = per_update = None
        if mpc and paper and paper["compute_ms_per_sim_s"] > 0:
            ratio = mpc["compute_ms_per_sim_s"] / paper["compute_ms_per_sim_s"]
            # one MPC update (a solve every Ts) against one rCBF update (a step every 1/rate)
            per_update = ratio * MpcSettings().ts * paper["rate_hz"]
        out[f"case_{case}"] = {
            "controllers": rows,
            "ratio_mpc_over_rcbf": None if ratio is None else round(ratio, 1),
            "ratio_per_update": None if per_update is None else round(per_update, 1),
        }
    return out
