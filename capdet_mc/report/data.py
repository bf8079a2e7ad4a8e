"""A campaign results folder as the report sees it, read through the campaign's own store and schema.

The folder is the output of ``capdet-mc run``: ``_campaign.json`` (written by
:func:`capdet_mc.campaign.store.init_output`) says which keys the campaign holds, and the part files
hold the rows (:data:`capdet_mc.campaign.schema.SCHEMA`, read by :func:`capdet_mc.campaign.store.read_results`,
one row per key: its latest attempt). The report's frame has the schema's columns, plus one column per
swept axis that is not a schema column (named by its dotted scenario path, e.g. ``limits.force_max``).
"""

from __future__ import annotations

import itertools
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from ..campaign import store
from ..config import ConfigError

#: scenario path of a sweep axis -> its schema column; any other axis is a column named by its path
AXIS_COLUMNS = {
    "maneuver.kind": "maneuver",
    "maneuver.terminal_velocity": "terminal_velocity",
    "guidance.backend": "backend",
    "maneuver.strategy": "strategy",
    "maneuver.t_f": "t_f",
    "target.rate_deg_s": "rate_deg_s",
}
#: the schema's axis columns in display order
KNOWN_AXES = tuple(AXIS_COLUMNS.values())
#: axes a cell is always broken down by (Figs. 7-9 are drawn over them), swept or not
ALWAYS_AXES = ("strategy", "t_f", "rate_deg_s")


@dataclass
class Campaign:
    """``df``: one row per job key that has a result; ``expected``: one row per key of the campaign, with
    its cell axis columns; ``axes``: the cell axis columns (those that vary, and :data:`ALWAYS_AXES`);
    ``thresholds``: the convergence thresholds (relative cost change) of step 1 and step 2."""

    path: Path
    name: str
    df: pd.DataFrame
    axes: list[str]
    expected: pd.DataFrame
    thresholds: dict[int, float]
    notes: list[str] = field(default_factory=list)

    @property
    def n_expected(self) -> int:
        return len(self.expected)

    @property
    def n_missing(self) -> int:
        return int((~self.expected["key"].isin(set(self.df["key"]))).sum())


def _axis_value(v: Any) -> Any:
    """An axis value as a frame cell: lists (e.g. a vector field) as their JSON text."""
    return json.dumps(v) if isinstance(v, list | dict) else v


def _expected(meta: dict[str, Any]) -> pd.DataFrame:
    """Every key of the campaign with its sample and every axis column: the swept ones from the cells of
    ``_campaign.json``, the others from its resolved base scenario."""
    axes = meta["axes"]
    columns = [AXIS_COLUMNS.get(a["path"], a["path"]) for a in axes]
    rows = []
    for s in range(int(meta["samples"])):
        for label, combo in zip(meta["cells"], itertools.product(*(a["values"] for a in axes)), strict=True):
            rows.append((f"{label}|sample={s}" if label else f"sample={s}", s, *map(_axis_value, combo)))
    exp = pd.DataFrame(rows, columns=["key", "sample", *columns])
    base = meta["base_scenario_resolved"]
    for path, col in AXIS_COLUMNS.items():
        if col not in exp:
            section, name = path.split(".")
            exp[col] = base[section][name]
    for col in ("t_f", "rate_deg_s"):
        exp[col] = exp[col].astype(float)
    return exp


def load_campaign(results_dir: str | Path) -> Campaign:
    """Load a campaign results folder; ConfigError (one line) when it is not one or holds no row."""
    root = Path(results_dir)
    if not root.is_dir():
        raise ConfigError(f"{root}: no such results folder (expected the output folder of 'capdet-mc run')")
    meta = store.read_meta(root)
    if meta is None:
        nested = sorted(d.name for d in root.iterdir() if (d / store.META_FILE).is_file())
        inside = f"; campaign folder(s) {', '.join(nested[:6])} inside: pass one" if nested else ""
        raise ConfigError(f"{root}: not a campaign results folder (no {store.META_FILE}{inside})")
    bad: list[str] = []
    table = store.read_results(root, on_bad=lambda p, why: bad.append(f"{p.name} ({why.splitlines()[0][:80]})"))
    if table.num_rows == 0:
        raise ConfigError(f"{root}: the results folder holds no readable job rows")
    df = table.to_pandas()
    notes = [f"{len(bad)} unreadable part file(s) skipped: " + ", ".join(bad[:5]) + (" ..." if len(bad) > 5 else "")] if bad else []
    expected = _expected(meta)
    extra = [a["path"] for a in meta["axes"] if a["path"] not in AXIS_COLUMNS and len(a["values"]) > 1]
    for path in extra:
        df[path] = df["axes_json"].map(lambda s, path=path: _axis_value(json.loads(s)[path]))
    axes = [a for a in KNOWN_AXES if a in ALWAYS_AXES or expected[a].nunique() > 1] + extra
    guidance = meta["base_scenario_resolved"]["guidance"]
    return Campaign(
        path=root.resolve(),
        name=str(meta["name"]),
        df=df,
        axes=axes,
        expected=expected,
        thresholds={k: float(guidance[f"step{k}"]["eps_rel"]) for k in (1, 2)},
        notes=notes,
    )
