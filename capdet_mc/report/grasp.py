"""The capture itself in ``capdet-mc show``: grasp, deceleration and drift from DIR/post_capture.parquet (Sec. 3.3;
:mod:`capdet_mc.verification.postcapture` simulated them). The total momenta are recomputed from the states in the
file alone (Pinocchio on DIR/chaser.urdf for the chaser, the summary's inertia for the target), not read from its
``p_*`` / ``h_*`` columns, so the conservation drawn is an independent check."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..model import conventions as cv
from .figures import plt, save_figure, style
from .kinematics import ChaserKinematics
from .maneuver import XYZW, Solve, columns, joint_columns
from .maneuver_figures import limit_lines

RAD2DEG = 180.0 / math.pi


@dataclass
class CaptureHistories:
    """Per post-capture sample: time since closure s [K] (s), phase [K] (0 deceleration, 1 drift), grasp force and
    torque on the target [K x 3] (N, N m), joint torques and rates [K x n], base, target and combined body rates
    [K x 3] (rad/s, inertial); the total linear momentum p [K x 3] and angular momentum h about the combined CoM
    [K x 3] recomputed from the states, and the target's own angular momentum h_r [K x 3] (about its CoM); the largest
    |CoM(Pinocchio) - rc| (m)."""

    s: np.ndarray
    phase: np.ndarray
    force: np.ndarray
    torque: np.ndarray
    tau: np.ndarray
    dtheta: np.ndarray
    w0: np.ndarray
    wr: np.ndarray
    wcomb: np.ndarray
    p: np.ndarray
    h: np.ndarray
    h_r: np.ndarray
    rc_pin_error: float

    @property
    def end_of_deceleration(self) -> int:
        """Index of the last deceleration sample (where the summary's combined rate is taken)."""
        return int(np.flatnonzero(self.phase == 0)[-1])


def capture_histories(sol: Solve, kin: ChaserKinematics) -> CaptureHistories:
    """The histories of DIR/post_capture.parquet, momenta recomputed (eq. 10-12: total momenta of the two bodies)."""
    pc = sol.post_capture
    assert pc is not None
    n, tg = sol.n, sol.target
    r0, q0, th = columns(pc, "r0"), columns(pc, "q0", XYZW), joint_columns(pc, "theta", n)
    u = np.hstack([columns(pc, "v0"), columns(pc, "w0"), joint_columns(pc, "dtheta", n)])
    rc, vc, rr, vr, wr = (columns(pc, k) for k in ("rc", "vc", "rr", "vr", "wr"))
    h_c, com = np.zeros_like(rc), np.zeros_like(rc)
    for i in range(len(pc)):
        h_c[i], com[i] = kin.momentum(r0[i], q0[i], th[i], u[i])
    m_c, m_r = kin.mass, tg.mass
    rg = (m_c * com + m_r * rr) / (m_c + m_r)
    Rr = cv.quat_to_matrix(columns(pc, "qr", XYZW))
    h_r = np.einsum("nij,nj->ni", Rr @ tg.inertia_body @ np.transpose(Rr, (0, 2, 1)), wr)
    h = h_c + m_c * np.cross(com - rg, vc) + h_r + m_r * np.cross(rr - rg, vr)
    t = pc["t"].to_numpy(float)
    return CaptureHistories(
        t - t[0],
        pc["phase"].to_numpy(int),
        columns(pc, "f"),
        columns(pc, "n"),
        joint_columns(pc, "tau", n),
        joint_columns(pc, "dtheta", n),
        columns(pc, "w0"),
        wr,
        columns(pc, "wcomb"),
        m_c * vc + m_r * vr,
        h,
        h_r,
        float(np.max(np.linalg.norm(com - rc, axis=1))),
    )


def capture_numbers(sol: Solve, C: CaptureHistories) -> list[tuple[str, Any]]:
    """(quantity, value): the summary's post-capture figures next to the same recomputed from the file."""
    pc = sol.summary.post_capture
    lim = np.asarray(sol.summary.limits.joint_torque_max, float)
    dec = C.phase == 0
    i = C.end_of_deceleration
    rows: list[tuple[str, Any]] = [
        ("post-capture: grasp model", pc.model if pc else None),
        ("post-capture: start", pc.start if pc else None),
    ]
    for what, unit, summ, rec in (
        ("peak grasp force", "N", pc.grasp_force_peak if pc else None, float(np.linalg.norm(C.force, axis=1).max())),
        ("peak grasp torque", "N m", pc.grasp_torque_peak if pc else None, float(np.linalg.norm(C.torque, axis=1).max())),
        (
            "peak joint torque / limit, deceleration",
            "-",
            pc.joint_torque_limit_ratio if pc else None,
            float((np.abs(C.tau[dec]) / lim).max()),
        ),
        (
            "combined rate after the deceleration",
            "deg/s",
            pc.combined_rate_deg_s if pc else None,
            float(np.linalg.norm(C.wcomb[i]) * RAD2DEG),
        ),
    ):
        rows += [(f"post-capture: {what} [{unit}] (summary)", summ), (f"post-capture: {what} [{unit}] (post_capture.parquet)", rec)]
    rows += [
        ("post-capture: target rate at closure [deg/s]", float(np.linalg.norm(C.wr[0]) * RAD2DEG)),
        ("post-capture: target rate after the deceleration [deg/s]", float(np.linalg.norm(C.wr[i]) * RAD2DEG)),
        (
            "post-capture: max |h(t) - h(closure)| [N m s] (recomputed: Pinocchio + target)",
            float(np.linalg.norm(C.h - C.h[0], axis=1).max()),
        ),
        ("post-capture: |h| at closure [N m s] (recomputed)", float(np.linalg.norm(C.h[0]))),
        ("post-capture: target's |h_r| at closure [N m s] (recomputed)", float(np.linalg.norm(C.h_r[0]))),
        ("post-capture: max |p(t) - p(closure)| [N s] (recomputed)", float(np.linalg.norm(C.p - C.p[0], axis=1).max())),
        ("post-capture: max |CoM(Pinocchio) - rc| [m]", C.rc_pin_error),
    ]
    return rows


def _phases(ax: Any, C: CaptureHistories) -> None:
    end = C.s[C.end_of_deceleration]
    ax.axvspan(0.0, end, color="0.92", zorder=0)
    ax.axvline(end, color="0.5", linewidth=0.8, linestyle=":")


def fig_capture(sol: Solve, C: CaptureHistories, path: Path) -> Path:
    """Grasp force and torque (closing transient and deceleration load), joint rates, joint torques against their
    limits, the angular velocities of base, target and combined body, and the recomputed momenta's drift."""
    lim = sol.summary.limits.joint_torque_max
    with style():
        colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
        fig, axes = plt.subplots(3, 2, figsize=(12.5, 10.5), sharex=True)
        for ax, v, name, unit in (
            (axes[0][0], C.force, "grasp force on the target", "N"),
            (axes[0][1], C.torque, "grasp torque on the target", "N m"),
        ):
            ax.plot(C.s, np.clip(np.linalg.norm(v, axis=1), 1e-12, None), color="black", label="norm")
            ax.set_yscale("log")
            ax.set_ylabel(f"|{name.split()[1]}| [{unit}]")
            ax.set_title(f"{name.capitalize()} (closing transient, then the deceleration load)", fontsize=10)
        ax = axes[1][0]
        for j in range(sol.n):
            ax.plot(C.s, C.dtheta[:, j] * RAD2DEG, color=colors[j % len(colors)], label=f"$\\dot\\theta_{j + 1}$")
        ax.set_ylabel("joint rate [deg/s]")
        ax.set_title("Joint rates: prescribed deceleration to rest, then held", fontsize=10)
        ax = axes[1][1]
        for j in range(sol.n):
            ax.plot(C.s, C.tau[:, j], color=colors[j % len(colors)], label=f"$\\tau_{j + 1}$")
            limit_lines(ax, -lim[j], lim[j], color=colors[j % len(colors)], label=None)
        ax.set_ylabel("joint torque [N m]")
        ax.set_title("Joint torques (dashed: limits)", fontsize=10)
        peak, top = float(np.abs(C.tau).max()), max(lim)
        ax.set_ylim(-1.15 * max(peak, top), 1.15 * max(peak, top))
        if peak > 5 * top:  # a closing transient far over the limits: keep the limits readable
            ax.set_yscale("symlog", linthresh=min(lim))
        ax = axes[2][0]
        for v, lab, col in ((C.w0, "chaser base", colors[0]), (C.wr, "target", colors[1]), (C.wcomb, "combined body", "black")):
            ax.plot(C.s, np.linalg.norm(v, axis=1) * RAD2DEG, color=col, label=lab)
        ax.set_ylabel("|angular velocity| [deg/s]")
        ax.set_title("Angular velocities through grasp, deceleration and drift", fontsize=10)
        ax = axes[2][1]
        dh = np.linalg.norm(C.h - C.h[0], axis=1)
        dp = np.linalg.norm(C.p - C.p[0], axis=1)
        ax.plot(C.s, np.clip(dh, 1e-16, None), color=colors[0], label="|h(t) - h(closure)| [N m s]")
        ax.plot(C.s, np.clip(dp, 1e-16, None), color=colors[1], label="|p(t) - p(closure)| [N s]")
        ax.set_yscale("log")
        ax.set_ylim(bottom=max(1e-16, 1e-4 * float(max(dh.max(), dp.max(), 1e-16))))
        ax.set_ylabel("change of the total momenta")
        ax.set_title(
            f"Total momenta recomputed from the states (target's |h_r| {np.linalg.norm(C.h_r[0]):.3g} N m s at closure)", fontsize=10
        )
        for ax in axes.ravel():
            _phases(ax, C)
            ax.legend(loc="best", fontsize=8)
        for ax in axes[-1]:
            ax.set_xlabel("time since the gripper closed [s]  (shaded: deceleration; then drift)")
        pc = sol.summary.post_capture
        fig.suptitle(
            "Capture: grasp, deceleration and drift" + (f" (start: {pc.start}; {pc.model.split(',')[0]})" if pc else ""), fontsize=11
        )
        fig.tight_layout()
        return save_figure(fig, path)
