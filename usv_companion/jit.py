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
"""

from __future__ import annotations

import os
from collections.abc import Callable
from functools import lru_cache
from typing import Any, Generic, TypeVar

F = TypeVar("F", bound=Callable[..., Any])

#: The functions a kernel may call, registered with numba when the first kernel compiles.
_JITABLE: list[Callable[..., Any]] = []


@lru_cache(maxsize=1)
def available() -> bool:
    """Whether kernels compile: numba is installed and USV_COMPANION_JIT is not 0."""
    if os.environ.get("USV_COMPANION_JIT", "1") == "0":
        return False
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def jitable(f: F) -> F:
    """Mark a pure float function that a kernel calls; from Python it is `f` itself."""
    _JITABLE.append(f)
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


def _compiled(f: Callable[..., Any]) -> Callable[..., Any]:
    """numba's dispatcher of `f`, the `jitable` functions registered first (once)."""
    from numba import njit
    from numba.extending import register_jitable

    while _JITABLE:
        register_jitable(_JITABLE.pop())
    return njit(f)


def kernel(f: F) -> Kernel[F]:
    """`f` as a `Kernel`."""
    return Kernel(f)
