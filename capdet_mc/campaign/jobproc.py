"""The solver process: runs one maneuver at a time for a pool worker, so the worker can enforce a
hard per-job wall limit (it kills this process) and survive a crash of the solver.

Started as ``python -m capdet_mc.campaign.jobproc`` by :class:`JobProcess`. Protocol on
stdin/stdout: frames of an 8-byte big-endian length then a pickle. The process sends
``("ready", info)`` once the solver is imported, then answers every ``("job", request)`` with
``("result", reply)``; it exits on EOF. Its own stdout is moved to stderr so solver prints cannot
corrupt the protocol. It dies with its parent (PR_SET_PDEATHSIG) and is recycled by the worker
after ``max_jobs_per_process`` jobs, so memory cannot grow across a campaign.

Fault injection (tests only, through the real engine): environment variable
``CAPDET_MC_FAULT_INJECT="hang:<pattern>,raise:<pattern>,segv:<pattern>,crash:<pattern>"``,
patterns matched against job keys with :func:`fnmatch.fnmatchcase`. ``hang`` sleeps forever
(-> timeout), ``raise`` raises RuntimeError (-> error), ``segv`` kills this solver process with
SIGSEGV (-> crashed), ``crash`` kills the pool *worker* process (-> pool restart, crashed).
The parent process parses the variable and puts the fault into each job request.
"""

from __future__ import annotations

import ctypes
import gc
import os
import pickle
import resource
import select
import signal
import struct
import subprocess
import sys
import time
import traceback
from fnmatch import fnmatchcase
from pathlib import Path
from typing import Any

FAULT_ENV = "CAPDET_MC_FAULT_INJECT"
FAULT_KINDS = ("hang", "raise", "segv", "crash")
_HDR = struct.Struct(">Q")
_THREAD_ENV = (
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
    "NUMEXPR_NUM_THREADS",
)


def parse_faults(text: str | None) -> list[tuple[str, str]]:
    """'hang:a*,raise:b' -> [('hang', 'a*'), ('raise', 'b')]; unknown kinds raise ValueError."""
    out: list[tuple[str, str]] = []
    for item in (text or "").split(","):
        item = item.strip()
        if not item:
            continue
        kind, sep, pattern = item.partition(":")
        if not sep or kind not in FAULT_KINDS or not pattern:
            raise ValueError(f"{FAULT_ENV}: expected kind:pattern with kind in {FAULT_KINDS}, got {item!r}")
        out.append((kind, pattern))
    return out


def fault_for(key: str, faults: list[tuple[str, str]]) -> str | None:
    for kind, pattern in faults:
        if fnmatchcase(key, pattern):
            return kind
    return None


_CODE_VERSION: str | None = None


def _source_hash() -> str:
    """sha256 (12 hex) of the package's Python sources: tells uncommitted code states apart."""
    import hashlib

    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        try:
            h.update(str(p.relative_to(root)).encode() + b"\0" + p.read_bytes() + b"\0")
        except OSError:
            continue
    return h.hexdigest()[:12]


def code_version() -> str:
    """``<version>+<git describe --always --dirty>.src<hash of the package sources>``."""
    global _CODE_VERSION
    if _CODE_VERSION is None:
        from .. import __version__

        v = __version__
        try:
            out = subprocess.run(
                ["git", "describe", "--always", "--dirty", "--abbrev=12"],
                cwd=Path(__file__).resolve().parent,
                capture_output=True,
                text=True,
                timeout=10,
            )
            if out.returncode == 0 and out.stdout.strip():
                v = f"{v}+{out.stdout.strip()}"
        except (OSError, subprocess.SubprocessError):
            pass
        _CODE_VERSION = f"{v}.src{_source_hash()}"
    return _CODE_VERSION


# --------------------------------------------------------------------------- framing
def _send(f: Any, obj: Any) -> None:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    f.write(_HDR.pack(len(data)))
    f.write(data)
    f.flush()


def _read_exact(f: Any, n: int) -> bytes | None:
    buf = b""
    while len(buf) < n:
        chunk = f.read(n - len(buf))
        if not chunk:
            return None
        buf += chunk
    return buf


def _recv_blocking(f: Any) -> Any:
    hdr = _read_exact(f, _HDR.size)
    if hdr is None:
        return None
    data = _read_exact(f, _HDR.unpack(hdr)[0])
    if data is None:
        return None
    return pickle.loads(data)


def _recv_deadline(fd: int, deadline: float | None) -> tuple[str, Any]:
    """('ok', obj) | ('timeout', None) | ('eof', None), reading raw ``fd`` until ``deadline``."""
    buf = bytearray()
    need = _HDR.size
    have_hdr = False
    while True:
        while len(buf) < need:
            timeout = None if deadline is None else max(0.0, deadline - time.monotonic())
            r, _, _ = select.select([fd], [], [], timeout)
            if not r:
                return "timeout", None
            chunk = os.read(fd, max(need - len(buf), 1 << 16))
            if not chunk:
                return "eof", None
            buf += chunk
        if not have_hdr:
            need = _HDR.size + _HDR.unpack(bytes(buf[: _HDR.size]))[0]
            have_hdr = True
            continue
        return "ok", pickle.loads(bytes(buf[_HDR.size : need]))


# --------------------------------------------------------------------------- the child side
def _die_with_parent() -> None:
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def _rss_mb() -> tuple[float, float]:
    """(current RSS, peak RSS) of this process, MB."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    cur = peak
    try:
        with open("/proc/self/statm") as f:
            cur = int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except OSError:
        pass
    return cur, peak


GC_EVERY = 25
_JOBS_DONE = 0


def _run_request(req: dict[str, Any]) -> dict[str, Any]:
    fault = req.get("fault")
    t0 = time.perf_counter()
    c0 = time.process_time()
    try:
        if fault == "hang":
            while True:
                time.sleep(3600)
        if fault == "raise":
            raise RuntimeError(f"injected fault ({FAULT_ENV}) for job {req['key']}")
        if fault == "segv":
            os.kill(os.getpid(), signal.SIGSEGV)
            time.sleep(60)
        from capdet_mc.config import Scenario
        from capdet_mc.maneuver.solve import solve_maneuver

        sc = req["scenario"]
        if isinstance(sc, dict):
            sc = Scenario.model_validate(sc)
        result = solve_maneuver(sc)
        summary = result.summary
        del result
        reply: dict[str, Any] = {"ok": True, "summary": summary}
    except Exception as e:  # noqa: BLE001 - every exception is a job result
        tb = traceback.format_exc(limit=8)
        text = f"{type(e).__name__}: {e}".strip().replace("\n", " ")
        reply = {"ok": False, "error": text, "traceback": tb}
    global _JOBS_DONE
    _JOBS_DONE += 1
    if _JOBS_DONE % GC_EVERY == 0:
        gc.collect()  # a full collection costs ~50 ms: now and then, not after every job
    reply["seconds"] = time.perf_counter() - t0
    reply["cpu_seconds"] = time.process_time() - c0
    reply["rss_mb"], reply["peak_rss_mb"] = _rss_mb()
    return reply


def child_main() -> None:
    proto_out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)  # anything printed by the solver goes to stderr
    sys.stdout = sys.stderr
    proto_in = sys.stdin.buffer
    _die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides what an interrupt means
    info: dict[str, Any] = {"pid": os.getpid(), "code_version": code_version()}
    try:
        import capdet_mc.maneuver.solve  # noqa: F401 - warm the imports once per process
    except Exception as e:  # noqa: BLE001 - reported per job instead
        info["import_error"] = f"{type(e).__name__}: {e}"
    _send(proto_out, ("ready", info))
    while True:
        msg = _recv_blocking(proto_in)
        if msg is None:
            return
        kind, req = msg
        if kind != "job":
            return
        _send(proto_out, ("result", _run_request(req)))


# --------------------------------------------------------------------------- the worker side
def _signal_text(returncode: int | None) -> str:
    if returncode is None:
        return "still running"
    if returncode < 0:
        try:
            return f"killed by {signal.Signals(-returncode).name}"
        except ValueError:
            return f"killed by signal {-returncode}"
    return f"exit code {returncode}"


class JobProcess:
    """A pool worker's handle on its solver process (started lazily, recycled, killed on timeout)."""

    def __init__(self, max_jobs: int = 200, startup_timeout: float = 300.0) -> None:
        self.max_jobs = max_jobs
        self.startup_timeout = startup_timeout
        self.proc: subprocess.Popen[bytes] | None = None
        self.jobs = 0
        self.info: dict[str, Any] = {}

    def _env(self) -> dict[str, str]:
        env = dict(os.environ)
        for k in _THREAD_ENV:  # one core per job: throughput scales with workers, results reproduce
            env.setdefault(k, "1")
        return env

    def start(self) -> None:
        self.stop()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "capdet_mc.campaign.jobproc"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            env=self._env(),
            close_fds=True,
        )
        self.jobs = 0
        assert self.proc.stdout is not None
        status, msg = _recv_deadline(self.proc.stdout.fileno(), time.monotonic() + self.startup_timeout)
        if status != "ok" or msg[0] != "ready":
            rc = self._kill()
            raise RuntimeError(f"solver process did not start ({status}, {_signal_text(rc)})")
        self.info = msg[1]

    def _kill(self) -> int | None:
        p, self.proc = self.proc, None
        if p is None:
            return None
        if p.poll() is None:
            p.kill()
        try:
            rc = p.wait(timeout=30)
        except subprocess.TimeoutExpired:
            rc = None
        for s in (p.stdin, p.stdout):
            try:
                if s is not None:
                    s.close()
            except OSError:
                pass
        return rc

    def stop(self) -> None:
        p = self.proc
        if p is None:
            return
        try:
            if p.stdin is not None:
                p.stdin.close()
            p.wait(timeout=5)
        except (OSError, subprocess.TimeoutExpired):
            pass
        self._kill()

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def run(self, request: dict[str, Any], time_limit: float) -> tuple[str, Any]:
        """('result', reply) | ('timeout', message) | ('died', message). Starts/recycles as needed."""
        if not self.alive() or self.jobs >= self.max_jobs:
            self.start()
        assert self.proc is not None and self.proc.stdin is not None and self.proc.stdout is not None
        self.jobs += 1
        try:
            _send(self.proc.stdin, ("job", request))
        except (BrokenPipeError, OSError):
            rc = self._kill()
            return "died", f"the solver process died before the job started ({_signal_text(rc)})"
        status, msg = _recv_deadline(self.proc.stdout.fileno(), time.monotonic() + time_limit)
        if status == "ok" and msg[0] == "result":
            return "result", msg[1]
        if status == "timeout":
            self._kill()
            return "timeout", f"exceeded the per-job time limit of {time_limit:g} s (solver process killed)"
        rc = self._kill()
        return "died", f"the solver process died while running the job ({_signal_text(rc)})"


if __name__ == "__main__":
    child_main()
