"""Lock-step offline simulation: the plant (15) integrated with RK4 at `physics_hz`, the
controller sampled at `rate_hz` with its output held (zero-order hold) between samples.

Deterministic: no clock is read except to time the controller steps.
"""

from __future__ import annotations

import math
import random
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from usv_companion.control.allocation import combine
from usv_companion.control.barrier import TargetState
from usv_companion.control.controller import Controller
from usv_companion.control.targets import PlannedTarget, TrackingRule
from usv_companion.model import VesselParams, VesselState, derivative, rk4_step
from usv_companion.simulation.realism import RealismConfig, ThrusterLag, noisy_state
from usv_companion.simulation.reports import SlottedReports, TargetReports

#: Columns of the control-rate time series, in order.
COLUMNS = (
    "t", "x", "y", "psi", "u", "v", "r", "x_d", "y_d", "tracking_error",
    "tau_x", "tau_psi", "tau_x_cmd", "tau_psi_cmd", "u_dot", "v_dot", "r_dot",
    "u_c", "v_c", "r_c", "filter_active", "B", "I", "J", "multiplier", "nearest_distance",
    "guard_active", "guard_infeasible", "outpaced", "backup", "trapped",
)  # fmt: skip


#: Columns that must stay finite for a run to count as finite (state, commands, error);
#: diagnostics such as the multiplier of (41) or the distance with no target may be inf.
_PHYSICAL = [COLUMNS.index(c) for c in (
    "x", "y", "psi", "u", "v", "r", "tracking_error", "tau_x", "tau_psi", "u_c", "v_c", "r_c",
)]  # fmt: skip


@dataclass
class SimResult:
    """The time series of a run (control rate) and ground-truth figures (physics rate)."""

    series: dict[str, np.ndarray]
    target_paths: dict[str, np.ndarray]
    r_min: dict[str, float]
    min_distance: float
    min_clearance: float
    rate_hz: float
    physics_hz: float
    duration_s: float
    wall_time_s: float
    step_ns: np.ndarray
    finite: bool
    limits: dict[str, float] = field(default_factory=dict)
    first_inside_s: float | None = None


def substeps(physics_hz: float, rate_hz: float) -> int:
    """Physics steps per control period; ValueError unless physics_hz is a whole multiple
    of (and not below) rate_hz."""
    ratio = physics_hz / rate_hz if rate_hz > 0 else 0.0
    sub = round(ratio)
    if sub < 1 or abs(ratio - sub) > 1e-9:
        raise ValueError(
            f"physics_hz {physics_hz:g} is not a whole multiple of the controller rate "
            f"{rate_hz:g} Hz"
        )
    return sub


def simulate(
    plant: VesselParams,
    controller: Controller,
    initial: VesselState,
    targets: Sequence[PlannedTarget],
    duration_s: float,
    rate_hz: float,
    physics_hz: float = 1000.0,
    realism: RealismConfig | None = None,
    seed: int = 0,
    reports: TargetReports | None = None,
    tracking: TrackingRule | None = None,
) -> SimResult:
    """Run the closed loop for `duration_s`.

    With `realism`, the plant is the controller's model scaled by the mismatch, thrust
    follows the command through the thruster lag, and the controller sees the state and
    target reports `sensor_delay_s` late (told as the measurement age), with noise, and
    loses whole samples at the packet-loss rate (it then reuses the last one, older).
    With `reports` in slots, the targets are those of `SlottedReports` (predicted by a
    target table with the uncertainty rule `tracking`) at the measurement's time.
    """
    sub = substeps(physics_hz, rate_hz)
    cfg = realism or RealismConfig()
    plant = cfg.plant(plant)
    rng = random.Random(seed)
    lag = ThrusterLag(cfg.thruster_lag_s)
    delay_steps = round(cfg.sensor_delay_s * physics_hz)
    history: deque[VesselState] = deque(maxlen=delay_steps + 1)
    h_phys = 1.0 / physics_hz
    h_ctrl = sub * h_phys
    n_ctrl = math.floor(duration_s * rate_hz + 1e-9)
    rows = np.empty((n_ctrl, len(COLUMNS)))
    paths = {tg.name: np.empty((n_ctrl, 2)) for tg in targets}
    step_ns = np.empty(n_ctrl, dtype=np.int64)
    s = initial
    history.append(s)
    seen: tuple[VesselState, list[TargetState]] | None = None
    age = 0.0
    min_dist = math.inf
    min_clear = math.inf
    first_inside: float | None = None
    finite = True
    wall0 = time.perf_counter()
    traj = controller.trajectory
    n_done = 0
    feed = None
    if reports is not None and reports.slotted:
        feed = SlottedReports(reports, targets, tracking or TrackingRule())
    for n in range(n_ctrl):
        t = n * h_ctrl
        true_targets = [tg.state(t) for tg in targets]
        if seen is None or rng.random() >= cfg.packet_loss:
            t_meas = t - delay_steps * h_phys
            if feed is not None:
                told = feed.seen(t_meas)
            else:
                told = [tg.reported(t_meas) for tg in targets]
            seen = (noisy_state(cfg, history[0], rng), told)
            age = delay_steps * h_phys
        t0 = time.perf_counter_ns()
        out = controller.step(t, seen[0], seen[1], h_ctrl, age)
        step_ns[n] = time.perf_counter_ns() - t0
        age += h_ctrl
        acc = derivative(plant, s, out.tau_x, out.tau_psi)
        d = traj.sample(t)
        nearest = min((math.hypot(s.x - tg.x, s.y - tg.y) for tg in true_targets), default=math.inf)
        f = out.safety
        rows[n] = (
            t, s.x, s.y, s.psi, s.u, s.v, s.r, d.x, d.y, math.hypot(out.ex, out.ey),
            out.tau_x, out.tau_psi, out.tau_x_cmd, out.tau_psi_cmd, acc.u, acc.v, acc.r,
            out.u_c, out.v_c, out.r_c, float(f.active), f.B, f.I, f.J, f.multiplier, nearest,
            float(out.guard_active), float(not out.guard_feasible), float(out.outpaced),
            float(out.backup), float(out.trapped),
        )  # fmt: skip
        for tg, st in zip(targets, true_targets, strict=True):
            paths[tg.name][n] = (st.x, st.y)
        for k in range(sub):
            tk = t + k * h_phys
            for tg in targets:
                p = tg.motion.sample(tk)
                dist = math.hypot(s.x - p.x, s.y - p.y)
                min_dist = min(min_dist, dist)
                min_clear = min(min_clear, dist - tg.r_min)
                if first_inside is None and dist < tg.r_min:
                    first_inside = tk
            tau_x, tau_psi = combine(plant, *lag.update(out.t_left, out.t_right, h_phys))
            s = rk4_step(plant, s, tau_x, tau_psi, h_phys)
            history.append(s)
        n_done = n + 1
        if not all(math.isfinite(v) for v in s) or abs(s.u) > 1e3:
            finite = False
            break
    series = {name: rows[:n_done, i].copy() for i, name in enumerate(COLUMNS)}
    return SimResult(
        series=series,
        target_paths={k: v[:n_done].copy() for k, v in paths.items()},
        r_min={tg.name: tg.r_min for tg in targets},
        min_distance=min_dist,
        min_clearance=min_clear,
        rate_hz=rate_hz,
        physics_hz=physics_hz,
        duration_s=duration_s,
        wall_time_s=time.perf_counter() - wall0,
        step_ns=step_ns[:n_done],
        finite=finite and bool(np.all(np.isfinite(rows[:n_done, _PHYSICAL]))),
        limits={"tau_x": plant.tau_x_max_n, "tau_psi": plant.tau_psi_max_nm},
        first_inside_s=first_inside,
    )
