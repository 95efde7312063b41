"""A fuzzer for the service's session core and the SITL's receive path, no sockets.

`harness.lockstep.Harness` runs the SITL's `Simulation` and a `Session` in lock step, each
behind its own `Wire` (signed with one key when signing is on), and keeps genuine traffic
flowing both ways: the vessel is armed in the engagement mode and the service drives.
Between control periods, `Fuzzer` feeds both receive paths hostile packets:

- random bytes;
- mutations of valid packets (captured from the genuine traffic and a set of commands):
  bit flips, interesting bytes, NaN/inf floats, a truncated or grown payload, another
  message id or sender; re-framed with a correct CRC, and, when signing is on, signed with
  the key (so they reach the handlers), with a wrong key, unsigned, or corrupted after
  framing.

Oracle, checked after every input: no exception escapes; an input that is not correctly
signed (signing on) changes neither the session's nor the autopilot's state; a command to
the service is obeyed only if it is a well-formed MAV_CMD_DO_PAUSE_CONTINUE addressed to
the service from a ground-station system id; every setpoint the service sends is a valid
PWM or a release value. A violation or an exception is a crash, kept with its input.
"""

from __future__ import annotations

import random
import struct
import traceback
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.simulation import Simulation
from usv_companion.harness.lockstep import FUZZ_KEY, GCS_SYSID, Harness
from usv_companion.mavlink.events import COMPONENT_ID
from usv_companion.mavlink.protocol import ROVER_MODES
from usv_companion.mavlink.session import Session
from usv_companion.mavlink.signing import Header, Signing, frame
from usv_companion.settings.mission import Mission, parse_mission

#: The mission the harness flies: a line past an AIS target and a radar target.
MISSION: dict[str, Any] = {
    "name": "fuzz",
    "origin": {"lat_deg": 50.36, "lon_deg": -4.14},
    "trajectory": {"type": "line", "start_m": [-25.0, -25.0], "velocity_mps": [1.0, 1.0]},
    "targets": [
        {"name": "ship", "r_min_m": 5.0, "position_m": [0.5, -0.5], "mmsi": 235000001},
        {"name": "buoy", "r_min_m": 4.0, "position_m": [30.0, 10.0], "track_id": 7},
    ],
    "sim": {"rate_hz": 20.0, "physics_hz": 100.0},
    "sitl": {"ais_interval_s": 1.0, "radar_interval_s": 1.0, "ekf_startup_s": 0.5},
}
#: A wrong signing key.
WRONG_KEY = bytes(32)
INTERESTING = (0x00, 0x01, 0x7F, 0x80, 0xFE, 0xFF)
BAD_FLOATS = (float("nan"), float("inf"), float("-inf"), 1e38, -1e38)


def _snapshot_session(s: Session) -> tuple:
    cur = s.decoder.current()
    st = s.status()
    st.pop("rejected")
    return (tuple(sorted(st.items())), cur, tuple(sorted(s.targets._reports.items())))


def _snapshot_autopilot(sim: Simulation) -> tuple:
    return sim.autopilot.state()


def _obeyable(buf: bytes, sysid: int | None) -> bool:
    """Whether a packet is a command the service may obey (decoded independently)."""
    h = Header(buf)
    if h.msg_id != mavlink.MAVLINK_MSG_ID_COMMAND_LONG or h.system != GCS_SYSID:
        return False
    payload = h.payload(buf).ljust(33, b"\0")
    param1 = struct.unpack_from("<f", payload, 0)[0]
    command = struct.unpack_from("<H", payload, 28)[0]
    target = (payload[30], payload[31])
    return (
        command == mavlink.MAV_CMD_DO_PAUSE_CONTINUE
        and target == (sysid, COMPONENT_ID)
        and param1 in (0.0, 1.0)
    )


@dataclass
class Report:
    """What a fuzz run did."""

    inputs: int = 0
    rejected: int = 0
    crashes: int = 0
    commands_obeyed: int = 0
    reasons: Counter[str] = field(default_factory=Counter)
    first_crash: str = ""

    def line(self) -> str:
        """One summary line."""
        return (
            f"inputs {self.inputs}, rejected {self.rejected}, crashes {self.crashes}, "
            f"commands obeyed {self.commands_obeyed}"
        )


class Fuzzer:
    """Generates hostile inputs and checks the oracle after each one."""

    def __init__(self, mission: Mission | None = None, signed: bool = True, seed: int = 0) -> None:
        self.rng = random.Random(seed)
        self.harness = Harness(mission or parse_mission(MISSION), signed, seed)
        self.harness.engage()
        self.corpus = self.harness.captured[-400:] + self.harness.commands()
        self.ids = sorted(mavlink.mavlink_map)
        self.report = Report()
        self._stamp = 0

    def _payload(self, payload: bytearray) -> bytearray:
        rng = self.rng
        for _ in range(rng.randint(1, 4)):
            op = rng.randrange(5)
            if op == 0 and payload:
                payload[rng.randrange(len(payload))] ^= 1 << rng.randrange(8)
            elif op == 1 and payload:
                payload[rng.randrange(len(payload))] = rng.choice(INTERESTING)
            elif op == 2 and len(payload) >= 4:
                at = rng.randrange(0, len(payload) - 3)
                payload[at : at + 4] = struct.pack("<f", rng.choice(BAD_FLOATS))
            elif op == 3:
                del payload[rng.randrange(len(payload) + 1) :]
            else:
                payload += bytes(rng.randrange(256) for _ in range(rng.randrange(1, 16)))
        return payload[:255]

    def mutant(self) -> bytes:
        """One mutated packet, re-framed (and signed, wrongly signed, or not)."""
        rng = self.rng
        base = rng.choice(self.corpus)
        h = Header(base)
        payload = self._payload(bytearray(h.payload(base)))
        msg_id = rng.choice(self.ids) if rng.random() < 0.1 else h.msg_id
        system = rng.choice((h.system, 1, GCS_SYSID, rng.randrange(256)))
        component = rng.choice((h.component, 1, 190, rng.randrange(256)))
        key: bytes | None = None
        if self.harness.signed:
            key = rng.choices((FUZZ_KEY, WRONG_KEY, None), (8, 1, 1))[0]
        self._stamp += 1
        if key == FUZZ_KEY:  # a key holder's own streams: not the genuine link 0
            link = rng.randrange(1, 256)
            stamp = int((self.harness.sim.t + 1.7e9 - 1420070400) * 1e5) + self._stamp
        else:  # forged: may claim the genuine streams, far in the future
            link = rng.choice((0, 0, rng.randrange(256)))
            stamp = rng.choice((self._stamp, 2**47 + self._stamp))
        buf = frame(msg_id, bytes(payload), h.seq, system, component, key, link, stamp)
        if rng.random() < 0.05:
            corrupt = bytearray(buf)
            corrupt[rng.randrange(len(corrupt))] ^= 0xFF
            buf = bytes(corrupt)
        return buf

    def garbage(self) -> bytes:
        """Random bytes, sometimes starting like a MAVLink 2 packet."""
        rng = self.rng
        data = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300)))
        return (b"\xfd" + data) if rng.random() < 0.5 else data

    def one(self) -> None:
        """Feed one input to one of the two receive paths and check the oracle."""
        h = self.harness
        data = self.garbage() if self.rng.random() < 0.2 else self.mutant()
        to_service = self.rng.random() < 0.6
        before_rej = sum(h.rejections.values()) + sum(h.session.counters.rejected.values())
        before_obeyed = h.session.commands_accepted
        snap = _snapshot_session(h.session) if to_service else _snapshot_autopilot(h.sim)
        n_setpoints = len(h.setpoints)
        self.report.inputs += 1
        try:
            authentic = self._authentic(data)
            (h.to_service if to_service else h.to_sitl)(data)
            problem = self._check(data, to_service, authentic, snap, before_obeyed, n_setpoints)
        except Exception:
            problem = traceback.format_exc()
        if problem:
            self.report.crashes += 1
            self.report.first_crash = self.report.first_crash or f"{data.hex()}\n{problem}"
        after_rej = sum(h.rejections.values()) + sum(h.session.counters.rejected.values())
        self.report.rejected += after_rej > before_rej

    def _authentic(self, data: bytes) -> bool:
        """Whether the input is one correctly signed packet (signing off: one from the
        autopilot's or the ground station's system, whom the service listens to)."""
        if not self.harness.signed:
            try:
                return Header(data).system in (1, GCS_SYSID)
            except ValueError:
                return False
        probe = Signing(FUZZ_KEY, clock=self.harness.clock)
        try:
            return probe.check(data) is None
        except (ValueError, IndexError):
            return False

    def _check(self, data: bytes, to_service: bool, authentic: bool, snap: tuple,
               before_obeyed: int, n_setpoints: int) -> str:  # fmt: skip
        h = self.harness
        obeyed = h.session.commands_accepted - before_obeyed
        self.report.commands_obeyed += obeyed
        if obeyed and not (to_service and authentic and _obeyable(data, h.session.sysid)):
            return "a command was obeyed that should not have been"
        if not authentic and (to_service or h.signed):
            now = _snapshot_session(h.session) if to_service else _snapshot_autopilot(h.sim)
            if now != snap:
                return "an unauthenticated packet changed the state"
        tm = self.harness.mission.output.thrusters
        for m in h.setpoints[n_setpoints:]:
            for v in (m.chan1_raw, m.chan3_raw):
                if v != 0 and not tm.pwm_min <= v <= tm.pwm_max:
                    return f"setpoint PWM {v} out of range"
        return ""

    def run(self, inputs: int, period_every: int = 50) -> Report:
        """Feed `inputs` inputs, one control period of genuine traffic every `period_every`.

        Genuine traffic must never fail the signature check (no forged packet locks out a
        genuine stream): if it does, that is a crash too.
        """
        h = self.harness
        for i in range(inputs):
            self.one()
            if i % period_every == period_every - 1:
                before = self._signing_rejections()
                h.period()
                if self._signing_rejections() != before:
                    self.report.crashes += 1
                    self.report.first_crash = self.report.first_crash or "genuine locked out"
                self._resume()
        self.report.reasons = Counter(h.rejections)
        self.report.reasons.update(h.session.counters.rejected)
        return self.report

    def _signing_rejections(self) -> int:
        return sum(n for r, n in self.harness.rejections.items() if r.startswith("signing"))

    def _resume(self) -> None:
        """Keep the service driving after authentic fuzz paused it or changed the vehicle's
        mode or arming: continue from the ground station, hand over as a pilot would."""
        h = self.harness
        s, ap = h.session, h.sim.autopilot
        if s.phase == "engaged":
            return
        if s.paused:
            go = mavlink.MAVLink_command_long_message(
                1, COMPONENT_ID, mavlink.MAV_CMD_DO_PAUSE_CONTINUE, 0, 1.0, *[0.0] * 6
            )
            h.to_service(h.gcs_wire.encode(go))
        ap.mode = ROVER_MODES[s.mode_name]
        ap.armed = False
        h.period()
        ap.armed = True
