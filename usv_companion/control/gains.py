"""The controller's gains: Table II of the paper, and the DSC filter's start."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from usv_companion.schema import spec


@dataclass(frozen=True)
class Gains:
    """Control parameters; defaults are Table II of the paper."""

    alpha: float = spec(0.75, doc="barrier relaxation gain alpha of (3b)", unit="1/s", ge=0)
    beta: float = spec(1.0, doc="barrier relaxation offset beta of (3b)", unit="1/s", ge=0)
    k: float = spec(5.0, doc="barrier shape exponent k of (34)", gt=0)
    kx: float = spec(0.5, doc="north position gain k_x of (23)", unit="1/s", gt=0)
    ky: float = spec(0.5, doc="east position gain k_y of (24)", unit="1/s", gt=0)
    ku: float = spec(0.075, doc="surge speed gain k_u of (56)", unit="1/s", gt=0)
    kv: float = spec(0.075, doc="sway speed gain k_v of (56)", unit="1/s", gt=0)
    kr: float = spec(0.075, doc="yaw rate gain k_r of (56)", unit="1/s", gt=0)
    t_d: float = spec(0.01, doc="DSC filter time constant T_d of (57)", unit="s", gt=0, lt=1)
    filter_start: Literal["zero", "command"] = spec(
        "command",
        doc="initial DSC estimates: `zero` as in the paper, or the first command (no kick)",
    )
