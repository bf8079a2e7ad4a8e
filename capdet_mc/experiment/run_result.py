"""The result of one closed-loop run (:class:`RunResult`), either testbed's."""

from __future__ import annotations

import traceback
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from .capture import CaptureResult
from .plan import GuidanceUpdate


@dataclass
class RunResult:
    """summary: the run's experiment.json entry; telemetry: its control-rate rows (approach, then the capture's);
    replans: one row per guidance solution; updates: the solutions themselves; capture: the capture simulation."""

    summary: dict[str, Any]
    telemetry: pd.DataFrame
    replans: pd.DataFrame
    updates: list[GuidanceUpdate] = field(default_factory=list)
    capture: CaptureResult | None = None


def initial_summary(run: int, seed: int, maneuver: str) -> dict[str, Any]:
    """A run's experiment.json entry before it has run (status ``error`` until the run sets its outcome)."""
    return {
        "run": run,
        "seed": seed,
        "maneuver": maneuver,
        "captured": False,
        "capture_time": None,
        "ee_error_at_capture": None,
        "grasp_force_peak": None,
        "combined_rate_deg_s": None,
        "target_initial_rate_deg_s": None,
        "status": "error",
    }


def record_error(summary: dict[str, Any], e: Exception) -> None:
    """A bug in one run: the run becomes a visible ``error`` with the exception and the end of its traceback."""
    summary["status"] = "error"
    summary["message"] = f"{type(e).__name__}: {e} | " + traceback.format_exc(limit=4).replace("\n", " ")[-800:]


def add_replan_stats(summary: dict[str, Any], guidance_rows: list[dict[str, Any]]) -> None:
    """The run's re-plan figures from its replans.parquet rows: count and CPU time (median, max) of the solutions
    (those refused inside the pre-set period not counted), and how many were flown."""
    times = [r["compute_time"] for r in guidance_rows if not (r["status"] == "infeasible" and r["failed_step"] == "preset")]
    summary["replans"] = len(times)
    summary["replans_used"] = int(sum(bool(r["used"]) for r in guidance_rows))
    summary["replan_time_median"] = float(np.median(times)) if times else None
    summary["replan_time_max"] = float(np.max(times)) if times else None


__all__ = ["RunResult", "add_replan_stats", "initial_summary", "record_error"]
