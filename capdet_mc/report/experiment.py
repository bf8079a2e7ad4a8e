"""The report of a ``kind: experiment`` campaign (closed-loop runs, :mod:`capdet_mc.campaign.experiment_jobs`): capture rate,
residual rate, grasp loads, re-plan times and the truth's constraint margins per cell, and every run that did not
capture and detumble with its cause. Every number is recomputed from the rows; figures under ``figures/``, tables as
CSV under ``tables/``, ``report.md`` and ``report.html`` as for maneuver campaigns.

*Detumbled* means captured with the combined body's rate after the deceleration below ``DETUMBLE_SHARE`` (10 %) of the
target's initial rate (the experiment's target).
"""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from ..campaign import store  # noqa: E402
from ..config import ConfigError  # noqa: E402
from .document import Doc  # noqa: E402
from .index import Report, write_documents  # noqa: E402
from .stats import wilson  # noqa: E402

DETUMBLE_SHARE = 0.1


def is_experiment(results_dir: str | Path) -> bool:
    """Whether a results folder holds a ``kind: experiment`` campaign."""
    meta = store.read_meta(results_dir) if Path(results_dir).is_dir() else None
    return bool(meta and meta.get("kind") == "experiment")


def load_rows(results_dir: str | Path) -> tuple[dict[str, Any], pd.DataFrame]:
    """(campaign metadata, one row per job: the latest attempt, with a ``cell_label`` column and ``detumbled``)."""
    root = Path(results_dir)
    meta = store.read_meta(root)
    if meta is None:
        raise ConfigError(f"{root}: not a campaign results folder (no {store.META_FILE})")
    df = store.read_results(root).to_pandas()
    if not len(df):
        raise ConfigError(f"{root}: the results folder holds no readable job rows")
    df["cell_label"] = df["cell"].fillna("").replace("", "(single cell)")
    df["detumbled"] = df["captured"].fillna(False).astype(bool) & (df["combined_rate_rel"] < DETUMBLE_SHARE)
    return meta, df


def cause(row: pd.Series) -> str:
    """Why a run did not capture and detumble, in a few words."""
    st = row["status"]
    if st in ("infeasible", "not_converged"):
        return f"guidance at t = 0: {st} ({row['failed_step']}): {str(row['message'])[:120]}"
    if st == "missed":
        return f"missed: {str(row['message'])[:160]}"
    if st == "captured":
        return (
            f"captured, combined rate {row['combined_rate_deg_s']:.3g} deg/s = {100 * row['combined_rate_rel']:.1f} % of the "
            "target's initial rate"
        )
    return f"{st}: {str(row['message'])[:160]}"


def outcome_table(df: pd.DataFrame, cells: list[str], samples: int) -> pd.DataFrame:
    rows = []
    for label in cells + ["all"]:
        d = df if label == "all" else df[df["cell_label"] == label]
        n = len(d)
        cap, det = int(d["captured"].fillna(False).sum()), int(d["detumbled"].sum())
        p, lo, hi = wilson(det, n) if n else (np.nan, np.nan, np.nan)
        rows.append(
            {
                "cell": label,
                "runs": n,
                "expected": samples * (len(cells) if label == "all" else 1),
                "captured": cap,
                "captured_pct": 100 * cap / n if n else np.nan,
                "detumbled": det,
                "detumbled_pct": 100 * p,
                "detumbled_ci_low_pct": 100 * lo,
                "detumbled_ci_high_pct": 100 * hi,
                "missed": int((d["status"] == "missed").sum()),
                "guidance_failed": int(d["status"].isin(["infeasible", "not_converged"]).sum()),
                "run_failed": int(d["status"].isin(["error", "timeout", "crashed"]).sum()),
            }
        )
    return pd.DataFrame(rows)


def _q(d: pd.Series, q: float) -> float:
    v = d.dropna()
    return float(v.quantile(q)) if len(v) else np.nan


def quantity_table(df: pd.DataFrame, cells: list[str], col: str, scale: float = 1.0) -> pd.DataFrame:
    rows = []
    for label in cells + ["all"]:
        d = df if label == "all" else df[df["cell_label"] == label]
        v = d.loc[d["captured"].fillna(False).astype(bool), col] * scale
        rows.append(
            {"cell": label, "n": int(v.notna().sum()), "median": _q(v, 0.5), "p90": _q(v, 0.9), "max": _q(v, 1.0), "min": _q(v, 0.0)}
        )
    return pd.DataFrame(rows)


def _strip(
    df: pd.DataFrame, cells: list[str], col: str, scale: float, ylabel: str, path: Path, log: bool = False, line: float | None = None
) -> Path:
    fig, ax = plt.subplots(figsize=(max(5.0, 1.1 * len(cells) + 2), 4))
    rng = np.random.default_rng(0)
    for i, label in enumerate(cells):
        d = df[(df["cell_label"] == label) & df["captured"].fillna(False).astype(bool)]
        v = d[col].to_numpy(float) * scale
        ax.plot(i + rng.uniform(-0.15, 0.15, len(v)), v, "o", ms=4, alpha=0.7, color="#1f77b4")
        if len(v):
            ax.plot([i - 0.3, i + 0.3], [np.median(v)] * 2, color="k", lw=1.5)
    if line is not None:
        ax.axhline(line, color="#d62728", ls="--", lw=1)
    ax.set_xticks(range(len(cells)), cells, rotation=20, ha="right")
    ax.set_ylabel(ylabel)
    if log:
        ax.set_yscale("log")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def _rates(tab: pd.DataFrame, path: Path) -> Path:
    t = tab[tab["cell"] != "all"]
    fig, ax = plt.subplots(figsize=(max(5.0, 1.1 * len(t) + 2), 4))
    x = np.arange(len(t))
    ax.bar(x - 0.2, t["captured_pct"], 0.4, label="captured", color="#1f77b4")
    ax.bar(x + 0.2, t["detumbled_pct"], 0.4, label="captured and detumbled", color="#2ca02c")
    err = np.vstack([t["detumbled_pct"] - t["detumbled_ci_low_pct"], t["detumbled_ci_high_pct"] - t["detumbled_pct"]])
    ax.errorbar(x + 0.2, t["detumbled_pct"], yerr=err, fmt="none", color="k", lw=1)
    ax.set_xticks(x, t["cell"], rotation=20, ha="right")
    ax.set_ylabel("% of runs")
    ax.set_ylim(0, 105)
    ax.legend(loc="lower left")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def build_experiment_report(results_dir: str | Path, out: Path) -> Report:
    """Write report.md, report.html, figures/ and tables/ of an experiment campaign into ``out``."""
    meta, df = load_rows(results_dir)
    out.mkdir(parents=True, exist_ok=True)
    d = Doc(out)
    cells = [c or "(single cell)" for c in meta["cells"]]
    samples = int(meta["samples"])
    d.md(f"# Campaign report: {meta['name']} (closed-loop experiment runs)")
    d.md(
        f"Generated {datetime.now(UTC).strftime('%Y-%m-%d %H:%M UTC')} by `capdet-mc report` from the Parquet dataset; every "
        "number below is recomputed from it. Each job is one closed-loop run (capdet_mc.experiment: navigation, re-planning "
        "every guidance period from the estimate, tracking, the capture rule, deceleration, drift); paper Sec. 6."
    )
    base = meta.get("base_scenario_resolved", {})
    d.items(
        [
            f"Results folder: `{Path(results_dir).resolve()}`",
            f"Job rows: **{len(df)}** of {meta['n_jobs']} expected",
            f"Testbed: `{base.get('testbed')}`; cells: {', '.join(f'`{c}`' for c in cells)}; runs per cell: {samples}; "
            f"seed {meta['root_seed']}",
            f"Detumbled: captured and the combined rate after the deceleration below {100 * DETUMBLE_SHARE:g} % of the "
            "target's initial rate. Intervals are Wilson 95 % score intervals.",
        ]
    )
    d.md("## Capture rate")
    tab = outcome_table(df, cells, samples)
    d.fig(_rates(tab, d.fig_path("experiment_capture_rate")), "capture and detumble rate per cell")
    d.table("experiment_outcomes", tab, "Runs per cell: captured, captured and detumbled, missed, guidance failed at t = 0, run failed")
    d.md("## Residual rate")
    d.fig(
        _strip(
            df,
            cells,
            "combined_rate_rel",
            100.0,
            "combined rate after the deceleration (% of the initial)",
            d.fig_path("experiment_residual_rate"),
            log=True,
            line=100 * DETUMBLE_SHARE,
        ),
        "residual rate per cell",
    )
    d.table(
        "experiment_residual_rate",
        quantity_table(df, cells, "combined_rate_rel", 100.0),
        "Combined body's rate after the deceleration, % of the target's initial rate (captured runs)",
    )
    d.table("experiment_residual_rate_deg_s", quantity_table(df, cells, "combined_rate_deg_s"), "The same in deg/s (captured runs)")
    d.md("## Grasp loads")
    d.fig(_strip(df, cells, "grasp_force_peak", 1.0, "peak grasp force (N)", d.fig_path("experiment_grasp_force")), "grasp force per cell")
    d.table("experiment_grasp_force", quantity_table(df, cells, "grasp_force_peak"), "Peak grasp force, N (captured runs)")
    d.table("experiment_grasp_torque", quantity_table(df, cells, "grasp_torque_peak"), "Peak grasp torque, N m (captured runs)")
    d.table(
        "experiment_joint_torque",
        quantity_table(df, cells, "pc_joint_torque_ratio"),
        "Largest joint torque during the capture over its limit (captured runs; > 1: exceeded)",
    )
    d.table(
        "experiment_capture_error",
        quantity_table(df, cells, "ee_error_at_capture", 1e3),
        "End-effector to fixture distance at the grasp, mm (truth, captured runs)",
    )
    d.md("## Guidance updates and constraints in the truth")
    rows = []
    for label in cells + ["all"]:
        x = df if label == "all" else df[df["cell_label"] == label]
        within = 100 * float((x["replan_time_max"] <= 1.0).mean())
        rows.append(
            {
                "cell": label,
                "replans_median": _q(x["replans"], 0.5),
                "replan_time_median_s": _q(x["replan_time_median"], 0.5),
                "replan_time_worst_s": _q(x["replan_time_max"], 1.0),
                "within_1s_pct": within,
                "keepout_min_m": _q(x["keepout_min"], 0.0),
                "keepout_preset_min_m": _q(x["keepout_preset_min"], 0.0),
                "joint_limit_min_rad": _q(x["joint_limit_min"], 0.0),
            }
        )
    d.table(
        "experiment_guidance_constraints",
        pd.DataFrame(rows),
        "Guidance updates per run and their compute time (one core); the truth's smallest keep-out margin before t_ps "
        "(against R_KO), in the pre-set period (against R_KO^PS) and joint-limit margin",
    )
    bad = df[~df["detumbled"]].sort_values("key")
    d.md("## Runs that did not capture and detumble")
    if len(bad):
        d.table(
            "experiment_failures",
            pd.DataFrame({"key": bad["key"], "status": bad["status"], "cause": bad.apply(cause, axis=1)}),
            "Every run that did not capture and detumble, with its cause",
            max_rows=1000,
        )
    else:
        d.md("None.")
    return write_documents(d, out, meta["name"])


def failures(df: pd.DataFrame) -> list[dict[str, Any]]:
    """The runs that did not capture and detumble: key, status and cause (for the command line and tests)."""
    return [{"key": r["key"], "status": r["status"], "cause": cause(r)} for _, r in df[~df["detumbled"]].iterrows()]


__all__ = ["DETUMBLE_SHARE", "build_experiment_report", "cause", "failures", "is_experiment", "load_rows"]
