"""The run directory the service writes (`Service` with `out_dir`), each file capped in size:

- `mavlink.tlog`: every packet in both directions (pymavlink .tlog, read with mavlogdump),
  up to `logs.tlog_max_mb` (then one warning, and the rest of the run is not logged); each
  record is stamped with the service-clock instant of the session call it fed or came from,
  plus the UNIX time of the clock's start;
- `inputs.csv`: every call of the session (`receive` with its tlog record, `rejected`,
  `timer` as `tick`, whether it stepped or not, `shutdown`) with its instant, and the tlog
  record of each message sent, after a start row with the parameter values in force at the
  start (`record`), up to `logs.tlog_max_mb` likewise;
- `controller.csv`: one row of controller internals per engaged control period, written
  a batch at a time (`BatchedRows`) and the rest at `close`, up to `logs.csv_max_mb`
  likewise;
- `service.log`: the log lines (each session notice is one line), rotated at
  `logs.service_log_mb` into `logs.service_log_backups` copies;
- `status.json`: at the end, the session's `status()` and the packet counts;
- `mission.yaml`: at the start, the mission in force (`mission`, when given), which
  `load_mission` reads back to the same mission.
"""

from __future__ import annotations

import csv
import logging
import logging.handlers
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TextIO

import yaml

from usv_companion import schema
from usv_companion.mavlink.control_step import SAMPLE_COLUMNS
from usv_companion.mavlink.events import Sample
from usv_companion.mavlink.transport import TlogWriter
from usv_companion.service import record as session_record
from usv_companion.service.retention import MB
from usv_companion.settings.mission import Mission
from usv_companion.settings.service import LogsConfig

log = logging.getLogger("usv_companion.service")
#: The control samples controller.csv keeps before it makes their rows, writes them and
#: flushes its file: half a second at 50 Hz, about 7.5 kB, no more than the 8 kB its file's
#: own buffer held unwritten before, so that a crash loses no more than it did. Made
#: together, warm, after the step's setpoint has gone, a row costs about half what it did
#: made alone after the loop's wait (38 against 78 µs, measured in the service loop).
CONTROLLER_ROWS_PER_WRITE = 25


class CappedTlog(TlogWriter):
    """A .tlog that stops at `max_bytes` (whole records: 8-byte time + packet): from the
    first record that does not fit, nothing more is written; `on_full` is called then, once."""

    def __init__(self, path: Path, max_bytes: int, on_full: Callable[[], None]) -> None:
        self._left = max_bytes - (path.stat().st_size if path.exists() else 0)
        super().__init__(path)
        self._on_full: Callable[[], None] | None = on_full
        self.dropped = 0

    def write(self, packet: bytes, t_us: int | None = None) -> int:
        size = 8 + len(packet)
        if size > self._left:  # full: this record and every later one are dropped
            self._left = -1
            self.dropped += 1
            if self._on_full is not None:
                self._on_full()
                self._on_full = None
            return -1
        self._left -= size
        return super().write(packet, t_us)


class CappedText:
    """A text file (for `csv.writer`) that stops at `max_bytes` characters (whole writes: whole
    rows): from the first write that does not fit, nothing more is written; `on_full` is
    called then, once."""

    def __init__(self, f: TextIO, max_bytes: int, on_full: Callable[[], None]) -> None:
        self._f = f
        self._left = max_bytes
        self._on_full: Callable[[], None] | None = on_full

    def write(self, text: str) -> int:
        if len(text) > self._left:  # full: this write and every later one are dropped
            self._left = -1
            if self._on_full is not None:
                self._on_full()
                self._on_full = None
            return 0
        self._left -= len(text)
        return self._f.write(text)


def controller_row(sample: Sample) -> list[str]:
    """The controller.csv row of one control sample (`SAMPLE_COLUMNS`, 6 significant digits)."""
    row = sample.row
    return [f"{row[c]:.6g}" for c in SAMPLE_COLUMNS]


class BatchedRows:
    """A CSV log whose rows wait, `per_write` of them, then are made by `render` of what
    `writerow` was given, go to its writer together and its file is flushed; `flush`
    writes what waits."""

    def __init__(self, writer: Any, f: TextIO, per_write: int,
                 render: Callable[[Any], Sequence[Any]]) -> None:  # fmt: skip
        self._writer = writer
        self._f = f
        self._per_write = per_write
        self._render = render
        self._rows: list[Any] = []

    def writerow(self, row: Any) -> None:
        self._rows.append(row)
        if len(self._rows) >= self._per_write:
            self.flush()

    def flush(self) -> None:
        if self._rows:
            rows, self._rows = self._rows, []
            self._writer.writerows(map(self._render, rows))
            self._f.flush()


class RunLogs:
    """The open files of one run: `controller` (`BatchedRows` of control `Sample`s) and
    `inputs` (a csv writer), None while closed, the service log's handler and the tlog
    `open` returns."""

    def __init__(self) -> None:
        self.controller: BatchedRows | None = None
        self.inputs: Any = None
        self._files: list[TextIO] = []
        self._handler: logging.Handler | None = None

    def open(
        self, out_dir: Path, cfg: LogsConfig, mission: Mission | None, start: Sequence[Any]
    ) -> CappedTlog:
        """Create `out_dir` and its files (the inputs' first row `start`); the tlog."""
        out_dir.mkdir(parents=True, exist_ok=True)
        handler = logging.handlers.RotatingFileHandler(
            out_dir / "service.log",
            maxBytes=int(cfg.service_log_mb * MB),
            backupCount=cfg.service_log_backups,
        )
        handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
        log.addHandler(handler)
        log.setLevel(logging.INFO)
        self._handler = handler
        if mission is not None:
            (out_dir / "mission.yaml").write_text(
                "# the mission in force for this run (after command-line overrides)\n"
                + yaml.safe_dump(schema.dump(mission), sort_keys=False)
            )

        def full(name: str, limit_mb: float, key: str) -> Callable[[], None]:
            return lambda: log.warning(
                "%s reached %g MB (logs.%s): the rest of this run is not written to it",
                name, limit_mb, key,
            )  # fmt: skip

        controller = (out_dir / "controller.csv").open("w", newline="")
        inputs = (out_dir / session_record.INPUTS_NAME).open("w", newline="")
        self._files = [controller, inputs]
        controller_csv = csv.writer(CappedText(
            controller, int(cfg.csv_max_mb * MB),
            full("controller.csv", cfg.csv_max_mb, "csv_max_mb"),
        ))  # fmt: skip
        controller_csv.writerow(SAMPLE_COLUMNS)
        controller.flush()  # the columns are there at once, the rows a batch at a time
        self.controller = BatchedRows(controller_csv, controller, CONTROLLER_ROWS_PER_WRITE,
                                      controller_row)  # fmt: skip
        self.inputs = csv.writer(CappedText(
            inputs, int(cfg.tlog_max_mb * MB),
            full(session_record.INPUTS_NAME, cfg.tlog_max_mb, "tlog_max_mb"),
        ))  # fmt: skip
        self.inputs.writerow(start)
        return CappedTlog(out_dir / "mavlink.tlog", int(cfg.tlog_max_mb * MB),
                          full("mavlink.tlog", cfg.tlog_max_mb, "tlog_max_mb"))  # fmt: skip

    def close(self) -> None:
        """Write the rows waiting, close the files and remove the log handler (the tlog is the
        transport's)."""
        try:
            if self.controller is not None:
                self.controller.flush()
        finally:  # a write that fails (a full disk) still closes the files
            for f in self._files:
                f.close()
            self._files = []
            self.controller = self.inputs = None
            if self._handler is not None:
                log.removeHandler(self._handler)
                self._handler.close()
                self._handler = None
