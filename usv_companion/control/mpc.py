"""The MPC-CBF baseline of Section VI (eqs. 60-66), in CasADi with IPOPT.

Every Ts = 0.2 s it solves, over N = 10 steps,

    min  sum_{n=1..N} (x_n - x_ref,n)^T Q (x_n - x_ref,n) + sum_{n=0..N-1} u_n^T R u_n   (61a, 62)
    s.t. x_{n+1} = F(x_n, u_n)                          (61b: one RK4 step of (15) over Ts)
         x_min <= x_n <= x_max, u_min <= u_n <= u_max   (61c, 61e with X_f = X; bounds 65)
         x_0 = the measured state                       (61d)
         h_j(x_{n+1}) - h_j(x_n) >= -gamma h_j(x_n)     (61f, 66; one row per target j)

with Q, R of (63), gamma = 0.4 and h_j = ||p_n - p_j,n||^2 - r_min,j^2, the target j
predicted at constant velocity: p_j,n = p_j + n Ts v_j. The first input is held until the
next solve; the simulator may call `step` more often.

Choices the paper leaves open (see /work/shared/PAPER-NOTES.md):
- the reference state at step n is (x_d, y_d, heading of xdot_d, ||xdot_d||, 0, 0) at
  t + n Ts; the heading reference is unwrapped to the branch nearest the boat's heading;
- the heading box of (65a), [-pi/4, 3pi/4], is the plan heading pi/4 of Cases A and B
  +- pi/2: it is applied as reference heading +- `heading_band` so that other plans work;
- the cost runs over states 1..N and inputs 0..N-1; the terminal set is the state box;
- the prediction model is `model.rk4_step` with CasADi's cos/sin (forward Euler at
  Ts = 0.2 s makes the first CBF row independent of the input: infeasible solves);
- a failed solve falls back on the previous plan shifted by one step;
- inputs are scaled by their bounds inside the NLP (the same problem, better conditioned).

CasADi is an optional extra (`pip install -e ".[mpc]"`), imported when a controller is built.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

from usv_companion.control.allocation import actuate
from usv_companion.control.barrier import FilterResult, TargetState
from usv_companion.control.controller import StepResult
from usv_companion.control.trajectory import Trajectory
from usv_companion.model import VesselParams, VesselState, body_to_ned, rk4_step, wrap_angle

#: A multiplier of a CBF row above this (in cost units) counts as an active constraint.
_ACTIVE_MULTIPLIER = 1e-3


@dataclass(frozen=True)
class MpcSettings:
    """Parameters of the MPC-CBF; defaults are the paper's.

    ts: sample time of (60) (s); horizon: N; q, r: the diagonals of Q (63a), R (63b) on
    [x, y, psi, u, v, r] errors and [tau_x, tau_psi]; gamma: of (61f); xy_box_m, the
    half-width of the position box, heading_band, the heading box about the reference, and
    speed_box, the bounds on |u|, |v|, |r|: (65a); max_iter, tol: IPOPT's.
    """

    ts: float = 0.2
    horizon: int = 10
    q: tuple[float, float, float, float, float, float] = (1000.0, 1000.0, 12.5, 14000.0, 0.01, 0.01)
    r: tuple[float, float] = (2.9e-4, 2.9e-4)
    gamma: float = 0.4
    xy_box_m: float = 100.0
    heading_band: float = math.pi / 2
    speed_box: tuple[float, float, float] = (7.0, 7.0, 4.0)
    max_iter: int = 200
    tol: float = 1e-6


class MpcPlan(NamedTuple):
    """The last solution: predicted states (N+1 rows of x, y, psi, u, v, r), inputs
    (N rows of tau_x, tau_psi in N, N m), h of (66) per step and target, solve status, IPOPT
    iterations. After a failed solve that has a previous plan to fall back on, `inputs` is
    the one input applied: that plan's next."""

    t: float
    states: tuple[tuple[float, ...], ...]
    inputs: tuple[tuple[float, float], ...]
    h: tuple[tuple[float, ...], ...]
    success: bool
    iterations: int


class _Nlp(NamedTuple):
    solver: Any
    n_targets: int
    n_dyn: int


def _barrier_h(px: Any, py: Any, target: Sequence[Any], k: float, ts: float) -> Any:
    """h of (66) for a target (x, y, vx, vy, r_min) predicted k steps of ts ahead."""
    dx = px - (target[0] + k * ts * target[2])
    dy = py - (target[1] + k * ts * target[3])
    return dx * dx + dy * dy - target[4] * target[4]


class MpcCbfController:
    """The MPC-CBF of Section VI with the `Controller` interface: `step`, `reset`, `trajectory`.

    `solves` and `failures` count IPOPT calls and unsuccessful ones; `plan` is the last
    solution (None before the first solve).
    """

    def __init__(
        self,
        params: VesselParams,
        trajectory: Trajectory,
        settings: MpcSettings | None = None,
        n_targets: int | None = None,
    ) -> None:
        """`n_targets`: build the NLP for that many targets now (see `prepare`)."""
        import casadi  # the optional extra: imported only when an MPC is built

        self._ca = casadi
        self.params = params
        self.trajectory = trajectory
        self.settings = settings or MpcSettings()
        self._u_scale = (params.tau_x_max_n, params.tau_psi_max_nm)
        self._nlps: dict[int, _Nlp] = {}
        self.reset()
        if n_targets is not None:
            self.prepare(n_targets)

    def reset(self) -> None:
        """Forget the warm start, the held input and the plan."""
        self._next_solve = -math.inf
        self._warm: tuple[Any, Any, Any, int] | None = None
        self._held: StepResult | None = None
        self.plan: MpcPlan | None = None
        self.solves = 0
        self.failures = 0
        self._fallback_inputs: list[tuple[float, float]] = []

    def prepare(self, n_targets: int) -> None:
        """Build the NLP for `n_targets` targets now (else the first step with that count
        builds it, which takes far longer than a solve)."""
        self._nlp(n_targets)

    def _nlp(self, n_targets: int) -> _Nlp:
        """The NLP (61) for `n_targets` targets, built once per count."""
        nlp = self._nlps.get(n_targets)
        if nlp is not None:
            return nlp
        ca, st = self._ca, self.settings
        n, p = st.horizon, self.params
        u_sc = ca.SX.sym("u", 2, n)  # inputs scaled by their bounds (65b)
        xs = ca.SX.sym("x", 6, n)  # states 1..N
        x0 = ca.SX.sym("x0", 6)
        ref = ca.SX.sym("ref", 6, n)
        tg = ca.SX.sym("tg", 5, n_targets)
        xk = ca.SX.sym("xk", 6)
        uk = ca.SX.sym("uk", 2)
        nxt = rk4_step(p, VesselState(*ca.vertsplit(xk)), uk[0], uk[1], st.ts, ca.cos, ca.sin)
        step = ca.Function("F", [xk, uk], [ca.vertcat(*nxt)])
        q, r = ca.diag(ca.DM(st.q)), ca.diag(ca.DM(st.r))
        cost, dyn, cbf = 0, [], []
        prev = x0
        scale = ca.DM(self._u_scale)
        for i in range(n):
            ui = u_sc[:, i] * scale
            dyn.append(xs[:, i] - step(prev, ui))
            e = xs[:, i] - ref[:, i]
            cost += ca.bilin(q, e, e) + ca.bilin(r, ui, ui)
            for j in range(n_targets):
                h_now = _barrier_h(prev[0], prev[1], ca.vertsplit(tg[:, j]), i, st.ts)
                h_next = _barrier_h(xs[0, i], xs[1, i], ca.vertsplit(tg[:, j]), i + 1, st.ts)
                cbf.append(h_next - (1.0 - st.gamma) * h_now)
            prev = xs[:, i]
        w = ca.vertcat(ca.vec(u_sc), ca.vec(xs))
        prob = {
            "x": w,
            "p": ca.vertcat(x0, ca.vec(ref), ca.vec(tg)),
            "f": cost,
            "g": ca.vertcat(*dyn, *cbf),
        }
        opts = {
            "print_time": False,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.max_iter": st.max_iter,
            "ipopt.tol": st.tol,
            "ipopt.warm_start_init_point": "yes",
        }
        nlp = _Nlp(ca.nlpsol("mpc_cbf", "ipopt", prob, opts), n_targets, 6 * n)
        self._nlps[n_targets] = nlp
        return nlp

    def _reference(self, t: float, psi: float) -> list[float]:
        """x_ref,1..N flattened column by column; heading unwrapped from the boat's heading."""
        st = self.settings
        out: list[float] = []
        heading = psi
        for i in range(1, st.horizon + 1):
            d = self.trajectory.sample(t + i * st.ts)
            heading += wrap_angle(math.atan2(d.vy, d.vx) - heading)
            out += (d.x, d.y, heading, math.hypot(d.vx, d.vy), 0.0, 0.0)
        return out

    def _bounds(self, ref: list[float]) -> tuple[list[float], list[float]]:
        """Variable bounds: (65b) on the scaled inputs, (65a) on states 1..N."""
        st = self.settings
        n = st.horizon
        lo, hi = [-1.0] * (2 * n), [1.0] * (2 * n)
        su, sv, sr = st.speed_box
        for i in range(n):
            psi_ref = ref[6 * i + 2]
            lo += (-st.xy_box_m, -st.xy_box_m, psi_ref - st.heading_band, -su, -sv, -sr)
            hi += (st.xy_box_m, st.xy_box_m, psi_ref + st.heading_band, su, sv, sr)
        return lo, hi

    def _initial_guess(self, ref: list[float], n_targets: int) -> tuple[Any, Any, Any]:
        """The previous solution and multipliers shifted by one step, else zero inputs on
        the reference (multipliers only when the number of targets is unchanged)."""
        n = self.settings.horizon
        if self._warm is None:
            return [0.0] * (2 * n) + ref, 0.0, 0.0
        w, lam_x, lam_g, count = self._warm
        u, x = w[: 2 * n], w[2 * n :]
        guess = u[2:] + u[-2:] + x[6:] + x[-6:]
        return (guess, lam_x, lam_g) if count == n_targets else (guess, 0.0, 0.0)

    def _solve(self, t: float, s: VesselState, targets: Sequence[TargetState]) -> StepResult:
        st = self.settings
        n = st.horizon
        nlp = self._nlp(len(targets))
        ref = self._reference(t, s.psi)
        lbx, ubx = self._bounds(ref)
        x_init, lam_x, lam_g = self._initial_guess(ref, nlp.n_targets)
        tg = [float(v) for tgt in targets for v in (tgt.x, tgt.y, tgt.vx, tgt.vy, tgt.radius)]
        n_cbf = n * nlp.n_targets
        sol = nlp.solver(
            x0=x_init,
            lam_x0=lam_x,
            lam_g0=lam_g,
            p=[*s, *ref, *tg],
            lbx=lbx,
            ubx=ubx,
            lbg=[0.0] * (nlp.n_dyn + n_cbf),
            ubg=[0.0] * nlp.n_dyn + [math.inf] * n_cbf,
        )
        stats = nlp.solver.stats()
        self.solves += 1
        success = bool(stats["success"])
        w = sol["x"].full().ravel().tolist()
        inputs = [(w[2 * i] * self._u_scale[0], w[2 * i + 1] * self._u_scale[1]) for i in range(n)]
        states = [tuple(s)] + [tuple(w[2 * n + 6 * i : 2 * n + 6 * i + 6]) for i in range(n)]
        if success:
            self._warm = (w, sol["lam_x"], sol["lam_g"], nlp.n_targets)
            self._fallback_inputs = inputs[1:]
        else:
            self.failures += 1
            self._warm = None
            if self._fallback_inputs:
                inputs = [self._fallback_inputs.pop(0)]
        h = tuple(
            tuple(_barrier_h(x[0], x[1], tgt, i, st.ts) for tgt in targets)
            for i, x in enumerate(states)
        )
        self.plan = MpcPlan(t, tuple(states), tuple(inputs), h, success, int(stats["iter_count"]))
        lam = sol["lam_g"].full().ravel()[nlp.n_dyn :] if n_cbf else []
        return self._result(targets, states[1], inputs[0], h, lam)

    def _result(
        self,
        targets: Sequence[TargetState],
        nxt: tuple[float, ...],
        u0: tuple[float, float],
        h: tuple[tuple[float, ...], ...],
        lam: Any,
    ) -> StepResult:
        """The step's output; `safety` reports the CBF rows of the solve (61f) as a filter:
        B = h of (66) now (the smallest over targets), I = -(Delta h) of the first step,
        J = gamma h, active = some row of the horizon binds, multiplier = its largest one."""
        vx, vy = body_to_ned(nxt[2], nxt[3], nxt[4])
        if h[0]:
            j = min(range(len(h[0])), key=h[0].__getitem__)
            b = h[0][j]
            mult = float(max(-x for x in lam))
            safety = FilterResult(
                vx,
                vy,
                b,
                b - h[1][j],
                self.settings.gamma * b,
                mult > _ACTIVE_MULTIPLIER,
                max(mult, 0.0),
                2.0 * math.sqrt(max(b + targets[j].radius ** 2, 0.0)),
            )
        else:
            safety = FilterResult(vx, vy, 0.0, 0.0, 0.0, False, 0.0, 0.0)
        act = actuate(self.params, *u0)
        return StepResult(
            act.tau_x, act.tau_psi, u0[0], u0[1], act.t_left, act.t_right,
            nxt[3], nxt[4], nxt[5], 0.0, 0.0, safety,
        )  # fmt: skip

    def step(
        self,
        t: float,
        s: VesselState,
        targets: Sequence[TargetState],
        h: float,
        age: float = 0.0,
    ) -> StepResult:
        """The command at time t (s) for state s: a new solve every Ts, else the held input.

        `h` and the measurement `age` are accepted for the `Controller` interface; the
        paper's MPC-CBF uses neither (it solves on its own Ts grid, with no delay model).
        """
        if self._held is None or t >= self._next_solve - 1e-9:
            self._held = self._solve(t, s, targets)
            self._next_solve = t + self.settings.ts
        d = self.trajectory.sample(t)
        return self._held._replace(ex=s.x - d.x, ey=s.y - d.y)
