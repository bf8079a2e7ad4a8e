"""Running a campaign: a joblib pool (loky, or Dask through joblib's dask backend), one writer.

* The parent expands the campaign, skips every key already committed in the output folder
  (resume is the default; ``retry_failed`` also re-runs timeout/error/crashed keys), and feeds
  jobs to ``joblib.Parallel(return_as="generator_unordered")``; at most ``2 x workers`` jobs are
  dispatched ahead. Every result (a row dict) comes back to the parent, whose single
  :class:`~capdet_mc.campaign.store.PartWriter` commits part files atomically.
* Inside a pool worker, :func:`run_job` hands the maneuver to a long-lived solver process
  (:class:`~capdet_mc.campaign.jobproc.JobProcess`) and waits at most ``time_limit`` seconds; on
  expiry it kills that process (hard limit, even inside C code) and returns a ``timeout`` row; if
  the solver process dies the row is ``crashed``; an exception is an ``error`` row with its text.
  The worker itself keeps running, so the pool does too.
* If a pool worker dies anyway (killed, out of memory), joblib raises; the parent re-runs the
  jobs that were in flight one at a time on a fresh pool, and a job that kills its worker again
  gets a ``crashed`` row; the campaign goes on.
* With ``workers=1`` joblib runs the tasks from the campaign process itself (its sequential
  backend); the solver still runs in its own process, so time limits and solver crashes are
  handled the same way (only the ``crash`` fault injection, which kills a pool worker, needs 2+).
* A job's row depends only on the campaign and its key: the scenario, seed and sample are fixed
  by the key, and each solver process runs single-threaded BLAS.
"""

from __future__ import annotations

import os
import signal
import socket
import sys
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Iterator
from concurrent.futures import BrokenExecutor
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from ..config import ConfigError
from . import schema as sch
from . import store
from .jobproc import FAULT_ENV, JobProcess, code_version, fault_for, parse_faults
from .spec import Campaign, Job

# --------------------------------------------------------------------------- worker side
_LOCAL = threading.local()


def _job_process(max_jobs: int) -> JobProcess:
    jp = getattr(_LOCAL, "jp", None)
    if jp is None:
        jp = JobProcess(max_jobs=max_jobs)
        _LOCAL.jp = jp
    jp.max_jobs = max_jobs
    return jp


def _stop_local_job_process() -> None:
    jp = getattr(_LOCAL, "jp", None)
    if jp is not None:
        jp.stop()
        _LOCAL.jp = None


def run_job(payload: dict[str, Any]) -> dict[str, Any]:
    """Executed in a pool worker: one job -> one finished row (never raises for a job failure)."""
    row = dict(payload["row"])
    if payload.get("fault") == "crash":
        os.kill(os.getpid(), signal.SIGKILL)  # fault injection: the pool worker dies
    t0 = time.perf_counter()
    request = {"key": payload["key"], "scenario": payload["scenario"], "fault": payload.get("fault")}
    try:
        jp = _job_process(int(payload["max_jobs"]))
        kind, data = jp.run(request, float(payload["time_limit"]))
    except Exception as e:  # noqa: BLE001 - e.g. the solver process could not start
        kind, data = "error", f"{type(e).__name__}: {e}"
    if kind == "result":
        row["solver_cpu_time"] = data.get("cpu_seconds")
        row["solver_rss_mb"] = data.get("rss_mb")
        row["solver_peak_rss_mb"] = data.get("peak_rss_mb")
        row["solver_process_jobs"] = jp.jobs
        row["solver_pid"] = jp.info.get("pid")
        row["code_version"] = jp.info.get("code_version") or row["code_version"]  # the code that solved
        if data.get("ok"):
            sch.summary_to_row(row, data["summary"])
        else:
            sch.failure_row(row, "error", data.get("error") or "unknown error")
    elif kind == "timeout":
        sch.failure_row(row, "timeout", data)
    elif kind == "died":
        sch.failure_row(row, "crashed", data)
    else:
        sch.failure_row(row, "error", str(data))
    return sch.finish_row(row, host=socket.gethostname(), wall_time=time.perf_counter() - t0)


# --------------------------------------------------------------------------- helpers
def default_workers() -> int:
    env = os.environ.get("SLURM_CPUS_PER_TASK")
    if env and env.isdigit():
        return max(1, int(env))
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _pool_errors() -> tuple[type[BaseException], ...]:
    errs: list[type[BaseException]] = [BrokenExecutor]
    try:
        from distributed.scheduler import KilledWorker

        errs.append(KilledWorker)
    except ImportError:  # pragma: no cover - dask is optional
        pass
    return tuple(errs)


def _fmt_duration(s: float) -> str:
    if s != s or s == float("inf"):
        return "?"
    s = int(round(s))
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}:{m:02d}:{sec:02d}"


# --------------------------------------------------------------------------- progress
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
            f"{self.title}: {self.done}/{self.total} ({pct:.1f}%) {rate:.2f} jobs/s "
            f"elapsed {_fmt_duration(el)} ETA {_fmt_duration(eta)} {self._counts_text()}"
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


# --------------------------------------------------------------------------- the run
@dataclass
class RunResult:
    out_dir: Path
    shard_jobs: int
    skipped: int
    todo: int
    finished: int = 0
    counts: dict[str, int] = field(default_factory=dict)
    elapsed: float = 0.0
    parts: int = 0
    quarantined: list[str] = field(default_factory=list)
    interrupted: bool = False
    pool_restarts: int = 0

    @property
    def rate(self) -> float:
        return self.finished / self.elapsed if self.elapsed > 0 else 0.0


class CampaignRunner:
    def __init__(
        self,
        campaign: Campaign,
        *,
        workers: int | None = None,
        shard: tuple[int, int] | None = None,
        retry_failed: bool = False,
        backend: str = "loky",
        scheduler: str | None = None,
        out_dir: str | Path | None = None,
        progress: str = "auto",
        log_every: float = 30.0,
        time_limit: float | None = None,
        faults: str | None = None,
        flush_seconds: float | None = None,
        flush_jobs: int | None = None,
        max_jobs_per_process: int | None = None,
        stream: TextIO | None = None,
    ) -> None:
        if backend not in ("loky", "dask"):
            raise ConfigError(f"--backend: expected loky or dask, got {backend!r}")
        if backend == "dask" and not scheduler:
            raise ConfigError("--backend dask needs --scheduler ADDRESS (e.g. tcp://127.0.0.1:8786)")
        self.campaign = campaign
        self.workers = workers if workers is not None else default_workers()
        if self.workers < 1:
            raise ConfigError(f"--workers: must be >= 1, got {self.workers}")
        self.shard = shard
        self.retry_failed = retry_failed
        self.backend = backend
        self.scheduler = scheduler
        self.out_dir = campaign.output_dir(out_dir)
        self.progress_mode = progress
        self.log_every = log_every
        self.time_limit = float(time_limit if time_limit is not None else campaign.cfg.time_limit)
        try:
            self.faults = parse_faults(faults if faults is not None else os.environ.get(FAULT_ENV))
        except ValueError as e:
            raise ConfigError(str(e)) from None
        if self.backend == "loky" and self.workers == 1 and any(k == "crash" for k, _ in self.faults):
            raise ConfigError(f"{FAULT_ENV}: 'crash' kills a pool worker and needs --workers 2 or more")
        self.flush_seconds = flush_seconds if flush_seconds is not None else campaign.cfg.flush.seconds
        self.flush_jobs = flush_jobs if flush_jobs is not None else campaign.cfg.flush.jobs
        self.max_jobs_per_process = max_jobs_per_process or campaign.cfg.max_jobs_per_process
        self.stream = stream
        self._code_version = code_version()
        self.pool_restarts = 0
        self._client: Any = None

    # ---- planning
    def pending(self) -> tuple[list[tuple[Job, int]], int, int]:
        """(jobs to run with their attempt number, jobs in this shard, skipped as committed)."""
        done = store.committed(self.out_dir, on_bad=lambda p, why: None)
        todo: list[tuple[Job, int]] = []
        n = skipped = 0
        for job in self.campaign.jobs(self.shard):
            n += 1
            c = done.get(job.key)
            if c is None:
                todo.append((job, 1))
            elif self.retry_failed and c.status in sch.FAILED_STATUSES:
                todo.append((job, c.attempt + 1))
            else:
                skipped += 1
        return todo, n, skipped

    def payload(self, job: Job, attempt: int) -> dict[str, Any]:
        from ..model.target import initial_state

        sc = self.campaign.scenario(job)
        q, w = initial_state(sc.target, sc.maneuver.seed, sc.maneuver.sample)
        row = sch.base_row(
            key=job.key,
            campaign=self.campaign.name,
            cell=job.cell,
            axes=job.axes,
            scenario=sc,
            sample=job.sample,
            seed=sc.maneuver.seed,
            target_q=q,
            target_w=w,
            code_version=self._code_version,
            attempt=attempt,
        )
        return {
            "key": job.key,
            "row": row,
            "scenario": sc.model_dump(mode="python"),  # re-validated by the solver process's own code
            "fault": fault_for(job.key, self.faults),
            "time_limit": self.time_limit,
            "max_jobs": self.max_jobs_per_process,
        }

    # ---- execution
    def _parallel(self, n_tasks_hint: int | None = None) -> Any:
        from joblib import Parallel

        if self.backend == "dask":
            from joblib._dask import DaskDistributedBackend

            return Parallel(
                n_jobs=-1,
                backend=DaskDistributedBackend(client=self._client),
                return_as="generator_unordered",
                pre_dispatch="2*n_jobs",
                batch_size=1,
            )
        n = self.workers if n_tasks_hint is None else max(2, self.workers)
        return Parallel(n_jobs=n, backend="loky", return_as="generator_unordered", pre_dispatch="2*n_jobs", batch_size=1)

    def _isolated(self, p: dict[str, Any], log: Callable[[str], None]) -> dict[str, Any]:
        from joblib import delayed

        try:
            rows = list(self._parallel(n_tasks_hint=1)([delayed(run_job)(p)]))
            return rows[0]
        except _pool_errors() as e:
            self.pool_restarts += 1
            log(f"job {p['key']} killed its pool worker again: recorded as crashed")
            row = sch.failure_row(dict(p["row"]), "crashed", f"the pool worker died while running this job ({type(e).__name__})")
            return sch.finish_row(row, host=socket.gethostname(), wall_time=float("nan"))

    def execute(self, todo: list[tuple[Job, int]], log: Callable[[str], None]) -> Iterator[dict[str, Any]]:
        """Rows of ``todo`` in completion order.

        When a pool worker dies, every job in flight gets one mark of suspicion and goes back to
        the end of the queue; a job marked twice is re-run alone, and gets a ``crashed`` row if
        it kills its worker again. Innocent jobs are thus re-run, not lost or blamed.
        """
        from joblib import delayed

        queue = deque(todo)
        suspicion: Counter[str] = Counter()
        while queue:
            dispatched: dict[str, tuple[Job, int]] = {}
            returned: set[str] = set()
            lock = threading.Lock()

            def tasks(
                queue: deque[tuple[Job, int]] = queue,
                dispatched: dict[str, Any] = dispatched,
                lock: threading.Lock = lock,
            ) -> Iterator[Any]:
                while True:
                    with lock:
                        if not queue:
                            return
                        job, attempt = queue.popleft()
                        dispatched[job.key] = (job, attempt)
                    yield delayed(run_job)(self.payload(job, attempt))

            try:
                for row in self._parallel()(tasks()):
                    returned.add(row["key"])
                    yield row
            except _pool_errors() as e:
                self.pool_restarts += 1
                with lock:
                    in_flight = [ja for k, ja in dispatched.items() if k not in returned]
                isolate = []
                for job, attempt in in_flight:
                    suspicion[job.key] += 1
                    if suspicion[job.key] >= 2:
                        isolate.append((job, attempt))
                    else:
                        queue.append((job, attempt))
                log(
                    f"a pool worker died ({type(e).__name__}); pool restarted; {len(in_flight)} job(s) in "
                    f"flight re-queued, {len(isolate)} of them (in flight at two crashes) re-run alone"
                )
                for job, attempt in isolate:
                    yield self._isolated(self.payload(job, attempt), log)

    def run(self) -> RunResult:
        camp = self.campaign
        store.init_output(self.out_dir, camp)
        store.cleanup_temps(self.out_dir)
        moved = store.quarantine_bad_parts(self.out_dir)
        todo, n_shard, skipped = self.pending()
        res = RunResult(self.out_dir, n_shard, skipped, len(todo), quarantined=[f"{p.name}: {w}" for p, w in moved])
        title = camp.name + (f" shard {self.shard[0]}/{self.shard[1]}" if self.shard else "")
        prog = ProgressReporter(len(todo), title, self.progress_mode, self.log_every, self.stream)
        for q in res.quarantined:
            prog.log(f"moved an unreadable part file to {store.QUARANTINE_DIR}/: {q}")
        where = f"{self.backend}" + (f" at {self.scheduler}" if self.scheduler else f", {self.workers} workers")
        prog.log(f"{title}: {n_shard} jobs, {skipped} already committed, {len(todo)} to run ({where}) -> {self.out_dir}")
        writer = store.PartWriter(self.out_dir, self.flush_seconds, self.flush_jobs)
        t0 = time.monotonic()
        prog.start()
        counts: Counter[str] = Counter()
        with ExitStack() as stack:
            self._install_sigterm(stack)
            if self.backend == "dask" and todo:
                self._client = stack.enter_context(self._dask_client())
            try:
                for row in self.execute(todo, prog.log):
                    writer.add(row)
                    counts[row["status"]] += 1
                    prog.update(row)
            except KeyboardInterrupt:
                res.interrupted = True
            finally:
                prog.stop()
                writer.close()
                _stop_local_job_process()  # --workers 1 runs jobs from this process (joblib sequential)
        res.finished = writer.committed_rows
        res.parts = len(writer.parts)
        res.counts = dict(counts)
        res.elapsed = time.monotonic() - t0
        res.pool_restarts = self.pool_restarts
        return res

    def _dask_client(self) -> Any:
        try:
            from distributed import Client
        except ImportError:  # pragma: no cover
            raise ConfigError("--backend dask needs dask[distributed] installed") from None
        try:
            return Client(self.scheduler, timeout="30s")
        except OSError as e:
            raise ConfigError(f"--scheduler: cannot connect to {self.scheduler} ({e})") from None

    @staticmethod
    def _install_sigterm(stack: ExitStack) -> None:
        """SIGTERM (e.g. SLURM's time limit) flushes what is done, like Ctrl-C."""
        if threading.current_thread() is not threading.main_thread():
            return

        def handler(signum: int, frame: Any) -> None:
            raise KeyboardInterrupt

        old = signal.signal(signal.SIGTERM, handler)
        stack.callback(signal.signal, signal.SIGTERM, old)


def run_campaign(campaign: Campaign, **kwargs: Any) -> RunResult:
    """Run (or resume) ``campaign``; see :class:`CampaignRunner` for the options."""
    return CampaignRunner(campaign, **kwargs).run()
