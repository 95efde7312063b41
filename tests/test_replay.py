"""`usv-companion replay`: a service run over UDP (the SITL as a child process, the service
and the demo's pilot in-process) fed again to a fresh session; its own mission reproduces
every setpoint, other gains do not, and runs that cannot be replayed are one line."""

from __future__ import annotations

import asyncio
import csv
import json
import shutil
from pathlib import Path

import pytest
import yaml
from test_service_e2e import SPEEDUP, mission_file

from usv_companion import cli
from usv_companion.demo import fly_mission
from usv_companion.results import replay
from usv_companion.results.folder import TLOG_NAME
from usv_companion.service.record import INPUTS_NAME, RECEIVE, TICK, read_inputs
from usv_companion.settings.mission import load_mission

pytestmark = pytest.mark.e2e


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A demo-style run (the service's folder) of 8 s of trajectory, at the e2e speedup."""
    tmp = tmp_path_factory.mktemp("replay")
    path = mission_file(tmp, sim={"rate_hz": 20.0, "duration_s": 8.0})
    asyncio.run(fly_mission(path, load_mission(path), tmp / "run", SPEEDUP))
    return tmp / "run" / "service"


def run_cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = cli.main(["replay", *argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_the_run_records_every_session_call_and_the_tlog_is_stamped_with_them(
    run_dir: Path,
) -> None:
    inputs = read_inputs(run_dir / INPUTS_NAME)
    calls = [r.call for r in inputs.rows]
    assert calls.count(RECEIVE) > 100 and calls.count(TICK) > 100
    records = replay.tlog_records((run_dir / TLOG_NAME).read_bytes())
    for row in inputs.rows:
        if row.call == RECEIVE:  # the tlog's stamp is the instant of the call it fed
            assert records[int(row.arg)][0] == inputs.start_unix_us + row.t_us
    times = [r.t_us for r in inputs.rows]
    assert times == sorted(times)


def test_replay_with_the_run_mission_reproduces_every_setpoint(
    run_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, _ = run_cli(capsys, str(run_dir.parent), "--json")  # a demo's top folder
    result = json.loads(out)
    assert code == 0
    assert result["steps"] > 20  # the controller stepped, engaged, through the run
    assert result["samples"] >= result["steps"]
    assert (result["diverged"], result["first_divergence_s"]) == (0, None)


def test_replay_with_other_gains_diverges_and_writes_csv_and_figure(
    run_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = yaml.safe_load((run_dir / "mission.yaml").read_text())
    data["gains"] = {**data.get("gains", {}), "kx": 1.0, "ky": 1.0}
    other = tmp_path / "other.yaml"
    other.write_text(yaml.safe_dump(data))
    out = tmp_path / "alt"
    code, stdout, _ = run_cli(capsys, str(run_dir), "--mission", str(other), "--out", str(out),
                              "--json")  # fmt: skip
    result = json.loads(stdout)
    assert code == 0
    assert result["diverged"] > 0 and result["recorded_diverged"] == 0
    first = result["first_divergence_s"]
    assert first is not None
    with (out / "replay.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == result["steps"]
    differ = [r for r in rows if r["recorded_tau_x"] != r["alternative_tau_x"]]
    assert differ  # the alternative's own setpoints, beside the run's
    assert (out / "replay.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_truncated_tlog_is_one_line(
    run_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cut = shutil.copytree(run_dir, tmp_path / "cut")
    tlog = cut / TLOG_NAME
    data = tlog.read_bytes()
    tlog.write_bytes(data[: len(data) // 2 + 3])  # half, and inside a record
    code, out, err = run_cli(capsys, str(cut))
    assert code == 2 and out == ""
    assert err.startswith("error: ") and "truncated" in err and err.count("\n") == 1


def test_a_folder_that_is_not_a_run_is_one_line(
    run_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, err = run_cli(capsys, str(tmp_path))
    assert (code, out) == (2, "")
    assert err.startswith("error: ") and "not a service" in err and err.count("\n") == 1
    old = shutil.copytree(run_dir, tmp_path / "old")
    (old / INPUTS_NAME).unlink()  # a run recorded before the inputs were
    code, _, err = run_cli(capsys, str(old))
    assert code == 2 and "no inputs.csv" in err and err.count("\n") == 1
