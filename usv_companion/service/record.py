"""A service run's session inputs, as the service writes them (`inputs.csv` in the run folder)
and `replay` reads them back.

One row per call of the session, in the order of the calls, as `call,t_us,arg`:

- `start,<UNIX µs of the service clock's 0>,<JSON of the parameter values in force that
  differ from the mission's>`: the first row;
- `receive,<t_us>,<record>`: the message of tlog record `record` (0-based, in file order)
  was fed to `Session.receive` at t_us;
- `rejected,<t_us>,<reason>`: `Session.rejected(reason)`;
- `tick,<t_us>,`: `Session.timer` at t_us (one that stepped nothing counts too);
- `shutdown,<t_us>,`: `Session.shutdown()`;
- `sent,<t_us>,<record>`: a message the call before sent, logged as tlog record `record`
  (-1: the tlog was full).

t_us is the service's clock (whole µs since its start); a tlog record's stamp is the start
row's UNIX µs plus the t_us of the call it fed or came from.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

INPUTS_NAME = "inputs.csv"
#: The calls of a row.
START, RECEIVE, REJECTED, TICK, SHUTDOWN, SENT = (
    "start", "receive", "rejected", "tick", "shutdown", "sent",
)  # fmt: skip
CALLS = frozenset((START, RECEIVE, REJECTED, TICK, SHUTDOWN, SENT))


class InputsError(ValueError):
    """An inputs file that cannot be read back; the message is one line."""


@dataclass(frozen=True)
class Row:
    """One row: the call, its time (µs on the service clock) and its argument."""

    call: str
    t_us: int
    arg: str


@dataclass(frozen=True)
class Inputs:
    """An inputs file read back: the start's UNIX µs, the parameters then, the rows after."""

    start_unix_us: int
    params: dict[str, float]
    rows: list[Row]


def start_row(start_unix_us: int, params: dict[str, float]) -> list[str]:
    """The first row."""
    return [START, str(start_unix_us), json.dumps(params, sort_keys=True)]


def read_inputs(path: Path) -> Inputs:
    """The rows of an inputs file; a cut last row (no end of line) is left out."""
    text = path.read_text()
    lines = text.split("\n")
    if lines and lines[-1]:
        lines = lines[:-1]  # cut mid-row
    rows = []
    for n, fields in enumerate(csv.reader(x for x in lines if x), start=1):
        if len(fields) != 3 or fields[0] not in CALLS:
            raise InputsError(f"{path}: line {n} is not an input row")
        try:
            rows.append(Row(fields[0], int(fields[1]), fields[2]))
        except ValueError:
            raise InputsError(f"{path}: line {n} has no time in µs") from None
    if not rows or rows[0].call != START:
        raise InputsError(f"{path}: no start row")
    try:
        params = {str(k): float(v) for k, v in json.loads(rows[0].arg).items()}
    except (ValueError, AttributeError):
        raise InputsError(f"{path}: the start row's parameters are not JSON") from None
    return Inputs(rows[0].t_us, params, rows[1:])
