"""Mission files: the paper's cases load as the paper says, broken files give one-line
errors naming the file, the key path and the reason (exit 2, no traceback), and the README's
config reference is the loader's."""

from __future__ import annotations

import math
import re
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
import yaml

from usv_companion import assemble, schema
from usv_companion.commands.check import END, START, reference_table
from usv_companion.control.gains import Gains
from usv_companion.schema import reference
from usv_companion.settings.mission import Mission, MissionError, load_mission, parse_mission

if TYPE_CHECKING:
    from conftest import CliResult

#: A small valid mission, one top-level block per key; each case below replaces blocks.
BLOCKS = {
    "name": "name: tiny",
    "origin": "origin: {lat_deg: 50.0, lon_deg: -4.0}",
    "trajectory": """\
trajectory:
  type: line
  start_m: [-10.0, -10.0]
  velocity_mps: [1.0, 1.0]""",
    "targets": """\
targets:
  - name: buoy
    r_min_m: 5.0
    position_m: [0.5, -0.5]""",
    "sim": "sim: {duration_s: 5.0, rate_hz: 20.0}",
}


def mission_text(**blocks: str | None) -> str:
    """The valid mission with some blocks replaced (None drops the block)."""
    merged = {**BLOCKS, **blocks}
    return "\n".join(text for text in merged.values() if text is not None) + "\n"


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "broken.yaml"
    path.write_text(text, encoding="utf-8")
    return path


BROKEN = [
    pytest.param(
        {"sim": "sim: {duration_s: 5.0, warp: 3}"},
        "sim.warp",
        "unknown key (known keys: duration_s, physics_hz, rate_hz,",
        id="unknown-key",
    ),
    pytest.param({"colour": "colour: red"}, "colour", "unknown key", id="unknown-top-level-key"),
    pytest.param(
        {"sim": "sim: {rate_hz: fast}"},
        "sim.rate_hz",
        "expected a number, got the text 'fast'",
        id="wrong-type",
    ),
    pytest.param(
        {"targets": "targets:\n  - {name: b, r_min_m: 5.0, position_m: [1.0, x]}"},
        "targets[0].position_m[1]",
        "expected a number, got the text 'x'",
        id="wrong-type-in-list",
    ),
    pytest.param(
        {"targets": "targets: {name: b}"},
        "targets",
        "expected a list, got a mapping",
        id="mapping-for-list",
    ),
    pytest.param(
        {"gains": "gains: {filter_start: 3}"},
        "gains.filter_start",
        "must be one of 'zero', 'command', got the number 3",
        id="bad-choice",
    ),
    pytest.param(
        {"vehicle": "vehicle: {m11: true}"},
        "vehicle.m11",
        "expected a number, got a boolean",
        id="boolean-for-number",
    ),
    pytest.param(
        {"gains": "gains: {t_d: 1.5}"}, "gains.t_d", "must be less than 1 s, got 1.5", id="range"
    ),
    pytest.param(
        {"targets": "targets:\n  - {name: b, r_min_m: -1.0, position_m: [1.0, 2.0]}"},
        "targets[0].r_min_m",
        "must be greater than 0 m, got -1",
        id="range-in-list",
    ),
    pytest.param({"name": None}, "name", "required key is missing", id="missing-key"),
    pytest.param(
        {"targets": "targets:\n  - {name: b, position_m: [1.0, 2.0]}"},
        "targets[0].r_min_m",
        "required key is missing",
        id="missing-nested-key",
    ),
    pytest.param(
        {"sim": "sim: {rate_hz: 500.0, physics_hz: 200.0}"},
        "sim.rate_hz",
        "controller rate 500 Hz is above physics_hz",
        id="rate-above-physics",
    ),
    pytest.param(
        {"sim": "sim: {rate_hz: 30.0}"},
        "sim.rate_hz",
        "physics_hz 1000 is not a whole multiple of the controller rate 30 Hz",
        id="physics-not-a-multiple",
    ),
    pytest.param(
        {
            "trajectory": "trajectory:\n  type: waypoints\n  turn_radius_m: 6.0\n"
            "  waypoints_m: [[0, 0], [20, 0], [20, 8], [0, 8]]"
        },
        "trajectory.waypoints_m",
        "leg 2 is 8.00 m, too short for turn radius 6.0 m",
        id="waypoints-too-close",
    ),
    pytest.param(
        {
            "targets": "targets:\n  - {name: buoy, r_min_m: 5.0, position_m: [0, 0]}\n"
            "  - {name: buoy, r_min_m: 3.0, position_m: [9, 9]}"
        },
        "targets[1].name",
        "name 'buoy' is used twice",
        id="duplicate-target-names",
    ),
    pytest.param(
        {
            "trajectory": "trajectory:\n  type: line\n  start_m: [0, 0]\n"
            "  velocity_mps: [1, 0]\n  turn_radius_m: 7.0"
        },
        "trajectory.turn_radius_m",
        "not used by trajectory type 'line'",
        id="key-not-used-by-type",
    ),
    pytest.param(
        {"trajectory": "trajectory:\n  type: line\n  start_m: [0, 0]"},
        "trajectory.velocity_mps",
        "a line trajectory needs this key",
        id="line-without-velocity",
    ),
    pytest.param(
        {
            "trajectory": "trajectory:\n  type: segments\n  start_m: [0, 0]\n"
            "  segments: [{kind: line, length_m: 10}, {kind: arc, radius_m: 5}]"
        },
        "trajectory.segments[1]",
        "an arc needs radius_m and turn_deg",
        id="arc-without-turn",
    ),
]


def assert_one_line_error(r: CliResult, path: Path, key: str, reason: str) -> None:
    assert r.code == 2
    assert r.out == ""
    assert r.err.count("\n") == 1, r.err
    assert "Traceback" not in r.err
    assert r.err.startswith(f"error: {path}: {key}: "), r.err
    assert reason in r.err


@pytest.mark.parametrize(("blocks", "key", "reason"), BROKEN)
def test_broken_mission_is_a_one_line_error(
    run_cli: Callable[..., CliResult],
    tmp_path: Path,
    blocks: dict[str, str | None],
    key: str,
    reason: str,
) -> None:
    path = write(tmp_path, mission_text(**blocks))
    assert_one_line_error(run_cli("check", str(path)), path, key, reason)


def test_the_base_mission_is_valid(run_cli: Callable[..., CliResult], tmp_path: Path) -> None:
    path = write(tmp_path, mission_text())
    r = run_cli("check", str(path))
    assert r.code == 0
    assert r.out == f"{path}: ok (tiny, 1 target(s), trajectory line)\n"


@pytest.mark.parametrize(
    ("text", "reason"),
    [
        ("name: [unclosed\n", r"line \d+: not valid YAML \("),
        ("", "the file is empty"),
        ("# only a comment\n", "the file is empty"),
        ("- a\n- b\n", "expected a mapping of keys, got a list"),
    ],
    ids=["bad-yaml", "empty", "comment-only", "not-a-mapping"],
)
def test_unreadable_mission_is_a_one_line_error(
    run_cli: Callable[..., CliResult], tmp_path: Path, text: str, reason: str
) -> None:
    path = write(tmp_path, text)
    r = run_cli("check", str(path))
    assert r.code == 2
    assert r.err.count("\n") == 1 and "Traceback" not in r.err
    assert re.match(rf"error: {re.escape(str(path))}: {reason}", r.err), r.err


def test_missing_file(run_cli: Callable[..., CliResult], tmp_path: Path) -> None:
    path = tmp_path / "nowhere.yaml"
    r = run_cli("check", str(path))
    assert r.code == 2
    assert r.err == f"error: {path}: cannot read the file (No such file or directory)\n"


def test_sim_rejects_a_broken_mission_the_same_way(
    run_cli: Callable[..., CliResult], tmp_path: Path
) -> None:
    path = write(tmp_path, mission_text(sim="sim: {rate_hz: fast}"))
    r = run_cli("sim", str(path), "--json", "--out", str(tmp_path / "out"))
    assert_one_line_error(r, path, "sim.rate_hz", "expected a number")
    assert not (tmp_path / "out").exists()


def test_check_keeps_going_and_fails_if_any_file_fails(
    run_cli: Callable[..., CliResult], repo_root: Path, tmp_path: Path
) -> None:
    bad = write(tmp_path, mission_text(name=None))
    r = run_cli("check", str(repo_root / "config" / "case_a.yaml"), str(bad))
    assert r.code == 2
    assert "case_a.yaml: ok (case-a" in r.out
    assert r.err == f"error: {bad}: name: required key is missing\n"


def test_broken_mission_from_the_console_script_has_no_traceback(tmp_path: Path) -> None:
    path = write(tmp_path, mission_text(gains="gains: {t_d: 1.5}"))
    proc = subprocess.run(
        [sys.executable, "-m", "usv_companion", "check", str(path)],
        capture_output=True,
        text=True,
        check=False,
        timeout=60,
    )
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert proc.stderr == f"error: {path}: gains.t_d: must be less than 1 s, got 1.5\n"


# --- the paper's cases -------------------------------------------------------------------


@pytest.mark.parametrize("case", ["a", "b", "c"])
def test_case_files_use_table_ii_and_the_paper_start(repo_root: Path, case: str) -> None:
    m = load_mission(repo_root / "config" / f"case_{case}.yaml")
    table_ii = Gains()
    for name in ("alpha", "beta", "k", "kx", "ky", "ku", "kv", "kr", "t_d"):
        assert getattr(m.gains, name) == getattr(table_ii, name), name
    assert (table_ii.alpha, table_ii.beta, table_ii.k, table_ii.t_d) == (0.75, 1.0, 5.0, 0.01)
    assert (table_ii.kx, table_ii.ky, table_ii.ku, table_ii.kv, table_ii.kr) == (
        0.5, 0.5, 0.075, 0.075, 0.075,
    )  # fmt: skip
    assert m.gains.filter_start == "zero"  # u^_c(0) = v^_c(0) = 0
    assert [t.r_min_m for t in m.targets] == [5.0]
    traj = m.trajectory.build()
    s0 = m.initial_state.resolve(traj)
    d0 = traj.sample(0.0)
    assert (s0.x, s0.y) == (d0.x, d0.y)
    assert s0.psi == pytest.approx(math.pi / 4)
    assert s0.u == pytest.approx(math.sqrt(2.0))
    assert (s0.v, s0.r) == (0.0, 0.0)


def test_case_a_and_b_targets_and_plan(repo_root: Path) -> None:
    a = load_mission(repo_root / "config" / "case_a.yaml")
    b = load_mission(repo_root / "config" / "case_b.yaml")
    for m in (a, b):  # eq. (58): x_d = y_d = t - 25
        for t in (0.0, 25.0, 50.0):
            p = m.trajectory.build().sample(t)
            assert (p.x, p.y, p.vx, p.vy) == pytest.approx((t - 25, t - 25, 1.0, 1.0))
    assert assemble.plan(a).targets[0].state(30.0)[:4] == pytest.approx((0.5, -0.5, 0.0, 0.0))
    # Case B: x0 = 0, y0 = u0 t - 25 with u0 = 1 m/s
    assert assemble.plan(b).targets[0].state(30.0)[:4] == pytest.approx((0.0, 5.0, 0.0, 1.0))


def test_case_c_is_the_table_i_inspection(repo_root: Path) -> None:
    m = load_mission(repo_root / "config" / "case_c.yaml")
    assert m.trajectory.type == "inspection"
    assert (m.trajectory.arc_radius_m, m.trajectory.offset_m) == (5.0, 0.5)
    assert m.trajectory.speed_mps == pytest.approx(math.sqrt(2.0))
    assert assemble.plan(m).targets[0].state(0.0)[:4] == (0.0, 0.0, 0.0, 0.0)
    assert m.sim.duration_s >= m.trajectory.build().duration


def test_target_along_a_polyline(tmp_path: Path) -> None:
    targets = (
        "targets:\n  - name: ship\n    r_min_m: 5.0\n    position_m: [0.0, 0.0]\n"
        "    waypoints_m: [[30.0, 0.0], [30.0, 40.0]]\n    speed_mps: 2.0"
    )
    m = load_mission(write(tmp_path, mission_text(targets=targets)))
    ship = assemble.plan(m).targets[0]
    assert ship.state(5.0)[:4] == pytest.approx((10.0, 0.0, 2.0, 0.0))
    assert ship.state(20.0)[:4] == pytest.approx((30.0, 10.0, 0.0, 2.0))
    assert ship.state(40.0)[:4] == pytest.approx((30.0, 50.0, 0.0, 2.0))  # keeps going


def test_segments_trajectory(tmp_path: Path) -> None:
    traj = (
        "trajectory:\n  type: segments\n  start_m: [0, 0]\n  heading_deg: 90\n  speed_mps: 1.0\n"
        "  segments: [{kind: line, length_m: 10}, {kind: arc, radius_m: 5, turn_deg: -90}]"
    )
    m = load_mission(write(tmp_path, mission_text(trajectory=traj, targets=None)))
    path = m.trajectory.build()
    assert path.sample(10.0)[:4] == pytest.approx((0.0, 10.0, 0.0, 1.0))
    # a quarter turn to port from east ends heading north, 5 m north and 5 m east on
    assert path.sample(10.0 + 2.5 * math.pi)[:4] == pytest.approx((5.0, 15.0, 1.0, 0.0))


def test_missions_parse_to_typed_values(tmp_path: Path) -> None:
    m = load_mission(write(tmp_path, mission_text(sim="sim: {duration_s: 5, rate_hz: 20}")))
    assert isinstance(m, Mission)
    assert isinstance(m.sim.duration_s, float) and m.sim.duration_s == 5.0
    assert m.targets[0].position_m == (0.5, -0.5)
    with pytest.raises(MissionError):
        m.with_sim(m.sim.__class__(rate_hz=0.0))


# --- the README's config reference -------------------------------------------------------


def test_readme_config_reference_is_up_to_date(repo_root: Path) -> None:
    readme = (repo_root / "README.md").read_text(encoding="utf-8")
    assert readme.count(START) == 1 and readme.count(END) == 1
    block = readme.split(START, 1)[1].split(END, 1)[0]
    assert block.strip() == reference_table().strip(), (
        "README config reference is stale: usv-companion check --update-readme README.md"
    )


def test_every_key_the_loader_accepts_is_documented(repo_root: Path) -> None:
    readme = (repo_root / "README.md").read_text(encoding="utf-8")
    rows = list(reference(Mission))
    assert len(rows) > 50
    for row in rows:
        assert f"| `{row.key}` |" in readme, row.key
        assert row.doc, f"{row.key} has no documentation"
    keys = {row.key for row in rows}
    for key in ("sim.rate_hz", "gains.t_d", "targets[].r_min_m", "trajectory.segments[].kind"):
        assert key in keys


@pytest.mark.parametrize("name", ["case_a.yaml", "case_b.yaml", "case_c.yaml"])
def test_a_mission_written_as_a_run_folder_does_reads_back_to_the_same_mission(name: str) -> None:
    config = Path(__file__).resolve().parents[1] / "config"
    m = load_mission(config / name).with_safety_mode("paper")
    text = yaml.safe_dump(schema.dump(m), sort_keys=False)
    assert parse_mission(yaml.safe_load(text)) == m
