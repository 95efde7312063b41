"""The service's own MAVLink parameters (component 191): the settings an operator changes in
the field, without I/O.

`FieldParams` is the table a mission gives (built by `assemble.field_params`): which
parameters there are, their types and ranges, the mission's targets and the mission's
values (`FieldValues`). It is pure and immutable: `write(values, name, value)` answers the
new `FieldValues` or why the value is refused; `overrides(values)` is what differs from the
mission (what is persisted); `load(overrides)` applies a persisted set over the mission's.
`serve` answers PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET with PARAM_VALUEs; the
session decides who may write (`mavlink.session_params`) and applies the values (`mavlink.session`).

Ranges have one owner: each parameter's bounds are the `spec` metadata (ge/gt/le/lt, or the
choices of a Literal) of the mission field it stands for, read by `Range.of`; the two
parameters without a mission key (USV_ENGAGE, USV_RMIN_MARGIN) are declared here, in
`FieldValues`, with the same `spec`.

Encoding. PARAM_VALUE carries a float. As ArduPilot does (MAVLink's
MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST), an INT32 value is sent as the float of the
integer, and a PARAM_SET value is read as a float whatever its param_type: that is how
MAVProxy, QGroundControl and Mission Planner talk to an ArduPilot system (MAVProxy decodes
the bytewise encoding only for PX4 autopilots). Every integer parameter here is below 2^24,
so exact; a 9-digit MMSI is not, so it is split in two: USV_TGT_MMSI_HI (its first three
digits, a ship's MID) and USV_TGT_MMSI_LO (its last six), MMSI = HI * 1000000 + LO. REAL32
values are kept as float32, as they are on the wire.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal, NamedTuple, get_args, get_origin

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from usv_companion.mavlink.protocol import f32
from usv_companion.schema import spec

ENGAGE = "USV_ENGAGE"
RMIN_MARGIN = "USV_RMIN_MARGIN"
MMSI_HI = "USV_TGT_MMSI_HI"
MMSI_LO = "USV_TGT_MMSI_LO"
STANDOFF = "USV_STANDOFF"
SPEED_MAX = "USV_SPEED_MAX"
FS_TGT_LOST = "USV_FS_TGT_LOST"
FS_GCS_LOST = "USV_FS_GCS_LOST"
TELEM_HZ = "USV_TELEM_HZ"
#: MMSI = HI * MMSI_SPLIT + LO.
MMSI_SPLIT = 1_000_000
#: The failsafe policies, in the order of their integer values.
Policy = Literal["neutral", "release", "continue"]

#: The largest finite float32.
FLOAT32_MAX = 3.4028234663852886e38
REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
INT32 = mavlink.MAV_PARAM_TYPE_INT32


def number(v: float) -> str:
    """A value as the operator writes it (shortest text that gives the same float32)."""
    if float(v).is_integer() and abs(v) < 1e15:
        return str(int(v))
    if not abs(v) <= FLOAT32_MAX:
        return f"{v:g}"
    for digits in range(6, 10):
        text = f"{v:.{digits}g}"
        if f32(float(text)) == f32(v):
            return text
    return repr(v)


class ParamsChanged(NamedTuple):
    """An event: the parameters differing from the mission's changed; `values` is the whole
    new set (name -> value), for the shell to persist (`param_store.save`)."""

    values: dict[str, float]


@dataclass(frozen=True)
class Range:
    """Bounds of a value, as a schema field declares them (None: unbounded)."""

    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None

    @classmethod
    def of(cls, owner: type, field: str) -> Range:
        """The bounds a dataclass field declares with `spec` (or its Literal's choices:
        0..n-1)."""
        meta = {f.name: f.metadata for f in dataclasses.fields(owner)}[field]
        choices = literal_choices(owner, field)
        if choices:
            return cls(ge=0, le=len(choices) - 1)
        return cls(*(meta.get(k) for k in ("ge", "gt", "le", "lt")))

    def __contains__(self, v: float) -> bool:
        return (
            (self.ge is None or v >= self.ge)
            and (self.gt is None or v > self.gt)
            and (self.le is None or v <= self.le)
            and (self.lt is None or v < self.lt)
        )

    def text(self, unit: str = "") -> str:
        """'0..50 Hz', '> 0 m/s', '>= 0 m'."""
        lo = (f"{number(self.ge)}", ">=") if self.ge is not None else None
        lo = (f"{number(self.gt)}", ">") if self.gt is not None else lo
        hi = (f"{number(self.le)}", "<=") if self.le is not None else None
        hi = (f"{number(self.lt)}", "<") if self.lt is not None else hi
        if lo and hi and lo[1] == ">=" and hi[1] == "<=":
            body = f"{lo[0]}..{hi[0]}"
        else:
            body = " ".join(f"{op} {v}" for v, op in (x for x in (lo, hi) if x)) or "any"
        return f"{body} {unit}".strip()


def literal_choices(owner: type, field: str) -> tuple[str, ...]:
    """The choices of a Literal-typed dataclass field (empty for any other type)."""
    tp = typing.get_type_hints(owner)[field]
    return tuple(get_args(tp)) if get_origin(tp) is Literal else ()


@dataclass(frozen=True)
class FieldValues:
    """The settings an operator changes in the field, as the session applies them; the
    mission's values are the defaults (`FieldParams.defaults`)."""

    engage: bool = spec(
        True,
        doc="0: the service does not drive (outputs released), as MAV_CMD_DO_PAUSE_CONTINUE 0; "
        "1: it engages when armed in the mode",
    )
    rmin_margin_m: float = spec(
        0.0, doc="added to every mission target's r_min", unit="m", ge=0, le=100
    )
    target: str | None = spec(None, doc="name of the target of interest")
    standoff_m: float | None = spec(None, doc="r_min of the target of interest", unit="m")
    max_speed_mps: float | None = spec(
        None, doc="safety.max_speed_mps (robust mode; None: no such parameter)", unit="m/s"
    )
    target_lost: Policy = spec("neutral", doc="failsafe.target_lost")
    gcs_lost: Policy = spec("neutral", doc="failsafe.gcs_lost")
    telemetry_rate_hz: float = spec(4.0, doc="link.telemetry_rate_hz", unit="Hz")


@dataclass(frozen=True)
class FieldTarget:
    """A mission target as the parameters see it: name, MMSI (None: not AIS), r_min."""

    name: str
    mmsi: int | None
    r_min_m: float


@dataclass(frozen=True)
class Param:
    """One parameter: name (at most 16 characters), integer or not, range, unit, meaning."""

    name: str
    integer: bool
    range: Range
    unit: str = ""
    doc: str = ""
    choices: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if len(self.name) > 16:
            raise ValueError(f"parameter name {self.name!r} is longer than 16 characters")

    @property
    def type(self) -> int:
        """Its MAV_PARAM_TYPE."""
        return INT32 if self.integer else REAL32

    def range_text(self) -> str:
        if self.choices:
            listed = ", ".join(f"{i} {c}" for i, c in enumerate(self.choices))
            return f"{self.range.text()} ({listed})"
        return self.range.text(self.unit)

    def wire(self, v: float) -> float:
        """The value as PARAM_VALUE carries it."""
        return float(int(v)) if self.integer else f32(v)


#: What a field's owner and key are, for `field_params`: attribute of FieldValues ->
#: (dataclass, field) whose spec gives the range.
Owners = Mapping[str, tuple[type, str]]


@dataclass(frozen=True)
class FieldParams:
    """The parameter table of one mission (see the module docstring)."""

    params: tuple[Param, ...]
    targets: tuple[FieldTarget, ...]
    defaults: FieldValues

    # ------------------------------------------------------------------ table

    def names(self) -> list[str]:
        return [p.name for p in self.params]

    def index(self, name: str) -> int | None:
        """The parameter's index (MAVLink's param_index), None if there is no such name."""
        for i, p in enumerate(self.params):
            if p.name == name:
                return i
        return None

    def param(self, name: str) -> Param | None:
        i = self.index(name)
        return None if i is None else self.params[i]

    def target_named(self, name: str | None) -> FieldTarget | None:
        return next((t for t in self.targets if t.name == name), None)

    def values(self, fv: FieldValues) -> dict[str, float]:
        """Every parameter's value (as the wire carries it) under `fv`, in index order."""
        toi = self.target_named(fv.target)
        mmsi = toi.mmsi if toi is not None and toi.mmsi is not None else 0
        raw: dict[str, float | None] = {
            ENGAGE: 1.0 if fv.engage else 0.0,
            RMIN_MARGIN: fv.rmin_margin_m,
            MMSI_HI: float(mmsi // MMSI_SPLIT),
            MMSI_LO: float(mmsi % MMSI_SPLIT),
            STANDOFF: fv.standoff_m,
            SPEED_MAX: fv.max_speed_mps,
            FS_TGT_LOST: float(_choices(self, FS_TGT_LOST).index(fv.target_lost)),
            FS_GCS_LOST: float(_choices(self, FS_GCS_LOST).index(fv.gcs_lost)),
            TELEM_HZ: fv.telemetry_rate_hz,
        }
        return {p.name: p.wire(raw[p.name] or 0.0) for p in self.params}

    def message(self, fv: FieldValues, name: str) -> Any:
        """PARAM_VALUE of one parameter (its index and the table's count)."""
        i = self.index(name)
        assert i is not None
        p = self.params[i]
        return mavlink.MAVLink_param_value_message(
            name.encode(), self.values(fv)[name], p.type, len(self.params), i
        )

    # ----------------------------------------------------------------- writes

    def write(self, fv: FieldValues, name: str, value: float) -> FieldValues | str:
        """`fv` with parameter `name` set to `value`, or why it is refused (one line of at
        most 50 characters, naming the parameter, the value and the range)."""
        p = self.param(name)
        if p is None:
            return f"no parameter {name}"
        if not math.isfinite(value) or abs(value) > FLOAT32_MAX:
            return f"{name} {value:g} is not a float32 number"
        if p.integer and not float(value).is_integer():
            return f"{name} {number(value)} is not a whole number"
        v = float(int(value)) if p.integer else f32(value)
        if v not in p.range:
            return f"{name} {number(v)} outside {p.range.text(p.unit)}"
        if v == self.values(fv)[name]:
            return fv  # unchanged: the exact value (e.g. the mission's 0.1) is kept
        if name == ENGAGE:
            return dataclasses.replace(fv, engage=bool(v))
        if name == RMIN_MARGIN:
            return dataclasses.replace(fv, rmin_margin_m=v)
        if name in (MMSI_HI, MMSI_LO):
            return self._select(fv, name, int(v))
        if name == STANDOFF:
            return dataclasses.replace(fv, standoff_m=v)
        if name == SPEED_MAX:
            return dataclasses.replace(fv, max_speed_mps=v)
        if name == FS_TGT_LOST:
            return dataclasses.replace(fv, target_lost=p.choices[int(v)])  # type: ignore[arg-type]
        if name == FS_GCS_LOST:
            return dataclasses.replace(fv, gcs_lost=p.choices[int(v)])  # type: ignore[arg-type]
        assert name == TELEM_HZ
        return dataclasses.replace(fv, telemetry_rate_hz=v)

    def _select(self, fv: FieldValues, name: str, v: int) -> FieldValues | str:
        """The target of interest named by a new half of its MMSI: the AIS target whose MMSI
        has this half and the other half as it is, else the only one with this half."""
        ais = [t for t in self.targets if t.mmsi is not None]
        cur = self.target_named(fv.target)
        hi, lo = divmod(cur.mmsi if cur is not None and cur.mmsi is not None else 0, MMSI_SPLIT)
        want = (v, lo) if name == MMSI_HI else (hi, v)
        part = 0 if name == MMSI_HI else 1
        exact = [t for t in ais if divmod(t.mmsi or 0, MMSI_SPLIT) == want]
        close = [t for t in ais if divmod(t.mmsi or 0, MMSI_SPLIT)[part] == v]
        found = exact or (close if len(close) == 1 else [])
        if not found:
            return f"{name} {v} " + ("names no mission target" if not close else "fits several")
        t = found[0]
        return dataclasses.replace(fv, target=t.name, standoff_m=t.r_min_m)

    # ------------------------------------------------------------ persistence

    def overrides(self, fv: FieldValues) -> dict[str, float]:
        """The parameters whose value differs from the mission's (the stand-off: from the
        mission's r_min of the target of interest), in index order."""
        now, base = self.values(fv), self.values(self.defaults)
        toi = self.target_named(fv.target)
        if STANDOFF in base and toi is not None:
            base[STANDOFF] = f32(toi.r_min_m)
        return {n: v for n, v in now.items() if v != base[n]}

    def load(self, values: Mapping[str, float]) -> tuple[FieldValues, list[str]]:
        """The mission's values with `values` (persisted overrides) applied in index order
        (the target of interest before its stand-off); each value refused or unknown is one
        line in the second item, and is left at the mission's value."""
        fv = self.defaults
        problems = [f"unknown parameter {n} ignored" for n in values if self.param(n) is None]
        for p in self.params:
            if p.name not in values:
                continue
            new = self.write(fv, p.name, values[p.name])
            if isinstance(new, str):
                problems.append(f"{new}: ignored")
            else:
                fv = new
        return fv, problems


def _choices(fp: FieldParams, name: str) -> tuple[str, ...]:
    p = fp.param(name)
    return p.choices if p is not None else ("neutral", "release", "continue")


def field_params(
    targets: Sequence[FieldTarget], defaults: FieldValues, owners: Owners
) -> FieldParams:
    """The table for a mission: its targets, its values, and for each setting the mission
    field that owns its range (`owners`: keys telemetry_rate_hz, target_lost, gcs_lost,
    r_min_m, mmsi, and max_speed_mps when `defaults.max_speed_mps` is set).

    USV_TGT_MMSI_HI/LO exist when a target has an MMSI, USV_STANDOFF and USV_RMIN_MARGIN
    when there is a target, USV_SPEED_MAX when the mission's controller applies it.
    """

    def owned(attr: str) -> tuple[Range, str, str]:
        cls, key = owners[attr]
        meta = {f.name: f.metadata for f in dataclasses.fields(cls)}[key]
        return Range.of(cls, key), meta.get("unit", ""), meta.get("doc", "")

    def own(attr: str) -> tuple[Range, str, str]:
        meta = {f.name: f.metadata for f in dataclasses.fields(FieldValues)}[attr]
        return Range.of(FieldValues, attr), meta.get("unit", ""), meta.get("doc", "")

    out = [Param(ENGAGE, True, Range(ge=0, le=1), doc=own("engage")[2])]
    if targets:
        out.append(Param(RMIN_MARGIN, False, *own("rmin_margin_m")))
    if any(t.mmsi is not None for t in targets):
        r, _, _ = owned("mmsi")
        top = r.le if r.le is not None else 999_999_999
        out += [
            Param(MMSI_HI, True, Range(ge=(r.ge or 0) // MMSI_SPLIT, le=top // MMSI_SPLIT),
                  doc="target of interest: its MMSI's first three digits (MMSI // 1e6)"),
            Param(MMSI_LO, True, Range(ge=0, le=min(top, MMSI_SPLIT - 1)),
                  doc="target of interest: its MMSI's last six digits (MMSI % 1e6)"),
        ]  # fmt: skip
    if targets:
        out.append(Param(STANDOFF, False, *owned("r_min_m")))
    if defaults.max_speed_mps is not None:
        out.append(Param(SPEED_MAX, False, *owned("max_speed_mps")))
    for name, attr in ((FS_TGT_LOST, "target_lost"), (FS_GCS_LOST, "gcs_lost")):
        cls, key = owners[attr]
        out.append(Param(name, True, *owned(attr), choices=literal_choices(cls, key)))
    out.append(Param(TELEM_HZ, False, *owned("telemetry_rate_hz")))
    return FieldParams(tuple(out), tuple(targets), defaults)


def default_target(targets: Sequence[FieldTarget]) -> FieldTarget | None:
    """The target of interest until the operator picks another: the first target with an
    MMSI, else the first target."""
    return next((t for t in targets if t.mmsi is not None), targets[0] if targets else None)


# ------------------------------------------------------------------- protocol

#: The requests `serve` answers.
REQUESTS = frozenset(("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"))


def addressed(msg: Any, sysid: int, component: int) -> bool:
    """Whether a parameter request is for us: our system and component; a
    PARAM_REQUEST_LIST also to every component (0, as QGroundControl and MAVProxy without a
    target component send it) of our system or of every system."""
    target = (msg.target_system, msg.target_component)
    if msg.get_type() == "PARAM_REQUEST_LIST":
        return target[0] in (sysid, 0) and target[1] in (component, 0)
    return target == (sysid, component)


def read(fp: FieldParams, fv: FieldValues, msg: Any) -> list[Any]:
    """PARAM_VALUEs answering a PARAM_REQUEST_LIST (all, in index order) or a
    PARAM_REQUEST_READ (by name when param_index is -1, else by index); an unknown name or
    index gets no answer, as on ArduPilot."""
    if msg.get_type() == "PARAM_REQUEST_LIST":
        return [fp.message(fv, n) for n in fp.names()]
    if msg.param_index < 0:
        name = msg.param_id
        return [fp.message(fv, name)] if fp.param(name) is not None else []
    if msg.param_index < len(fp.params):
        return [fp.message(fv, fp.params[msg.param_index].name)]
    return []
