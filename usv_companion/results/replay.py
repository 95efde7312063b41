"""Replay of a service run: its recorded session inputs fed to a fresh session, the setpoints
compared with the ones it sent.

The run folder (`usv-companion run`, or a demo's `service/`) holds `mission.yaml`,
`inputs.csv` (`service.record`: every call of the session with its instant, the parameter
values in force at the start, and the tlog record of every message sent) and
`mavlink.tlog`. The replay builds a session of the mission (or of `mission`, another one)
with those parameters, and makes the same calls in the same order at the same instants:
`receive` with the message of the tlog record each one names, `rejected`, `timer`,
`shutdown`. The controller reads no clock, so with the run's own mission it reproduces the
run's messages exactly.

A sample is a call in which the run or the replay sent a setpoint (the output encoder's
kind of message: RC_CHANNELS_OVERRIDE or the actuator command); it diverged when the
setpoints of that call differ (field by field, as sent: both packed and read back). With
another mission, `write_alternative` writes the alternative's control samples beside the
run's own (replayed with its own mission) as CSV and a figure of tau_x, tau_psi and the
tracking error.
"""

from __future__ import annotations

import csv
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from usv_companion import assemble
from usv_companion.mavlink.events import Sample, Send
from usv_companion.mavlink.session import Session
from usv_companion.mavlink.wire import packet_size
from usv_companion.results.folder import MISSION_NAME, TLOG_NAME, RunFolderError, service_dir
from usv_companion.service.record import (
    INPUTS_NAME,
    RECEIVE,
    REJECTED,
    SENT,
    SHUTDOWN,
    TICK,
    Inputs,
    InputsError,
    read_inputs,
)
from usv_companion.settings.mission import Mission, MissionError, load_mission

#: Columns of the alternative's CSV (`write_alternative`), after t_s.
CHANNELS = ("tau_x", "tau_psi", "tracking_error", "n_left", "n_right")


class ReplayError(RunFolderError):
    """A run that cannot be replayed; the message is one line."""


@dataclass
class Replay:
    """What a replay gave: per sample (call with a setpoint), its instant, the recorded and
    the replayed setpoints' fields; the replay's control rows by call."""

    t_s: list[float] = field(default_factory=list)
    recorded: list[list[tuple]] = field(default_factory=list)
    replayed: list[list[tuple]] = field(default_factory=list)
    rows: dict[int, dict[str, float]] = field(default_factory=dict)

    @property
    def diverged(self) -> list[int]:
        """The samples whose setpoints differ."""
        return [
            i for i, (a, b) in enumerate(zip(self.recorded, self.replayed, strict=True)) if a != b
        ]

    def summary(self) -> dict[str, Any]:
        """`samples`, `diverged`, `first_divergence_s` (service clock since the start)."""
        d = self.diverged
        return {
            "samples": len(self.t_s),
            "diverged": len(d),
            "first_divergence_s": round(self.t_s[d[0]], 6) if d else None,
            "steps": len(self.rows),
        }


def tlog_records(data: bytes) -> list[tuple[int, bytes]]:
    """The (stamp µs, packet) records of tlog bytes, in file order; a cut last record is
    left out."""
    out = []
    i = 0
    while i + 8 < len(data):
        head = packet_size(data, i + 8)
        if head is None or i + 8 + head[0] > len(data):
            break
        (stamp,) = struct.unpack(">Q", data[i : i + 8])
        out.append((stamp, data[i + 8 : i + 8 + head[0]]))
        i += 8 + head[0]
    return out


def _fields(msg: Any) -> tuple:
    return (msg.get_type(), *(getattr(msg, f) for f in msg.get_fieldnames()))


class _Reader:
    """Decodes tlog records by index, checked against the inputs' instants."""

    def __init__(self, path: Path, start_unix_us: int) -> None:
        self.path = path
        self.records = tlog_records(path.read_bytes())
        self.start = start_unix_us
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True

    def message(self, index: int, t_us: int | None) -> Any:
        if not 0 <= index < len(self.records):
            raise ReplayError(
                f"{self.path}: truncated: the inputs need record {index}, it holds "
                f"{len(self.records)} whole records"
            )
        stamp, packet = self.records[index]
        if t_us is not None and stamp != self.start + t_us:
            raise ReplayError(f"{self.path}: record {index} is not stamped as inputs.csv says "
                              f"(not this run's tlog?)")  # fmt: skip
        msgs = [m for m in self.parser.parse_buffer(packet) or [] if m.get_type() != "BAD_DATA"]
        if len(msgs) != 1:
            raise ReplayError(f"{self.path}: record {index} does not decode")
        return msgs[0]


def _round_trip(msg: Any, packer: Any, parser: Any) -> Any:
    """A message as sent: packed and read back (float32 fields, truncation)."""
    return parser.parse_buffer(bytes(msg.pack(packer)))[0]


def open_inputs(run_dir: Path) -> tuple[Path, Inputs]:
    """The service folder of a run and its inputs (ReplayError, one line, if it has none)."""
    d = service_dir(Path(run_dir))
    for name in (MISSION_NAME, INPUTS_NAME, TLOG_NAME):
        if not (d / name).is_file():
            raise ReplayError(f"{d}: no {name}: not a service run that can be replayed")
    try:
        return d, read_inputs(d / INPUTS_NAME)
    except InputsError as e:
        raise ReplayError(str(e)) from None


def load(path: Path) -> Mission:
    """A mission, its errors as one line."""
    try:
        return load_mission(path)
    except MissionError as e:
        raise ReplayError(str(e)) from None


def _calls(inputs: Inputs) -> Iterator[tuple[int, Any, list[int]]]:
    """(index, row, tlog records sent by the call) of each session call."""
    rows = inputs.rows
    i = 0
    while i < len(rows):
        j = i + 1
        while j < len(rows) and rows[j].call == SENT:
            j += 1
        if rows[i].call != SENT:
            yield i, rows[i], [int(r.arg) for r in rows[i + 1 : j]]
        i = j


def replay(run_dir: Path, mission: Mission | None = None) -> Replay:
    """Feed the run's inputs to a fresh session of `mission` (default: the run's own) and
    compare its setpoints with the recorded ones."""
    d, inputs = open_inputs(run_dir)
    session = assemble.session(mission or load(d / MISSION_NAME), params=inputs.params)
    reader = _Reader(d / TLOG_NAME, inputs.start_unix_us)
    kinds = {session.encoder.neutral(1).get_type(), session.encoder.release(1).get_type()}
    packer, parser = mavlink.MAVLink(None), mavlink.MAVLink(None)
    out = Replay()
    for index, row, sent in _calls(inputs):
        now = row.t_us / 1e6
        events = _call(session, row, now, reader)
        replayed = [_fields(_round_trip(ev.msg, packer, parser)) for ev in events
                    if isinstance(ev, Send) and ev.msg.get_type() in kinds]  # fmt: skip
        recorded = []
        for r in sent:
            if r < 0:
                raise ReplayError(f"{d / TLOG_NAME}: truncated (the tlog was full): the run's "
                                  f"messages after {now:.3f} s were not logged")  # fmt: skip
            msg = reader.message(r, None)
            if msg.get_type() in kinds:
                recorded.append(_fields(msg))
        for ev in events:
            if isinstance(ev, Sample):
                out.rows[index] = ev.row
        if replayed or recorded:
            out.t_s.append(now)
            out.recorded.append(recorded)
            out.replayed.append(replayed)
    return out


def _call(session: Session, row: Any, now: float, reader: _Reader) -> list[Any]:
    if row.call == RECEIVE:
        return session.receive(reader.message(int(row.arg), row.t_us), now)
    if row.call == REJECTED:
        return session.rejected(row.arg)
    if row.call == TICK:
        return session.timer(now)
    if row.call == SHUTDOWN:
        return session.shutdown()
    raise ReplayError(f"inputs.csv: a second start row at {now:.3f} s")


def write_alternative(own: Replay, alt: Replay, out_dir: Path) -> tuple[Path, Path | None]:
    """The alternative's control samples beside the run's own, by call: CSV, and a figure
    (None without matplotlib)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    calls = sorted(set(own.rows) | set(alt.rows))
    csv_path = out_dir / "replay.csv"
    with csv_path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t_traj_s", *(f"recorded_{c}" for c in CHANNELS),
                    *(f"alternative_{c}" for c in CHANNELS)])  # fmt: skip
        for i in calls:
            a, b = own.rows.get(i), alt.rows.get(i)
            t = (a or b or {"t": float("nan")})["t"]
            w.writerow([f"{t:.6f}", *(_cell(a, c) for c in CHANNELS),
                        *(_cell(b, c) for c in CHANNELS)])  # fmt: skip
    return csv_path, figure(own, alt, out_dir / "replay.png")


def _cell(row: dict[str, float] | None, column: str) -> str:
    return "" if row is None else f"{row[column]:.9g}"


def figure(own: Replay, alt: Replay, path: Path) -> Path | None:
    """tau_x, tau_psi and the tracking error over trajectory time, recorded against the
    alternative (None without matplotlib)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    labels = {"tau_x": "tau_x (N)", "tau_psi": "tau_psi (N m)", "tracking_error": "error (m)"}
    fig, axes = plt.subplots(len(labels), 1, sharex=True, figsize=(8, 7))
    for ax, (col, label) in zip(axes, labels.items(), strict=True):
        for rows, name, style in ((own.rows, "recorded", "-"), (alt.rows, "alternative", "--")):
            ordered = [rows[i] for i in sorted(rows)]
            ax.plot([r["t"] for r in ordered], [r[col] for r in ordered], style, label=name)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="upper right")
    axes[-1].set_xlabel("trajectory time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
