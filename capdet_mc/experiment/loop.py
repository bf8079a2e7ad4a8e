"""One testbed run in closed loop at the control rate (Sec. 6.2): navigation -> tracking -> modulation -> truth.

Per sample t_k = k dt (dt = 1 / tracking.rate_hz, 50 Hz):

1. the sensors measure the truth at t_k and the filters update (:mod:`.navigation`);
2. re-plan hook (a): every ``guidance.replan_period`` s while t_k < t_ps, ``replan(ReplanRequest) -> ManeuverResult``
   solves the guidance from the estimated state at this elapsed time; a feasible, planar result becomes the
   plan in force, anything else is recorded and the previous plan is kept (the paper follows the latest
   available solution). Without a ``replan`` function the run flies the plan computed at t = 0;
3. capture trigger: the estimated end-effector within ``capture.gripper_threshold`` of the estimated fixture;
   capture hook (b): ``capture(CaptureRequest) -> CaptureOutcome`` simulates grasp, deceleration and free drift
   from the true state at that sample. Without it the run ends at the trigger;
4. the tracker's command (feed-forward + LQR) goes to the actuators: the force (rotated into the base frame
   by the estimated yaw) to thruster allocation and Delta-Sigma pulses, the base torque to the wheel's speed
   loop, the joint torques clipped at the motors' limits; the target's controller drives its own thrusters;
5. the truth integrates [t_k, t_k + dt] under those held inputs (RK4, two sub-steps), with the table's tilt and
   residual torques acting on both vehicles.

The guidance plans in the frame G of :mod:`.testbed` (the target's *estimated* CoM at the origin, its estimated
yaw and spin, the chaser at rest at its estimated position); telemetry is in the table frame.

Per-run dispersions (:class:`Dispersion`) come from ``default_rng(SeedSequence(seed, spawn_key=(run,)))`` only.
"""

from __future__ import annotations

import time
import traceback
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import pandas as pd
import pinocchio as pin
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from ..config import ConfigError, Scenario
from ..model.chaser import ChaserState
from ..model.keepout import union_signed_distance
from ..model.target import TargetModel
from ..solve import ManeuverResult, build_chaser, solve_maneuver
from .config import ExperimentConfig
from .navigation import VehicleNavigation
from .plan import Plan, PlanReference, planar_problem, planarity
from .planar import BodyScales, PlanarBody, PlanarChaser, rk4, rot2, wrap
from .target_control import TargetController
from .testbed import R_START_G, GuidanceFrame, build_scenario, chaser_urdf, guidance_chaser, start_frame, target_model
from .thrusters import DeltaSigma, ThrusterLayout, allocate
from .tracking import Tracker
from .wheel import ReactionWheel

Array = NDArray[np.float64]
Planner = Callable[[Scenario], ManeuverResult]


# --------------------------------------------------------------------------- hooks (a) and (b)
@dataclass(frozen=True)
class ReplanRequest:
    """What a re-plan gets (hook (a)): solve the guidance from ``chaser_state`` at elapsed maneuver time ``t``.

    scenario: the testbed scenario with the target's attitude and spin *estimated at t* (``target.attitude`` is
    its attitude at t, in ``frame``) and the run's t_f; chaser_state: the estimated chaser state at t in
    ``frame`` (paper convention: r0, q0, theta, u = [r0_dot; w0; u_m]); frame: G with the target's estimated CoM
    at t at its origin; previous: the plan in force. The returned trajectory's ``t`` is maneuver time (t .. t_f).
    """

    t: float
    scenario: Scenario
    chaser_state: ChaserState
    frame: GuidanceFrame
    previous: Plan


ReplanFn = Callable[[ReplanRequest], ManeuverResult]


@dataclass(frozen=True)
class CaptureRequest:
    """What the capture simulation gets (hook (b)) at the trigger sample t: the true states of both vehicles.

    chaser: the dispersed truth model (with the wheel joint) and its planar (q, v); chaser_state: the same state
    as a 3-D ChaserState in ``frame`` (the wheel's relative speed ``wheel_speed`` apart, rad/s); target: truth
    body, planar state [X, Y, psi, X_dot, Y_dot, psi_dot] (table), and in ``frame`` its attitude (xyzw) and
    angular velocity; target_model: geometry and fixture; maneuver: capture_detumble / capture_only.
    """

    t: float
    maneuver: str
    deceleration_s: float
    chaser: PlanarChaser
    q: Array
    v: Array
    chaser_state: ChaserState
    wheel_speed: float
    target: PlanarBody
    target_state: Array
    target_attitude: Array
    target_angular_velocity: Array
    target_model: TargetModel
    frame: GuidanceFrame


@dataclass
class CaptureOutcome:
    """Hook (b)'s answer: telemetry rows after the trigger (the telemetry's columns where they apply, ``phase`` one of
    'grasp', 'deceleration', 'drift' (Fig. 13 marks the first 'drift' row), plus the contact force and torque),
    grasp_force_peak (N), combined_rate_deg_s (after the deceleration), status ('captured' or why not)."""

    telemetry: pd.DataFrame
    grasp_force_peak: float
    combined_rate_deg_s: float
    status: str = "captured"


CaptureFn = Callable[[CaptureRequest], CaptureOutcome]


# --------------------------------------------------------------------------- dispersions
@dataclass(frozen=True)
class Dispersion:
    """One run's draws: per-thruster force scales, target start yaw offset (rad), body mass / inertia scales,
    table tilt (m/s^2, table frame, shared), residual torques (N m), chaser pre-positioning errors."""

    chaser_thrusters: Array
    target_thrusters: Array
    target_yaw: float
    chaser_scales: BodyScales
    target_mass: float
    target_inertia: float
    tilt: Array
    chaser_torque: float
    target_torque: float
    chaser_position: Array
    chaser_yaw: float
    chaser_joints: Array

    @classmethod
    def draw(cls, cfg: ExperimentConfig, n_bodies: int, n_joints: int, rng: np.random.Generator,
             chaser_yaw_inertia: float, target_yaw_inertia: float) -> Dispersion:
        d = cfg.dispersions

        def u(half: float, size: int | None = None) -> Any:
            return rng.uniform(-half, half, size=size)

        tilt_dir = rng.uniform(0.0, 2.0 * np.pi)
        tilt_mag = rng.uniform(0.0, cfg.table.residual_acceleration)
        alpha = cfg.table.residual_angular_acceleration_rad
        return cls(
            chaser_thrusters=1.0 + u(d.thruster_force, 8),
            target_thrusters=1.0 + u(d.thruster_force, 8),
            target_yaw=float(np.deg2rad(u(d.target_attitude_deg))),
            chaser_scales=BodyScales(1.0 + u(d.mass, n_bodies), 1.0 + u(d.inertia, n_bodies)),
            target_mass=float(1.0 + u(d.mass)),
            target_inertia=float(1.0 + u(d.inertia)),
            tilt=tilt_mag * np.array([np.cos(tilt_dir), np.sin(tilt_dir)]),
            chaser_torque=float(u(1.0) * alpha * chaser_yaw_inertia),
            target_torque=float(u(1.0) * alpha * target_yaw_inertia),
            chaser_position=u(d.chaser_position, 2),
            chaser_yaw=float(np.deg2rad(u(d.chaser_yaw_deg))),
            chaser_joints=np.deg2rad(u(d.chaser_joints_deg, n_joints)),
        )

    def as_dict(self) -> dict[str, Any]:
        out = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in asdict(self).items() if k != "chaser_scales"}
        out["chaser_mass_scales"] = self.chaser_scales.mass.tolist()
        out["chaser_inertia_scales"] = self.chaser_scales.inertia.tolist()
        return out


# --------------------------------------------------------------------------- result
@dataclass
class RunResult:
    summary: dict[str, Any]
    telemetry: pd.DataFrame
    replans: pd.DataFrame
    post_capture: pd.DataFrame | None = None
    plans: list[Plan] = field(default_factory=list)


def _guidance_row(run: int, plan_id: int, t: float, kind: str, result: ManeuverResult, compute_time: float,
                  planar_msg: str | None, used: bool) -> dict[str, Any]:
    sm = result.summary
    s1, s2 = sm["steps"]["step1"], sm["steps"]["step2"]
    return {
        "run": run, "plan_id": plan_id, "t": t, "kind": kind, "status": sm["status"], "failed_step": sm.get("failed_step"),
        "message": (sm.get("message") or "")[:300], "planar": planar_msg is None if sm["status"] == "feasible" else None,
        "planarity": planar_msg or "", "used": used,
        "iterations_step1": int(s1["iterations"]), "iterations_step2": int(s2["iterations"]),
        "compute_time": compute_time, "time_step1": float(sm["timing"].get("step1", np.nan)),
        "time_step2": float(sm["timing"].get("step2", np.nan)),
        "cost_step1": s1["cost"] if s1["cost"] is not None else np.nan,
        "cost_step2": s2["cost"] if s2["cost"] is not None else np.nan,
        "t_ps": sm.get("t_ps") if sm.get("t_ps") is not None else np.nan,
    }


def telemetry_columns(n: int) -> list[str]:
    """Telemetry column names after ``run, plan_id`` (table frame, SI, radians; see :func:`run_once`)."""
    j = [str(i + 1) for i in range(n)]
    pose = ["x", "y", "psi"]
    rate = ["vx", "vy", "psi_dot"]
    ctrl = ["fx", "fy", "n"] + [f"tau_{i}" for i in j]
    return (["t"] + pose + [f"theta_{i}" for i in j] + rate + [f"dtheta_{i}" for i in j]
            + ["com_x", "com_y", "vcom_x", "vcom_y", "ee_x", "ee_y", "wheel_speed"]
            + [f"est_{c}" for c in pose + rate] + [f"est_theta_{i}" for i in j] + [f"est_dtheta_{i}" for i in j] + ["est_gyro_bias"]
            + [f"ref_{c}" for c in pose] + [f"ref_theta_{i}" for i in j] + [f"ref_{c}" for c in rate] + [f"ref_dtheta_{i}" for i in j]
            + [f"ff_{c}" for c in ctrl] + [f"cmd_{c}" for c in ctrl]
            + ["app_fx", "app_fy", "app_thruster_torque", "app_n"] + [f"app_tau_{i}" for i in j] + ["thrusters_on", "alloc_scale"]
            + [f"tgt_{c}" for c in pose + rate] + [f"tgt_est_{c}" for c in pose + rate]
            + ["tgt_app_fx", "tgt_app_fy", "tgt_app_n", "tgt_thrusters_on", "fix_x", "fix_y"]
            + ["ee_fixture_distance", "ee_fixture_distance_est"])


class _Telemetry:
    """Rows of the control-rate samples (one flat vector each, columns :func:`telemetry_columns`)."""

    def __init__(self) -> None:
        self.names: list[str] = []
        self.rows: list[Array] = []
        self.ids: list[tuple[int, int]] = []
        self.extra: dict[str, Array] = {}

    def add(self, run: int, plan_id: int, values: Array) -> None:
        self.rows.append(values)
        self.ids.append((run, plan_id))

    def last(self, name: str) -> float:
        return float(self.rows[-1][self.names.index(name)])

    def frame(self) -> pd.DataFrame:
        if not self.rows:
            return pd.DataFrame(columns=["run", "plan_id", "phase", *self.names])
        data = np.asarray(self.rows, float).reshape(len(self.rows), len(self.names))
        ids = np.asarray(self.ids, dtype=np.int64).reshape(len(self.ids), 2)
        df = pd.DataFrame(data, columns=self.names)
        df.insert(0, "phase", "approach")
        df.insert(0, "plan_id", ids[:, 1])
        df.insert(0, "run", ids[:, 0])
        for k, v in self.extra.items():
            df[k] = v
        for c in ("thrusters_on", "tgt_thrusters_on"):
            df[c] = df[c].astype(np.int64)
        return df


def chaser_state_3d(frame: GuidanceFrame, q: Array, v: Array, n: int) -> ChaserState:
    """A planar chaser state [X, Y, psi, theta] / its rate as the guidance's 3-D ChaserState in frame G."""
    r0 = frame.point_to_guidance(np.asarray(q[:2], float))
    q0 = frame.base_quat(float(q[2]))
    u = np.concatenate([frame.vector_to_guidance(np.asarray(v[:2], float)), [0.0, 0.0, float(v[2])], v[3 : 3 + n]])
    return ChaserState(r0, q0, np.asarray(q[3 : 3 + n], float).copy(), u)


# --------------------------------------------------------------------------- the run
def check_against_urdf(cfg: ExperimentConfig) -> PlanarChaser:
    """The nominal planar chaser of the config; ConfigError (one line) when the config does not fit its URDF."""
    nominal = PlanarChaser.from_urdf(chaser_urdf(cfg), cfg.chaser.end_effector_link)
    n = nominal.n
    for name in ("initial_joints_deg", "grasp_joints_deg"):
        if len(getattr(cfg.chaser, name)) != n:
            raise ConfigError(f"field 'chaser.{name}': expected {n} angles (one per joint of {nominal.urdf.name})")
    if len(cfg.navigation.encoder_resolution_arcsec) != n:
        raise ConfigError(f"field 'navigation.encoder_resolution_arcsec': expected {n} values (one per joint of {nominal.urdf.name})")
    return nominal


def run_once(cfg: ExperimentConfig, maneuver: str, run: int, seed: int, *, planner: Planner = solve_maneuver,
             replan: ReplanFn | None = None, capture: CaptureFn | None = None, continue_to_tf: bool = False,
             t_end: float | None = None) -> RunResult:
    """One closed-loop testbed run; never raises for an ordinary outcome (``summary['status']``).

    continue_to_tf: a diagnostic; the trigger is recorded but the loop keeps tracking the plan to t_f (no
    gripper), so the end-effector error at t_f is measured. t_end: stop early (a shortened run).
    """
    summary: dict[str, Any] = {"run": run, "seed": seed, "maneuver": maneuver, "captured": False, "capture_time": None,
                               "ee_error_at_capture": None, "status": "error"}
    guid_rows: list[dict[str, Any]] = []
    tel = _Telemetry()
    plans: list[Plan] = []
    try:
        post = _run(cfg, maneuver, run, seed, planner, replan, capture, continue_to_tf, t_end, summary, guid_rows, tel, plans)
    except ConfigError:
        raise
    except Exception as e:  # a bug in one run is a visible 'error' run, the campaign goes on
        summary["status"] = "error"
        summary["message"] = f"{type(e).__name__}: {e} | " + traceback.format_exc(limit=4).replace("\n", " ")[-800:]
        post = None
    times = [r["compute_time"] for r in guid_rows]
    summary["replans"] = len(guid_rows)
    summary["replan_time_median"] = float(np.median(times)) if times else None
    summary["replan_time_max"] = float(np.max(times)) if times else None
    return RunResult(summary, tel.frame(), pd.DataFrame(guid_rows), post, plans)


def _run(cfg: ExperimentConfig, maneuver: str, run: int, seed: int, planner: Planner, replan: ReplanFn | None,
         capture: CaptureFn | None, continue_to_tf: bool, t_end: float | None, summary: dict[str, Any],
         guid_rows: list[dict[str, Any]], tel: _Telemetry, plans: list[Plan]) -> pd.DataFrame | None:
    dt = 1.0 / cfg.tracking.rate_hz
    ss = np.random.SeedSequence(int(seed), spawn_key=(int(run),))
    rng_disp, rng_nav_c, rng_nav_t = (np.random.default_rng(s) for s in ss.spawn(3))
    urdf = chaser_urdf(cfg)
    ee = cfg.chaser.end_effector_link
    nominal = check_against_urdf(cfg)
    n = nominal.n
    tel.names = telemetry_columns(n)
    theta0 = np.asarray(cfg.chaser.initial_joints_rad, float)
    tgt_cfg = cfg.target
    t_izz = float(np.asarray(tgt_cfg.inertia)[2, 2])
    ndata = nominal.new_data()
    M0 = nominal.mass_matrix(ndata, np.concatenate([[0.0, 0.0, 0.0], theta0]))
    disp = Dispersion.draw(cfg, nominal.model.njoints - 1, n, rng_disp, float(M0[2, 2]), t_izz)
    summary["dispersions"] = disp.as_dict()
    truth = PlanarChaser.from_urdf(urdf, ee, wheel_inertia=cfg.chaser.wheel.inertia, scales=disp.chaser_scales, tilt=disp.tilt)
    tdata = truth.new_data()
    target = PlanarBody(tgt_cfg.mass * disp.target_mass, t_izz * disp.target_inertia, disp.tilt.copy())
    tmodel = target_model(cfg)
    g_body = tmodel.grapple_point_body[:2]

    # ---------------- initial truth: the chaser pre-positioned where the guidance assumes it (plus errors), at rest;
    # the target at its station, spinning at its rate, its yaw the nominal one plus the dispersion
    gch = guidance_chaser(cfg)
    base_nom = np.asarray(cfg.chaser.base_position, float)
    frame_nom, _ = start_frame(gch, theta0, base_nom, np.asarray(tgt_cfg.position, float))
    psi_c0 = float(frame_nom.base_yaw(Rotation.from_matrix(R_START_G).as_quat()))
    qc = np.concatenate([base_nom + disp.chaser_position, [psi_c0 + disp.chaser_yaw], theta0 + disp.chaser_joints, [0.0]])
    vc = np.zeros(truth.nv)
    xt = np.array([*tgt_cfg.position, tgt_cfg.initial_attitude_rad + disp.target_yaw, 0.0, 0.0, tgt_cfg.rate_rad])
    summary["target_initial_rate_deg_s"] = float(np.rad2deg(xt[5]))

    nav_c = VehicleNavigation(cfg.navigation, dt, rng_nav_c, qc[:3], vc[:3], qc[3 : 3 + n], vc[3 : 3 + n])
    nav_t = VehicleNavigation(cfg.navigation, dt, rng_nav_t, xt[:3], xt[3:6])

    # ---------------- the plan at t = 0, from the estimates
    pose_c, _ = nav_c.pose()
    pose_t, vel_t = nav_t.pose()
    sc, frame = build_scenario(cfg, maneuver, pose_c[:2], pose_t[:2], float(pose_t[2]), float(vel_t[2]))
    tic = time.perf_counter()
    res0 = planner(sc)
    ct = time.perf_counter() - tic
    plan = Plan(0, 0.0, frame, res0, ct)
    plans.append(plan)
    sm0 = res0.summary
    msg = planar_problem(res0.trajectory, frame) if sm0["status"] == "feasible" and res0.trajectory is not None else None
    guid_rows.append(_guidance_row(run, 0, 0.0, "initial", res0, ct, msg, sm0["status"] == "feasible" and msg is None))
    summary["guidance"] = {"status": sm0["status"], "failed_step": sm0.get("failed_step"), "message": sm0.get("message"),
                           "t_ps": sm0.get("t_ps"), "capture": sm0.get("capture")}
    if sm0["status"] != "feasible":
        summary["status"] = f"guidance_{sm0['status']}"
        return None
    summary["guidance"]["planarity"] = planarity(res0.trajectory, frame)  # type: ignore[arg-type]
    if msg is not None:
        summary["status"] = "guidance_not_planar"
        summary["message"] = msg
        return None
    plan.reference = PlanReference(res0, frame, nominal)
    tracker = Tracker(nominal, cfg.tracking)
    tracker.follow(plan.reference, 0.0)
    _, r_ko = build_chaser(sc)
    t_f = float(sm0["t_f"])
    t_ps = float(sm0["t_ps"])
    t_stop = t_f if t_end is None else min(t_f, float(t_end))

    # ---------------- actuators and the target's controller
    ch_thr, tg_thr = cfg.chaser.thrusters, tgt_cfg.thrusters
    lay_c = ThrusterLayout.corners(ch_thr.half_width, ch_thr.force)
    lay_t = ThrusterLayout.corners(tg_thr.half_width, tg_thr.force)
    f_true_c = ch_thr.force * disp.chaser_thrusters
    f_true_t = tg_thr.force * disp.target_thrusters
    Bc, Bt = lay_c.matrix, lay_t.matrix
    ds_c, ds_t = DeltaSigma(8, ch_thr.force), DeltaSigma(8, tg_thr.force)
    wheel = ReactionWheel(cfg.chaser.wheel, dt)
    tctl = TargetController(tgt_cfg.controller, tgt_cfg.mass, t_izz, np.asarray(tgt_cfg.position, float), float(xt[2]), tgt_cfg.rate_rad)
    tau_lim = nominal.torque_max
    wheel_i = 3 + n

    stats = {"keepout_min": np.inf, "keepout_min_t": None, "joint_margin_min": np.inf, "alloc_scaled": 0, "joint_clipped": 0,
             "wheel_saturated": 0, "force_peak_fraction": 0.0, "joint_torque_peak_fraction": 0.0, "wheel_torque_peak_fraction": 0.0,
             "target_alloc_scaled": 0, "samples": 0, "wheel_speed_peak": 0.0}
    next_replan = cfg.guidance.replan_period
    captured_at: float | None = None
    k_max = int(round(t_stop / dt))
    post: pd.DataFrame | None = None
    sub = 2
    for k in range(k_max + 1):
        t = k * dt
        # 1. navigation
        nav_c.step(qc[0], qc[1], qc[2], vc[2], qc[3 : 3 + n])
        nav_t.step(xt[0], xt[1], xt[2], xt[5])
        pc, pvc = nav_c.pose()
        th_e, thd_e = nav_c.joints()
        q_est = np.concatenate([pc, th_e])
        v_est = np.concatenate([pvc, thd_e])
        pt_e, vt_e = nav_t.pose()

        # 2. re-plan hook (a)
        if replan is not None and t >= next_replan - 1e-9 and t < t_ps - 1e-9:
            next_replan += cfg.guidance.replan_period
            plan = _replan(cfg, maneuver, run, t, replan, plan, plans, guid_rows, q_est, v_est, pt_e, vt_e, nominal, tracker) or plan

        # 3. capture trigger (on the estimates; the truth recorded)
        _, ee_e, _ = nominal.points(ndata, q_est)
        fix_e = pt_e[:2] + rot2(float(pt_e[2])) @ g_body
        com_t, ee_t, _ = truth.points(tdata, qc)
        fix_t = xt[:2] + rot2(float(xt[2])) @ g_body
        d_est = float(np.linalg.norm(ee_e - fix_e))
        d_true = float(np.linalg.norm(ee_t - fix_t))
        armed = cfg.capture.trigger_window is None or t >= t_f - cfg.capture.trigger_window - 1e-9
        trigger = captured_at is None and armed and d_est <= cfg.capture.gripper_threshold

        # 4. commands
        u, u_ff, q_ref, v_ref = tracker.command(t, q_est, v_est)
        f_body_cmd = rot2(float(pc[2])).T @ u[:2]
        thrusts, scale = allocate(lay_c, np.array([f_body_cmd[0], f_body_cmd[1], 0.0]))
        on_c = ds_c.step(thrusts)
        tau_m = wheel.command(float(u[2]), float(vc[wheel_i]))
        tau_j = np.clip(u[3:], -tau_lim, tau_lim)
        ft_body, nt = tctl.command(t, pt_e, vt_e)
        thr_t, scale_t = allocate(lay_t, np.array([ft_body[0], ft_body[1], nt]))
        on_t = ds_t.step(thr_t)
        w_c = Bc @ (on_c * f_true_c)
        w_t = Bt @ (on_t * f_true_t)

        # constraint bookkeeping on the truth (the keep-out margin is computed for all samples at the end)
        vcom_t = truth.com_velocity(tdata, qc, vc)[1]
        th = qc[3 : 3 + n]
        margin = float(np.min(np.minimum(th - nominal.joint_min, nominal.joint_max - th)))
        stats["joint_margin_min"] = min(stats["joint_margin_min"], margin)
        stats["alloc_scaled"] += int(scale < 1.0)
        stats["target_alloc_scaled"] += int(scale_t < 1.0)
        stats["joint_clipped"] += int(np.any(np.abs(u[3:]) > tau_lim))
        stats["wheel_saturated"] += int(abs(tau_m) >= cfg.chaser.wheel.torque_max - 1e-12)
        peak_f = float(np.max(thrusts / scale)) / ch_thr.force if scale > 0 else 0.0
        stats["force_peak_fraction"] = max(stats["force_peak_fraction"], peak_f)
        stats["joint_torque_peak_fraction"] = max(stats["joint_torque_peak_fraction"], float(np.max(np.abs(u[3:]) / tau_lim)))
        stats["wheel_torque_peak_fraction"] = max(stats["wheel_torque_peak_fraction"], abs(float(u[2])) / cfg.chaser.wheel.torque_max)
        stats["wheel_speed_peak"] = max(stats["wheel_speed_peak"], abs(float(vc[wheel_i])))
        stats["samples"] += 1

        f_app = rot2(float(qc[2])) @ w_c[:2]
        ft_app = rot2(float(xt[2])) @ w_t[:2]
        tel.add(run, plan.plan_id, np.concatenate([
            [t], qc[: 3 + n], vc[: 3 + n], com_t, vcom_t, ee_t, [vc[wheel_i]],
            pc, pvc, th_e, thd_e, [nav_c.gyro_bias], q_ref, v_ref, u_ff, u, f_app, [w_c[2], -tau_m], tau_j,
            [float(np.dot(on_c.astype(int), 1 << np.arange(8))), scale],
            xt, pt_e, vt_e, ft_app, [w_t[2], float(np.dot(on_t.astype(int), 1 << np.arange(8)))], fix_t, [d_true, d_est]]))

        if trigger:
            captured_at = t
            summary.update(captured=True, capture_time=t, ee_error_at_capture=d_true, ee_error_at_capture_est=d_est,
                           ee_velocity_error_at_capture=_ee_velocity_error(truth, tdata, qc, vc, xt, g_body),
                           **_momenta(truth, tdata, qc, vc, target, xt, cfg.chaser.wheel.inertia))
            if not continue_to_tf:
                if capture is not None:
                    post = _capture(cfg, maneuver, capture, t, truth, qc, vc, target, xt, tmodel, frame, summary)
                break
        if k == k_max:
            break
        # 5. truth over [t, t + dt]
        f_c_body, tq_c = w_c[:2], float(w_c[2]) + disp.chaser_torque
        f_t_body, tq_t = w_t[:2], float(w_t[2]) + disp.target_torque
        nq = truth.model.nq

        def rhs(s: Array, nq: int = nq, f_c: Array = f_c_body, tq_c: float = tq_c, tau_j: Array = tau_j, tau_m: float = tau_m,
                f_t: Array = f_t_body, tq_t: float = tq_t) -> Array:
            q, v, x = s[:nq], s[nq : 2 * nq], s[2 * nq :]
            tau = np.concatenate([rot2(float(q[2])) @ f_c, [tq_c], tau_j, [tau_m]])
            a = pin.aba(truth.model, tdata, q, v, tau)
            return np.concatenate([v, a, target.acceleration(x, rot2(float(x[2])) @ f_t, tq_t)])

        s = np.concatenate([qc, vc, xt])
        for _ in range(sub):
            s = rk4(rhs, s, dt / sub)
        qc, vc, xt = s[:nq].copy(), s[nq : 2 * nq].copy(), s[2 * nq :].copy()

    summary["ee_error_at_end"] = tel.last("ee_fixture_distance")
    summary["t_end"] = tel.last("t")
    summary["t_ps"] = t_ps
    if continue_to_tf and t_end is None:
        summary["ee_error_at_tf"] = tel.last("ee_fixture_distance")
    ko = _keepout_margins(tel, plans, tmodel, r_ko)
    tel.extra["keepout_margin"] = ko
    i_min = int(np.argmin(ko))
    stats["keepout_min"], stats["keepout_min_t"] = float(ko[i_min]), float(tel.rows[i_min][0])
    summary["margins"] = _margins(stats)
    if captured_at is not None:
        summary["status"] = "captured"
    else:
        summary["status"] = "missed" if t_end is None else "stopped"
    if post is not None and "post_capture_status" in summary:
        summary["status"] = summary["post_capture_status"]
    return post


def _margins(stats: dict[str, Any]) -> dict[str, Any]:
    n = max(stats["samples"], 1)
    return {
        "keepout_min": float(stats["keepout_min"]), "keepout_min_t": stats["keepout_min_t"],
        "joint_limit_min": float(stats["joint_margin_min"]),
        "thruster_saturated_fraction": stats["alloc_scaled"] / n, "target_thruster_saturated_fraction": stats["target_alloc_scaled"] / n,
        "joint_torque_clipped_fraction": stats["joint_clipped"] / n, "wheel_torque_saturated_fraction": stats["wheel_saturated"] / n,
        "thruster_command_peak_fraction": float(stats["force_peak_fraction"]),
        "joint_torque_command_peak_fraction": float(stats["joint_torque_peak_fraction"]),
        "wheel_torque_command_peak_fraction": float(stats["wheel_torque_peak_fraction"]),
        "wheel_speed_peak_rpm": float(stats["wheel_speed_peak"] * 60.0 / (2.0 * np.pi)),
    }


def _keepout_margins(tel: _Telemetry, plans: list[Plan], tmodel: TargetModel, r_ko: float) -> Array:
    """Per sample: the exact signed distance of the true chaser CoM to the true target's boxes minus the keep-out
    radius that the plan in force imposed at that time (R_KO before t_ps, the pre-set reach after), m."""
    names = tel.names
    data = np.asarray(tel.rows, float)
    col = {c: names.index(c) for c in ("t", "com_x", "com_y", "tgt_x", "tgt_y", "tgt_psi")}
    p = np.zeros((len(data), 3))
    p[:, 0] = data[:, col["com_x"]] - data[:, col["tgt_x"]]
    p[:, 1] = data[:, col["com_y"]] - data[:, col["tgt_y"]]
    psi = data[:, col["tgt_psi"]]
    R = np.zeros((len(data), 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = np.cos(psi), -np.sin(psi), np.sin(psi), np.cos(psi), 1.0
    d = union_signed_distance(tmodel, p, R)
    ids = np.array([pid for _, pid in tel.ids])
    radius = np.empty(len(data))
    for pl in plans:
        sel = ids == pl.plan_id
        if np.any(sel) and pl.reference is not None:
            radius[sel] = [pl.reference.keepout_radius(float(t), r_ko) for t in data[sel, col["t"]]]
    return d - radius


def _momenta(truth: PlanarChaser, data: pin.Data, q: Array, v: Array, target: PlanarBody, xt: Array,
             wheel_inertia: float) -> dict[str, float]:
    """Angular momenta about the table normal at the trigger, N m s, about the two vehicles' combined CoM:
    ``combined_angular_momentum_at_capture`` with the wheel's rotor counted as locked to the base (the guidance's
    h_comb of eq. 14, which treats the base torque as external: zero at t_f by design), the rotor's spin relative
    to the base I_w Omega (the total is their sum), and the target's own spin I_t w_t. After a momentum-conserving
    grasp and an internal deceleration, thrusters off and the rotor's relative speed held, the combined body keeps
    the first."""
    p_c, h_c, r_c = truth.momentum(data, q, v)
    m_t = target.mass
    p_t = m_t * xt[3:5]
    h_t = target.inertia * float(xt[5]) + m_t * float(xt[0] * xt[4] - xt[1] * xt[3])
    M = truth.mass + m_t
    r_g = (truth.mass * r_c + m_t * xt[:2]) / M
    P = p_c + p_t
    H_g = h_c + h_t - float(r_g[0] * P[1] - r_g[1] * P[0])
    rotor = wheel_inertia * float(v[3 + truth.n]) if truth.wheel else 0.0
    return {"combined_angular_momentum_at_capture": H_g - rotor, "wheel_relative_momentum_at_capture": rotor,
            "target_spin_angular_momentum": target.inertia * float(xt[5])}


def _ee_velocity_error(truth: PlanarChaser, data: pin.Data, q: Array, v: Array, xt: Array, g_body: Array) -> float:
    """|end-effector velocity - fixture velocity| on the table, m/s."""
    qq = truth.full_q(q)
    pin.forwardKinematics(truth.model, data, qq, truth.full_v(v))
    pin.updateFramePlacements(truth.model, data)
    ve = pin.getFrameVelocity(truth.model, data, truth.ee_frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED).linear[1:3]
    r_g = rot2(float(xt[2])) @ g_body
    vg = xt[3:5] + xt[5] * np.array([-r_g[1], r_g[0]])
    return float(np.linalg.norm(ve - vg))


def _replan(cfg: ExperimentConfig, maneuver: str, run: int, t: float, replan: ReplanFn, plan: Plan, plans: list[Plan],
            guid_rows: list[dict[str, Any]], q_est: Array, v_est: Array, pt_e: Array, vt_e: Array, nominal: PlanarChaser,
            tracker: Tracker) -> Plan | None:
    """Hook (a): solve from the estimated state at elapsed time t; returns the new plan in force, or None."""
    sc, _ = build_scenario(cfg, maneuver, q_est[:2], pt_e[:2], float(pt_e[2]), float(vt_e[2]))
    frame = GuidanceFrame(pt_e[:2].copy(), plan.frame.alpha)
    sc = sc.model_copy(update={"target": sc.target.model_copy(update={"attitude": tuple(frame.target_quat(float(pt_e[2])))})})
    state = chaser_state_3d(frame, q_est, v_est, nominal.n)
    tic = time.perf_counter()
    res = replan(ReplanRequest(t, sc, state, frame, plan))
    ct = time.perf_counter() - tic
    new = Plan(len(plans), t, frame, res, ct)
    plans.append(new)
    ok = res.summary["status"] == "feasible" and res.trajectory is not None
    msg = planar_problem(res.trajectory, frame) if ok else None  # type: ignore[arg-type]
    used = ok and msg is None
    guid_rows.append(_guidance_row(run, new.plan_id, t, "replan", res, ct, msg, used))
    if not used:
        return None
    new.reference = PlanReference(res, frame, nominal)
    tracker.follow(new.reference, t)
    return new


def _capture(cfg: ExperimentConfig, maneuver: str, capture: CaptureFn, t: float, truth: PlanarChaser, qc: Array, vc: Array,
             target: PlanarBody, xt: Array, tmodel: TargetModel, frame: GuidanceFrame, summary: dict[str, Any]) -> pd.DataFrame:
    """Hook (b): hand the true states at the trigger to the post-capture simulation; fill its fields."""
    n = truth.n
    frame_now = GuidanceFrame(xt[:2].copy(), frame.alpha)
    req = CaptureRequest(
        t=t, maneuver=maneuver, deceleration_s=cfg.capture.deceleration_s, chaser=truth, q=qc.copy(), v=vc.copy(),
        chaser_state=chaser_state_3d(frame_now, qc, vc, n), wheel_speed=float(vc[3 + n]), target=target, target_state=xt.copy(),
        target_attitude=frame_now.target_quat(float(xt[2])), target_angular_velocity=np.array([0.0, 0.0, float(xt[5])]),
        target_model=tmodel, frame=frame_now)
    out = capture(req)
    summary.update(grasp_force_peak=out.grasp_force_peak, combined_rate_deg_s=out.combined_rate_deg_s, post_capture_status=out.status)
    return out.telemetry


__all__ = ["CaptureFn", "CaptureOutcome", "CaptureRequest", "Dispersion", "Planner", "ReplanFn", "ReplanRequest", "RunResult",
           "chaser_state_3d", "run_once", "wrap"]
