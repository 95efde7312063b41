"""Commands to the service, without I/O: what a COMMAND_LONG asks of the session.

MAV_CMD_DO_PAUSE_CONTINUE: param1 0 stops driving (outputs released) and keeps the service
from engaging; 1 lets it engage again (the trajectory clock restarts). Any other command is
answered MAV_RESULT_UNSUPPORTED. Only commands to the service (component 191) from
`link.gcs_sysids` are obeyed; from anyone else they are counted and ignored.
"""

from __future__ import annotations

from typing import Any, NamedTuple

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from usv_companion.mavlink.events import COMPONENT_ID


class CommandAnswer(NamedTuple):
    """The COMMAND_ACK to send (None: none), the rejection's reason if the sender may not
    command, and for an accepted DO_PAUSE_CONTINUE whether to pause (None: nothing to do)."""

    ack: Any | None
    rejected: str = ""
    pause: bool | None = None


def command(
    msg: Any, src: tuple[int, int], sysid: int | None, gcs_sysids: tuple[int, ...]
) -> CommandAnswer:
    """The answer to a COMMAND_LONG from `src` (`sysid`: the autopilot's, None: not heard)."""
    if sysid is None or (msg.target_system, msg.target_component) != (sysid, COMPONENT_ID):
        return CommandAnswer(None)  # for someone else
    if src[0] not in gcs_sysids:
        return CommandAnswer(None, "command not from a ground station")
    result = mavlink.MAV_RESULT_UNSUPPORTED
    pause = None
    if msg.command == mavlink.MAV_CMD_DO_PAUSE_CONTINUE:
        result = mavlink.MAV_RESULT_DENIED
        if msg.param1 in (0.0, 1.0):
            result = mavlink.MAV_RESULT_ACCEPTED
            pause = msg.param1 == 0.0
    ack = mavlink.MAVLink_command_ack_message(msg.command, result, 0, 0, *src)
    return CommandAnswer(ack, pause=pause)
