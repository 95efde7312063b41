"""An optional dependency (an extra), imported where it is installed unless the environment
turns it off: numba for `jit`, uvloop for `service.event_loop`."""

from __future__ import annotations

import importlib
import os
from types import ModuleType


def optional_module(name: str, switch: str) -> ModuleType | None:
    """The module `name`, or None where it is not installed or the environment variable
    `switch` is 0."""
    if os.environ.get(switch, "1") == "0":
        return None
    try:
        return importlib.import_module(name)
    except ImportError:
        return None
