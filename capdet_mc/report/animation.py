"""The animation of ``capdet-mc show``: the chaser (Pinocchio's visual boxes and link skeleton) approaching
the tumbling target, a camera that follows the approach; GIF, and MP4 where ffmpeg exists."""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib import animation
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from .figures import style
from .kinematics import ChaserKinematics, Histories
from .maneuver import XYZW, Solve
from .maneuver_figures import clip_to_cube, equal_axes_3d


def _interp_state(sol: Solve, times: np.ndarray) -> dict[str, np.ndarray]:
    t = sol.t

    def lin(a: np.ndarray) -> np.ndarray:
        return np.stack([np.interp(times, t, a[:, k]) for k in range(a.shape[1])], axis=1)

    def nlerp(qs: np.ndarray) -> np.ndarray:
        qs = qs.copy()
        for i in range(1, len(qs)):  # same hemisphere as the previous node
            if np.dot(qs[i], qs[i - 1]) < 0:
                qs[i] = -qs[i]
        q = lin(qs)
        return q / np.linalg.norm(q, axis=1, keepdims=True)

    out = {
        "r0": lin(sol.cols("r0")),
        "q0": nlerp(sol.cols("q0", XYZW)),
        "qr": nlerp(sol.cols("qr", XYZW)),
        "rc": lin(sol.cols("rc")),
        "theta": lin(sol.joints("theta")),
    }
    return out


def animate(sol: Solve, H: Histories, kin: ChaserKinematics, out_dir: Path, seconds: float = 10.0, fps: int = 10) -> list[Path]:
    """GIF (and MP4 where ffmpeg exists) of the maneuver, ``seconds`` long."""
    n_frames = max(2, int(round(seconds * fps)))
    times = np.linspace(H.t[0], H.t[-1], n_frames)
    S = _interp_state(sol, times)
    tg = sol.target
    grapple = tg.grapple(S["qr"])
    with style(), plt.rc_context({"savefig.bbox": "standard"}):
        fig = plt.figure(figsize=(6.0, 5.0), dpi=80)
        ax = fig.add_subplot(111, projection="3d")
        ax.computed_zorder = False
        fig.subplots_adjust(left=0.0, right=0.95, bottom=0.02, top=0.93)
        ax.view_init(elev=22, azim=-60)
        # a camera that follows the approach: the box holds the target and the chaser at every frame
        p_t = tg.position
        centres = (S["rc"] + p_t) / 2
        radii = np.maximum(4.2, np.linalg.norm(S["rc"] - p_t, axis=1) / 2 + 2.6)

        def frame_box(i: int) -> None:
            equal_axes_3d(ax, np.vstack([centres[i] + radii[i], centres[i] - radii[i]]), pad=0.0)
            ax.grid(False)  # keeps the GIF small: fewer pixels change from frame to frame

        frame_box(0)
        target_pc = Poly3DCollection(tg.faces(S["qr"][0]), facecolor="0.65", edgecolor="0.2", linewidths=0.3, alpha=0.6)
        ax.add_collection3d(target_pc)
        kin.place(S["r0"][0], S["q0"][0], S["theta"][0])
        chaser_pc = Poly3DCollection(kin.box_faces(), facecolor="#aec7e8", edgecolor="#1f3b73", linewidths=0.4, alpha=0.7)
        ax.add_collection3d(chaser_pc)
        seg_lines = [ax.plot(*s.T, color="#1f3b73", lw=2.4, zorder=5)[0] for s in kin.skeleton()]
        (trail,) = ax.plot([], [], [], color="#1f77b4", lw=1.4, label="chaser CoM")
        (gtrail,) = ax.plot([], [], [], color="#d62728", lw=1.0, label="grapple fixture")
        ax.legend(loc="upper left", fontsize=7)
        title = ax.set_title("")
        t_ps = sol.summary.t_ps

        def update(i: int) -> list[Any]:
            target_pc.set_verts(tg.faces(S["qr"][i]))
            kin.place(S["r0"][i], S["q0"][i], S["theta"][i])
            chaser_pc.set_verts(kin.box_faces())
            for line, s in zip(seg_lines, kin.skeleton(), strict=True):
                line.set_data_3d(s[:, 0], s[:, 1], s[:, 2])
            frame_box(i)
            tr = clip_to_cube(S["rc"][: i + 1], centres[i], radii[i])
            gt = clip_to_cube(grapple[: i + 1], centres[i], radii[i])
            trail.set_data_3d(tr[:, 0], tr[:, 1], tr[:, 2])
            gtrail.set_data_3d(gt[:, 0], gt[:, 1], gt[:, 2])
            phase = "pre-set period" if t_ps is not None and times[i] >= float(t_ps) else "approach"
            title.set_text(f"t = {times[i]:5.1f} s of {times[-1]:.0f} s ({phase})")
            return [target_pc, trail, gtrail, title]

        anim = animation.FuncAnimation(fig, update, frames=n_frames, blit=False)
        written = []
        gif = out_dir / "show.gif"
        anim.save(gif, writer=animation.PillowWriter(fps=fps), dpi=80)
        written.append(gif)
        if shutil.which("ffmpeg"):
            mp4 = out_dir / "show.mp4"
            try:
                anim.save(mp4, writer=animation.FFMpegWriter(fps=fps, bitrate=900), dpi=100)
                written.append(mp4)
            except Exception:  # noqa: BLE001 - the GIF is enough
                pass
        plt.close(fig)
    return written
