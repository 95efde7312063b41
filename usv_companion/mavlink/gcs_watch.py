"""The ground-station watch: the operator's MAV_TYPE_GCS heartbeats, with explicit time.

The overrides the service sends as the ground station (`link.rc_sysid`) refresh Rover's own
GCS failsafe, so Rover no longer notices when the operator's link is lost; the session
watches instead, as Rover does: once a MAV_TYPE_GCS heartbeat from one of
`link.gcs_sysids` (not the service's own) has been heard, no such heartbeat for
`failsafe.gcs_timeout_s` while engaged is a failsafe (`failsafe.gcs_lost`: `neutral`,
`release`, or `continue` with a warning only); while it is lost (not `continue`) the session
does not engage.
"""

from __future__ import annotations


class GcsWatch:
    """When a ground station was last heard, and whether its loss has been reported."""

    def __init__(self, gcs_sysids: tuple[int, ...], timeout_s: float) -> None:
        self.gcs_sysids = gcs_sysids
        self.timeout_s = timeout_s
        self.t_heard: float | None = None  # last ground-station heartbeat
        self.lost = False  # its loss has been reported

    def heartbeat(self, src: tuple[int, int], own: tuple[int | None, int], now: float) -> bool:
        """A MAV_TYPE_GCS heartbeat from `src` at `now`; one from another id than a ground
        station's, or from the service's own address `own`, is ignored. True when it ends a
        reported loss."""
        if src[0] not in self.gcs_sysids or src == own:
            return False
        self.t_heard = now
        if not self.lost:
            return False
        self.lost = False
        return True

    def stale(self, now: float) -> bool:
        """Heard once, and silent for longer than `timeout_s`."""
        return self.t_heard is not None and now - self.t_heard > self.timeout_s

    def newly_lost(self, now: float) -> bool:
        """Stale at `now` and its loss not yet reported: reported from now on."""
        if self.lost or not self.stale(now):
            return False
        self.lost = True
        return True

    def status(self) -> str:
        """'unheard', 'lost' (reported) or 'heard'."""
        if self.t_heard is None:
            return "unheard"
        return "lost" if self.lost else "heard"
