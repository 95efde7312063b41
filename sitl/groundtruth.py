"""The SITL's ground-truth log: one CSV row per physics step, and its reader.

A run directory holds

- `ground_truth.csv`: a header line, then one row per physics step k at t = k / physics_hz:
  `t` (s), the true state `x`, `y` (m, NED), `psi` (rad, unwrapped), `u`, `v` (m/s, body),
  `r` (rad/s); the thruster setpoints `n_left`, `n_right` in [-1, 1]; the thrust applied over
  the step `t_left`, `t_right` (N, after the thruster map and lag); the resulting `tau_x` (N)
  and `tau_psi` (N m); `armed` (0/1); `mode` (Rover custom mode); then `tgt<i>_x`, `tgt<i>_y`
  (m) of each target i at t. Floats are written exactly (shortest repr), so
  `rk4_step(plant, state_k, tau_x_k, tau_psi_k, 1/physics_hz)` gives row k + 1 bit for bit.
- `ground_truth.json`: mission name, physics_hz, origin, speedup, seed, the plant's vessel
  parameters, the targets (index, name, r_min_m, mmsi, track_id) and, once the SITL has
  stopped, sim_time_s, wall_time_s and max_lag_s.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np

CSV_NAME = "ground_truth.csv"
META_NAME = "ground_truth.json"
#: Rows between two flushes of the CSV (one simulated second at 1 kHz).
FLUSH_ROWS = 1000


class GroundTruthWriter:
    """Streams rows to `ground_truth.csv` and keeps `ground_truth.json` beside it."""

    def __init__(self, run_dir: str | Path, columns: tuple[str, ...], meta: dict[str, Any]) -> None:
        self.dir = Path(run_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.meta = {**meta, "columns": list(columns)}
        self._row_format = ",".join(["%r"] * len(columns)) + "\n"
        self._file: TextIO = open(self.dir / CSV_NAME, "w", encoding="ascii", buffering=1 << 20)  # noqa: SIM115
        self._file.write(",".join(columns) + "\n")
        self._file.flush()
        self._rows = 0
        self._write_meta()

    def _write_meta(self) -> None:
        (self.dir / META_NAME).write_text(json.dumps(self.meta, indent=2) + "\n")

    def write(self, row: tuple[float, ...]) -> None:
        """Append one row; the file is flushed every FLUSH_ROWS rows, so it can be read live."""
        self._file.write(self._row_format % row)
        self._rows += 1
        if self._rows % FLUSH_ROWS == 0:
            self._file.flush()

    def close(self, **final: Any) -> None:
        """Flush the CSV and record the final figures (sim time, wall time...) in the JSON."""
        self._file.close()
        self.meta.update(final)
        self._write_meta()


@dataclass
class GroundTruth:
    """A ground-truth log read back: every column as an array, targets as (n, 2) paths."""

    series: dict[str, np.ndarray]
    target_paths: dict[str, np.ndarray]
    r_min: dict[str, float]
    physics_hz: float
    meta: dict[str, Any] = field(default_factory=dict)

    def min_distance(self) -> float:
        """Smallest centre-to-centre distance from the boat to any target, over all steps."""
        return min(
            (float(np.min(self._distance(p))) for p in self.target_paths.values()),
            default=math.inf,
        )

    def min_clearance(self) -> float:
        """Smallest distance to a target minus that target's r_min."""
        return min(
            (
                float(np.min(self._distance(p))) - self.r_min[name]
                for name, p in self.target_paths.items()
            ),
            default=math.inf,
        )

    def _distance(self, path: np.ndarray) -> np.ndarray:
        return np.hypot(self.series["x"] - path[:, 0], self.series["y"] - path[:, 1])


def load_ground_truth(path: str | Path) -> GroundTruth:
    """Read a run directory (or its `ground_truth.csv`); a torn last line is skipped."""
    p = Path(path)
    run_dir = p if p.is_dir() else p.parent
    meta = json.loads((run_dir / META_NAME).read_text())
    lines = (run_dir / CSV_NAME).read_text(encoding="ascii").split("\n")
    header = lines[0].split(",")
    body = lines[1:-1]  # the text after the last newline is empty or a torn row
    data = np.loadtxt(body, delimiter=",", ndmin=2) if body else np.empty((0, len(header)))
    series = {name: data[:, i].copy() for i, name in enumerate(header)}
    paths, r_min = {}, {}
    for tg in meta.get("targets", []):
        i = tg["index"]
        paths[tg["name"]] = np.column_stack([series[f"tgt{i}_x"], series[f"tgt{i}_y"]])
        r_min[tg["name"]] = float(tg["r_min_m"])
    return GroundTruth(series, paths, r_min, float(meta["physics_hz"]), meta)
