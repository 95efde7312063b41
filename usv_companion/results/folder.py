"""A service run folder read back: the mission in force, the controller log and the tlog.

`usv-companion run` (and `demo`, in its `service/` sub-folder) leaves `mission.yaml`,
`controller.csv` (one row of `control_step.SAMPLE_COLUMNS` per engaged control period) and
`mavlink.tlog` (pymavlink's format: an 8-byte big-endian microsecond stamp, then one packet,
both directions) beside `service.log` and `status.json` (see `usv_companion.service.companion`).

Cut files. A process killed mid-write, or a full disk, leaves a tlog cut inside a record or
a CSV cut inside a row: both are read up to the last whole record or row, and a note says
so. A missing file, or a folder that is not a run, is a `RunFolderError` (one line).

Direction. A tlog does not say which way a packet went. The service sends every packet from
its own component (`mavlink.events.COMPONENT_ID`, 191), so a packet from that component is
"from service", every other one "to service".

Time. The tlog's stamps are read as they are (they are not assumed to be UNIX time). The
CSV's `t` is trajectory time and `vehicle_time_s` the autopilot's time_boot at the sample;
`RunClock` finds each sample's stamp: that of the setpoint the service sent for it (found in
the tlog by its values), on the service's side of the link, so a run with `--speedup`, or a
SITL that lags, maps too, whatever clock the stamps are on; the service's clock is the
stamps times the run's time scale.
"""

from __future__ import annotations

import csv
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from usv_companion.mavlink.events import COMPONENT_ID
from usv_companion.mavlink.output import OutputEncoder
from usv_companion.schema import SetupError
from usv_companion.settings.mission import Mission, MissionError, load_mission

TLOG_NAME, CSV_NAME, MISSION_NAME = "mavlink.tlog", "controller.csv", "mission.yaml"
#: How many setpoint messages a sample's own is looked for among (see `RunClock.fit`).
_LOOKAHEAD = 8
#: The columns of controller.csv that report and export need (`SAMPLE_COLUMNS` has more).
USED_COLUMNS = (
    "t", "x", "y", "psi", "u", "v", "r", "x_d", "y_d", "tracking_error", "tau_x", "tau_psi",
    "tau_x_cmd", "tau_psi_cmd", "n_left", "n_right", "filter_active", "nearest_distance",
    "state_age_s", "step_ns",
)  # fmt: skip
#: Directions of a tlog record (see the module docstring).
TO_SERVICE, FROM_SERVICE = "to_service", "from_service"


class RunFolderError(SetupError):
    """A folder that is not a usable run; the message is one line for the user."""


@dataclass(frozen=True)
class TlogRecord:
    """One decoded packet of a tlog: its stamp (µs, as written) and the pymavlink message."""

    stamp_us: int
    msg: Any

    @property
    def direction(self) -> str:
        """`FROM_SERVICE` for the service's own component, else `TO_SERVICE`."""
        return FROM_SERVICE if self.msg.get_srcComponent() == COMPONENT_ID else TO_SERVICE


@dataclass
class Tlog:
    """A tlog read back: the decoded records in file order, and what could not be used."""

    records: list[TlogRecord]
    undecodable: int = 0
    cut_bytes: int = 0
    notes: list[str] = field(default_factory=list)


def _packet_length(data: bytes, i: int) -> int | None:
    """Length of the MAVLink packet starting at data[i] (None: not a packet start)."""
    if data[i] == mavlink.PROTOCOL_MARKER_V2:
        signed = i + 2 < len(data) and data[i + 2] & mavlink.MAVLINK_IFLAG_SIGNED
        length = data[i + 1] if i + 1 < len(data) else 0
        signature = mavlink.MAVLINK_SIGNATURE_BLOCK_LEN if signed else 0
        return mavlink.HEADER_LEN_V2 + length + 2 + signature
    if data[i] == mavlink.PROTOCOL_MARKER_V1:
        length = data[i + 1] if i + 1 < len(data) else 0
        return mavlink.HEADER_LEN_V1 + length + 2
    return None


def parse_tlog(data: bytes, name: str = TLOG_NAME) -> Tlog:
    """The records of tlog bytes; a cut last record is left out, with a note."""
    parser = mavlink.MAVLink(None)
    out = Tlog([])
    i = 0
    while i < len(data):
        n = _packet_length(data, i + 8) if i + 8 < len(data) else 0
        if n is None:
            out.cut_bytes = len(data) - i
            out.notes.append(f"{name}: no packet at byte {i + 8}, read the {len(out.records)} "
                             f"records before it")  # fmt: skip
            break
        if n == 0 or i + 8 + n > len(data):
            out.cut_bytes = len(data) - i
            out.notes.append(f"{name}: the last record is cut ({out.cut_bytes} bytes), read the "
                             f"{len(out.records)} whole records before it")  # fmt: skip
            break
        (stamp,) = struct.unpack(">Q", data[i : i + 8])
        try:  # one whole packet: decoded without the byte-wise framing of parse_buffer
            out.records.append(TlogRecord(stamp, parser.decode(bytearray(data[i + 8 : i + 8 + n]))))
        except Exception:  # pymavlink raises more than MAVError on bad bytes
            out.undecodable += 1
        i += 8 + n
    if out.undecodable:
        out.notes.append(f"{name}: {out.undecodable} packets could not be decoded")
    return out


def read_tlog(path: Path) -> Tlog:
    """`parse_tlog` of a file."""
    return parse_tlog(path.read_bytes(), path.name)


def read_controller_csv(path: Path) -> tuple[dict[str, np.ndarray], list[str]]:
    """The controller log as one array per column, and notes; a cut last row is left out."""
    text = path.read_text()
    lines = text.split("\n")
    rows = list(csv.reader(lines[:-1] if lines[-1] == "" else lines))
    if not rows:
        raise RunFolderError(f"{path}: empty file (no header line)")
    header, body = rows[0], [r for r in rows[1:] if r]
    notes = []
    if body and (not text.endswith("\n") or len(body[-1]) != len(header)):
        body = body[:-1]
        notes.append(f"{path.name}: the last row is cut, read the {len(body)} whole rows")
    missing = [c for c in USED_COLUMNS if c not in header]
    if missing:
        raise RunFolderError(f"{path}: not a controller log (no column {', '.join(missing)})")
    try:
        data = np.array(body, dtype=float).reshape(len(body), len(header))
    except ValueError as e:
        raise RunFolderError(f"{path}: a row that is not numbers ({e})") from None
    return {name: data[:, i].copy() for i, name in enumerate(header)}, notes


def service_dir(path: Path) -> Path:
    """The service folder of a run: `path` itself, or a demo run's `service/`."""
    if not path.is_dir():
        raise RunFolderError(f"{path}: no such folder")
    for d in (path, path / "service"):
        if any((d / n).exists() for n in (TLOG_NAME, CSV_NAME, MISSION_NAME)):
            return d
    raise RunFolderError(
        f"{path} is not a service or demo run folder (no {CSV_NAME}, {TLOG_NAME} or "
        f"{MISSION_NAME}, here or in service/)"
    )


def _need(d: Path, name: str) -> Path:
    p = d / name
    if not p.is_file():
        raise RunFolderError(f"{d}: no {name} (a service run folder holds {TLOG_NAME}, "
                             f"{CSV_NAME} and {MISSION_NAME})")  # fmt: skip
    return p


class RunClock:
    """The tlog stamps of a run's samples, and the service's clock of a stamp (see the module
    docstring)."""

    def __init__(self, stamps_s: np.ndarray, t: np.ndarray) -> None:
        self.stamps_s = stamps_s
        self.t = t
        span = stamps_s[-1] - stamps_s[0]
        #: Service seconds per tlog second (the run's time scale when stamps are UNIX time).
        self.scale = float((t[-1] - t[0]) / span) if span > 0 else 1.0

    def stamp_us(self, t: float) -> int:
        """The tlog stamp (µs) of the sample at trajectory time t: its setpoint's when found,
        else interpolated, or extrapolated at `scale`."""
        xs, ts = self.stamps_s, self.t
        if t < ts[0]:
            x = xs[0] - (ts[0] - t) / self.scale
        elif t > ts[-1]:
            x = xs[-1] + (t - ts[-1]) / self.scale
        else:
            x = float(np.interp(t, ts, xs))
        return round(x * 1e6)

    def service_s(self, stamp_us: int) -> float:
        """The service's clock (s, up to a constant) at a tlog stamp."""
        return self.scale * stamp_us * 1e-6

    @classmethod
    def fit(cls, tlog: Tlog, samples: dict[str, np.ndarray], mission: Mission) -> RunClock | None:
        """The clock of a run, or None when fewer than two samples are found in the tlog.

        The service sends a sample's setpoint right after computing it: the sample's stamp
        is that of the next RC_CHANNELS_OVERRIDE from the service whose paddle channels are
        the sample's `n_left`, `n_right` as the mission's encoder writes them (to 1 µs of
        PWM: the CSV keeps 6 digits). Neutral and release messages between them match no
        sample and are passed over."""
        enc = OutputEncoder(mission.output, mission.vehicle.thruster_max_n)
        port, starboard = (f"chan{c}_raw" for c in enc.channels())
        sent = [
            (getattr(r.msg, port), getattr(r.msg, starboard), r.stamp_us * 1e-6)
            for r in tlog.records
            if r.msg.get_type() == "RC_CHANNELS_OVERRIDE" and r.direction == FROM_SERVICE
        ]
        stamps, times, k = [], [], 0
        for t, left, right in zip(samples["t"], samples["n_left"], samples["n_right"], strict=True):
            want = enc.setpoint(0, float(left), float(right))
            a, b = getattr(want, port), getattr(want, starboard)
            for j in range(k, min(k + _LOOKAHEAD, len(sent))):
                if abs(sent[j][0] - a) <= 1 and abs(sent[j][1] - b) <= 1:
                    stamps.append(sent[j][2])
                    times.append(float(t))
                    k = j + 1
                    break
        xs, ts = np.array(stamps), np.array(times)
        keep = np.r_[True, np.diff(xs) > 0] if len(xs) else np.zeros(0, dtype=bool)
        if keep.sum() < 2:
            return None
        return cls(xs[keep], ts[keep])


@dataclass
class RunFolder:
    """A service run read back (see the module docstring)."""

    path: Path
    mission: Mission
    samples: dict[str, np.ndarray]
    tlog: Tlog
    notes: list[str]
    clock: RunClock | None

    @property
    def engaged(self) -> bool:
        """Whether the service ever drove (the controller log has a row)."""
        return len(self.samples["t"]) > 0


def open_run(path: str | Path) -> RunFolder:
    """Read a service run folder, or a demo run's top folder."""
    d = service_dir(Path(path))
    try:
        mission = load_mission(_need(d, MISSION_NAME))
    except MissionError as e:
        raise RunFolderError(str(e)) from None
    samples, notes = read_controller_csv(_need(d, CSV_NAME))
    tlog = read_tlog(_need(d, TLOG_NAME))
    clock = RunClock.fit(tlog, samples, mission)
    notes += tlog.notes
    if clock is None and len(samples["t"]):
        notes.append(f"{TLOG_NAME}: the samples' setpoints are not in it: no reported targets, "
                     "and the samples' times are their trajectory times")  # fmt: skip
    return RunFolder(d, mission, samples, tlog, notes, clock)
