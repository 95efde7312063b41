"""A thin asyncio transport around pymavlink: UDP as a DatagramProtocol, serial and TCP
through a reader thread. Nothing here blocks the event loop.

Every packet in either direction is appended to a telemetry log in pymavlink's .tlog
format (an 8-byte big-endian microsecond UNIX time, then the raw packet), so the run can be
read back with `mavlogdump.py`. The time of each record is the transport's `stamp` (by
default the UNIX time): for a received packet, called with its message (None for a packet
the wire did not decode) before it is handed on, and kept as `last_us`; for a sent one, the
`t_us` given to `send` or `hold`, else `stamp(None)` then.

A packet given to `hold` waits for `flush`, which writes the packets held in one write (one
datagram over UDP, as many as `MAX_HELD_BYTES` allows), then logs them: a step's telemetry
goes out as one datagram, not six, and its setpoint does not wait for its log. ArduPilot
and pymavlink read a datagram as a byte stream, any number of packets in it
(`AP_HAL_SITL/UARTDriver.cpp` `_read_fd`; `MAVLink.parse_buffer`).
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import os
import socket
import struct
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO

from usv_companion.mavlink.protocol import parse_endpoint
from usv_companion.mavlink.wire import Wire, for_log
from usv_companion.schema import SetupError

#: The UDP receive buffer asked for (the kernel caps it at net.core.rmem_max): a loaded
#: machine may not schedule the service for a while, and datagrams should queue, not drop.
UDP_RECEIVE_BUFFER_BYTES = 4 * 2**20
#: The most bytes of held packets one write takes (a datagram within an Ethernet MTU's 1472
#: bytes of UDP payload, so that no IP fragment can be lost alone).
MAX_HELD_BYTES = 1200
#: Called with each decoded message.
OnMessage = Callable[[Any], None]
#: The tlog time (µs) of a packet received now (its message, or None) or sent now.
Stamp = Callable[[Any], int]


class LinkError(SetupError):
    """The link cannot be opened (a UDP port in use, an address not of this machine)."""


def listen_error(host: str, port: int, e: OSError) -> LinkError:
    """The one line for a UDP port that cannot be listened on (uvloop's event loop raises an
    error of its own, without an errno, from the system's)."""
    if e.errno is None and isinstance(e.__cause__, OSError):
        e = e.__cause__
    if e.errno == errno.EADDRINUSE:
        return LinkError(
            f"UDP port {port} is already in use on {host} (another service, MAVProxy or a "
            "ground station listening there?): stop it, or listen on another port (--connect, "
            "link.connect)"
        )
    return LinkError(f"cannot listen on UDP {host}:{port}: {e.strerror or e}")


def unix_us(msg: Any = None) -> int:
    """The UNIX time now in whole microseconds (the default `Stamp`)."""
    return int(time.time() * 1e6)


class TlogWriter:
    """Appends packets to a .tlog file."""

    def __init__(self, path: Path) -> None:
        self._f: BinaryIO = path.open("ab")
        self.records = 0  # written by this writer

    def write(self, packet: bytes, t_us: int | None = None) -> int:
        """Append one record stamped `t_us` (default: the UNIX time now); its index in the
        file (-1: not written)."""
        self._f.write(struct.pack(">Q", unix_us() if t_us is None else t_us) + packet)
        self.records += 1
        return self.records - 1

    def close(self) -> None:
        self._f.flush()
        self._f.close()


class Transport:
    """Sends our messages through a `Wire`, hands on the messages it accepts, logs both ways.

    Signed packets are logged without their signature block (MAVLink guide, Logging).
    """

    def __init__(self, on_message: OnMessage, tlog: TlogWriter | None,
                 wire: Wire | None = None, stamp: Stamp = unix_us) -> None:  # fmt: skip
        self.on_message = on_message
        self.tlog = tlog
        self.wire = wire or Wire(0, 0)
        self.stamp = stamp
        self.last_us = 0  # the stamp of the message being handed on
        self.last_record = -1  # its tlog record (-1: none)
        self.sent = 0
        self.received = 0
        self._held: list[bytes] = []  # packets held
        self._held_us: list[int | None] = []  # their tlog times
        self._records: list[int] = []  # tlog records of held packets written, for `flush`

    def set_identity(self, system: int, component: int) -> None:
        """Source system and component of the packets we send."""
        self.wire.set_identity(system, component)

    def send(self, msg: Any, t_us: int | None = None) -> int:
        """Pack (MAVLink 2, signed if signing is on) and send one message at once, after the
        packets held (`hold`), then log it (the message does not wait for the log); its
        tlog record (-1: none)."""
        buf = self.wire.encode(msg)
        t_us = self._log_time(t_us)
        self.sent += 1
        self._write_held()
        self._write(buf)
        return self._log(buf, t_us)

    def hold(self, msg: Any, t_us: int | None = None) -> None:
        """Pack one message as `send` does and keep it for `flush` (the packets held before
        go first if it would not fit with them); it is logged once written."""
        buf = self.wire.encode(msg)
        if sum(map(len, self._held)) + len(buf) > MAX_HELD_BYTES:
            self._write_held()
        self._held.append(buf)
        self._held_us.append(self._log_time(t_us))
        self.sent += 1

    def flush(self, written: Callable[[], None] | None = None) -> list[int]:
        """Write the packets held in one write, call `written`, then log them; the tlog
        records (-1: none) of every held packet written since the last flush, in order."""
        self._write_held(written)
        records, self._records = self._records, []
        return records

    def _write_held(self, written: Callable[[], None] | None = None) -> None:
        if self._held:
            held, times = self._held, self._held_us
            self._held, self._held_us = [], []
            self._write(b"".join(held))
            if written is not None:
                written()
            self._records += map(self._log, held, times)

    def _log_time(self, t_us: int | None) -> int | None:
        """The tlog time of a packet sent now: `t_us`, else `stamp(None)` (with a tlog)."""
        return self.stamp(None) if t_us is None and self.tlog is not None else t_us

    def _log(self, buf: bytes, t_us: int | None) -> int:
        return -1 if self.tlog is None else self.tlog.write(for_log(buf), t_us)

    def deliver(self, msgs: list[Any]) -> None:
        """Log and hand on accepted messages (log only the raw packets not decoded)."""
        for msg in msgs:
            self.received += 1
            if isinstance(msg, bytes):
                if self.tlog is not None:
                    self.tlog.write(for_log(msg), self.stamp(None))
                continue
            self.last_us = self.stamp(msg)
            if self.tlog is not None:
                self.last_record = self.tlog.write(for_log(bytes(msg.get_msgbuf())), self.last_us)
            self.on_message(msg)

    def feed(self, data: bytes) -> None:
        """Decode received bytes and hand each accepted message on."""
        self.deliver(self.wire.decode(data))

    def _write(self, buf: bytes) -> None:
        raise NotImplementedError

    def close(self) -> None:
        """Stop and release the link; the tlog is flushed."""
        if self.tlog is not None:
            self.tlog.close()
            self.tlog = None


class UdpTransport(Transport, asyncio.DatagramProtocol):
    """`udpin` listens and answers the last sender of an accepted packet (a datagram that
    does not parse, or fails the signature check, does not redirect our output); `udpout`
    sends to a fixed address."""

    def __init__(self, on_message: OnMessage, tlog: TlogWriter | None,
                 wire: Wire | None = None, stamp: Stamp = unix_us) -> None:  # fmt: skip
        Transport.__init__(self, on_message, tlog, wire, stamp)
        self._udp: asyncio.DatagramTransport | None = None
        self.peer: tuple[str, int] | None = None

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        msgs = self.wire.decode(data, datagram=True)
        for m in msgs:
            if not isinstance(m, bytes):  # raw ones were not checked
                self.peer = addr
                break
        self.deliver(msgs)

    def _write(self, buf: bytes) -> None:
        if self._udp is not None and self.peer is not None:
            self._udp.sendto(buf, self.peer)

    def close(self) -> None:
        if self._udp is not None:
            self._udp.close()
        super().close()


class ThreadTransport(Transport):
    """Serial or TCP through pymavlink's mavutil, read by a daemon thread."""

    def __init__(self, on_message: OnMessage, tlog: TlogWriter | None, conn: Any,
                 loop: asyncio.AbstractEventLoop, wire: Wire | None = None,
                 stamp: Stamp = unix_us) -> None:  # fmt: skip
        super().__init__(on_message, tlog, wire, stamp)
        self.conn = conn
        self._loop = loop
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._reader, name="mavlink-rx", daemon=True)
        self._thread.start()

    def _reader(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.conn.recv(512)
            except OSError:
                time.sleep(0.05)
                continue
            if data:
                self._loop.call_soon_threadsafe(self.feed, bytes(data))
            else:
                time.sleep(0.002)  # mavutil's serial and TCP ports do not block

    def _write(self, buf: bytes) -> None:
        self.conn.write(buf)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        self.conn.close()
        super().close()


async def open_transport(
    endpoint: str,
    on_message: OnMessage,
    tlog: TlogWriter | None = None,
    baud: int = 115200,
    wire: Wire | None = None,
    stamp: Stamp = unix_us,
) -> Transport:
    """Open the link an endpoint string names (framed by `wire`, default unsigned; its tlog
    records timed by `stamp`). LinkError if a udpin port cannot be listened on."""
    kind, host, port = parse_endpoint(endpoint)
    loop = asyncio.get_running_loop()
    if kind in ("udpin", "udpout"):
        proto = UdpTransport(on_message, tlog, wire, stamp)
        if kind == "udpin":
            try:
                udp, _ = await loop.create_datagram_endpoint(
                    lambda: proto, local_addr=(host, port)
                )
            except OSError as e:
                raise listen_error(host, port, e) from None
        else:
            udp, _ = await loop.create_datagram_endpoint(lambda: proto, family=socket.AF_INET)
            proto.peer = (host, port)
        proto._udp = udp
        sock = udp.get_extra_info("socket")
        if sock is not None:
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RECEIVE_BUFFER_BYTES)
        return proto
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    device = f"tcp:{host}:{port}" if kind == "tcp" else host
    conn = await asyncio.to_thread(
        mavutil.mavlink_connection, device, baud=baud, autoreconnect=True
    )
    return ThreadTransport(on_message, tlog, conn, loop, wire, stamp)
