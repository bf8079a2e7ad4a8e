"""``capdet-mc show``: pictures of one maneuver from the folder written by ``capdet-mc solve --out``.

Reads DIR/summary.json, DIR/trajectory.parquet and DIR/chaser.urdf only (no guidance code), and
writes:

* ``show_3d.png``: the chaser CoM path around the tumbling target (its boxes at a few instants),
  the grapple fixture path, the end-effector path, the keep-out sphere and the chaser at capture;
* ``show_controls.png``: force, base torque, joint torques, joint angles and rates against limits;
* ``show_attitude.png``: base attitude (quaternion) and angular velocity, target rate;
* ``show_momentum.png``: angular momenta of the chaser (about its CoM), of the target and of the
  combined system (eq. 14), which a capture-and-detumble maneuver brings to zero at t_f;
* ``show.gif`` (and ``show.mp4`` where ffmpeg exists): an animation of the maneuver;
* ``show.md``: the figures and the numbers behind them.

Conventions (issue 2): SI units, inertial frame, quaternions scalar-last body-to-inertial; the
paper's velocity u = [v0; w0; dtheta] is inertial and Pinocchio's free-flyer velocity is local,
v = [R^T v0; R^T w0; dtheta].
"""

from __future__ import annotations

import json
import math
import shutil
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from ..config import ConfigError  # noqa: E402
from .figures import style  # noqa: E402

RAD2DEG = 180.0 / math.pi
_BOX_FACES = [(0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5)]
_SIGNS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)


# --------------------------------------------------------------------------- loading
@dataclass
class Solve:
    """One solve folder: summary, trajectory and (optionally) the chaser URDF."""

    path: Path
    summary: dict[str, Any]
    traj: pd.DataFrame
    urdf: Path | None
    n: int
    notes: list[str] = field(default_factory=list)

    def cols(self, prefix: str, names: tuple[str, ...] = ("x", "y", "z")) -> np.ndarray:
        return self.traj[[f"{prefix}_{c}" for c in names]].to_numpy(float)

    def joints(self, prefix: str) -> np.ndarray:
        return self.traj[[f"{prefix}_{i}" for i in range(1, self.n + 1)]].to_numpy(float)

    @property
    def t(self) -> np.ndarray:
        return self.traj["t"].to_numpy(float)


REQUIRED = [
    "t",
    "r0_x",
    "r0_y",
    "r0_z",
    "q0_x",
    "q0_y",
    "q0_z",
    "q0_w",
    "rc_x",
    "rc_y",
    "rc_z",
    "qr_x",
    "qr_y",
    "qr_z",
    "qr_w",
]


def load_solve(solve_dir: str | Path) -> Solve:
    """Read a ``solve --out`` folder; one-line ConfigError when it is not one."""
    root = Path(solve_dir)
    if not root.is_dir():
        raise ConfigError(f"{root}: no such solve folder (expected the --out folder of 'capdet-mc solve')")
    sp, tp = root / "summary.json", root / "trajectory.parquet"
    if not sp.is_file():
        raise ConfigError(f"{root}: no summary.json (expected the --out folder of 'capdet-mc solve')")
    try:
        summary = json.loads(sp.read_text())
    except (OSError, ValueError) as e:
        raise ConfigError(f"{sp}: not valid JSON ({e})") from None
    if not isinstance(summary, dict):
        raise ConfigError(f"{sp}: expected a JSON object")
    if not tp.is_file():
        status = summary.get("status", "?")
        raise ConfigError(f"{root}: no trajectory.parquet (solve status '{status}': nothing to show)")
    try:
        traj = pd.read_parquet(tp)
    except Exception as e:  # noqa: BLE001 - any unreadable file is one line
        raise ConfigError(f"{tp}: unreadable Parquet file ({type(e).__name__})") from None
    missing = [c for c in REQUIRED if c not in traj]
    if missing:
        raise ConfigError(f"{tp}: missing trajectory columns {', '.join(missing[:6])}")
    if len(traj) < 2:
        raise ConfigError(f"{tp}: fewer than two trajectory rows")
    traj = traj.sort_values("t").reset_index(drop=True)
    n = 0
    while f"theta_{n + 1}" in traj:
        n += 1
    urdf = root / "chaser.urdf"
    notes = []
    if not urdf.is_file():
        notes.append("no chaser.urdf: the chaser's angular momentum and its drawing are left out")
    return Solve(root, summary, traj, urdf if urdf.is_file() else None, n, notes)


# --------------------------------------------------------------------------- geometry
def quat_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices [..., 3, 3] of scalar-last (x, y, z, w) body-to-inertial quaternions."""
    q = np.asarray(q, float)
    return Rotation.from_quat(q.reshape(-1, 4)).as_matrix().reshape(q.shape[:-1] + (3, 3))


def _target(summary: dict[str, Any]) -> dict[str, Any]:
    tg = summary.get("target") or {}
    boxes = ((tg.get("shape") or {}).get("boxes")) or []
    return {
        "mass": float(tg.get("mass", math.nan)),
        "inertia": np.asarray(tg.get("inertia_body", np.full((3, 3), np.nan)), float).reshape(3, 3),
        "position": np.asarray(tg.get("position", [0.0, 0.0, 0.0]), float),
        "grapple": np.asarray(tg.get("grapple_point_body", [0.0, 0.0, 0.0]), float),
        "axis": np.asarray(tg.get("grapple_axis_body", [0.0, 0.0, 1.0]), float),
        "boxes": boxes,
    }


def box_vertices(center: Any, half: Any, orientation: Any = (0, 0, 0, 1)) -> np.ndarray:
    """The 8 vertices [8, 3] of a box in its parent frame."""
    R = quat_matrix(np.asarray(orientation if orientation is not None else (0, 0, 0, 1), float))
    return np.asarray(center, float) + (_SIGNS * np.asarray(half, float)) @ R.T


def target_faces(tg: dict[str, Any], q: np.ndarray) -> list[np.ndarray]:
    """Inertial quads of every target box at attitude q."""
    R = quat_matrix(q)
    faces = []
    for b in tg["boxes"]:
        v = box_vertices(b["center"], b["half_extents"], b.get("orientation")) @ R.T + tg["position"]
        faces += [v[list(f)] for f in _BOX_FACES]
    return faces


class ChaserKinematics:
    """Pinocchio on DIR/chaser.urdf with a free-flyer root: link points, box visuals, momentum."""

    def __init__(self, urdf: Path, ee_link: str | None) -> None:
        import pinocchio as pin

        self.pin = pin
        try:
            self.model = pin.buildModelFromUrdf(str(urdf), pin.JointModelFreeFlyer())
        except Exception as e:  # noqa: BLE001
            raise ConfigError(f"{urdf}: not a valid URDF ({type(e).__name__})") from None
        self.model.gravity = pin.Motion.Zero()
        self.data = self.model.createData()
        self.mass = float(pin.computeTotalMass(self.model))
        frames = self.model.frames
        bodies = [i for i, f in enumerate(frames) if f.type == pin.FrameType.BODY]
        self.segments: list[tuple[int, int]] = []
        for i in bodies:
            pj = frames[i].parentFrame
            if pj <= 0 or pj >= len(frames):
                continue
            parent_body = frames[pj].parentFrame
            if 0 < parent_body < len(frames) and frames[parent_body].type == pin.FrameType.BODY and parent_body != i:
                self.segments.append((parent_body, i))
        self.ee = self.model.getFrameId(ee_link) if ee_link and self.model.existFrame(ee_link) else bodies[-1]
        self.boxes: list[tuple[int, np.ndarray]] = []  # (body frame, vertices in that frame)
        try:
            root = ET.parse(urdf).getroot()
            for link in root.iter("link"):
                for vis in link.iter("visual"):
                    box = vis.find("geometry/box")
                    if box is None or not self.model.existFrame(link.get("name", "")):
                        continue
                    size = np.array([float(x) for x in box.get("size", "0 0 0").split()])
                    org = vis.find("origin")
                    xyz = np.array(
                        [float(x) for x in (org.get("xyz", "0 0 0") if org is not None else "0 0 0").split()]
                    )
                    rpy = [float(x) for x in (org.get("rpy", "0 0 0") if org is not None else "0 0 0").split()]
                    R = Rotation.from_euler("xyz", rpy).as_matrix()
                    v = xyz + (_SIGNS * size / 2) @ R.T
                    self.boxes.append((self.model.getFrameId(link.get("name")), v))
        except (ET.ParseError, ValueError):
            pass

    def q(self, r0: np.ndarray, q0: np.ndarray, theta: np.ndarray) -> np.ndarray:
        return np.concatenate([r0, q0 / np.linalg.norm(q0), theta])

    def place(self, r0: np.ndarray, q0: np.ndarray, theta: np.ndarray) -> None:
        pin = self.pin
        pin.framesForwardKinematics(self.model, self.data, self.q(r0, q0, theta))

    def skeleton(self) -> list[np.ndarray]:
        """Segments [2, 3] between consecutive link frames (after :meth:`place`)."""
        P = self.data.oMf
        return [np.vstack([P[a].translation, P[b].translation]) for a, b in self.segments]

    def box_faces(self) -> list[np.ndarray]:
        faces = []
        for fid, v in self.boxes:
            M = self.data.oMf[fid]
            w = v @ M.rotation.T + M.translation
            faces += [w[list(f)] for f in _BOX_FACES]
        return faces

    def ee_position(self) -> np.ndarray:
        return self.data.oMf[self.ee].translation.copy()

    def momentum(
        self, r0: np.ndarray, q0: np.ndarray, theta: np.ndarray, v0: np.ndarray, w0: np.ndarray, dtheta: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(h_c about the chaser CoM, CoM position, CoM velocity), inertial, from the paper's u."""
        pin = self.pin
        R = quat_matrix(q0)
        v = np.concatenate([R.T @ v0, R.T @ w0, dtheta])
        q = self.q(r0, q0, theta)
        hg = pin.computeCentroidalMomentum(self.model, self.data, q, v)
        com = self.data.com[0].copy()
        return np.array(hg.angular), com, np.array(hg.linear) / self.mass


# --------------------------------------------------------------------------- derived histories
@dataclass
class Histories:
    t: np.ndarray
    h_r: np.ndarray
    h_c: np.ndarray | None
    h_comb: np.ndarray | None
    rc: np.ndarray
    vc: np.ndarray
    ee: np.ndarray | None
    grapple: np.ndarray
    rc_pin_error: float | None
    h_rel: np.ndarray | None = None  # mu (r_c - r_r) x (rc_dot - rr_dot), the relative-motion term of eq. 14


def histories(sol: Solve, kin: ChaserKinematics | None) -> Histories:
    tg = _target(sol.summary)
    t = sol.t
    qr = sol.cols("qr", ("x", "y", "z", "w"))
    Rr = quat_matrix(qr)
    wr = sol.cols("wr") if all(f"wr_{c}" in sol.traj for c in "xyz") else np.zeros((len(t), 3))
    I_in = Rr @ tg["inertia"] @ np.transpose(Rr, (0, 2, 1))
    h_r = np.einsum("nij,nj->ni", I_in, wr)
    rc = sol.cols("rc")
    vc = sol.cols("vc") if all(f"vc_{c}" in sol.traj for c in "xyz") else np.gradient(rc, t, axis=0)
    grapple = np.einsum("nij,j->ni", Rr, tg["grapple"]) + tg["position"]
    h_c = h_comb = ee = None
    err = None
    have_u = all(f"{p}_{c}" in sol.traj for p in ("v0", "w0") for c in "xyz") and all(
        f"dtheta_{i}" in sol.traj for i in range(1, sol.n + 1)
    )
    if kin is not None and sol.n > 0:
        r0, q0, th = sol.cols("r0"), sol.cols("q0", ("x", "y", "z", "w")), sol.joints("theta")
        ee = np.zeros((len(t), 3))
        for i in range(len(t)):
            kin.place(r0[i], q0[i], th[i])
            ee[i] = kin.ee_position()
        if have_u:
            v0, w0, dth = sol.cols("v0"), sol.cols("w0"), sol.joints("dtheta")
            h_c = np.zeros((len(t), 3))
            com = np.zeros((len(t), 3))
            for i in range(len(t)):
                h_c[i], com[i], _ = kin.momentum(r0[i], q0[i], th[i], v0[i], w0[i], dth[i])
            err = float(np.max(np.linalg.norm(com - rc, axis=1)))
            m_c, m_r = kin.mass, tg["mass"]
            mu = m_c * m_r / (m_c + m_r) if np.isfinite(m_r) else m_c
            # eq. 14, target CoM at rest: h_comb = h_r + h_c + mu (r_c - r_r) x (rc_dot - rr_dot)
            h_rel = mu * np.cross(rc - tg["position"], vc)
            h_comb = h_r + h_c + h_rel
            return Histories(t, h_r, h_c, h_comb, rc, vc, ee, grapple, err, h_rel)
    return Histories(t, h_r, h_c, h_comb, rc, vc, ee, grapple, err)


# --------------------------------------------------------------------------- figures
def _equal_3d(ax: Any, pts: np.ndarray, pad: float = 0.5) -> None:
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
    return (a + b) / 2, float(max(2.2, 0.5 * np.linalg.norm(a - b) + 1.6))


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


def _clip(pts: np.ndarray, c: np.ndarray, r: float) -> np.ndarray:
    """Points outside the cube of half-size r about c set to NaN (3-D axes do not clip lines)."""
    out = pts.copy()
    out[np.any(np.abs(pts - c) > r, axis=1)] = np.nan
    return out


def _draw_scene(
    ax: Any, sol: Solve, H: Histories, kin: ChaserKinematics | None, instants: list[int], zoom: bool = False
) -> None:
    tg = _target(sol.summary)
    if zoom:
        c, r = _zoom_box(H)
        clip = lambda a: _clip(a, c, r)  # noqa: E731
    else:
        clip = lambda a: a  # noqa: E731
    kw = {"axlim_clip": True} if zoom and _HAS_AXLIM_CLIP else {}
    qr = sol.cols("qr", ("x", "y", "z", "w"))
    cmap = plt.get_cmap("Greys")
    for j, i in enumerate(instants):
        last = j == len(instants) - 1
        if last:  # the target at capture, filled; earlier instants as light outlines
            pc = Poly3DCollection(
                target_faces(tg, qr[i]), facecolor=cmap(0.45), edgecolor="0.2", linewidths=0.3, alpha=0.55
            )
        else:
            shade = 0.75 - 0.35 * j / max(1, len(instants) - 1)
            pc = Poly3DCollection(
                target_faces(tg, qr[i]),
                facecolor=(0.6, 0.6, 0.6, 0.05),
                edgecolor=(shade, shade, shade, 0.8),
                linewidths=0.5,
            )
        ax.add_collection3d(pc, **kw)
    ax.plot(*clip(H.rc).T, color="#1f77b4", lw=1.8, label="chaser CoM path", zorder=4)
    if not zoom:
        ax.scatter(*H.rc[0], color="#1f77b4", s=20, marker="o", zorder=4)
    ax.plot(*clip(H.grapple).T, color="#d62728", lw=1.4, label="grapple fixture path", zorder=4)
    if H.ee is not None:
        ax.plot(*clip(H.ee).T, color="#2ca02c", lw=1.0, ls="--", label="end-effector path", zorder=4)
    ko = sol.traj["ko_radius"].to_numpy(float) if "ko_radius" in sol.traj else None
    if ko is not None and np.isfinite(ko[-1]):
        _sphere(ax, H.rc[-1], float(ko[-1]), color="#9467bd", linewidth=0.35, alpha=0.45)
        ax.plot([], [], color="#9467bd", lw=0.8, label=f"keep-out sphere at capture (R = {ko[-1]:.2f} m)")
    if kin is not None and sol.n > 0:
        kin.place(sol.cols("r0")[-1], sol.cols("q0", ("x", "y", "z", "w"))[-1], sol.joints("theta")[-1])
        ax.add_collection3d(
            Poly3DCollection(kin.box_faces(), facecolor="#aec7e8", edgecolor="#1f3b73", linewidths=0.4, alpha=0.6)
        )
        for s in kin.skeleton():
            ax.plot(*s.T, color="#1f3b73", lw=2.6, zorder=5)
        ax.plot([], [], color="#1f3b73", lw=2.2, label="chaser at capture")


def fig_3d(sol: Solve, H: Histories, kin: ChaserKinematics | None, path: Path) -> Path:
    n = len(H.t)
    instants = sorted({0, n // 3, (2 * n) // 3, n - 1})
    with style():
        fig = plt.figure(figsize=(13, 6.2))
        for k, zoom in enumerate((False, True)):
            ax = fig.add_subplot(1, 2, k + 1, projection="3d")
            ax.computed_zorder = False
            _draw_scene(ax, sol, H, kin, instants if not zoom else [n - 1], zoom=zoom)
            tg = _target(sol.summary)
            if zoom:
                c, r = _zoom_box(H)
                pts = np.vstack([c + r, c - r])
                ax.set_title("Close-up at capture (t = t_f), seen across the capture line")
            else:
                pts = np.vstack([H.rc, H.grapple, tg["position"][None] + 3.0, tg["position"][None] - 3.0])
                ax.set_title(f"Chaser CoM path; target drawn at t = {', '.join(f'{H.t[i]:.0f}' for i in instants)} s")
                ax.legend(loc="upper left", fontsize=8)
            _equal_3d(ax, pts, pad=0.0 if zoom else 0.3)
            if zoom:
                ax.view_init(*_side_view(H))
            else:
                ax.view_init(elev=22, azim=-60)
        s = sol.summary
        fig.suptitle(
            f"{s.get('maneuver', '?')} / {s.get('strategy', '?')}: status {s.get('status', '?')}, "
            f"t_f = {float(s.get('t_f', math.nan)):g} s, rate {float(s.get('rate_deg_s', math.nan)):g} deg/s",
            fontsize=12,
        )
        fig.tight_layout()
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path)
        plt.close(fig)
    return path


def _limit_lines(
    ax: Any, lo: float | None, hi: float | None, color: str = "black", label: str | None = "limit"
) -> None:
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
    lim = sol.summary.get("limits") or {}
    t_ps = sol.summary.get("t_ps")
    n = sol.n
    jt = _as_list(lim.get("joint_torque_max"), n)
    jmin, jmax = _as_list(lim.get("joint_min"), n), _as_list(lim.get("joint_max"), n)
    colors = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2"]
    with style():
        fig, axes = plt.subplots(3, 2, figsize=(12, 9.5), sharex=True)
        ax = axes[0][0]
        if all(f"f0_{c}" in sol.traj for c in "xyz"):
            f = sol.cols("f0")
            for k, c in enumerate("xyz"):
                ax.plot(t, f[:, k], lw=1.0, color=colors[k], label=f"$f_{{0,{c}}}$")
            ax.plot(t, np.linalg.norm(f, axis=1), color="black", lw=1.6, label=r"$|f_0|$")
            fm = lim.get("force_max")
            _limit_lines(ax, None, fm)
        ax.set_ylabel("force at base CoM [N]")
        ax.set_title("Force (Step 1)")
        ax = axes[0][1]
        if all(f"n0_{c}" in sol.traj for c in "xyz"):
            nn = sol.cols("n0")
            for k, c in enumerate("xyz"):
                ax.plot(t, nn[:, k], lw=1.0, color=colors[k], label=f"$n_{{0,{c}}}$")
            ax.plot(t, np.linalg.norm(nn, axis=1), color="black", lw=1.6, label=r"$|n_0|$")
            _limit_lines(ax, None, lim.get("base_torque_max"))
        ax.set_ylabel("base torque [N m]")
        ax.set_title("Base torque (Step 2; zero in the pre-set period)")
        ax = axes[1][0]
        for i in range(n):
            if f"tau_{i + 1}" in sol.traj:
                ax.plot(t, sol.traj[f"tau_{i + 1}"], color=colors[i % 7], label=f"$\\tau_{i + 1}$")
        lims = {v for v in jt if v is not None}
        if len(lims) == 1:
            v = lims.pop()
            _limit_lines(ax, -v, v)
        else:
            for i, v in enumerate(jt):
                if v is not None:
                    _limit_lines(ax, -v, v, color=colors[i % 7], label=None)
        ax.set_ylabel("joint torque [N m]")
        ax.set_title("Joint torques")
        ax = axes[1][1]
        th = sol.joints("theta") if n else np.zeros((len(t), 0))
        for i in range(n):
            ax.plot(t, th[:, i] * RAD2DEG, color=colors[i % 7], label=f"$\\theta_{i + 1}$")
            for j, v in enumerate((jmin[i], jmax[i])):
                if v is not None and np.isfinite(v):
                    ax.axhline(
                        v * RAD2DEG,
                        color=colors[i % 7],
                        ls="--",
                        lw=0.9,
                        alpha=0.8,
                        label=f"limits $\\theta_{i + 1}$" if j == 0 else None,
                    )
        ax.set_ylabel("joint angle [deg]")
        ax.set_title("Joint angles (continuous joints may wrap)")
        ax = axes[2][0]
        if n and all(f"dtheta_{i}" in sol.traj for i in range(1, n + 1)):
            dth = sol.joints("dtheta")
            for i in range(n):
                ax.plot(t, dth[:, i] * RAD2DEG, color=colors[i % 7], label=f"$\\dot\\theta_{i + 1}$")
        ax.set_ylabel("joint rate [deg/s]")
        ax.set_title("Joint rates")
        ax = axes[2][1]
        if "ko_radius" in sol.traj:
            ax.plot(t, sol.traj["ko_radius"], color="#9467bd", label="keep-out radius")
        tg = _target(sol.summary)
        dist = np.linalg.norm(sol.cols("rc") - tg["position"], axis=1)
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
        q0 = sol.cols("q0", ("x", "y", "z", "w"))
        for k, c in enumerate("xyzw"):
            axes[0].plot(t, q0[:, k], label=f"$q_{{0,{c}}}$")
        axes[0].set_ylabel("base attitude quaternion [-]")
        axes[0].set_title("Base attitude (body to inertial, scalar last)")
        if all(f"w0_{c}" in sol.traj for c in "xyz"):
            w0 = sol.cols("w0") * RAD2DEG
            for k, c in enumerate("xyz"):
                axes[1].plot(t, w0[:, k], label=f"$\\omega_{{0,{c}}}$")
            axes[1].plot(t, np.linalg.norm(w0, axis=1), color="black", label=r"$|\omega_0|$")
        if all(f"wr_{c}" in sol.traj for c in "xyz"):
            axes[1].plot(
                t,
                np.linalg.norm(sol.cols("wr"), axis=1) * RAD2DEG,
                color="#d62728",
                ls="--",
                label=r"target $|\omega_r|$",
            )
        axes[1].set_ylabel("angular velocity (inertial) [deg/s]")
        axes[1].set_title("Base and target angular velocity")
        for a in axes:
            _preset(a, sol.summary.get("t_ps"))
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
        if H.h_c is not None:
            ax.plot(t, np.linalg.norm(H.h_c, axis=1), color="#1f77b4", label=r"chaser $|h_c|$ (about its CoM)")
        if H.h_rel is not None:
            ax.plot(
                t,
                np.linalg.norm(H.h_rel, axis=1),
                color="#2ca02c",
                ls="--",
                label=r"relative motion $|\mu\,(r_c - r_r) \times \dot r_c|$",
            )
        if H.h_comb is not None:
            ax.plot(t, np.linalg.norm(H.h_comb, axis=1), color="black", lw=2, label=r"combined $|h_{comb}|$ (eq. 14)")
        ax.set_ylabel("angular momentum [N m s]")
        ax.set_title("Angular momenta about each body's CoM and of the combined system")
        ax = axes[1]
        if H.h_comb is not None:
            for k, c in enumerate("xyz"):
                ax.plot(t, H.h_comb[:, k], label=f"$h_{{comb,{c}}}$")
            hf = float(np.linalg.norm(H.h_comb[-1]))
            ax.set_title(f"Combined system, components; $|h_{{comb}}(t_f)|$ = {hf:.2e} N m s")
        else:
            ax.text(0.5, 0.5, "needs chaser.urdf and the v0, w0, dtheta columns", transform=ax.transAxes, ha="center")
            ax.set_title("Combined system")
        ax.set_ylabel("angular momentum (inertial) [N m s]")
        for a in axes:
            _preset(a, sol.summary.get("t_ps"))
            a.set_xlabel("time since maneuver start [s]")
            if a.get_legend_handles_labels()[0]:
                a.legend(loc="best", fontsize=8)
        fig.tight_layout()
        fig.savefig(path)
        plt.close(fig)
    return path


# --------------------------------------------------------------------------- animation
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
        "q0": nlerp(sol.cols("q0", ("x", "y", "z", "w"))),
        "qr": nlerp(sol.cols("qr", ("x", "y", "z", "w"))),
        "rc": lin(sol.cols("rc")),
    }
    out["theta"] = lin(sol.joints("theta")) if sol.n else np.zeros((len(times), 0))
    return out


def animate(
    sol: Solve, H: Histories, kin: ChaserKinematics | None, out_dir: Path, seconds: float = 10.0, fps: int = 10
) -> list[Path]:
    """GIF (and MP4 where ffmpeg exists) of the maneuver, ``seconds`` long."""
    from matplotlib import animation

    n_frames = max(2, int(round(seconds * fps)))
    times = np.linspace(H.t[0], H.t[-1], n_frames)
    S = _interp_state(sol, times)
    tg = _target(sol.summary)
    grapple = np.einsum("nij,j->ni", quat_matrix(S["qr"]), tg["grapple"]) + tg["position"]
    with style(), plt.rc_context({"savefig.bbox": "standard"}):
        fig = plt.figure(figsize=(6.0, 5.0), dpi=80)
        ax = fig.add_subplot(111, projection="3d")
        ax.computed_zorder = False
        fig.subplots_adjust(left=0.0, right=0.95, bottom=0.02, top=0.93)
        ax.view_init(elev=22, azim=-60)
        # a camera that follows the approach: the box holds the target and the chaser at every frame
        p_t = tg["position"]
        centres = (S["rc"] + p_t) / 2
        radii = np.maximum(4.2, np.linalg.norm(S["rc"] - p_t, axis=1) / 2 + 2.6)

        def frame_box(i: int) -> None:
            _equal_3d(ax, np.vstack([centres[i] + radii[i], centres[i] - radii[i]]), pad=0.0)
            ax.grid(False)  # keeps the GIF small: fewer pixels change from frame to frame

        frame_box(0)
        target_pc = Poly3DCollection(
            target_faces(tg, S["qr"][0]), facecolor="0.65", edgecolor="0.2", linewidths=0.3, alpha=0.6
        )
        ax.add_collection3d(target_pc)
        chaser_pc = None
        seg_lines = []
        if kin is not None and sol.n:
            kin.place(S["r0"][0], S["q0"][0], S["theta"][0])
            chaser_pc = Poly3DCollection(
                kin.box_faces(), facecolor="#aec7e8", edgecolor="#1f3b73", linewidths=0.4, alpha=0.7
            )
            ax.add_collection3d(chaser_pc)
            seg_lines = [ax.plot(*s.T, color="#1f3b73", lw=2.4, zorder=5)[0] for s in kin.skeleton()]
        (trail,) = ax.plot([], [], [], color="#1f77b4", lw=1.4, label="chaser CoM")
        (gtrail,) = ax.plot([], [], [], color="#d62728", lw=1.0, label="grapple fixture")
        ax.legend(loc="upper left", fontsize=7)
        title = ax.set_title("")
        t_ps = sol.summary.get("t_ps")

        def update(i: int) -> list[Any]:
            target_pc.set_verts(target_faces(tg, S["qr"][i]))
            if chaser_pc is not None:
                kin.place(S["r0"][i], S["q0"][i], S["theta"][i])
                chaser_pc.set_verts(kin.box_faces())
                for line, s in zip(seg_lines, kin.skeleton(), strict=True):
                    line.set_data_3d(s[:, 0], s[:, 1], s[:, 2])
            frame_box(i)
            tr = _clip(S["rc"][: i + 1], centres[i], radii[i])
            gt = _clip(grapple[: i + 1], centres[i], radii[i])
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


# --------------------------------------------------------------------------- entry point
def _md(text: str) -> str:
    return str(text).replace("|", "\\|")


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}" if v == 0 or 1e-3 <= abs(v) < 1e5 else f"{v:.3e}"
    return str(v)


def show(sol: Solve, out: Path, *, animation: bool = True, seconds: float = 10.0) -> list[Path]:
    """Write every figure (and the animation) of one maneuver into ``out``; returns the paths."""
    out.mkdir(parents=True, exist_ok=True)
    kin = ChaserKinematics(sol.urdf, sol.summary.get("end_effector_link")) if sol.urdf is not None else None
    H = histories(sol, kin)
    written = [
        fig_3d(sol, H, kin, out / "show_3d.png"),
        fig_controls(sol, out / "show_controls.png"),
        fig_attitude(sol, out / "show_attitude.png"),
        fig_momentum(sol, H, out / "show_momentum.png"),
    ]
    if animation:
        written += animate(sol, H, kin, out, seconds=seconds)
    s = sol.summary
    cap = s.get("capture") or {}
    rows = [
        ("status", s.get("status")),
        ("maneuver", s.get("maneuver")),
        ("strategy", s.get("strategy")),
        ("terminal_velocity", s.get("terminal_velocity")),
        ("backend", s.get("backend")),
        ("rate_deg_s", s.get("rate_deg_s")),
        ("t_start [s]", s.get("t_start")),
        ("t_f [s]", s.get("t_f")),
        ("t_ps [s]", s.get("t_ps")),
        ("|h_r| [N m s] (summary)", cap.get("h_r_norm")),
        ("|h_r| [N m s] (recomputed from trajectory)", float(np.linalg.norm(H.h_r[-1]))),
        ("|h_comb| at t_f [N m s] (summary)", cap.get("h_comb_norm")),
    ]
    if H.h_comb is not None:
        rows.append(
            (
                "|h_comb| at t_f [N m s] (recomputed, eq. 14, Pinocchio on chaser.urdf)",
                float(np.linalg.norm(H.h_comb[-1])),
            )
        )
    if H.rc_pin_error is not None:
        rows.append(("max |CoM(Pinocchio) - rc| [m]", H.rc_pin_error))
    for k in ("contact_linear_mismatch", "contact_angular_mismatch", "u_m_f_norm"):
        rows.append((f"{k} (summary)", cap.get(k)))
    for k, v in (s.get("verification") or {}).items():
        if isinstance(v, int | float):
            rows.append((f"forward simulation: {k}", float(v)))
    for step in ("step1", "step2"):
        st = (s.get("steps") or {}).get(step) or {}
        rows.append(
            (
                f"{step}: status / iterations / cost",
                f"{st.get('status')} / {st.get('iterations')} / {_fmt(st.get('cost'))}",
            )
        )
    lines = [f"# Maneuver: {sol.path}", ""]
    if sol.notes:
        lines += [f"- {x}" for x in sol.notes] + [""]
    lines += ["| quantity | value |", "|---|---|"] + [f"| {_md(k)} | {_md(_fmt(v))} |" for k, v in rows] + [""]
    for p in written:
        if p.suffix in (".png", ".gif"):
            lines += [f"![{p.stem}]({p.name})", ""]
    md = out / "show.md"
    md.write_text("\n".join(lines))
    (out / "show_numbers.csv").write_text("quantity,value\n" + "\n".join(f'"{k}",{_fmt(v)}' for k, v in rows) + "\n")
    return written + [md]
