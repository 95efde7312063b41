"""A faster pack of a message of scalar fields only (RC_CHANNELS_OVERRIDE, the setpoint, and
most of what the service sends) as MAVLink 2, giving the very bytes pymavlink's `pack` gives.

It does what `MAVLink_message._pack` does (pymavlink's generated dialect), in the same
order: the fields packed by the class's `unpacker` in its `ordered_fieldnames`' order, the
trailing zero bytes trimmed (all but the first), pymavlink's header object packed, the CRC
with the class's `crc_extra` (pymavlink's own CRC), and it leaves on the message what
`_pack` leaves (`_payload`, `_header`, `_msgbuf`, `_crc`). It declines (None) whatever it
does not pack that way: another message, or a packer that signs (pymavlink's own signing;
the service signs with `mavlink.signing` after packing).
"""

from __future__ import annotations

import struct
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from usv_companion.mavlink.fast_decode import crc16, scalar_only

#: The CRC as `_pack` appends it.
CRC = struct.Struct("<H")


def packers() -> dict[type, tuple[Any, tuple[str, ...], bytes]]:
    """Each scalar message class's `unpacker.pack`, `ordered_fieldnames` and `crc_extra`
    byte (none unless the dialect packs MAVLink 2)."""
    if float(mavlink.WIRE_PROTOCOL_VERSION) != 2.0:
        return {}
    return {
        cls: (cls.unpacker.pack, tuple(cls.ordered_fieldnames), bytes((cls.crc_extra,)))
        for cls in mavlink.mavlink_map.values()
        if scalar_only(cls)
    }


#: The classes packed here.
PACKERS = packers()


def encode(msg: Any, packer: Any) -> bytes | None:
    """`bytes(msg.pack(packer))`, or None where this does not pack it (see the module
    docstring)."""
    how = PACKERS.get(type(msg))
    if how is None or packer.signing.sign_outgoing:
        return None
    pack, names, crc_extra = how
    full = pack(*[getattr(msg, name) for name in names])
    payload = full.rstrip(b"\x00") or full[:1]
    header = mavlink.MAVLink_header(
        msg._header.msgId, 0, 0, len(payload), packer.seq, packer.srcSystem, packer.srcComponent
    )
    buf = bytearray(header.pack())
    buf += payload
    data = bytes(buf[1:]) + crc_extra
    crc = crc16(data)
    msg._payload, msg._header, msg._crc = payload, header, crc
    buf += CRC.pack(crc)
    msg._msgbuf = buf
    return bytes(buf)
