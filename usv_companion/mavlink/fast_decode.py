"""A faster decode of one framed packet of a message of scalar fields only (no arrays, no
strings: GLOBAL_POSITION_INT, ATTITUDE, HEARTBEAT and most of what the session reads),
giving the very object pymavlink's `MAVLink.decode` gives.

It does what that decode does for such a message, in the same order and with the same
checks (pymavlink's generated dialect, `MAVLink.decode`): the header, the length, the CRC
with the message's `crc_extra` (pymavlink's own CRC), the payload padded with the
zeros MAVLink 2 trims and cut to the class's `unpacker` size, its fields named by the
class's `ordered_fieldnames`, the message made as its class's constructor makes it: the
attributes that constructor sets, taken once from a message it built (`Layout.template`),
then the fields and what `decode` sets after (the constructor's three Python calls, its own,
the base class's and a header's, spared). Every layout comes from pymavlink's class, none is
written here. It declines (None) whatever it does not decode that way: another message, a
packet pymavlink would refuse (bad CRC or length, unknown magic), or a parser that checks
signatures itself (a secret key set); the caller then asks pymavlink, which decodes or
raises as before.
"""

from __future__ import annotations

from typing import Any, NamedTuple

from pymavlink.dialects.v20 import ardupilotmega as mavlink

#: MAVLink 2 and 1 magic, header lengths, the signed incompat flag and signature length.
V2_MAGIC, V1_MAGIC = mavlink.PROTOCOL_MARKER_V2, mavlink.PROTOCOL_MARKER_V1
V2_HEADER, V1_HEADER = mavlink.HEADER_LEN_V2, mavlink.HEADER_LEN_V1
SIGNED, SIGNATURE_LEN = mavlink.MAVLINK_IFLAG_SIGNED, mavlink.MAVLINK_SIGNATURE_BLOCK_LEN
#: pymavlink's native CRC-16/MCRF4XX (fastcrc's), which its `x25crc` calls where it has one.
MCRF4XX = getattr(mavlink, "mcrf4xx", None)


def crc16(data: bytes, crc_extra: bytes) -> int:
    """The MAVLink CRC of `data` (header after the magic, payload) then `crc_extra`, as
    pymavlink's `x25crc` gives it of the two joined: its native CRC where it has one (the
    two accumulated, not joined: no copy of the packet)."""
    if MCRF4XX is not None:
        return MCRF4XX(crc_extra, MCRF4XX(data, 0xFFFF))
    return mavlink.x25crc(data + crc_extra).crc


class Layout(NamedTuple):
    """What decoding one message class takes, all from the class."""

    cls: type
    unpack: Any  # the class's `unpacker.unpack`
    size: int  # its `unpacker.size`
    names: tuple[str, ...]  # its `ordered_fieldnames`: the unpacked fields' names
    crc_extra: bytes  # its `crc_extra`, as the one byte appended to the CRC's input
    template: dict[str, Any]  # the attributes its constructor sets (fields zero)


def no_arrays(cls: Any) -> bool:
    """Whether every field of a pymavlink message class is one number or one string (char
    array: one `s` of its unpacker)."""
    return all(n == 1 for n in cls.lengths) and "c" not in cls.unpacker.format


def scalar_only(cls: Any) -> bool:
    """Whether every field of a pymavlink message class is one number (no array, no
    string)."""
    return no_arrays(cls) and "s" not in cls.unpacker.format


def zero_message(cls: Any) -> Any:
    """A message of a class without arrays (strings allowed) as its constructor makes it
    of an all-zero payload."""
    zero = cls.unpacker.unpack(bytes(cls.unpacker.size))
    return cls(*[zero[i] for i in cls.orders])


def layout(cls: Any) -> Layout:
    """The layout of one pymavlink message class."""
    u = cls.unpacker
    return Layout(cls, u.unpack, u.size, tuple(cls.ordered_fieldnames),
                  bytes((cls.crc_extra,)), vars(zero_message(cls)))  # fmt: skip


def layouts() -> dict[int, Layout]:
    """The layout of every message of the dialect whose fields are all scalars."""
    return {i: layout(cls) for i, cls in mavlink.mavlink_map.items() if scalar_only(cls)}


#: The message ids decoded here.
LAYOUTS = layouts()


def decode(parser: Any, packet: bytes) -> Any | None:
    """The message of one whole packet as `parser.decode(bytearray(packet))` gives it, or
    None where this does not decode it (see the module docstring)."""
    if parser.signing.secret_key is not None:
        return None
    n = len(packet)
    if n < V1_HEADER:
        return None
    if packet[0] == V2_MAGIC:
        if n < V2_HEADER:
            return None
        header_len = V2_HEADER
        mlen, incompat, compat, seq, system, component = packet[1:7]
        msg_id = packet[7] | packet[8] << 8 | packet[9] << 16
    elif packet[0] == V1_MAGIC:
        header_len = V1_HEADER
        mlen, seq, system, component, msg_id = packet[1:6]
        incompat = compat = 0
    else:
        return None
    signature_len = SIGNATURE_LEN if incompat & SIGNED else 0
    layout = LAYOUTS.get(msg_id)
    end = n - 2 - signature_len
    if layout is None or mlen != end - header_len:
        return None
    crc = packet[end] | packet[end + 1] << 8
    if not (crc == crc16(packet[1:end], layout.crc_extra) or mavlink.MAVLINK_IGNORE_CRC):
        return None
    if signature_len:
        parser.signing.sig_count += 1
    msgbuf = bytearray(packet)
    payload = packet[header_len:end]
    if len(payload) < layout.size:
        payload += bytes(layout.size - len(payload))
    # as the constructor makes it (the template's attributes in its order), then its fields
    attrs = layout.template.copy()
    attrs.update(zip(layout.names, layout.unpack(payload[: layout.size]), strict=True))
    attrs["_msgbuf"] = msgbuf
    attrs["_payload"] = msgbuf[6:end]
    attrs["_crc"] = crc
    attrs["_header"] = mavlink.MAVLink_header(
        msg_id, incompat, compat, mlen, seq, system, component
    )
    m = layout.cls.__new__(layout.cls)
    m.__dict__ = attrs
    return m
