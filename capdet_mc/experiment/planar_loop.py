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
rotation alpha fixed for the run); telemetry is in the table frame. Per-run draws (:class:`.dispersion.Dispersion`, sensor noise)
come from ``default_rng(SeedSequence(seed, spawn_key=(run,)))`` only.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from ..guidance.pipeline import build_chaser
from .capture import CaptureResult, deceleration_within_range, momenta, simulate_capture
from .config import ExperimentConfig
from .dispersion import Dispersion
from .margins import keepout_margins, keepout_split, planar_margins
from .navigation import VehicleNavigation
from .plan import GuidanceUpdate, PlanReference, planar_problem, planarity
from .planar import PlanarBody, PlanarChaser, rot2, step_truth
from .replanning import Planner, chaser_state_3d, fit_target_yaw, guidance_row
from .target_control import TargetController
from .telemetry import Telemetry, telemetry_columns
from .testbed import (
    R_START_G,
    GuidanceFrame,
    build_scenario,
    chaser_urdf,
    check_against_urdf,
    guidance_chaser,
    replan_scenario,
    start_frame,
    target_model,
)
from .thrusters import DeltaSigma, ThrusterLayout, allocate
from .tracking import Tracker
from .wheel import ReactionWheel

Array = NDArray[np.float64]


def run_loop(
    cfg: ExperimentConfig,
    maneuver: str,
    run: int,
    seed: int,
    planner: Planner,
    t_end: float | None,
    continue_to_tf: bool,
    summary: dict[str, Any],
    guid_rows: list[dict[str, Any]],
    tel: Telemetry,
    updates: list[GuidanceUpdate],
    cap: list[CaptureResult],
) -> None:
    """The run of :func:`capdet_mc.experiment.planar_run.run_once` (module docstring): fills summary, guid_rows (one
    :func:`.replanning.guidance_row` per guidance solution), tel, updates and cap (the capture, if any) in place."""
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
        guid_rows.append(guidance_row(run, upd.plan_id, t, "initial" if previous is None else "replan", res, ct, msg, used))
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

        com_t, vcom_t = truth.com_velocity(tdata, qc, vc)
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
                **momenta(truth, tdata, qc, vc, target, xt, cfg.chaser.wheel.inertia),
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
        qc, vc, xt = step_truth(truth, tdata, target, qc, vc, xt, f_c_body, tq_c, tau_j, tau_m, f_t_body, tq_t, dt, sub)

    summary["ee_error_at_end"] = tel.last("ee_fixture_distance")
    summary["t_end"] = tel.last("t")
    summary["t_ps"] = t_ps
    summary["t_f"] = t_f
    if continue_to_tf:
        summary["ee_error_at_tf"] = tel.last("ee_fixture_distance")
        summary.update(momenta(truth, tdata, qc, vc, target, xt, cfg.chaser.wheel.inertia, "_at_tf"))
    ko = keepout_margins(tel, updates, tmodel, r_ko)
    tel.extra["keepout_margin"] = ko
    tt = np.array([r[0] for r in tel.rows])
    stats.update(keepout_split(tt, ko, t_ps, float(plan.result.plan.step1.t[-2])))  # type: ignore[union-attr,index]
    summary["margins"] = planar_margins(stats, cfg)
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


__all__ = ["run_loop"]
