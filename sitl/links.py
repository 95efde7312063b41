"""UDP endpoints of the SITL, named as pymavlink names them; the only socket code.

- `udpout:HOST:PORT` sends to HOST:PORT from an ephemeral port, whether or not anyone
  listens, and also answers whoever else sends to that port;
- `udpin:HOST:PORT` (or `udp:`) listens on HOST:PORT and sends to every peer heard from in
  the last `PEER_TIMEOUT_S` seconds.

Each link has its own `Wire` (MAVLink 2 encoder with sequence numbers per link, system 1
component 1, and parser; signing when configured). Every datagram sent passes through a
`drop()` callable (packet loss); rejected incoming packets are counted by reason.
"""

from __future__ import annotations

import ipaddress
import socket
import time
from collections import Counter
from collections.abc import Callable, Iterable
from typing import NamedTuple

from usv_companion.mavlink import protocol
from usv_companion.mavlink.signing import Signing
from usv_companion.mavlink.wire import Wire

from .autopilot import COMPID, SYSID, Message
from .faults import Shaper

#: A udpin peer silent for this long (wall clock) is no longer sent to.
PEER_TIMEOUT_S = 30.0
#: The endpoint the SITL serves when none is given: the service's default `udpin:0.0.0.0:14550`.
DEFAULT_OUT = "udpout:127.0.0.1:14550"

Address = tuple[str, int]


class Endpoint(NamedTuple):
    """A parsed endpoint: `udpin` or `udpout`, host and port."""

    kind: str
    host: str
    port: int


def parse_udp_endpoint(text: str) -> Endpoint:
    """`udpout:HOST:PORT` / `udpin:HOST:PORT` / `udp:HOST:PORT`; ValueError if malformed."""
    kind, host, port = protocol.parse_endpoint(text)
    if kind not in ("udpin", "udpout"):
        raise ValueError(f"{text!r}: the SITL serves udpout:HOST:PORT or udpin:HOST:PORT")
    return Endpoint(kind, host, port)


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(socket.gethostbyname(host)).is_loopback
    except (OSError, ValueError):
        return False


class UdpLink:
    """One endpoint: a non-blocking UDP socket, its peers, a `Wire` and a fault `Shaper`."""

    def __init__(
        self,
        endpoint: str,
        drop: Callable[[], bool] = lambda: False,
        signing: Signing | None = None,
        shaper: Shaper | None = None,
    ) -> None:
        self.endpoint = parse_udp_endpoint(endpoint)
        self.name = endpoint
        self.drop = drop
        self.shaper = shaper
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        kind, host, port = self.endpoint
        self.fixed: Address | None = None
        if kind == "udpin":
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.sock.bind((host, port))
        else:
            self.fixed = (socket.gethostbyname(host), port)
            self.sock.bind(("127.0.0.1" if _is_loopback(host) else "0.0.0.0", 0))
        self.peers: dict[Address, float] = {}
        self.rejected: Counter[str] = Counter()
        self.wire = Wire(SYSID, COMPID, signing, self._reject)
        self.sent = 0
        self.dropped = 0

    def _reject(self, reason: str) -> None:
        self.rejected[reason] += 1

    def destinations(self, now: float) -> list[Address]:
        """Where a datagram goes: the fixed udpout address and the live peers."""
        out = [a for a, heard in self.peers.items() if now - heard <= PEER_TIMEOUT_S]
        if self.fixed is not None and self.fixed not in self.peers:
            out.append(self.fixed)
        return out

    def write(self, buf: bytes) -> None:
        """Send one packet to every destination (unless `drop()` loses it)."""
        for addr in self.destinations(time.monotonic()):
            if self.drop():
                self.dropped += 1
                continue
            try:
                self.sock.sendto(buf, addr)
                self.sent += 1
            except OSError:
                pass  # nobody listening, or a full buffer: UDP is lossy, keep going

    def send(self, msgs: Iterable[Message], t: float = 0.0, component: int = COMPID) -> None:
        """Encode and send messages at simulated time t (through the shaper, if any), from
        `component` of the vehicle's system."""
        self.wire.set_identity(SYSID, component)
        for msg in msgs:
            buf = self.wire.encode(msg)
            for out in [buf] if self.shaper is None else self.shaper.push(t, buf):
                self.write(out)

    def flush(self, t: float) -> None:
        """Send the delayed datagrams due at simulated time t."""
        if self.shaper is not None:
            for out in self.shaper.due(t):
                self.write(out)

    def receive(self, now: float) -> list[Message]:
        """Every accepted message waiting on the socket; remembers who sent them."""
        out: list[Message] = []
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return out
            except OSError:
                continue  # an ICMP error reported on the socket
            msgs = self.wire.decode(data, datagram=True)
            if msgs:
                self.peers[addr] = now
            out += msgs

    def close(self) -> None:
        self.sock.close()
