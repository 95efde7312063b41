"""The event loop the service runs on: uvloop's where it is installed (the `uvloop` extra)
and `USV_COMPANION_UVLOOP` is not 0, else asyncio's own.

Why (issue 26): on this machine a wake-up of the event loop by a datagram costs a receiver
that does nothing with it 185 µs of CPU on asyncio's loop and 86 µs on uvloop's (a blocking
`recvfrom`: 77 µs), and the service takes two or three a step; in the service loop of
docs/BENCHMARKS.md uvloop's took about a fifth of the service's CPU off, the latency the
same. uvloop's clock counts whole milliseconds, so a timer of its may run up to about a
millisecond and a half before it is due: the service sets such a one again for its due
time (`Service._on_timer`).
"""

from __future__ import annotations

import asyncio
from collections.abc import Coroutine
from functools import lru_cache
from typing import Any, TypeVar

from usv_companion.optional_import import optional_module

T = TypeVar("T")


@lru_cache(maxsize=1)
def uvloop_module() -> Any | None:
    """uvloop, where it is installed and not turned off (`USV_COMPANION_UVLOOP=0`)."""
    return optional_module("uvloop", "USV_COMPANION_UVLOOP")


def name() -> str:
    """The event loop `run` runs on: "uvloop" or "asyncio"."""
    return "asyncio" if uvloop_module() is None else "uvloop"


def run(main: Coroutine[Any, Any, T]) -> T:
    """Run `main` to its end on a new event loop, uvloop's where available, as asyncio.run
    does."""
    uv = uvloop_module()
    return asyncio.run(main) if uv is None else uv.run(main)
