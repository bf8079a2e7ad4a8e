"""The campaign report: report.md, report.html, a PNG per figure and a CSV per table.

:func:`build_report` recomputes every number from the dataset (:mod:`.sections`), writes each table as
CSV under ``tables/`` and inline in both documents, and each figure under ``figures/``. A section that
raises is a bug: the exception propagates (the command line makes it one line and exit code 1).
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import pandas as pd

from . import sections
from .data import Campaign
from .document import Doc, templates


@dataclass
class Report:
    index_md: Path
    index_html: Path
    figures: list[Path]
    tables: dict[str, pd.DataFrame]


def build_report(c: Campaign, out: Path) -> Report:
    """Write report.md, report.html, figures/ and tables/ of campaign ``c`` into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    doc = Doc(out)
    doc.md(f"# Campaign report: {c.name}")
    doc.md(
        f"Generated {datetime.now(UTC).strftime('%Y-%m-%d %H:%M UTC')} by `capdet-mc report` from the Parquet dataset; "
        "every number below is recomputed from it. Paper: Virgili-Llop & Romano 2019, Sec. 5, Figs. 7-10."
    )
    sections.write_all(c, doc)
    return write_documents(doc, out, c.name)


def write_documents(doc: Doc, out: Path, name: str) -> Report:
    """report.md and report.html in ``out`` from ``doc``'s parts; the Report of what was written."""
    md, page = out / "report.md", out / "report.html"
    md.write_text(templates().get_template("report.md").render(parts=doc.parts).rstrip("\n") + "\n")
    page.write_text(templates().get_template("report.html").render(parts=doc.parts, name=name))
    return Report(md, page, doc.figures, doc.tables)
