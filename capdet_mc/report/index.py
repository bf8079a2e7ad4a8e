"""The campaign report: figures, the table behind each, report.md and report.html.

:func:`build_report` recomputes every number from the dataset (:mod:`.stats`), writes each
table as CSV under ``tables/`` and inline in the index, and each figure under ``figures/``.
"""

from __future__ import annotations

import html
import math
import traceback
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from . import figures as F
from . import stats as S
from .data import KNOWN_AXES, Campaign

RAD2DEG = 180.0 / math.pi
REFERENCE = {"maneuver": "capture_detumble", "terminal_velocity": "paper", "backend": "clarabel"}


# --------------------------------------------------------------------------- document model
@dataclass
class Doc:
    blocks: list[tuple[str, Any]] = field(default_factory=list)

    def h(self, level: int, text: str) -> None:
        self.blocks.append(("h", (level, text)))

    def p(self, text: str) -> None:
        self.blocks.append(("p", text))

    def items(self, lines: list[str]) -> None:
        if lines:
            self.blocks.append(("ul", lines))

    def fig(self, rel: str, alt: str) -> None:
        self.blocks.append(("fig", (rel, alt)))

    def table(self, df: pd.DataFrame, caption: str, csv_rel: str, max_rows: int = 400) -> None:
        self.blocks.append(("table", (df, caption, csv_rel, max_rows)))


def _cell(v: Any, col: str) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)) or v is pd.NA:
        return ""
    if isinstance(v, bool | np.bool_):
        return str(bool(v))
    if isinstance(v, int | np.integer):
        return str(int(v))
    if isinstance(v, float | np.floating):
        v = float(v)
        if col.endswith("_pct"):
            return f"{v:.1f}"
        if v != 0 and (abs(v) < 1e-3 or abs(v) >= 1e5):
            return f"{v:.3e}"
        return f"{v:.4g}"
    return str(v)


def _md_table(df: pd.DataFrame, max_rows: int) -> str:
    cols = [str(c) for c in df.columns]
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for row in df.head(max_rows).itertuples(index=False):
        cells = (_cell(v, c).replace("|", "\\|").replace("\n", " ") for v, c in zip(row, cols, strict=True))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def render_md(doc: Doc) -> str:
    out: list[str] = []
    for kind, c in doc.blocks:
        if kind == "h":
            out.append("#" * c[0] + " " + c[1])
        elif kind == "p":
            out.append(c)
        elif kind == "ul":
            out.append("\n".join(f"- {x}" for x in c))
        elif kind == "fig":
            out.append(f"![{c[1]}]({c[0]})")
        elif kind == "table":
            df, caption, csv_rel, max_rows = c
            more = f" (first {max_rows} of {len(df)} rows)" if len(df) > max_rows else ""
            out.append(f"*{caption}*{more} — [CSV]({csv_rel})\n\n" + _md_table(df, max_rows))
        out.append("")
    return "\n".join(out)


_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;max-width:1180px;margin:2em auto;
padding:0 1em;color:#222;line-height:1.45}
h1,h2,h3{color:#123}img{max-width:100%;border:1px solid #ddd;margin:.4em 0}
table{border-collapse:collapse;font-size:12px;margin:.4em 0 1.2em}td,th{border:1px solid #ccc;padding:2px 6px;
text-align:right}th{background:#f1f4f8}details{margin-bottom:1em}caption{text-align:left;font-style:italic}
code{background:#f4f4f4;padding:0 3px}
"""


def render_html(doc: Doc, title: str) -> str:
    out = [
        f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
        f"<style>{_CSS}</style></head><body>"
    ]
    for kind, c in doc.blocks:
        if kind == "h":
            out.append(f"<h{c[0]}>{html.escape(c[1])}</h{c[0]}>")
        elif kind == "p":
            out.append(f"<p>{_inline(c)}</p>")
        elif kind == "ul":
            out.append("<ul>" + "".join(f"<li>{_inline(x)}</li>" for x in c) + "</ul>")
        elif kind == "fig":
            out.append(f"<figure><img src='{html.escape(c[0])}' alt='{html.escape(c[1])}'></figure>")
        elif kind == "table":
            df, caption, csv_rel, max_rows = c
            cols = [str(x) for x in df.columns]
            rows = "".join(
                "<tr>"
                + "".join(f"<td>{html.escape(_cell(v, col))}</td>" for v, col in zip(r, cols, strict=True))
                + "</tr>"
                for r in df.head(max_rows).itertuples(index=False)
            )
            head = "<tr>" + "".join(f"<th>{html.escape(x)}</th>" for x in cols) + "</tr>"
            more = f" (first {max_rows} of {len(df)} rows)" if len(df) > max_rows else ""
            out.append(
                f"<details{' open' if len(df) <= 40 else ''}><summary>{html.escape(caption)}{more} "
                f"(<a href='{html.escape(csv_rel)}'>CSV</a>)</summary><table>{head}{rows}</table></details>"
            )
    out.append("</body></html>")
    return "\n".join(out)


def _inline(text: str) -> str:
    """Minimal inline markdown for the HTML page: `code` and **bold**."""
    import re

    t = html.escape(text)
    t = re.sub(r"`([^`]+)`", r"<code>\1</code>", t)
    t = re.sub(r"\*\*([^*]+)\*\*", r"<b>\1</b>", t)
    return t


# --------------------------------------------------------------------------- helpers
class _Writer:
    def __init__(self, out: Path, doc: Doc) -> None:
        self.out = out
        self.doc = doc
        (out / "figures").mkdir(parents=True, exist_ok=True)
        (out / "tables").mkdir(parents=True, exist_ok=True)
        self.figures: list[Path] = []
        self.tables: dict[str, pd.DataFrame] = {}
        self.failures: list[str] = []

    def fig_path(self, name: str) -> Path:
        return self.out / "figures" / f"{name}.png"

    def add_fig(self, path: Path, alt: str) -> None:
        self.figures.append(path)
        self.doc.fig(str(path.relative_to(self.out)), alt)

    def add_table(self, name: str, df: pd.DataFrame, caption: str, max_rows: int = 400) -> None:
        rel = f"tables/{name}.csv"
        df.to_csv(self.out / rel, index=False)
        self.tables[name] = df
        self.doc.table(df, caption, rel, max_rows)


def _pick(df: pd.DataFrame, axis: str) -> Any:
    vals = df[axis].dropna()
    pref = REFERENCE.get(axis)
    if pref is not None and (vals == pref).any():
        return pref
    return vals.value_counts().idxmax()


def reference_subset(
    c: Campaign, keep: tuple[str, ...] = ("strategy", "t_f", "rate_deg_s")
) -> tuple[pd.DataFrame, pd.DataFrame | None, dict[str, Any]]:
    """Rows (and expected keys) of the reference value of every axis not in ``keep``.

    Figs. 7-10 are drawn for one maneuver kind, terminal-velocity formulation, backend and value of
    any other swept axis: the paper's (capture_detumble, paper, clarabel) where present, otherwise
    the most common one. Returns (rows, expected rows, {axis: value chosen}).
    """
    df, exp = c.df, c.expected
    chosen: dict[str, Any] = {}
    for axis in c.axes:
        if axis in keep or axis not in df or df[axis].nunique(dropna=True) <= 1:
            continue
        v = _pick(df, axis)
        chosen[axis] = v
        df = df[df[axis] == v]
        if exp is not None and axis in exp:
            exp = exp[exp[axis] == v]
    return df, exp, chosen


def _present(df: pd.DataFrame, *cols: str) -> bool:
    return all(col in df and pd.to_numeric(df[col], errors="coerce").notna().any() for col in cols)


def _lists_present(df: pd.DataFrame, col: str) -> bool:
    return col in df and df[col].map(lambda h: h is not None and len(h) > 0 if hasattr(h, "__len__") else False).any()


# --------------------------------------------------------------------------- sections
def _overview(c: Campaign, w: _Writer, chosen: dict[str, Any]) -> None:
    d = w.doc
    df = c.df
    total = S.status_counts(df, [], c.expected)
    d.h(2, "Overview")
    n_exp = c.n_expected
    n_miss = c.n_missing
    lines = [f"Results folder: `{c.path}`", f"Job rows: **{len(df)}**"]
    if n_exp is None:
        lines.append(
            "Expected job count: **unknown** (no campaign manifest found in the folder); missing keys cannot be counted"
        )
    elif n_miss:
        lines.append(
            f"**Partial campaign**: {len(df)} of {n_exp} expected jobs have a result, **{n_miss} missing** "
            "(counted per cell in the status tables)"
        )
    else:
        lines.append(f"Complete campaign: all {n_exp} expected jobs have a result")
    axes = [
        f"`{a}` ({', '.join(F._fmt(v) for v in sorted(df[a].dropna().unique(), key=_sortkey))})"
        for a in c.axes
        if a in df
    ]
    lines.append("Cell axes: " + ("; ".join(axes) if axes else "none"))
    if "sample" in df:
        lines.append(
            f"Samples per cell: up to {int(df.groupby([a for a in c.axes if a in df] or ['status']).size().max())}"
        )
    if chosen:
        lines.append(
            "Figs. 7-10 use "
            + ", ".join(f"`{k} = {v}`" for k, v in chosen.items())
            + " (the paper's setting where present); the other values have their own sections"
        )
    lines.append(
        "Convergence thresholds (relative cost change): step 1 "
        f"{100 * c.thresholds[1]:g} %, step 2 {100 * c.thresholds[2]:g} %"
    )
    d.items(lines)
    if c.notes:
        d.p("**Notes on reading the dataset:**")
        d.items(c.notes)
    d.p(
        "Feasibility is the share of feasible maneuvers among the jobs the guidance decided (feasible, "
        "infeasible, not_converged). Jobs that ended in timeout, error or crashed got no answer from the guidance: "
        "they are excluded from the denominator and counted in `run_failed`, never as infeasible. "
        "Intervals are Wilson 95 % score intervals."
    )
    w.add_table("status_total", total, "Outcome of every job in the campaign")


def _sortkey(v: Any) -> Any:
    return (0, float(v), "") if isinstance(v, int | float | np.integer | np.floating) else (1, 0.0, str(v))


def _status_section(c: Campaign, w: _Writer) -> None:
    d = w.doc
    d.h(2, "Status breakdown")
    d.p(
        "Every job's outcome: feasible, infeasible at step 1 or 2, not_converged (iteration cap), timeout, error, "
        "crashed, and keys of the campaign with no result yet (missing)."
    )
    cell_axes = [a for a in c.axes if a in c.df]
    panel = "strategy" if "strategy" in c.df and c.df["strategy"].nunique() > 1 else None
    by = ([panel] if panel else []) + (["rate_deg_s"] if "rate_deg_s" in c.df else [])
    if by:
        agg = S.status_counts(c.df, by, c.expected)
        x = "rate_deg_s" if "rate_deg_s" in by else by[-1]
        p = F.status_stacked(agg, w.fig_path("status_by_rate"), x=x, panel=panel, categories=S.CATEGORIES)
        w.add_fig(p, "status breakdown by tumbling rate")
        w.add_table("status_by_rate", agg, "Outcome counts per tumbling rate (all other axes pooled)")
    if cell_axes:
        cells = S.status_counts(c.df, cell_axes, c.expected)
        w.add_table("status_by_cell", cells, "Outcome counts per cell (every axis)", max_rows=2000)
        failed = c.df[S.categorize(c.df).isin(S.RUN_FAILURES)]
        if len(failed) and "message" in failed:
            msgs = failed.assign(message=failed["message"].astype(str).str.slice(0, 160))
            msgs = (
                msgs.groupby(["status", "message"])
                .size()
                .rename("jobs")
                .reset_index()
                .sort_values("jobs", ascending=False)
            )
            w.add_table(
                "failure_messages", msgs, "Messages of the runs that ended in timeout, error or crashed", max_rows=50
            )


def _fig7(c: Campaign, w: _Writer, df: pd.DataFrame, exp: pd.DataFrame | None) -> None:
    d = w.doc
    d.h(2, "Fig. 7: feasibility")
    if not _present(df, "rate_deg_s"):
        d.p("No tumbling-rate column in the dataset: Fig. 7 not drawn.")
        return
    by = ["strategy"] if "strategy" in df else []
    t = S.feasibility(df, by + ["rate_deg_s"], exp)
    tracked = _tracked(df, by + ["rate_deg_s"])
    if tracked is not None:
        # beyond the paper: feasible plans that the closed-loop tracking check also follows to the fixture
        t = t.merge(tracked, on=by + ["rate_deg_s"], how="left")
        t["tracked"] = t["tracked"].fillna(0).astype(int)
        t["tracked_pct"] = np.where(t["decided"] > 0, 100.0 * t["tracked"] / t["decided"].clip(lower=1), np.nan)
    if not by:
        t.insert(0, "strategy", "(single)")
    d.h(3, "Fig. 7A: feasibility vs initial tumbling rate")
    if tracked is not None:
        d.p(f"`tracked` / `tracked_pct`: feasible plans whose closed-loop tracking check also ends within "
            f"{TRACKING_MISS_M * 100:.0f} cm of the fixture, counted among the decided jobs.")
    p = F.grouped_feasibility(
        t,
        "rate_deg_s",
        "strategy",
        w.fig_path("fig7a_feasibility_vs_rate"),
        xlabel="initial tumbling rate $|\\omega_r(0)|$ [deg/s]",
        title="Feasible maneuvers vs tumbling rate (Fig. 7A)",
    )
    w.add_fig(p, "Fig. 7A")
    w.add_table("fig7a_feasibility_vs_rate", t, "Feasibility per strategy and tumbling rate, all t_f pooled")

    d.h(3, "Fig. 7B: feasibility vs normalised target angular momentum")
    if not _present(df, "h_r_normalized"):
        d.p("The dataset has no `h_r_normalized` values: Fig. 7B not drawn.")
    else:
        dd = df.assign(h_r_normalized_deg_s=pd.to_numeric(df["h_r_normalized"], errors="coerce") * RAD2DEG)
        nb = int(np.clip(dd["rate_deg_s"].nunique(), 4, 12))
        edges = S.hr_bins(dd["h_r_normalized_deg_s"], nb)
        tb = S.feasibility_binned(dd, "h_r_normalized_deg_s", edges, by)
        if not by:
            tb.insert(0, "strategy", "(single)")
        tb = tb.rename(
            columns={
                "bin_lo": "bin_lo_deg_s",
                "bin_hi": "bin_hi_deg_s",
                "bin_centre": "bin_centre_deg_s",
                "mean_in_bin": "mean_in_bin_deg_s",
            }
        )
        p = F.grouped_feasibility(
            tb,
            "bin_centre_deg_s",
            "strategy",
            w.fig_path("fig7b_feasibility_vs_hr"),
            xlabel="$|h_r| \\,/\\, I_{c,\\max}$ [deg/s]  (bin centres)",
            title="Feasible maneuvers vs target angular momentum (Fig. 7B)",
            width=float(edges[1] - edges[0]),
        )
        w.add_fig(p, "Fig. 7B")
        d.p(
            f"{len(edges) - 1} equal-width bins of |h_r| / I_c,max (the chaser's largest principal moment of inertia), "
            "from 0 to the largest value in the data; bins left-closed."
        )
        w.add_table("fig7b_feasibility_vs_hr", tb, "Feasibility per strategy and bin of |h_r| / I_c,max")

    d.h(3, "Feasibility over t_f x tumbling rate")
    if "t_f" not in df:
        d.p("No t_f column: heatmap not drawn.")
        return
    th = S.feasibility(df, by + ["t_f", "rate_deg_s"], exp)
    if not by:
        th.insert(0, "strategy", "(single)")
    p = F.heatmap(th, w.fig_path("feasibility_heatmap"), panel="strategy", title="Feasible maneuvers [%]")
    w.add_fig(p, "feasibility heatmap")
    w.add_table("feasibility_heatmap", th, "Feasibility per strategy, t_f and tumbling rate", max_rows=2000)


def _fig8_9(c: Campaign, w: _Writer, df: pd.DataFrame) -> None:
    d = w.doc
    by = (["strategy"] if "strategy" in df else []) + ["t_f", "rate_deg_s"]
    if not all(b in df for b in ("t_f", "rate_deg_s")):
        return
    dd = df if "strategy" in df else df.assign(strategy="(single)")
    by = ["strategy", "t_f", "rate_deg_s"]
    for fig_no, col, what, ylabels in (
        (8, "cost", "mean cost", F.COST_UNITS),
        (9, "iterations", "mean iterations to converge", {1: "iterations [-]", 2: "iterations [-]"}),
    ):
        d.h(2, f"Fig. {fig_no}: {what} of each step (converged cases)")
        steps = [k for k in (1, 2) if _present(dd, f"step{k}_{col}")]
        if not steps:
            d.p(f"No step {col} values in the dataset: Fig. {fig_no} not drawn.")
            continue
        tables = {k: S.mean_over_feasible(dd, f"step{k}_{col}", by) for k in steps}
        if all(t.empty for t in tables.values()):
            d.p(f"No feasible (converged) maneuver in the reference subset: Fig. {fig_no} not drawn.")
            continue
        name = f"fig{fig_no}_mean_{col}"
        p = F.lines_per_tf(
            tables,
            w.fig_path(name),
            rates=sorted(dd["rate_deg_s"].dropna().unique()),
            panels=list(dict.fromkeys(dd["strategy"].dropna())),
            ylabels={k: ylabels[k] for k in steps},
            title=f"{what.capitalize()} vs tumbling rate, feasible cases only (Fig. {fig_no})",
        )
        w.add_fig(p, f"Fig. {fig_no}")
        for k in steps:
            w.add_table(
                f"{name}_step{k}",
                tables[k],
                f"Step {k}: {what} (mean, std, n) over the feasible cases per strategy, t_f and rate",
                max_rows=2000,
            )


def _fig10(c: Campaign, w: _Writer, df: pd.DataFrame) -> None:
    d = w.doc
    d.h(2, "Fig. 10: convergence rate")
    steps = [k for k in (1, 2) if _lists_present(df, f"step{k}_cost_history")]
    if not steps:
        d.p("No cost histories in the dataset: Fig. 10 not drawn.")
        return
    dd = df if "strategy" in df else df.assign(strategy="(single)")
    tables = {k: S.convergence_rate(dd, f"step{k}_cost_history", ["strategy"]) for k in steps}
    p = F.convergence(tables, c.thresholds, w.fig_path("fig10_convergence"), series="strategy")
    w.add_fig(p, "Fig. 10")
    d.p(
        "Relative cost change |J_k - J_k-1| / |J_k-1| from each feasible case's cost history; median and interquartile "
        "range over the cases reaching iteration k. Dashed: the convergence threshold "
        f"(step 1 {100 * c.thresholds[1]:g} %, step 2 {100 * c.thresholds[2]:g} %)."
    )
    for k in steps:
        w.add_table(f"fig10_convergence_step{k}", tables[k], f"Step {k}: relative cost change per iteration")


def _capture_only(c: Campaign, w: _Writer) -> None:
    d = w.doc
    if "maneuver" not in c.df or c.df["maneuver"].nunique() < 2:
        return
    d.h(2, "Capture-only vs capture-and-detumble")
    df, exp, chosen = reference_subset(c, keep=("strategy", "t_f", "rate_deg_s", "maneuver"))
    if chosen:
        d.p("Rows with " + ", ".join(f"`{k} = {v}`" for k, v in chosen.items()) + ".")
    dd = df if "strategy" in df else df.assign(strategy="(single)")
    t = S.feasibility(dd, ["strategy", "maneuver", "rate_deg_s"], exp)
    p = F.grouped_feasibility(
        t,
        "rate_deg_s",
        "maneuver",
        w.fig_path("capture_only_feasibility"),
        xlabel="initial tumbling rate $|\\omega_r(0)|$ [deg/s]",
        title="Feasible maneuvers by maneuver kind",
        panel="strategy",
    )
    w.add_fig(p, "capture-only vs capture-and-detumble feasibility")
    w.add_table("capture_only_feasibility", t, "Feasibility per strategy, maneuver kind and rate, t_f pooled")
    if _present(dd, "h_comb_norm"):
        vals = {}
        feas = dd[S.categorize(dd) == "feasible"]
        for m in sorted(feas["maneuver"].dropna().unique()):
            vals[str(m)] = pd.to_numeric(feas.loc[feas["maneuver"] == m, "h_comb_norm"], errors="coerce").to_numpy(
                float
            )
        if vals:
            p = F.log_hist(
                vals,
                w.fig_path("capture_only_hcomb"),
                xlabel="$|h_{comb}|$ after capture [N m s]",
                title="Post-capture angular momentum of the combined system (feasible cases)",
            )
            w.add_fig(p, "h_comb distribution")
        q = S.quantiles(dd, "h_comb_norm", ["maneuver", "rate_deg_s"], rows="feasible")
        w.add_table("capture_only_hcomb", q, "|h_comb| [N m s] per maneuver kind and rate, feasible cases")


def _mismatch(c: Campaign, w: _Writer) -> None:
    d = w.doc
    cols = [col for col in ("contact_linear_mismatch", "contact_angular_mismatch") if _present(c.df, col)]
    if not cols or "rate_deg_s" not in c.df:
        return
    d.h(2, "Contact velocity mismatch")
    df, _, chosen = reference_subset(c, keep=("strategy", "t_f", "rate_deg_s", "terminal_velocity"))
    tv = "terminal_velocity" if "terminal_velocity" in df else None
    dd = df.assign(terminal_velocity=df[tv] if tv else "(unknown)")
    dd = dd if "strategy" in dd else dd.assign(strategy="(single)")
    n_tv = dd["terminal_velocity"].nunique()
    d.p(
        "End-effector velocity relative to the grapple fixture at contact, from the terminal conditions, every job "
        "with a value (all outcomes). "
        + (
            "Both terminal-velocity formulations are in the campaign. "
            if n_tv > 1
            else f"The campaign holds one formulation (`{dd['terminal_velocity'].iloc[0]}`). "
        )
        + ("Rows with " + ", ".join(f"`{k} = {v}`" for k, v in chosen.items()) + "." if chosen else "")
    )
    parts = []
    for col in cols:
        q = S.quantiles(dd, col, ["terminal_velocity", "strategy", "rate_deg_s"])
        q.insert(0, "value", col)
        parts.append(q)
    t = pd.concat(parts, ignore_index=True)
    panels = [
        (col, lab, sc)
        for col, lab, sc in (
            ("contact_linear_mismatch", "linear mismatch at contact [mm/s]", 1000.0),
            ("contact_angular_mismatch", "angular mismatch at contact [deg/s]", RAD2DEG),
        )
        if col in cols
    ]
    series = ["terminal_velocity", "strategy"] if dd["strategy"].nunique() > 1 else ["terminal_velocity"]
    p = F.median_iqr_lines(
        t,
        w.fig_path("contact_mismatch"),
        panels=panels,
        series=series,
        title="Contact velocity mismatch vs tumbling rate",
    )
    w.add_fig(p, "contact mismatch")
    w.add_table(
        "contact_mismatch",
        t,
        "Contact mismatch quantiles (linear in m/s, angular in rad/s) per formulation, strategy and rate",
    )


def _timing(c: Campaign, w: _Writer) -> None:
    d = w.doc
    steps = [k for k in (1, 2) if _present(c.df, f"step{k}_solve_time")]
    if not steps:
        return
    d.h(2, "Solve time per step and backend")
    dd = c.df if "backend" in c.df else c.df.assign(backend="(unknown)")
    p = F.solve_time_boxes(dd, w.fig_path("solve_time"), steps=steps, group="backend")
    w.add_fig(p, "solve time")
    d.p(
        "Every job in which the step ran (all outcomes). `solve_time` is the whole SCP of the step, `solver_time` the "
        "time inside the convex solver."
    )
    parts = []
    for k in steps:
        for kind in ("solve_time", "solver_time"):
            col = f"step{k}_{kind}"
            if _present(dd, col):
                q = S.quantiles(dd, col, ["backend"])
                q.insert(0, "quantity", col)
                parts.append(q)
    for col in ("total_time", "wall_time"):
        if _present(dd, col):
            q = S.quantiles(dd, col, ["backend"])
            q.insert(0, "quantity", col)
            parts.append(q)
    w.add_table("solve_time", pd.concat(parts, ignore_index=True), "Time per job [s] per backend")


_VERIFY_UNITS = {
    "position": "m",
    "velocity": "m/s",
    "angular_velocity": "rad/s",
    "h_comb": "N m s",
    "attitude": "rad",
    "joint": "rad",
    "fraction": "-",
}


def _unit(col: str) -> str:
    for key in ("angular_velocity", "velocity", "position", "h_comb", "attitude", "joint", "fraction"):
        if key in col:
            return _VERIFY_UNITS[key]
    return ""


TRACKING_MISS_M = 0.01  # a tracked capture ends within 1 cm of the fixture (the feasible plans here: ~0.2 mm median)


def _tracking_checked(df: pd.DataFrame) -> pd.DataFrame | None:
    """The feasible rows the closed-loop check ran on, with ``missed`` = it ended more than TRACKING_MISS_M from
    the fixture (None when the dataset has no closed-loop results)."""
    if "cl_ee_position_error" not in df or not _present(df, "cl_ee_position_error"):
        return None
    err = pd.to_numeric(df["cl_ee_position_error"], errors="coerce")
    keep = (S.categorize(df) == "feasible") & np.isfinite(err)
    return df[keep].assign(missed=err[keep] > TRACKING_MISS_M)


def _tracked(df: pd.DataFrame, by: list[str]) -> pd.DataFrame | None:
    """Per group: feasible rows whose closed-loop check ends within TRACKING_MISS_M (None without such data)."""
    checked = _tracking_checked(df)
    if checked is None:
        return None
    return checked.assign(tracked=~checked["missed"]).groupby(by, dropna=False)["tracked"].sum().astype(int).reset_index()


def _verification(c: Campaign, w: _Writer) -> None:
    """Terminal errors of the solver's forward simulations (open loop ``sim_*``, closed loop ``cl_*``)."""
    cols = [
        col
        for col in c.df.columns
        if isinstance(col, str)
        and col.startswith(("sim_", "cl_"))
        and pd.api.types.is_numeric_dtype(c.df[col])
        and _present(c.df, col)
    ]
    if not cols:
        return
    w.doc.h(2, "Verification on the nonlinear dynamics (forward simulations)")
    w.doc.p(
        "Terminal errors of the solver's own checks over the feasible cases: `sim_*` open loop under the planned "
        "controls, `cl_*` closed-loop tracking (where the campaign ran them)."
    )
    parts = []
    for col in cols:
        q = S.quantiles(c.df, col, [], rows="feasible")
        q.insert(0, "quantity", col)
        q.insert(1, "unit", _unit(col))
        parts.append(q)
    w.add_table("verification", pd.concat(parts, ignore_index=True), "Verification errors over the feasible cases")
    feas = _tracking_checked(c.df)  # a plan the guidance calls feasible but tracking cannot follow is shown
    if feas is not None:
        by = [a for a in ("strategy", "rate_deg_s") if a in feas.columns]
        if len(feas) and by:
            t = feas.groupby(by)["missed"].agg(feasible="size", tracking_missed="sum").reset_index()
            w.doc.p(f"Feasible plans whose closed-loop tracking check ends more than {TRACKING_MISS_M * 100:.0f} cm from "
                    f"the fixture: {int(feas['missed'].sum())} of {len(feas)}.")
            w.add_table("tracking_missed", t, f"Feasible plans the tracking check misses by > {TRACKING_MISS_M * 100:.0f} cm")


# --------------------------------------------------------------------------- entry point
@dataclass
class Report:
    index_md: Path
    index_html: Path
    figures: list[Path]
    tables: dict[str, pd.DataFrame]
    failures: list[str]


def build_report(c: Campaign, out: Path) -> Report:
    out.mkdir(parents=True, exist_ok=True)
    doc = Doc()
    w = _Writer(out, doc)
    doc.h(1, f"Campaign report: {c.name}")
    doc.p(
        f"Generated {datetime.now(UTC).strftime('%Y-%m-%d %H:%M UTC')} by `capdet-mc report` from the Parquet dataset; "
        "every number below is recomputed from it. Paper: Virgili-Llop & Romano 2019, Sec. 5, Figs. 7-10."
    )
    ref, exp, chosen = reference_subset(c)
    sections = [
        ("overview", lambda: _overview(c, w, chosen)),
        ("status", lambda: _status_section(c, w)),
        ("fig7", lambda: _fig7(c, w, ref, exp)),
        ("fig8-9", lambda: _fig8_9(c, w, ref)),
        ("fig10", lambda: _fig10(c, w, ref)),
        ("capture_only", lambda: _capture_only(c, w)),
        ("mismatch", lambda: _mismatch(c, w)),
        ("timing", lambda: _timing(c, w)),
        ("verification", lambda: _verification(c, w)),
    ]
    for name, fn in sections:
        try:
            fn()
        except Exception as e:  # one broken section must not lose the rest of the report
            msg = f"section {name} could not be drawn: {type(e).__name__}: {e}"
            w.failures.append(msg + "\n" + traceback.format_exc())
            doc.p(f"**{msg}**")
    md = out / "report.md"
    md.write_text(render_md(doc))
    page = out / "report.html"
    page.write_text(render_html(doc, f"capdet-mc report: {c.name}"))
    return Report(md, page, w.figures, w.tables, w.failures)


__all__ = ["build_report", "reference_subset", "Report", "KNOWN_AXES"]
