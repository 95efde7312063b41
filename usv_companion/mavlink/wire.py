"""MAVLink 2 framing of one link end, without I/O: shared by the service and the SITL.

`Wire.encode` packs a message (and signs it when signing is on); `Wire.decode` turns
received bytes into messages, dropping what does not parse and, when signing is on, what
`Signing.check` rejects. Every rejection is reported by reason to `on_reject`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from usv_companion.mavlink.signing import Header, Signing, reframe

#: Called with the reason of each rejected packet.
OnReject = Callable[[str], object]
#: Rejection reason of bytes that are not a MAVLink packet (bad CRC, unknown id, garbage).
BAD_PACKET = "undecodable packet"


def _ignore(reason: str) -> None:
    return None


class Wire:
    """One end's encoder (identity, sequence, signing) and parser (framing, signatures)."""

    def __init__(
        self,
        system: int,
        component: int,
        signing: Signing | None = None,
        on_reject: OnReject = _ignore,
    ) -> None:
        self.packer = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.signing = signing
        self.on_reject = on_reject

    def set_identity(self, system: int, component: int) -> None:
        """Source system and component of the packets encoded from now on."""
        self.packer.srcSystem, self.packer.srcComponent = system, component

    def encode(self, msg: Any) -> bytes:
        """One message as a MAVLink 2 packet (signed when signing is on)."""
        buf = bytes(msg.pack(self.packer))
        self.packer.seq = (self.packer.seq + 1) % 256
        return self.signing.sign(buf) if self.signing is not None else buf

    def _restart(self) -> None:
        p = self.parser
        p.buf, p.buf_index, p.expected_length = bytearray(), 0, mavlink.HEADER_LEN_V1 + 2

    def decode(self, data: bytes, datagram: bool = False) -> list[Any]:
        """The accepted messages in received bytes.

        A `datagram` (UDP) holds whole packets: what is left of it unparsed is dropped, so
        a malformed datagram cannot swallow the packets of the next ones.
        """
        try:
            msgs = self.parser.parse_buffer(data) or []
        except Exception:  # pymavlink raises more than MAVError on hostile bytes
            self._restart()
            self.on_reject(BAD_PACKET)
            return []
        if datagram and self.parser.buf_len() > 0:
            self._restart()
            self.on_reject(BAD_PACKET)
        out = []
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                self.on_reject(BAD_PACKET)
                continue
            if self.signing is not None:
                why = self.signing.check(bytes(msg.get_msgbuf()))
                if why is not None:
                    self.on_reject(f"signing: {why}")
                    continue
            out.append(msg)
        return out


def for_log(buf: bytes) -> bytes:
    """A packet as it may be logged: signature block removed (MAVLink guide, Logging)."""
    if buf[:1] == b"\xfd" and len(buf) > 2 and Header(buf).signed:
        return reframe(buf)
    return buf
