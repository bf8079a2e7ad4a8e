"""End to end: closed-loop testbed runs through run_experiment, their files, and the hooks for re-planning (a) and
the capture simulation (b)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from experiment_support import planar_planner
from scipy.spatial.transform import Rotation

from capdet_mc.config import with_overrides
from capdet_mc.experiment.config import ExperimentConfig
from capdet_mc.experiment.loop import CaptureOutcome, CaptureRequest, ReplanRequest, run_once
from capdet_mc.experiment.planar import PlanarChaser, wrap
from capdet_mc.experiment.run import run_experiment
from capdet_mc.experiment.testbed import default_fss_urdf
from capdet_mc.model.chaser import ChaserModel
from capdet_mc.solve import ManeuverResult, solve_maneuver

CFG = ExperimentConfig()
SEED = 2019
RUN_FIELDS = ("run", "seed", "maneuver", "captured", "capture_time", "ee_error_at_capture", "target_initial_rate_deg_s",
              "replans", "replan_time_median", "replan_time_max", "status")


def _rigid_merge(req: CaptureRequest) -> CaptureOutcome:
    """Test double of hook (b): checks what the hook receives against the planar truth, and answers with the rate
    of an impulsive, momentum-conserving rigid merge (joints and rotor locked) - not the post-capture simulation."""
    fss = ChaserModel.from_urdf(default_fss_urdf(), "Link_EE")
    D = fss.dynamics(fss.new_data(), req.chaser_state)
    data = req.chaser.new_data()
    _, ee, _ = req.chaser.points(data, req.q)
    np.testing.assert_allclose(req.frame.point_to_table(D.r_e), ee, atol=1e-12)  # same kinematics, 3-D and planar
    assert float(wrap(req.frame.target_yaw(req.target_attitude) - req.target_state[2])) == pytest.approx(0.0, abs=1e-12)
    p_c, h_c, r_c = req.chaser.momentum(data, req.q, req.v)
    xt = req.target_state
    m_t, I_t = req.target.mass, req.target.inertia
    M = req.chaser.mass + m_t
    r_g = (req.chaser.mass * r_c + m_t * xt[:2]) / M
    P = p_c + m_t * xt[3:5]
    H = h_c + I_t * xt[5] + m_t * (xt[0] * xt[4] - xt[1] * xt[3]) - (r_g[0] * P[1] - r_g[1] * P[0])
    com_b = r_c - req.q[:2]  # chaser CoM from the base origin
    I_c = req.chaser.mass_matrix(data, req.q)[2, 2] - req.chaser.mass * float(com_b @ com_b)  # locked, about the chaser CoM
    I = I_c + req.chaser.mass * float((r_c - r_g) @ (r_c - r_g)) + I_t + m_t * float((xt[:2] - r_g) @ (xt[:2] - r_g))
    return CaptureOutcome(pd.DataFrame({"run": [], "t": [], "phase": []}), float("nan"), float(np.rad2deg(H / I)))


@pytest.fixture(scope="module")
def capture_only_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, Path]:
    out = tmp_path_factory.mktemp("capture_only")
    doc = run_experiment(None, 1, SEED, out, "capture_only", capture=_rigid_merge)
    return doc, out


def test_capture_only_testbed_run_end_to_end(capture_only_run: tuple[dict, Path]) -> None:
    """The shipped config, the one guidance pipeline (capture_only plans stay in the table's plane), one full run."""
    doc, out = capture_only_run
    r = doc["runs"][0]
    for f in RUN_FIELDS:
        assert f in r
    assert r["status"] == "captured" and r["captured"]
    assert r["ee_error_at_capture_est"] <= CFG.capture.gripper_threshold < r["ee_error_at_capture"] + 0.02
    assert r["replans"] == 1 and r["replan_time_max"] > 0
    assert r["target_initial_rate_deg_s"] == pytest.approx(5.0)
    assert "grasp_force_peak" in r and "combined_rate_deg_s" in r  # filled by the hook
    tel = pd.read_parquet(out / "telemetry.parquet")
    rep = pd.read_parquet(out / "replans.parquet")
    assert list(rep["kind"]) == ["initial"] and rep["status"].iloc[0] == "feasible" and bool(rep["planar"].iloc[0])
    assert rep["iterations_step1"].iloc[0] >= 1 and rep["iterations_step2"].iloc[0] >= 1
    # one row per 50 Hz sample from t = 0 to the capture trigger
    k = np.arange(len(tel))
    np.testing.assert_allclose(tel["t"], k * 0.02, atol=1e-9)
    assert tel["t"].iloc[-1] == pytest.approx(r["capture_time"])
    assert (tel["plan_id"] == 0).all() and (tel["run"] == 0).all()
    # the loop followed the plan in the truth
    assert np.max(np.hypot(tel["x"] - tel["ref_x"], tel["y"] - tel["ref_y"])) < 0.02
    for j in (1, 2, 3):
        assert np.max(np.abs(tel[f"theta_{j}"] - tel[f"ref_theta_{j}"])) < np.deg2rad(1.0)
    # actuator limits after modulation and saturation
    lim = np.array([1.8, 1.8, 2.5])
    assert (np.abs(tel[["app_tau_1", "app_tau_2", "app_tau_3"]].to_numpy()) <= lim + 1e-12).all()
    assert (np.abs(tel["app_n"]) <= CFG.chaser.wheel.torque_max + 1e-12).all()
    on = ((tel["thrusters_on"].to_numpy()[:, None] >> np.arange(8)) & 1).sum(axis=1)
    assert on.max() <= 8
    f_app = np.hypot(tel["app_fx"], tel["app_fy"])
    assert f_app.max() <= 2 * np.sqrt(2) * 0.15 * 1.1 + 1e-12  # at most two thrusters per direction, +10 %
    # the estimate is close to the truth
    assert np.max(np.hypot(tel["est_x"] - tel["x"], tel["est_y"] - tel["y"])) < 0.01
    # the target held its station and rate until capture (the small fluctuations of Fig. 14)
    assert np.max(np.abs(np.rad2deg(tel["tgt_psi_dot"]) - 5.0)) < 0.5
    for name in ("fig13_snapshots.png", "fig14_angular_velocity.png", "fig15_velocity_joints.png"):
        assert (out / name).stat().st_size > 10_000
    assert json.loads((out / "experiment.json").read_text())["runs"][0]["status"] == "captured"


@pytest.mark.slow  # two full 70 s runs (~20 s on one core, ~35 s with two BLAS threads on a shared machine)
def test_capture_detumble_with_a_planar_capture_attitude() -> None:
    """capture_detumble needs the planar capture angle the guidance does not choose yet (experiment_support): with
    it, the closed loop ends 2 cm or closer to the fixture at t_f, and the two vehicles' angular momentum about
    their combined CoM is what the plan makes it there (near zero) - but not at the 5 cm trigger, ~2 s earlier."""
    r = run_once(CFG, "capture_detumble", 0, SEED, planner=planar_planner, continue_to_tf=True)
    s = r.summary
    assert s["status"] == "captured", s.get("message")
    assert s["ee_error_at_tf"] < 0.02
    assert s["capture_time"] < CFG.guidance.t_f - 1.0
    h_t = s["target_spin_angular_momentum"]
    assert abs(s["combined_angular_momentum_at_capture"]) > abs(h_t)  # Step 1's force still changes it after the trigger
    armed = ExperimentConfig(capture={"trigger_window": 0.0})
    s2 = run_once(armed, "capture_detumble", 0, SEED, planner=planar_planner).summary
    assert s2["status"] == "captured" and s2["capture_time"] == pytest.approx(CFG.guidance.t_f)
    assert abs(s2["combined_angular_momentum_at_capture"]) < 0.1 * abs(h_t)


def test_failed_guidance_is_recorded_and_the_other_runs_go_on(tmp_path: Path) -> None:
    weak = ExperimentConfig(guidance={"force_max": 0.02})
    doc = run_experiment(weak, 2, SEED, tmp_path, "capture_detumble")
    assert [r["status"] for r in doc["runs"]] == ["guidance_infeasible", "guidance_infeasible"]
    assert [r["guidance"]["failed_step"] for r in doc["runs"]] == ["step1", "step1"]
    rep = pd.read_parquet(tmp_path / "replans.parquet")
    assert list(rep["run"]) == [0, 1] and (rep["status"] == "infeasible").all()
    assert len(pd.read_parquet(tmp_path / "telemetry.parquet")) == 0


def test_a_plan_that_leaves_the_table_plane_is_refused() -> None:
    def tilted(sc):  # noqa: ANN001, ANN202
        res = solve_maneuver(sc)
        tr = res.trajectory.copy()
        q = (Rotation.from_rotvec([0.0, 0.02, 0.0]) * Rotation.from_quat(tr[["q0_x", "q0_y", "q0_z", "q0_w"]].to_numpy())).as_quat()
        tr[["q0_x", "q0_y", "q0_z", "q0_w"]] = q
        return ManeuverResult(res.summary, tr, res.chaser_urdf)

    s = run_once(CFG, "capture_only", 0, SEED, planner=tilted).summary
    assert s["status"] == "guidance_not_planar" and "tilt" in s["message"]


def test_replan_hook_is_called_every_period_with_the_estimated_state() -> None:
    """Hook (a): called at 10, 20 s (a 25 s run), with the estimated chaser state at that time in a frame at the
    target's estimated CoM; an answer that is not a feasible planar plan is recorded and the plan in force kept."""
    calls: list[ReplanRequest] = []

    def replan(req: ReplanRequest) -> ManeuverResult:
        calls.append(req)
        return solve_maneuver(with_overrides(req.scenario, {"limits.force_max": 1e-3}))  # infeasible: Step 1

    r = run_once(CFG, "capture_only", 0, SEED, replan=replan, t_end=25.0)
    assert [c.t for c in calls] == pytest.approx([10.0, 20.0])
    assert list(r.replans["kind"]) == ["initial", "replan", "replan"]
    assert list(r.replans["used"]) == [True, False, False]
    assert (r.telemetry["plan_id"] == 0).all()
    nominal = PlanarChaser.from_urdf(default_fss_urdf(), "Link_EE")
    fss = ChaserModel.from_urdf(default_fss_urdf(), "Link_EE")
    for c in calls:
        row = r.telemetry[np.isclose(r.telemetry["t"], c.t)].iloc[0]
        q_est = row[["est_x", "est_y", "est_psi", "est_theta_1", "est_theta_2", "est_theta_3"]].to_numpy(float)
        com, _, _ = nominal.points(nominal.new_data(), q_est)
        r_c, _ = fss.positions(fss.new_data(), c.chaser_state)
        np.testing.assert_allclose(c.frame.point_to_table(r_c), com, atol=1e-12)
        np.testing.assert_allclose(c.frame.origin, row[["tgt_est_x", "tgt_est_y"]].to_numpy(float), atol=1e-12)
        psi_t = float(c.frame.target_yaw(np.array(c.scenario.target.attitude)))
        assert float(wrap(psi_t - row["tgt_est_psi"])) == pytest.approx(0.0, abs=1e-12)
        assert c.frame.alpha == pytest.approx(r.plans[0].frame.alpha)
