"""The SITL without its sockets and clock: plant, targets, autopilot and realism, stepped.

`Simulation.step()` advances exactly one physics step of 1/physics_hz and returns the
ground-truth row of that step; `receive(msg)` applies one decoded message at the current
simulated time; `outgoing()` lists the autopilot's telemetry due now and `radar_tracks()`
the radar driver's (another component). Deterministic for a given seed.

The autopilot is a stock Rover (`sitl.autopilot`) booted with Rover's defaults, then the
parameters given (a parameter file, `sitl.params`). Its AIS receiver hears each target with
an mmsi every `sitl.ais_interval_s` and keeps AP_AIS's vessel list (`sitl.rover.ais`);
AIS_VESSEL goes out only when asked for. When the scenario starts every vessel transmits at
once and its slots count from then (as `sitl.firmware.serve` does), so each run meets the
encounter with reports of the same ages, however long the pilot took to hand over. Until
`sitl.ekf_startup_s` after each boot, GLOBAL_POSITION_INT says lat = lon = 0, as Rover's does
before its EKF has an origin, and EKF_STATUS_REPORT has no absolute position (EKF3's flags
0x00a7, then 0x033f).

The plant (`sitl.plant.Plant`) is driven by SERVO1 / SERVO3 PWM; the row logs the thrust
that was applied over the step. The boat and the targets wait at their start until the
thrusters first move while armed (`Plant.scenario_time`).
"""

from __future__ import annotations

import math
import random
from typing import NamedTuple

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.rover.ais import AisSender, AisVessel, ais_position
from usv_companion import assemble
from usv_companion.control.trajectory import Trajectory
from usv_companion.mavlink.geo import ned_to_geodetic
from usv_companion.model import VesselState
from usv_companion.settings.mission import Mission, TargetConfig
from usv_companion.simulation.realism import DelayLine, lost, noisy_state

from . import telemetry as tm
from .autopilot import LEFT_SERVO, RIGHT_SERVO, SENT, Autopilot, Message
from .faults import within
from .plant import Plant
from .rover.params import ParamTable

#: Columns of the ground-truth log, in order; then `tgt<i>_x`, `tgt<i>_y` per target.
COLUMNS: tuple[str, ...] = (
    "t", "x", "y", "psi", "u", "v", "r",
    "n_left", "n_right", "t_left", "t_right", "tau_x", "tau_psi", "armed", "mode",
)  # fmt: skip


def target_columns(n: int) -> tuple[str, ...]:
    """Column names of the positions of n targets."""
    return tuple(f"tgt{i}_{axis}" for i in range(n) for axis in ("x", "y"))


class Target(NamedTuple):
    """A mission target with its motion."""

    config: TargetConfig
    motion: Trajectory


class Simulation:
    """Plant + targets + autopilot, advanced one physics step at a time."""

    def __init__(
        self,
        mission: Mission,
        seed: int | None = None,
        boot_unix_s: float = 0.0,
        params: dict[str, float] | None = None,
    ) -> None:
        """`params`: a parameter file's values, applied before `sitl.params`; ValueError if
        one is not a parameter of the firmware."""
        cfg = mission.sitl
        self.mission = mission
        self.realism = cfg.realism
        self.physics_hz = mission.sim.physics_hz
        self.h = 1.0 / self.physics_hz
        self.k = 0
        self.boot_unix_s = boot_unix_s
        self.rng = random.Random(cfg.seed if seed is None else seed)
        self.boot_params = {**(params or {}), **cfg.params}
        self.autopilot = self._boot()
        self.ais = AisSender(cfg.firmware)
        self.next_ais: dict[str, float] = {}
        self.rephased = False  # the AIS slots counted from the scenario's start
        self.next_radar = 0.0
        self.faults = cfg.faults
        self.t_booted = 0.0  # simulated time at which the autopilot (last) booted
        plan = assemble.plan(mission)
        self.vessel = Plant(mission, plan.initial)
        self.plant = self.vessel.params
        self.origin = (mission.origin.lat_deg, mission.origin.lon_deg)
        self.targets = [
            Target(tc, pt.motion) for tc, pt in zip(mission.targets, plan.targets, strict=True)
        ]
        self.columns = COLUMNS + target_columns(len(self.targets))
        self.delay: DelayLine[VesselState] | None = None
        if self.realism.sensor_delay_s > 0:
            self.delay = DelayLine(self.realism.sensor_delay_s)
            self.delay.push(0.0, self.state)

    @property
    def t(self) -> float:
        """Simulated time (s): a whole number of physics steps."""
        return self.k * self.h

    @property
    def t_boot(self) -> float:
        """The autopilot's time since its (last) boot: what time_boot_ms says."""
        return self.t - self.t_booted

    def down(self) -> bool:
        """Whether the autopilot is rebooting now (`sitl.faults.reboot_at_s`): it is silent."""
        f = self.faults
        return within(f.reboot_at_s, f.reboot_s, self.t)

    def lost(self) -> bool:
        """Whether the next packet is lost (`sitl.realism.packet_loss`, a loss burst)."""
        f = self.faults
        return within(f.loss_at_s, f.loss_s, self.t) or lost(self.realism, self.rng)

    def receive(self, msg: Message) -> list[Message]:
        """Apply one received message now (unless it is lost); return the replies."""
        if self.lost() or self.down():
            return []
        return self.autopilot.handle(msg, self.t_boot)

    def _boot(self) -> Autopilot:
        return Autopilot(ParamTable(self.mission.sitl.firmware, self.boot_params))

    def _reboot(self) -> None:
        f = self.faults
        assert f.reboot_at_s is not None
        self.autopilot = self._boot()
        self.ais = AisSender(self.mission.sitl.firmware)
        self.t_booted = f.reboot_at_s + f.reboot_s

    def step(self) -> tuple[float, ...]:
        """Advance one physics step; the ground-truth row of the step (see `columns`)."""
        t, s = self.t, self.state
        ap = self.autopilot
        if not self.down():
            ap.update(self.t_boot)
            self._ais_receiver()
        applied = self.vessel.step(ap.pwm(LEFT_SERVO), ap.pwm(RIGHT_SERVO), self.h, t, ap.armed)
        if self.vessel.started_at is not None and not self.rephased:
            self.rephased = True  # every vessel transmits at the scenario's start
            self.next_ais = {tg.config.name: self.vessel.started_at for tg in self.targets}
        row = (t, *s, *applied, float(ap.armed), float(ap.mode))
        t_scenario = self.vessel.scenario_time(t)
        for target in self.targets:
            p = target.motion.sample(t_scenario)
            row += (p.x, p.y)
        self.k += 1
        reboot = self.faults.reboot_at_s
        if reboot is not None and t < reboot <= self.t:
            self._reboot()
        if self.delay is not None:
            self.delay.push(self.t, self.state)
        return row

    @property
    def state(self) -> VesselState:
        """The true state of the boat now."""
        return self.vessel.state

    def _ais_receiver(self) -> None:
        """Each target with an mmsi transmits a position report every `sitl.ais_interval_s`;
        the autopilot's AIS receiver decodes it into AP_AIS's list (`AP_AIS::update`)."""
        f = self.faults
        jump = f.ais_jump_m if within(f.ais_jump_at_s, f.ais_jump_s, self.t) else 0.0
        t_boot = self.t_boot
        for r in self.target_reports(mmsi_due=True):
            assert r.mmsi is not None
            lat, lon = ned_to_geodetic(r.x + jump, r.y, *self.origin)
            sog = math.hypot(r.vn, r.ve)
            cog = math.degrees(math.atan2(r.ve, r.vn)) % 360.0 if sog > 0 else None
            self.ais.update(
                AisVessel(
                    r.mmsi, t_boot, ais_position(lat), ais_position(lon),
                    min(1022, round(sog / KNOT_MPS * 10.0)),
                    3600 if cog is None else round(cog * 10.0) % 3600,
                    511 if cog is None else round(cog) % 360,
                    nav_status=0 if sog > 0 else 5,
                    position_accuracy=r.sigma_m < 10.0,
                    bow=5, stern=5, port=2, starboard=2, name=r.name.upper(),
                )
            )  # fmt: skip

    def measured(self) -> VesselState:
        """The state as the autopilot's estimator reports it now: delayed, then noisy."""
        s = self.state
        if self.delay is not None:
            s = self.delay.get(self.t) or s
        f = self.faults
        if within(f.gps_glitch_at_s, f.gps_glitch_s, self.t):
            s = s._replace(x=s.x + f.gps_glitch_m)
        return noisy_state(self.realism, s, self.rng)

    def target_reports(self, mmsi_due: bool = False) -> list[tm.TargetReport]:
        """Every target as its sensor sees it now (position noise = position_accuracy_m);
        with `mmsi_due`, only the AIS targets whose next transmission is due (and each is
        then scheduled `sitl.ais_interval_s` later)."""
        out = []
        for target in self.targets:
            c = target.config
            if mmsi_due:
                if c.mmsi is None or self.t < self.next_ais.get(c.name, 0.0) - 1e-9:
                    continue
                self.next_ais[c.name] = self.t + self.mission.sitl.ais_interval_s
            p = target.motion.sample(self.vessel.scenario_time(self.t))
            out.append(tm.measured(c, p, self.rng))
        return out

    def radar_tracks(self) -> list[Message]:
        """FOLLOW_TARGET of every target with a track_id, once a sweep: the radar driver's
        messages (component `RADAR_COMPID` of the vehicle's system, not the autopilot)."""
        if self.t < self.next_radar - 1e-9:
            return []
        self.next_radar = self.t + self.mission.sitl.radar_interval_s
        reports = [r for r in self.target_reports() if r.track_id is not None]
        return [tm.radar_track(r, self.t, self.origin) for r in reports]

    def outgoing(self) -> list[Message]:
        """The messages due at the current time (streams and one-off requests)."""
        if self.down():
            return []
        t, ap = self.t_boot, self.autopilot
        # EKF_STATUS_REPORT is scheduled as any stream but built here, not by the autopilot
        ekf = mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT
        ids = ap.due(t, _SENT_HERE)
        if not ids and not ap.texts:
            return []
        est: tm.Estimate | None = None
        out: list[Message] = []
        for msg_id in ids:
            if msg_id in _NEEDS_ESTIMATE and est is None:
                est = tm.estimate(t, self.measured(), self.origin)
            if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
                out.append(ap.heartbeat())
            elif msg_id == mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
                out.append(tm.global_position_int(est, t >= self.mission.sitl.ekf_startup_s))
            elif msg_id == mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
                out.append(tm.local_position_ned(est))
            elif msg_id == mavlink.MAVLINK_MSG_ID_ATTITUDE:
                out.append(tm.attitude(est))
            elif msg_id == ekf:
                out.append(tm.ekf_status_report(t >= self.mission.sitl.ekf_startup_s))
            elif msg_id == mavlink.MAVLINK_MSG_ID_GPS_RAW_INT:
                out.append(tm.gps_raw_int(est, self.realism))
            elif msg_id == mavlink.MAVLINK_MSG_ID_VFR_HUD:
                out.append(tm.vfr_hud(est, ap))
            elif msg_id == mavlink.MAVLINK_MSG_ID_SYS_STATUS:
                out.append(tm.sys_status())
            elif msg_id == mavlink.MAVLINK_MSG_ID_SYSTEM_TIME:
                out.append(tm.system_time(t, self.boot_unix_s + self.t_booted))
            elif msg_id == mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW:
                out.append(tm.servo_output_raw(t, ap))
            elif msg_id == mavlink.MAVLINK_MSG_ID_RC_CHANNELS:
                out.append(tm.rc_channels(t, ap))
            elif msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
                out.append(tm.autopilot_version(self.mission.sitl.firmware))
            elif msg_id == mavlink.MAVLINK_MSG_ID_AIS_VESSEL:
                fields = self.ais.send(t)
                if fields is not None:
                    text = {k: str(fields[k]).encode() for k in ("callsign", "name")}
                    out.append(mavlink.MAVLink_ais_vessel_message(**{**fields, **text}))
        out += ap.texts
        ap.texts = []
        return out


#: The radar driver's component id (MAV_COMP_ID_PERIPHERAL).
RADAR_COMPID = mavlink.MAV_COMP_ID_PERIPHERAL
#: One knot in m/s (AIS speeds are in 0.1 knot).
KNOT_MPS = 1852.0 / 3600.0

#: What `outgoing` sends: the autopilot's messages and EKF_STATUS_REPORT.
_SENT_HERE = SENT | {mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT}
_NEEDS_ESTIMATE = frozenset(
    (
        mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
        mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
        mavlink.MAVLINK_MSG_ID_ATTITUDE,
        mavlink.MAVLINK_MSG_ID_GPS_RAW_INT,
        mavlink.MAVLINK_MSG_ID_VFR_HUD,
    )
)
