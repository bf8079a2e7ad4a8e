"""Statistics of the wait strategies (Sec. 4.4): attempts, paired solve-time ratios, the candidates the
search tried and which one it chose. Inputs are report frames (:mod:`.data`): ``behaviour`` is the start rule
(``nowait``, ``wait/u_m_f``, ``wait/search``), ``wait_json`` the search's record (every candidate tried, in order:
``t_start``, ``v_c_f_norm``, ``status``, ``failed_step``, ``step1_status``, ``step1_cost``; the chosen ``t_start``,
null when none was feasible)."""

from __future__ import annotations

import json
from collections.abc import Sequence

import numpy as np
import pandas as pd

from .stats import quantiles

NOWAIT = "nowait"
SEARCH = "wait/search"
#: display order of the start rules: the paper's two, then the search
ORDER = {NOWAIT: 0, "wait/u_m_f": 1, SEARCH: 2}


def in_order(t: pd.DataFrame, by: Sequence[str] = ("behaviour", "rate_deg_s")) -> pd.DataFrame:
    """``t`` sorted by start rule (:data:`ORDER`, others after) and then the other ``by`` columns."""
    rank = t["behaviour"].map(lambda b: ORDER.get(b, len(ORDER)))
    return t.assign(_rank=rank).sort_values(["_rank", *[b for b in by if b != "behaviour"]]).drop(columns="_rank").reset_index(drop=True)


def attempts(df: pd.DataFrame, by: Sequence[str]) -> pd.DataFrame:
    """Candidates solved per maneuver (``wait_attempts``) per group: n, mean, median, max, and ``attempts_k`` = the
    number of maneuvers that solved k candidates (every k from 1 to the largest seen)."""
    v = pd.to_numeric(df["wait_attempts"], errors="coerce")
    d = df.assign(_a=v)[v.notna()]
    if d.empty:
        return pd.DataFrame(columns=[*by, "n", "mean", "median", "max"])
    d = d.assign(_a=d["_a"].astype(int))
    g = d.groupby(list(by))["_a"]
    out = pd.DataFrame({"n": g.size(), "mean": g.mean(), "median": g.median(), "max": g.max()})
    counts = d.groupby([*by, "_a"]).size().unstack("_a", fill_value=0)
    for k in range(1, int(d["_a"].max()) + 1):
        out[f"attempts_{k}"] = counts[k] if k in counts else 0
    out = out.reset_index()
    for col in out.columns:
        if col.startswith("attempts_") or col in ("n", "max"):
            out[col] = out[col].fillna(0).astype(int)
    return out


def pairs(df: pd.DataFrame, value: str, on: Sequence[str], control: str = NOWAIT) -> pd.DataFrame:
    """Each waiting job with the ``control`` job of the same ``on`` values (same t_f, rate, sample, seed, other axes):
    the ``on`` columns, ``behaviour``, ``wait`` and ``nowait`` (the two ``value``s) and ``ratio`` = wait / nowait.
    Pairs without a positive finite value on both sides are left out."""
    v = pd.to_numeric(df[value], errors="coerce")
    d = df.assign(_v=v)[np.isfinite(v) & (v > 0)]
    ctrl = d[d["behaviour"] == control]
    if ctrl.duplicated(list(on)).any():
        raise ValueError(f"pairing on {list(on)} is ambiguous: several {control} jobs share those values")
    ctrl = ctrl[[*on, "_v"]].rename(columns={"_v": "nowait"})
    trt = d[(d["behaviour"] != control) & d["behaviour"].notna()][[*on, "behaviour", "_v"]].rename(columns={"_v": "wait"})
    p = trt.merge(ctrl, on=list(on), how="inner")
    return p.assign(ratio=p["wait"] / p["nowait"])


def ratio_table(p: pd.DataFrame, by: Sequence[str]) -> pd.DataFrame:
    """Per group of :func:`pairs`: pairs, median and 90th percentile of the ratio, the medians of both sides."""
    cols = [*by, "pairs", "ratio_median", "ratio_p90", "wait_median", "nowait_median"]
    if p.empty:
        return pd.DataFrame(columns=cols)
    g = p.groupby(list(by))
    out = pd.DataFrame(
        {
            "pairs": g.size(),
            "ratio_median": g["ratio"].median(),
            "ratio_p90": g["ratio"].quantile(0.9),
            "wait_median": g["wait"].median(),
            "nowait_median": g["nowait"].median(),
        }
    ).reset_index()
    out["pairs"] = out["pairs"].astype(int)
    return out[cols]


def candidates(df: pd.DataFrame, keep: Sequence[str] = ("rate_deg_s",)) -> pd.DataFrame:
    """Every candidate the search tried, one row each: the job's ``key`` and ``keep`` columns, ``rank`` (1 = tried
    first, t_start = 0), the candidate's fields, ``outcome`` (``feasible``, ``infeasible_<failed step>``, or its status)
    and ``chosen`` (it is the start time the search took)."""
    rows = []
    d = df[(df["behaviour"] == SEARCH) & df["wait_json"].notna()]
    for rec in d[["key", *keep, "wait_json"]].itertuples(index=False):
        w = json.loads(rec.wait_json)
        head = dict(zip(["key", *keep], rec[:-1], strict=True))
        chosen = w.get("t_start")
        picked = False
        for i, cand in enumerate(w.get("candidates", [])):
            st = cand["status"]
            outcome = f"infeasible_{cand['failed_step'] or '?'}" if st == "infeasible" else st
            is_chosen = bool(not picked and chosen is not None and st == "feasible" and cand["t_start"] == chosen)
            picked |= is_chosen
            rows.append(
                {
                    **head,
                    "rank": i + 1,
                    "t_start": cand["t_start"],
                    "v_c_f_norm": cand["v_c_f_norm"],
                    "status": st,
                    "failed_step": cand["failed_step"],
                    "step1_status": cand["step1_status"],
                    "step1_cost": cand["step1_cost"],
                    "outcome": outcome,
                    "chosen": is_chosen,
                }
            )
    cols = ["key", *keep, "rank", "t_start", "v_c_f_norm", "status", "failed_step", "step1_status", "step1_cost", "outcome", "chosen"]
    return pd.DataFrame(rows, columns=cols)


def choice(df: pd.DataFrame, by: Sequence[str]) -> pd.DataFrame:
    """Which start time the search took, per group: ``first`` (the first candidate, t_start = 0: the nowait
    maneuver), ``later`` (a later one), ``none`` (no feasible candidate within the budget), with shares (percent of
    the search jobs) and the median chosen start time among ``later``."""
    d = df[(df["behaviour"] == SEARCH) & df["wait_json"].notna()]
    chosen = d["wait_json"].map(lambda s: json.loads(s).get("t_start"))
    ts = pd.to_numeric(chosen, errors="coerce")
    kind = pd.Series(np.where(ts.isna(), "none", np.where(ts == 0, "first", "later")), index=d.index)
    g = pd.DataFrame(
        {"first": kind == "first", "later": kind == "later", "none": kind == "none", "_t": ts.where(kind == "later")}, index=d.index
    ).groupby([d[b] for b in by])
    out = g[["first", "later", "none"]].sum().astype(int)
    out.insert(0, "jobs", out.sum(axis=1))
    for col in ("first", "later", "none"):
        out[f"{col}_pct"] = 100.0 * out[col] / out["jobs"]
    out["later_t_start_median"] = g["_t"].median()
    return out.reset_index()


def proxy_table(cand: pd.DataFrame, by: Sequence[str] = ("rate_deg_s",)) -> pd.DataFrame:
    """|v_c^f| (the search's ranking proxy, m/s) of the candidates tried, per group and outcome (quantiles)."""
    if cand.empty:
        return pd.DataFrame(columns=[*by, "outcome", "n", "median", "q25", "q75", "p90", "max", "mean"])
    return quantiles(cand, "v_c_f_norm", [*by, "outcome"])
