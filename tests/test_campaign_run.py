"""The campaign engine end to end, with the real solver on a tiny campaign (21 nodes, no forward
simulation, 8 jobs): one terminal row per job, determinism across worker counts / order / solver
process reuse, kill -9 then resume, hang/raise/crash faults, retry, status, Dask, SLURM.

Failures are injected through the real engine with CAPDET_MC_FAULT_INJECT (see
capdet_mc/campaign/jobproc.py); nothing here fakes a solver result.
"""

from __future__ import annotations

import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from capdet_mc.campaign import schema as sch
from capdet_mc.campaign import store
from capdet_mc.campaign.runner import run_campaign
from capdet_mc.campaign.spec import load_campaign
from capdet_mc.cli.campaign import make_app
from capdet_mc.model.target import initial_state

#: every test here runs real campaigns (pool workers, solver processes, a killed campaign process)
pytestmark = pytest.mark.slow

TINY = """\
name: tiny
overrides:
  guidance.step1.nodes: 21
  guidance.step2.nodes: 21
  guidance.wait.samples: 4
  verify.forward_simulation: false
sweep:
  maneuver.t_f: [80, 90]
  maneuver.strategy: [nowait, wait]
samples: 2
root_seed: 7
time_limit: 60
flush: {seconds: 0.2, jobs: 1}
"""


def _table(out: Path, latest_only: bool = True) -> dict[str, dict[str, Any]]:
    rows = store.read_results(out, latest_only=latest_only).to_pylist()
    by_key = {r["key"]: r for r in rows}
    assert len(by_key) == len(rows), "duplicate keys"
    return by_key


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def assert_same_results(got: dict[str, dict], ref: dict[str, dict], keys: list[str] | None = None) -> None:
    """Same keys, and every deterministic column bit-identical."""
    assert sorted(got) == sorted(ref)
    for k in keys or list(ref):
        for c in sch.DETERMINISTIC_COLUMNS:
            # (a code_version mismatch in the message means the sources changed during the test)
            assert _same(got[k][c], ref[k][c]), (k, c, got[k][c], ref[k][c], got[k]["code_version"], ref[k]["code_version"])


@pytest.fixture(scope="module")
def camp_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("camp")
    p = d / "tiny.yaml"
    p.write_text(TINY)
    return p


@pytest.fixture(scope="module")
def reference(camp_file: Path) -> dict[str, dict]:
    """The uninterrupted 2-worker run every other run is compared with."""
    out = camp_file.parent / "ref"
    res = run_campaign(load_campaign(camp_file), workers=2, out_dir=out, progress="none")
    assert res.finished == 8 and not res.interrupted
    return _table(out)


def test_one_terminal_row_per_job_with_the_job_identity(camp_file: Path, reference: dict[str, dict]) -> None:
    camp = load_campaign(camp_file)
    assert sorted(reference) == sorted(camp.all_keys())
    for job in camp.jobs():
        r = reference[job.key]
        assert r["status"] in sch.SOLVER_STATUSES, r["message"]
        assert r["t_f"] == job.axes["maneuver.t_f"] and r["strategy"] == job.axes["maneuver.strategy"]
        assert r["sample"] == job.sample and r["seed"] == 7 and r["attempt"] == 1
        assert r["maneuver"] == "capture_detumble" and r["backend"] == "clarabel"
        q, w = initial_state(camp.scenario(job).target, 7, job.sample)
        np.testing.assert_array_equal([r[f"target_q_{c}"] for c in "xyzw"], q)
        np.testing.assert_array_equal([r[f"target_w_{c}"] for c in "xyz"], w)
        if r["status"] == "feasible":
            assert r["step1_cost"] is not None and r["step1_cost_history"]
            assert r["h_r_normalized"] is not None and r["total_time"] > 0 and r["wall_time"] > 0
    # paired samples: the same target state whatever the cell
    for s in (0, 1):
        qs = {tuple(r[f"target_q_{c}"] for c in "xyzw") for r in reference.values() if r["sample"] == s}
        assert len(qs) == 1


def test_same_rows_with_one_worker_any_order_and_fresh_solver_processes(camp_file: Path, reference: dict[str, dict]) -> None:
    out = camp_file.parent / "det"
    camp = load_campaign(camp_file)
    # one worker, the shards in reverse order, a new solver process every 3 jobs
    for shard in ((1, 2), (0, 2)):
        run_campaign(camp, workers=1, shard=shard, out_dir=out, progress="none", max_jobs_per_process=3)
    assert_same_results(_table(out, latest_only=False), reference)


def test_kill9_mid_run_then_resume_equals_an_uninterrupted_run(camp_file: Path, reference: dict[str, dict]) -> None:
    out = camp_file.parent / "killed"
    cmd = [sys.executable, "-m", "capdet_mc.cli.campaign", "run", str(camp_file), "--out", str(out)]
    proc = subprocess.Popen(
        [*cmd, "--workers", "2", "--progress", "none"],
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 120
        while not store.list_parts(out) and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.02)
        os.kill(proc.pid, signal.SIGKILL)  # the campaign process itself, mid-run
        proc.wait()
        done = _table(out)  # reading never breaks
        assert 0 < len(done) < 8, f"{len(done)} jobs committed before the kill"
        res = run_campaign(load_campaign(camp_file), workers=2, out_dir=out, progress="none")
        assert res.skipped == len(done) and res.finished == 8 - len(done)
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # orphaned pool workers of the killed run
        except ProcessLookupError:
            pass
    assert not [p for p in out.iterdir() if p.name.startswith(".part-")]  # dead writer's temp removed
    assert_same_results(_table(out, latest_only=False), reference)  # no duplicate, none missing


def test_hang_raise_crash_become_rows_while_the_rest_finish(camp_file: Path, reference: dict[str, dict]) -> None:
    out = camp_file.parent / "faults"
    faults = {
        "t_f=80|strategy=nowait|sample=1": ("hang", "timeout"),
        "t_f=90|strategy=nowait|sample=0": ("raise", "error"),
        "t_f=90|strategy=wait|sample=1": ("crash", "crashed"),  # SIGKILL of the solver process (as the OOM killer)
        "t_f=80|strategy=wait|sample=0": ("segv", "crashed"),  # kills the solver process
    }
    spec = ",".join(f"{kind}:{key}" for key, (kind, _) in faults.items())
    camp = load_campaign(camp_file)
    res = run_campaign(camp, workers=2, out_dir=out, progress="none", faults=spec, time_limit=12)
    assert res.finished == 8 and res.counts["crashed"] == 2
    got = _table(out)
    for key, (_, status) in faults.items():
        assert got[key]["status"] == status, got[key]
    assert "time limit of 12 s" in got["t_f=80|strategy=nowait|sample=1"]["message"]
    assert "injected fault" in got["t_f=90|strategy=nowait|sample=0"]["message"]
    assert "SIGSEGV" in got["t_f=80|strategy=wait|sample=0"]["message"]
    assert "SIGKILL" in got["t_f=90|strategy=wait|sample=1"]["message"]
    rest = [k for k in reference if k not in faults]
    assert_same_results({k: got[k] for k in rest}, {k: reference[k] for k in rest})

    # resume skips everything; --retry-failed re-runs exactly the four failures (attempt 2)
    assert run_campaign(camp, workers=2, out_dir=out, progress="none").finished == 0
    res = run_campaign(camp, workers=2, out_dir=out, progress="none", retry_failed=True)
    assert res.todo == 4 and res.finished == 4
    got = _table(out)
    assert {k for k, r in got.items() if r["attempt"] == 2} == set(faults)
    assert_same_results(got, reference)
    assert len(store.read_results(out, latest_only=False)) == 12  # history kept, superseded rows hidden


def test_status_and_changed_campaign_cli(camp_file: Path, reference: dict[str, dict]) -> None:
    out = camp_file.parent / "ref"
    r = CliRunner().invoke(make_app(), ["status", str(camp_file), "--out", str(out)])
    assert r.exit_code == 0, r.output
    feas = sum(v["status"] == "feasible" for v in reference.values())
    assert f"tiny: 8 jobs in 4 cells: done 8 (feasible {feas}), failed 0, missing 0" in r.stdout
    assert "t_f=80|strategy=nowait" in r.stdout
    r = CliRunner().invoke(make_app(), ["status", str(out), "--totals"])  # from the folder alone
    assert r.exit_code == 0 and "done 8" in r.stdout
    changed = camp_file.parent / "changed.yaml"
    changed.write_text(TINY.replace("samples: 2", "samples: 3"))
    r = CliRunner().invoke(make_app(), ["run", str(changed), "--out", str(out)])
    assert r.exit_code == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "differs from the campaign that wrote" in r.stderr
    # the runner's own summary line on a finished campaign
    r = CliRunner().invoke(make_app(), ["run", str(camp_file), "--out", str(out), "--progress", "none"])
    assert r.exit_code == 0 and "8 skipped as already committed" in r.stdout


@pytest.mark.dask
def test_dask_run_gives_the_same_rows(camp_file: Path, reference: dict[str, dict]) -> None:
    distributed = pytest.importorskip("distributed")
    out = camp_file.parent / "dask"
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        res = run_campaign(load_campaign(camp_file), backend="dask", scheduler=cluster.scheduler_address, out_dir=out, progress="none")
    assert res.finished == 8
    assert_same_results(_table(out, latest_only=False), reference)


def _slurm_up() -> bool:
    if shutil.which("sbatch") is None or shutil.which("sinfo") is None:
        return False
    try:
        p = subprocess.run(["sinfo", "-h", "-o", "%t"], capture_output=True, text=True, timeout=20)
    except (OSError, subprocess.SubprocessError):
        return False
    return p.returncode == 0 and any(s.strip() in ("idle", "mix", "alloc") for s in p.stdout.split())


@pytest.mark.slurm
@pytest.mark.skipif(not _slurm_up(), reason="no running SLURM (sbatch/sinfo); see ../shared/slurm/start-local-slurm.sh")
def test_slurm_array_run_gives_the_same_rows(camp_file: Path, reference: dict[str, dict]) -> None:
    out = camp_file.parent / "slurm"
    cli = Path(sys.executable).with_name("capdet-mc")
    cmd = [str(cli), "submit", str(camp_file), "--out", str(out), "--shards", "2", "--cpus-per-task", "1"]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert "submitted array job" in p.stdout
    text = (out / "_slurm" / "tiny-array.sbatch").read_text()
    assert "#SBATCH --array=0-1%2" in text and '--shard "${SLURM_ARRAY_TASK_ID}/2"' in text
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline:  # no sacct here: judge completion from the files
        if len(store.read_results(out, ["key"])) == 8:
            break
        time.sleep(1)
    logs = sorted((out / "_slurm" / "logs").glob("run-*.out"))
    assert len(store.read_results(out, ["key"])) == 8, [lg.read_text()[-2000:] for lg in logs]
    assert_same_results(_table(out, latest_only=False), reference)
    # the follow-up job (afterok) starts only once both array tasks succeeded: it prints the totals first
    deadline = time.monotonic() + 120
    report_log: list[Path] = []
    while time.monotonic() < deadline:
        report_log = sorted((out / "_slurm" / "logs").glob("report-*.out"))
        if report_log and "done 8" in report_log[0].read_text():
            break
        time.sleep(1)
    assert report_log and "missing 0" in report_log[0].read_text()
