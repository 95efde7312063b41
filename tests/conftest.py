"""Shared fixtures of the core test suite: the CLI in-process, mission files, cached runs."""

from __future__ import annotations

import contextlib
import io
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from usv_companion import cli

REPO = Path(__file__).resolve().parents[1]

#: A small valid mission; tests break one key at a time.
VALID_MISSION = """\
name: tiny
origin: {lat_deg: 50.0, lon_deg: -4.0}
trajectory:
  type: line
  start_m: [-10.0, -10.0]
  velocity_mps: [1.0, 1.0]
targets:
  - name: buoy
    r_min_m: 5.0
    position_m: [0.5, -0.5]
sim:
  duration_s: 5.0
  rate_hz: 20.0
"""


@dataclass(frozen=True)
class CliResult:
    """Exit code and captured output of one `usv-companion` invocation."""

    code: int
    out: str
    err: str


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The repository's root folder (config/, README.md)."""
    return REPO


@pytest.fixture
def run_cli(capsys: pytest.CaptureFixture[str]) -> Callable[..., CliResult]:
    """Run `usv-companion ARGS` in-process and capture its output."""

    def run(*argv: str) -> CliResult:
        capsys.readouterr()
        code = cli.main(list(argv))
        captured = capsys.readouterr()
        return CliResult(code, captured.out, captured.err)

    return run


@pytest.fixture
def valid_mission() -> str:
    """The text of a small valid mission file."""
    return VALID_MISSION


@pytest.fixture
def mission_file(tmp_path: Path) -> Callable[[str], Path]:
    """Write a mission text into tmp_path and return its path."""
    counter = iter(range(10**6))

    def write(text: str) -> Path:
        path = tmp_path / f"mission{next(counter)}.yaml"
        path.write_text(text, encoding="utf-8")
        return path

    return write


@dataclass(frozen=True)
class SimRun:
    """One `usv-companion sim --json` run: the printed summary and the output folder."""

    summary: dict[str, Any]
    out_dir: Path
    code: int


@pytest.fixture(scope="session")
def sim_run(tmp_path_factory: pytest.TempPathFactory) -> Callable[..., SimRun]:
    """`sim_run(case, rate, plots=False)`: config/case_<case>.yaml under the paper's law
    (`--safety paper`), run once per session."""
    cache: dict[tuple[str, float, bool], SimRun] = {}

    def run(case: str, rate: float, plots: bool = False) -> SimRun:
        key = (case, rate, plots)
        if key not in cache:
            out = tmp_path_factory.mktemp(f"case_{case}_{rate:g}")
            argv = ["sim", str(REPO / "config" / f"case_{case}.yaml"), "--rate", f"{rate:g}"]
            argv += ["--safety", "paper", "--json", "--out", str(out)]
            if not plots:
                argv.append("--no-plots")
            buf = io.StringIO()
            with contextlib.redirect_stdout(buf):
                code = cli.main(argv)
            lines = buf.getvalue().splitlines()
            assert len(lines) == 1, "--json prints exactly one line"
            cache[key] = SimRun(json.loads(lines[0]), out, code)
        return cache[key]

    return run
