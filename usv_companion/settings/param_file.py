"""Parameter files as MAVProxy, Mission Planner and QGroundControl save them.

One reader for both ends: the SITL boots with a user's file (`sitl --params`), the service
keeps its own component-191 parameters in one (`param_store`).
"""

from __future__ import annotations

import math
import re
from pathlib import Path

from usv_companion.schema import SetupError

#: PARAM_VALUE.param_id holds 16 characters (AP_MAX_NAME_SIZE).
MAX_NAME_LEN = 16


_NAME = re.compile(r"[A-Za-z0-9_]{1,16}")


def _number(text: str, lineno: int) -> float:
    try:
        value = int(text[2:], 16) if text.lower().startswith("0x") else float(text)
    except ValueError:
        raise ValueError(f"line {lineno}: value {text!r} is not a number") from None
    if not math.isfinite(value):
        raise ValueError(f"line {lineno}: value {text!r} is not finite")
    return float(value)


def parse_param_file(text: str) -> dict[str, float]:
    """Parameters from a MAVProxy, Mission Planner or QGroundControl parameter file.

    MAVProxy ``param save``: ``NAME  VALUE`` (``%-16.16s %f``), ``#`` comments anywhere.
    Mission Planner ``.param``: ``NAME,VALUE`` with ``#`` comment lines. QGC ``.params``:
    ``sysid<TAB>compid<TAB>NAME<TAB>VALUE<TAB>type`` (the type column may be absent).
    A later line for the same name wins. Malformed lines raise ValueError naming the line.
    """
    out: dict[str, float] = {}
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        fields = [f.strip() for f in line.split(",")] if "," in line else line.split()
        if len(fields) in (4, 5):  # QGC: sysid compid name value [type]
            if not (fields[0].isdigit() and fields[1].isdigit()):
                raise ValueError(f"line {lineno}: expected 'sysid compid NAME VALUE [type]'")
            if len(fields) == 5 and not fields[4].isdigit():
                raise ValueError(f"line {lineno}: type {fields[4]!r} is not a MAV_PARAM_TYPE")
            name, value = fields[2], fields[3]
        elif len(fields) == 2:
            name, value = fields
        else:
            raise ValueError(f"line {lineno}: expected NAME VALUE, NAME,VALUE or a "
                             f"QGC row, got {raw.strip()!r}")
        if not _NAME.fullmatch(name):
            raise ValueError(f"line {lineno}: {name!r} is not a parameter name "
                             f"(1-{MAX_NAME_LEN} of A-Z, 0-9, _)")
        out[name] = _number(value, lineno)
    return out


def read_param_file(path: str | Path, missing_ok: bool = False) -> dict[str, float]:
    """`parse_param_file` of a file ({} for a missing one with `missing_ok`);
    SetupError("PATH: line N: reason") if it cannot be used."""
    p = Path(path)
    try:
        text = p.read_bytes().decode("utf-8")
    except OSError as e:
        if missing_ok and isinstance(e, FileNotFoundError):
            return {}
        raise SetupError(f"{p}: cannot read the parameter file ({e.strerror})") from None
    except UnicodeDecodeError:
        raise SetupError(f"{p}: not a parameter file (not UTF-8 text)") from None
    try:
        return parse_param_file(text)
    except ValueError as e:
        raise SetupError(f"{p}: {e}") from None
