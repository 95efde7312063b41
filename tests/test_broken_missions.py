"""The broken-mission suite: every file in tests/missions/broken/ fails `check` with exit
status 2 and one line `error: FILE: KEY.PATH: REASON`, the one its first line expects."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:
    from conftest import CliResult

BROKEN = sorted((Path(__file__).parent / "missions" / "broken").glob("*.yaml"))


def test_the_suite_is_large_enough() -> None:
    assert len(BROKEN) >= 30


@pytest.mark.parametrize("path", BROKEN, ids=[p.stem for p in BROKEN])
def test_broken_mission_gives_its_one_line_error(
    run_cli: Callable[..., CliResult], path: Path
) -> None:
    first = path.read_text().splitlines()[0]
    assert first.startswith("# expect: "), f"{path.name}: no '# expect:' line"
    expected = first.removeprefix("# expect: ")
    r = run_cli("check", str(path))
    assert r.code == 2 and r.out == ""
    assert r.err.count("\n") == 1 and "Traceback" not in r.err, r.err
    assert r.err.startswith(f"error: {path}: {expected}"), r.err
