"""The missions every benchmark starts from: the paper's cases in `config/`, and the
controllers compared on them."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import yaml

from usv_companion.settings.mission import Mission, MissionError, parse_mission

#: The mission files of the paper's cases, in the repository.
CONFIG_DIR = Path(__file__).resolve().parents[2] / "config"

#: (label, mission keys overridden) for the controllers compared.
CONTROLLERS: tuple[tuple[str, dict[str, Any]], ...] = (
    ("rCBF (paper law)", {"safety": {"mode": "paper"}}),
    ("rCBF (robust)", {"safety": {"mode": "robust"}}),
    # the backup layer checking its escapes on the nominal model alone (docs/SAFETY.md)
    ("rCBF (robust, nominal model only)", {"safety": {"mode": "robust", "backup_mismatch": 0.0}}),
    ("MPC-CBF", {"controller": "mpc_cbf"}),
)


def mission_variant(path: Path, overrides: dict[str, Any]) -> Mission | None:
    """The mission file with top-level keys overridden; None where the schema rejects them
    (a mode or controller this build does not have)."""
    data = yaml.safe_load(path.read_text(encoding="utf-8"))
    data.update(copy.deepcopy(overrides))
    try:
        return parse_mission(data, str(path))
    except MissionError:
        return None


def has_casadi() -> bool:
    """Whether the `mpc` extra is installed (and imports)."""
    try:
        import casadi  # noqa: F401
    except ImportError:
        return False
    return True


def available(path: Path, overrides: dict[str, Any]) -> Mission | None:
    """`mission_variant`, or None also for the MPC-CBF when CasADi is missing."""
    m = mission_variant(path, overrides)
    if m is None or ("controller" in overrides and not has_casadi()):
        return None
    return m
