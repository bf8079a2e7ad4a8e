"""``experiment.md``: the numbers of an experiment folder (experiment.json, replans.parquet), as a short report."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..files import atomic_write_bytes


def _f(v: Any, fmt: str = ".3g") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int | np.integer):
        return str(int(v))
    if isinstance(v, float | np.floating):
        return format(float(v), fmt)
    return str(v)


def _table(header: list[str], rows: list[list[Any]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(_f(x) for x in r) + " |" for r in rows]
    return out


def _stat(values: list[float], worst: str = "max") -> str:
    v = [x for x in values if x is not None and math.isfinite(x)]
    if not v:
        return "-"
    w = max(v) if worst == "max" else min(v)
    return f"median {np.median(v):.3g}, {worst} {w:.3g} (n = {len(v)})"


def detumbled(s: dict[str, Any], threshold: float = 0.1) -> bool:
    """Captured, and the combined rate after the deceleration below ``threshold`` of the target's initial rate."""
    rel = s.get("combined_rate_rel")
    return bool(s.get("captured")) and rel is not None and rel < threshold


def write_markdown(out_dir: str | Path) -> Path:
    """Write ``experiment.md`` in out_dir from its experiment.json and replans.parquet."""
    out = Path(out_dir)
    doc = json.loads((out / "experiment.json").read_text())
    rep = pd.read_parquet(out / "replans.parquet")
    runs = doc["runs"]
    cfg = doc["config"]
    n = len(runs)
    cap = sum(bool(r.get("captured")) for r in runs)
    det = sum(detumbled(r) for r in runs)
    kind = doc["maneuver"]
    L = [f"# Experiment `{doc['name']}`: {kind}, {n} run(s), seed {doc['seed']}", ""]
    L.append(
        f"Testbed `{doc['testbed']}`. Capture rule: trigger when the estimated end-effector is within "
        f"{cfg['capture']['gripper_threshold']:g} m of the fixture; contact engages "
        + (
            "at the planned capture time t_f"
            if cfg["capture"]["engage"] == "planned_time"
            else f"{cfg['capture']['closing_time_s']:g} s after the trigger"
        )
        + f"; {cfg['capture']['deceleration_s']:g} s deceleration"
        + (
            f" (shortened where a joint would leave its range less {cfg['capture']['joint_range_margin_deg']:g} deg)"
            if cfg["capture"].get("within_joint_range")
            else ""
        )
        + f", {cfg['capture']['drift_s']:g} s free drift."
    )
    L.append("")
    L.append(f"**Captured: {cap} of {n}.** Combined rate after the deceleration below 10 % of the target's initial rate: **{det} of {n}**.")
    rel = [r["combined_rate_rel"] for r in runs if r.get("combined_rate_rel") is not None]
    if rel:
        L.append(f"Combined rate after the deceleration, as a share of the target's initial rate: {_stat([100 * x for x in rel])} %.")
    L.append("")
    L.append("## Runs")
    L += _table(
        [
            "run",
            "status",
            "capture at (s)",
            "EE error at capture (mm)",
            "grasp force peak (N)",
            "target rate (deg/s)",
            "combined rate (deg/s)",
            "share (%)",
            "plans",
            "time median (s)",
            "time worst (s)",
        ],
        [
            [
                r["run"],
                r["status"],
                r.get("capture_time"),
                1e3 * r["ee_error_at_capture"] if r.get("ee_error_at_capture") is not None else None,
                r.get("grasp_force_peak"),
                r.get("target_initial_rate_deg_s"),
                r.get("combined_rate_deg_s"),
                100 * r["combined_rate_rel"] if r.get("combined_rate_rel") is not None else None,
                r.get("replans"),
                r.get("replan_time_median"),
                r.get("replan_time_max"),
            ]
            for r in runs
        ],
    )
    L.append("")
    L.append("## Guidance updates (CPU time of one core, OPENBLAS_NUM_THREADS=1)")
    if len(rep):
        rs = rep[~((rep["status"] == "infeasible") & (rep["failed_step"] == "preset"))]
        L.append(
            f"- {len(rs)} solutions ({int(rs['used'].sum())} flown); statuses: "
            + ", ".join(f"{k} {v}" for k, v in rs.groupby(["status", "failed_step"], dropna=False).size().items())
        )
        L.append(
            f"- compute time per solution, CPU s of one core: {_stat(rs['compute_time'].tolist())}; wall s (a shared machine's "
            f"load included): {_stat(rs['compute_wall_time'].tolist())}"
        )
        for st in (1, 2):
            L.append(
                f"- Step {st}: iterations {_stat([float(x) for x in rs[f'iterations_step{st}']])}; "
                f"time (s) {_stat(rs[f'time_step{st}'].tolist())}"
            )
        L.append(f"- 1 s budget met by {int((rs['compute_time'] <= 1.0).sum())} of {len(rs)} solutions")
    L.append("")
    L.append("## Constraints in the simulated truth (approach, until the grasp)")
    mg = [r["margins"] for r in runs if r.get("margins")]
    if mg:

        def worst(k: str) -> float | None:
            v = [m[k] for m in mg if m.get(k) is not None]
            return min(v) if v else None

        rows = [
            ["keep-out margin before t_ps, against R_KO (m, >= 0 holds)", worst("keepout_min")],
            ["keep-out margin in the pre-set period, against R_KO^PS(t) (m)", worst("keepout_preset_min")],
            ["... over the capture interval (the sphere meets the grasp at t_f by design) (m)", worst("keepout_capture_min")],
            ["joint-limit margin (rad)", worst("joint_limit_min")],
        ]
        for k in (
            "thruster_saturated_fraction",
            "joint_torque_clipped_fraction",
            "wheel_torque_saturated_fraction",
            "thruster_command_peak_fraction",
            "joint_torque_command_peak_fraction",
            "wheel_torque_command_peak_fraction",
            "wheel_speed_peak_rpm",
            "thrust_applied_peak",
            "force_command_peak_fraction",
            "base_torque_command_peak_fraction",
        ):
            vals = [m[k] for m in mg if m.get(k) is not None]
            if vals:
                rows.append([k.replace("_", " "), max(vals)])
        L += _table(["quantity (worst over the runs)", "value"], rows)
        L.append("")
        L.append(
            "Saturated fractions are shares of control samples at which a command had to be scaled or clipped; "
            "peak fractions are the largest command over its limit before saturation. Applied actuator outputs never "
            "exceed the limits (each thruster fires at its own dispersed force or not at all; wheel and joint "
            "torques are clipped)."
        )
    L.append("")
    pcs = [r["post_capture"] for r in runs if r.get("post_capture")]
    if pcs:
        L.append("## The capture")
        L.append(f"Model: {pcs[0]['model']}.")
        L.append("")
        rows = []
        for k, lab in (
            ("deceleration_s", "deceleration flown (s)"),
            ("grasp_force_peak", "grasp force peak (N)"),
            ("grasp_torque_peak", "grasp torque peak (N m)"),
            ("joint_torque_limit_ratio", "joint torque / limit (largest)"),
            ("wheel_torque_ratio", "wheel torque / limit"),
            ("joint_angle_margin", "joint-limit margin during the capture (rad, < 0: outside)"),
            ("contact_linear_mismatch", "contact velocity mismatch at closure (m/s)"),
            ("contact_angular_mismatch", "contact rate mismatch at closure (rad/s)"),
            ("combined_rate_end_deg_s", "combined rate at the end of the drift (deg/s)"),
            ("relative_rate_deg_s", "residual relative rate after the deceleration (deg/s)"),
            ("momentum_error", "momentum error (relative, external impulses removed)"),
        ):
            vals = [p[k] for p in pcs if p.get(k) is not None]
            if vals:
                low = "margin" in k or k == "deceleration_s"  # worst = smallest
                rows.append([lab, float(np.median(vals)), float(min(vals)) if low else float(max(vals))])
        L += _table(["quantity", "median", "worst"], rows)
        L.append("")
    comp = doc.get("comparison")
    if comp:
        L.append(f"## Comparison: run 0 flown as {comp['maneuver']} (same draws, Fig. 16)")
        L.append(
            f"- status {comp['status']}, combined rate after the deceleration {_f(comp.get('combined_rate_deg_s'))} deg/s "
            f"({_f(100 * comp['combined_rate_rel'] if comp.get('combined_rate_rel') is not None else None)} % of the "
            f"target's {_f(comp.get('target_initial_rate_deg_s'))} deg/s); grasp force peak {_f(comp.get('grasp_force_peak'))} N"
        )
        L.append("")
    figs = sorted(p.name for p in out.glob("fig*.png"))
    if figs:
        L.append("## Figures")
        L += [f"![{f}]({f})" for f in figs]
    path = out / "experiment.md"
    atomic_write_bytes(path, ("\n".join(L) + "\n").encode())
    return path
