"""``capdet-mc show`` on a real ``capdet-mc solve --out`` folder."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-c", "from capdet_mc.cli.main import main; main()"]
# (rate deg/s, t_f s, strategy): tried in order until one is feasible (a trajectory to show)
CANDIDATES = [("1", "80", "nowait"), ("0", "90", "nowait"), ("2", "100", "nowait"), ("1", "80", "wait")]


def run_cli(*args: str | Path, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*CLI, *map(str, args)], capture_output=True, text=True, cwd=ROOT, timeout=timeout, check=False)


@pytest.fixture(scope="session")
def solve_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("solve")
    scenario = tmp / "scenario.yaml"  # the paper scenario on a coarser capture-angle grid (faster)
    scenario.write_text("guidance:\n  phi_samples: 12\n  wait: {samples: 7}\n")
    tried = []
    for rate, tf, strategy in CANDIDATES:
        out = tmp / f"r{rate}_t{tf}_{strategy}"
        r = run_cli(
            "solve",
            scenario,
            "--out",
            out,
            "--seed",
            "7",
            "--sample",
            "0",
            "--rate-deg-s",
            rate,
            "--t-f",
            tf,
            "--strategy",
            strategy,
            "--nodes",
            "21",
            "--no-verify",
        )
        assert r.returncode in (0, 1), r.stderr
        summary = json.loads((out / "summary.json").read_text())
        tried.append(f"{rate} deg/s {tf} s {strategy}: {summary['status']}")
        if summary["status"] == "feasible" and (out / "trajectory.parquet").is_file():
            return out
    pytest.fail("no feasible maneuver to show among " + "; ".join(tried))


@pytest.fixture(scope="session")
def shown(solve_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("show") / "show"
    r = run_cli("show", solve_dir, "--out", out, "--seconds", "2")
    assert r.returncode == 0, r.stderr
    return out


def test_show_writes_valid_figures_and_animation(shown: Path) -> None:
    from PIL import Image

    for name in ("show_3d", "show_controls", "show_attitude", "show_momentum"):
        p = shown / f"{name}.png"
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", p
        with Image.open(p) as im:
            im.verify()
        with Image.open(p) as im:
            assert im.size[0] >= 800 and im.size[1] >= 300
    gif = shown / "show.gif"
    with Image.open(gif) as im:
        assert im.format == "GIF"
        assert im.n_frames == 20  # 2 s at 10 frames per second
        assert max(im.size) <= 800  # modest size
    assert gif.stat().st_size < 5_000_000
    md = (shown / "show.md").read_text()
    for name in ("show_3d.png", "show_controls.png", "show_momentum.png", "show.gif"):
        assert f"]({name})" in md


def test_show_draws_the_capture_from_post_capture_parquet(solve_dir: Path, shown: Path) -> None:
    """The solve ran the post-capture simulation: show draws it, and the numbers it reads from post_capture.parquet
    are the summary's; the total momenta recomputed from the file's states (Pinocchio on chaser.urdf + the target's
    inertia) are conserved through grasp, deceleration and drift."""
    from PIL import Image

    from capdet_mc.report.grasp import capture_histories
    from capdet_mc.report.kinematics import ChaserKinematics
    from capdet_mc.report.maneuver import load_solve

    assert (solve_dir / "post_capture.parquet").is_file()
    with Image.open(shown / "show_capture.png") as im:
        im.verify()
    assert "](show_capture.png)" in (shown / "show.md").read_text()
    sol = load_solve(solve_dir)
    pc = sol.summary.post_capture
    C = capture_histories(sol, ChaserKinematics(sol.urdf, sol.summary.end_effector_link))
    assert C.rc_pin_error < 1e-9  # the file's chaser CoM is Pinocchio's for its configuration
    assert np.linalg.norm(C.force, axis=1).max() == pytest.approx(pc.grasp_force_peak, rel=1e-12)
    assert np.linalg.norm(C.torque, axis=1).max() == pytest.approx(pc.grasp_torque_peak, rel=1e-12)
    lim = np.asarray(sol.summary.limits.joint_torque_max)
    assert (np.abs(C.tau[C.phase == 0]) / lim).max() == pytest.approx(pc.joint_torque_limit_ratio, rel=1e-12)
    w = np.rad2deg(np.linalg.norm(C.wcomb[C.end_of_deceleration]))
    assert w == pytest.approx(pc.combined_rate_deg_s, rel=1e-9, abs=1e-12)
    scale = np.linalg.norm(C.h_r[0])  # the target's momentum at closure, which the capture takes over
    assert np.linalg.norm(C.h - C.h[0], axis=1).max() <= 1e-6 * scale
    p_scale = sol.summary.chaser_mass * np.linalg.norm(sol.cols("vc")[-1])
    assert np.linalg.norm(C.p - C.p[0], axis=1).max() <= 1e-6 * p_scale
    # capture and detumble: the target's rate is gone after the deceleration
    assert sol.summary.maneuver == "capture_detumble"
    assert np.linalg.norm(C.wr[C.end_of_deceleration]) < 0.01 * np.linalg.norm(C.wr[0])


def test_show_without_post_capture_draws_no_capture(solve_dir: Path, tmp_path: Path) -> None:
    d = tmp_path / "solve"
    shutil.copytree(solve_dir, d)
    (d / "post_capture.parquet").unlink()
    out = tmp_path / "show"
    (out).mkdir()
    (out / "show_capture.png").write_bytes(b"stale")  # left by an earlier show of another folder
    r = run_cli("show", d, "--out", out, "--no-animation")
    assert r.returncode == 0, r.stderr
    assert not (out / "show_capture.png").exists() and (out / "show_controls.png").is_file()
    md = (out / "show.md").read_text()
    assert "show_capture" not in md and "post-capture:" not in md


def test_momenta_recomputed_from_the_files(solve_dir: Path) -> None:
    """h_r, the chaser CoM (Pinocchio on chaser.urdf) and h_comb (eq. 14) agree with the solver's files."""
    from capdet_mc.report.kinematics import ChaserKinematics, histories
    from capdet_mc.report.maneuver import load_solve

    sol = load_solve(solve_dir)
    s = sol.summary.model_dump()
    kin = ChaserKinematics(sol.urdf, s["end_effector_link"])
    H = histories(sol, kin)
    cap = s["capture"]
    assert H.rc_pin_error is not None and H.rc_pin_error < 1e-9  # CoM from r0, q0, theta = the rc columns
    h_r = np.linalg.norm(H.h_r, axis=1)
    assert np.allclose(h_r, cap["h_r_norm"], rtol=1e-6)  # torque-free target: |h_r| conserved
    assert np.allclose(H.h_r[-1], cap["h_r"], rtol=1e-6, atol=1e-9)
    assert kin.mass == pytest.approx(s["chaser_mass"])
    # at capture a capture-and-detumble maneuver leaves (almost) no combined momentum
    assert np.linalg.norm(H.h_comb[-1]) <= 1e-6 * cap["h_r_norm"] + 1e-9
    assert np.allclose(H.h_comb[-1], cap["h_comb"], atol=1e-6 * cap["h_r_norm"] + 1e-9)
    # the end-effector meets the grapple fixture at t_f
    assert np.linalg.norm(H.ee[-1] - H.grapple[-1]) < 1e-3
    traj = pd.read_parquet(solve_dir / "trajectory.parquet")
    assert len(H.t) == len(traj)


@pytest.mark.parametrize("kind", ["missing", "no_trajectory", "not_json", "bad_post_capture"])
def test_bad_solve_folder_is_one_line_exit_2(kind: str, solve_dir: Path, tmp_path: Path) -> None:
    d = tmp_path / "solve"
    if kind != "missing":
        shutil.copytree(solve_dir, d)
        if kind == "no_trajectory":
            (d / "trajectory.parquet").unlink()
        elif kind == "bad_post_capture":
            pd.read_parquet(d / "post_capture.parquet").drop(columns=["wcomb_x"]).to_parquet(d / "post_capture.parquet")
        else:
            (d / "summary.json").write_text("{not json")
    r = run_cli("show", d)
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("capdet-mc: error:"), r.stderr
    assert "Traceback" not in r.stderr
    if kind == "bad_post_capture":
        assert "post_capture.parquet" in lines[0] and "wcomb_x" in lines[0]
