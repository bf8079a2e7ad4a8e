"""The wait strategies section of the campaign report (Sec. 4.4): Fig. 7A for every start rule of the
campaign side by side (nowait, wait by |u_m^f|, wait by search), the attempts per maneuver, the extra solve time
waiting costs on paired jobs, and what the search tried and chose (its ranking proxy |v_c^f| per outcome)."""

from __future__ import annotations

import pandas as pd

from . import figures as F
from . import stats as S
from . import stats_wait as SW
from .common import reference_subset, with_rows
from .data import Campaign
from .document import Doc
from .figures_dist import Panel, boxes, stacked_shares

BEHAVIOURS = (
    "`nowait` starts at once; `wait/u_m_f` waits for the smallest |u_m^f| (the paper's rule); `wait/search` tries "
    "ranked start times until one solves"
)


def _feasibility(d: Doc, df: pd.DataFrame, exp: pd.DataFrame) -> None:
    by = ["behaviour", "rate_deg_s"]
    checked = S.verdicts(df).notna().any()
    t = SW.in_order(S.verified_feasibility(df, by, exp) if checked else S.feasibility(df, by, exp))
    p = F.grouped_feasibility(
        t,
        "rate_deg_s",
        "behaviour",
        d.fig_path("wait_feasibility"),
        xlabel=F.RATE_LABEL,
        title="Feasible maneuvers per start rule (Fig. 7A)",
    )
    d.fig(p, "Fig. 7A per start rule")
    d.table(
        "wait_feasibility",
        t,
        "Feasibility per start rule and rate, all t_f pooled (Wilson 95 %)" + ("; `verified`: feasible and verified" if checked else ""),
    )


def _attempts(d: Doc, df: pd.DataFrame) -> None:
    a = SW.attempts(df[df["strategy"] == "wait"], ["behaviour", "rate_deg_s"])
    a = SW.in_order(a) if len(a) else a
    if a.empty:
        return
    d.md("### Attempts per maneuver")
    d.md(
        "Candidate start times solved per maneuver (`wait_attempts`, every outcome); `attempts_k`: maneuvers that solved k. "
        "A search that finds nothing feasible uses its whole budget."
    )
    cats = [col for col in a.columns if col.startswith("attempts_")]
    p = stacked_shares(
        a,
        d.fig_path("wait_attempts"),
        x="rate_deg_s",
        categories=cats,
        panel="behaviour",
        title="Candidates solved per maneuver",
        legend_title="attempts",
    )
    d.fig(p, "attempts per maneuver")
    d.table("wait_attempts", a, "Attempts per maneuver per start rule and rate")


def _times(c: Campaign, d: Doc, df: pd.DataFrame) -> None:
    on = [a for a in c.axes if a not in ("strategy", "wait_criterion")] + ["sample", "seed"]
    if not (df["behaviour"] == SW.NOWAIT).any():
        d.md("No nowait jobs to pair the waiting ones with: the extra solve time is not computed.")
        return
    spent = [pd.to_numeric(df[col], errors="coerce").fillna(0.0) for col in ("verify_time", "post_capture_time") if col in df]
    dd = df.assign(guidance_time=pd.to_numeric(df["total_time"], errors="coerce") - sum(spent))
    p = SW.pairs(dd, "total_time", on)
    if p.empty:
        return
    d.md("### Extra solve time of waiting")
    d.md(
        "Each waiting job paired with the nowait job of the same " + ", ".join(f"`{a}`" for a in on) + ": the ratio "
        "`total_time(wait) / total_time(nowait)` (the solver's own total, its forward simulations included) and the same "
        "for the guidance alone (`total_time - verify_time - post_capture_time`, `guidance_*`); median and 90th "
        "percentile per rate, every outcome. Timings depend on the machine's load when the campaign ran."
    )
    p = SW.in_order(p)
    t = SW.ratio_table(p, ["behaviour", "rate_deg_s"])
    g = SW.ratio_table(SW.pairs(dd, "guidance_time", on), ["behaviour", "rate_deg_s"])
    t = t.merge(
        g.drop(columns=["pairs"]).rename(columns=lambda col: col if col in ("behaviour", "rate_deg_s") else f"guidance_{col}"),
        on=["behaviour", "rate_deg_s"],
        how="left",
    )
    t = SW.in_order(t)
    overall = SW.in_order(SW.ratio_table(p, ["behaviour"]), ["behaviour"])
    d.items(
        [
            f"`{r.behaviour}`, every rate: median ratio {r.ratio_median:.3g}, 90th percentile {r.ratio_p90:.3g} ({r.pairs} pairs)"
            for r in overall.itertuples()
        ]
    )
    fig = boxes(
        p,
        d.fig_path("wait_time_ratio"),
        series=["behaviour"],
        title="Solve time of waiting over nowait, paired jobs",
        panels=[Panel("ratio", "total_time(wait) / total_time(nowait) [-]", log=True, refs=((1.0, "same time"),))],
        ncols=1,
    )
    d.fig(fig, "wait time ratio")
    d.table("wait_time_ratio", t, "Solve-time ratio wait / nowait on paired jobs per start rule and rate (times in s)")


def _search(d: Doc, df: pd.DataFrame) -> None:
    ch = SW.choice(df, ["rate_deg_s"])
    if ch.empty:
        return
    d.md("### What the search tried and chose")
    d.md(
        "The search tries t_start = 0 first (the nowait maneuver), then the other start times by increasing |v_c^f| (eq. 23, "
        "the ranking proxy). `first`: it took t_start = 0; `later`: a later candidate; `none`: no feasible candidate within "
        "the budget."
    )
    p = stacked_shares(
        ch,
        d.fig_path("wait_choice"),
        x="rate_deg_s",
        categories=["first", "later", "none"],
        title="Start time the search chose",
        legend_title="chosen",
    )
    d.fig(p, "search choice")
    d.table("wait_choice", ch, "Start time chosen by the search per rate")
    cand = SW.candidates(df)
    t = SW.proxy_table(cand)
    fig = boxes(
        cand,
        d.fig_path("wait_candidates"),
        series=["outcome"],
        title="Ranking proxy of the candidates tried",
        panels=[Panel("v_c_f_norm", "$|v_c^f|$ of the candidate [m/s]", log=True)],
        ncols=1,
    )
    d.fig(fig, "search candidates")
    d.table("wait_candidates", t, f"|v_c^f| [m/s] of the {len(cand)} candidates the search tried, per rate and outcome")


def wait_strategies(c: Campaign, d: Doc) -> None:
    """The section; absent when no job waited."""
    if not (c.df["strategy"] == "wait").any():
        return
    df, exp, chosen = reference_subset(c, keep=("strategy", "wait_criterion", "t_f", "rate_deg_s"))
    d.md("## Wait strategies")
    d.md(f"Every start rule of the campaign: {BEHAVIOURS}. " + with_rows(chosen))
    _feasibility(d, df, exp)
    _attempts(d, df)
    _times(c, d, df)
    _search(d, df)
