"""`usv-companion sim` on the paper's cases: the acceptance figures, the JSON contract, the
files a run leaves behind, zero-order hold in the CSV, determinism and argument errors."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pytest

from usv_companion.model import VesselParams, VesselState, rk4_step

if TYPE_CHECKING:
    from conftest import CliResult, SimRun

#: The keys DESIGN.md's contract promises, with their JSON types.
CONTRACT = {
    "mission": str,
    "sim_time_s": float,
    "control_rate_hz": float,
    "r_min_m": float,
    "min_distance_m": float,
    "filter_active_intervals_s": list,
    "max_tracking_error_m": float,
    "final_tracking_error_m": float,
    "saturation_fraction": dict,
    "finite": bool,
    "wall_time_s": float,
    "controller_step_us": dict,
}


def assert_paper_figures(summary: dict) -> None:
    """The paper's Case A, as the paper reports it: one filter interval on at 18-22 s and off
    at 27-33 s, min distance 5.0-5.2 m, final tracking error below 0.2 m, finite."""
    assert summary["finite"] is True
    (on, off), *rest = summary["filter_active_intervals_s"]
    assert not rest
    assert 18.0 <= on <= 22.0
    assert 27.0 <= off <= 33.0
    assert 5.0 <= summary["min_distance_m"] <= 5.2
    assert summary["final_tracking_error_m"] < 0.2


def test_case_a_at_1_khz_from_the_console_script(repo_root: Path, tmp_path: Path) -> None:
    proc = subprocess.run(
        [
            *(sys.executable, "-m", "usv_companion", "sim"),
            str(repo_root / "config" / "case_a.yaml"),
            *("--rate", "1000", "--safety", "paper", "--json", "--no-plots"),
            *("--out", str(tmp_path)),
        ],
        capture_output=True,
        text=True,
        check=False,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert len(lines) == 1  # exactly one JSON object
    summary = json.loads(lines[0])
    assert summary["mission"] == "case-a"
    assert summary["control_rate_hz"] == 1000.0
    assert_paper_figures(summary)


def test_case_b_at_1_khz(sim_run: Callable[..., SimRun]) -> None:
    run = sim_run("b", 1000)
    assert run.code == 0
    assert run.summary["mission"] == "case-b"
    assert_paper_figures(run.summary)
    # Case B runs parallel to the target for longer than A: about 20 -> 31 s in the paper
    (on, off), *_ = run.summary["filter_active_intervals_s"]
    assert off - on > 10.0


@pytest.mark.parametrize("rate", [100, 50, 20, 10])
@pytest.mark.parametrize("case", ["a", "b"])
def test_slow_loop_rates_finish_finite(
    sim_run: Callable[..., SimRun], case: str, rate: int
) -> None:
    run = sim_run(case, rate)
    s = run.summary
    assert run.code == 0
    assert s["finite"] is True
    assert s["control_rate_hz"] == float(rate)
    assert s["sim_time_s"] == pytest.approx(50.0)
    # no divergence: the plan is followed again at the end and the filter switched off
    assert s["final_tracking_error_m"] < 1.5
    assert s["max_tracking_error_m"] < 15.0
    assert s["filter_active_intervals_s"][-1][1] < 40.0
    # the boat never gets near a collision (the paper reports, not guarantees, safety here)
    assert s["min_distance_m"] > 3.5


def test_json_has_the_contract_keys(sim_run: Callable[..., SimRun]) -> None:
    s = sim_run("a", 20).summary
    for key, kind in CONTRACT.items():
        assert key in s, key
        assert isinstance(s[key], kind), (key, s[key])
    assert set(s["saturation_fraction"]) >= {"tau_x", "tau_psi"}
    assert all(0.0 <= v <= 1.0 for v in s["saturation_fraction"].values())
    assert set(s["controller_step_us"]) >= {"mean", "p99"}
    assert s["r_min_m"] == 5.0
    for on, off in s["filter_active_intervals_s"]:
        assert 0.0 <= on < off <= s["sim_time_s"]


def test_run_writes_csv_summary_and_figures(sim_run: Callable[..., SimRun]) -> None:
    run = sim_run("b", 10, plots=True)
    out = run.out_dir
    assert json.loads((out / "summary.json").read_text()) == run.summary
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    for col in ("t", "x", "y", "psi", "u", "v", "r", "tau_x", "tau_psi", "filter_active"):
        assert col in header
    pngs = sorted(out.glob("*.png"))
    assert {p.name for p in pngs} >= {"trajectory.png", "timeseries.png"}
    for png in pngs:
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert png.stat().st_size > 10_000
    assert sorted(Path(f) for f in run.summary["figures"]) == pngs


def test_no_plots_writes_no_figures(sim_run: Callable[..., SimRun]) -> None:
    run = sim_run("a", 10)
    assert (run.out_dir / "timeseries.csv").exists()
    assert not list(run.out_dir.glob("*.png"))


def test_csv_shows_the_zero_order_hold_at_10_hz(sim_run: Callable[..., SimRun]) -> None:
    """Integrating each 0.1 s interval with the logged forces held reproduces the next logged
    state; holding the next sample's forces instead does not."""
    run = sim_run("b", 10)
    csv = run.out_dir / "timeseries.csv"
    data = np.genfromtxt(csv, delimiter=",", names=True)
    p = VesselParams(thruster_max_n=4500.0)  # case_b.yaml
    assert np.all(np.diff(data["t"]) == pytest.approx(0.1))
    held_err, next_err = [], []
    for n in range(150, 350):  # 15-35 s: through the safety manoeuvre
        start = VesselState(*(float(data[k][n]) for k in ("x", "y", "psi", "u", "v", "r")))
        logged = np.array([data[k][n + 1] for k in ("u", "v", "r")])
        for forces, errs in ((n, held_err), (n + 1, next_err)):
            s = start
            for _ in range(100):
                s = rk4_step(
                    p, s, float(data["tau_x"][forces]), float(data["tau_psi"][forces]), 1e-3
                )
            errs.append(np.max(np.abs(np.array(s[3:]) - logged)))
    assert max(held_err) < 1e-4  # the CSV's 6 significant digits
    assert max(next_err) > 100 * max(held_err)


def test_two_runs_are_identical(
    run_cli: Callable[..., CliResult], repo_root: Path, tmp_path: Path
) -> None:
    results = []
    for name in ("one", "two"):
        out = tmp_path / name
        r = run_cli(
            "sim", str(repo_root / "config" / "case_b.yaml"), "--rate", "20", "--duration", "35",
            "--json", "--no-plots", "--out", str(out),
        )  # fmt: skip
        assert r.code == 0
        summary = json.loads(r.out)
        for timing in ("wall_time_s", "controller_step_us", "out_dir"):
            summary.pop(timing)
        results.append((summary, (out / "timeseries.csv").read_bytes()))
    assert results[0] == results[1]


def test_human_summary(run_cli: Callable[..., CliResult], repo_root: Path, tmp_path: Path) -> None:
    r = run_cli(
        "sim", str(repo_root / "config" / "case_a.yaml"), "--rate", "20", "--duration", "10",
        "--no-plots", "--out", str(tmp_path),
    )  # fmt: skip
    assert r.code == 0
    assert r.out.startswith("case-a: 10.0 s at 20 Hz")
    assert "min distance" in r.out and "filter active" in r.out
    with pytest.raises(json.JSONDecodeError):
        json.loads(r.out)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--rate", "0"], "sim.rate_hz: must be greater than 0 Hz, got 0"),
        (["--rate", "2000"], "sim.rate_hz: must be at most 1000 Hz, got 2000"),
        (["--rate", "30"], "sim.rate_hz: physics_hz 1000 is not a whole multiple"),
        (["--rate", "nan"], "sim.rate_hz: expected a finite number, got nan"),
        (["--duration", "-1"], "sim.duration_s: must be greater than 0 s, got -1"),
    ],
)
def test_bad_overrides_are_one_line_errors(
    run_cli: Callable[..., CliResult],
    repo_root: Path,
    tmp_path: Path,
    args: list[str],
    message: str,
) -> None:
    r = run_cli("sim", str(repo_root / "config" / "case_a.yaml"), *args, "--out", str(tmp_path))
    assert r.code == 2
    assert r.out == ""
    assert r.err.startswith(f"error: {message}")
    assert r.err.count("\n") == 1
