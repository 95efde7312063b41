"""MAVLink 2 message signing, verified here rather than by pymavlink.

The signature of a packet is the first 6 bytes of SHA-256(secret key + the packet up to and
including link id and timestamp); the timestamp counts 10 µs units since 2015-01-01 GMT and
must grow on every packet of a stream (link id, system, component). The rules followed are
the MAVLink guide's (en/guide/message_signing.md):

- incoming: unsigned packets are rejected unless their message is on the allow-list; a
  signed packet is rejected if its signature is wrong, if its timestamp is not above the
  last one of its stream (a replay), or, for a stream not seen before, if its timestamp is
  more than one minute behind ours — except before the first authentic packet (below);
- the per-stream table and our own timestamp are updated **only after** the signature has
  been checked. pymavlink stores the timestamp first (`MAVLink.check_signature`), so one
  forged packet with a far-future timestamp locks the genuine sender out; that is why the
  service parses with pymavlink's signing off and verifies each packet with `Signing.check`;
- outgoing: our timestamp is max(last + 1, the clock's), so it never goes backwards even if
  the clock does; it is persisted with a reserve (`RESERVE`): a timestamp above the stored
  value is never sent before the store holds timestamp + RESERVE, so after a crash or a
  reboot without a clock the first timestamp is still above every one sent before.

Clock skew at start-up. A Raspberry Pi without RTC or GPS can be minutes off the autopilot,
whose own timestamp starts at its stored one + 60 s until GPS time arrives. If ours is more
than the window ahead, the autopilot's first packet looks like an old new stream, and with
the plain rule the service would never talk to it. As ArduPilot's own link does, our
outgoing timestamp follows the newest authentic timestamp heard (raised to the peer's,
never lowered), and a new stream whose first packet is more than the window behind ours is
accepted when its signature is right **and no authentic packet of any stream has been
accepted since start-up**: exactly the boot-time skew case. That stream is recorded (its
later packets must increase), our timestamp is not lowered, and from then on the window
applies to every new stream again. `skewed_stream` tells which stream came in so and how far
behind (for a log line).

Trade-off (replay). Until the genuine autopilot is heard, an attacker who recorded authentic
packets of an earlier session can replay them, however old, and they are accepted — as one
stream only, whose later packets must increase, and only before any genuine packet arrived.
When the genuine sender then uses that stream with higher timestamps the replay ends; if
the replayed packets are of another stream, or have higher timestamps than the genuine
sender's skewed clock, the genuine packets are rejected (denial of service, the same as
without this exception). After the first authentic packet nothing old is accepted.

The key is held by `Signing` only; it is never logged, printed or put in a repr.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import struct
import time
from collections.abc import Callable, Collection
from dataclasses import dataclass
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from usv_companion.schema import ConfigError, SetupError, spec

#: 2015-01-01T00:00:00Z as a UNIX time.
EPOCH_2015_UNIX_S = 1420070400
#: Timestamp units per second (10 µs).
UNITS_PER_S = 100_000
#: A new stream's first timestamp may be at most this far behind ours (one minute).
NEW_STREAM_WINDOW = 60 * UNITS_PER_S
#: How far ahead of the sent timestamps the persisted one is kept (one minute).
RESERVE = 60 * UNITS_PER_S
#: MAVLink 2 framing.
STX_V1, STX_V2 = 0xFE, 0xFD
HEADER_LEN = 10
IFLAG_SIGNED = 0x01
SIGNATURE_LEN = 13


_MESSAGE_NAMES = frozenset(m.msgname for m in mavlink.mavlink_map.values())


@dataclass(frozen=True)
class SigningConfig:
    """MAVLink 2 signing of one end of the link (README, Security); off unless a key is named."""

    key_file: str | None = spec(
        None,
        doc="file holding the 32-byte secret key as 64 hex digits (`usv-companion key` makes "
        "one); signing is on when this or `passphrase_file` is set",
    )
    passphrase_file: str | None = spec(
        None,
        doc="file holding a passphrase (one line); the key is its SHA-256, as MAVProxy's "
        "`signing setup PASSPHRASE` makes it",
    )
    timestamp_file: str | None = spec(
        None,
        doc="where the signing timestamp is kept across restarts (default: the key or "
        "passphrase file's path + `.service-timestamp` or `.sitl-timestamp`)",
    )
    allow_unsigned: list[str] = spec(
        ["RADIO_STATUS"], doc="messages accepted unsigned (MAVLink message names)"
    )
    link_id: int = spec(0, doc="link id put in our signatures", ge=0, le=255)

    def check(self) -> None:
        if self.key_file is not None and self.passphrase_file is not None:
            raise ConfigError(
                "passphrase_file", "give either key_file or passphrase_file, not both"
            )
        for i, name in enumerate(self.allow_unsigned):
            if name not in _MESSAGE_NAMES:
                raise ConfigError(f"allow_unsigned[{i}]", f"unknown MAVLink message {name!r}")

    @property
    def enabled(self) -> bool:
        """Whether a key is configured."""
        return self.key_file is not None or self.passphrase_file is not None


def key_from_passphrase(passphrase: str) -> bytes:
    """The 32-byte key of a passphrase: its SHA-256, as MAVProxy's `signing setup` makes it."""
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def parse_hex_key(text: str) -> bytes:
    """A key written as 64 hexadecimal digits (whitespace ignored); ValueError otherwise."""
    digits = "".join(text.split())
    if len(digits) != 64:
        raise ValueError(f"expected 64 hexadecimal digits, found {len(digits)} characters")
    try:
        return bytes.fromhex(digits)
    except ValueError:
        raise ValueError("expected 64 hexadecimal digits (0-9, a-f)") from None


def timestamp_of(unix_s: float) -> int:
    """The signing timestamp of a UNIX time (0 before 2015)."""
    return int((max(unix_s, EPOCH_2015_UNIX_S) - EPOCH_2015_UNIX_S) * UNITS_PER_S)


def frame(
    msg_id: int,
    payload: bytes,
    seq: int,
    system: int,
    component: int,
    key: bytes | None = None,
    link_id: int = 0,
    timestamp: int = 0,
    compat_flags: int = 0,
) -> bytes:
    """A MAVLink 2 packet with its CRC (the dialect's CRC_EXTRA) and, with a key, signed."""
    crc_extra = mavlink.mavlink_map[msg_id].crc_extra if msg_id in mavlink.mavlink_map else 0
    incompat = IFLAG_SIGNED if key is not None else 0
    header = struct.pack(
        "<BBBBBBB", STX_V2, len(payload), incompat, compat_flags, seq & 0xFF, system, component
    ) + (msg_id & 0xFFFFFF).to_bytes(3, "little")
    crc = mavlink.x25crc(header[1:] + payload + bytes([crc_extra]))
    buf = header + payload + struct.pack("<H", crc.crc)
    if key is None:
        return buf
    buf += bytes([link_id & 0xFF]) + (timestamp & 0xFFFFFFFFFFFF).to_bytes(6, "little")
    return buf + hashlib.sha256(key + buf).digest()[:6]


class Header:
    """The fields of a MAVLink 2 packet's header, and where its payload is."""

    def __init__(self, buf: bytes) -> None:
        if len(buf) < HEADER_LEN + 2 or buf[0] != STX_V2:
            raise ValueError("not a MAVLink 2 packet")
        self.length, self.incompat, self.compat, self.seq, self.system, self.component = buf[1:7]
        self.msg_id = int.from_bytes(buf[7:10], "little")
        self.signed = bool(self.incompat & IFLAG_SIGNED)

    def payload(self, buf: bytes) -> bytes:
        return buf[HEADER_LEN : HEADER_LEN + self.length]


def reframe(buf: bytes, key: bytes | None = None, link_id: int = 0, timestamp: int = 0) -> bytes:
    """A MAVLink 2 packet framed again: signed with `key`, or unsigned (signature removed)."""
    h = Header(buf)
    return frame(
        h.msg_id, h.payload(buf), h.seq, h.system, h.component, key, link_id, timestamp, h.compat
    )


class TimestampStore:
    """The signing timestamp on disk: one decimal number, replaced atomically."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def load(self) -> int:
        """The stored timestamp (0 if there is none yet)."""
        try:
            return int(self.path.read_text().strip() or 0)
        except FileNotFoundError:
            return 0
        except ValueError:
            raise SetupError(f"{self.path}: not a signing timestamp") from None

    def save(self, timestamp: int) -> None:
        """Write the timestamp (write a temporary file, fsync, rename over the old one)."""
        tmp = self.path.with_name(self.path.name + ".tmp")
        with tmp.open("w") as f:
            f.write(f"{timestamp}\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path)


class Signing:
    """One link's signing state: the key, our timestamp and the last timestamp per stream."""

    def __init__(
        self,
        key: bytes,
        allow_unsigned: Collection[int] = (),
        store: TimestampStore | None = None,
        link_id: int = 0,
        clock: Callable[[], float] = time.time,
    ) -> None:
        if len(key) != 32:
            raise ValueError("a signing key is 32 bytes")
        self._key = key
        self.allow_unsigned = frozenset(allow_unsigned)
        self.store = store
        self.link_id = link_id
        self.clock = clock
        self.timestamp = max(store.load() if store else 0, timestamp_of(clock()))
        self._reserved = self.timestamp
        self.streams: dict[tuple[int, int, int], int] = {}
        #: Whether an authentic signed packet was accepted since start-up.
        self.authentic_seen = False
        #: The stream (link id, system, component) accepted although its first packet was
        #: more than the new-stream window behind our timestamp, and how far (s); or None.
        self.skewed_stream: tuple[tuple[int, int, int], float] | None = None

    def __repr__(self) -> str:
        return f"Signing(link_id={self.link_id}, timestamp={self.timestamp})"

    def check(self, buf: bytes) -> str | None:
        """Why an incoming packet is rejected, or None if it is accepted."""
        if buf[:1] == bytes([STX_V1]):
            return None if len(buf) > 5 and buf[5] in self.allow_unsigned else "unsigned"
        h = Header(buf)
        if not h.signed:
            return None if h.msg_id in self.allow_unsigned else "unsigned"
        if len(buf) != HEADER_LEN + h.length + 2 + SIGNATURE_LEN:
            return "bad signature"
        expected = hashlib.sha256(self._key + buf[:-6]).digest()[:6]
        if not hmac.compare_digest(expected, buf[-6:]):
            return "bad signature"
        stream = (buf[-13], h.system, h.component)
        stamp = int.from_bytes(buf[-12:-6], "little")
        last = self.streams.get(stream)
        if last is not None and stamp <= last:
            return "replayed (old signing timestamp)"
        if last is None and stamp + NEW_STREAM_WINDOW < self.timestamp:
            if self.authentic_seen:
                return "old signing timestamp on a new stream"
            # boot-time clock skew: the first authentic packet since start-up
            self.skewed_stream = (stream, (self.timestamp - stamp) / UNITS_PER_S)
        self.streams[stream] = stamp
        self.timestamp = max(self.timestamp, stamp)
        self.authentic_seen = True
        return None

    def sign(self, buf: bytes) -> bytes:
        """An outgoing MAVLink 2 packet signed with the next timestamp."""
        self.timestamp = max(self.timestamp + 1, timestamp_of(self.clock()))
        if self.store is not None and self.timestamp >= self._reserved:
            self._reserved = self.timestamp + RESERVE
            self.store.save(self._reserved)
        return reframe(buf, self._key, self.link_id, self.timestamp)

    def close(self) -> None:
        """Persist the timestamp to start from next time (a clean stop needs no reserve)."""
        if self.store is not None:
            self.store.save(self.timestamp + 1)


def message_ids(names: Collection[str]) -> list[int]:
    """Message ids of MAVLink message names (KeyError on an unknown name)."""
    by_name = {m.msgname: i for i, m in mavlink.mavlink_map.items()}
    return [by_name[n] for n in names]


def read_key(cfg: SigningConfig) -> bytes | None:
    """The key a signing section names (None when signing is off); SetupError if unusable."""
    path = cfg.key_file or cfg.passphrase_file
    if path is None:
        return None
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as e:
        raise SetupError(f"{path}: cannot read the signing key ({e.strerror})") from None
    if cfg.passphrase_file is not None:
        passphrase = text.rstrip("\r\n")
        if not passphrase:
            raise SetupError(f"{path}: the passphrase file is empty")
        return key_from_passphrase(passphrase)
    try:
        return parse_hex_key(text)
    except ValueError as e:
        raise SetupError(f"{path}: not a signing key: {e}") from None


def open_signing(
    cfg: SigningConfig, role: str, clock: Callable[[], float] = time.time
) -> Signing | None:
    """The signing state a section configures for `role` ('service' or 'sitl'), or None."""
    key = read_key(cfg)
    if key is None:
        return None
    stamp_path = cfg.timestamp_file or f"{cfg.key_file or cfg.passphrase_file}.{role}-timestamp"
    return Signing(
        key,
        message_ids(cfg.allow_unsigned),
        TimestampStore(Path(stamp_path)),
        cfg.link_id,
        clock,
    )
