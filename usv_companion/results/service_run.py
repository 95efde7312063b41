"""A service run as a `SimResult`: what `sim` draws and summarises, from the run's own records.

From `controller.csv`: the state, the plan, the commands and the filter's internals at each
control sample, and the controller step times. Not in the CSV, so made here:

- the targets at each sample, as the service saw them: the tlog's received heartbeats,
  autopilot version and target reports fed in order, on the service's clock of their
  stamps (`RunClock`; one stamped at a sample's own instant only if the tlog has it before
  the first message sent at that instant, the step's), into the target table of a fresh
  session of the run's mission (`assemble.session`), which predicts each one to the time
  of the sample's state, as the session does (`TargetTable.interest_view`, `others`);
  planned targets from their motion;
- the accelerations u_dot, v_dot, r_dot: the model's (`model.derivative`) at the sample's
  state and applied tau, as `sim` records them.

`min_distance_m` is the smallest `nearest_distance` of the CSV (the controller's own figure:
centre to centre, at the control samples, to the targets as it predicted them), not a
ground truth; `min_clearance_m` subtracts the r_min of the target nearest at that sample.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from usv_companion import assemble
from usv_companion.model import VesselParams, VesselState, derivative
from usv_companion.results.folder import TO_SERVICE, RunFolder, RunFolderError
from usv_companion.simulation.offline import COLUMNS, SimResult

#: What the session's target feed needs: the autopilot's id, its version (the AIS velocity
#: unit) and the reports. Not the state, on which the session would step the controller.
_FEED = ("HEARTBEAT", "AUTOPILOT_VERSION", "AIS_VESSEL", "FOLLOW_TARGET")
#: Columns that must stay finite for the run to count as finite.
_PHYSICAL = ("x", "y", "psi", "u", "v", "r", "tracking_error", "tau_x", "tau_psi")


def accelerations(vehicle: VesselParams, s: dict[str, np.ndarray]) -> np.ndarray:
    """(n, 3) model accelerations u_dot, v_dot, r_dot at each sample's state and tau."""
    cols = ("x", "y", "psi", "u", "v", "r")
    rows = [
        derivative(vehicle, VesselState(*(float(s[c][i]) for c in cols)),
                   float(s["tau_x"][i]), float(s["tau_psi"][i]))[3:]
        for i in range(len(s["t"]))
    ]  # fmt: skip
    return np.array(rows, dtype=float).reshape(-1, 3)


def target_tracks(run: RunFolder) -> tuple[dict[str, np.ndarray], dict[str, float]]:
    """Each target's (n, 2) NED position at the samples (NaN before its first report), and
    its r_min; see the module docstring."""
    t = run.samples["t"]
    session = assemble.session(run.mission)
    paths: dict[str, np.ndarray] = {}
    r_min: dict[str, float] = {}

    def put(name: str, i: int, x: float, y: float, r: float) -> None:
        if name not in paths:
            paths[name] = np.full((len(t), 2), math.nan)
            r_min[name] = r
        paths[name][i] = (x, y)

    # as `Session._control`: the targets at the time of the state, `age` before the sample
    age = run.samples["state_age_s"] + session.settings.state_latency_s
    for tg in session.settings.planned:
        for i, ti in enumerate(t):
            p = tg.motion.sample(float(ti - age[i]))
            put(tg.name, i, p.x, p.y, tg.r_min)
    records = run.tlog.records
    # a report stamped at a step's own instant came before the step if it is in the tlog
    # before the first message sent at that instant (the step's)
    first_sent: dict[int, int] = {}
    for j, r in enumerate(records):
        if r.direction != TO_SERVICE:
            first_sent.setdefault(r.stamp_us, j)
    received = [
        (j, r) for j, r in enumerate(records)
        if r.direction == TO_SERVICE and r.msg.get_type() in _FEED
    ]  # fmt: skip
    clock, k = run.clock, 0
    table = session.targets
    for i, ti in enumerate(t):
        if clock is None:
            break
        stamp = clock.stamp_us(float(ti))
        before = first_sent.get(stamp, len(records))
        while k < len(received) and (
            received[k][1].stamp_us < stamp
            or (received[k][1].stamp_us == stamp and received[k][0] < before)
        ):
            r = received[k][1]
            session.receive(r.msg, clock.service_s(r.stamp_us))
            k += 1
        then = clock.service_s(stamp) - float(age[i])
        views = [table.interest_view(j, then) for j in table.interests]
        for v in [*views, *table.others(then)]:
            if v is not None:
                put(v.name, i, v.state.x, v.state.y, v.state.radius)
    return paths, r_min


def _min_clearance(near: np.ndarray, paths: dict[str, np.ndarray], r_min: dict[str, float],
                   s: dict[str, np.ndarray], fallback_r: float) -> float:  # fmt: skip
    """Smallest nearest_distance minus the r_min of the target nearest at that sample
    (`fallback_r` where no target's position is known)."""
    r = np.full(len(near), fallback_r)
    if paths:
        names = list(paths)
        d = np.array([np.hypot(s["x"] - paths[n][:, 0], s["y"] - paths[n][:, 1]) for n in names])
        known = np.isfinite(d).any(axis=0)
        nearest = np.argmin(np.where(np.isfinite(d), d, np.inf), axis=0)
        r = np.where(known, np.array([r_min[n] for n in names])[nearest], r)
    c = near - r
    c = c[np.isfinite(c)]
    return float(c.min()) if len(c) else math.inf


def run_result(run: RunFolder) -> SimResult:
    """The run as `sim` would have returned it (module docstring); RunFolderError for a run
    that never engaged."""
    if not run.engaged:
        raise RunFolderError(
            f"{run.path}: the service never engaged ({run.path.name}/controller.csv has no rows)"
        )
    m = run.mission
    ctrl = run.samples
    acc = accelerations(m.vehicle, ctrl)
    made = {"u_dot": acc[:, 0], "v_dot": acc[:, 1], "r_dot": acc[:, 2]}
    # a column of `sim` that this run's CSV does not have (an older service) is NaN
    unknown = np.full(len(ctrl["t"]), math.nan)
    series = {c: made[c] if c in made else ctrl.get(c, unknown) for c in COLUMNS}
    paths, r_min = target_tracks(run)
    near = ctrl["nearest_distance"]
    finite_near = near[np.isfinite(near)]
    rate = assemble.rates(m).control_hz
    return SimResult(
        series=series,
        target_paths=paths,
        r_min=r_min,
        min_distance=float(finite_near.min()) if len(finite_near) else math.inf,
        min_clearance=_min_clearance(
            near, paths, r_min, ctrl, min((tg.r_min_m for tg in m.targets), default=math.inf)
        ),
        rate_hz=rate,
        physics_hz=math.nan,
        duration_s=float(ctrl["t"][-1]) + 1.0 / rate,
        wall_time_s=math.nan,
        step_ns=ctrl["step_ns"],
        finite=bool(all(np.all(np.isfinite(ctrl[c])) for c in _PHYSICAL)),
        limits={"tau_x": m.vehicle.tau_x_max_n, "tau_psi": m.vehicle.tau_psi_max_nm},
    )


def run_facts(run: RunFolder) -> dict[str, Any]:
    """What the report adds to `sim`'s summary: where it came from and what was cut."""
    stamps = [r.stamp_us for r in run.tlog.records]
    return {
        "source": "service run records (controller.csv, mavlink.tlog, mission.yaml)",
        "run_dir": str(run.path),
        "samples": len(run.samples["t"]),
        "tlog_messages": len(run.tlog.records),
        "tlog_span_s": round((stamps[-1] - stamps[0]) * 1e-6, 3) if stamps else 0.0,
        "physics_hz": None,
        "wall_time_s": None,
        "notes": list(run.notes),
    }
