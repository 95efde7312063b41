"""The robust safety mode: what it adds to the paper's law to keep r_min on a real loop.

See docs/SAFETY.md for the reasoning. In short, on top of the paper's stages:
1. kept radii widened by the declared navigation and target uncertainty (`radii`);
2. the measured state and targets predicted forward over the measurement age (`predict`);
3. the kinematic filter (8) run on a slightly larger "plan" circle, with a minimum speed
   along the boundary while it is active (`keep_moving`), so the boat does not stall in
   the heading-unstable slow crawl;
4. the DSC time constant no shorter than a few sample periods (noise gain);
5. the dynamic-level guard of `guard.py` on (tau_x, tau_psi), on the guard circle.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

from usv_companion.control.barrier import FilterResult, TargetState
from usv_companion.model import VesselParams, VesselState, rk4_step
from usv_companion.schema import spec


@dataclass(frozen=True)
class SafetyConfig:
    """Which safety law runs, and the robust mode's settings."""

    mode: Literal["robust", "paper"] = spec(
        "robust",
        doc="`robust`: keeps r_min under sampling, delay, noise, saturation and mismatch "
        "(docs/SAFETY.md); `paper`: the law of the paper exactly as written",
    )
    nav_accuracy_m: float = spec(
        0.0, doc="1-sigma horizontal accuracy of the vessel's own position", unit="m", ge=0
    )
    confidence_sigmas: float = spec(
        3.0, doc="robust: uncertainty is covered out to this many sigmas", ge=0, le=6
    )
    guard_margin_m: float = spec(
        0.05, doc="robust: guard radius = r_min + uncertainty + this", unit="m", ge=0
    )
    plan_margin_m: float = spec(
        0.25, doc="robust: the kinematic filter hugs guard radius + this", unit="m", ge=0
    )
    guard_rate: float = spec(
        0.8, doc="robust: rate lambda of the dynamic guard (h'' + 2 lam h' + lam^2 h >= 0)",
        unit="1/s", gt=0, le=10,
    )  # fmt: skip
    boundary_speed_mps: float = spec(
        0.5, doc="robust: minimum speed along the boundary while the filter is active",
        unit="m/s", ge=0, le=3,
    )  # fmt: skip
    filter_periods: float = spec(
        2.0, doc="robust: DSC time constant at least this many sample periods", ge=0, le=50
    )
    predict_delay: bool = spec(
        True, doc="robust: predict the state and targets forward over the measurement age"
    )

    @property
    def robust(self) -> bool:
        return self.mode == "robust"


def radii(
    cfg: SafetyConfig, targets: Sequence[TargetState]
) -> tuple[list[TargetState], list[TargetState]]:
    """(guard targets, plan targets): r_min widened by uncertainty and the two margins."""
    guard, plan = [], []
    k, nav2 = cfg.confidence_sigmas, cfg.nav_accuracy_m**2
    for tg in targets:
        rho = tg.r_min + k * math.sqrt(nav2 + tg.sigma * tg.sigma) + cfg.guard_margin_m
        guard.append(tg._replace(r_min=rho))
        plan.append(tg._replace(r_min=rho + cfg.plan_margin_m))
    return guard, plan


def predict(
    p: VesselParams,
    s: VesselState,
    targets: Sequence[TargetState],
    tau: tuple[float, float],
    age: float,
) -> tuple[VesselState, list[TargetState]]:
    """State and targets `age` seconds after they were measured, under the held input."""
    if age <= 0:
        return s, list(targets)
    moved = [tg._replace(x=tg.x + tg.vx * age, y=tg.y + tg.vy * age) for tg in targets]
    return rk4_step(p, s, tau[0], tau[1], age), moved


def keep_moving(
    filt: FilterResult, nominal: tuple[float, float], speed: float
) -> tuple[float, float]:
    """The filtered NED velocity with at least `speed` along the barrier's level set.

    The added component is perpendicular to grad(B), so B-dot and the constraint (3b) are
    unchanged; its sense follows the unfiltered command's tangential part.
    """
    g = filt.grad_norm
    if not filt.active or g < 1e-12 or speed <= 0:
        return filt.vx, filt.vy
    tx, ty = -filt.gy / g, filt.gx / g
    if tx * nominal[0] + ty * nominal[1] < 0:
        tx, ty = -tx, -ty
    along = tx * filt.vx + ty * filt.vy
    if along >= speed:
        return filt.vx, filt.vy
    return filt.vx + (speed - along) * tx, filt.vy + (speed - along) * ty
