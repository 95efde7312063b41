"""Shared fixtures of the core test suite: the repository root, the CLI in-process, cached runs."""

from __future__ import annotations

import contextlib
import io
import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from hypothesis import settings

# pymavlink's mavutil fixes its dialect when first imported, from $MAVLINK20 (unset: MAVLink 1,
# the "all" dialect): set it before any test module imports it, so that the order in which
# modules are collected never changes which messages `mavutil.mavlink` knows.
os.environ["MAVLINK20"] = "1"

from usv_companion import cli

REPO = Path(__file__).resolve().parents[1]

# Property tests draw the same examples every run: a margin a random draw finds one run in
# fifty would make the suite flaky, so it is found (and fixed) once, here, not in CI.
settings.register_profile("deterministic", derandomize=True)
settings.load_profile("deterministic")


@dataclass(frozen=True)
class CliResult:
    """Exit code and captured output of one `usv-companion` invocation."""

    code: int
    out: str
    err: str


def write_mission(tmp: Path, data: dict[str, Any], over: dict[str, Any]) -> Path:
    """`tmp/mission.yaml` of `data` with `over` merged in, one level deep (a mapping
    updates the section, anything else replaces it)."""
    import yaml

    data = dict(data)
    for key, value in over.items():
        data[key] = {**data[key], **value} if isinstance(data.get(key), dict) else value
    path = tmp / "mission.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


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


@pytest.fixture(scope="session")
def ardurover() -> Path:
    """ArduPilot's Rover firmware for the `firmware` tests: $USV_ARDUPILOT_FIRMWARE or
    `../shared/ardupilot/ardurover`. Absent, the test is skipped with the reason printed, and
    under CI (CI=true) it fails: CI always has the firmware beside the project."""
    from sitl.firmware.process import DEFAULT_FIRMWARE, find_firmware

    found = find_firmware()
    if found is None:
        where = os.environ.get("USV_ARDUPILOT_FIRMWARE") or str(DEFAULT_FIRMWARE)
        reason = f"no ArduPilot Rover firmware at {where} (set USV_ARDUPILOT_FIRMWARE)"
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(reason)
        print(f"\nskipped: {reason}")
        pytest.skip(reason)
    return found
