"""What the session sends to the thrusters besides the controller's setpoints: neutral, and
the releases that hand the outputs back once it stops driving.

A release is sent `release_repeats` times, one a step, while the autopilot is heard; RC
overrides go out as the ground station (`link.rc_sysid`).
"""

from __future__ import annotations

from typing import Any

from usv_companion.mavlink.events import Event, Send
from usv_companion.mavlink.output import OutputEncoder


class Outputs:
    """The setpoint messages of one session, and how many releases are still due."""

    def __init__(self, encoder: OutputEncoder, rc_sysid: int, repeats: int) -> None:
        self.encoder = encoder
        self.rc_sysid = rc_sysid
        self.repeats = repeats
        self.releases_left = 0

    def send(self, msg: Any) -> Send:
        """A setpoint message, RC overrides from `rc_sysid`."""
        if msg.get_type() == "RC_CHANNELS_OVERRIDE":
            return Send(msg, self.rc_sysid)
        return Send(msg)

    def neutral(self, sysid: int) -> Send:
        """Neutral thrust to the autopilot `sysid`."""
        return self.send(self.encoder.neutral(sysid))

    def release(self, sysid: int) -> Send:
        """The outputs handed back to the autopilot `sysid`."""
        return self.send(self.encoder.release(sysid))

    def hand_back(self) -> None:
        """Driving stopped: the releases are due from the next `releasing`."""
        self.releases_left = self.repeats

    def cancel(self) -> None:
        """No release due any more (engaged, or streaming neutral instead)."""
        self.releases_left = 0

    def releasing(self, link_ok: bool, sysid: int) -> list[Event]:
        """The next release if one is due and the autopilot is heard."""
        if self.releases_left <= 0 or not link_ok:
            return []
        self.releases_left -= 1
        return [self.release(sysid)]
