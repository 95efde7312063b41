"""A boat without an RC receiver: neutral overrides while the service is idle.

Rover refuses to arm while its radio failsafe is on ("Arm: Radio failsafe on",
`AP_Arming::manual_transmitter_checks` on AP_Notify::flags.failsafe_radio, which
`Rover::radio_failsafe_check` in Rover/radio.cpp sets 500 ms after the last valid RC input),
and a boat with no receiver has no RC input but the overrides. So with `output.rc_receiver`
false the service sends neutral overrides (every channel it drives at trim) at every step
while it is idle and ready to drive (the autopilot heard, the preflight passed): Rover sees
valid RC input, stays in MANUAL and arms with its thrusters at trim. When the service or
its computer dies they stop, and the radio failsafe zeroes MANUAL's input 500 ms after the
last one and FS_ACTION (Hold) follows after FS_TIMEOUT, as while driving. With a receiver
the pilot's transmitter is the RC input, and idle overrides would take its sticks away:
none are sent.
"""

from __future__ import annotations


def streams_neutral(rc_receiver: bool, link_ok: bool, preflight_state: str, drive: bool) -> bool:
    """Whether an idle session sends neutral overrides now (see the module docstring)."""
    return not rc_receiver and link_ok and preflight_state == "passed" and drive
