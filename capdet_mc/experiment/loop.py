"""One testbed run in closed loop at the control rate (Sec. 6.2): navigation -> guidance -> tracking -> modulation ->
truth, then the capture.

Per sample t_k = k dt (dt = 1 / tracking.rate_hz, 50 Hz):

1. the sensors measure the truth at t_k and the filters update (:mod:`.navigation`);
2. guidance (hook (a)): at t = 0 and then every ``guidance.replan_period`` s while the guidance accepts it (before
   t_ps; a re-plan inside the pre-set period is refused by the guidance itself, status ``infeasible`` / failed_step
   ``preset``, and not counted), :func:`capdet_mc.maneuver.solve.solve_maneuver` solves from the *estimated* state
   at this elapsed time, warm-started from the plan in force (:func:`.testbed.replan_scenario`); a feasible, planar
   result becomes the plan in force from this sample on (no latency modelled: the compute time is measured and
   reported, and results must not depend on the machine's speed); anything else is recorded and the plan in force
   kept (the paper follows the latest available solution);
3. the capture rule (:class:`~capdet_mc.experiment.config.CaptureConfig`): the trigger is the estimated
   end-effector within ``capture.gripper_threshold`` of the estimated fixture; the contact engages at t_f
   (``planned_time``) or ``closing_time_s`` after the trigger (``closing_time``); then :mod:`.capture` simulates the
   grasp, the deceleration and the drift from the true states, and the run ends;
4. the tracker's command (feed-forward + LQR) goes to the actuators: the force (rotated into the base frame by the
   estimated yaw) to thruster allocation and Delta-Sigma pulses, the base torque to the wheel's speed loop, the joint
   torques clipped at the motors' limits; the target's controller drives its own thrusters;
5. the truth integrates [t_k, t_k + dt] under those held inputs (RK4, two sub-steps), with the table's tilt and
   residual torques acting on both vehicles.

The guidance plans in a frame G of :mod:`.testbed` (origin at the target's *estimated* CoM at the plan's time, the
rotation alpha fixed for the run); telemetry is in the table frame. Per-run draws (:class:`Dispersion`, sensor noise)
come from ``default_rng(SeedSequence(seed, spawn_key=(run,)))`` only.
"""

from __future__ import annotations

import dataclasses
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
from ..guidance.pipeline import Plan as GuidancePlan
from ..guidance.pipeline import build_chaser
from ..maneuver.solve import ManeuverResult, solve_maneuver
from ..model.chaser import ChaserState
from ..model.keepout import union_signed_distance
from ..model.target import TargetModel
from .capture import CaptureResult, deceleration_within_range, planar_momenta, simulate_capture
from .config import ExperimentConfig
from .navigation import VehicleNavigation
from .plan import GuidanceUpdate, PlanReference, planar_problem, planarity
from .planar import BodyScales, PlanarBody, PlanarChaser, rk4, rot2, wrap
from .target_control import TargetController
from .testbed import (
    R_START_G,
    GuidanceFrame,
    build_scenario,
    chaser_urdf,
    guidance_chaser,
    replan_scenario,
    start_frame,
    target_model,
)
from .thrusters import DeltaSigma, ThrusterLayout, allocate
from .tracking import Tracker
from .wheel import ReactionWheel

Array = NDArray[np.float64]
#: the guidance: (scenario, the plan in force or None) -> result
Planner = Callable[[Scenario, GuidancePlan | None], ManeuverResult]


def default_planner(sc: Scenario, warm: GuidancePlan | None) -> ManeuverResult:
    """The one guidance code path, warm-started from the plan in force, with fallbacks when that fails: a Step 2
    failure is solved again with Step 1 still warm and Step 2 from its cold initial guess, and any remaining Step 1 or
    Step 2 failure from both cold guesses. ``timing['warm_attempt']`` holds the failed attempts' time (the update's
    compute time counts everything); a failure's message names every attempt.

    Why: Step 2's warm start keeps the plan in force's nodes after the new start state, and its theta trust region
    (0.5 deg L1 over the joints per node, Table 1) around them cannot absorb a tracking error of a few tenths of a
    degree per joint at the next node, so iteration 1 is infeasible (measured on the 3-D scenario: 0.35-0.47 deg per
    joint at t = 10 s; the cold guess, or a 5 deg trust region, is feasible). Step 1 cold starts at its hull
    iteration, whose keep-out (the target's convex hull) a state on a plan riding the boxes' keep-out can be inside;
    warm, it starts at the box iteration."""
    res = solve_maneuver(sc, warm_start=warm)
    if warm is None or res.summary.status == "feasible" or res.summary.failed_step not in ("step1", "step2"):
        return res
    spent = float(res.summary.timing.get("total", 0.0))
    notes = [f"warm: {res.summary.failed_step}: {res.summary.message}"]
    if res.summary.failed_step == "step2" and warm.step2 is not None:
        res2 = solve_maneuver(sc, warm_start=dataclasses.replace(warm, step2=None))
        if res2.summary.status == "feasible":
            res2.summary.timing["warm_attempt"] = spent
            return res2
        spent += float(res2.summary.timing.get("total", 0.0))
        notes.append(f"Step 1 warm, Step 2 cold: {res2.summary.failed_step}: {res2.summary.message}")
    cold = solve_maneuver(sc)
    cold.summary.timing["warm_attempt"] = spent
    if cold.summary.status != "feasible":
        cold.summary.message = f"{cold.summary.message} (cold; earlier attempts: " + "; ".join(notes) + ")"
    return cold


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
    def draw(
        cls,
        cfg: ExperimentConfig,
        n_bodies: int,
        n_joints: int,
        rng: np.random.Generator,
        chaser_yaw_inertia: float,
        target_yaw_inertia: float,
    ) -> Dispersion:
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
            target_inertia=float(1.0 + u(d.target_inertia)),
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
    """summary: the run's experiment.json entry; telemetry: its control-rate rows (approach, then the capture's);
    replans: one row per guidance solution; updates: the solutions themselves; capture: the capture simulation."""

    summary: dict[str, Any]
    telemetry: pd.DataFrame
    replans: pd.DataFrame
    updates: list[GuidanceUpdate] = field(default_factory=list)
    capture: CaptureResult | None = None


def _guidance_row(
    run: int,
    plan_id: int,
    t: float,
    kind: str,
    result: ManeuverResult,
    compute_time: tuple[float, float],
    planar_msg: str | None,
    used: bool,
) -> dict[str, Any]:
    """One row of replans.parquet; compute_time = (CPU seconds of this process, wall seconds) of the guidance call: the
    CPU time is the one core's time the update took (BLAS single-threaded), the wall time also counts a shared
    machine's other load."""
    sm = result.summary
    s1, s2 = sm.steps.step1, sm.steps.step2
    return {
        "run": run,
        "plan_id": plan_id,
        "t": t,
        "kind": kind,
        "status": sm.status,
        "failed_step": sm.failed_step,
        "message": (sm.message or "")[:300],
        "planar": (planar_msg is None) if sm.status == "feasible" else None,
        "planarity": planar_msg or "",
        "used": used,
        "iterations_step1": int(s1.iterations),
        "iterations_step2": int(s2.iterations),
        "compute_time": compute_time[0],
        "compute_wall_time": compute_time[1],
        "time_step1": float(sm.timing.get("step1", np.nan)),
        "time_step2": float(sm.timing.get("step2", np.nan)),
        "time_terminal": float(sm.timing.get("terminal", np.nan)),
        "cost_step1": s1.cost if s1.cost is not None else np.nan,
        "cost_step2": s2.cost if s2.cost is not None else np.nan,
        "t_ps": sm.t_ps if sm.t_ps is not None else np.nan,
        "widenings_step2": int(s2.trust_region_widenings),
        "cold_fallback": "warm_attempt" in sm.timing,
    }


def telemetry_columns(n: int) -> list[str]:
    """Telemetry column names of an approach sample after ``run, plan_id, phase`` (table frame, SI, radians):
    truth (chaser base pose and rates, joints, CoM, end-effector, wheel speed), estimates, the plan in force
    (``plan_t``: when it was computed; ``ref_*`` its state, ``ff_*`` its controls), the commands (``cmd_*``), what the
    actuators applied after allocation, modulation and saturation (``app_*``, ``thrusters_on`` as a bit mask), the
    target's truth and estimate and its actuators, the fixture, the contact force (zero before the grasp) and the
    end-effector to fixture distance (truth and estimate)."""
    j = [str(i + 1) for i in range(n)]
    pose = ["x", "y", "psi"]
    rate = ["vx", "vy", "psi_dot"]
    ctrl = ["fx", "fy", "n"] + [f"tau_{i}" for i in j]
    return (
        ["t"]
        + pose
        + [f"theta_{i}" for i in j]
        + rate
        + [f"dtheta_{i}" for i in j]
        + ["com_x", "com_y", "vcom_x", "vcom_y", "ee_x", "ee_y", "wheel_speed"]
        + [f"est_{c}" for c in pose + rate]
        + [f"est_theta_{i}" for i in j]
        + [f"est_dtheta_{i}" for i in j]
        + ["est_gyro_bias"]
        + ["plan_t"]
        + [f"ref_{c}" for c in pose]
        + [f"ref_theta_{i}" for i in j]
        + [f"ref_{c}" for c in rate]
        + [f"ref_dtheta_{i}" for i in j]
        + [f"ff_{c}" for c in ctrl]
        + [f"cmd_{c}" for c in ctrl]
        + ["app_fx", "app_fy", "app_thruster_torque", "app_n", "app_wheel_torque"]
        + [f"app_tau_{i}" for i in j]
        + ["thrusters_on", "alloc_scale"]
        + [f"tgt_{c}" for c in pose + rate]
        + [f"tgt_est_{c}" for c in pose + rate]
        + ["tgt_app_fx", "tgt_app_fy", "tgt_app_n", "tgt_thrusters_on", "fix_x", "fix_y"]
        + ["contact_fx", "contact_fy", "contact_n", "ee_fixture_distance", "ee_fixture_distance_est"]
    )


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


def fit_target_yaw(times: list[float], yaws: list[float], t: float, window: float) -> tuple[float, float] | None:
    """(yaw at t, rate) of the least-squares line through the (unwrapped) yaw estimates of the last ``window`` s;
    None with fewer than two samples."""
    ts = np.asarray(times)
    sel = ts >= t - window - 1e-9
    if sel.sum() < 2:
        return None
    tt, yy = ts[sel] - t, np.unwrap(np.asarray(yaws)[sel])
    rate, at_t = np.polyfit(tt, yy, 1)
    return float(at_t), float(rate)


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


def run_once(
    cfg: ExperimentConfig,
    maneuver: str,
    run: int,
    seed: int,
    *,
    planner: Planner = default_planner,
    t_end: float | None = None,
    continue_to_tf: bool = False,
) -> RunResult:
    """One closed-loop testbed run; never raises for an ordinary outcome (``summary['status']``: ``captured``,
    ``missed``, ``guidance_<status>`` when the plan at t = 0 failed, ``error`` with the exception text).

    t_end: stop the run early (a shortened run, status ``stopped``); continue_to_tf: a diagnostic that records the
    trigger but keeps tracking the plan to t_f without a grasp (its end-effector error at t_f).
    """
    summary: dict[str, Any] = {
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
    guid_rows: list[dict[str, Any]] = []
    tel = _Telemetry()
    updates: list[GuidanceUpdate] = []
    cap: list[CaptureResult] = []
    try:
        _run(cfg, maneuver, run, seed, planner, t_end, continue_to_tf, summary, guid_rows, tel, updates, cap)
    except ConfigError:
        raise
    except Exception as e:  # a bug in one run is a visible 'error' run, the experiment goes on
        summary["status"] = "error"
        summary["message"] = f"{type(e).__name__}: {e} | " + traceback.format_exc(limit=4).replace("\n", " ")[-800:]
    times = [r["compute_time"] for r in guid_rows if not (r["status"] == "infeasible" and r["failed_step"] == "preset")]
    summary["replans"] = len(times)
    summary["replans_used"] = int(sum(bool(r["used"]) for r in guid_rows))
    summary["replan_time_median"] = float(np.median(times)) if times else None
    summary["replan_time_max"] = float(np.max(times)) if times else None
    telemetry = tel.frame()
    if cap:
        telemetry = pd.concat([telemetry, cap[0].telemetry], ignore_index=True)
    return RunResult(summary, telemetry, pd.DataFrame(guid_rows), updates, cap[0] if cap else None)


def _run(
    cfg: ExperimentConfig,
    maneuver: str,
    run: int,
    seed: int,
    planner: Planner,
    t_end: float | None,
    continue_to_tf: bool,
    summary: dict[str, Any],
    guid_rows: list[dict[str, Any]],
    tel: _Telemetry,
    updates: list[GuidanceUpdate],
    cap: list[CaptureResult],
) -> None:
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
    gch = guidance_chaser(cfg)

    # ---------------- initial truth: the chaser pre-positioned where the guidance assumes it (plus errors), at rest;
    # the target at its station, spinning at its rate, its yaw the nominal one plus the dispersion
    base_nom = np.asarray(cfg.chaser.base_position, float)
    frame_nom, _ = start_frame(gch, theta0, base_nom, np.asarray(tgt_cfg.position, float))
    psi_c0 = float(frame_nom.base_yaw(Rotation.from_matrix(R_START_G).as_quat()))
    th_start = np.clip(theta0 + disp.chaser_joints, nominal.joint_min, nominal.joint_max)  # not past a joint's stop
    qc = np.concatenate([base_nom + disp.chaser_position, [psi_c0 + disp.chaser_yaw], th_start, [0.0]])
    vc = np.zeros(truth.nv)
    xt = np.array([*tgt_cfg.position, tgt_cfg.initial_attitude_rad + disp.target_yaw, 0.0, 0.0, tgt_cfg.rate_rad])
    summary["target_initial_rate_deg_s"] = float(np.rad2deg(xt[5]))

    nav_c = VehicleNavigation(cfg.navigation, dt, rng_nav_c, qc[:3], vc[:3], qc[3 : 3 + n], vc[3 : 3 + n])
    nav_t = VehicleNavigation(cfg.navigation, dt, rng_nav_t, xt[:3], xt[3:6])

    # ---------------- the run's scenario and frame (alpha from the estimated start), the plan at t = 0 (from the
    # estimate after the first sample's measurement)
    nav_c.step(qc[0], qc[1], qc[2], vc[2], qc[3 : 3 + n])
    nav_t.step(xt[0], xt[1], xt[2], xt[5])
    pose_c, _ = nav_c.pose()
    pose_t, vel_t = nav_t.pose()
    sc0, frame0 = build_scenario(cfg, maneuver, pose_c[:2], pose_t[:2], float(pose_t[2]), float(vel_t[2]))
    yaw_t: list[float] = []
    yaw_y: list[float] = []
    g = cfg.guidance
    tracker = Tracker(nominal, cfg.tracking)

    def solve_at(t: float, q_est: Array, v_est: Array, pt_e: Array, vt_e: Array, previous: GuidanceUpdate | None) -> GuidanceUpdate:
        frame = GuidanceFrame(pt_e[:2].copy(), frame0.alpha)
        q_est = np.concatenate([q_est[:3], np.clip(q_est[3:], nominal.joint_min, nominal.joint_max)])  # estimates within the limits
        fit = fit_target_yaw(yaw_t, yaw_y, t, g.target_fit_s) if t > 0 else None
        psi_now, rate = fit if fit is not None else (float(pt_e[2]), float(vt_e[2]))
        q_start = frame.target_quat(psi_now - rate * t)
        sc = replan_scenario(sc0, gch, t, chaser_state_3d(frame, q_est, v_est, n), q_start, rate)
        tic, cpu = time.perf_counter(), time.process_time()
        res = planner(sc, previous.result.plan if previous is not None else None)
        ct = (time.process_time() - cpu, time.perf_counter() - tic)
        upd = GuidanceUpdate(len(updates), t, frame, res, ct[0])
        updates.append(upd)
        ok = res.summary.status == "feasible" and res.trajectory is not None
        msg = planar_problem(res.trajectory, frame) if ok else None
        used = ok and msg is None
        guid_rows.append(_guidance_row(run, upd.plan_id, t, "initial" if previous is None else "replan", res, ct, msg, used))
        if used:
            upd.reference = PlanReference(res, frame, nominal)
            tracker.follow(upd.reference, t)
        return upd

    nav_c_q = np.concatenate([pose_c, nav_c.joints()[0]])
    nav_c_v = np.concatenate([nav_c.pose()[1], nav_c.joints()[1]])
    plan = solve_at(0.0, nav_c_q, nav_c_v, pose_t, vel_t, None)
    sm0 = plan.result.summary
    summary["guidance"] = {
        "status": sm0.status,
        "failed_step": sm0.failed_step,
        "message": sm0.message,
        "t_ps": sm0.t_ps,
        "capture": sm0.capture.model_dump() if sm0.capture is not None else None,
    }
    if plan.reference is None:
        if sm0.status != "feasible":
            summary["status"] = f"guidance_{sm0.status}"
            summary["message"] = sm0.message
        else:
            summary["status"] = "guidance_not_planar"
            summary["message"] = guid_rows[-1]["planarity"]
        return
    assert plan.result.trajectory is not None
    summary["guidance"]["planarity"] = planarity(plan.result.trajectory, plan.frame)
    r_ko = build_chaser(sc0)[0].max_reach()  # the truth is checked against R_KO itself (the guidance had a margin)
    t_f = float(sm0.t_f)
    t_ps = float(plan.reference.t_ps)
    cc = cfg.capture
    t_stop = t_f + (cc.closing_time_s if cc.engage == "closing_time" else 0.0)
    if t_end is not None:
        t_stop = min(t_stop, float(t_end))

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

    stats = {
        "joint_margin_min": np.inf,
        "alloc_scaled": 0,
        "joint_clipped": 0,
        "wheel_saturated": 0,
        "force_peak_fraction": 0.0,
        "joint_torque_peak_fraction": 0.0,
        "wheel_torque_peak_fraction": 0.0,
        "target_alloc_scaled": 0,
        "samples": 0,
        "wheel_speed_peak": 0.0,
        "thrust_applied_peak": 0.0,
    }
    next_replan = g.replan_period
    t_trigger: float | None = None
    t_engage: float | None = None
    k_max = int(round(t_stop / dt))
    sub = 2
    for k in range(k_max + 1):
        t = k * dt
        # 1. navigation (the sample at t = 0 was measured before the first plan)
        if k > 0:
            nav_c.step(qc[0], qc[1], qc[2], vc[2], qc[3 : 3 + n])
            nav_t.step(xt[0], xt[1], xt[2], xt[5])
        pc, pvc = nav_c.pose()
        th_e, thd_e = nav_c.joints()
        q_est = np.concatenate([pc, th_e])
        v_est = np.concatenate([pvc, thd_e])
        pt_e, vt_e = nav_t.pose()
        yaw_t.append(t)
        yaw_y.append(float(pt_e[2]))

        # 2. guidance (hook (a)): every period while the guidance accepts a re-plan (before t_ps)
        if g.replan and t >= next_replan - 1e-9 and t < t_ps - 1e-9:
            next_replan += g.replan_period
            new = solve_at(t, q_est, v_est, pt_e, vt_e, plan)
            if new.reference is not None:
                plan = new

        # 3. capture rule (on the estimates; the truth recorded)
        _, ee_e, _ = nominal.points(ndata, q_est)
        fix_e = pt_e[:2] + rot2(float(pt_e[2])) @ g_body
        _, ee_t, _ = truth.points(tdata, qc)
        fix_t = xt[:2] + rot2(float(xt[2])) @ g_body
        d_est = float(np.linalg.norm(ee_e - fix_e))
        d_true = float(np.linalg.norm(ee_t - fix_t))
        if t_trigger is None and t <= t_f + 1e-9 and d_est <= cc.gripper_threshold:
            t_trigger = t
            summary.update(trigger_time=t, ee_error_at_trigger=d_true, ee_error_at_trigger_est=d_est)
            t_engage = t_f if cc.engage == "planned_time" else t + cc.closing_time_s
        engage = t_engage is not None and t >= t_engage - 1e-9 and not continue_to_tf

        # 4. commands
        if not engage:
            u, u_ff, q_ref, v_ref = tracker.command(t, q_est, v_est)
        else:  # the grasp: thrusters and tracking off from this sample on
            u = u_ff = np.zeros(3 + n)
            q_ref = v_ref = np.full(3 + n, np.nan)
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

        vcom_t = truth.com_velocity(tdata, qc, vc)[1]
        com_t = truth.com_velocity(tdata, qc, vc)[0]
        if not engage:  # constraint bookkeeping on the truth (the keep-out margin for all samples at the end)
            th = qc[3 : 3 + n]
            jm = float(np.min(np.minimum(th - nominal.joint_min, nominal.joint_max - th)))
            stats["joint_margin_min"] = min(stats["joint_margin_min"], jm)
            stats["alloc_scaled"] += int(scale < 1.0)
            stats["target_alloc_scaled"] += int(scale_t < 1.0)
            stats["joint_clipped"] += int(np.any(np.abs(u[3:]) > tau_lim))
            stats["wheel_saturated"] += int(abs(tau_m) >= cfg.chaser.wheel.torque_max - 1e-12)
            peak_f = float(np.max(thrusts / scale)) / ch_thr.force if scale > 0 else 0.0
            stats["force_peak_fraction"] = max(stats["force_peak_fraction"], peak_f)
            stats["joint_torque_peak_fraction"] = max(stats["joint_torque_peak_fraction"], float(np.max(np.abs(u[3:]) / tau_lim)))
            stats["wheel_torque_peak_fraction"] = max(stats["wheel_torque_peak_fraction"], abs(float(u[2])) / cfg.chaser.wheel.torque_max)
            stats["wheel_speed_peak"] = max(stats["wheel_speed_peak"], abs(float(vc[wheel_i])))
            stats["thrust_applied_peak"] = max(stats["thrust_applied_peak"], float(np.max(on_c * f_true_c)))
            stats["samples"] += 1
            f_app = rot2(float(qc[2])) @ w_c[:2]
            ft_app = rot2(float(xt[2])) @ w_t[:2]
            tel.add(
                run,
                plan.plan_id,
                np.concatenate(
                    [
                        [t],
                        qc[: 3 + n],
                        vc[: 3 + n],
                        com_t,
                        vcom_t,
                        ee_t,
                        [vc[wheel_i]],
                        pc,
                        pvc,
                        th_e,
                        thd_e,
                        [nav_c.gyro_bias],
                        [plan.t_computed],
                        q_ref,
                        v_ref,
                        u_ff,
                        u,
                        f_app,
                        [w_c[2], -tau_m, tau_m],
                        tau_j,
                        [float(np.dot(on_c.astype(int), 1 << np.arange(8))), scale],
                        xt,
                        pt_e,
                        vt_e,
                        ft_app,
                        [w_t[2], float(np.dot(on_t.astype(int), 1 << np.arange(8)))],
                        fix_t,
                        [0.0, 0.0, 0.0, d_true, d_est],
                    ]
                ),
            )

        if engage:
            summary.update(
                captured=True,
                capture_time=t,
                ee_error_at_capture=d_true,
                ee_error_at_capture_est=d_est,
                **_momenta(truth, tdata, qc, vc, target, xt, cfg.chaser.wheel.inertia),
            )
            t_dec = cc.deceleration_s
            if cc.within_joint_range:
                t_dec = deceleration_within_range(
                    t_dec, qc[3 : 3 + n], vc[3 : 3 + n], truth.joint_min, truth.joint_max, float(np.deg2rad(cc.joint_range_margin_deg))
                )
            res = simulate_capture(
                truth,
                target,
                g_body,
                cc.post_capture(t_dec),
                qc,
                vc,
                xt,
                t,
                dt,
                cfg.chaser.wheel.inertia,
                cfg.chaser.wheel.torque_max,
                disp.chaser_torque,
                disp.target_torque,
                run,
                plan.plan_id,
            )
            cap.append(res)
            rate0 = abs(float(summary["target_initial_rate_deg_s"]))
            summary.update(
                grasp_force_peak=res.grasp_force_peak,
                grasp_torque_peak=res.grasp_torque_peak,
                combined_rate_deg_s=res.combined_rate_deg_s,
                combined_rate_rel=res.combined_rate_deg_s / rate0 if rate0 > 0 else None,
                post_capture=res.summary(),
            )
            break
        if k == k_max:
            break
        # 5. truth over [t, t + dt]
        f_c_body, tq_c = w_c[:2], float(w_c[2]) + disp.chaser_torque
        f_t_body, tq_t = w_t[:2], float(w_t[2]) + disp.target_torque
        nq = truth.model.nq

        def rhs(
            s: Array,
            nq: int = nq,
            f_c: Array = f_c_body,
            tq_c: float = tq_c,
            tau_j: Array = tau_j,
            tau_m: float = tau_m,
            f_t: Array = f_t_body,
            tq_t: float = tq_t,
        ) -> Array:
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
    summary["t_f"] = t_f
    if continue_to_tf:
        summary["ee_error_at_tf"] = tel.last("ee_fixture_distance")
        summary.update(_momenta(truth, tdata, qc, vc, target, xt, cfg.chaser.wheel.inertia, "_at_tf"))
    ko = _keepout_margins(tel, updates, tmodel, r_ko)
    tel.extra["keepout_margin"] = ko
    tt = np.array([r[0] for r in tel.rows])
    stats.update(keepout_split(tt, ko, t_ps, float(plan.result.plan.step1.t[-2])))  # type: ignore[union-attr,index]
    summary["margins"] = _margins(stats, cfg)
    if cap:
        summary["status"] = "captured"
    elif t_end is not None and t_end < t_f:
        summary["status"] = "stopped"
    else:
        summary["status"] = "missed"
        summary["message"] = (
            f"the end-effector did not come within {cc.gripper_threshold:g} m of the fixture by t_f "
            f"(closest {min(r[tel.names.index('ee_fixture_distance')] for r in tel.rows):.3g} m, truth)"
        )


def keepout_split(t: Array, margin: Array, t_ps: float, t_last_knot: float) -> dict[str, Any]:
    """The keep-out margins of the samples (times t, margins in m) split as the guidance imposes the keep-out:
    ``keepout_min`` (and its time) before t_ps against R_KO; ``keepout_preset_min`` from t_ps to Step 1's last knot
    before t_f against the pre-set reach R_KO^PS(t) (eq. 51); ``keepout_capture_min`` over the capture interval
    [last knot, t_f], where the sphere R_KO^PS(t_f) touches the fixture's face by design (the end-effector meets the
    fixture), so the margin there is the grasp's own geometry (~0), not a keep-out. None where there is no sample."""
    out: dict[str, Any] = {}
    for name, sel in (
        ("keepout_min", t < t_ps - 1e-9),
        ("keepout_preset_min", (t >= t_ps - 1e-9) & (t < t_last_knot - 1e-9)),
        ("keepout_capture_min", t >= t_last_knot - 1e-9),
    ):
        if np.any(sel):
            i = int(np.flatnonzero(sel)[np.argmin(margin[sel])])
            out[name], out[f"{name}_t"] = float(margin[i]), float(t[i])
        else:
            out[name], out[f"{name}_t"] = None, None
    return out


def _margins(stats: dict[str, Any], cfg: ExperimentConfig) -> dict[str, Any]:
    n = max(stats["samples"], 1)
    return {
        **{
            k: stats[k]
            for k in (
                "keepout_min",
                "keepout_min_t",
                "keepout_preset_min",
                "keepout_preset_min_t",
                "keepout_capture_min",
                "keepout_capture_min_t",
            )
        },
        "joint_limit_min": float(stats["joint_margin_min"]),
        "thruster_saturated_fraction": stats["alloc_scaled"] / n,
        "target_thruster_saturated_fraction": stats["target_alloc_scaled"] / n,
        "joint_torque_clipped_fraction": stats["joint_clipped"] / n,
        "wheel_torque_saturated_fraction": stats["wheel_saturated"] / n,
        "thruster_command_peak_fraction": float(stats["force_peak_fraction"]),
        "thrust_applied_peak": float(stats["thrust_applied_peak"]),
        "joint_torque_command_peak_fraction": float(stats["joint_torque_peak_fraction"]),
        "wheel_torque_command_peak_fraction": float(stats["wheel_torque_peak_fraction"]),
        "wheel_speed_peak_rpm": float(stats["wheel_speed_peak"] * 60.0 / (2.0 * np.pi)),
        "wheel_speed_limit_rpm": float(cfg.chaser.wheel.speed_max_rpm),
    }


def _keepout_margins(tel: _Telemetry, updates: list[GuidanceUpdate], tmodel: TargetModel, r_ko: float) -> Array:
    """Per approach sample: the exact signed distance of the true chaser CoM to the true target's boxes minus the
    keep-out radius that the plan in force imposed at that time (R_KO before t_ps, the pre-set reach after), m."""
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
    radius = np.full(len(data), r_ko)
    for up in updates:
        sel = ids == up.plan_id
        if np.any(sel) and up.reference is not None:
            radius[sel] = [up.reference.keepout_radius(float(t), r_ko) for t in data[sel, col["t"]]]
    return d - radius


def _momenta(
    truth: PlanarChaser,
    data: pin.Data,
    q: Array,
    v: Array,
    target: PlanarBody,
    xt: Array,
    wheel_inertia: float,
    suffix: str = "_at_capture",
) -> dict[str, float]:
    """Angular momenta about the table normal and the two vehicles' combined CoM, N m s: ``combined_angular_momentum``
    with the wheel's rotor counted as locked to the base (the guidance's h_comb of eq. 14, which treats the base torque
    as external: zero at t_f by design), the rotor's spin relative to the base I_w Omega (the total is their sum), and
    the target's own spin I_t w_t; ``combined_rate_rigid_deg_s``: the combined body's rate if it were rigid now with
    the rotor at its speed. A momentum-conserving grasp and an internal deceleration, thrusters off and the rotor's
    relative speed held, keep the first."""
    m = planar_momenta(truth, data, q, v, target, xt, wheel_inertia)
    return {
        f"combined_angular_momentum{suffix}": float(m["H"]) - float(m["rotor"]),
        f"wheel_relative_momentum{suffix}": float(m["rotor"]),
        f"target_spin_angular_momentum{suffix}": target.inertia * float(xt[5]),
        f"combined_rate_rigid_deg_s{suffix}": float(np.rad2deg(m["rate_rigid"])),
    }


__all__ = [
    "Dispersion",
    "Planner",
    "RunResult",
    "chaser_state_3d",
    "default_planner",
    "fit_target_yaw",
    "keepout_split",
    "run_once",
    "wrap",
]
