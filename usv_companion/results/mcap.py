"""A service run as one MCAP file (the `mcap` package, the `export` extra).

Channels, JSON-encoded (`message_encoding` "json"), each with a JSON schema
(`encoding` "jsonschema"), so that Foxglove and PlotJuggler open the file:

- `/mavlink/<direction>/<TYPE>`: every decoded message of the tlog, one channel per message
  type and direction (`folder.TO_SERVICE`, `FROM_SERVICE`); the schema of a type is
  made from pymavlink's own field table (names, C types, array lengths, units, enums). A
  message is its `to_dict()` (char arrays as strings) plus `header` (srcSystem,
  srcComponent, seq); NaN and infinities, which JSON cannot hold, are null.
- `/controller`: one message per controller.csv row, its columns as fields.

Log time (= publish time) is the tlog stamp in ns, as written; a controller sample is logged
at the stamp of its trajectory time (`RunClock`), or at its `t` when the run has no clock.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from mcap.writer import Writer
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from usv_companion.results.folder import RunFolder

CONTROLLER_TOPIC = "/controller"
PROFILE, LIBRARY = "", "usv-companion"
_INTEGER = ("int8_t", "uint8_t", "int16_t", "uint16_t", "int32_t", "uint32_t", "int64_t",
            "uint64_t", "uint8_t_mavlink_version")  # fmt: skip
_NUMBER = {"type": ["number", "null"]}


def topic(direction: str, kind: str) -> str:
    """The channel of one message type in one direction."""
    return f"/mavlink/{direction}/{kind}"


def message_schema(cls: Any) -> dict[str, Any]:
    """The JSON schema of a pymavlink message class (its field table)."""
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    props: dict[str, Any] = {"mavpackettype": {"type": "string", "const": cls.msgname}}
    for name, ctype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        item = {"type": "integer"} if ctype in _INTEGER else dict(_NUMBER)
        if ctype == "char":
            prop: dict[str, Any] = {"type": "string", "maxLength": lengths[name] or 1}
        elif lengths[name]:
            prop = {"type": "array", "items": item, "maxItems": lengths[name]}
        else:
            prop = item
        notes = [cls.fieldunits_by_name.get(name, ""), cls.fieldenums_by_name.get(name, "")]
        if any(notes):
            prop["description"] = "; ".join(n for n in notes if n)
        props[name] = prop
    props["header"] = {
        "type": "object",
        "properties": {k: {"type": "integer"} for k in ("srcSystem", "srcComponent", "seq")},
    }
    return {"title": cls.msgname, "type": "object", "properties": props}


def controller_schema(columns: Sequence[str]) -> dict[str, Any]:
    """The JSON schema of a controller sample (one controller.csv row of these columns)."""
    return {
        "title": "usv_companion.ControllerSample",
        "type": "object",
        "properties": {c: dict(_NUMBER) for c in columns},
    }


def _plain(v: Any) -> Any:
    """A field value JSON can hold: bytes as a list of ints, non-finite floats as None."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, (bytes, bytearray)):
        return list(v)
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return v


def message_json(msg: Any) -> dict[str, Any]:
    """One MAVLink message as its channel's JSON object."""
    out = {k: _plain(v) for k, v in msg.to_dict().items()}
    out["header"] = {
        "srcSystem": msg.get_srcSystem(),
        "srcComponent": msg.get_srcComponent(),
        "seq": msg.get_seq(),
    }
    return out


def _encode(obj: dict[str, Any]) -> bytes:
    return json.dumps(obj, allow_nan=False, separators=(",", ":")).encode()


def write_mcap(run: RunFolder, out: Path) -> dict[str, Any]:
    """Write the run's MCAP file; what was written (counts by topic)."""
    items: list[tuple[int, str, bytes]] = []  # (log time ns, topic, data)
    classes: dict[str, Any] = {}
    for r in run.tlog.records:
        kind = r.msg.get_type()
        classes.setdefault(kind, mavlink.mavlink_map[r.msg.get_msgId()])
        items.append((r.stamp_us * 1000, topic(r.direction, kind), _encode(message_json(r.msg))))
    s = run.samples
    for i in range(len(s["t"])):
        t = float(s["t"][i])
        when = run.clock.stamp_us(t) * 1000 if run.clock is not None else round(t * 1e9)
        row = {c: _plain(float(s[c][i])) for c in s}
        items.append((max(0, when), CONTROLLER_TOPIC, _encode(row)))
    items.sort(key=lambda it: it[0])
    out.parent.mkdir(parents=True, exist_ok=True)
    counts: Counter[str] = Counter()
    with out.open("wb") as f:
        writer = Writer(f)
        writer.start(profile=PROFILE, library=LIBRARY)
        schemas = {
            kind: writer.register_schema(
                name=kind, encoding="jsonschema", data=_encode(message_schema(cls))
            )
            for kind, cls in sorted(classes.items())
        }
        schemas[CONTROLLER_TOPIC] = writer.register_schema(
            name="usv_companion.ControllerSample", encoding="jsonschema",
            data=_encode(controller_schema(list(s))),
        )  # fmt: skip
        channels: dict[str, int] = {}
        for when, name, data in items:
            if name not in channels:
                kind = name.rsplit("/", 1)[-1] if name != CONTROLLER_TOPIC else name
                channels[name] = writer.register_channel(
                    topic=name, message_encoding="json", schema_id=schemas[kind]
                )
            writer.add_message(
                channel_id=channels[name], log_time=when, data=data, publish_time=when,
                sequence=counts[name],
            )  # fmt: skip
            counts[name] += 1
        if CONTROLLER_TOPIC not in channels:
            writer.register_channel(
                topic=CONTROLLER_TOPIC, message_encoding="json",
                schema_id=schemas[CONTROLLER_TOPIC],
            )  # fmt: skip
        writer.finish()
    return {
        "out": str(out),
        "mavlink_messages": len(run.tlog.records),
        "controller_samples": len(s["t"]),
        "channels": len(set(channels) | {CONTROLLER_TOPIC}),
        "messages_by_topic": dict(sorted(counts.items())),
    }
