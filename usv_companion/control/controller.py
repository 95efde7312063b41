"""One control step: state, time and targets -> (tau_x, tau_psi) with diagnostics.

Stages, in the paper's order:
1. kinematic tracking (23)-(24) in NED, rotated to body frame by (33): `tracking_command`;
2. the safety filter (4)-(8) on the barrier (34): `barrier.safety_filter`;
3. the dynamic stage (56) with DSC estimates of u_c-dot, v_c-dot (57) and r_c integrated
   from r_c-dot: `dynamic_stage`;
4. the actuator limits of Sec. V.B and the thrust split: `allocation.actuate`.

The controller is pure: time and sample period are arguments, it reads no clock.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

from usv_companion.control.allocation import Actuation, actuate
from usv_companion.control.backup import (
    backup_circles,
    best,
    check,
    manoeuvre_input,
    manoeuvres,
    warm_up,
)
from usv_companion.control.barrier import FilterResult, TargetState, safety_filter, widened
from usv_companion.control.dsc import DscFilter
from usv_companion.control.gains import Gains
from usv_companion.control.gaps import merged
from usv_companion.control.guard import (
    actuator_halfplanes,
    enforce,
    guard_rows,
    through_lag,
)
from usv_companion.control.lookahead import detour
from usv_companion.control.robust import (
    SafetyConfig,
    heading_demand,
    heading_stage,
    is_outpaced,
    per_target_filter,
    predict,
    radii,
)
from usv_companion.control.trajectory import Trajectory, TrajectoryPoint
from usv_companion.model import VesselParams, VesselState, hydro_accel, ned_to_body

#: Closing gaps are looked for among this many targets nearest the boat.
_PAIRS_OF = 4

#: With a thruster lag, the guard's rows are asked of the thrust this many time constants
#: ahead under the held command (at least one period). Asked of the thrust one period
#: ahead, at 50 Hz a 0.3 s lag moves 7 % of the way: the rows turn infeasible whenever
#: they bind and the command bangs between the limits.
_LAG_REACH = 1.0

#: The guard looks at targets whose guard circle is within this distance (m).
_GUARD_HORIZON_M = 15.0


class StepResult(NamedTuple):
    """Everything one step computed. Forces in N, moments in N m, velocities body-frame.

    Robust mode only: `guard_active` when the dynamic guard changed the input,
    `guard_feasible` false when no input could meet it (the distance cannot be promised),
    `outpaced` when a target faster than the planned speed is bearing down inside its plan
    circle's reach; `backup` when the command is a backup manoeuvre's (`backup.py`), the
    nominal one having no checked escape after it; `trapped` when no manoeuvre is checked
    at all: outside the layer's guarantee, reported.
    """

    tau_x: float
    tau_psi: float
    tau_x_cmd: float
    tau_psi_cmd: float
    t_left: float
    t_right: float
    u_c: float
    v_c: float
    r_c: float
    ex: float
    ey: float
    safety: FilterResult
    guard_active: bool = False
    guard_feasible: bool = True
    outpaced: bool = False
    backup: bool = False
    trapped: bool = False


def tracking_command(
    gains: Gains, x: float, y: float, d: TrajectoryPoint
) -> tuple[float, float, float, float]:
    """Position errors x~, y~ and the NED velocity command of (23)-(24)."""
    ex, ey = x - d.x, y - d.y
    return ex, ey, -gains.kx * ex + d.vx, -gains.ky * ey + d.vy


def dynamic_stage(
    p: VesselParams,
    gains: Gains,
    s: VesselState,
    u_c: float,
    v_c: float,
    r_c: float,
    u_c_dot: float,
    v_c_dot: float,
) -> tuple[float, float, float]:
    """r_c-dot, tau_x and tau_psi of eq. (56), before saturation.

    (56) feeds back u - u_c, v - v_c, r - r_c and uses the DSC estimates of u_c-dot and
    v_c-dot as feedforward.
    """
    f_x, f_y, f_psi = hydro_accel(p, s.u, s.v, s.r)
    a_psi = p.a_psi
    r_c_dot = a_psi / p.a_y * (-gains.kv * (s.v - v_c) - f_y + v_c_dot) + f_psi
    tau_x = p.m11 * (-gains.ku * (s.u - u_c) - f_x + u_c_dot)
    tau_psi = p.m33 / a_psi * (-gains.kr * (s.r - r_c) - f_psi + r_c_dot)
    return r_c_dot, tau_x, tau_psi


class Controller:
    """The paper's relaxed-CBF / backstepping / DSC controller (Sections IV-V).

    `gains.filter_start`: "zero" starts the DSC estimates at 0 as the paper does; "command"
    starts them at the first command, so that engaging a moving boat gives no derivative kick.
    `safety`: None or mode "paper" runs the paper's law as written; mode "robust" adds the
    stages of `robust.py` and the dynamic guard of `guard.py`.
    """

    def __init__(
        self,
        params: VesselParams,
        gains: Gains,
        trajectory: Trajectory,
        safety: SafetyConfig | None = None,
    ) -> None:
        self.params = params
        self.gains = gains
        self.trajectory = trajectory
        self.safety = safety if safety is not None else SafetyConfig(mode="paper")
        self._halfplanes = actuator_halfplanes(params)
        self._family = manoeuvres(self.safety)
        if self.safety.robust and self.safety.backup:
            warm_up()
        self.reset()

    def reset(self) -> None:
        """Forget the filter states, r_c and the last input (on every engagement)."""
        self._u_hat: DscFilter | None = None
        self._v_hat: DscFilter | None = None
        self._r_c = 0.0
        self._thrust = (0.0, 0.0)  # (tau_x, tau_psi) the thrusters give, through their lag
        self._astern = False
        self._backup: int | None = None  # the manoeuvre checked to follow the last command

    def _start_filters(self, h: float, s: VesselState, first: float, second: float) -> None:
        """DSC channels: (u_c, v_c) for the paper's stage, (u_d, psi_d) for the robust one.

        The robust mode starts both at the first command whatever `filter_start` says (from
        zero, the first slope is the whole command over a period: a kick of the surge force
        at engagement), and filters the heading demand over at least `heading_filter_s`:
        its rate is the yaw-rate reference, and the heading of a velocity command made
        from quantised positions jitters by milliradians at every sample."""
        t_d = self.gains.t_d
        robust = self.safety.robust
        if robust:
            t_d = max(t_d, self.safety.filter_periods * h)
        start = self.gains.filter_start == "command" or robust
        self._u_hat = DscFilter(t_d, first if start else 0.0)
        t_psi = max(t_d, self.safety.heading_filter_s) if robust else t_d
        self._v_hat = DscFilter(t_psi, second if start else 0.0)
        self._r_c = s.r

    def step(
        self,
        t: float,
        s: VesselState,
        targets: Sequence[TargetState],
        h: float,
        age: float = 0.0,
    ) -> StepResult:
        """The command at time t (s) for state s measured `age` s ago; h (s) is the period
        until the next step."""
        g, cfg, p = self.gains, self.safety, self.params
        robust = cfg.robust
        lag = p.thruster_time_constant_s
        lag_weight = 1.0 - math.exp(-h / lag) if lag > 0 else 1.0
        reach_weight = 1.0 - math.exp(-max(h, lag * _LAG_REACH) / lag) if lag > 0 else 1.0
        if robust:
            if cfg.predict_delay:
                s, targets = predict(p, s, targets, self._thrust, age)
            circles = backup_circles(cfg, targets) if cfg.backup else []
            guard_targets, targets = radii(cfg, s, targets)
        d = self.trajectory.sample(t)
        ex, ey, cmd_vx, cmd_vy = tracking_command(g, s.x, s.y, d)
        if robust:
            ref = d
            if cfg.lookahead:  # the tracking follows the detour; ex, ey stay the plan's
                ref = detour(
                    d, s.x, s.y, guard_targets, cfg.lookahead_margin_m, cfg.lookahead_fillet_m,
                    cfg.lookahead_astern_s,
                )  # fmt: skip
                ex_r, ey_r, cmd_vx, cmd_vy = tracking_command(g, s.x, s.y, ref)
            else:
                ex_r, ey_r = ex, ey
            speed = math.hypot(cmd_vx, cmd_vy)
            if speed > cfg.max_speed_mps:
                cmd_vx, cmd_vy = (
                    cmd_vx * cfg.max_speed_mps / speed,
                    cmd_vy * cfg.max_speed_mps / speed,
                )
            gaps = merged(s.x, s.y, targets, cfg.min_gap_m, cfg.gap_horizon_s, _PAIRS_OF)
            filt = per_target_filter(
                s.x, s.y, ex_r, ey_r, (cmd_vx, cmd_vy), (ref.vx, ref.vy), targets, g, cfg, gaps
            )
            vx, vy = filt.vx, filt.vy
            prev = s.psi if self._v_hat is None else self._v_hat.value
            released = not filt.active and math.hypot(ex_r, ey_r) < cfg.astern_release_m
            psi_d, self._astern = heading_demand(
                prev, s.psi, vx, vy, self._astern, cfg, released
            )
            u_c, v_c = ned_to_body(s.psi, vx, vy)  # u_c: the command's bow component
        else:
            filt = safety_filter(
                s.x, s.y, ex, ey, cmd_vx, cmd_vy, d.vx, d.vy, widened(targets, cfg.paper_k_sigma),
                g.alpha, g.beta, g.k,
            )  # fmt: skip
            u_c, v_c = ned_to_body(s.psi, filt.vx, filt.vy)
        if self._u_hat is None or self._v_hat is None:
            self._start_filters(h, s, u_c, psi_d if robust else v_c)
            assert self._u_hat is not None and self._v_hat is not None
        u_c_dot = self._u_hat.update(u_c, h)
        r_c = self._r_c
        if robust:
            self._r_c = self._v_hat.update(psi_d, h)  # r_d, the rate of the heading demand
            accel = hydro_accel(p, s.u, s.v, s.r)  # shared with the guard
            tau_x_cmd, tau_psi_cmd = heading_stage(
                p, cfg, s, u_c, u_c_dot, psi_d, self._r_c, accel
            )
        else:
            v_c_dot = self._v_hat.update(v_c, h)
            r_c_dot, tau_x_cmd, tau_psi_cmd = dynamic_stage(
                p, g, s, u_c, v_c, r_c, u_c_dot, v_c_dot
            )
            self._r_c = r_c + h * r_c_dot
        act = actuate(p, tau_x_cmd, tau_psi_cmd)
        guard_active, feasible, outpaced = False, True, False
        if robust:
            rows = guard_rows(
                p, s, guard_targets, cfg.guard_rate, _GUARD_HORIZON_M, accel,
                cfg.guard_lookahead_s,
            )  # fmt: skip
            if rows:
                z_now = (self._thrust[0] / p.tau_x_max_n, self._thrust[1] / p.tau_psi_max_nm)
                rows = through_lag(rows, z_now, reach_weight)
                gr = enforce(p, self._halfplanes, act.tau_x, act.tau_psi, rows)
                guard_active, feasible = gr.active, gr.feasible
                if gr.active:
                    act = actuate(p, gr.tau_x, gr.tau_psi)
            outpaced = is_outpaced(s, targets, math.hypot(d.vx, d.vy))
        backup = trapped = False
        if robust and circles:
            act, backup, trapped = self._gatekeeper(s, circles, act, h)
        self._thrust = (  # the exact first-order lag over one period, in (tau_x, tau_psi)
            act.tau_x + (self._thrust[0] - act.tau_x) * (1.0 - lag_weight),
            act.tau_psi + (self._thrust[1] - act.tau_psi) * (1.0 - lag_weight),
        )
        return StepResult(
            act.tau_x, act.tau_psi, tau_x_cmd, tau_psi_cmd, act.t_left, act.t_right,
            u_c, v_c, r_c, ex, ey, filt, guard_active, feasible, outpaced, backup, trapped,
        )  # fmt: skip

    def _gatekeeper(
        self, s: VesselState, circles: Sequence[TargetState], act: Actuation, h: float
    ) -> tuple[Actuation, bool, bool]:
        """(actuation, backup, trapped): `act` if a manoeuvre is checked, with
        `backup_accept_m` to spare, after holding it for h; else the manoeuvre committed to
        at the last step, re-checked from here, or one checked from here if it no longer
        is (`trapped` when none is: the committed one is flown). Every step is checked: a
        margin is not Lipschitz in the input of one period (the check's early stop and
        sampling move it by up to a metre), so no step may lean on the last one's."""
        p, cfg, fam = self.params, self.safety, self._family
        lead = (act.tau_x, act.tau_psi, h)
        found = best(p, cfg, s, self._thrust, circles, fam, lead, cfg.backup_accept_m)
        if found.margin >= cfg.backup_accept_m:
            self._backup = found.index
            return act, False, False
        j = self._backup
        if j is None or check(p, cfg, s, self._thrust, circles, fam[j]) < 0.0:
            again = best(p, cfg, s, self._thrust, circles, fam)
            if j is None or again.margin >= 0.0:
                j = self._backup = again.index
            trapped = again.margin < 0.0
        else:
            trapped = False
        return manoeuvre_input(p, cfg, fam[j], s), True, trapped
