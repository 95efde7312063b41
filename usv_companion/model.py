"""The 3-DOF manoeuvring model of the paper (eqs. 15-22, drag 59): the one copy of the dynamics.

Frames: NED, x north, y east, psi from north, clockwise positive; (u, v, r) body-frame
surge, sway (to starboard) and yaw rate. Every other module that needs the hydrodynamic
terms or the state derivative calls the functions here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import NamedTuple


@dataclass(frozen=True)
class VesselParams:
    """Inertia, drag (59) and actuator limits; defaults are the WAM-V 16 of Section V.B."""

    m11: float = 189.0
    m22: float = 1036.4
    m33: float = 2411.1
    m23: float = -543.5
    m32: float = -543.5
    drag_u_lin: float = 50.0
    drag_u_quad: float = 70.0
    drag_v_v: float = 948.2
    drag_v_r: float = 385.4
    drag_r_v: float = 385.4
    drag_r_r: float = 1926.9
    thruster_max_n: float = 2250.0
    thruster_separation_m: float = 2.0
    tau_x_max_n: float = 4500.0
    tau_psi_max_nm: float = 4500.0

    @property
    def a_psi(self) -> float:
        """a_psi of eq. (16)."""
        return self.m22 * self.m33 / (self.m22 * self.m33 - self.m23 * self.m32)

    @property
    def a_y(self) -> float:
        """a_y of eq. (16)."""
        return -self.m23 / self.m22 * self.a_psi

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


def drag(p: VesselParams, u: float, v: float, r: float) -> tuple[float, float, float]:
    """Hydrodynamic drag d = [d_x, d_y, d_psi] of eq. (59)."""
    return (
        p.drag_u_lin * u + p.drag_u_quad * u * abs(u),
        p.drag_v_v * v + p.drag_v_r * r,
        p.drag_r_v * v + p.drag_r_r * r,
    )


def hydro_accel(p: VesselParams, u: float, v: float, r: float) -> tuple[float, float, float]:
    """The unforced accelerations (f_x, f_y, f_psi) of eqs. (18)-(22)."""
    d_x, d_y, d_psi = drag(p, u, v, r)
    m23_32 = 0.5 * (p.m23 + p.m32)
    f_x = (p.m22 * v * r + m23_32 * r * r - d_x) / p.m11
    fp_y = -(p.m11 * u * r + d_y) / p.m22
    fp_psi = -((p.m22 - p.m11) * u * v + m23_32 * u * r + d_psi) / p.m33
    a_psi = p.a_psi
    f_y = a_psi * (fp_y - p.m23 / p.m22 * fp_psi)
    f_psi = a_psi * (fp_psi - p.m32 / p.m33 * fp_y)
    return f_x, f_y, f_psi


def derivative(p: VesselParams, s: VesselState, tau_x: float, tau_psi: float) -> VesselState:
    """The state derivative of eq. (15) under surge force tau_x (N) and yaw moment tau_psi (N m)."""
    f_x, f_y, f_psi = hydro_accel(p, s.u, s.v, s.r)
    c, sn = math.cos(s.psi), math.sin(s.psi)
    return VesselState(
        s.u * c - s.v * sn,
        s.u * sn + s.v * c,
        s.r,
        f_x + tau_x / p.m11,
        f_y + p.a_y * tau_psi / p.m33,
        f_psi + p.a_psi * tau_psi / p.m33,
    )


def rk4_step(p: VesselParams, s: VesselState, tau_x: float, tau_psi: float, h: float) -> VesselState:
    """One classical Runge-Kutta step of eq. (15) with the inputs held over the step."""

    def add(a: VesselState, k: VesselState, w: float) -> VesselState:
        return VesselState(*(ai + w * ki for ai, ki in zip(a, k)))

    k1 = derivative(p, s, tau_x, tau_psi)
    k2 = derivative(p, add(s, k1, 0.5 * h), tau_x, tau_psi)
    k3 = derivative(p, add(s, k2, 0.5 * h), tau_x, tau_psi)
    k4 = derivative(p, add(s, k3, h), tau_x, tau_psi)
    return VesselState(
        *(si + h / 6.0 * (a + 2.0 * b + 2.0 * c + d) for si, a, b, c, d in zip(s, k1, k2, k3, k4))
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


def wrap_angle(a: float) -> float:
    """Wrap an angle to (-pi, pi]."""
    return math.atan2(math.sin(a), math.cos(a))
