"""controller.csv as the service writes it: a batch of control samples at a time, each file
write flushed, nothing left unwritten at close."""

from __future__ import annotations

import csv
import logging
from pathlib import Path

import pytest

from usv_companion.mavlink.control_step import SAMPLE_COLUMNS
from usv_companion.mavlink.events import Sample
from usv_companion.service.run_logs import CONTROLLER_ROWS_PER_WRITE, RunLogs
from usv_companion.settings.service import LogsConfig


def sample(i: int) -> Sample:
    return Sample({c: i + k / 7.0 for k, c in enumerate(SAMPLE_COLUMNS)})


def rows_on_disk(path: Path) -> list[list[str]]:
    with path.open(newline="") as f:
        return list(csv.reader(f))


def test_controller_rows_go_out_a_batch_at_a_time_and_all_at_close(tmp_path: Path) -> None:
    logs = RunLogs()
    tlog = logs.open(tmp_path, LogsConfig(), None, ["start", "0", "{}"])
    path = tmp_path / "controller.csv"
    n = CONTROLLER_ROWS_PER_WRITE
    assert logs.controller is not None
    for i in range(n - 1):
        logs.controller.writerow(sample(i))
    assert rows_on_disk(path) == [list(SAMPLE_COLUMNS)]  # the header only: the rows wait
    logs.controller.writerow(sample(n - 1))
    assert len(rows_on_disk(path)) == 1 + n  # the batch written and flushed, unclosed
    for i in range(n, n + 3):
        logs.controller.writerow(sample(i))
    logs.close()
    tlog.close()
    got = rows_on_disk(path)
    assert got[0] == list(SAMPLE_COLUMNS) and len(got) == 1 + n + 3
    for i, row in enumerate(got[1:]):
        expected = [i + k / 7.0 for k in range(len(SAMPLE_COLUMNS))]
        assert [float(x) for x in row] == [float(f"{v:.6g}") for v in expected]


def test_a_write_failing_at_close_still_closes_the_files_and_is_raised(tmp_path: Path) -> None:
    logs = RunLogs()
    tlog = logs.open(tmp_path, LogsConfig(), None, ["start", "0", "{}"])
    files = list(logs._files)
    handler = logs._handler
    assert logs.controller is not None

    class FullDisk:
        def writerows(self, rows: object) -> None:
            raise OSError(28, "No space left on device")

    logs.controller._writer = FullDisk()
    logs.controller.writerow(sample(0))
    with pytest.raises(OSError, match="No space"):
        logs.close()
    tlog.close()
    assert all(f.closed for f in files) and logs.controller is None
    assert handler not in logging.getLogger("usv_companion.service").handlers
