"""The backup check compiled by numba (`jit.py`, the `fast` extra) against its own Python
source: the same decisions, the same campaign rows, and no compilation after warm-up."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import threading
from dataclasses import replace

import numpy as np
import pytest

from usv_companion.commands.campaign import load_spec
from usv_companion.control import backup
from usv_companion.control.barrier import TargetState
from usv_companion.control.controller import Controller
from usv_companion.control.gains import Gains
from usv_companion.control.robust import SafetyConfig
from usv_companion.control.trajectory import LineTrajectory
from usv_companion.jit import available
from usv_companion.model import VesselParams, VesselState
from usv_companion.simulation.campaign import scenario_row

pytestmark = pytest.mark.skipif(not available(), reason="numba (the `fast` extra) absent")

P = VesselParams()
ROWS = 3  # campaign rows compared with and without numba


def _cases(seed: int, n: int) -> list[tuple[object, ...]]:
    """Random checks: lag or none, one plant or five, 0-5 moving circles, a lead or none."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        p = VesselParams(thruster_time_constant_s=(0.0, 0.15)[k % 2])
        cfg = SafetyConfig(backup_mismatch=(0.0, 0.1)[k // 2 % 2])
        s = VesselState(*rng.uniform(-3, 3, 2), rng.uniform(-math.pi, math.pi),
                        rng.uniform(-1, 3), *rng.uniform(-0.2, 0.2, 2))  # fmt: skip
        circles = [
            TargetState(*rng.uniform(-25, 25, 2), *rng.uniform(-1.5, 1.5, 2), 5.0)
            for _ in range(rng.integers(0, 6))
        ]
        thrust = tuple(rng.uniform(-2000, 2000, 2))
        lead = (*rng.uniform(-3000, 3000, 2), 0.05) if k % 3 else None
        out.append((p, cfg, s, thrust, circles, lead))
    return out


def test_checks_in_threads_at_once_make_the_decisions_made_one_by_one(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The kernel's circle rows are written in place (`backup._RowArrays`): four threads
    checking different circles of the same count at once, switching every few bytecodes,
    choose what the same checks choose one after another."""
    cases = [c for c in _cases(12, 400) if len(c[4]) == 3]
    assert len(cases) > 40

    def run(chunk: list[tuple[object, ...]]) -> list[backup.Check]:
        return [
            backup.best(p, cfg, s, thrust, circles, backup.manoeuvres(cfg), lead, 0.1)
            for p, cfg, s, thrust, circles, lead in chunk
        ]

    alone = run(cases)
    chunks = [cases[k::4] for k in range(4)]
    results: dict[int, list[backup.Check]] = {}
    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)
    try:
        threads = [
            threading.Thread(target=lambda k=k: results.__setitem__(k, run(chunks[k])))
            for k in range(4)
        ]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    finally:
        sys.setswitchinterval(interval)
    for k in range(4):
        assert results[k] == alone[k::4]


def test_the_compiled_search_makes_the_decisions_of_its_python_source(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """800 searches: the same manoeuvre chosen, margins equal to 1e-9 m (the C library's
    hypot and Python's may differ in the last bit), near misses among them; the Python
    run on the lists it uses without numba."""
    cases = _cases(11, 800)

    def run() -> list[backup.Check]:
        return [
            backup.best(p, cfg, s, thrust, circles, backup.manoeuvres(cfg), lead, 0.1)
            for p, cfg, s, thrust, circles, lead in cases
        ]

    compiled = run()
    # the Python path as it runs without numba: lists, not arrays
    monkeypatch.setattr(backup, "search", backup.search.py_func)
    monkeypatch.setattr(backup, "available", lambda: False)
    monkeypatch.setattr(backup, "_last_prepared", [])
    backup._columns.cache_clear()
    backup._setup.cache_clear()
    try:
        python = run()
    finally:
        backup._columns.cache_clear()
        backup._setup.cache_clear()
    assert [c.index for c in compiled] == [c.index for c in python]
    for a, b in zip(compiled, python, strict=True):
        assert a.margin == b.margin or abs(a.margin - b.margin) < 1e-9
    assert sum(0.0 <= c.margin < 1.0 for c in python) > 20
    assert sum(c.margin < 0.0 for c in python) > 20


def test_after_warm_up_nothing_compiles_again() -> None:
    """Settings read as integers, a thruster lag, one plant or five, 0-20 circles, a
    single check and a search: all use the signatures `warm_up` compiled."""
    backup.warm_up()
    dispatcher = backup.search.compiled
    assert dispatcher is not None
    before = len(dispatcher.signatures)
    assert before == 1  # one plant and five alike: rows of one array of constants
    integral = replace(SafetyConfig(), backup_step_s=1, backup_growth_mps=0, backup_speed_mps=2)
    p = replace(P, m11=189, drag_u_lin=50, thruster_time_constant_s=1)
    s = VesselState(0, 0, 0, 1, 0, 0)
    for cfg in (integral, replace(integral, backup_mismatch=0), SafetyConfig()):
        for n in (0, 1, 20):
            circles = [TargetState(10 + 3 * i, 5, 0, 1, 5) for i in range(n)]
            backup.best(p, cfg, s, (0, 0), circles, backup.manoeuvres(cfg), (1, 2, 0.02))
            backup.check(p, cfg, s, (0, 0), circles, backup.manoeuvres(cfg)[3])
    controller = Controller(p, Gains(), LineTrajectory(0, 0, 1, 0), integral)
    out = controller.step(0, s, [TargetState(30, 1, 0, 0, 5)], 0.02)
    assert not out.trapped  # the check ran, and found an escape
    assert len(dispatcher.signatures) == before


def test_campaign_rows_are_the_same_with_and_without_numba() -> None:
    """The first rows of seed 2 of the default campaign, here compiled and in a process
    with USV_COMPANION_JIT=0: equal, field by field."""
    spec = load_spec("config/campaign.yaml")
    compiled = [scenario_row(spec, 2, i) for i in range(ROWS)]
    script = (
        "import json; from usv_companion.simulation.campaign import scenario_row; "
        "from usv_companion.commands.campaign import load_spec; "
        "from usv_companion.jit import available; assert not available(); "
        "spec = load_spec('config/campaign.yaml'); "
        f"print(json.dumps([scenario_row(spec, 2, i) for i in range({ROWS})]))"
    )
    env = {**os.environ, "USV_COMPANION_JIT": "0"}
    out = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True,
        timeout=600,
    )  # fmt: skip
    assert json.loads(out.stdout) == json.loads(json.dumps(compiled))


@pytest.mark.skipif(not available(), reason="numba is not installed (the fast extra)")
def test_a_warm_cache_loads_the_kernel_and_any_source_change_misses_it(tmp_path) -> None:
    """First start compiles into the digest's folder; the next loads it (no compilation:
    numba reports the cache hit); editing a function the kernel calls, in another module,
    changes the folder, so a stale kernel is never loaded."""
    script = (
        "from usv_companion.control import backup\n"
        "backup.warm_up()\n"
        "k = backup.search.compiled\n"
        "print(sum(k.stats.cache_hits.values()), sum(k.stats.cache_misses.values()))\n"
    )
    env = {**os.environ, "USV_COMPANION_CACHE_DIR": str(tmp_path), "USV_COMPANION_JIT": "1"}

    def start() -> tuple[int, int]:
        out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True,
                             text=True, check=True).stdout.split()  # fmt: skip
        return int(out[0]), int(out[1])

    assert start() == (0, 1)  # one signature (one plant or five) compiled and saved
    (folder,) = tmp_path.iterdir()
    assert start() == (1, 0)  # loaded
    from usv_companion import jit, model

    digest = jit.source_digest(backup.search.py_func)
    assert folder.name == digest
    original = model.wrap_angle
    try:
        def wrap_angle(a: float) -> float:  # the same name, another body
            return a

        wrap_angle.__module__, wrap_angle.__qualname__ = original.__module__, "wrap_angle"
        jit._KNOWN[jit._KNOWN.index(original)] = wrap_angle
        assert jit.source_digest(backup.search.py_func) != digest
    finally:
        jit._KNOWN[jit._KNOWN.index(wrap_angle)] = original
