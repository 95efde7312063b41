"""A ground station on loopback for the demo, the benchmarks and the tests: it arms the
vehicle, sets the engagement mode and disarms, as a pilot would; and the port helpers that
let every local port be bound before the SITL opens its own."""

from __future__ import annotations

import asyncio
import socket
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.launch import free_port
from usv_companion.mavlink.transport import Transport, open_transport
from usv_companion.mavlink.wire import Wire
from usv_companion.service.companion import Service

#: System and component id of the demo's pilot (a ground station).
PILOT_SYSID, PILOT_COMPID = 255, mavlink.MAV_COMP_ID_MISSIONPLANNER


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that nobody uses right now."""
    return free_port(socket.SOCK_DGRAM)


class Pilot:
    """A ground station that arms, sets the mode and disarms, checking the heartbeat."""

    def __init__(self, mode: int) -> None:
        self.mode = mode
        self.want_armed = True
        self.armed = False
        self.custom_mode = -1
        self.heard = asyncio.Event()
        self.texts: list[str] = []
        self.transport: Transport | None = None

    @classmethod
    async def listen(cls, mode: int, port: int, wire: Wire | None = None) -> Pilot:
        """A pilot (system PILOT_SYSID) listening on 127.0.0.1:`port`."""
        pilot = cls(mode)
        pilot.transport = await open_transport(
            f"udpin:127.0.0.1:{port}", pilot.on_message, wire=wire
        )
        pilot.transport.set_identity(PILOT_SYSID, PILOT_COMPID)
        return pilot

    def on_message(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
            self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            self.custom_mode = msg.custom_mode
            self.heard.set()
        elif kind == "STATUSTEXT":
            self.texts.append(msg.text)

    def command(self, cmd: int, *params: float) -> None:
        assert self.transport is not None
        p = [*params, *([0.0] * (7 - len(params)))]
        self.transport.send(mavlink.MAVLink_command_long_message(1, 1, cmd, 0, *p))

    async def fly(self, stop: asyncio.Event) -> None:
        """Keep the vehicle armed in the mode (or disarmed once asked) until `stop`, from
        the autopilot's first heartbeat (`stop` before one ends it too)."""
        heard = asyncio.ensure_future(self.heard.wait())
        stopped = asyncio.ensure_future(stop.wait())
        await asyncio.wait((heard, stopped), return_when=asyncio.FIRST_COMPLETED)
        heard.cancel()
        stopped.cancel()
        while not stop.is_set():
            if self.want_armed and self.custom_mode != self.mode:
                self.command(mavlink.MAV_CMD_DO_SET_MODE,
                             mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, self.mode)  # fmt: skip
            if self.armed != self.want_armed:
                self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, float(self.want_armed))
            await asyncio.sleep(0.05)


async def until_bound(service: Service, running: asyncio.Task[int]) -> None:
    """Wait until `service` (run by `running`) has bound its port: start the SITL only
    after every local port is bound, or its ephemeral ports may take one of them."""
    while service.transport is None and not running.done():
        await asyncio.sleep(0.01)
