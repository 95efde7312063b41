"""The SITL's simulation and the service's session in lock step, with no sockets.

`Harness` runs `sitl.simulation.Simulation` and a `Session` in simulated time, each behind
its own `Wire` (signed with one key when signing is on): every datagram the SITL sends
reaches the session at once, every reply reaches the SITL, and one control period is a
whole number of physics steps followed by one session tick. Nothing depends on the wall
clock, so what it shows is deterministic: the fuzzer and the fault tests run on it.
"""

from __future__ import annotations

from collections import Counter
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.simulation import Simulation
from usv_companion import assemble
from usv_companion.mavlink.events import COMPONENT_ID, Send
from usv_companion.mavlink.protocol import ROVER_MODES
from usv_companion.mavlink.signing import Signing
from usv_companion.mavlink.wire import Wire
from usv_companion.mission import Mission

#: A fixed signing key for the harness (not a secret).
FUZZ_KEY = bytes(range(32))
GCS_SYSID = 255


class Harness:
    """SITL simulation and service session, lock-stepped through their wires."""

    def __init__(self, mission: Mission, signed: bool, seed: int = 0) -> None:
        self.mission = mission
        self.sim = Simulation(mission, seed, boot_unix_s=1.7e9)
        rates = assemble.rates(mission)
        self.session = assemble.session(mission)
        self.h = rates.period_s
        self.steps = rates.substeps
        self.rejections: Counter[str] = Counter()
        allow = [mavlink.MAVLINK_MSG_ID_RADIO_STATUS]

        def signing() -> Signing | None:
            return Signing(FUZZ_KEY, allow, clock=self.clock) if signed else None

        self.service_wire = Wire(1, COMPONENT_ID, signing(), self._reject)
        self.sitl_wire = Wire(1, 1, signing(), self._reject)
        self.gcs_wire = Wire(GCS_SYSID, 190, signing())
        self.signed = signed
        self.setpoints: list[Any] = []
        self.captured: list[bytes] = []

    def _reject(self, reason: str) -> None:
        self.rejections[reason] += 1

    def clock(self) -> float:
        """The UNIX time of both ends: simulated time after a fixed boot time."""
        return 1.7e9 + self.sim.t

    def to_service(self, data: bytes) -> None:
        """One datagram arriving at the service."""
        for msg in self.service_wire.decode(data, datagram=True):
            self._service_events(self.session.receive(msg, self.sim.t))

    def to_sitl(self, data: bytes) -> None:
        """One datagram arriving at the SITL; its replies go to the service."""
        for msg in self.sitl_wire.decode(data, datagram=True):
            for reply in self.sim.receive(msg):
                self.to_service(self.sitl_wire.encode(reply))

    def _service_events(self, events: list[Any]) -> None:
        for ev in events:
            if isinstance(ev, Send):
                self.service_wire.set_identity(ev.system or 1, COMPONENT_ID)
                buf = self.service_wire.encode(ev.msg)
                if ev.msg.get_type() == "RC_CHANNELS_OVERRIDE":
                    self.setpoints.append(ev.msg)
                self.to_sitl(buf)

    def period(self, capture: bool = False) -> None:
        """One control period: physics, telemetry to the service, one service tick."""
        for _ in range(self.steps):
            self.sim.step()
            for msg in self.sim.outgoing():
                buf = self.sitl_wire.encode(msg)
                if capture:
                    self.captured.append(buf)
                self.to_service(buf)
        self._service_events(self.session.tick(self.sim.t))

    def engage(self) -> None:
        """Fly until the service drives: disarmed first (the handover), then armed."""
        for _ in range(round(2.0 / self.h)):
            self.period(capture=True)
        ap = self.sim.autopilot
        ap.mode = ROVER_MODES[self.session.mode_name]
        ap.armed = True
        for _ in range(round(2.0 / self.h)):
            self.period(capture=True)
        if self.session.phase != "engaged":
            raise RuntimeError(f"the harness did not engage: {self.session.waiting}")

    def commands(self) -> list[bytes]:
        """Valid commands to mutate: to the service, and to the autopilot."""
        out = []
        for cmd, target, p in (
            (mavlink.MAV_CMD_DO_PAUSE_CONTINUE, COMPONENT_ID, [1.0]),
            (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, [0.0]),
            (mavlink.MAV_CMD_DO_SET_MODE, 1, [1.0, 4.0]),
            (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 1, [33.0, 1e5]),
            (mavlink.MAV_CMD_DO_SET_ACTUATOR, 1, [0.5, 0.5]),
        ):
            params = [*p, *[0.0] * (7 - len(p))]
            msg = mavlink.MAVLink_command_long_message(1, target, cmd, 0, *params)
            out.append(self.gcs_wire.encode(msg))
        extra = [
            mavlink.MAVLink_rc_channels_override_message(1, 1, *[1700] * 8, *[0] * 10),
            mavlink.MAVLink_param_set_message(1, 1, b"SYSID_MYGCS", 7.0, 9),
            mavlink.MAVLink_set_mode_message(1, 1, 4),
            mavlink.MAVLink_request_data_stream_message(1, 1, 0, 50, 1),
            mavlink.MAVLink_command_int_message(1, 1, 0, 176, 0, 0, 1, 4, 0, 0, 0, 0, 0.0),
            mavlink.MAVLink_param_request_read_message(1, 1, b"RCMAP_ROLL", -1),
        ]
        return out + [self.gcs_wire.encode(m) for m in extra]
