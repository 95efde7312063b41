"""Dynamic surface control: the first-order filter that estimates u_c-dot and v_c-dot (57).

The filter is T_d d(u^)/dt = u_c - u^ with derivative estimate (u_c - u^)/T_d. Sampled at
period h with u_c held over the step, the exact (zero-order-hold) update is

    u^+ = u_c + (u^ - u_c) exp(-h / T_d),

which is stable at every h (forward Euler's pole 1 - h/T_d is not: at the paper's
T_d = 0.01 s it is undamped at 50 Hz and diverges below). The derivative estimate is the
mean slope of the filter over the step,

    d = (u^+ - u^) / h = (u_c - u^) (1 - exp(-h/T_d)) / h,

which tends to (u_c - u^)/T_d when h << T_d and to the backward difference
(u_c[n] - u_c[n-1]) / h when h >> T_d, so it is a consistent estimate of u_c-dot at any
loop rate. The instantaneous (u_c - u^)/T_d of the exact update would be h/T_d times too
large at slow rates.
"""

from __future__ import annotations

import math


class DscFilter:
    """One DSC channel: holds u^ and returns the derivative estimate at each sample."""

    __slots__ = ("_cache_h", "_decay", "t_d", "value")

    def __init__(self, t_d: float, value: float = 0.0) -> None:
        if t_d <= 0:
            raise ValueError("T_d must be positive")
        self.t_d = t_d
        self.value = value
        self._cache_h = -1.0
        self._decay = 0.0

    def update(self, command: float, h: float) -> float:
        """Advance by one sample of period h (s) with input `command`; return the slope."""
        if h != self._cache_h:
            self._cache_h = h
            self._decay = math.exp(-h / self.t_d)
        new = command + (self.value - command) * self._decay
        slope = (new - self.value) / h
        self.value = new
        return slope
