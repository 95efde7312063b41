"""`sitl --firmware`: ArduPilot's Rover firmware flies the WAM-V plant as its JSON physics.

The shell around `physics.FirmwarePhysics`: it reserves a firmware instance (the JSON port
9002 + 10·N it binds), writes the board's parameter file, starts the firmware in a working
directory of its own with `-M JSON`, a wiped board (`-w`), home at the plant's start and
`--defaults` = the bench calibration, the `--params` files, then what the bridge needs
(SIM_RATE_HZ, the AIS receiver on SERIAL2, a MAVLink port for the bridge on SERIAL5) and the
mission's `sitl.params` last. Then it answers every servo frame, lock-step, and

- writes the ground truth as the built-in SITL does (`sitl.groundtruth`), armed and mode
  read from the firmware's HEARTBEAT on the bridge's own MAVLink port;
- sends each AIS vessel's position reports and static data as NMEA sentences into SERIAL2
  (`nmea`), at the rates of ITU-R M.1371 in simulated time;
- sends each radar target's FOLLOW_TARGET from the radar driver's component into SERIAL5,
  which the firmware routes to its other links, as a radar on a serial port of the boat.

`--gcs` is SERIAL0, `--companion` SERIAL1: `udpout:HOST:PORT` (the firmware's
`udpclient:`, it sends first) or `tcp:PORT` (it listens). Stop: SIGINT/SIGTERM, or
`duration_s` of simulated time.
"""

from __future__ import annotations

import math
import random
import select
import socket
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from usv_companion import assemble
from usv_companion.control.trajectory import TrajectoryPoint
from usv_companion.mavlink import protocol
from usv_companion.mavlink.geo import ned_to_geodetic
from usv_companion.settings.mission import Mission, TargetConfig

from .. import telemetry as tm
from ..groundtruth import GroundTruthWriter
from ..launch import free_port
from ..plant import Plant
from ..server import RunStats, ground_truth_meta
from ..simulation import COLUMNS, RADAR_COMPID, target_columns
from . import nmea
from .physics import FirmwarePhysics, parse_servo_frame
from .process import BENCH_PARAMS, JSON_PORT, FirmwareArgs, FirmwareProcess

#: The firmware's physics rate (SIM_RATE_HZ): 8 frames per Rover loop (50 Hz).
PHYSICS_HZ = 400
#: SERIALn_PROTOCOL values (`libraries/AP_SerialManager/AP_SerialManager.h`): MAVLink2, AIS.
PROTOCOL_MAVLINK2, PROTOCOL_AIS = 2, 40
AIS_SERIAL, BRIDGE_SERIAL = 2, 5
#: How long the firmware may leave a frame unsent (wall s) before the bridge gives up on it.
FRAME_TIMEOUT_S = 30.0


def firmware_endpoint(text: str) -> str:
    """A project endpoint as the firmware's `--serialN` spec; ValueError if it has none."""
    if text.startswith("tcp:") and text[4:].isdigit():
        return text
    kind, host, port = protocol.parse_endpoint(text)
    if kind != "udpout":
        raise ValueError(f"{text!r}: the firmware's serial ports are udpout:HOST:PORT or tcp:PORT")
    return f"udpclient:{host}:{port}"


def reserve_instance(first: int = 0, last: int = 40) -> tuple[int, socket.socket]:
    """The first firmware instance whose JSON port is free, with that port bound (held by
    the bridge while it runs, so two bridges never share an instance)."""
    for n in range(first, last):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind(("127.0.0.1", JSON_PORT + 10 * n))
        except OSError:
            s.close()
            continue
        if all(_tcp_free(5760 + 10 * n + k) for k in range(4)):
            return n, s
        s.close()
    raise OSError(f"no free ArduPilot SITL instance in {first}..{last - 1}")


def _tcp_free(port: int) -> bool:
    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


@dataclass
class _Vessel:
    """One mission target as the bridge transmits it: its configuration and when its next
    AIS position report and static data are due (physics time, s)."""

    config: TargetConfig
    next_position_s: float = 0.0
    next_static_s: float = 0.0


class Bridge:
    """The firmware, its physics and its sensors for one run."""

    def __init__(
        self,
        mission: Mission,
        args: FirmwareArgs,
        json_sock: socket.socket,
        workdir: Path,
        seed: int | None,
    ) -> None:
        self.mission = mission
        plan = assemble.plan(mission)
        self.physics = FirmwarePhysics(Plant(mission, plan.initial))
        self.motions = [pt.motion for pt in plan.targets]
        self.vessels = [_Vessel(c) for c in mission.targets]
        self.origin = (mission.origin.lat_deg, mission.origin.lon_deg)
        self.rng = random.Random(mission.sitl.seed if seed is None else seed)
        self.json_sock = json_sock
        self.monitor = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.monitor.bind(("127.0.0.1", 0))
        self.monitor.setblocking(False)
        self.monitor_peer: tuple[str, int] | None = None
        self.wire = mavlink.MAVLink(None, srcSystem=1, srcComponent=RADAR_COMPID)
        self.wire.robust_parsing = True
        self.ais_port = free_port(socket.SOCK_STREAM)
        self.ais_sock: socket.socket | None = None
        self.ais_sent = 0
        self.next_radar = 0.0
        self.rephased = False
        self.armed = 0.0
        self.mode = float("nan")
        args.serials = {
            **args.serials,
            AIS_SERIAL: f"tcp:{self.ais_port}",
            BRIDGE_SERIAL: f"udpclient:127.0.0.1:{self.monitor.getsockname()[1]}",
        }
        board = workdir / "bridge.param"
        lines = [
            f"SIM_RATE_HZ {PHYSICS_HZ}",
            f"SERIAL{AIS_SERIAL}_PROTOCOL {PROTOCOL_AIS}",
            "AIS_TYPE 1",
            f"SERIAL{BRIDGE_SERIAL}_PROTOCOL {PROTOCOL_MAVLINK2}",
        ] + [f"{k} {v:g}" for k, v in mission.sitl.params.items()]
        board.write_text("\n".join(lines) + "\n")
        args.defaults = [BENCH_PARAMS, *args.defaults, board]
        self.process = FirmwareProcess(args, workdir)

    def step(self, timeout_s: float) -> tuple[float, ...] | None:
        """Wait up to timeout_s for a servo frame or a firmware message; the ground-truth
        row if a frame was answered."""
        ready, _, _ = select.select([self.json_sock, self.monitor], [], [], timeout_s)
        if self.monitor in ready:
            self._read_monitor()
        if self.json_sock not in ready:
            return None
        data, addr = self.json_sock.recvfrom(4096)
        frame = parse_servo_frame(data)
        if frame is None:
            return None
        reply, row = self.physics.answer(frame, self.armed > 0)
        self.json_sock.sendto(reply, addr)
        if row is None:
            return None
        t = row[0]
        positions = [m.sample(self.target_time(t)) for m in self.motions]
        self._sensors(self.physics.t, positions)
        return (*row, self.armed, self.mode, *(c for p in positions for c in (p.x, p.y)))

    def target_time(self, t: float) -> float:
        """The targets' own clock at physics time t (`Plant.scenario_time`)."""
        return self.physics.plant.scenario_time(t)

    def _read_monitor(self) -> None:
        while True:
            try:
                data, peer = self.monitor.recvfrom(65536)
            except BlockingIOError:
                return
            self.monitor_peer = peer
            for msg in self.wire.parse_buffer(data) or []:
                if (
                    msg.get_type() == "HEARTBEAT"
                    and msg.get_srcSystem() == 1
                    and msg.get_srcComponent() == 1
                ):
                    self.armed = float(bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED))
                    self.mode = float(msg.custom_mode)

    def _sensors(self, t: float, positions: list[TrajectoryPoint]) -> None:
        """The AIS transmissions and radar sweeps due at physics time t. When the scenario
        starts every vessel transmits at once and its slots count from then, so each run
        meets the encounter with reports of the same ages."""
        tt = self.target_time(t)
        if not self.rephased and self.physics.plant.started_at is not None:
            self.rephased = True
            for v in self.vessels:
                v.next_position_s = t
        for v, p in zip(self.vessels, positions, strict=True):
            c = v.config
            if c.mmsi is not None and t >= v.next_position_s:
                r = tm.measured(c, p, self.rng)
                lat, lon = ned_to_geodetic(r.x, r.y, *self.origin)
                sog = math.hypot(r.vn, r.ve)
                cog = nmea.course_deg(r.vn, r.ve)
                report = nmea.Report(c.mmsi, lat, lon, sog, cog, cog, r.sigma_m < 10.0,
                                     int(tt) % 60)  # fmt: skip
                if self._ais(nmea.position_sentences(report, c.ais_class)):
                    v.next_position_s = t + nmea.report_interval_s(c.ais_class, sog)
            static = c.mmsi is not None and c.ais_class == "A" and t >= v.next_static_s
            if static and self._ais(nmea.static_sentences(c.mmsi, c.name, 5, 5, 2, 2)):
                v.next_static_s = t + nmea.STATIC_INTERVAL_S
        if t >= self.next_radar and self.monitor_peer is not None:
            self.next_radar = t + self.mission.sitl.radar_interval_s
            for v, p in zip(self.vessels, positions, strict=True):
                if v.config.track_id is not None:
                    msg = tm.radar_track(tm.measured(v.config, p, self.rng), t, self.origin)
                    self.monitor.sendto(msg.pack(self.wire), self.monitor_peer)

    def _ais(self, sentences: list[str]) -> bool:
        """Write sentences into the AIS receiver's serial port; False while it is not up
        yet (the firmware opens it a moment after boot): the report is then sent again at
        the next frame, as the receiver would hear the vessel's next transmission."""
        if self.ais_sock is None:
            try:
                self.ais_sock = socket.create_connection(("127.0.0.1", self.ais_port), 0.2)
            except OSError:
                return False
        try:
            self.ais_sock.sendall("".join(s + "\r\n" for s in sentences).encode("ascii"))
        except OSError:
            self.ais_sock.close()
            self.ais_sock = None
            return False
        self.ais_sent += len(sentences)
        return True

    def close(self) -> int | None:
        code = self.process.stop()
        for s in (self.ais_sock, self.monitor, self.json_sock):
            if s is not None:
                s.close()
        return code


def serve_firmware(
    mission: Mission,
    firmware: Path,
    gcs: str | None = None,
    companion: str | None = None,
    speedup: float = 1.0,
    seed: int | None = None,
    log_dir: str | Path | None = None,
    duration_s: float | None = None,
    stopping: Callable[[], bool] = lambda: False,
    params_files: Sequence[Path] = (),
    workdir: str | Path | None = None,
) -> RunStats:
    """Run the firmware on the plant until `stopping()` or `duration_s` of physics time;
    RuntimeError (with the end of its console) if the firmware exits or stops sending."""
    if not speedup > 0:
        raise ValueError(f"speedup must be positive, got {speedup}")
    serials = {}
    if gcs is not None:
        serials[0] = firmware_endpoint(gcs)
    if companion is not None:
        serials[1] = firmware_endpoint(companion)
    instance, json_sock = reserve_instance()
    s0 = assemble.plan(mission).initial
    lat, lon = ned_to_geodetic(s0.x, s0.y, mission.origin.lat_deg, mission.origin.lon_deg)
    args = FirmwareArgs(
        firmware=firmware, home=(lat, lon, 0.0, math.degrees(s0.psi) % 360.0),
        defaults=list(params_files), serials=serials, speedup=speedup, instance=instance,
    )  # fmt: skip
    if workdir is not None:
        base = Path(workdir)
    elif log_dir is not None:
        base = Path(log_dir) / "firmware"
    else:
        base = Path(tempfile.mkdtemp(prefix="usv-firmware-"))
    base.mkdir(parents=True, exist_ok=True)
    bridge = Bridge(mission, args, json_sock, base, seed)
    columns = COLUMNS + target_columns(len(mission.targets))
    writer = None
    if log_dir is not None:
        meta = ground_truth_meta(mission, PHYSICS_HZ, bridge.physics.plant.params, speedup, seed)
        meta.update(firmware=str(firmware), instance=instance)
        writer = GroundTruthWriter(log_dir, columns, meta)
    wall0 = time.monotonic()
    last_frame = wall0
    try:
        while not stopping() and (duration_s is None or bridge.physics.t < duration_s - 1e-9):
            row = bridge.step(0.2)
            now = time.monotonic()
            if row is not None:
                last_frame = now
                if writer is not None:
                    writer.write(row)
            elif not bridge.process.alive() or now - last_frame > FRAME_TIMEOUT_S:
                tail = "\n".join(bridge.process.console().splitlines()[-15:])
                raise RuntimeError(f"the firmware stopped sending servo frames:\n{tail}")
    finally:
        wall = time.monotonic() - wall0
        bridge.close()
        stats = RunStats(bridge.physics.t, wall, 0.0, bridge.physics.frames, {})
        if writer is not None:
            writer.close(
                sim_time_s=stats.sim_time_s,
                wall_time_s=round(wall, 3),
                ais_sentences=bridge.ais_sent,
                resent_frames=bridge.physics.repeats,
            )
    return stats
