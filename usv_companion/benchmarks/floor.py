"""The machine's floor under the service loop (bench section 4): what taking the SITL's
datagrams and answering them costs a process on this machine when it does nothing else.

The loop's CPU moves with the machine by more than a tenth within an hour here (an idle
virtual CPU is handed back to the host, and each wake-up then costs more), so the bench
measures the floor in the same run, right after the service: a `FloorReceiver` takes the
very datagrams the service took (the same SITL, its streams as the service asked for them,
on the port the service listened on), answers each complete state (an ATTITUDE and a
GLOBAL_POSITION_INT both since the last answer) with one datagram, the service's setpoint,
and, as the service's watchdog does (`step_clock.WATCHDOG_PERIODS`), answers once more when
none came for that many periods: the service's wake-ups and sends, without its work.
Nothing is decoded: a packet's message id is read from its header (`wire.packet_size`).
"""

from __future__ import annotations

import asyncio
import time
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from usv_companion.mavlink.step_clock import WATCHDOG_PERIODS
from usv_companion.mavlink.wire import packet_size

#: How many times, 10 ms apart, the floor tries to bind the port the service listened on.
BIND_TRIES = 100
#: The state messages whose pair the service steps on (and whose arrival starts the latency).
STATE_IDS = frozenset({mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mav.MAVLINK_MSG_ID_ATTITUDE})


class FloorReceiver(asyncio.DatagramProtocol):
    """Answers each complete state, and a late one after `WATCHDOG_PERIODS` periods, with
    `answer` to its sender; `answers` and `datagrams` count."""

    def __init__(self, answer: bytes, period_s: float) -> None:
        self.answer = answer
        self.wait_s = WATCHDOG_PERIODS * period_s
        self.transport: Any = None
        self.peer: Any = None
        self.seen: set[int] = set()
        self.timer: asyncio.TimerHandle | None = None
        self.answers = 0
        self.datagrams = 0

    def connection_made(self, transport: Any) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self.datagrams += 1
        self.peer = addr
        head = packet_size(data, 0) if data else None
        if head is not None and head[1] in STATE_IDS:
            self.seen.add(head[1])
            if len(self.seen) == len(STATE_IDS):
                self._answer()

    def _answer(self) -> None:
        """Send the answer, and set the watchdog's timer from now; a state counts as
        complete again once both its messages have come after this (`step_clock`)."""
        self.seen.clear()
        if self.peer is not None:
            self.transport.sendto(self.answer, self.peer)
            self.answers += 1
        loop = asyncio.get_running_loop()
        if self.timer is not None:
            self.timer.cancel()
        self.timer = loop.call_at(loop.time() + self.wait_s, self._answer)

    def close(self) -> None:
        if self.timer is not None:
            self.timer.cancel()
            self.timer = None
        if self.transport is not None:
            self.transport.close()


async def floor_run(
    port: int, answer: bytes, period_s: float, seconds: float
) -> tuple[float, float]:
    """A `FloorReceiver` answering `answer` on UDP `port` of 127.0.0.1 (once the service's
    socket there has closed) for `seconds` after half a second's settling: (wall s, CPU s)
    of this process."""
    loop = asyncio.get_running_loop()
    floor = FloorReceiver(answer, period_s)
    for _ in range(BIND_TRIES):  # the service's socket closes on the loop's next turns
        try:
            await loop.create_datagram_endpoint(lambda: floor, local_addr=("127.0.0.1", port))
            break
        except OSError:
            await asyncio.sleep(0.01)
    else:
        raise OSError(f"UDP port {port} is still taken after the service stopped")
    try:
        await asyncio.sleep(0.5)
        w0, c0 = time.perf_counter(), time.process_time()
        await asyncio.sleep(seconds)
        w1, c1 = time.perf_counter(), time.process_time()
    finally:
        floor.close()
    if not floor.answers:
        raise OSError("the floor's receiver got no state from the SITL")
    return w1 - w0, c1 - c0
