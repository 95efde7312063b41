"""The loopback pilot of the demo and the tests (`usv_companion.harness.pilot.Pilot`)."""

from __future__ import annotations

import asyncio

from usv_companion.harness.pilot import Pilot, free_udp_port


async def test_a_pilot_that_never_hears_an_autopilot_stops_when_told() -> None:
    """`stop` ends the pilot before any heartbeat too: it waited for a first one before it
    looked, and a demo whose SITL exited at once (its firmware not found) waited for ever."""
    pilot = await Pilot.listen(0, free_udp_port())
    stop = asyncio.Event()
    flying = asyncio.create_task(pilot.fly(stop))
    await asyncio.sleep(0.1)
    assert not flying.done()  # no autopilot: still waiting for one
    stop.set()
    await asyncio.wait_for(flying, 10.0)  # a bound on a hang, not a timing
    assert pilot.transport is not None
    pilot.transport.close()
