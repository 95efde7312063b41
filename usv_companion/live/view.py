"""The live page of one service: its state, its feed and its server, put together.

`LiveView(session, mission, clock)`: `view.feed` goes into `Service(observers=...)`, and
`serve_with(view, run, announce)` starts the server, announces its URL, awaits the service's
`run` and closes the server whatever happens.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Awaitable, Callable
from typing import TypeVar

from usv_companion.live.blueos import register_service
from usv_companion.live.feed import LiveFeed, page_info, robust_safety
from usv_companion.live.server import LiveServer, operator_token
from usv_companion.live.state import LiveState
from usv_companion.mavlink.session import Session
from usv_companion.settings.mission import Mission
from usv_companion.settings.service import LiveConfig

T = TypeVar("T")


class LiveView:
    """State, feed and server of the live page of `session` (settings: `cfg` or the
    mission's `live` section); `clock` is the service's clock (`Service.clock.now`)."""

    def __init__(
        self,
        session: Session,
        mission: Mission,
        clock: Callable[[], float],
        endpoint: str = "",
        cfg: LiveConfig | None = None,
    ) -> None:
        self.cfg = cfg or mission.live
        token = operator_token(self.cfg)
        trajectory = session.controller.trajectory
        info = page_info(dataclasses.replace(mission, live=self.cfg), trajectory, token is not None)
        self.state = LiveState(info, max(1, round(self.cfg.history_s / session.h)))
        self.feed = LiveFeed(session, self.state, clock, robust_safety(mission), endpoint=endpoint)
        self.server = LiveServer(
            self.state, self.cfg, refresh=self.feed.refresh, pause=session.operator_pause,
            token=token, register=register_service(),
        )  # fmt: skip


async def serve_with(
    view: LiveView | None, run: Awaitable[T], announce: Callable[[str], None]
) -> T:
    """Await `run` with the page served (none when `view` is None); `announce(url)` once
    it listens. LiveError if it cannot listen (`run` is then closed unstarted)."""
    if view is None:
        return await run
    try:
        await view.server.start()
    except BaseException:
        if hasattr(run, "close"):
            run.close()  # a coroutine never awaited
        raise
    announce(view.server.url)
    try:
        return await run
    finally:
        await view.server.close()
