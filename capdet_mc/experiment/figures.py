"""The experiment's figures from its files (telemetry.parquet, replans.parquet, experiment.json), as in Sec. 6.3:

* ``fig13_snapshots.png``: eight snapshots of a run on the table: the chaser CoM's path (bold), where the plans
  were delivered (filled circles), the capture trigger (triangle) and, when the post-capture phase was simulated,
  the start of the free drift (star); both vehicles drawn at the snapshot time;
* ``fig14_angular_velocity.png``: yaw rate of the chaser base and of the target over time, every run;
* ``fig15_velocity_joints.png``: (A) linear speed of both vehicles, (B) joint angles against the plan in force.
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

from .config import ExperimentConfig  # noqa: E402
from .planar import PlanarChaser, rot2  # noqa: E402
from .testbed import chaser_urdf  # noqa: E402

Array = NDArray[np.float64]
CHASER, TARGET = "#1f77b4", "#d62728"


def _square(center: Array, half: tuple[float, float], psi: float, offset: Array | None = None) -> Array:
    """Corners [5 x 2] (closed) of a rectangle with half sizes (along e1, e2), rotated by psi, shifted by offset (body)."""
    c = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1], [-1, -1]], float) * np.asarray(half)
    if offset is not None:
        c = c + offset
    return np.asarray(center) + c @ rot2(psi).T


def _draw_vehicles(ax: plt.Axes, row: pd.Series, model: PlanarChaser, data: object, cfg: ExperimentConfig) -> None:
    n = model.n
    q = np.array([row["x"], row["y"], row["psi"], *[row[f"theta_{j + 1}"] for j in range(n)]])
    _, _, joints = model.points(data, q)  # type: ignore[arg-type]
    base = _square(q[:2], (0.135, 0.135), float(q[2]))
    ax.plot(base[:, 0], base[:, 1], color=CHASER, lw=1.0)
    arm = np.vstack([q[:2] + rot2(float(q[2])) @ np.array([0.0, 0.135]), joints])
    ax.plot(arm[:, 0], arm[:, 1], color=CHASER, lw=1.5, marker="o", ms=2)
    t = cfg.target
    c, psi = np.array([row["tgt_x"], row["tgt_y"]]), float(row["tgt_psi"])
    bx, by = t.body_size
    L, w = t.panel_size
    for off, half in ((None, (bx / 2, by / 2)), (np.array([0.0, by / 2 + L / 2]), (w / 2, L / 2)),
                      (np.array([0.0, -(by / 2 + L / 2)]), (w / 2, L / 2))):
        poly = _square(c, half, psi, off)
        ax.plot(poly[:, 0], poly[:, 1], color=TARGET, lw=1.0)
    ax.plot(row["fix_x"], row["fix_y"], marker="x", color=TARGET, ms=4)


def fig13(tel: pd.DataFrame, rep: pd.DataFrame, doc: dict, cfg: ExperimentConfig, run: int, path: Path) -> Path:
    d = tel[tel["run"] == run]
    model = PlanarChaser.from_urdf(chaser_urdf(cfg), cfg.chaser.end_effector_link)
    data = model.new_data()
    times = np.linspace(d["t"].iloc[0], d["t"].iloc[-1], 8)
    fig, axes = plt.subplots(2, 4, figsize=(16, 8.4), sharex=True, sharey=True)
    delivered = rep[(rep["run"] == run) & (rep["used"].astype(bool))] if len(rep) else rep
    t_cap = next((r.get("capture_time") for r in doc["runs"] if r["run"] == run), None)
    trig = d.iloc[int(np.argmin(np.abs(d["t"].to_numpy() - t_cap)))] if t_cap is not None else None
    drift = d[d["phase"] == "drift"]
    size = cfg.table.size
    for ax, ts in zip(axes.ravel(), times, strict=True):
        upto = d[d["t"] <= ts + 1e-9]
        ax.plot([0, size, size, 0, 0], [0, 0, size, size, 0], color="0.6", lw=0.8)
        ax.plot(upto["com_x"], upto["com_y"], color=CHASER, lw=2.2)
        for tp in delivered["t"] if len(delivered) else []:
            if tp <= ts + 1e-9:
                r = d.iloc[int(np.argmin(np.abs(d["t"].to_numpy() - tp)))]
                ax.plot(r["com_x"], r["com_y"], "o", color=CHASER, ms=6)
        if trig is not None and ts >= float(trig["t"]) - 1e-9:
            ax.plot(trig["com_x"], trig["com_y"], "^", color="k", ms=7, mfc="none")
        if len(drift) and ts >= drift["t"].iloc[0] - 1e-9:
            ax.plot(drift["com_x"].iloc[0], drift["com_y"].iloc[0], "*", color="k", ms=9)
        _draw_vehicles(ax, upto.iloc[-1], model, data, cfg)
        ax.set_title(f"t = {ts:.1f} s")
        ax.set_aspect("equal")
        ax.set_xlim(-0.3, size + 0.3)
        ax.set_ylim(-0.3, size + 0.3)
    for ax in axes[1]:
        ax.set_xlabel("X (m)")
    for ax in axes[:, 0]:
        ax.set_ylabel("Y (m)")
    fig.suptitle(f"Run {run}: chaser CoM path (bold), plans delivered (o), capture trigger (^)")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def _t_ps_lines(ax: plt.Axes, doc: dict) -> None:
    tps = {round(float(r["t_ps"]), 3) for r in doc["runs"] if r.get("t_ps") is not None}
    for t in tps:
        ax.axvline(t, color="0.5", ls=":", lw=0.8)


def fig14(tel: pd.DataFrame, doc: dict, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(9, 4.5))
    for run, d in tel.groupby("run"):
        lw, a = (1.4, 1.0) if run == tel["run"].min() else (0.7, 0.5)
        ax.plot(d["t"], np.rad2deg(d["psi_dot"]), color=CHASER, lw=lw, alpha=a, label="chaser base" if run == tel["run"].min() else None)
        ax.plot(d["t"], np.rad2deg(d["tgt_psi_dot"]), color=TARGET, lw=lw, alpha=a, label="target" if run == tel["run"].min() else None)
    _t_ps_lines(ax, doc)
    ax.axhline(0.0, color="0.8", lw=0.6)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("yaw rate (deg/s)")
    ax.legend(loc="best")
    ax.set_title("Angular velocity of both vehicles (t_ps dotted)")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def fig15(tel: pd.DataFrame, doc: dict, path: Path) -> Path:
    n = sum(1 for c in tel.columns if c.startswith("theta_"))
    fig, (a, b) = plt.subplots(2, 1, figsize=(9, 7.5), sharex=True)
    first = tel["run"].min()
    for run, d in tel.groupby("run"):
        lw, al = (1.4, 1.0) if run == first else (0.7, 0.5)
        a.plot(d["t"], np.hypot(d["vx"], d["vy"]), color=CHASER, lw=lw, alpha=al, label="chaser base" if run == first else None)
        a.plot(d["t"], np.hypot(d["tgt_vx"], d["tgt_vy"]), color=TARGET, lw=lw, alpha=al, label="target" if run == first else None)
        for j in range(n):
            col = plt.cm.viridis(j / max(n - 1, 1))
            b.plot(d["t"], np.rad2deg(d[f"theta_{j + 1}"]), color=col, lw=lw, alpha=al, label=f"joint {j + 1}" if run == first else None)
            if run == first:
                b.plot(d["t"], np.rad2deg(d[f"ref_theta_{j + 1}"]), color=col, lw=0.8, ls="--")
    for ax in (a, b):
        _t_ps_lines(ax, doc)
        ax.legend(loc="best")
    a.set_ylabel("speed (m/s)")
    a.set_title("(A) linear velocity magnitude")
    b.set_ylabel("joint angle (deg)")
    b.set_xlabel("t (s)")
    b.set_title("(B) joint angles (plan in force dashed, first run)")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def write_figures(out_dir: str | Path, run: int | None = None) -> list[Path]:
    """Draw Figs. 13-15 from the files in out_dir; returns the paths written (none when there is no telemetry)."""
    out = Path(out_dir)
    doc = json.loads((out / "experiment.json").read_text())
    cfg = ExperimentConfig.model_validate(doc["config"])
    tel = pd.read_parquet(out / "telemetry.parquet")
    rep = pd.read_parquet(out / "replans.parquet") if (out / "replans.parquet").stat().st_size else pd.DataFrame()
    if not len(tel):
        return []
    r = int(tel["run"].min()) if run is None else run
    return [fig13(tel, rep, doc, cfg, r, out / "fig13_snapshots.png"), fig14(tel, doc, out / "fig14_angular_velocity.png"),
            fig15(tel, doc, out / "fig15_velocity_joints.png")]
