"""Read a campaign results folder into one canonical table, tolerant of partial campaigns.

The report reads files only. A results folder holds Parquet part files (written by
``capdet-mc run``) and, where the campaign engine wrote them, the campaign file copy and the
list of expected job keys, from which the keys still missing per cell are counted.

Every column the report uses has a canonical name here (:data:`ALIASES`); the dataset's own
names (``capdet_mc.campaign.schema`` when it exists) are mapped onto them once, at load time.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..config import ConfigError

# canonical name -> names the dataset may use for it (first found wins)
ALIASES: dict[str, tuple[str, ...]] = {
    "key": ("key", "job_key"),
    "t_f": ("t_f", "maneuver.t_f"),
    "rate_deg_s": ("rate_deg_s", "target.rate_deg_s"),
    "strategy": ("strategy", "maneuver.strategy"),
    "maneuver": ("maneuver", "maneuver.kind", "kind"),
    "backend": ("backend", "guidance.backend"),
    "terminal_velocity": ("terminal_velocity", "maneuver.terminal_velocity"),
    "sample": ("sample", "maneuver.sample"),
    "seed": ("seed", "job_seed"),
    "status": ("status",),
    "failed_step": ("failed_step",),
    "message": ("message", "error", "error_message"),
    "step1_status": ("step1_status",),
    "step2_status": ("step2_status",),
    "step1_cost": ("step1_cost", "cost_step1", "j1"),
    "step2_cost": ("step2_cost", "cost_step2", "j2"),
    "step1_iterations": ("step1_iterations", "iterations_step1", "step1_iter"),
    "step2_iterations": ("step2_iterations", "iterations_step2", "step2_iter"),
    "step1_cost_history": ("step1_cost_history", "cost_history_step1"),
    "step2_cost_history": ("step2_cost_history", "cost_history_step2"),
    "step1_solve_time": ("step1_solve_time", "solve_time_step1"),
    "step2_solve_time": ("step2_solve_time", "solve_time_step2"),
    "step1_solver_time": ("step1_solver_time",),
    "step2_solver_time": ("step2_solver_time",),
    "step1_eps_rel": ("step1_eps_rel", "eps_rel_step1"),
    "step2_eps_rel": ("step2_eps_rel", "eps_rel_step2"),
    "wall_time": ("wall_time", "job_time", "elapsed", "total_time"),
    "u_m_f_norm": ("u_m_f_norm", "um_f_norm"),
    "contact_linear_mismatch": ("contact_linear_mismatch",),
    "contact_angular_mismatch": ("contact_angular_mismatch",),
    "h_r_norm": ("h_r_norm",),
    "h_r_normalized": ("h_r_normalized", "h_r_norm_normalized"),
    "h_comb_norm": ("h_comb_norm",),
    "t_start": ("t_start",),
    "finished_at": ("finished_at", "end_time", "timestamp"),
    "schema_version": ("schema_version",),
}

#: the axes a cell may be swept over, in display order (others found in the data are appended)
KNOWN_AXES = ("maneuver", "terminal_velocity", "backend", "strategy", "t_f", "rate_deg_s")

#: Table 1 convergence thresholds (relative cost change), used when the data does not say
DEFAULT_EPS = {1: 1e-4, 2: 0.02}


@dataclass
class Campaign:
    """A campaign as the report sees it.

    ``df``: one row per job key (the latest row when a key was run twice), canonical columns.
    ``expected``: one row per expected key with the cell axis columns, or None when the folder
    does not say which keys the campaign holds. ``axes``: the cell axis columns present.
    """

    path: Path
    name: str
    df: pd.DataFrame
    axes: list[str]
    expected: pd.DataFrame | None
    thresholds: dict[int, float]
    notes: list[str] = field(default_factory=list)
    config: dict[str, Any] | None = None

    @property
    def n_expected(self) -> int | None:
        return None if self.expected is None else len(self.expected)

    @property
    def n_missing(self) -> int | None:
        if self.expected is None:
            return None
        if "key" in self.expected and "key" in self.df:
            return int((~self.expected["key"].isin(set(self.df["key"]))).sum())
        return max(0, len(self.expected) - len(self.df))


# --------------------------------------------------------------------------- part files
def _part_files(root: Path) -> list[Path]:
    """Parquet files directly in root, hidden/temporary names (``.x``, ``_x``) excluded."""
    return sorted(p for p in root.glob("*.parquet") if p.is_file() and not p.name.startswith((".", "_")))


def _nested_campaigns(root: Path) -> list[str]:
    """Sub-folders that are campaign results folders themselves (e.g. ``results/`` was given)."""
    out = []
    for d in sorted(p for p in root.iterdir() if p.is_dir()):
        if (d / META_FILE).is_file() or any(d.glob("part-*.parquet")):
            out.append(d.name)
    return out


def _read_parts(files: list[Path], notes: list[str]) -> pd.DataFrame:
    import pyarrow.parquet as pq

    frames = []
    bad = []
    for f in files:
        try:
            t = pq.read_table(f)
        except Exception as e:  # a truncated part must not break reading the rest
            bad.append(f"{f.name} ({type(e).__name__})")
            continue
        frames.append(t.to_pandas())
    if bad:
        notes.append(
            f"{len(bad)} unreadable part file(s) skipped: " + ", ".join(bad[:5]) + (" ..." if len(bad) > 5 else "")
        )
    frames = [f for f in frames if len(f)]
    if not frames:
        return pd.DataFrame()
    return pd.concat(frames, ignore_index=True, sort=False)


def _read_with_engine(root: Path, notes: list[str]) -> pd.DataFrame | None:
    """The campaign engine's own dataset reader, when it offers one."""
    try:
        from ..campaign import store  # type: ignore[attr-defined]
    except Exception:
        return None
    bad: list[str] = []

    def on_bad(path: Path, reason: str) -> None:
        bad.append(f"{Path(path).name} ({reason.splitlines()[0][:80]})")

    for name in ("read_results", "read_dataset", "load_dataset"):
        fn = getattr(store, name, None)
        if callable(fn):
            if not any(root.glob("part-*.parquet")):
                return None
            try:
                try:
                    out = fn(root, on_bad=on_bad)
                except TypeError:
                    out = fn(root)
                if bad:
                    notes.append(
                        f"{len(bad)} unreadable part file(s) skipped: "
                        + ", ".join(bad[:5])
                        + (" ..." if len(bad) > 5 else "")
                    )
            except Exception as e:  # fall back to reading the part files ourselves
                notes.append(f"campaign reader failed ({type(e).__name__}: {e}); read the part files directly")
                return None
            if hasattr(out, "to_pandas"):
                out = out.to_pandas()
            return out if isinstance(out, pd.DataFrame) else None
    return None


# --------------------------------------------------------------------------- canonical columns
def _schema_names() -> dict[str, str]:
    """Canonical name -> dataset column name from capdet_mc.campaign.schema, when it exists."""
    try:
        from ..campaign import schema  # type: ignore[attr-defined]
    except Exception:
        return {}
    names: set[str] = set()
    sch = getattr(schema, "SCHEMA", None) or getattr(schema, "schema", None)
    if sch is not None and hasattr(sch, "names"):
        names |= set(sch.names)
    out = {}
    for canon, cands in ALIASES.items():
        for c in cands:
            if c in names:
                out[canon] = c
                break
    return out


def canonicalize(raw: pd.DataFrame) -> pd.DataFrame:
    """Rename the dataset's columns to the canonical names; unknown columns are kept as they are."""
    rename: dict[str, str] = {}
    taken = set()
    for canon, cands in ALIASES.items():
        for c in cands:
            if c in raw.columns and c not in taken:
                rename[c] = canon
                taken.add(c)
                break
    df = raw.rename(columns=rename)
    df = df.loc[:, ~df.columns.duplicated()]
    for c in ("t_f", "rate_deg_s"):
        if c in df:
            df[c] = pd.to_numeric(df[c], errors="coerce")
    for c in ("strategy", "maneuver", "backend", "terminal_velocity", "status"):
        if c in df:
            df[c] = df[c].astype("string").astype(object)
    if "status" in df:
        df["status"] = df["status"].map(lambda s: str(s).lower() if isinstance(s, str) else s)
    return df


def _dedupe(df: pd.DataFrame, notes: list[str]) -> pd.DataFrame:
    if "key" not in df or df.empty:
        return df
    dup = df["key"].duplicated(keep=False)
    if not dup.any():
        return df
    order = [c for c in ("attempt", "finished_at") if c in df]
    if order:
        df = df.sort_values(order, kind="stable", na_position="first")
    n = int(df["key"].duplicated().sum())
    notes.append(f"{n} job key(s) appear more than once (re-run); the latest row of each is used")
    return df.drop_duplicates("key", keep="last").reset_index(drop=True)


# --------------------------------------------------------------------------- campaign files
def _load_json_or_yaml(p: Path) -> Any:
    text = p.read_text()
    if p.suffix == ".json":
        return json.loads(text)
    import yaml

    return yaml.safe_load(text)


META_FILE = "_campaign.json"  # written by the campaign engine (capdet_mc.campaign.store)
#: scenario path of a sweep axis -> canonical column
AXIS_PATHS = {
    "maneuver.t_f": "t_f",
    "target.rate_deg_s": "rate_deg_s",
    "maneuver.strategy": "strategy",
    "maneuver.kind": "maneuver",
    "guidance.backend": "backend",
    "maneuver.terminal_velocity": "terminal_velocity",
}


def _read_meta(root: Path, notes: list[str]) -> dict[str, Any] | None:
    p = root / META_FILE
    if not p.is_file():
        return None
    try:
        meta = json.loads(p.read_text())
    except (OSError, ValueError) as e:
        notes.append(f"{META_FILE}: unreadable ({type(e).__name__}); expected keys unknown")
        return None
    return meta if isinstance(meta, dict) else None


def _expected_from_meta(meta: dict[str, Any]) -> pd.DataFrame | None:
    """Every key of the campaign, with its cell axes, from the engine's ``_campaign.json``."""
    import itertools

    axes = meta.get("axes")
    samples = meta.get("samples")
    labels = meta.get("cells")
    if not isinstance(axes, list) or not isinstance(samples, int) or not isinstance(labels, list):
        return None
    paths = [str(a.get("path")) for a in axes]
    combos = list(itertools.product(*[list(a.get("values") or []) for a in axes]))
    if len(combos) != len(labels):
        return None
    cols = [AXIS_PATHS.get(pth, pth) for pth in paths]
    rows = []
    combos = [tuple(json.dumps(v) if isinstance(v, list | dict) else v for v in c) for c in combos]
    for s in range(samples):
        for label, combo in zip(labels, combos, strict=True):
            key = f"{label}|sample={s}" if label else f"sample={s}"
            rows.append((key, s, *combo))
    exp = pd.DataFrame(rows, columns=["key", "sample", *cols])
    for c in ("t_f", "rate_deg_s"):
        if c in exp:
            exp[c] = pd.to_numeric(exp[c], errors="coerce")
    for c in ("strategy", "maneuver", "backend", "terminal_velocity"):
        if c in exp:
            exp[c] = exp[c].astype(str)
    return exp


def _find_config(root: Path) -> tuple[dict[str, Any] | None, Path | None]:
    for name in ("_campaign.yaml", "campaign.yaml", "campaign.yml", "campaign.json"):
        for p in [root / name, root / ".campaign" / name, *root.glob(f"*/{name}")]:
            if p.is_file():
                try:
                    data = _load_json_or_yaml(p)
                except Exception:
                    continue
                if isinstance(data, dict):
                    return data, p
    return None, None


def _find_expected(root: Path, meta: dict[str, Any] | None, notes: list[str]) -> pd.DataFrame | None:
    """The campaign's expected keys, from the engine's ``_campaign.json`` or a manifest (or None)."""
    if meta is not None:
        exp = _expected_from_meta(meta)
        if exp is not None:
            return exp
        notes.append(f"{META_FILE} does not list the campaign's cells; expected keys unknown")
    for name in ("manifest.parquet", "manifest.json", "keys.json", "expected.json", "manifest.csv", "keys.csv"):
        for p in [root / name, root / ".campaign" / name, root / "_manifest" / name]:
            if not p.is_file():
                continue
            try:
                if p.suffix == ".parquet":
                    out: Any = pd.read_parquet(p)
                elif p.suffix == ".csv":
                    out = pd.read_csv(p)
                else:
                    out = json.loads(p.read_text())
            except Exception as e:
                notes.append(f"{p.name}: unreadable ({type(e).__name__}); expected keys unknown")
                return None
            exp = _as_expected(out)
            if exp is not None:
                return exp
    return None


def _as_expected(obj: Any) -> pd.DataFrame | None:
    if obj is None:
        return None
    if isinstance(obj, dict):
        for k in ("jobs", "keys", "expected"):
            if k in obj:
                return _as_expected(obj[k])
        return None
    if isinstance(obj, list):
        if not obj:
            return pd.DataFrame({"key": []})
        if isinstance(obj[0], dict):
            obj = pd.DataFrame(obj)
        else:
            obj = pd.DataFrame({"key": [str(x) for x in obj]})
    if isinstance(obj, pd.DataFrame):
        return canonicalize(obj)
    return None


def _thresholds(df: pd.DataFrame, config: dict[str, Any] | None) -> dict[int, float]:
    out = dict(DEFAULT_EPS)
    for k in (1, 2):
        col = f"step{k}_eps_rel"
        if col in df:
            v = pd.to_numeric(df[col], errors="coerce").dropna()
            if len(v):
                out[k] = float(v.median())
                continue
        v = (
            _dig(config, ("definition", "base_scenario", "guidance", f"step{k}", "eps_rel"))
            or _dig(config, ("base", "guidance", f"step{k}", "eps_rel"))
            or _dig(config, ("scenario", "guidance", f"step{k}", "eps_rel"))
            or _dig(config, ("overrides", f"guidance.step{k}.eps_rel"))
            or _dig(config, ("overrides", "guidance", f"step{k}", "eps_rel"))
            or _dig(config, ("guidance", f"step{k}", "eps_rel"))
        )
        if isinstance(v, int | float) and v > 0:
            out[k] = float(v)
    return out


def _dig(d: Any, path: tuple[str, ...]) -> Any:
    for p in path:
        if not isinstance(d, dict) or p not in d:
            return None
        d = d[p]
    return d


# --------------------------------------------------------------------------- entry point
def load_campaign(results_dir: str | Path) -> Campaign:
    """Load a campaign results folder; ConfigError (one line) when there is nothing to report."""
    root = Path(results_dir)
    if not root.exists():
        raise ConfigError(f"{root}: no such results folder")
    if not root.is_dir():
        raise ConfigError(f"{root}: not a folder (expected a campaign results folder)")
    notes: list[str] = []
    raw = _read_with_engine(root, notes)
    if raw is None:
        files = _part_files(root)
        if not files:
            nested = _nested_campaigns(root)
            if nested:
                raise ConfigError(
                    f"{root}: no results in it, but campaign folder(s) {', '.join(nested[:6])} inside; pass one"
                )
            raise ConfigError(f"{root}: no Parquet results found (expected the output folder of 'capdet-mc run')")
        raw = _read_parts(files, notes)
    if raw is None or raw.empty:
        raise ConfigError(f"{root}: the results folder holds no readable job rows")
    df = canonicalize(raw)
    if "status" not in df:
        raise ConfigError(f"{root}: the dataset has no 'status' column (not a capdet-mc campaign?)")
    df = _dedupe(df, notes)
    meta = _read_meta(root, notes)
    config, _ = _find_config(root)
    expected = _find_expected(root, meta, notes)
    extra = _extra_axes(df, config)
    known = [a for a in KNOWN_AXES if a in df.columns]
    if expected is not None:
        expected = _complete_expected(expected, df, known + extra, notes)

    def varies(a: str) -> bool:
        n = df[a].nunique(dropna=True)
        if expected is not None and a in expected:
            n = max(n, expected[a].nunique(dropna=True))
        return n > 1 or a in ("strategy", "t_f", "rate_deg_s")

    axes = [a for a in known if varies(a)] + extra
    name = str((meta or {}).get("name") or (config or {}).get("name") or root.name)
    if "h_r_normalized" not in df and "h_r_norm" in df:
        notes.append(
            "|h_r| normalised by the chaser's largest moment of inertia is not in the dataset: Fig. 7B skipped"
        )
    return Campaign(
        path=root.resolve(),
        name=name,
        df=df,
        axes=axes,
        expected=expected,
        thresholds=_thresholds(df, {**(config or {}), **(meta or {})}),
        notes=notes,
        config=config,
    )


def _extra_axes(df: pd.DataFrame, config: dict[str, Any] | None) -> list[str]:
    """Sweep axes that are not one of the known ones (e.g. a limit), from ``axes_json`` or the file.

    Such an axis becomes a column named by its dotted scenario path (e.g. ``limits.force_max``).
    """
    out: list[str] = []
    if "axes_json" in df:
        parsed = df["axes_json"].map(_json_or_empty)
        names: list[str] = []
        for d in parsed:
            for k in d:
                if k not in names:
                    names.append(k)
        for k in names:
            canon = next((c for c, al in ALIASES.items() if k in al), None)
            if canon in KNOWN_AXES:
                continue
            col = canon or k
            vals = parsed.map(lambda d, k=k: d.get(k))
            if vals.map(lambda v: isinstance(v, list | dict)).any():
                vals = vals.map(lambda v: json.dumps(v) if isinstance(v, list | dict) else v)
            if vals.nunique(dropna=False) > 1 and col not in df:
                df[col] = vals
                out.append(col)
        if out:
            return out
    sweep = _dig(config, ("sweep",)) or _dig(config, ("axes",))
    if isinstance(sweep, dict):
        for k in sweep:
            canon = next((c for c, al in ALIASES.items() if k in al), k)
            if canon in KNOWN_AXES:
                continue
            for cand in (k, k.replace(".", "_"), k.split(".")[-1]):
                if cand in df.columns and cand not in out:
                    out.append(cand)
                    break
    return out


def _json_or_empty(x: Any) -> dict[str, Any]:
    if not isinstance(x, str) or not x:
        return {}
    try:
        d = json.loads(x)
    except ValueError:
        return {}
    return d if isinstance(d, dict) else {}


def _complete_expected(exp: pd.DataFrame, df: pd.DataFrame, axes: list[str], notes: list[str]) -> pd.DataFrame | None:
    """Give the expected keys their cell axes (from the rows when the manifest lists keys only)."""
    have = [a for a in axes if a in exp.columns]
    if len(have) == len(axes):
        for c in ("t_f", "rate_deg_s"):
            if c in exp:
                exp[c] = pd.to_numeric(exp[c], errors="coerce")
        return exp
    if "key" in exp and "key" in df:
        merged = exp[["key"]].merge(df[["key"] + axes], on="key", how="left")
        if merged[axes].isna().any(axis=None):
            parsed = _parse_keys(merged.loc[merged[axes].isna().any(axis=1), "key"], axes)
            if parsed is not None:
                merged.loc[parsed.index, axes] = parsed[axes]
        if merged[axes].isna().any(axis=None):
            notes.append(
                "the cells of some missing keys are unknown; missing counts are given for the whole campaign only"
            )
        return merged
    return None


def _parse_keys(keys: pd.Series, axes: list[str]) -> pd.DataFrame | None:
    """Cell axes from key strings of the form ``a=1/b=x/...`` or ``a=1,b=x`` (best effort)."""
    rows = {}
    for i, k in keys.items():
        items = {}
        for tok in str(k).replace("/", ",").replace(";", ",").replace("|", ",").split(","):
            if "=" in tok:
                a, b = tok.split("=", 1)
                items[a.strip()] = b.strip()
        if not items:
            return None
        rows[i] = {a: _num(items.get(a, items.get(a.split("_")[0]))) for a in axes}
    return pd.DataFrame.from_dict(rows, orient="index")


def _num(x: Any) -> Any:
    if x is None:
        return np.nan
    try:
        v = float(x)
        return v if math.isfinite(v) else x
    except (TypeError, ValueError):
        return x
