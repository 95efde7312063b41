"""MAVLink 2 framing of one link end, without I/O: shared by the service and the SITL.

`Wire.encode` packs a message (and signs it when signing is on); `Wire.decode` turns
received bytes into messages, dropping what does not parse and, when signing is on, what
`Signing.check` rejects. Every rejection is reported by reason to `on_reject`.

With `wanted` (a set of message ids), a datagram's packets are framed here first, from
their headers (`frames`), and only those with a wanted id are decoded, each by
`fast_decode` (a message of scalar fields) or else pymavlink's `MAVLink.decode` directly
(both check its length and CRC and give the same message; pymavlink's byte-wise parser,
which a framed packet does not need, is skipped), then `Signing.check` checks its signature; the
others are handed back as raw bytes, unchecked, for the log. Bytes that do not frame as a
whole packet go to the byte-wise parser as before. A byte stream (serial, TCP) is parsed
whole.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from usv_companion.mavlink import fast_decode, fast_encode
from usv_companion.mavlink.signing import Signing, reframe

#: Called with the reason of each rejected packet.
OnReject = Callable[[str], object]
#: Rejection reason of bytes that are not a MAVLink packet (bad CRC, unknown id, garbage).
BAD_PACKET = "undecodable packet"


#: MAVLink 2: header (magic, len, incompat, compat, seq, sys, comp, id x 3), CRC, signature.
V2_HEADER, V1_HEADER, CRC_LEN, SIGNATURE_LEN = 10, 6, 2, 13
#: The one MAVLink 2 incompat flag defined (signed); a packet with any other is refused, as
#: pymavlink's parser refuses it.
SIGNED_FLAG = 0x01


def _ignore(reason: str) -> None:
    return None


def packet_size(data: bytes, i: int) -> tuple[int, int] | None:
    """(size, message id) of the packet whose header starts at data[i], from the header
    alone (None: no whole header there)."""
    n = len(data)
    if data[i] == 0xFD and i + V2_HEADER <= n:
        size = V2_HEADER + data[i + 1] + CRC_LEN + (SIGNATURE_LEN if data[i + 2] & 1 else 0)
        return size, data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
    if data[i] == 0xFE and i + V1_HEADER <= n:
        return V1_HEADER + data[i + 1] + CRC_LEN, data[i + 5]
    return None


def frames(data: bytes) -> tuple[list[tuple[int, bytes]], bytes]:
    """The whole packets at the start of `data` as (message id, packet), framed by their
    headers only (nothing checked), and the bytes left over from the first that do not
    frame."""
    out = []
    i = 0
    while i < len(data):
        head = packet_size(data, i)
        if head is None or i + head[0] > len(data):
            break
        out.append((head[1], data[i : i + head[0]]))
        i += head[0]
    return out, data[i:]


class Wire:
    """One end's encoder (identity, sequence, signing) and parser (framing, signatures)."""

    def __init__(
        self,
        system: int,
        component: int,
        signing: Signing | None = None,
        on_reject: OnReject = _ignore,
        wanted: frozenset[int] | None = None,
    ) -> None:
        self.packer = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.signing = signing
        self.on_reject = on_reject
        self.wanted = wanted

    def set_identity(self, system: int, component: int) -> None:
        """Source system and component of the packets encoded from now on."""
        self.packer.srcSystem, self.packer.srcComponent = system, component

    def encode(self, msg: Any) -> bytes:
        """One message as a MAVLink 2 packet (signed when signing is on): `fast_encode`'s
        pack where it can, else pymavlink's (the same bytes)."""
        buf = fast_encode.encode(msg, self.packer)
        if buf is None:
            buf = bytes(msg.pack(self.packer))
        self.packer.seq = (self.packer.seq + 1) % 256
        return self.signing.sign(buf) if self.signing is not None else buf

    def _restart(self) -> None:
        p = self.parser
        p.buf, p.buf_index, p.expected_length = bytearray(), 0, mavlink.HEADER_LEN_V1 + 2

    def decode(self, data: bytes, datagram: bool = False) -> list[Any]:
        """The accepted messages in received bytes (and, with `wanted`, the raw packets of a
        datagram not wanted, as `bytes`, in their place).

        A `datagram` (UDP) holds whole packets: what is left of it unparsed is dropped, so
        a malformed datagram cannot swallow the packets of the next ones.
        """
        if not datagram or self.wanted is None:
            return self._decode(data, datagram)
        packets, rest = frames(data)
        out: list[Any] = []
        wanted = self.wanted
        for msg_id, packet in packets:
            if msg_id not in wanted:
                out.append(packet)
            elif (msg := self._decode_packet(packet)) is not None:
                out.append(msg)
        return out + self._decode(rest, True) if rest else out

    def _decode_packet(self, packet: bytes) -> Any | None:
        """One framed packet's accepted message (None: rejected): `fast_decode`, else
        pymavlink's `decode` (no byte-wise parsing), then `_accepted`."""
        if packet[0] == 0xFD and packet[2] & ~SIGNED_FLAG:
            self.on_reject(BAD_PACKET)
            return None
        msg = fast_decode.decode(self.parser, packet)
        if msg is None:
            try:
                msg = self.parser.decode(bytearray(packet))
            except Exception:  # pymavlink raises more than MAVError on hostile bytes
                self.on_reject(BAD_PACKET)
                return None
        return self._accepted(msg)

    def _decode(self, data: bytes, datagram: bool) -> list[Any]:
        try:
            msgs = self.parser.parse_buffer(data) or []
        except Exception:  # pymavlink raises more than MAVError on hostile bytes
            self._restart()
            self.on_reject(BAD_PACKET)
            return []
        if datagram and self.parser.buf_len() > 0:
            self._restart()
            self.on_reject(BAD_PACKET)
        return self._accept(msgs)

    def _accept(self, msgs: list[Any]) -> list[Any]:
        """The decoded messages that are not bad data and pass the signature check."""
        return [msg for msg in msgs if self._accepted(msg) is not None]

    def _accepted(self, msg: Any) -> Any | None:
        """`msg` if it is not bad data and passes the signature check, else None (rejected)."""
        if msg.get_type() == "BAD_DATA":
            self.on_reject(BAD_PACKET)
            return None
        if self.signing is not None:
            why = self.signing.check(bytes(msg.get_msgbuf()))
            if why is not None:
                self.on_reject(f"signing: {why}")
                return None
        return msg


def for_log(buf: bytes) -> bytes:
    """A packet as it may be logged: signature block removed (MAVLink guide, Logging)."""
    if buf[:1] == b"\xfd" and len(buf) > 2 and buf[2] & SIGNED_FLAG:  # MAVLink 2, signed
        return reframe(buf)
    return buf
