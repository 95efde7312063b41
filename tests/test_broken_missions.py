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


@pytest.mark.parametrize(
    ("content", "expected"),
    [
        (bytes(range(256)) * 4, "line 2: not UTF-8 text (byte 0x80)"),  # a binary file
        ("name: Bojø\norigin: {lat_deg: 50, lon_deg: -4}\n".encode("latin-1"),
         "line 1: not UTF-8 text (byte 0xf8)"),  # written in another encoding
        (b"\x00\x01\x02", "not valid YAML"),  # UTF-8, but control characters
    ],
    ids=["binary", "latin-1", "control-characters"],
)  # fmt: skip
@pytest.mark.parametrize("command", ["check", "sim", "sitl"])
def test_a_file_that_is_not_utf8_text_gives_the_one_line_error(
    run_cli: Callable[..., CliResult], tmp_path: Path, content: bytes, expected: str,
    command: str,
) -> None:  # fmt: skip
    path = tmp_path / "mission.yaml"
    path.write_bytes(content)
    r = run_cli(command, str(path))
    assert r.code == 2 and r.out == ""
    assert r.err.count("\n") == 1 and "Traceback" not in r.err, r.err
    assert r.err.startswith(f"error: {path}: {expected}"), r.err
