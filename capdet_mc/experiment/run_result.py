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


__all__ = ["RunResult"]
