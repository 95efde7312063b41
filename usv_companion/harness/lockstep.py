"""The SITL's simulation and the service's session in lock step, with no sockets.

`Harness` runs `sitl.simulation.Simulation` and a `Session` in simulated time, each behind
its own `Wire` (signed with one key when signing is on). One control period is a whole
number of physics steps followed by one session tick. Nothing depends on the wall clock,
so what it shows is deterministic: the fuzzer and the fault tests run on it.

The SITL boots with `params` (a parameter file's values), by default the file shipped for
the mission's output mode, as the e2e rig loads it (`{}`: a factory-fresh Rover). Its
autopilot's telemetry and replies come from component 1, its radar driver's tracks from
`RADAR_COMPID`, as `sitl.server` sends them.

The SITL→service path is the real SITL's link (`sitl.server`, `sitl.links.UdpLink`) in
simulated time: every datagram the SITL sends (telemetry and replies alike) passes the
link's fault `Shaper` when `sitl.faults` duplicates, reorders or delays (its generator
seeded from the simulation's, as the server seeds it), delayed datagrams are released at
the first physics step at or after their time, and each datagram written is lost when
`Simulation.lost()` says so (a loss burst, `sitl.realism.packet_loss`). The faults inside
`Simulation` (loss of what it receives, AIS jump, GPS glitch, reboot) act as they do in
the SITL. The service→SITL path has no shaper, as in the SITL; what the SITL drops on
receipt it drops here.

With `record=True` the harness keeps what it saw, in order: `log`, one `Seen` (simulated
time, direction, message) per message decoded by the service (`TO_SERVICE`), sent by it
(`FROM_SERVICE`) and per notice of the session (`NOTICE`, the message is the `Notice`);
and `truth`, the ground-truth row of every physics step (`Simulation.columns`).
"""

from __future__ import annotations

import random
from collections import Counter
from collections.abc import Iterable, Mapping
from typing import Any, NamedTuple

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.autopilot import COMPID, SYSID
from sitl.faults import Shaper
from sitl.launch import shipped_params
from sitl.simulation import RADAR_COMPID, Simulation
from usv_companion import assemble
from usv_companion.mavlink.events import COMPONENT_ID, Notice, Send
from usv_companion.mavlink.protocol import ROVER_MODES
from usv_companion.mavlink.signing import Signing
from usv_companion.mavlink.step_clock import DUE_SLACK_S
from usv_companion.mavlink.wire import Wire
from usv_companion.settings.mission import Mission
from usv_companion.settings.param_file import read_param_file

#: A fixed signing key for the harness (not a secret).
FUZZ_KEY = bytes(range(32))
GCS_SYSID = 255
#: Directions of `Seen`: received by the service, sent by it, a notice of the session.
TO_SERVICE, FROM_SERVICE, NOTICE = "to service", "from service", "notice"


def shipped(mission: Mission) -> dict[str, float]:
    """The parameter file shipped for the mission's output mode ({} if there is none): what
    the e2e rig, the demo and the soak load into the SITL."""
    path = shipped_params(mission.output.mode)
    return read_param_file(path, missing_ok=True)


class Seen(NamedTuple):
    """One thing the harness saw: at simulated time t, in a direction, a message."""

    t: float
    direction: str
    msg: Any


class Harness:
    """SITL simulation and service session, lock-stepped through their wires."""

    def __init__(
        self,
        mission: Mission,
        signed: bool = False,
        seed: int = 0,
        *,
        record: bool = False,
        params: Mapping[str, float] | None = None,
    ) -> None:
        self.mission = mission
        boot = shipped(mission) if params is None else dict(params)
        self.sim = Simulation(mission, seed, boot_unix_s=1.7e9, params=boot)
        faults = mission.sitl.faults
        # as `sitl.server.serve` builds the link's shaper (and only then draws from the rng)
        self.shaper: Shaper | None = None
        if faults.duplicate > 0 or faults.reorder > 0 or faults.delay_s > 0:
            self.shaper = Shaper(faults, random.Random(self.sim.rng.random()))
        rates = assemble.rates(mission)
        self.session = assemble.session(mission)
        self.h = rates.period_s
        self.steps = rates.substeps
        self.rejections: Counter[str] = Counter()
        allow = [mavlink.MAVLINK_MSG_ID_RADIO_STATUS]

        def signing() -> Signing | None:
            return Signing(FUZZ_KEY, allow, clock=self.clock) if signed else None

        self.service_wire = Wire(1, COMPONENT_ID, signing(), self._reject)
        self.sitl_wire = Wire(SYSID, COMPID, signing(), self._reject)
        self.gcs_wire = Wire(GCS_SYSID, 190, signing())
        self.signed = signed
        self.record = record
        self.setpoints: list[Any] = []
        self.captured: list[bytes] = []
        self.log: list[Seen] = []
        self.truth: list[tuple[float, ...]] = []
        self.sent = 0  # datagrams the SITL wrote towards the service
        self.dropped = 0  # of those, lost (`Simulation.lost()`)

    def _reject(self, reason: str) -> None:
        self.rejections[reason] += 1

    def clock(self) -> float:
        """The UNIX time of both ends: simulated time after a fixed boot time."""
        return 1.7e9 + self.sim.t

    def to_service(self, data: bytes) -> None:
        """One datagram arriving at the service."""
        for msg in self.service_wire.decode(data, datagram=True):
            if self.record:
                self.log.append(Seen(self.sim.t, TO_SERVICE, msg))
            self._service_events(self.session.receive(msg, self.sim.t))
            if self.session.next_step_s() <= self.sim.t + DUE_SLACK_S:  # a new state
                self._service_events(self.session.timer(self.sim.t))

    def to_sitl(self, data: bytes) -> None:
        """One datagram arriving at the SITL; its replies go back through the SITL's link."""
        for msg in self.sitl_wire.decode(data, datagram=True):
            self._sitl_send(self.sim.receive(msg))

    def _sitl_send(
        self, msgs: Iterable[Any], capture: bool = False, component: int = COMPID
    ) -> None:
        """Messages the SITL sends now from `component` of the vehicle: encoded, shaped,
        then written (`UdpLink.send`)."""
        self.sitl_wire.set_identity(SYSID, component)
        for msg in msgs:
            buf = self.sitl_wire.encode(msg)
            if capture:
                self.captured.append(buf)
            for out in [buf] if self.shaper is None else self.shaper.push(self.sim.t, buf):
                self._sitl_write(out)

    def _sitl_write(self, buf: bytes) -> None:
        """One datagram on the wire to the service, unless it is lost (`UdpLink.write`)."""
        if self.sim.lost():
            self.dropped += 1
            return
        self.sent += 1
        self.to_service(buf)

    def _service_events(self, events: list[Any]) -> None:
        for ev in events:
            if isinstance(ev, Send):
                self.service_wire.set_identity(ev.system or 1, COMPONENT_ID)
                buf = self.service_wire.encode(ev.msg)
                if ev.msg.get_type() == "RC_CHANNELS_OVERRIDE":
                    self.setpoints.append(ev.msg)
                if self.record:
                    self.log.append(Seen(self.sim.t, FROM_SERVICE, ev.msg))
                self.to_sitl(buf)
            elif isinstance(ev, Notice) and self.record:
                self.log.append(Seen(self.sim.t, NOTICE, ev))

    def period(self, capture: bool = False) -> None:
        """One control period: physics, telemetry to the service (each message followed by
        the session's timer when a step is due: the step follows the state), then the
        session's timer (the watchdog's step, when due).

        After each physics step the delayed datagrams now due leave first, then the
        autopilot's telemetry due at the new time, then the radar driver's tracks
        (`UdpLink.flush`, then `UdpLink.send`, as `sitl.server.serve` orders them).
        """
        for _ in range(self.steps):
            row = self.sim.step()
            if self.record:
                self.truth.append(row)
            if self.shaper is not None:
                for out in self.shaper.due(self.sim.t):
                    self._sitl_write(out)
            self._sitl_send(self.sim.outgoing(), capture)
            tracks = self.sim.radar_tracks()
            if tracks:
                self._sitl_send(tracks, capture, RADAR_COMPID)
        self._service_events(self.session.timer(self.sim.t))

    def run_until(self, t: float) -> None:
        """Control periods until the simulated time is at least t."""
        while self.sim.t < t - 1e-9:
            self.period()

    def engage(self, timeout_s: float = 30.0) -> None:
        """Fly until the service drives, as a pilot hands over: disarmed for 2 s and until
        the preflight has decided (at most `timeout_s`), then armed in the engagement mode
        for 2 s; RuntimeError if the service is not driving then."""
        for i in range(round(timeout_s / self.h)):
            self.period(capture=True)
            if i + 1 >= round(2.0 / self.h) and self.session.preflight.state in (
                "passed", "failed",
            ):  # fmt: skip
                break
        ap = self.sim.autopilot
        ap.mode = ROVER_MODES[self.session.mode_name]
        ap.armed = True
        for _ in range(round(2.0 / self.h)):
            self.period(capture=True)
        if self.session.phase != "engaged":
            raise RuntimeError(f"the harness did not engage: {self.session.waiting}")

    def texts(self) -> list[str]:
        """The session's notices so far (recorded), in order."""
        return [s.msg.text for s in self.log if s.direction == NOTICE]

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
