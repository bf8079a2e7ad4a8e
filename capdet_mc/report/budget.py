"""The disturbance budget section of the campaign report (Sec. 5.2, assumption A.2): the dynamics
the plan neglects as shares of the chaser's largest acceleration F_max / m_c (``budget_*`` columns,
:mod:`capdet_mc.verification.orbit`), and, when verification ran with ``verify.orbit``, the verified share with the
orbit on (column ``orbit`` of the report frame, :func:`capdet_mc.report.data.orbit_label`)."""

from __future__ import annotations

import pandas as pd

from . import figures as F
from . import stats as S
from .common import present, quantile_table, reference_subset, with_rows
from .data import Campaign
from .document import Doc
from .figures_dist import Panel, boxes

#: column, label
BUDGETS = (
    ("budget_cw_500km", "Clohessy-Wiltshire at 500 km"),
    ("budget_cw_geo", "Clohessy-Wiltshire at GEO"),
    ("budget_tidal_500km", "tidal term at 500 km"),
    ("budget_drag", "differential drag at 500 km"),
)


def _verified_with_orbit(d: Doc, df: pd.DataFrame, exp: pd.DataFrame) -> None:
    if not (df["orbit"] != "none").any() or not S.verdicts(df).notna().any():
        return
    d.md("### Verified share with the orbit switched on")
    by = ["orbit", "rate_deg_s"]
    t = S.verified_feasibility(df, by, exp)
    t = t.assign(_on=t["orbit"] != "none").sort_values(["_on", *by]).drop(columns="_on").reset_index(drop=True)  # none first
    others = sorted(set(df["orbit"]) - {"none"})
    d.md(
        "The verdict of the tracking check when the verification simulations add the relative orbital dynamics (and "
        "drag) of `verify.orbit` ("
        + ", ".join(others)
        + ")"
        + ("; `none`: the same plans' jobs without it" if "none" in set(df["orbit"]) else "")
        + "."
    )
    long = t[[*by, "decided", "verified_pct", "verified_ci95_lo_pct", "verified_ci95_hi_pct"]].set_axis(
        [*by, "decided", "feasible_pct", "ci95_lo_pct", "ci95_hi_pct"], axis=1
    )
    p = F.grouped_feasibility(
        long,
        "rate_deg_s",
        "orbit",
        d.fig_path("orbit_verified"),
        xlabel=F.RATE_LABEL,
        title="Feasible and verified, per orbit of the verification",
    )
    d.fig(p, "verified share per orbit")
    d.table("orbit_verified", t, "Feasible and feasible-and-verified per orbit of the verification simulations and rate")


def disturbance_budget(c: Campaign, d: Doc) -> None:
    """The section; absent when the dataset has no budget column with a value."""
    cols = [(col, label) for col, label in BUDGETS if present(c.df, col)]
    if not cols:
        return
    keep = ("strategy", "wait_criterion", "t_f", "rate_deg_s", *(a for a in c.axes if a.startswith("verify.orbit")))
    df, exp, chosen = reference_subset(c, keep=keep)
    feas = df[S.categorize(df) == "feasible"]
    d.md("## Disturbance budget (assumption A.2)")
    d.md(
        "The accelerations the plan neglects, as shares of the chaser's largest acceleration F_max / m_c, from each feasible "
        "plan's own relative position and velocity: the Clohessy-Wiltshire estimate 3 n^2 r + 2 n r_dot at 500 km and at "
        "GEO, its tidal part 2 n^2 r at 500 km, and the worst-case differential drag at 500 km; every t_f and start rule "
        "pooled. The paper estimates 1.9 % (500 km) and 0.12 % (GEO) at 10 deg/s. " + with_rows(chosen)
    )
    p = boxes(
        feas,
        d.fig_path("disturbance_budget"),
        series=[],
        title="Disturbance budget of the feasible plans",
        panels=[Panel(col, f"{label}\n[% of F_max / m_c]", scale=100.0, log=True) for col, label in cols],
    )
    d.fig(p, "disturbance budget")
    t = quantile_table(feas, [col for col, _ in cols], ["rate_deg_s"], "quantity")
    top = feas.loc[feas["rate_deg_s"] == feas["rate_deg_s"].max()] if len(feas) else feas
    d.items(
        [
            f"`{col}` at {top['rate_deg_s'].iloc[0]:g} deg/s: median {100 * top[col].median():.3g} %, largest {100 * top[col].max():.3g} %"
            for col, _ in cols
            if len(top) and top[col].notna().any()
        ]
    )
    d.table("disturbance_budget", t, "Disturbance budget (share of F_max / m_c, not percent) per rate, feasible plans")
    _verified_with_orbit(d, df, exp)
