"""The demo's status (`usv_companion.demo.StatusLine`): one line rewritten in place on a
terminal, a line of its own per status elsewhere (a log file, a pipe)."""

from __future__ import annotations

import io
from types import SimpleNamespace

from usv_companion.demo import StatusLine

ROW = {"t": 12.5, "nearest_distance": 7.25, "tracking_error": 1.5, "filter_active": 1.0}


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def session(row: dict[str, float] | None) -> SimpleNamespace:
    return SimpleNamespace(last_sample=row, phase="engaged")


def test_on_a_terminal_the_status_is_one_line_rewritten_in_place() -> None:
    out = Terminal()
    status = StatusLine(out, period_s=0.0)
    status(session(ROW), 0.0)
    status(session({**ROW, "t": 13.0}), 0.02)
    status.end()
    text = out.getvalue()
    assert text.count("\r") == 2 and text.count("\n") == 1 and text.endswith("\n")
    assert "t   13.0 s   distance   7.25 m" in text and "filter ON" in text


def test_in_a_log_each_status_is_a_line_and_they_come_seldom() -> None:
    out = io.StringIO()  # not a terminal
    status = StatusLine(out)  # a line every log_period_s (5 s): the second call is too soon
    status(session(None), 0.0)  # no sample yet: nothing
    status(session(ROW), 0.0)
    status(session({**ROW, "t": 13.0}), 0.02)
    status.end()
    lines = out.getvalue().splitlines(keepends=True)
    assert "\r" not in out.getvalue()
    assert len(lines) == 1 and lines[0].endswith("[engaged]\n") and "t   12.5 s" in lines[0]
