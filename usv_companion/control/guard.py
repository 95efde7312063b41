"""The dynamic-level safety guard: a second-order (exponential) barrier on the distance to
each target, enforced on (tau_x, tau_psi) in closed form together with the actuator limits.

The paper's barrier (34) acts on the velocity command; the boat's velocity lags that
command, so its guarantee does not survive sampling, delay and saturation. Here the
distance itself is constrained. For a target at p0 moving at constant velocity, with
h = ||p - p0|| - rho and e the unit vector from the target to the boat,

    h-dot  = e . (p-dot - p0-dot)
    h-ddot = e . p-ddot + (||p-dot - p0-dot||^2 - h-dot^2) / ||p - p0||,
    p-ddot = R(psi) [u-dot - v r, v-dot + u r]                     (from eq. 15)

and u-dot = f_x + tau_x / m11, v-dot = f_y + a_y tau_psi / m33 (eqs. 18-20), so h-ddot is
affine in the inputs. The guard keeps h-ddot + 2 lam h-dot + lam^2 h >= 0, which makes
h >= 0 forward invariant while the condition is feasible. Each target gives one row
a . tau >= c; the closest input (in limit-normalised units) to the nominal one that meets
every row inside the actuator polygon is found exactly by `halfplanes.closest_point`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

from usv_companion.control.barrier import TargetState
from usv_companion.control.halfplanes import closest_point, least_relaxed
from usv_companion.model import VesselParams, VesselState, hydro_accel

#: Ahead faster than this (m/s), the guard judges the yaw moment ahead as it does astern.
_FAST_AHEAD_MPS = 3.0

#: A linear constraint a_x * z_x + a_psi * z_psi >= c in limit-normalised inputs.
Row = tuple[float, float, float]


class GuardResult(NamedTuple):
    """The guarded inputs and whether the guard changed them (or could not be met)."""

    tau_x: float
    tau_psi: float
    active: bool
    feasible: bool


def actuator_halfplanes(p: VesselParams) -> tuple[tuple[float, float], ...]:
    """The reachable (tau_x, tau_psi) set, normalised by the paper's limits, as n . z <= 1.

    The box |tau_x| <= tau_x_max, |tau_psi| <= tau_psi_max intersected with the thruster
    diamond |tau_x|/2 + |tau_psi|/b <= thruster_max.
    """
    sx, sp = p.tau_x_max_n, p.tau_psi_max_nm
    t = p.thruster_max_n
    dx, dp = sx / (2.0 * t), sp / (p.thruster_separation_m * t)
    return (
        (1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0),
        (dx, dp), (dx, -dp), (-dx, dp), (-dx, -dp),
    )  # fmt: skip


def _input_gains(p: VesselParams) -> tuple[float, float, float]:
    """(k_x, k_y, k_r): u-dot per unit z_x, v-dot and r-dot per unit z_psi (eqs. 18-20)."""
    return (
        p.tau_x_max_n / p.m11,
        p.a_y * p.tau_psi_max_nm / p.m33,
        p.a_psi * p.tau_psi_max_nm / p.m33,
    )


def _hull_acceleration(
    p: VesselParams, s: VesselState, accel: tuple[float, float, float]
) -> list[tuple[float, float]]:
    """p-ddot (NED) under a held input, affine in the normalised input z: [free part,
    per z_x, per z_psi]. p-ddot = R(psi) [u-dot - v r, v-dot + u r] (eq. 15)."""
    f_x, f_y, _ = accel
    kx, ky, _ = _input_gains(p)
    c, sn = math.cos(s.psi), math.sin(s.psi)
    body = ((f_x - s.v * s.r, f_y + s.u * s.r), (kx, 0.0), (0.0, ky))
    return [(bx * c - by * sn, bx * sn + by * c) for bx, by in body]


def _yaw_moment_jerk(p: VesselParams, s: VesselState) -> tuple[float, float]:
    """What a unit z_psi adds to p-dddot (NED) under a held input.

    p-dddot = R(psi) (r S a_b + a_b-dot), S the quarter turn, a_b = [u-dot - v r,
    v-dot + u r]; z_psi gives v-dot += k_y and r-dot += k_r, so a_b-dot gains
    [J f_x . w - k_y r - v k_r, J f_y . w + u k_r] with w = (0, k_y, k_r), and r S a_b
    gains r [-k_y, 0]. J f . w, the derivative of (18)-(19) along w, is taken by central
    differences of the one copy of the model.
    """
    _, ky, kr = _input_gains(p)
    eps = 1e-3
    hi = hydro_accel(p, s.u, s.v + eps * ky, s.r + eps * kr)
    lo = hydro_accel(p, s.u, s.v - eps * ky, s.r - eps * kr)
    bx = (hi[0] - lo[0]) / (2 * eps) - 2.0 * ky * s.r - s.v * kr
    by = (hi[1] - lo[1]) / (2 * eps) + s.u * kr
    c, sn = math.cos(s.psi), math.sin(s.psi)
    return bx * c - by * sn, bx * sn + by * c


def guard_rows(
    p: VesselParams,
    s: VesselState,
    targets: Sequence[TargetState],
    lam: float,
    horizon_m: float,
    accel: tuple[float, float, float] | None = None,
    lookahead_s: float = 0.0,
) -> list[Row]:
    """One constraint row per target whose guard radius (its r_min) is within reach.

    The row is psi = h'' + 2 lam h' + lam^2 h >= 0, affine in the input. Going astern or
    fast ahead, the yaw moment's part of it is judged `lookahead_s` ahead (psi +
    lookahead_s psi-dot under the held input, to first order). A yaw moment sways the hull
    and starts a turn, and a turning hull accelerates sideways by u r. Astern the two push
    opposite ways and within tenths of a second the turn wins (three times the direct
    sway after 0.3 s at 5 m/s); fast ahead the turn is most of what the moment does. Slow
    ahead (below `_FAST_AHEAD_MPS`) they push the same way, the turn adds at most 1.7
    times the direct sway, and the instantaneous row is kept.

    A target is left out when h + 2 min(h-dot, 0) / lam, its distance beyond the radius
    less what closing for 2 / lam seconds eats, exceeds `horizon_m`: its row cannot bind.
    `accel` is (f_x, f_y, f_psi) of (18)-(20) at s, when the caller has it already.
    """
    c, sn = math.cos(s.psi), math.sin(s.psi)
    vn, ve = s.u * c - s.v * sn, s.u * sn + s.v * c
    accel = accel if accel is not None else hydro_accel(p, s.u, s.v, s.r)
    ahead = lookahead_s if s.u < 0 or s.u > _FAST_AHEAD_MPS else 0.0
    p2 = _hull_acceleration(p, s, accel)
    jx, jy = _yaw_moment_jerk(p, s) if ahead > 0 else (0.0, 0.0)
    rows: list[Row] = []
    for tg in targets:
        dx, dy = s.x - tg.x, s.y - tg.y
        d = math.hypot(dx, dy)
        if d < 1e-9:
            continue
        h = d - tg.radius
        ex, ey = dx / d, dy / d
        rvx, rvy = vn - tg.vx, ve - tg.vy
        hdot = ex * rvx + ey * rvy
        if h + 2.0 * min(hdot, 0.0) / lam > horizon_m:
            continue
        curvature = (rvx * rvx + rvy * rvy - hdot * hdot) / d
        free = ex * p2[0][0] + ey * p2[0][1] + curvature
        a_x = ex * p2[1][0] + ey * p2[1][1]
        a_psi = ex * p2[2][0] + ey * p2[2][1]
        if ahead > 0:  # the yaw moment's part of psi-dot: h''' + 2 lam h''
            ax, ay = p2[2]
            edx, edy = (rvx - ex * hdot) / d, (rvy - ey * hdot) / d  # e-dot
            h3 = edx * ax + edy * ay + ex * jx + ey * jy
            h3 += 2.0 * (rvx * ax + rvy * ay - hdot * a_psi) / d
            a_psi += ahead * (h3 + 2.0 * lam * a_psi)
        rows.append((a_x, a_psi, -(free + 2.0 * lam * hdot + lam * lam * h)))
    return rows


def through_lag(rows: Sequence[Row], z_actual: tuple[float, float], w: float) -> list[Row]:
    """The rows as constraints on the command when thrust follows it through a first-order
    lag T: held for t seconds, the command z_cmd moves the thrust from z_actual to
    z_actual + w (z_cmd - z_actual), w = 1 - e^(-t/T), and that thrust must meet each row."""
    if w >= 1.0:
        return list(rows)
    return [(w * a, w * b, c - (1.0 - w) * (a * z_actual[0] + b * z_actual[1])) for a, b, c in rows]


def enforce(
    p: VesselParams,
    halfplanes: Sequence[tuple[float, float]],
    tau_x: float,
    tau_psi: float,
    rows: Sequence[Row],
) -> GuardResult:
    """The input closest to (tau_x, tau_psi) that meets every row within the actuator set.

    Distances are measured in units of the paper's limits. When no input meets every row
    (targets on both sides along the bow), every row is relaxed by the same smallest
    amount that makes them compatible: the least violating input, not a corner.
    """
    sx, sp = p.tau_x_max_n, p.tau_psi_max_nm
    z = (tau_x / sx, tau_psi / sp)
    if all(a * z[0] + b * z[1] >= c for a, b, c in rows):
        return GuardResult(tau_x, tau_psi, False, True)
    need = [(-a, -b, -c) for a, b, c in rows]
    box = [(a, b, 1.0) for a, b in halfplanes]
    q = closest_point(z, box + need)
    if q is not None:
        return GuardResult(q[0] * sx, q[1] * sp, True, True)
    found = least_relaxed(z, box, need, 1e3)
    q = found[0] if found is not None else z
    return GuardResult(q[0] * sx, q[1] * sp, True, False)
