"""Figures of a run shaped like the paper's (Figs. 4-10); needs the `plot` extra (matplotlib).

Input is a series dict with the columns of `simulate.COLUMNS` (from `sim` or from the
SITL's ground truth), the target paths and radii.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _switch_points(active: np.ndarray) -> np.ndarray:
    return np.flatnonzero(np.diff(active.astype(np.int8)) != 0) + 1


def plot_trajectory(
    ax,
    s: Mapping[str, np.ndarray],
    target_paths: Mapping[str, np.ndarray],
    r_min: Mapping[str, float],
) -> None:
    """Fig. 4/11/18: desired and actual paths, unsafe circles, filter switch points."""
    ax.plot(s["y_d"], s["x_d"], "k--", lw=1, label="desired $x_d$")
    ax.plot(s["y"], s["x"], "C0", lw=1.5, label="USV $x$")
    sw = _switch_points(s["filter_active"])
    if len(sw):
        ax.plot(s["y"][sw], s["x"][sw], "o", color="C2", ms=5, label="filter on/off")
    t = s["t"]
    squares: str | None = "USV at the circles' times"  # one legend entry for them all
    for name, path in target_paths.items():
        seen = np.flatnonzero(np.isfinite(path).all(axis=1))  # NaN: not known at that sample
        if len(seen) == 0:
            continue
        moving = np.ptp(path[seen, 0]) + np.ptp(path[seen, 1]) > 0.1
        if moving:
            ax.plot(path[:, 1], path[:, 0], ":", color="C3", lw=1, label=f"{name} track")
            picks = seen[np.unique(np.linspace(0, len(seen) - 1, 5).astype(int))]
        else:
            picks = seen[:1]
        for j, i in enumerate(picks):
            c = plt_circle(
                path[i, 1], path[i, 0], r_min[name], alpha=0.35 + 0.65 * j / max(1, len(picks) - 1)
            )
            ax.add_patch(c)
            ax.plot(path[i, 1], path[i, 0], ".", color="C3")
            if moving:
                ax.plot(s["y"][i], s["x"][i], "s", color="C3", ms=3, label=squares)
                squares = None
                ax.annotate(
                    f"{t[i]:.0f}s",
                    (path[i, 1], path[i, 0]),
                    fontsize=7,
                    xytext=(3, 3),
                    textcoords="offset points",
                )
    ax.set_xlabel("East y [m]")
    ax.set_ylabel("North x [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")


def plt_circle(cx: float, cy: float, r: float, alpha: float = 1.0):
    from matplotlib.patches import Circle

    return Circle((cx, cy), r, fill=False, ls="--", color="C3", alpha=alpha, lw=1)


def _timeplot(ax, t, curves, ylabel: str, limits=None) -> None:
    for y, label in curves:
        ax.plot(t, y, lw=1.2, label=label)
    if limits is not None:
        for lim in limits:
            ax.axhline(lim, color="k", ls="--", lw=0.8)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    if len(curves) > 1:
        ax.legend(fontsize=8, loc="best")


def write_figures(
    out: Path,
    s: Mapping[str, np.ndarray],
    target_paths: Mapping[str, np.ndarray],
    r_min: Mapping[str, float],
    limits: Mapping[str, float],
    title: str,
) -> list[Path]:
    """Write trajectory.png and timeseries.png (distance, error, switch, forces, accelerations,
    velocities) into `out`; returns the paths."""
    plt = _pyplot()
    out.mkdir(parents=True, exist_ok=True)
    files = []

    fig, ax = plt.subplots(figsize=(7, 7))
    plot_trajectory(ax, s, target_paths, r_min)
    ax.set_title(f"{title}: trajectory")
    fig.tight_layout()
    files.append(out / "trajectory.png")
    fig.savefig(files[-1], dpi=110)
    plt.close(fig)

    t = s["t"]
    fig, axes = plt.subplots(
        6, 1, figsize=(9, 13), sharex=True, gridspec_kw={"height_ratios": [2, 2, 1, 2, 2, 2]}
    )
    radii = sorted(set(r_min.values()))
    _timeplot(
        axes[0], t, [(s["nearest_distance"], "distance")], "distance to\nnearest target [m]", radii
    )
    for r in radii:
        axes[0].annotate(f"r_min {r:g} m", (0.005, r), xycoords=("axes fraction", "data"),
                         xytext=(0, 2), textcoords="offset points", fontsize=8)  # fmt: skip
    axes[0].set_ylim(0, max(3 * max(radii, default=5.0), 1.0))
    _timeplot(axes[1], t, [(s["tracking_error"], "||x - x_d||")], "tracking\nerror [m]")
    axes[2].step(t, s["filter_active"], where="post", lw=1.2)
    axes[2].set_ylabel("safety filter\non (I > J)")
    axes[2].set_yticks([0, 1])
    axes[2].grid(alpha=0.3)
    ax_tx = axes[3]
    ax_tx.plot(t, s["tau_x"], lw=1.2, label=r"$\tau_x$ [N]")
    ax_tx.plot(t, s["tau_psi"], lw=1.2, label=r"$\tau_\psi$ [N m]")
    for lim in (limits["tau_x"], -limits["tau_x"], limits["tau_psi"], -limits["tau_psi"]):
        ax_tx.axhline(lim, color="k", ls="--", lw=0.8)
    ax_tx.set_ylabel("force / moment")
    ax_tx.legend(fontsize=8)
    ax_tx.grid(alpha=0.3)
    _timeplot(
        axes[4],
        t,
        [
            (s["u_dot"], r"$\dot u$ [m/s²]"),
            (s["v_dot"], r"$\dot v$ [m/s²]"),
            (s["r_dot"], r"$\dot r$ [rad/s²]"),
        ],
        "accelerations",
    )
    _timeplot(
        axes[5],
        t,
        [(s["u"], "u [m/s]"), (s["v"], "v [m/s]"), (s["r"], "r [rad/s]")],
        "body velocities",
    )
    axes[5].set_xlabel("time [s]")
    axes[0].set_title(f"{title}: time series")
    fig.tight_layout()
    files.append(out / "timeseries.png")
    fig.savefig(files[-1], dpi=100)
    plt.close(fig)
    return files
