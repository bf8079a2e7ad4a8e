"""One closed-loop planar testbed run (:func:`run_once`, the loop itself in :mod:`.planar_loop`): its summary, telemetry
and guidance rows as a :class:`~.run_result.RunResult`; an ordinary outcome or a bug in the run is a status, never
an exception."""

from __future__ import annotations

from typing import Any

import pandas as pd

from ..config import ConfigError
from .capture import CaptureResult
from .config import ExperimentConfig
from .plan import GuidanceUpdate
from .planar_loop import run_loop
from .replanning import Planner, default_planner
from .run_result import RunResult, add_replan_stats, initial_summary, record_error
from .telemetry import Telemetry


def run_once(
    cfg: ExperimentConfig,
    maneuver: str,
    run: int,
    seed: int,
    *,
    planner: Planner = default_planner,
    t_end: float | None = None,
    continue_to_tf: bool = False,
) -> RunResult:
    """One closed-loop testbed run; never raises for an ordinary outcome (``summary['status']``: ``captured``,
    ``missed``, ``guidance_<status>`` when the plan at t = 0 failed, ``error`` with the exception text).

    t_end: stop the run early (a shortened run, status ``stopped``); continue_to_tf: a diagnostic that records the
    trigger but keeps tracking the plan to t_f without a grasp (its end-effector error at t_f).
    """
    summary = initial_summary(run, seed, maneuver)
    guid_rows: list[dict[str, Any]] = []
    tel = Telemetry()
    updates: list[GuidanceUpdate] = []
    cap: list[CaptureResult] = []
    try:
        run_loop(cfg, maneuver, run, seed, planner, t_end, continue_to_tf, summary, guid_rows, tel, updates, cap)
    except ConfigError:
        raise
    except Exception as e:  # a bug in one run is a visible 'error' run, the experiment goes on
        record_error(summary, e)
    add_replan_stats(summary, guid_rows)
    telemetry = tel.frame()
    if cap:
        telemetry = pd.concat([telemetry, cap[0].telemetry], ignore_index=True)
    return RunResult(summary, telemetry, pd.DataFrame(guid_rows), updates, cap[0] if cap else None)


__all__ = ["run_once"]
