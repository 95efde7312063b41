"""The relaxed control barrier function (34)-(35), (38) and the analytic safety filter (4)-(8).

Frames: every vector here is world-frame NED. The paper writes the filter in the body
frame, L_gB = grad(B)^T g(psi); since g(psi) is a rotation, ||L_gB|| = ||grad(B)|| and
projecting the world-frame velocity command is the same as projecting u_t = [u_t, v_t].

Several targets share one barrier: the reciprocal terms of (34) are summed, so there is
still one constraint (3b) and the same closed form (8).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

#: Below this |D| = | ||x0~||^(1/k) - r_min^(1/k) | the reciprocal term is evaluated at -this.
_D_FLOOR = 1e-9


class TargetState(NamedTuple):
    """A target at one instant: NED position (m), NED velocity (m/s), the radius kept from
    its centre (m).

    As the world reports it, `radius` is the target's stand-off r_min and `sigma` (m) the
    1-sigma uncertainty of the position. Only the controller widens the radius: the paper's
    law by `safety.paper_k_sigma` sigma (`widened`), the robust mode by its own rule
    (`robust.radii`).
    """

    x: float
    y: float
    vx: float
    vy: float
    radius: float
    sigma: float = 0.0

    def with_radius(self, radius: float) -> TargetState:
        """This target with `radius` (what `_replace(radius=...)` gives, a few times faster:
        a step widens every target's radius two or three times)."""
        return TargetState(self.x, self.y, self.vx, self.vy, radius, self.sigma)

    def moved(self, dt: float) -> TargetState:
        """This target `dt` seconds on at its constant velocity."""
        return TargetState(
            self.x + self.vx * dt, self.y + self.vy * dt, self.vx, self.vy, self.radius, self.sigma
        )


def widened(targets: Sequence[TargetState], k_sigma: float) -> list[TargetState]:
    """The paper's law with uncertain targets: each radius grown by k_sigma sigma."""
    if k_sigma == 0.0:
        return list(targets)
    return [tg.with_radius(tg.radius + k_sigma * tg.sigma) for tg in targets]


class FilterResult(NamedTuple):
    """The safety filter's world-frame command and the diagnostics of (4), (7), (8), (41)."""

    vx: float
    vy: float
    B: float
    I: float  # noqa: E741 - the paper's name
    J: float
    active: bool
    multiplier: float
    grad_norm: float
    gx: float = 0.0
    gy: float = 0.0


def reciprocal_term(dist: float, r_min: float, k: float) -> tuple[float, float]:
    """One target's term of (34) and its gradient factor from (35).

    Returns (0.5 / D, c) with D = dist^(1/k) - r_min^(1/k), so that
    dB/dx0~ = c * x0~ (eq. 35). Inside the circle (D < 0) the formula is continued as
    written: the term is negative, which makes J negative and the filter push outward.
    """
    inv_k = 1.0 / k
    dist = max(dist, 1e-6)  # a target on the boat: the gradient's direction is arbitrary
    d = dist**inv_k - r_min**inv_k
    if abs(d) < _D_FLOOR:
        d = -_D_FLOOR
    return 0.5 / d, -(dist ** (inv_k - 2.0)) / (2.0 * k * d * d)


def target_gradient(
    x: float, y: float, tg: TargetState, k: float
) -> tuple[float, float, float, float]:
    """One target's term of (34), its gradient dB/dx0~ (35), and dB/dx0~ . xdot_0."""
    dx, dy = x - tg.x, y - tg.y
    term, c = reciprocal_term(math.hypot(dx, dy), tg.radius, k)
    return term, c * dx, c * dy, c * (dx * tg.vx + dy * tg.vy)


def barrier(
    ex: float, ey: float, x: float, y: float, targets: Sequence[TargetState], k: float
) -> float:
    """B of eq. (34), reciprocal terms summed over the targets; (ex, ey) = x~ = x - x_d."""
    total = 0.5 * (ex * ex + ey * ey)
    for tg in targets:
        total += reciprocal_term(math.hypot(x - tg.x, y - tg.y), tg.radius, k)[0]
    return total


def safety_filter(
    x: float,
    y: float,
    ex: float,
    ey: float,
    cmd_vx: float,
    cmd_vy: float,
    vd_x: float,
    vd_y: float,
    targets: Sequence[TargetState],
    alpha: float,
    beta: float,
    k: float,
) -> FilterResult:
    """The closed-form solution (8) of the QP (3) with f = 0 and g(psi) of (37).

    (x, y): position; (ex, ey) = x~; (cmd_vx, cmd_vy) = g(psi) u_t, the tracking command of
    (23)-(24); (vd_x, vd_y) = xdot_d. Constraint (3b) is taken as <=, which the I > J branch
    meets with equality. Where grad(B) = 0 while I > J (Remark 1 fails for (34): two
    symmetric targets), no velocity changes B-dot and the command is zero.
    """
    b = 0.5 * (ex * ex + ey * ey)
    gx, gy = ex, ey  # dB/dx~ (38) + sum of dB/dx0~ (35)
    target_term = 0.0  # sum of dB/dx0~ . xdot_0
    for tg in targets:
        term, tgx, tgy, tdot = target_gradient(x, y, tg, k)
        b += term
        gx += tgx
        gy += tgy
        target_term += tdot
    i_val = gx * cmd_vx + gy * cmd_vy - (ex * vd_x + ey * vd_y) - target_term
    j_val = alpha * b + beta
    g2 = gx * gx + gy * gy
    if i_val <= j_val:
        return FilterResult(cmd_vx, cmd_vy, b, i_val, j_val, False, 0.0, math.sqrt(g2), gx, gy)
    if g2 < 1e-18:
        return FilterResult(0.0, 0.0, b, i_val, j_val, True, math.inf, 0.0, gx, gy)
    scale = (i_val - j_val) / g2
    return FilterResult(
        cmd_vx - scale * gx,
        cmd_vy - scale * gy,
        b,
        i_val,
        j_val,
        True,
        2.0 * scale,
        math.sqrt(g2),
        gx,
        gy,
    )
