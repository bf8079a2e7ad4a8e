"""``run_experiment``: N seeded closed-loop testbed runs and their files (the entry point of ``capdet-mc experiment``).

Files in ``out_dir`` (each written atomically, :mod:`capdet_mc.files`):

* ``telemetry.parquet``: one row per control-rate sample per run (columns of
  :func:`capdet_mc.experiment.loop.telemetry_columns` after ``run, plan_id, phase``, plus ``keepout_margin``):
  truth of both vehicles, the estimates, the plan in force (reference and feed-forward), the commands and what
  the actuators applied after allocation, modulation and saturation; table frame, SI, radians.
* ``replans.parquet``: one row per guidance solution (the one at t = 0 included, ``kind`` initial / replan): time,
  status, planarity, iterations and time of each step, wall compute time, costs.
* ``experiment.json``: ``runs: [...]`` with per run ``run, seed, maneuver, captured, capture_time,
  ee_error_at_capture, target_initial_rate_deg_s, replans, replan_time_median, replan_time_max, status`` and more
  (guidance status, constraint margins, dispersions). ``grasp_force_peak`` and ``combined_rate_deg_s`` are present
  only when a capture simulation (hook (b)) is given.
* the figures of :mod:`capdet_mc.experiment.figures` (``figures=True``).

Run i draws everything from ``numpy.random.default_rng(SeedSequence(seed, spawn_key=(i,)))``.
"""

from __future__ import annotations

import json
import platform
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .. import __version__
from ..files import atomic_write, atomic_write_bytes
from ..solve import solve_maneuver
from .config import ExperimentConfig, load_experiment
from .loop import CaptureFn, Planner, ReplanFn, RunResult, check_against_urdf, run_once

SCHEMA_VERSION = 1
MANEUVERS = ("capture_detumble", "capture_only")


def _write_parquet(path: Path, df: pd.DataFrame) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pandas(df, preserve_index=False)
    atomic_write(path, lambda fh: pq.write_table(table, fh))


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def run_experiment(config: ExperimentConfig | str | Path | None, runs: int, seed: int, out_dir: str | Path,
                   maneuver: str = "capture_detumble", *, planner: Planner = solve_maneuver, replan: ReplanFn | None = None,
                   capture: CaptureFn | None = None, figures: bool = True, t_end: float | None = None) -> dict[str, Any]:
    """Run ``runs`` closed-loop testbed runs and write the files listed in the module docstring; returns the
    experiment.json mapping. config: a config, a YAML path, or None (the defaults = campaigns/poseidyn.yaml).

    A run that fails (guidance status, missed capture, or an exception) is recorded with its status and the
    others go on. planner / replan / capture: the guidance from rest (the one pipeline by default) and the hooks
    (a) and (b) of :mod:`capdet_mc.experiment.loop`; t_end shortens every run (tests).
    """
    from ..config import ConfigError

    cfg = config if isinstance(config, ExperimentConfig) else load_experiment(config)
    if maneuver not in MANEUVERS:
        raise ConfigError(f"--maneuver: expected one of {', '.join(MANEUVERS)}, got '{maneuver}'")
    if runs < 1:
        raise ConfigError(f"--runs: expected a positive number of runs, got {runs}")
    check_against_urdf(cfg)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    results: list[RunResult] = [run_once(cfg, maneuver, i, seed, planner=planner, replan=replan, capture=capture, t_end=t_end)
                                for i in range(runs)]
    tel = pd.concat([r.telemetry for r in results if len(r.telemetry)], ignore_index=True) if any(
        len(r.telemetry) for r in results) else results[0].telemetry
    post = [r.post_capture for r in results if r.post_capture is not None and len(r.post_capture)]
    if post:
        tel = pd.concat([tel, *post], ignore_index=True)
    rep = pd.concat([r.replans for r in results if len(r.replans)], ignore_index=True) if any(
        len(r.replans) for r in results) else pd.DataFrame()
    _write_parquet(out / "telemetry.parquet", tel)
    _write_parquet(out / "replans.parquet", rep)
    doc = {
        "schema_version": SCHEMA_VERSION,
        "name": cfg.name,
        "maneuver": maneuver,
        "seed": seed,
        "runs": [r.summary for r in results],
        "captured": int(sum(bool(r.summary.get("captured")) for r in results)),
        "post_capture_simulated": capture is not None,
        "replanning": replan is not None,
        "config": cfg.model_dump(mode="json"),
        "host": platform.node(),
        "code_version": __version__,
    }
    atomic_write_bytes(out / "experiment.json", (json.dumps(doc, indent=2, default=_json_default) + "\n").encode())
    if figures:
        from .figures import write_figures

        write_figures(out)
    return doc


__all__ = ["MANEUVERS", "run_experiment"]
