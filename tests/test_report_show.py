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
    return subprocess.run(
        [*CLI, *map(str, args)], capture_output=True, text=True, cwd=ROOT, timeout=timeout, check=False
    )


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


@pytest.mark.parametrize("kind", ["missing", "no_trajectory", "not_json"])
def test_bad_solve_folder_is_one_line_exit_2(kind: str, solve_dir: Path, tmp_path: Path) -> None:
    d = tmp_path / "solve"
    if kind != "missing":
        shutil.copytree(solve_dir, d)
        if kind == "no_trajectory":
            (d / "trajectory.parquet").unlink()
        else:
            (d / "summary.json").write_text("{not json")
    r = run_cli("show", d)
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("capdet-mc: error:"), r.stderr
    assert "Traceback" not in r.stderr
