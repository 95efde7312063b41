"""House rules that code review would otherwise have to catch.

- One copy of the dynamics: the hydrodynamic terms of (18)-(22) and the drag (59) appear in
  usv_companion/model.py and nowhere else in the product (package, SITL, benchmarks).
- The functional core (control/, model.py, geo.py, targets.py) does no I/O and reads no clock.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
MODEL = REPO / "usv_companion" / "model.py"

#: Expressions that only a copy of the equations of motion would contain.
DYNAMICS = {
    "quadratic surge drag u|u| (59)": r"\bu\s*\*\s*abs\(\s*[\w.]*\bu\s*\)|drag_u_quad\s*\*",
    "surge Coriolis m22 v r (18)": r"m22\s*\*\s*[\w.]*\bv\s*\*\s*[\w.]*\br\b",
    "sway Coriolis m11 u r (21)": r"m11\s*\*\s*[\w.]*\bu\s*\*\s*[\w.]*\br\b",
    "Munk moment (m22 - m11) u v (22)": r"m22\s*-\s*[\w.]*m11\b",
    "added-mass coupling (m23 + m32) / 2 (18), (22)": r"m23\s*\+\s*[\w.]*m32\b",
    "a_psi of (16)": r"m22\s*\*\s*[\w.]*m33\s*-\s*[\w.]*m23\s*\*\s*[\w.]*m32",
    "drag coefficients of (59)": r"\b(?:948\.2|1926\.9|385\.4)\b",
}

#: A copy of the equations as someone might paste them: every pattern must catch it.
PASTED_COPY = """
d_x = 50.0 * u + 70.0 * u * abs(u)
d_y, d_psi = 948.2 * v + 385.4 * r, 385.4 * v + 1926.9 * r
f_x = (p.m22 * v * r + 0.5 * (p.m23 + p.m32) * r * r - d_x) / p.m11
fp_y = -(p.m11 * u * r + d_y) / p.m22
fp_psi = -((p.m22 - p.m11) * u * v + 0.5 * (p.m23 + p.m32) * u * r + d_psi) / p.m33
a_psi = p.m22 * p.m33 / (p.m22 * p.m33 - p.m23 * p.m32)
"""

#: Modules the functional core must not import: clocks, sockets, processes, event loops.
IMPURE = {"time", "socket", "asyncio", "threading", "subprocess", "select", "serial", "pymavlink"}
CORE = [
    *sorted((REPO / "usv_companion" / "control").glob("*.py")),
    *(REPO / "usv_companion" / name for name in ("model.py", "geo.py", "targets.py")),
]


def product_sources() -> list[Path]:
    roots = [REPO / "usv_companion", REPO / "sitl", REPO / "bench"]
    return sorted(p for root in roots if root.exists() for p in root.rglob("*.py"))


@pytest.mark.parametrize("name", sorted(DYNAMICS))
def test_each_pattern_catches_a_pasted_copy(name: str) -> None:
    assert re.search(DYNAMICS[name], PASTED_COPY), name


def test_the_model_holds_the_dynamics() -> None:
    text = MODEL.read_text(encoding="utf-8")
    found = {name for name, pattern in DYNAMICS.items() if re.search(pattern, text)}
    assert len(found) >= 5, found


def test_no_other_module_holds_the_dynamics() -> None:
    offenders = []
    for path in product_sources():
        if path == MODEL:
            continue
        text = path.read_text(encoding="utf-8")
        for name, pattern in DYNAMICS.items():
            for match in re.finditer(pattern, text):
                line = text.count("\n", 0, match.start()) + 1
                offenders.append(f"{path.relative_to(REPO)}:{line}: {name}")
    assert not offenders, "dynamics outside model.py:\n" + "\n".join(offenders)


def imported_modules(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


@pytest.mark.parametrize("path", [p for p in CORE if p.exists()], ids=lambda p: p.name)
def test_functional_core_does_no_io(path: Path) -> None:
    assert not imported_modules(path) & IMPURE


def test_impurity_check_sees_nested_imports(tmp_path: Path) -> None:
    sample = tmp_path / "sample.py"
    sample.write_text("def f():\n    import time\n    from socket import socket\n")
    assert imported_modules(sample) >= {"time", "socket"}
