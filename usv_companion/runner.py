"""A mission file's objects put together: plant, controller, targets -> one simulation."""

from __future__ import annotations

from usv_companion.control.controller import Controller
from usv_companion.control.mpc import MpcCbfController
from usv_companion.mission import Mission, MissionError
from usv_companion.simulate import SimResult, simulate


def build_controller(m: Mission) -> Controller | MpcCbfController:
    """The controller a mission asks for, with its own copy of the vessel model.

    `controller: mpc_cbf` builds the MPC-CBF baseline (imports CasADi) with its NLP ready
    for the mission's number of targets.
    """
    if m.controller == "mpc_cbf":
        try:
            return MpcCbfController(m.vehicle, m.trajectory.build(), n_targets=len(m.targets))
        except ImportError:
            raise MissionError(
                "controller: mpc_cbf needs CasADi: pip install -e '.[mpc]'"
            ) from None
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
