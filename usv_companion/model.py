"""The 3-DOF manoeuvring model of the paper (eqs. 15-22, drag 59): the one copy of the dynamics.

Frames: NED, x north, y east, psi from north, clockwise positive; (u, v, r) body-frame
surge, sway (to starboard) and yaw rate. Every other module that needs the hydrodynamic
terms or the state derivative calls the functions here.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import cached_property
from typing import Any, NamedTuple

from usv_companion.jit import jitable
from usv_companion.schema import ConfigError, spec


class Coefficients(NamedTuple):
    """The constants of (18)-(22), (59) in the order `rates` unpacks them."""

    m11: float
    m22: float
    m33: float
    m23_32: float
    m22_m11: float
    drag_u_lin: float
    drag_u_quad: float
    drag_v_v: float
    drag_v_r: float
    drag_r_v: float
    drag_r_r: float
    a_psi: float
    m23_m22: float
    m32_m33: float
    a_y: float


@dataclass(frozen=True)
class VesselParams:
    """Inertia, drag (59) and actuator limits; defaults are the WAM-V 16 of Section V.B."""

    m11: float = spec(189.0, doc="surge mass incl. added mass", unit="kg", gt=0)
    m22: float = spec(1036.4, doc="sway mass incl. added mass", unit="kg", gt=0)
    m33: float = spec(2411.1, doc="yaw inertia incl. added inertia", unit="kg m^2", gt=0)
    m23: float = spec(-543.5, doc="sway-yaw added mass", unit="kg m")
    m32: float = spec(-543.5, doc="yaw-sway added mass", unit="kg m")
    drag_u_lin: float = spec(50.0, doc="linear surge drag, eq. (59)", unit="N s/m", ge=0)
    drag_u_quad: float = spec(70.0, doc="quadratic surge drag, eq. (59)", unit="N s^2/m^2", ge=0)
    drag_v_v: float = spec(948.2, doc="sway drag from sway, eq. (59)", unit="N s/m", ge=0)
    drag_v_r: float = spec(385.4, doc="sway drag from yaw rate, eq. (59)", unit="N s")
    drag_r_v: float = spec(385.4, doc="yaw drag from sway, eq. (59)", unit="N s")
    drag_r_r: float = spec(1926.9, doc="yaw drag from yaw rate, eq. (59)", unit="N m s", ge=0)
    thruster_max_n: float = spec(
        2250.0, doc="forward and reverse limit of each thruster", unit="N", gt=0
    )
    thruster_separation_m: float = spec(
        2.0, doc="distance between the two thrusters", unit="m", gt=0
    )
    tau_x_max_n: float = spec(4500.0, doc="limit on the surge force tau_x", unit="N", gt=0)
    tau_psi_max_nm: float = spec(4500.0, doc="limit on the yaw moment tau_psi", unit="N m", gt=0)
    thruster_time_constant_s: float = spec(
        0.0, doc="declared first-order time constant of the thrusters (the robust guard acts "
        "through it)", unit="s", ge=0, le=5,
    )  # fmt: skip

    def check(self) -> None:
        if self.m22 * self.m33 - self.m23 * self.m32 <= 0:
            raise ConfigError("m23", "the sway-yaw mass matrix must be positive definite")

    @property
    def a_psi(self) -> float:
        """a_psi of eq. (16)."""
        return self.m22 * self.m33 / (self.m22 * self.m33 - self.m23 * self.m32)

    @property
    def a_y(self) -> float:
        """a_y of eq. (16)."""
        return -self.m23 / self.m22 * self.a_psi

    @cached_property
    def coefficients(self) -> Coefficients:
        """The constants of (16)-(22), (59) that `rates` uses, computed once per instance."""
        return Coefficients(
            self.m11, self.m22, self.m33, 0.5 * (self.m23 + self.m32), self.m22 - self.m11,
            self.drag_u_lin, self.drag_u_quad, self.drag_v_v, self.drag_v_r,
            self.drag_r_v, self.drag_r_r, self.a_psi, self.m23 / self.m22,
            self.m32 / self.m33, self.a_y,
        )  # fmt: skip

    def scaled(self, mass: float = 1.0, drag: float = 1.0) -> VesselParams:
        """The same vessel with every inertia term times `mass` and every drag term times `drag`."""
        return replace(
            self,
            m11=self.m11 * mass,
            m22=self.m22 * mass,
            m33=self.m33 * mass,
            m23=self.m23 * mass,
            m32=self.m32 * mass,
            drag_u_lin=self.drag_u_lin * drag,
            drag_u_quad=self.drag_u_quad * drag,
            drag_v_v=self.drag_v_v * drag,
            drag_v_r=self.drag_v_r * drag,
            drag_r_v=self.drag_r_v * drag,
            drag_r_r=self.drag_r_r * drag,
        )


class VesselState(NamedTuple):
    """Pose in NED (m, m, rad) and body-frame velocity (m/s, m/s, rad/s)."""

    x: float
    y: float
    psi: float
    u: float
    v: float
    r: float


@jitable
def rates(
    c: Coefficients, cp: Any, sp: Any, u: Any, v: Any, r: Any, tau_x: Any, tau_psi: Any
) -> tuple[Any, Any, Any, Any, Any, Any]:
    """The right-hand side of (15) with (18)-(22) and drag (59), at heading cosine `cp` and
    sine `sp`, for floats or symbols.

    The one body of the equations: `derivative`, `hydro_accel`, `rk4_step` and the backup
    check's compiled kernel call it, the MPC prediction model with CasADi symbols (any
    number type with + - * / and abs works). One flat body: this is the plant's hot path.
    """
    m11, m22, m33, m23_32, m22_m11, d_ul, d_uq, d_vv, d_vr, d_rv, d_rr, a_psi, k23, k32, a_y = c
    f_x = (m22 * v * r + m23_32 * r * r - (d_ul * u + d_uq * u * abs(u))) / m11
    fp_y = -(m11 * u * r + (d_vv * v + d_vr * r)) / m22
    fp_psi = -(m22_m11 * u * v + m23_32 * u * r + (d_rv * v + d_rr * r)) / m33
    return (
        u * cp - v * sp,
        u * sp + v * cp,
        r,
        f_x + tau_x / m11,
        a_psi * (fp_y - k23 * fp_psi) + a_y * tau_psi / m33,
        a_psi * (fp_psi - k32 * fp_y) + a_psi * tau_psi / m33,
    )


def hydro_accel(p: VesselParams, u: float, v: float, r: float) -> tuple[float, float, float]:
    """The unforced accelerations (f_x, f_y, f_psi) of eqs. (18)-(22)."""
    return rates(p.coefficients, 1.0, 0.0, u, v, r, 0.0, 0.0)[3:]


def derivative(
    p: VesselParams,
    s: VesselState,
    tau_x: float,
    tau_psi: float,
    cos: Callable[[Any], Any] = math.cos,
    sin: Callable[[Any], Any] = math.sin,
) -> VesselState:
    """The state derivative of eq. (15) under surge force tau_x (N) and yaw moment tau_psi (N m).

    `cos`/`sin` default to `math`'s; pass CasADi's to build the symbolic model.
    """
    _, _, psi, u, v, r = s
    return VesselState._make(rates(p.coefficients, cos(psi), sin(psi), u, v, r, tau_x, tau_psi))


def rk4_step(
    p: VesselParams,
    s: VesselState,
    tau_x: float,
    tau_psi: float,
    h: float,
    cos: Callable[[Any], Any] = math.cos,
    sin: Callable[[Any], Any] = math.sin,
) -> VesselState:
    """One classical Runge-Kutta step of eq. (15) with the inputs held over the step.

    `cos`/`sin` as in `derivative`: the MPC-CBF's prediction model (61b) is this step.
    """
    c = p.coefficients
    x, y, psi, u, v, r = s
    hh = 0.5 * h
    k1 = rates(c, cos(psi), sin(psi), u, v, r, tau_x, tau_psi)
    a2 = psi + hh * k1[2]
    k2 = rates(c, cos(a2), sin(a2), u + hh * k1[3], v + hh * k1[4], r + hh * k1[5], tau_x, tau_psi)
    a3 = psi + hh * k2[2]
    k3 = rates(c, cos(a3), sin(a3), u + hh * k2[3], v + hh * k2[4], r + hh * k2[5], tau_x, tau_psi)
    a4 = psi + h * k3[2]
    k4 = rates(c, cos(a4), sin(a4), u + h * k3[3], v + h * k3[4], r + h * k3[5], tau_x, tau_psi)
    w = h / 6.0
    return VesselState(
        x + w * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0]),
        y + w * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1]),
        psi + w * (k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2]),
        u + w * (k1[3] + 2.0 * (k2[3] + k3[3]) + k4[3]),
        v + w * (k1[4] + 2.0 * (k2[4] + k3[4]) + k4[4]),
        r + w * (k1[5] + 2.0 * (k2[5] + k3[5]) + k4[5]),
    )


def steady_surge_speed(p: VesselParams, tau_x: float) -> float:
    """Surge speed where thrust balances drag (59) in straight motion: tau_x = d_u u + d_uu u|u|."""
    a, b = p.drag_u_quad, p.drag_u_lin
    sign = 1.0 if tau_x >= 0 else -1.0
    return sign * (-b + math.sqrt(b * b + 4.0 * a * abs(tau_x))) / (2.0 * a)


def body_to_ned(psi: float, u: float, v: float) -> tuple[float, float]:
    """Rotate a body-frame velocity (u, v) to NED (north, east): the matrix g(psi) of eq. (37)."""
    c, s = math.cos(psi), math.sin(psi)
    return u * c - v * s, u * s + v * c


def ned_to_body(psi: float, vn: float, ve: float) -> tuple[float, float]:
    """Rotate an NED velocity to body frame: the transformation (33)."""
    c, s = math.cos(psi), math.sin(psi)
    return vn * c + ve * s, -vn * s + ve * c


@jitable
def wrap_angle(a: float) -> float:
    """Wrap an angle to (-pi, pi]."""
    return math.atan2(math.sin(a), math.cos(a))
