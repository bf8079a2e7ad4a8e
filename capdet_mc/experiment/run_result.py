"""The result of one closed-loop run (:class:`RunResult`), either testbed's."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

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


__all__ = ["RunResult", "initial_summary"]
