"""The boat the SITLs fly: ESC, thruster map, thruster lag and the one copy of the dynamics.

`Plant.step(pwm_left, pwm_right, h)` takes the two thruster PWMs an autopilot drives (0 = no
pulses) and advances the mission's vessel, perturbed by `sitl.realism`, by h seconds: PWM ->
setpoint n through the mission's thruster map (`output.thrusters`, the ESCs), thrust up to
`vehicle.thruster_max_n`, a first-order lag if `sitl.realism.thruster_lag_s` > 0, `combine` ->
(tau_x, tau_psi), and `model.rk4_step` with the thrust held over the step. The built-in SITL
(`sitl.simulation`) and ArduPilot's firmware (`sitl.firmware.physics`) both drive this class.

The boat waits at the plan's start, at rest, until its thrusters first move while the
autopilot is armed (the service engages; ArduPilot's firmware also drives SERVO1 to its
minimum for one loop as it boots, disarmed), and the scenario's clock starts then:
`scenario_time(t)` is the targets' time. So the plan (whose clock starts at the engagement)
and the vessels share one start on both SITLs, however long the autopilot took to be ready,
and the encounter is the one `sim` flies.
"""

from __future__ import annotations

from typing import NamedTuple

from usv_companion.control.allocation import combine
from usv_companion.model import VesselState, rates, rk4_step
from usv_companion.settings.mission import Mission
from usv_companion.simulation.realism import ThrusterLag


class Applied(NamedTuple):
    """What one step applied: setpoints, thrust after the lag, and the forces."""

    n_left: float
    n_right: float
    t_left: float
    t_right: float
    tau_x: float
    tau_psi: float


class Plant:
    """The true vessel: its state, thruster lag and thruster map."""

    def __init__(self, mission: Mission, initial: VesselState) -> None:
        realism = mission.sitl.realism
        self.params = realism.plant(mission.vehicle)
        self.thrusters = mission.output.thrusters
        self.thruster_max_n = mission.vehicle.thruster_max_n
        self.lag = ThrusterLag(realism.thruster_lag_s)
        self.state = initial._replace(u=0.0, v=0.0, r=0.0)
        self.started_at: float | None = None  # when the thrusters first moved

    def scenario_time(self, t: float) -> float:
        """The scenario's time at plant time t: 0 until the thrusters first move."""
        return 0.0 if self.started_at is None else max(0.0, t - self.started_at)

    def esc(self, pwm: int) -> float:
        """The setpoint an ESC makes of a PWM: no pulses (0) is no thrust."""
        return 0.0 if pwm <= 0 else self.thrusters.normalised_from_pwm(pwm)

    def step(self, pwm_left: int, pwm_right: int, h: float, t: float, armed: bool) -> Applied:
        """Advance from plant time t by h seconds under these PWMs; what was applied over the
        step (the state before it is the state the caller read before the call)."""
        n_left, n_right = self.esc(pwm_left), self.esc(pwm_right)
        if self.started_at is None:
            if not armed or (n_left == 0.0 and n_right == 0.0):
                return Applied(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            self.started_at = t
        cmd_left = self.thrusters.thrust_from_normalised(n_left, self.thruster_max_n)
        cmd_right = self.thrusters.thrust_from_normalised(n_right, self.thruster_max_n)
        t_left, t_right = self.lag.update(cmd_left, cmd_right, h)
        tau_x, tau_psi = combine(self.params, t_left, t_right)
        self.state = rk4_step(self.params, self.state, tau_x, tau_psi, h)
        return Applied(n_left, n_right, t_left, t_right, tau_x, tau_psi)

    def body_acceleration(self, tau_x: float, tau_psi: float) -> tuple[float, float, float]:
        """The acceleration of the hull's origin in body axes (x forward, y starboard), and
        the yaw acceleration, at the current state under (tau_x, tau_psi): (u_dot - v r,
        v_dot + u r, r_dot), eq. (15) with the rotating frame's terms."""
        _, _, _, u, v, r = self.state
        du, dv, dr = rates(self.params.coefficients, 1.0, 0.0, u, v, r, tau_x, tau_psi)[3:]
        return du - v * r, dv + u * r, dr
