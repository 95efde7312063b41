"""A mission file's objects put together: plant, controller, targets -> one simulation."""

from __future__ import annotations

from usv_companion.control.controller import Controller
from usv_companion.mission import Mission
from usv_companion.simulate import SimResult, simulate


def build_controller(m: Mission) -> Controller:
    """The controller a mission asks for, with its own copy of the vessel model."""
    return Controller(m.vehicle, m.gains, m.trajectory.build(), m.safety)


def run_mission(m: Mission) -> SimResult:
    """Simulate a mission offline with its `sim` settings."""
    controller = build_controller(m)
    return simulate(
        plant=m.vehicle,
        controller=controller,
        initial=m.initial_state.resolve(controller.trajectory),
        targets=m.sim_targets(),
        duration_s=m.sim.duration_s,
        rate_hz=m.sim.rate_hz,
        physics_hz=m.sim.physics_hz,
        realism=m.sim.realism,
        seed=m.sim.seed,
    )
