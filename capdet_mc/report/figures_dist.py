"""Distribution figures of the campaign report: box plots per tumbling rate (one box per series side by side) and
stacked shares. Same style and conventions as :mod:`.figures`: a table or frame in, a PNG path out."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.patches import Patch

from .figures import RATE_LABEL, SERIES_COLORS, color_of, fmt, plt, save_figure, style


@dataclass(frozen=True)
class Panel:
    """One axes of :func:`boxes`: the frame column, its y label, a scale applied to the values, a log y axis, and
    horizontal reference lines (value after scaling, label)."""

    column: str
    ylabel: str
    scale: float = 1.0
    log: bool = False
    refs: tuple[tuple[float, str], ...] = ()


def _series_labels(df: pd.DataFrame, series: Sequence[str]) -> pd.Series:
    if not series:
        return pd.Series("all", index=df.index)
    return df[list(series)].astype(str).agg(", ".join, axis=1)


def boxes(
    df: pd.DataFrame,
    path: Path,
    *,
    panels: Sequence[Panel],
    series: Sequence[str],
    title: str,
    x: str = "rate_deg_s",
    xlabel: str = RATE_LABEL,
    ncols: int = 2,
    floor: float = 1e-12,
) -> Path:
    """Per panel, box plots of the panel's column at each ``x`` value, one box per ``series`` combination (box:
    quartiles, whiskers 5-95 %, dots beyond; the count under each box). Log panels draw values <= ``floor`` at it."""
    labels = _series_labels(df, series)
    order = list(dict.fromkeys(labels))
    xs = sorted(df[x].dropna().unique()) if x in df else []
    nrows = (len(panels) + ncols - 1) // ncols
    ncols = min(ncols, len(panels))
    with style():
        fig, axes = plt.subplots(
            nrows, ncols, figsize=(max(5.2, 0.55 * len(xs) * max(1, len(order)) + 2.4) * ncols, 3.9 * nrows + 0.6), squeeze=False
        )
        for ax, p in zip(axes.ravel(), panels, strict=False):
            v_all = pd.to_numeric(df[p.column], errors="coerce") * p.scale if p.column in df else pd.Series(dtype=float)
            w = 0.8 / max(1, len(order))
            drawn = clipped = 0
            for i, s in enumerate(order):
                data, pos = [], []
                for j, xv in enumerate(xs):
                    v = v_all[(labels == s) & (df[x] == xv)].to_numpy(float)
                    v = v[np.isfinite(v)]
                    if p.log:
                        clipped += int((v <= floor).sum())
                        v = np.clip(v, floor, None)
                    if v.size:
                        data.append(v)
                        pos.append(j + (i - (len(order) - 1) / 2) * w)
                if not data:
                    continue
                drawn += 1
                bp = ax.boxplot(
                    data,
                    positions=pos,
                    widths=0.9 * w,
                    whis=(5, 95),
                    patch_artist=True,
                    manage_ticks=False,
                    flierprops={"markersize": 2.5, "alpha": 0.5},
                    medianprops={"color": "black"},
                )
                for patch in bp["boxes"]:
                    patch.set_facecolor(color_of(s, order))
                    patch.set_alpha(0.65)
                for xp, v in zip(pos, data, strict=True):
                    ax.annotate(
                        f"{v.size}",
                        (xp, 1),
                        xycoords=("data", "axes fraction"),
                        xytext=(0, 2),
                        textcoords="offset points",
                        ha="center",
                        va="bottom",
                        fontsize=6.5,
                        color="0.3",
                    )
            for val, lab in p.refs:
                ax.axhline(val, color="black", linestyle="--", linewidth=1.0, label=lab)
            if p.log:
                ax.set_yscale("log")
                lo, hi = ax.get_ylim()
                if drawn and hi < 3 * lo:  # (almost) constant values: show a decade around them, not rounding noise
                    mid = float(np.sqrt(lo * hi))
                    ax.set_ylim(mid / 3.2, mid * 3.2)
            ax.set_xticks(range(len(xs)))
            ax.set_xticklabels([fmt(float(v)) if isinstance(v, int | float | np.floating) else str(v) for v in xs])
            ax.set_xlim(-0.6, len(xs) - 0.4)
            ax.set_xlabel(xlabel + "\n(small numbers above: cases behind each box)")
            ax.set_ylabel(p.ylabel + (f"\n({clipped} values <= {floor:g} drawn at it)" if clipped else ""))
            if not drawn:
                ax.text(0.5, 0.5, "no data", transform=ax.transAxes, ha="center", color="0.4")
            handles = [Patch(facecolor=color_of(s, order), alpha=0.65, label=s) for s in order] if len(order) > 1 else []
            h, lab = ax.get_legend_handles_labels()
            if handles or h:
                ax.legend(handles=handles + h, loc="best", fontsize=8)
        for ax in axes.ravel()[len(panels) :]:
            ax.set_visible(False)
        fig.suptitle(title + " (box: quartiles, whiskers: 5-95 %)", fontsize=12)
        fig.tight_layout(h_pad=2.0)
        return save_figure(fig, path)


def stacked_shares(
    table: pd.DataFrame,
    path: Path,
    *,
    x: str,
    categories: Sequence[str],
    title: str,
    panel: str | None = None,
    xlabel: str = RATE_LABEL,
    legend_title: str = "",
) -> Path:
    """Stacked bars of the share (percent) of each category's count per ``x`` value, one axes per ``panel`` value;
    the total count above each bar."""
    panels = [None] if panel is None else list(dict.fromkeys(table[panel]))
    with style():
        fig, axes = plt.subplots(1, len(panels), figsize=(max(6.0, 4.8 * len(panels)), 4.0), squeeze=False, sharey=True)
        for ax, pv in zip(axes[0], panels, strict=True):
            t = (table if pv is None else table[table[panel] == pv]).sort_values(x)
            xs = np.arange(len(t))
            counts = t[list(categories)].apply(pd.to_numeric, errors="coerce").fillna(0).to_numpy(float)
            total = counts.sum(axis=1)
            share = 100.0 * counts / np.where(total > 0, total, 1.0)[:, None]
            bottom = np.zeros(len(t))
            for k, c in enumerate(categories):
                ax.bar(
                    xs,
                    share[:, k],
                    bottom=bottom,
                    color=SERIES_COLORS[k % len(SERIES_COLORS)],
                    edgecolor="0.3",
                    linewidth=0.4,
                    label=str(c),
                )
                bottom += share[:, k]
            for xv, n in zip(xs, total, strict=True):
                ax.text(xv, 101, f"{int(n)}", ha="center", va="bottom", fontsize=7, color="0.3")
            ax.set_xticks(xs)
            ax.set_xticklabels([fmt(float(v)) if isinstance(v, int | float | np.floating) else str(v) for v in t[x]])
            ax.set_ylim(0, 110)
            ax.set_xlabel(xlabel + "\n(small numbers: jobs behind each bar)")
            ax.set_title(title if pv is None else f"{title}\n{panel} = {pv}", fontsize=10)
        axes[0][0].set_ylabel("share of jobs [%]")
        h, lab = axes[0][-1].get_legend_handles_labels()
        fig.legend(h, lab, loc="center left", bbox_to_anchor=(1.0, 0.5), title=legend_title or None)
        fig.tight_layout()
        return save_figure(fig, path)
