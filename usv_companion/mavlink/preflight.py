"""The preflight: the autopilot parameters the output path depends on, read and checked
before the service may drive. Pure: fed PARAM_VALUE messages and the time, it returns
events (PARAM_REQUEST_READ to send, notices).

Once the autopilot is found (and again after it reboots) the session asks for every
parameter of `requirements(...)` by name (PARAM_REQUEST_READ, param_index -1, the
autopilot's system, component 1), at most `MAX_IN_FLIGHT` at a time, and keeps the
PARAM_VALUE replies of the autopilot (system and component 1). ArduPilot sends every value
as a float, integers too (param_type INT8/16/32), so values are compared with a tolerance
(`TOLERANCE`).

A name the firmware lacks is never answered, so its absence is told by what is answered
instead. ArduPilot answers the reads in the order they came (`GCS_MAVLINK::
handle_param_request_read` queues them, `param_io_timer` takes them one at a time, first in
first out, and for a name it lacks queues no PARAM_VALUE, or, in newer releases, a
PARAM_ERROR), so an ask is *passed over* when a name asked after it has answered first: it
is asked again at once, followed by a read of a name already answered (a fence, so that the
last ask of a round is passed over too). Unanswered and not passed over, a name is asked
again after `link.request_retry_s` (a lost request or reply). A name of the ground station's
id passed over `MISSING_ASKS` times while the other release's name has answered, or any
parameter passed over `ABSENT_ASKS` times (a lossy link loses a few, not ten in a row), does
not exist in the autopilot's firmware: it is missing. When every parameter is answered or
missing the preflight decides, once: passed (one INFO notice "preflight passed") or failed
(one WARNING notice naming the first wrong parameter in the table's order, its value and the
value needed, e.g. "preflight: PILOT_STEER_TYPE is 0, needs 1"). While it has not passed
the session does not engage.

The requirements of `output.mode: rc_skid` (a skid-steer boat driven in MANUAL by
RC_CHANNELS_OVERRIDE on the steering and throttle channels), each with why it matters:

| parameter | needs | why |
|---|---|---|
| FRAME_CLASS | 2 | a boat |
| SERVO1_FUNCTION, SERVO3_FUNCTION | 73, 74 | ThrottleLeft (port, SERVO1), ThrottleRight |
| SERVO1/3_MIN, _TRIM, _MAX | `output.thrusters.pwm_*` | the PWM map of the setpoints |
| RCs/RCt_MIN, _TRIM, _MAX | the same PWM values | the override PWM -> control_in scale |
| RCs/RCt_DZ | 0 | Rover's default 30 us dead zone swallows small commands |
| RCs/RCt_REVERSED | 0 | the sense of steering and throttle |
| RCMAP_ROLL, RCMAP_THROTTLE | s, t | which channel is which |
| PILOT_STEER_TYPE | 1 | two paddles, one per thruster, read as floats (0 reverses astern) |
| MANUAL_STR_EXPO | 0 | no steering expo |
| MOT_SLEWRATE | 0 | no throttle slew limit (default 100 %/s) |
| MOT_THR_MIN, MOT_THR_MAX | 0, 100 | no throttle offset, no throttle cap |
| MOT_THST_EXPO, MOT_THST_ASYM | 0, 1 | linear, symmetric thrust |
| RC_OPTIONS | bit 1 (2, IGNORE_OVERRIDES) clear | overrides applied at all |
| RC_OVERRIDE_TIME | (0, 1] s | overrides on, expiring soon after the service stops |
| FS_THR_ENABLE | not 0 | the throttle failsafe stops the boat when overrides stop |
| SYSID_MYGCS, MAV_GCS_SYSID(_HI) | include `link.rc_sysid` | overrides only from the GCS |

(s, t: `output.port_channel`, `output.starboard_channel`.) The ground station's id has
two names: Rover 4.5 has SYSID_MYGCS, 4.7 MAV_GCS_SYSID with MAV_GCS_SYSID_HI (a range
MAV_GCS_SYSID..MAV_GCS_SYSID_HI when HI > ID, else the one id). Both are asked for; the one
the firmware lacks never answers and is shown as "n/a" once the other has answered.

Refuse or compensate. For each requirement the service could either refuse to drive or
compensate in its commands (pre-distort for a dead zone, an expo, a slew limit, a thrust
offset or asymmetry; swap the channels; send from the id the autopilot expects). The project
refuses for all of them: compensating would re-implement Rover's input shaping per release
inside the service, hide a misconfigured autopilot from the operator, and leave the pilot's
own sticks shaped differently from the service's commands; and the parameter file the
project ships (`config/ardupilot/rc_skid.param`) sets every one of them (the rest are
Rover's defaults).

After the decision. A PARAM_VALUE that arrives later (ArduPilot sends one to every link
when a parameter is set) still updates the table: a passed preflight fails if a requirement
breaks; a failed one does not pass on its own, because FRAME_CLASS and the servo functions
take effect only at boot: it runs again when the autopilot reboots (as loading a parameter
file needs) or when the service restarts.

Other output modes (`rc_passthrough`, `actuator`) cannot be made safe on stock Rover; the
preflight fails for them at once.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from usv_companion.mavlink.events import INFO, WARNING, Event, Notice, Send

#: Absolute tolerance of a comparison (values arrive as float32).
TOLERANCE = 1e-3
#: Requests outstanding at once (ArduPilot queues 20 parameter requests for all links).
MAX_IN_FLIGHT = 8
#: Asks passed over after which a name of the ground station's id is missing (once the
#: other release's name has answered).
MISSING_ASKS = 4
#: Asks passed over after which any parameter is missing.
ABSENT_ASKS = 10
#: Output functions of the two thrusters (SERVOn_FUNCTION: ThrottleLeft, ThrottleRight).
THROTTLE_LEFT, THROTTLE_RIGHT = 73, 74
#: Servo outputs of the port and starboard thrusters.
PORT_SERVO, STARBOARD_SERVO = 1, 3
#: RC_OPTIONS bit 1: IGNORE_OVERRIDES.
IGNORE_OVERRIDES = 2
#: The ground station's id: Rover 4.5's name, 4.7's pair.
GCS_45, GCS_47, GCS_47_HI = "SYSID_MYGCS", "MAV_GCS_SYSID", "MAV_GCS_SYSID_HI"

Status = Literal["waiting", "ok", "wrong", "missing", "n/a"]


@dataclass(frozen=True)
class PreflightSettings:
    """What the requirements are computed from (`assemble.session_settings` fills it)."""

    output_mode: str = "rc_skid"
    port_channel: int = 1
    starboard_channel: int = 3
    pwm_min: int = 1100
    pwm_trim: int = 1500
    pwm_max: int = 1900
    rc_sysid: int = 255


@dataclass(frozen=True)
class Requirement:
    """One parameter and the value it needs: `test(value)` says whether it has it.

    `alternative` marks the names of the ground station's id (4.5 or 4.7): they are judged
    together (`Preflight`), not by `test`.
    """

    name: str
    needs: str
    test: Callable[[float], bool]
    alternative: bool = False


def _finite(test: Callable[[float], bool]) -> Callable[[float], bool]:
    return lambda v: math.isfinite(v) and test(v)


def equals(name: str, want: float) -> Requirement:
    """`name` must be `want` (within TOLERANCE)."""
    return Requirement(name, fmt(want), _finite(lambda v: abs(v - want) <= TOLERANCE))


def _together(value: float) -> bool:
    raise AssertionError("judged with the other names of the ground station's id")


def requirements(p: PreflightSettings) -> tuple[Requirement, ...]:
    """Every parameter the output path depends on, in the order they are checked."""
    if p.output_mode != "rc_skid":
        return ()
    pwm = (("MIN", p.pwm_min), ("TRIM", p.pwm_trim), ("MAX", p.pwm_max))
    reqs = [
        equals("FRAME_CLASS", 2),
        equals(f"SERVO{PORT_SERVO}_FUNCTION", THROTTLE_LEFT),
        equals(f"SERVO{STARBOARD_SERVO}_FUNCTION", THROTTLE_RIGHT),
    ]
    for servo in (PORT_SERVO, STARBOARD_SERVO):
        reqs += [equals(f"SERVO{servo}_{key}", value) for key, value in pwm]
    for ch in (p.port_channel, p.starboard_channel):
        reqs += [equals(f"RC{ch}_{key}", value) for key, value in pwm]
        reqs += [equals(f"RC{ch}_DZ", 0), equals(f"RC{ch}_REVERSED", 0)]
    reqs += [
        equals("RCMAP_ROLL", p.port_channel),
        equals("RCMAP_THROTTLE", p.starboard_channel),
        equals("PILOT_STEER_TYPE", 1),
        equals("MANUAL_STR_EXPO", 0),
        equals("MOT_SLEWRATE", 0),
        equals("MOT_THR_MIN", 0),
        equals("MOT_THR_MAX", 100),
        equals("MOT_THST_EXPO", 0),
        equals("MOT_THST_ASYM", 1),
        Requirement(
            "RC_OPTIONS", "bit 1 clear",
            _finite(lambda v: not round(v) & IGNORE_OVERRIDES),
        ),
        Requirement(
            "RC_OVERRIDE_TIME", "(0, 1]", _finite(lambda v: TOLERANCE < v <= 1 + TOLERANCE)
        ),
        Requirement("FS_THR_ENABLE", "not 0", _finite(lambda v: abs(v) > TOLERANCE)),
    ]  # fmt: skip
    gcs = p.rc_sysid
    reqs += [
        Requirement(GCS_45, f"{gcs}", _together, True),
        Requirement(GCS_47, f"{gcs}, or a range to _HI with it", _together, True),
        Requirement(GCS_47_HI, f"<= {GCS_47}, or a range with {gcs}", _together, True),
    ]
    return tuple(reqs)


def gcs_range(sysid: float, hi: float | None) -> tuple[float, float]:
    """The ground-station ids of Rover 4.7: MAV_GCS_SYSID..HI when HI > ID, else ID alone."""
    if hi is not None and math.isfinite(hi) and hi > sysid:
        return sysid, hi
    return sysid, sysid


def fmt(value: float | None) -> str:
    """A parameter value as text: whole numbers without a decimal point."""
    if value is None:
        return "missing"
    if math.isfinite(value) and abs(value - round(value)) < 1e-6:
        return str(round(value))
    return f"{value:g}"


def param_request(sysid: int, name: str) -> Any:
    """PARAM_REQUEST_READ of one parameter by name."""
    return mavlink.MAVLink_param_request_read_message(sysid, 1, name.encode(), -1)


@dataclass
class _Ask:
    """One parameter being read: how often asked, when last, the place of its last ask
    among all asks, how many of its asks were passed over, and whether the last one was."""

    asks: int = 0
    asked_at: float = -math.inf
    order: int = -1
    passed: int = 0
    overtaken: bool = False


class Preflight:
    """Reads and judges the parameters of `requirements(settings)` (see the module docstring)."""

    def __init__(self, settings: PreflightSettings, retry_s: float) -> None:
        self.settings = settings
        self.retry_s = retry_s
        self.requirements = requirements(settings)
        self._alternatives = {r.name for r in self.requirements if r.alternative}
        self.state: Literal["idle", "running", "passed", "failed"] = "idle"
        self.failure = ""
        self.failed_name = ""  # the parameter the failure names
        self.values: dict[str, float] = {}
        self.runs = 0
        self._asks: dict[str, _Ask] = {}
        self._order = 0  # asks so far, fences included

    @property
    def names(self) -> tuple[str, ...]:
        """The parameters asked for, in the table's order."""
        return tuple(r.name for r in self.requirements)

    def start(self) -> list[Event]:
        """(Re)start: forget every value and ask again (autopilot found, or rebooted)."""
        self.runs += 1
        self.values = {}
        self.failure = ""
        self.failed_name = ""
        self._asks = {n: _Ask() for n in self.names}
        self.state = "running"
        if not self.requirements:
            mode = self.settings.output_mode
            self.failed_name = "output.mode"
            return self._decide(f"preflight: output.mode {mode} unsupported")
        return []

    # ----------------------------------------------------------------- inputs

    def receive(self, msg: Any) -> list[Event]:
        """Take a PARAM_VALUE from the autopilot."""
        name = msg.param_id
        if self.state == "idle" or name not in self._asks:
            return []
        self.values[name] = float(msg.param_value)
        after = self._asks[name].order
        for waiting, ask in self._asks.items():  # asked before it, and not answered first
            if waiting not in self.values and not ask.overtaken and 0 <= ask.order < after:
                ask.overtaken = True
                ask.passed += 1
        if self.state == "passed":
            failure = self.first_failure()
            if failure:
                return self._decide(failure)
        return []

    def tick(self, now: float, sysid: int) -> list[Event]:
        """Requests due now, and the decision once every parameter has answered or is missing."""
        if self.state != "running":
            return []
        if self._complete():
            return self._decide(self.first_failure())
        events: list[Event] = []
        waiting = [n for n, a in self._asks.items() if n not in self.values]

        def due(a: _Ask) -> bool:
            return a.overtaken or now - a.asked_at >= self.retry_s

        in_flight = sum(1 for n in waiting if not due(self._asks[n]))
        asking = [n for n in waiting if due(self._asks[n]) and not self._missing(n)]
        # the least asked first; among equals the ground station's names (whose absence
        # takes the longest to tell), then the table's order
        asking.sort(key=lambda n: (self._asks[n].asks, n not in self._alternatives))
        asked = asking[: max(0, MAX_IN_FLIGHT - in_flight)]
        for name in asked:
            self._ask(name, now)
            events.append(Send(param_request(sysid, name)))
        if any(self._asks[n].asks > 1 for n in asked):  # a round of re-asks: fence it
            fence = next((n for n in reversed(self.names) if n in self.values), None)
            if fence is not None:
                self._ask(fence, now)
                events.append(Send(param_request(sysid, fence)))
        return events

    def _ask(self, name: str, now: float) -> None:
        ask = self._asks[name]
        ask.asks += 1
        ask.asked_at = now
        ask.order = self._order
        ask.overtaken = False
        self._order += 1

    # --------------------------------------------------------------- judgement

    def _missing(self, name: str) -> bool:
        """Not in the firmware: passed over MISSING_ASKS times while the other release's
        name of the ground station's id has answered, or ABSENT_ASKS times."""
        if name in self.values:
            return False
        passed = self._asks[name].passed
        if name in self._alternatives:
            other = (GCS_47,) if name == GCS_45 else (GCS_45,)
            if any(n in self.values for n in other):
                return passed >= MISSING_ASKS
        return passed >= ABSENT_ASKS

    def _complete(self) -> bool:
        return all(n in self.values or self._missing(n) for n in self._asks)

    def _decide(self, failure: str) -> list[Event]:
        self.failure = failure
        self.state = "failed" if failure else "passed"
        return [Notice(WARNING, failure) if failure else Notice(INFO, "preflight passed")]

    def _gcs_status(self) -> dict[str, Status]:
        """Status of the three ground-station names (they are judged together)."""
        v = self.values
        rc = self.settings.rc_sysid
        out: dict[str, Status] = {}
        if GCS_45 in v:
            out[GCS_45] = "ok" if abs(v[GCS_45] - rc) <= TOLERANCE else "wrong"
        if GCS_47 in v:
            lo, hi = gcs_range(v[GCS_47], v.get(GCS_47_HI))
            out[GCS_47] = "ok" if lo - TOLERANCE <= rc <= hi + TOLERANCE else "wrong"
            if GCS_47_HI in v:
                out[GCS_47_HI] = out[GCS_47]
        other: Status = "n/a" if out else "missing"
        for name in (GCS_45, GCS_47, GCS_47_HI):
            out.setdefault(name, other)
        return out

    def status_of(self, name: str) -> Status:
        """waiting, ok, wrong, missing (no answer), n/a (the other firmware's name)."""
        req = next(r for r in self.requirements if r.name == name)
        if self.state in ("idle", "running") and name not in self.values:
            ask = self._asks.get(name)
            if ask is None or not self._missing(name):
                return "waiting"
        if req.alternative:
            return self._gcs_status()[name]
        if name not in self.values:
            return "missing"
        return "ok" if req.test(self.values[name]) else "wrong"

    def first_failure(self) -> str:
        """The failure notice of the first requirement not met ('' if all are)."""
        for req in self.requirements:
            status = self.status_of(req.name)
            if status in ("ok", "n/a", "waiting"):
                continue
            value = self.values.get(req.name)
            self.failed_name = req.name
            if req.alternative:
                return self._gcs_failure()
            return f"preflight: {req.name} is {fmt(value)}, needs {req.needs}"
        return ""

    def _gcs_failure(self) -> str:
        v, rc = self.values, self.settings.rc_sysid
        if GCS_45 not in v and GCS_47 not in v:
            return f"preflight: {GCS_45}, {GCS_47} missing"
        if GCS_45 in v and abs(v[GCS_45] - rc) > TOLERANCE:
            self.failed_name = GCS_45
            return f"preflight: {GCS_45} is {fmt(v[GCS_45])}, needs {rc}"
        self.failed_name = GCS_47
        lo, hi = gcs_range(v[GCS_47], v.get(GCS_47_HI))
        if lo == hi:
            return f"preflight: {GCS_47} is {fmt(lo)}, needs {rc}"
        return f"preflight: {GCS_47} is {fmt(lo)}-{fmt(hi)}, needs {rc}"

    # ------------------------------------------------------------------ views

    def blocker(self) -> str:
        """Why the session may not drive ('' once passed); short, as it follows "not
        engaging: " in a STATUSTEXT of 50 characters."""
        if self.state == "passed":
            return ""
        if self.state == "failed":
            return f"preflight failed ({self.failed_name})"
        return "preflight: reading parameters"

    def table(self) -> list[dict[str, Any]]:
        """One row per parameter: name, value (None: no answer), needs, status."""
        return [
            {"name": r.name, "value": self.values.get(r.name), "needs": r.needs,
             "status": self.status_of(r.name)}
            for r in self.requirements
        ]  # fmt: skip

    def status(self) -> dict[str, Any]:
        """State, failure and table (for `Session.status`)."""
        return {"state": self.state, "failure": self.failure, "table": self.table()}
