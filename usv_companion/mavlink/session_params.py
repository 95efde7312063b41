"""The service's own parameters in the session, without I/O: what a request is answered
with, what a change sends and persists, and what the values in force make of the targets'
r_min and of the controller. The session applies the results to its own state.

Parameters (`SessionSettings.fields`, `mavlink.params`): PARAM_REQUEST_LIST (to component
191 or to every component), PARAM_REQUEST_READ and PARAM_SET (to component 191) of the
service's own parameters are answered with PARAM_VALUE from component 191; reads from
anyone. A write is taken only from `link.gcs_sysids` (others: counted and ignored, as
commands), and not while engaged (USV_ENGAGE excepted: 0 stops driving at once, as a
pause); a refused write (range, whole number, engaged) is echoed with the value in force and
one WARNING notice naming the parameter, the value and the range. An accepted one is a
PARAM_VALUE of each parameter it changed, one INFO notice, and a `ParamsChanged` event with
every value that differs from the mission's, for the shell to persist. The values apply at
once to the session's settings (telemetry rate, failsafe policies, targets' r_min: the
mission's r_min, the target of interest's replaced by USV_STANDOFF, plus USV_RMIN_MARGIN)
and, for USV_SPEED_MAX, to the controller rebuilt with the new SafetyConfig at the next
engagement. `load_params` applies persisted values at start (before the first message).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

from usv_companion.control.controller import Controller
from usv_companion.control.targets import Interest, PlannedTarget
from usv_companion.mavlink.events import COMPONENT_ID, NOTICE, WARNING, Notice, Send
from usv_companion.mavlink.params import (
    ENGAGE,
    FieldParams,
    FieldValues,
    ParamsChanged,
    addressed,
    number,
    read,
)
from usv_companion.mavlink.session_settings import SessionEvent


@dataclass(frozen=True)
class ParamAnswer:
    """What one PARAM_REQUEST_LIST, PARAM_REQUEST_READ or PARAM_SET asks of the session."""

    #: PARAM_VALUEs to send: the values read, or a write's echo of the value in force.
    sends: tuple[Any, ...] = ()
    #: A write from a sender that may not write: the rejection's reason.
    rejected: str = ""
    #: A write refused: its WARNING notice.
    refused: str = ""
    #: A write taken: the new values, and its INFO notice.
    accepted: FieldValues | None = None
    text: str = ""


def answer(
    fp: FieldParams, fv: FieldValues, msg: Any, sysid: int, from_gcs: bool, engaged: bool
) -> ParamAnswer:
    """The answer to `msg` with `fv` in force (see the module docstring): `sysid` the
    autopilot's, `from_gcs` whether its sender may write, `engaged` whether driving."""
    if not addressed(msg, sysid, COMPONENT_ID):
        return ParamAnswer()  # for someone else
    if msg.get_type() != "PARAM_SET":
        return ParamAnswer(tuple(read(fp, fv, msg)))
    name = msg.param_id
    if fp.param(name) is None:
        return ParamAnswer()  # not ours: no answer, as ArduPilot
    echo = (fp.message(fv, name),)
    if not from_gcs:
        return ParamAnswer(echo, rejected="parameter set not from a ground station")
    if engaged and name != ENGAGE:
        return ParamAnswer(echo, refused=f"{name} not changed while driving")
    new = fp.write(fv, name, float(msg.param_value))
    if isinstance(new, str):
        return ParamAnswer(echo, refused=new)
    if new == fv:
        return ParamAnswer(echo)
    toi = fp.target_named(new.target)
    if new.target != fv.target and toi is not None:
        text = f"target of interest {toi.name} (MMSI {toi.mmsi})"
    else:
        text = f"{name} set to {number(fp.values(new)[name])}"
    return ParamAnswer(accepted=new, text=text)


def changed(fp: FieldParams, old: FieldValues, new: FieldValues) -> list[SessionEvent]:
    """PARAM_VALUE of each parameter whose value `new` changed from `old`, and the values to
    persist."""
    before, after = fp.values(old), fp.values(new)
    events: list[SessionEvent] = [
        Send(fp.message(new, n)) for n in fp.names() if before[n] != after[n]
    ]
    return [*events, ParamsChanged(fp.overrides(new))]


def loaded(fp: FieldParams, values: Mapping[str, float]) -> tuple[FieldValues, list[Notice]]:
    """Persisted `values` over the mission's, and the notices: one per value refused or
    unknown (left at the mission's), one naming the values applied."""
    fv, problems = fp.load(values)
    notices = [Notice(WARNING, f"parameter file: {p}") for p in problems]
    applied = ", ".join(f"{n} {number(v)}" for n, v in fp.overrides(fv).items())
    if applied:
        notices.append(Notice(NOTICE, f"parameters from file: {applied}"))
    return fv, notices


def with_r_min(
    fp: FieldParams,
    fv: FieldValues,
    interests: Sequence[Interest],
    planned: Sequence[PlannedTarget],
) -> tuple[list[Interest], list[PlannedTarget]]:
    """The targets with their r_min under `fv`: a mission target's is its mission r_min, the
    target of interest's USV_STANDOFF if set, plus USV_RMIN_MARGIN; any other's is kept."""
    base = {t.name: t.r_min_m for t in fp.targets}

    def r_min(name: str, r: float) -> float:
        if name not in base:
            return r
        own = fv.standoff_m if name == fv.target and fv.standoff_m is not None else base[name]
        return own + fv.rmin_margin_m

    return (
        [replace(i, r_min_m=r_min(i.name, i.r_min_m)) for i in interests],
        [replace(t, r_min=r_min(t.name, t.r_min)) for t in planned],
    )


def rebuilt(c: Controller, fv: FieldValues | None) -> Controller | None:
    """`c` rebuilt with USV_SPEED_MAX in its SafetyConfig, if that changes it (else None)."""
    if fv is None or fv.max_speed_mps is None or not isinstance(c, Controller):
        return None
    if c.safety.max_speed_mps == fv.max_speed_mps:
        return None
    safety = replace(c.safety, max_speed_mps=fv.max_speed_mps)
    return type(c)(c.params, c.gains, c.trajectory, safety)
