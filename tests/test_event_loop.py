"""The service's event loop: uvloop's where installed unless turned off; a timer callback
that comes early (uvloop's can) is set again once for just after the step's due time, and
the timer is set that much after each due time from then on."""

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

        def armed_for_watchdog_in(ahead_s: float) -> float:
            """The timer's wait once set for a watchdog step due `ahead_s` from now."""
            s.clock.last_step_s = svc.clock.now() + ahead_s - WATCHDOG_PERIODS * h
            svc._arm()
            assert svc._timer is not None
            wait = svc._timer.when() - loop.time()
            svc._timer.cancel()
            return wait

        # before any callback came early, the timer is set for the due time itself
        assert 0.010 - 1e-3 < armed_for_watchdog_in(0.010) <= 0.010
        # the watchdog's step is due 1 ms from now
        s.clock.last_step_s = svc.clock.now() + 0.001 - WATCHDOG_PERIODS * h
        steps = s.steps
        svc._on_timer()
        assert s.steps == steps  # the session was not called
        assert svc._timer is not None
        again = svc._timer.when() - loop.time()
        assert 0.001 < again <= 0.001 + EARLY_TIMER_S
        svc._timer.cancel()
        # from then on a due time ahead is met EARLY_TIMER_S late, so it does not come early
        early_step_s = s.clock.last_step_s
        wait = armed_for_watchdog_in(0.010)
        assert 0.010 + EARLY_TIMER_S - 1e-3 < wait <= 0.010 + EARLY_TIMER_S
        s.clock.last_step_s = early_step_s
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
