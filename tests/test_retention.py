"""Bounded logs: the retention rule on run folders (pure, then on temporary folders with a fake
disk budget), the run folder `run --runs` makes, and the size caps of the service's files."""

from __future__ import annotations

import argparse
import logging
import os
import time
from pathlib import Path

import pytest
import yaml
from test_service_e2e import mission_file

from usv_companion import assemble
from usv_companion.commands.run import new_run_dir, run_dir
from usv_companion.mavlink.control_step import SAMPLE_COLUMNS
from usv_companion.mavlink.events import Sample
from usv_companion.service import retention
from usv_companion.service.companion import Service
from usv_companion.service.retention import MB, RunFolder, parse_run_folder, plan, run_folder_name
from usv_companion.service.run_logs import CappedText
from usv_companion.settings.mission import load_mission
from usv_companion.settings.service import LogsConfig


def runs(*specs: tuple[str, int]) -> list[RunFolder]:
    """Run folders from (stamp HHMMSS on 2026-01-02, size in MB)."""
    out = []
    for stamp, size in specs:
        r = parse_run_folder(f"m-service-20260102-{stamp}", size * MB)
        assert r is not None
        out.append(r)
    return out


def names(p: retention.Plan) -> list[str]:
    return [r.name[-6:] for r in p.delete]


# ------------------------------------------------------------------ names


def test_run_folder_names_round_trip_and_order() -> None:
    when = time.struct_time((2026, 1, 2, 3, 4, 5, 0, 2, -1))
    assert run_folder_name("case-b", when) == "case-b-service-20260102-030405"
    assert run_folder_name("case-b", when, 2) == "case-b-service-20260102-030405-2"
    a = parse_run_folder("case-b-service-20260102-030405")
    b = parse_run_folder("case-b-service-20260102-030405-2")
    c = parse_run_folder("other-name-service-20260102-030406")
    assert a is not None and b is not None and c is not None
    assert sorted([c, b, a], key=lambda r: r.age_key) == [a, b, c]
    for not_a_run in (
        "case-b-sim-20260102-030405",
        "case-b-service-2026-01-02",
        "service-20260102-030405",
        "case-b-service-20260102-030405-x",
    ):
        assert parse_run_folder(not_a_run) is None  # fmt: skip


# ------------------------------------------------------------------ the rule


def test_nothing_is_deleted_within_both_limits() -> None:
    p = plan(runs(("000001", 1), ("000002", 1)), "new", 3, 100 * MB, 10 * MB)
    assert p.delete == () and p.short_bytes == 0 and p.free_after_bytes == 100 * MB


def test_the_oldest_go_first_to_keep_n_runs_the_new_one_counted() -> None:
    old = runs(("000003", 1), ("000001", 1), ("000004", 1), ("000002", 1))
    assert names(plan(old, "new", 3, 100 * MB, 0)) == ["000001", "000002"]
    assert names(plan(old, "new", 1, 100 * MB, 0)) == ["000001", "000002", "000003", "000004"]
    assert names(plan(old, "new", 5, 100 * MB, 0)) == []


def test_the_oldest_go_first_until_enough_space_is_free() -> None:
    old = runs(("000001", 30), ("000002", 20), ("000003", 50), ("000004", 10))
    p = plan(old, "new", 50, 15 * MB, 60 * MB)  # 45 MB short: the two oldest (50 MB) do it
    assert names(p) == ["000001", "000002"]
    assert p.free_after_bytes == 65 * MB and p.short_bytes == 0


def test_the_current_run_is_never_deleted_even_when_space_stays_short() -> None:
    old = runs(("000001", 5), ("000002", 5), ("000003", 5))
    current = old[0].name  # the current run, even were it the oldest
    p = plan(old, current, 1, 0, 100 * MB)
    assert current not in [r.name for r in p.delete]
    assert names(p) == ["000002", "000003"]
    assert p.short_bytes == 90 * MB  # reported: nothing else to delete


def test_keep_runs_below_one_is_refused() -> None:
    with pytest.raises(ValueError):
        plan([], "new", 0, 0, 0)


# ------------------------------------------------------------ on the filesystem


def _fill(folder: Path, mb: float) -> None:
    folder.mkdir(parents=True)
    with (folder / "mavlink.tlog").open("wb") as f:
        f.write(os.urandom(int(mb * MB)))  # real blocks, not a sparse file


def test_apply_keeps_a_small_disk_budget(tmp_path: Path) -> None:
    """A 10 MB card, 2 MB to stay free: the oldest run folders go, nothing else."""
    root = tmp_path / "runs"
    for i, mb in enumerate((2.0, 2.0, 1.5, 1.5, 1.0)):
        _fill(root / f"m-service-20260102-00000{i}", mb)
    current = root / "m-service-20260102-000009"
    current.mkdir()
    (root / "notes.txt").write_text("not a run")
    _fill(root / "m-sim-20260101-000000", 1.0)  # a sim output: not a service run
    outside = tmp_path / "elsewhere"
    _fill(outside, 0.5)
    (root / "m-service-20250101-000000").symlink_to(outside)  # a link is never followed

    budget = 10 * MB

    def free(path: Path) -> int:  # the card: budget minus what the files under tmp_path use
        return budget - retention.folder_size(tmp_path)

    assert free(root) < 2 * MB  # 9.5 MB used: 0.5 MB free
    deleted: list[str] = []

    def remove(path: Path) -> None:
        deleted.append(path.name)
        retention.shutil.rmtree(path)

    p = retention.apply(root, current.name, 50, 2 * MB, free=free, remove=remove)
    assert deleted == ["m-service-20260102-000000"] == [r.name for r in p.delete]
    assert free(root) >= 2 * MB
    assert current.is_dir() and (root / "notes.txt").is_file()
    assert (root / "m-sim-20260101-000000").is_dir() and (outside / "mavlink.tlog").is_file()

    # and the count: keep 3 (the current one included) -> the two oldest of the rest go
    p = retention.apply(root, current.name, 3, 0, free=free)
    assert [r.name[-6:] for r in p.delete] == ["000001", "000002"]
    left = sorted(e.name for e in root.iterdir() if parse_run_folder(e.name) is not None)
    assert left == ["m-service-20250101-000000", "m-service-20260102-000003",
                    "m-service-20260102-000004", current.name]  # fmt: skip


def test_apply_on_a_missing_root_does_nothing(tmp_path: Path) -> None:
    assert retention.apply(tmp_path / "none", "x", 1, 10**15).delete == ()


def test_run_makes_a_new_folder_under_its_runs_root_and_keeps_n(tmp_path: Path) -> None:
    path = mission_file(tmp_path)
    data = yaml.safe_load(path.read_text())
    data["logs"] = {"keep_runs": 3, "min_free_mb": 0}
    path.write_text(yaml.safe_dump(data))
    mission = load_mission(path)
    root = tmp_path / "runs"
    for i in range(4):
        (root / f"e2e-service-20200101-00000{i}").mkdir(parents=True)
    args = argparse.Namespace(out=None, runs=str(root))
    out = run_dir(args, mission)
    assert out.is_dir() and out.parent == root and parse_run_folder(out.name) is not None
    left = sorted(e.name for e in root.iterdir())
    assert left == ["e2e-service-20200101-000002", "e2e-service-20200101-000003", out.name]
    # the same second again: a -2 folder, not the same one
    when = time.struct_time((2021, 1, 2, 3, 4, 5, 0, 2, -1))
    a, b = new_run_dir(root, "e2e", when), new_run_dir(root, "e2e", when)
    assert (a.name, b.name) == ("e2e-service-20210102-030405", "e2e-service-20210102-030405-2")
    # --out is taken as it is, with no retention around it
    assert run_dir(argparse.Namespace(out=str(tmp_path / "x"), runs=None), mission) == (
        tmp_path / "x"
    )


# ------------------------------------------------------------- file size caps


def test_the_service_caps_its_tlog_csv_and_log(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    session = assemble.session(load_mission(mission_file(tmp_path)))
    logs = LogsConfig(service_log_mb=0.002, service_log_backups=2, tlog_max_mb=0.001,
                      csv_max_mb=0.001)  # fmt: skip
    out = tmp_path / "svc"
    svc = Service(session, "udpin:127.0.0.1:9", out, logs=logs)
    with caplog.at_level(logging.WARNING, logger="usv_companion.service"):
        tlog = svc._open_logs()
        assert tlog is not None
        for _ in range(200):
            tlog.write(b"\xfd" + bytes(40))  # 49 bytes a record
        assert svc._files.controller is not None
        for _ in range(200):
            svc._files.controller.writerow(Sample({c: 1.0 for c in SAMPLE_COLUMNS}))
        for i in range(400):
            logging.getLogger("usv_companion.service").info("line %d of the service log", i)
        tlog.close()
        svc._close_logs()
    assert (out / "mavlink.tlog").stat().st_size <= 1000
    assert (out / "mavlink.tlog").stat().st_size > 1000 - 49
    assert (out / "controller.csv").stat().st_size <= 1000
    warnings = [r.getMessage() for r in caplog.records if "reached" in r.getMessage()]
    assert len(warnings) == 2  # once per file
    assert any("mavlink.tlog" in w and "logs.tlog_max_mb" in w for w in warnings)
    logs_left = sorted(p.name for p in out.iterdir() if p.name.startswith("service.log"))
    assert logs_left == ["service.log", "service.log.1", "service.log.2"]
    assert all((out / n).stat().st_size <= 2000 for n in logs_left)


def test_capped_text_keeps_whole_writes() -> None:
    got: list[str] = []
    full: list[int] = []

    class Sink:
        def write(self, s: str) -> int:
            got.append(s)
            return len(s)

    capped = CappedText(Sink(), 10, lambda: full.append(1))  # type: ignore[arg-type]
    for s in ("abcd", "efgh", "ijkl", "m"):
        capped.write(s)
    assert got == ["abcd", "efgh"] and full == [1]
