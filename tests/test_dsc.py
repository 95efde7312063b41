"""The DSC derivative estimate (57) at the loop rates of a real boat and at 1 kHz.

Forward Euler of T_d du^/dt = u_c - u^ is written out here (not in the package) to show the
contrast: with the paper's T_d = 0.01 s it does not converge at 50 Hz and diverges below.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from usv_companion.control.dsc import DscFilter

T_D = 0.01  # Table II
RATES_HZ = (10, 20, 50, 100, 1000)


def ramp(t: float) -> float:
    return 0.7 * t


def dsc_estimates(signal: Callable[[float], float], rate_hz: float, t_end: float) -> list[float]:
    h = 1.0 / rate_hz
    f = DscFilter(T_D)
    return [f.update(signal(n * h), h) for n in range(round(t_end * rate_hz))]


def forward_euler_estimates(
    signal: Callable[[float], float], rate_hz: float, t_end: float
) -> list[float]:
    """The paper's filter by forward Euler: estimate (u_c - u^)/T_d, then u^ += h * estimate."""
    h = 1.0 / rate_hz
    u_hat = 0.0
    out = []
    for n in range(round(t_end * rate_hz)):
        estimate = (signal(n * h) - u_hat) / T_D
        u_hat += h * estimate
        out.append(estimate)
    return out


@pytest.mark.parametrize("rate_hz", RATES_HZ)
def test_ramp_slope_is_recovered_at_every_rate(rate_hz: int) -> None:
    est = dsc_estimates(ramp, rate_hz, 10.0)
    settled = est[round(1.0 * rate_hz) :]  # after 1 s
    assert max(abs(e - 0.7) for e in settled) < 1e-9


@pytest.mark.parametrize("rate_hz", RATES_HZ)
@pytest.mark.parametrize("omega", [0.5, 2.0])
def test_sine_derivative_converges_at_every_rate(rate_hz: int, omega: float) -> None:
    amp = 1.5
    est = dsc_estimates(lambda t: amp * math.sin(omega * t), rate_hz, 20.0)
    h = 1.0 / rate_hz
    errors = [
        abs(e - amp * omega * math.cos(omega * n * h))
        for n, e in enumerate(est)
        if n * h > 2.0  # after the start-up transient
    ]
    # a first-order lag of T_d plus a half-sample delay of the backward difference
    bound = 1.2 * amp * omega**2 * (T_D + h / 2)
    assert max(errors) < bound
    assert max(errors) < 0.1 * amp * omega  # a useful estimate: within 10 % of the peak


def test_forward_euler_would_not_converge_at_50_hz_and_diverges_below() -> None:
    at_50 = forward_euler_estimates(ramp, 50, 10.0)[-100:]
    assert max(abs(e - 0.7) for e in at_50) == pytest.approx(0.7)  # undamped: 0, 1.4, 0, ...
    for rate in (20, 10):
        fe = forward_euler_estimates(math.sin, rate, 10.0)
        assert not all(math.isfinite(e) and abs(e) < 1e6 for e in fe)
    # the exact update at the same rates
    for rate in (50, 20, 10):
        assert abs(dsc_estimates(ramp, rate, 10.0)[-1] - 0.7) < 1e-9
    # and forward Euler is fine where h < T_d, as the paper assumes
    assert abs(forward_euler_estimates(ramp, 1000, 10.0)[-1] - 0.7) < 1e-9


def test_small_step_limit_is_the_continuous_filter() -> None:
    f = DscFilter(T_D, value=0.2)
    slope = f.update(1.0, 1e-7)
    assert slope == pytest.approx((1.0 - 0.2) / T_D, rel=1e-5)


def test_large_step_limit_is_the_backward_difference() -> None:
    f = DscFilter(T_D)
    h = 0.5  # 50 T_d
    f.update(3.0, h)
    assert f.update(4.0, h) == pytest.approx((4.0 - 3.0) / h, rel=1e-12)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(-10.0, 10.0), min_size=1, max_size=60),
    st.floats(1e-4, 5.0),
    st.floats(1e-3, 0.9),
)
def test_stable_for_any_step_and_time_constant(commands: list[float], h: float, t_d: float) -> None:
    f = DscFilter(t_d)
    lo, hi = min(0.0, *commands), max(0.0, *commands)
    for cmd in commands:
        before = f.value
        slope = f.update(cmd, h)
        # the estimate never leaves the hull of its inputs and its slope never overshoots
        assert lo - 1e-9 <= f.value <= hi + 1e-9
        assert abs(slope) <= abs(cmd - before) / h + 1e-9
        assert slope == pytest.approx((f.value - before) / h)


def test_constant_input_gives_zero_derivative_at_slow_rates() -> None:
    f = DscFilter(T_D)
    for _ in range(5):
        slope = f.update(2.5, 0.1)
    assert abs(slope) < 1e-12


def test_rejects_non_positive_time_constant() -> None:
    with pytest.raises(ValueError, match="T_d"):
        DscFilter(0.0)
