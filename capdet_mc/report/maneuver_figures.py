"""The four pictures of ``capdet-mc show``: the 3-D scene (path around the tumbling target, close-up at capture),
controls and joint states against their limits, attitude and angular velocity, angular momenta (eq. 14)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import matplotlib
import matplotlib.pyplot as plt
import numpy as np
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from .figures import style
from .kinematics import ChaserKinematics, Histories
from .maneuver import XYZW, Solve

RAD2DEG = 180.0 / math.pi


def equal_axes_3d(ax: Any, pts: np.ndarray, pad: float = 0.5) -> None:
    """Equal scales on a 3-D axis: a cube about the points [N x 3] (m), ``pad`` m beyond them."""
    lo, hi = pts.min(axis=0) - pad, pts.max(axis=0) + pad
    c, r = (lo + hi) / 2, float((hi - lo).max()) / 2
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")


def _sphere(ax: Any, c: np.ndarray, r: float, **kw: Any) -> None:
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 25), np.linspace(0, np.pi, 13))
    ax.plot_wireframe(c[0] + r * np.cos(u) * np.sin(v), c[1] + r * np.sin(u) * np.sin(v), c[2] + r * np.cos(v), **kw)


_HAS_AXLIM_CLIP = tuple(int(x) for x in matplotlib.__version__.split(".")[:2]) >= (3, 10)


def _zoom_box(H: Histories) -> tuple[np.ndarray, float]:
    """Centre and half-size of the close-up at capture: the chaser CoM and the grapple fixture."""
    a, b = H.rc[-1], H.grapple[-1]
    return (a + b) / 2, max(2.2, 0.5 * float(np.linalg.norm(a - b)) + 1.6)


def _side_view(H: Histories) -> tuple[float, float]:
    """(elev, azim) of a camera looking across the capture line (so the arm is seen from the side)."""
    d = H.rc[-1] - H.grapple[-1]
    d = d / (np.linalg.norm(d) or 1.0)
    v = np.cross(d, [0.0, 0.0, 1.0])
    if np.linalg.norm(v) < 0.2:
        v = np.cross(d, [1.0, 0.0, 0.0])
    v = v / np.linalg.norm(v)
    v = v + 0.35 * np.array([0.0, 0.0, 1.0])
    v = v / np.linalg.norm(v)
    return float(np.degrees(np.arcsin(np.clip(v[2], -1, 1)))), float(np.degrees(np.arctan2(v[1], v[0])))


def clip_to_cube(pts: np.ndarray, c: np.ndarray, r: float) -> np.ndarray:
    """Points outside the cube of half-size r about c set to NaN (3-D axes do not clip lines)."""
    out = pts.copy()
    out[np.any(np.abs(pts - c) > r, axis=1)] = np.nan
    return out


def _draw_scene(ax: Any, sol: Solve, H: Histories, kin: ChaserKinematics, instants: list[int], zoom: bool = False) -> None:
    tg = sol.target
    if zoom:
        c, r = _zoom_box(H)
        clip = lambda a: clip_to_cube(a, c, r)  # noqa: E731
    else:
        clip = lambda a: a  # noqa: E731
    kw = {"axlim_clip": True} if zoom and _HAS_AXLIM_CLIP else {}
    qr = sol.cols("qr", XYZW)
    cmap = plt.get_cmap("Greys")
    for j, i in enumerate(instants):
        last = j == len(instants) - 1
        if last:  # the target at capture, filled; earlier instants as light outlines
            pc = Poly3DCollection(tg.faces(qr[i]), facecolor=cmap(0.45), edgecolor="0.2", linewidths=0.3, alpha=0.55)
        else:
            shade = 0.75 - 0.35 * j / max(1, len(instants) - 1)
            pc = Poly3DCollection(
                tg.faces(qr[i]),
                facecolor=(0.6, 0.6, 0.6, 0.05),
                edgecolor=(shade, shade, shade, 0.8),
                linewidths=0.5,
            )
        ax.add_collection3d(pc, **kw)
    ax.plot(*clip(H.rc).T, color="#1f77b4", lw=1.8, label="chaser CoM path", zorder=4)
    if not zoom:
        ax.scatter(*H.rc[0], color="#1f77b4", s=20, marker="o", zorder=4)
    ax.plot(*clip(H.grapple).T, color="#d62728", lw=1.4, label="grapple fixture path", zorder=4)
    ax.plot(*clip(H.ee).T, color="#2ca02c", lw=1.0, ls="--", label="end-effector path", zorder=4)
    ko = sol.traj["ko_radius"].to_numpy(float)
    if np.isfinite(ko[-1]):
        _sphere(ax, H.rc[-1], float(ko[-1]), color="#9467bd", linewidth=0.35, alpha=0.45)
        ax.plot([], [], color="#9467bd", lw=0.8, label=f"keep-out sphere at capture (R = {ko[-1]:.2f} m)")
    kin.place(sol.cols("r0")[-1], sol.cols("q0", XYZW)[-1], sol.joints("theta")[-1])
    ax.add_collection3d(Poly3DCollection(kin.box_faces(), facecolor="#aec7e8", edgecolor="#1f3b73", linewidths=0.4, alpha=0.6))
    for s in kin.skeleton():
        ax.plot(*s.T, color="#1f3b73", lw=2.6, zorder=5)
    ax.plot([], [], color="#1f3b73", lw=2.2, label="chaser at capture")


def fig_3d(sol: Solve, H: Histories, kin: ChaserKinematics, path: Path) -> Path:
    n = len(H.t)
    instants = sorted({0, n // 3, (2 * n) // 3, n - 1})
    with style():
        fig = plt.figure(figsize=(13, 6.2))
        for k, zoom in enumerate((False, True)):
            ax = fig.add_subplot(1, 2, k + 1, projection="3d")
            ax.computed_zorder = False
            _draw_scene(ax, sol, H, kin, instants if not zoom else [n - 1], zoom=zoom)
            tg = sol.target
            if zoom:
                c, r = _zoom_box(H)
                pts = np.vstack([c + r, c - r])
                ax.set_title("Close-up at capture (t = t_f), seen across the capture line")
            else:
                pts = np.vstack([H.rc, H.grapple, tg.position[None] + 3.0, tg.position[None] - 3.0])
                ax.set_title(f"Chaser CoM path; target drawn at t = {', '.join(f'{H.t[i]:.0f}' for i in instants)} s")
                ax.legend(loc="upper left", fontsize=8)
            equal_axes_3d(ax, pts, pad=0.0 if zoom else 0.3)
            if zoom:
                ax.view_init(*_side_view(H))
            else:
                ax.view_init(elev=22, azim=-60)
        s = sol.summary
        fig.suptitle(
            f"{s.maneuver} / {s.strategy}: status {s.status}, t_f = {s.t_f:g} s, rate {s.rate_deg_s:g} deg/s",
            fontsize=12,
        )
        fig.tight_layout()
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path)
        plt.close(fig)
    return path


def limit_lines(ax: Any, lo: float | None, hi: float | None, color: str = "black", label: str | None = "limit") -> None:
    """Dashed horizontal lines at the finite limits ``lo`` / ``hi`` (None or infinite: none), one legend entry."""
    for j, v in enumerate((lo, hi)):
        if v is not None and np.isfinite(v):
            ax.axhline(v, color=color, ls="--", lw=1.0, label=label if j == 1 or lo is None else None)


def _preset(ax: Any, t_ps: float | None) -> None:
    if t_ps is not None and np.isfinite(t_ps):
        ax.axvline(t_ps, color="0.5", ls=":", lw=1.0)


def _as_list(v: Any, n: int) -> list[float | None]:
    if v is None:
        return [None] * n
    if isinstance(v, int | float):
        return [float(v)] * n
    out = [float(x) if x is not None else None for x in v]
    return (out + [None] * n)[:n]


def fig_controls(sol: Solve, path: Path) -> Path:
    t = sol.t
    lim = sol.summary.limits.model_dump()
    t_ps = sol.summary.t_ps
    n = sol.n
    jt = _as_list(lim.get("joint_torque_max"), n)
    jmin, jmax = _as_list(lim.get("joint_min"), n), _as_list(lim.get("joint_max"), n)
    colors = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2"]
    with style():
        fig, axes = plt.subplots(3, 2, figsize=(12, 9.5), sharex=True)
        for ax, (name, limit, ylabel, title) in zip(
            axes[0],
            (
                ("f", "force_max", "force at base CoM [N]", "Force (Step 1)"),
                ("n", "base_torque_max", "base torque [N m]", "Base torque (Step 2; zero in the pre-set period)"),
            ),
            strict=True,
        ):
            v = sol.cols(f"{name}0")
            for k, c in enumerate("xyz"):
                ax.plot(t, v[:, k], lw=1.0, color=colors[k], label=f"${name}_{{0,{c}}}$")
            ax.plot(t, np.linalg.norm(v, axis=1), color="black", lw=1.6, label=f"$|{name}_0|$")
            limit_lines(ax, None, lim.get(limit))
            ax.set_ylabel(ylabel)
            ax.set_title(title)
        ax = axes[1][0]
        for i in range(n):
            ax.plot(t, sol.traj[f"tau_{i + 1}"], color=colors[i % 7], label=f"$\\tau_{i + 1}$")
        lims = {tau for tau in jt if tau is not None}
        if len(lims) == 1:
            tau_max = lims.pop()
            limit_lines(ax, -tau_max, tau_max)
        else:
            for i, lim_i in enumerate(jt):
                if lim_i is not None:
                    limit_lines(ax, -lim_i, lim_i, color=colors[i % 7], label=None)
        ax.set_ylabel("joint torque [N m]")
        ax.set_title("Joint torques")
        ax = axes[1][1]
        th = sol.joints("theta")
        for i in range(n):
            ax.plot(t, th[:, i] * RAD2DEG, color=colors[i % 7], label=f"$\\theta_{i + 1}$")
            for j, stop in enumerate((jmin[i], jmax[i])):
                if stop is not None and np.isfinite(stop):
                    ax.axhline(
                        stop * RAD2DEG,
                        color=colors[i % 7],
                        ls="--",
                        lw=0.9,
                        alpha=0.8,
                        label=f"limits $\\theta_{i + 1}$" if j == 0 else None,
                    )
        ax.set_ylabel("joint angle [deg]")
        ax.set_title("Joint angles (continuous joints may wrap)")
        ax = axes[2][0]
        dth = sol.joints("dtheta")
        for i in range(n):
            ax.plot(t, dth[:, i] * RAD2DEG, color=colors[i % 7], label=f"$\\dot\\theta_{i + 1}$")
        ax.set_ylabel("joint rate [deg/s]")
        ax.set_title("Joint rates")
        ax = axes[2][1]
        ax.plot(t, sol.traj["ko_radius"], color="#9467bd", label="keep-out radius")
        dist = np.linalg.norm(sol.cols("rc") - sol.target.position, axis=1)
        ax.plot(t, dist, color="#1f77b4", label="|chaser CoM - target CoM|")
        ax.set_ylabel("distance [m]")
        ax.set_title("Keep-out radius and range")
        for a in axes.ravel():
            _preset(a, t_ps)
            if a.get_legend_handles_labels()[0]:
                a.legend(loc="best", fontsize=7.5, ncol=2)
        for a in axes[-1]:
            a.set_xlabel("time since maneuver start [s]  (dotted: start of the pre-set period)")
        fig.suptitle("Controls and joint states against their limits", fontsize=12)
        fig.tight_layout()
        fig.savefig(path)
        plt.close(fig)
    return path


def fig_attitude(sol: Solve, path: Path) -> Path:
    t = sol.t
    with style():
        fig, axes = plt.subplots(1, 2, figsize=(12, 3.9), sharex=True)
        q0 = sol.cols("q0", XYZW)
        for k, c in enumerate("xyzw"):
            axes[0].plot(t, q0[:, k], label=f"$q_{{0,{c}}}$")
        axes[0].set_ylabel("base attitude quaternion [-]")
        axes[0].set_title("Base attitude (body to inertial, scalar last)")
        w0 = sol.cols("w0") * RAD2DEG
        for k, c in enumerate("xyz"):
            axes[1].plot(t, w0[:, k], label=f"$\\omega_{{0,{c}}}$")
        axes[1].plot(t, np.linalg.norm(w0, axis=1), color="black", label=r"$|\omega_0|$")
        axes[1].plot(t, np.linalg.norm(sol.cols("wr"), axis=1) * RAD2DEG, color="#d62728", ls="--", label=r"target $|\omega_r|$")
        axes[1].set_ylabel("angular velocity (inertial) [deg/s]")
        axes[1].set_title("Base and target angular velocity")
        for a in axes:
            _preset(a, sol.summary.t_ps)
            a.set_xlabel("time since maneuver start [s]")
            a.legend(loc="best", fontsize=8, ncol=2)
        fig.tight_layout()
        fig.savefig(path)
        plt.close(fig)
    return path


def fig_momentum(sol: Solve, H: Histories, path: Path) -> Path:
    t = H.t
    with style():
        fig, axes = plt.subplots(1, 2, figsize=(12, 4.0), sharex=True)
        ax = axes[0]
        ax.plot(t, np.linalg.norm(H.h_r, axis=1), color="#d62728", label=r"target $|h_r|$")
        ax.plot(t, np.linalg.norm(H.h_c, axis=1), color="#1f77b4", label=r"chaser $|h_c|$ (about its CoM)")
        ax.plot(t, np.linalg.norm(H.h_rel, axis=1), color="#2ca02c", ls="--", label=r"relative motion $|\mu\,(r_c - r_r) \times \dot r_c|$")
        ax.plot(t, np.linalg.norm(H.h_comb, axis=1), color="black", lw=2, label=r"combined $|h_{comb}|$ (eq. 14)")
        ax.set_ylabel("angular momentum [N m s]")
        ax.set_title("Angular momenta about each body's CoM and of the combined system")
        ax = axes[1]
        for k, c in enumerate("xyz"):
            ax.plot(t, H.h_comb[:, k], label=f"$h_{{comb,{c}}}$")
        ax.set_title(f"Combined system, components; $|h_{{comb}}(t_f)|$ = {float(np.linalg.norm(H.h_comb[-1])):.2e} N m s")
        ax.set_ylabel("angular momentum (inertial) [N m s]")
        for a in axes:
            _preset(a, sol.summary.t_ps)
            a.set_xlabel("time since maneuver start [s]")
            if a.get_legend_handles_labels()[0]:
                a.legend(loc="best", fontsize=8)
        fig.tight_layout()
        fig.savefig(path)
        plt.close(fig)
    return path


# --------------------------------------------------------------------------- animation
