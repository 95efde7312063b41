"""A faster pack of a message of scalar and string fields only, no other arrays
(RC_CHANNELS_OVERRIDE, the setpoint; NAMED_VALUE_FLOAT, the telemetry; STATUSTEXT; most of
what the service sends) as MAVLink 2, giving the very bytes pymavlink's `pack` gives.

It does what `MAVLink_message._pack` does (pymavlink's generated dialect), in the same
order: the fields packed by the class's `unpacker` in its `ordered_fieldnames`' order (read
in one call, `operator.attrgetter`; a string field, as the class's `pack` reads it, by the
raw bytes its constructor keeps, `_NAME_raw`), the trailing zero bytes trimmed (all but the first),
the header packed as pymavlink's header object packs it (in the packer's own MAVLink 2
header layout, `mav20_unpacker`), the CRC with the class's `crc_extra` (pymavlink's own
CRC), and it leaves on the message what `_pack` leaves (`_payload`, `_header`, `_msgbuf`,
`_crc`). It declines (None) whatever it does not pack that way: another message, or a
packer that signs (pymavlink's own signing; the service signs with `mavlink.signing` after
packing).
"""

from __future__ import annotations

import operator
import struct
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from usv_companion.mavlink.fast_decode import crc16, no_arrays, zero_message

#: The CRC as `_pack` appends it.
CRC = struct.Struct("<H")
#: The magic of a MAVLink 2 header, as its layout's first field (`c`) takes it.
V2_MAGIC = bytes((mavlink.PROTOCOL_MARKER_V2,))
#: What packing one class takes: its `unpacker.pack`, a getter of its fields in
#: `ordered_fieldnames`' order, and its `crc_extra` byte.
Packer = tuple[Any, Callable[[Any], tuple[Any, ...]], bytes]


def field_getter(names: tuple[str, ...]) -> Callable[[Any], tuple[Any, ...]]:
    """A message's values of `names`, as a tuple (attrgetter gives one name's bare)."""
    get = operator.attrgetter(*names)
    return (lambda msg: (get(msg),)) if len(names) == 1 else get


def packed_names(cls: Any) -> tuple[str, ...]:
    """The attributes the class's `pack` hands its unpacker, in wire order: a field's own,
    or the raw bytes its constructor keeps of a string (`_NAME_raw`)."""
    made = vars(zero_message(cls))
    return tuple(f"_{n}_raw" if f"_{n}_raw" in made else n for n in cls.ordered_fieldnames)


def packers() -> dict[type, Packer]:
    """Each `no_arrays` message class's `Packer` (none unless the dialect packs MAVLink 2)."""
    if float(mavlink.WIRE_PROTOCOL_VERSION) != 2.0:
        return {}
    return {
        cls: (cls.unpacker.pack, field_getter(packed_names(cls)), bytes((cls.crc_extra,)))
        for cls in mavlink.mavlink_map.values()
        if no_arrays(cls)
    }


#: The classes packed here.
PACKERS = packers()


def encode(msg: Any, packer: Any) -> bytes | None:
    """`bytes(msg.pack(packer))`, or None where this does not pack it (see the module
    docstring)."""
    how = PACKERS.get(type(msg))
    if how is None or packer.signing.sign_outgoing:
        return None
    pack, fields, crc_extra = how
    full = pack(*fields(msg))
    payload = full.rstrip(b"\x00") or full[:1]
    msg_id, mlen = msg._header.msgId, len(payload)
    seq, system, component = packer.seq, packer.srcSystem, packer.srcComponent
    head = packer.mav20_unpacker.pack(
        V2_MAGIC, mlen, 0, 0, seq, system, component, msg_id & 0xFFFF, msg_id >> 16
    )
    crc = crc16(head[1:] + payload, crc_extra)
    buf = head + payload + CRC.pack(crc)
    msg._payload, msg._crc, msg._msgbuf = payload, crc, bytearray(buf)
    msg._header = mavlink.MAVLink_header(msg_id, 0, 0, mlen, seq, system, component)
    return buf
