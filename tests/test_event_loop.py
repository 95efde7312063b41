"""The service's event loop: uvloop's where installed unless turned off; a timer callback
that comes early (uvloop's can) is set again once for just after the step's due time."""

from __future__ import annotations

import asyncio
from collections.abc import Iterator

import pytest
from test_session import make_session

from usv_companion.mavlink.step_clock import WATCHDOG_PERIODS
from usv_companion.service import event_loop
from usv_companion.service.companion import EARLY_TIMER_S, IDLE_WAIT_PERIODS, Service


@pytest.fixture(autouse=True)
def fresh_choice() -> Iterator[None]:
    event_loop.uvloop_module.cache_clear()
    yield
    event_loop.uvloop_module.cache_clear()


async def loop_module() -> str:
    return type(asyncio.get_running_loop()).__module__


def test_uvloop_where_installed_and_asyncio_when_turned_off(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    pytest.importorskip("uvloop")
    assert event_loop.name() == "uvloop"
    assert event_loop.run(loop_module()).startswith("uvloop")
    monkeypatch.setenv("USV_COMPANION_UVLOOP", "0")
    event_loop.uvloop_module.cache_clear()
    assert event_loop.name() == "asyncio"
    assert event_loop.run(loop_module()).startswith("asyncio")


def test_asyncio_without_uvloop(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(__import__("sys").modules, "uvloop", None)  # import fails
    assert event_loop.uvloop_module() is None and event_loop.name() == "asyncio"
    assert event_loop.run(loop_module()).startswith("asyncio")


def test_an_early_timer_callback_is_set_again_for_just_after_the_due_time() -> None:
    async def body() -> None:
        loop = asyncio.get_running_loop()
        svc = Service(make_session(), "udpin:127.0.0.1:0")
        s = svc.session
        h = s.h
        # the watchdog's step is due 1 ms from now
        s.clock.last_step_s = svc.clock.now() + 0.001 - WATCHDOG_PERIODS * h
        steps = s.steps
        svc._on_timer()
        assert s.steps == steps  # the session was not called
        assert svc._timer is not None
        again = svc._timer.when() - loop.time()
        assert 0.001 < again <= 0.001 + EARLY_TIMER_S
        svc._timer.cancel()
        # early again for the same due time: served as before (nothing due, a period's wait)
        svc._on_timer()
        assert s.steps == steps
        assert svc._timer is not None
        assert svc._timer.when() - loop.time() >= IDLE_WAIT_PERIODS * h - 1e-3
        svc._timer.cancel()
        # once due, the step runs
        s.clock.last_step_s = svc.clock.now() - WATCHDOG_PERIODS * h
        svc._on_timer()
        assert s.steps == steps + 1
        svc._timer.cancel()

    asyncio.run(body())
