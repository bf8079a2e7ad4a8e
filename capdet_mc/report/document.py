"""Documents of the report: Markdown blocks and tables collected by the sections, rendered through Jinja2
templates (``templates/``), the Markdown of the HTML page by markdown-it-py."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import jinja2
import numpy as np
import pandas as pd
from markdown_it import MarkdownIt
from markupsafe import Markup


def cell(v: Any, col: str = "") -> str:
    """A table cell as text: integers as they are, floats with 4 significant digits (percentages 1 decimal)."""
    if v is None or v is pd.NA or (isinstance(v, float) and not math.isfinite(v)):
        return ""
    if isinstance(v, bool | np.bool_):
        return str(bool(v))
    if isinstance(v, int | np.integer):
        return str(int(v))
    if isinstance(v, float | np.floating):
        v = float(v)
        if col.endswith("_pct"):
            return f"{v:.1f}"
        return f"{v:.3e}" if v != 0 and (abs(v) < 1e-3 or abs(v) >= 1e5) else f"{v:.4g}"
    return str(v)


@cache
def templates() -> jinja2.Environment:
    """The report's templates (``capdet_mc/report/templates``); HTML ones autoescaped."""
    env = jinja2.Environment(
        loader=jinja2.PackageLoader("capdet_mc.report"),
        autoescape=jinja2.select_autoescape(["html"]),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
    )
    md = MarkdownIt("commonmark", {"html": False})
    env.filters["markdown"] = lambda text: Markup(md.render(text))
    env.filters["md_cell"] = lambda v: cell(v).replace("|", "\\|").replace("\n", " ")
    return env


@dataclass
class Table:
    """A table of a document: formatted cells (at most ``max_rows`` rows) and the CSV it is saved as."""

    df: pd.DataFrame
    caption: str
    csv: str
    max_rows: int

    @property
    def header(self) -> list[str]:
        return [str(c) for c in self.df.columns]

    @property
    def n_rows(self) -> int:
        return len(self.df)

    @property
    def rows(self) -> list[list[str]]:
        return [[cell(v, c) for v, c in zip(r, self.header, strict=True)] for r in self.df.head(self.max_rows).itertuples(index=False)]

    @property
    def more(self) -> str:
        return f" (first {self.max_rows} of {len(self.df)} rows)" if len(self.df) > self.max_rows else ""


@dataclass
class Doc:
    """A report being written: Markdown blocks and tables in order, the figures and tables written so far."""

    out: Path
    parts: list[str | Table] = field(default_factory=list)
    figures: list[Path] = field(default_factory=list)
    tables: dict[str, pd.DataFrame] = field(default_factory=dict)

    def __post_init__(self) -> None:
        (self.out / "figures").mkdir(parents=True, exist_ok=True)
        (self.out / "tables").mkdir(parents=True, exist_ok=True)

    def md(self, text: str) -> None:
        """One Markdown block (heading, paragraph)."""
        self.parts.append(text)

    def items(self, lines: list[str]) -> None:
        if lines:
            self.md("\n".join(f"- {x}" for x in lines))

    def fig_path(self, name: str) -> Path:
        return self.out / "figures" / f"{name}.png"

    def fig(self, path: Path, alt: str) -> None:
        self.figures.append(path)
        self.md(f"![{alt}]({path.relative_to(self.out)})")

    def table(self, name: str, df: pd.DataFrame, caption: str, max_rows: int = 400) -> None:
        rel = f"tables/{name}.csv"
        df.to_csv(self.out / rel, index=False)
        self.tables[name] = df
        self.parts.append(Table(df, caption, rel, max_rows))
