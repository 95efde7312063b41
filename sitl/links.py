"""UDP endpoints of the SITL, named as pymavlink names them; the only socket code.

- `udpout:HOST:PORT` sends to HOST:PORT from an ephemeral port, whether or not anyone
  listens, and also answers whoever else sends to that port;
- `udpin:HOST:PORT` (or `udp:`) listens on HOST:PORT and sends to every peer heard from in
  the last `PEER_TIMEOUT_S` seconds.

Each link has its own MAVLink 2 encoder (sequence numbers per link, system 1 component 1)
and parser. Every datagram sent passes through a `drop()` callable (packet loss).
"""

from __future__ import annotations

import ipaddress
import socket
import time
from collections.abc import Callable, Iterable
from typing import NamedTuple

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from .autopilot import COMPID, SYSID, Message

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


def parse_endpoint(text: str) -> Endpoint:
    """`udpout:HOST:PORT` / `udpin:HOST:PORT` / `udp:HOST:PORT`; ValueError if malformed."""
    parts = text.split(":")
    if len(parts) != 3 or parts[0] not in ("udp", "udpin", "udpout"):
        raise ValueError(f"{text!r}: expected udpout:HOST:PORT or udpin:HOST:PORT")
    kind = "udpout" if parts[0] == "udpout" else "udpin"
    try:
        port = int(parts[2])
    except ValueError:
        raise ValueError(f"{text!r}: port {parts[2]!r} is not a number") from None
    if not 0 < port < 65536 and not (kind == "udpin" and port == 0):
        raise ValueError(f"{text!r}: port {port} is out of range")
    return Endpoint(kind, parts[1] or "0.0.0.0", port)


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(socket.gethostbyname(host)).is_loopback
    except (OSError, ValueError):
        return False


class UdpLink:
    """One endpoint: a non-blocking UDP socket, its peers, a MAVLink encoder and parser."""

    def __init__(self, endpoint: str, drop: Callable[[], bool] = lambda: False) -> None:
        self.endpoint = parse_endpoint(endpoint)
        self.name = endpoint
        self.drop = drop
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
        self.mav = mavlink.MAVLink(self, srcSystem=SYSID, srcComponent=COMPID)
        self.mav.robust_parsing = True
        self.sent = 0
        self.dropped = 0

    def fileno(self) -> int:
        return self.sock.fileno()

    def destinations(self, now: float) -> list[Address]:
        """Where a datagram goes: the fixed udpout address and the live peers."""
        out = [a for a, heard in self.peers.items() if now - heard <= PEER_TIMEOUT_S]
        if self.fixed is not None and self.fixed not in self.peers:
            out.append(self.fixed)
        return out

    def write(self, buf: bytes) -> None:
        """Called by the encoder with one packed message: send it to every destination."""
        for addr in self.destinations(time.monotonic()):
            if self.drop():
                self.dropped += 1
                continue
            try:
                self.sock.sendto(buf, addr)
                self.sent += 1
            except OSError:
                pass  # nobody listening, or a full buffer: UDP is lossy, keep going

    def send(self, msgs: Iterable[Message]) -> None:
        for msg in msgs:
            self.mav.send(msg)

    def receive(self, now: float) -> list[Message]:
        """Every message waiting on the socket (decoded); remembers who sent them."""
        out: list[Message] = []
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return out
            except OSError:
                continue  # an ICMP error reported on the socket
            self.peers[addr] = now
            for msg in self.mav.parse_buffer(data) or []:
                if msg.get_type() != "BAD_DATA":
                    out.append(msg)

    def close(self) -> None:
        self.sock.close()
