"""Optional compilation of the backup check with numba (the `fast` extra).

The check flies each backup manoeuvre step by step in plain float arithmetic: the hot
path of a campaign (docs/BENCHMARKS.md). Its functions are written once, in Python;
`kernel` compiles one of them, with every `jitable` function it calls, on its first
call, so there is still one copy of the dynamics. Without numba, or with
`USV_COMPANION_JIT=0` in the environment, a kernel is its Python function. numba is
imported only then: a command that never checks a manoeuvre does not pay its import.

A compiled kernel is compiled again for every new combination of argument types (an
int where a float was, a tuple of another length), which takes seconds: callers pass
the same types every time, and warm it up before a control loop starts
(`backup.warm_up`). The module constants a kernel reads are fixed when it compiles: a
test that patches one runs the kernel's `py_func`.

Compiled once, not every start: kernels are cached on disk (numba's `cache=True`) under
`cache_root()` ($USV_COMPANION_CACHE_DIR, else $NUMBA_CACHE_DIR, else the user's cache
folder), in a folder named by a digest of the source of the kernel and of every `jitable`
function, numba's and Python's versions. numba itself checks only the kernel's own file,
so a change to a function it calls in another module would load a stale kernel; with the
digest any change compiles anew into a fresh folder. A cache folder that cannot be written
compiles in memory, as without a cache.
"""

from __future__ import annotations

import hashlib
import inspect
import os
import sys
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path
from typing import Any, Generic, TypeVar

from usv_companion.optional_import import optional_module

F = TypeVar("F", bound=Callable[..., Any])

#: The functions a kernel may call, registered with numba when the first kernel compiles.
_JITABLE: list[Callable[..., Any]] = []
#: Every `jitable` function (the cache digest's sources).
_KNOWN: list[Callable[..., Any]] = []


@lru_cache(maxsize=1)
def available() -> bool:
    """Whether kernels compile: numba is installed and USV_COMPANION_JIT is not 0."""
    return optional_module("numba", "USV_COMPANION_JIT") is not None


def jitable(f: F) -> F:
    """Mark a pure float function that a kernel calls; from Python it is `f` itself."""
    _JITABLE.append(f)
    _KNOWN.append(f)
    return f


class Kernel(Generic[F]):
    """`py_func`, compiled on its first call when `available()`, else run as Python."""

    def __init__(self, py_func: F) -> None:
        self.py_func = py_func
        self.__doc__ = py_func.__doc__
        self._run: Callable[..., Any] | None = None

    @property
    def compiled(self) -> Any:
        """numba's dispatcher (its `signatures` are those compiled so far), or None."""
        return self._run if self._run is not self.py_func else None

    def __call__(self, *args: Any) -> Any:
        run = self._run
        if run is None:
            run = self._run = _compiled(self.py_func) if available() else self.py_func
        return run(*args)


def cache_root() -> Path:
    """Where compiled kernels are kept: $USV_COMPANION_CACHE_DIR, else $NUMBA_CACHE_DIR,
    else ~/.cache/usv-companion/numba ($XDG_CACHE_HOME honoured)."""
    chosen = os.environ.get("USV_COMPANION_CACHE_DIR") or os.environ.get("NUMBA_CACHE_DIR")
    if chosen:
        return Path(chosen)
    xdg = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(xdg) / "usv-companion" / "numba"


def source_digest(f: Callable[..., Any]) -> str:
    """A digest of what a compiled `f` depends on: its source and every `jitable`
    function's, numba's and Python's versions (the name of its cache folder)."""
    import numba

    h = hashlib.sha256(f"{numba.__version__} {sys.version}".encode())
    for g in (f, *sorted(_KNOWN, key=lambda g: (g.__module__, g.__qualname__))):
        h.update(g.__module__.encode() + b"." + g.__qualname__.encode())
        h.update(inspect.getsource(g).encode())
    return h.hexdigest()[:16]




def _compiled(f: Callable[..., Any]) -> Callable[..., Any]:
    """numba's dispatcher of `f`, the `jitable` functions registered first (once), cached
    on disk under `cache_root()` / `source_digest(f)` when that folder can be written."""
    from numba import config, njit
    from numba.extending import register_jitable

    while _JITABLE:
        register_jitable(_JITABLE.pop())
    folder = cache_root() / source_digest(f)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        writable = os.access(folder, os.W_OK)
    except OSError:
        writable = False
    if not writable:
        return njit(f)
    config.CACHE_DIR = str(folder)  # read when numba locates the cache, at first compile
    return njit(cache=True)(f)


def kernel(f: F) -> Kernel[F]:
    """`f` as a `Kernel`."""
    return Kernel(f)
