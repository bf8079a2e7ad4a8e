"""Progress of a campaign run: a rich progress bar (rate, ETA, status counts) on a terminal, plain log lines otherwise."""

from __future__ import annotations

import sys
import threading
import time
from collections import Counter
from typing import Any, TextIO

from . import schema as sch


def hms(s: float) -> str:
    """Seconds as h:mm:ss ('?' when not finite)."""
    if s != s or s == float("inf"):
        return "?"
    s = int(round(s))
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}:{m:02d}:{sec:02d}"


class ProgressReporter:
    """A rich progress bar (rate, ETA, status counts) on a terminal, plain log lines otherwise."""

    def __init__(self, total: int, title: str, mode: str = "auto", log_every: float = 30.0, stream: TextIO | None = None):
        self.total = total
        self.title = title
        self.stream = stream or sys.stderr
        if mode == "auto":
            mode = "rich" if self.stream.isatty() else "plain"
        self.mode = mode
        self.log_every = log_every
        self.done = 0
        self.counts: Counter[str] = Counter()
        self.t0 = time.monotonic()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._bar: Any = None
        self._task: Any = None
        self._thread: threading.Thread | None = None

    def log(self, text: str) -> None:
        if self.mode == "none":
            return
        if self._bar is not None:
            self._bar.console.print(text, markup=False, highlight=False)
        else:
            print(f"[capdet-mc {time.strftime('%H:%M:%S')}] {text}", file=self.stream, flush=True)

    def _counts_text(self) -> str:
        return " ".join(f"{k}={self.counts[k]}" for k in sch.STATUSES if self.counts[k])

    def line(self) -> str:
        el = time.monotonic() - self.t0
        rate = self.done / el if el > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else float("nan")
        pct = 100.0 * self.done / self.total if self.total else 100.0
        return (
            f"{self.title}: {self.done}/{self.total} ({pct:.1f}%) {rate:.2f} jobs/s elapsed {hms(el)} ETA {hms(eta)} {self._counts_text()}"
        ).rstrip()

    def start(self) -> None:
        self.t0 = time.monotonic()
        if self.mode == "rich":
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TaskProgressColumn,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self._bar = Progress(
                TextColumn("[bold]{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TaskProgressColumn(),
                TextColumn("{task.fields[rate]}"),
                TimeElapsedColumn(),
                TextColumn("ETA"),
                TimeRemainingColumn(),
                TextColumn("{task.fields[counts]}"),
                console=Console(file=self.stream),
                transient=False,
            )
            self._bar.start()
            self._task = self._bar.add_task(self.title, total=self.total, rate="", counts="")
        elif self.mode == "plain":
            self._thread = threading.Thread(target=self._tick, daemon=True, name="capdet-mc-progress")
            self._thread.start()

    def _tick(self) -> None:
        while not self._stop.wait(self.log_every):
            with self._lock:
                text = self.line()
            self.log(text)

    def update(self, row: dict[str, Any]) -> None:
        with self._lock:
            self.done += 1
            self.counts[row.get("status") or "?"] += 1
            if self._bar is not None:
                el = time.monotonic() - self.t0
                rate = self.done / el if el > 0 else 0.0
                self._bar.update(self._task, advance=1, rate=f"{rate:.2f} jobs/s", counts=self._counts_text())

    def stop(self) -> None:
        self._stop.set()
        if self._bar is not None:
            self._bar.stop()
            self._bar = None
        elif self.mode == "plain":
            self.log(self.line())
