"""The capture itself (Sec. 3.3, eq. 10-19, 43), which the paper assumes feasible and does not simulate: the
gripper closes at t_f, the manipulator decelerates to rest, the combined body drifts.

**Model.** Two free bodies: the chaser, Pinocchio's free-flyer multibody (:mod:`capdet_mc.model.chaser`), and the
target, a free rigid body (:mod:`capdet_mc.model.target`; its CoM at rest at the origin before capture, eq. 15).
The grasp is a *stiff, damped 6-DoF spring-damper* between the end-effector frame E and the grapple fixture G,
unstretched at their relative pose of the closing instant (the gripper locks where it closes):

    F = k (a - g) + c (a_dot - g_dot),        T = k_r vee(skew(R_e R_off R_r^T)) + c_r (w_e - w_r),

with ``a`` the point of E that coincided with the fixture point ``g`` at closure and ``R_off = R_e^T R_r`` there.
F acts on the target at ``g`` and -F on the chaser *at the same point* (and T, -T), so the contact wrench is
internal and the total linear and angular momenta (eq. 10-12) are conserved exactly by the continuous model; the
integration shows it (``momentum_error``). A contact model rather than an impulsive constraint, because the grasp
loads are wanted: an impulse has no peak force. The loads have two parts:

* the *closing transient*, which absorbs the contact velocity mismatch ``dv`` the guidance leaves (the ``paper``
  formulation: 26-265 mm/s linear on the paper chaser; ``exact_linear``: none linear, up to tens of deg/s angular).
  The contact engages at once, so when its damper dominates (the defaults) the peak is ``c dv`` (and ``c_r dw``)
  at the closing instant itself; lightly damped, it is of order ``dv sqrt(k m)`` (m a mode's effective mass) a
  fraction of a period later: linear in the damping, growing like the square root of the stiffness. The arm's
  joints, which hold their prescribed motion, take their share: on the paper chaser it is the closing transient,
  not the deceleration, that sets the peak joint torques. It is the price of the mismatch;
* the *deceleration load*, the wrench that transfers the momenta (Sec. 3.3) while the joints stop: quasi-static,
  set by the profile and ``deceleration_s``, independent of the contact's stiffness once its modes are fast
  against ``1 / deceleration_s``.

The modes of the contact at closure (the chaser with locked joints and the target, linearised) are reported
(``contact_modes``), so the stiffness/damping a gripper has can be judged against them.

**Deceleration.** The joint accelerations are prescribed (an ideal joint servo): ``u_m`` goes from its value at
closure to zero over ``deceleration_s`` with a constant deceleration (Sec. 3.3) or a half-cosine (``smooth``), then
the joints are held (locked). The joint torques that realise it come from the coupled dynamics (the base rows of
eq. 1 give the base acceleration under the contact wrench, the joint rows the torques, as
:func:`capdet_mc.model.dynamics.prescribed_rhs` does for the pre-set period). The base is free (f0 = 0, n0 = 0).

**Start.** The chaser's state at t_f: the closed-loop tracking simulation's final state when it ran (``start =
"tracking"``, the realistic one), else the plan's last row (``"plan"``); the target's state at capture from the
plan's torque-free motion.

Integration: scipy's RK45 with dense output, over the deceleration and the drift separately (the profile's
acceleration steps at the end of the deceleration), rtol ``post_capture.rtol`` (1e-7) and atol 0.1 rtol (SI). With
the default contact (modes 0.75-5 Hz) the system is not stiff: the steps are set by accuracy over the closing
transient and by the explicit method's stability limit (~3 / 33 rad/s) in the drift, 1,000-3,000 right-hand sides
per run. On six representative grasps these settings keep the momenta to 6e-9 relative and the reported loads
within 3e-5 (2e-4 for capture_only's tiny loads) of a DOP853 run at rtol 1e-11, with 35 % fewer evaluations than
DOP853 at rtol 1e-8. A stiffer contact costs about as the square root of the stiffness (its fastest mode).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray
from scipy.integrate import solve_ivp

from ..config import PostCaptureConfig, Scenario
from ..guidance.pipeline import Plan
from ..model import conventions as cv
from ..model.chaser import ChaserModel, ChaserState
from ..model.dynamics import state_vector
from ..model.target import TargetModel
from .grasp import ContactModes, CoupledSystem, contact_modes, model_description

Array = NDArray[np.float64]
METHOD = "RK45"  # see the module docstring
ATOL = 0.1  # absolute tolerance = rtol * ATOL (SI units: 1e-8 m, m/s, rad/s at the default rtol)
_TINY = float(np.finfo(float).tiny)


@dataclass(frozen=True)
class PostCaptureHistory:
    """Time histories of the post-capture simulation, for drawing (``capdet-mc show``). All inertial, SI.

    * t [K]: maneuver time (t_f at closure); phase [K]: 0 deceleration, 1 drift.
    * force, torque [K x 3]: the contact wrench on the target at the fixture point (the chaser gets minus it);
      deflection [K x 3] (m, E's anchor point minus the fixture point); rotation [K x 3] (rad, sin(angle) axis of
      the contact's rotation error).
    * tau_m, theta, u_m [K x n]: joint torques, angles, rates.
    * r0, v0, w0 [K x 3], q0 [K x 4]: base-link origin, its velocity, base rate, attitude xyzw (with u_m the
      paper's u = [v0; w0; u_m]); r_c, v_c [K x 3]: chaser CoM.
    * r_r, v_r, w_r [K x 3], q_r [K x 4]: target CoM, its velocity, rate, attitude.
    * p_total, h_total [K x 3]: total linear momentum, total angular momentum about the combined CoM (eq. 10-12);
      w_comb [K x 3]: the rigid combined body's rate (h_total over the locked inertia).
    """

    t: Array
    phase: NDArray[np.int8]
    force: Array
    torque: Array
    deflection: Array
    rotation: Array
    tau_m: Array
    theta: Array
    u_m: Array
    r0: Array
    q0: Array
    v0: Array
    w0: Array
    r_c: Array
    v_c: Array
    r_r: Array
    q_r: Array
    v_r: Array
    w_r: Array
    p_total: Array
    h_total: Array
    w_comb: Array

    def to_frame(self) -> pd.DataFrame:
        """One row per sample: ``t, phase, f_*, n_*`` (contact wrench on the target), ``d_*, rot_*``, ``tau_i, theta_i,
        dtheta_i`` (i from 1), ``r0_*, q0_*, v0_*, w0_*, rc_*, vc_*, rr_*, qr_*, vr_*, wr_*, p_*, h_*, wcomb_*``."""
        cols: dict[str, NDArray[Any]] = {"t": self.t, "phase": self.phase}
        for name, arr in (("f", self.force), ("n", self.torque), ("d", self.deflection), ("rot", self.rotation)):
            for i, ax in enumerate("xyz"):
                cols[f"{name}_{ax}"] = arr[:, i]
        for name, arr in (("tau", self.tau_m), ("theta", self.theta), ("dtheta", self.u_m)):
            for j in range(arr.shape[1]):
                cols[f"{name}_{j + 1}"] = arr[:, j]
        for name, arr in (
            ("r0", self.r0),
            ("q0", self.q0),
            ("v0", self.v0),
            ("w0", self.w0),
            ("rc", self.r_c),
            ("vc", self.v_c),
            ("rr", self.r_r),
            ("qr", self.q_r),
            ("vr", self.v_r),
            ("wr", self.w_r),
            ("p", self.p_total),
            ("h", self.h_total),
            ("wcomb", self.w_comb),
        ):
            for i, ax in enumerate("xyzw"[: arr.shape[1]]):
                cols[f"{name}_{ax}"] = arr[:, i]
        return pd.DataFrame(cols)


@dataclass(frozen=True)
class PostCaptureResult:
    """Outcome of the post-capture simulation. SI, inertial; times in s after closure.

    * model: how the grasp was modelled (:func:`model_description`); start: "tracking" | "plan" (which chaser
      state at t_f was used); deceleration_s, drift_s, profile.
    * contact_linear_mismatch (m/s), contact_angular_mismatch (rad/s): end-effector against fixture at closure,
      in that start state.
    * grasp_force_peak (N), grasp_torque_peak (N m): the largest contact wrench on the target (about the fixture
      point) over deceleration and drift, and when (``*_peak_time``).
    * joint_torque_peak [n] (N m): the largest |tau_i| during the deceleration, closing transient included;
      joint_torque_peak_time: when the largest ratio occurs; joint_torque_limit_ratio: largest |tau_i| / limit_i
      (> 1: the limits are exceeded by that factor).
    * grasp_force_decel, grasp_torque_decel, joint_torque_decel [n], joint_torque_decel_ratio: the same over the
      second half of the deceleration, once the closing transient has decayed (see transient_decay_s): the
      momentum-transfer loads of Sec. 3.3 themselves.
    * holding_torque_peak [n] (N m): during the drift, joints held. joint_angle_margin (rad): smallest distance of
      a limited joint to its range over the run, negative = outside; None when every joint is continuous.
    * combined_angular_velocity [3] (rad/s): the rigid combined body's, total angular momentum about the combined
      CoM over the locked inertia, at the end of the deceleration; combined_rate_deg_s: its norm.
    * target_angular_velocity, base_angular_velocity [3] (rad/s): the simulated bodies' at the end of the
      deceleration; relative_rate (rad/s): the larger of their differences from the combined rate there (the
      contact's residual vibration), relative_rate_end: the same at the end of the drift.
    * combined_velocity [3] (m/s): eq. 43. momentum_error: largest relative change of the total linear and angular
      momenta over grasp and drift, against the sum of the magnitudes of the terms of eq. 10 and eq. 14 at closure.
    * contact_deflection_peak (m), contact_rotation_peak (rad); transient_decay_s: the slowest contact mode's decay
      time 1 / (zeta w_n); contact_modes; rhs_evaluations; sim_time (s, wall); history (:class:`PostCaptureHistory`).
    """

    model: str
    start: str
    deceleration_s: float
    drift_s: float
    profile: str
    contact_linear_mismatch: float
    contact_angular_mismatch: float
    grasp_force_peak: float
    grasp_force_peak_time: float
    grasp_torque_peak: float
    grasp_torque_peak_time: float
    grasp_force_decel: float
    grasp_torque_decel: float
    joint_torque_peak: Array
    joint_torque_peak_time: float
    joint_torque_limit_ratio: float
    joint_torque_decel: Array
    joint_torque_decel_ratio: float
    holding_torque_peak: Array
    joint_angle_margin: float | None
    combined_angular_velocity: Array
    combined_rate_deg_s: float
    target_angular_velocity: Array
    base_angular_velocity: Array
    relative_rate: float
    relative_rate_end: float
    combined_velocity: Array
    momentum_error: float
    contact_deflection_peak: float
    contact_rotation_peak: float
    transient_decay_s: float
    contact_modes: ContactModes
    rhs_evaluations: int
    sim_time: float
    history: PostCaptureHistory


def _sample_times(cfg: PostCaptureConfig, modes: ContactModes) -> tuple[Array, Array]:
    """Sample times after closure (s) of the deceleration [k0] and the drift [k1] (which starts after the
    deceleration's last sample): fine (``1 / sample_hz``, at most 1/20 of the fastest contact mode's period) over
    the two transients, after closure and after the stop at the end of the deceleration, for five decay times of
    the slowest-decaying mode each (all of it when the contact is undamped), and ``1 / coarse_sample_hz`` elsewhere
    (the quasi-static deceleration and the settled drift)."""
    dt = min(1.0 / cfg.sample_hz, 1.0 / (20.0 * max(modes.fastest_hz, 1e-9)))
    window = 5.0 * modes.decay_time

    def grid(a: float, b: float) -> Array:
        m = min(b, a + window)
        t = np.linspace(a, m, max(int(np.ceil((m - a) / dt)), 1) + 1)
        if b - m > 1e-12:
            t = np.concatenate([t, np.linspace(m, b, max(int(np.ceil((b - m) * cfg.coarse_sample_hz)), 1) + 1)[1:]])
        return t

    T, drift = cfg.deceleration_s, cfg.drift_s
    return grid(0.0, T), (grid(T, T + drift)[1:] if drift > 0 else np.zeros(0))


def simulate_post_capture(
    chaser: ChaserModel, target: TargetModel, cfg: PostCaptureConfig, s_c: ChaserState, q_r: Array, w_r: Array, t_f: float, start: str
) -> PostCaptureResult:
    """Simulate the grasp at t_f, the deceleration and the drift (module docstring).

    s_c: the chaser's state at closure (paper convention, u required); q_r (xyzw [4]), w_r (inertial [3]): the
    target's attitude and rate there, its CoM at rest at the origin (eq. 15); t_f: maneuver time of closure (the
    histories' time origin); start: "tracking" | "plan", recorded in the result."""
    tic = time.perf_counter()
    n = chaser.n
    R_r0 = cv.quat_to_matrix(q_r)
    y0 = np.concatenate(
        [state_vector(s_c), np.zeros(3), np.asarray(q_r, float) / np.linalg.norm(q_r), np.zeros(3), R_r0.T @ np.asarray(w_r, float)]
    )
    sys_ = CoupledSystem(chaser, target, cfg, y0)
    modes = contact_modes(chaser, target, cfg, s_c, q_r)
    T, drift = cfg.deceleration_s, cfg.drift_s
    grid = _sample_times(cfg, modes)
    nc = sys_.nc
    names = (
        "force",
        "torque",
        "deflection",
        "rotation",
        "tau_m",
        "theta",
        "u_m",
        "r0",
        "q0",
        "v0",
        "w0",
        "r_c",
        "v_c",
        "r_r",
        "q_r",
        "v_r",
        "w_r",
        "p_total",
        "h_total",
        "w_comb",
    )
    out: dict[str, list[Array]] = {name: [] for name in names}
    phases: list[int] = []
    times: list[float] = []
    y = y0.copy()
    for phase, a, b in [(0, 0.0, T)] + ([(1, T, T + drift)] if drift > 0 else []):
        sol = solve_ivp(sys_.rhs(phase), (a, b), y, method=METHOD, rtol=cfg.rtol, atol=cfg.rtol * ATOL, dense_output=True)
        if not sol.success:
            raise RuntimeError(f"post-capture simulation failed at t_f + {a:.3f} s: {sol.message}")
        ts = grid[phase]
        ys = sol.sol(ts).T
        if ts[-1] == b:
            ys[-1] = sol.y[:, -1]
        for t, yy in zip(ts, ys, strict=True):
            _, ex = sys_.terms(float(t), yy, phase, full=True)
            R0 = sys_.data.oMi[1].rotation
            for name in ("force", "torque", "deflection", "rotation", "tau_m", "w_r", "q_r", "p_total", "h_total", "w_comb", "r_c", "v_c"):
                out[name].append(ex[name])
            out["theta"].append(yy[7 : 7 + n])
            out["u_m"].append(yy[13 + n : nc])
            out["r0"].append(yy[:3])
            out["q0"].append(yy[3:7] / np.linalg.norm(yy[3:7]))
            out["v0"].append(R0 @ yy[7 + n : 10 + n])
            out["w0"].append(R0 @ yy[10 + n : 13 + n])
            out["r_r"].append(yy[nc : nc + 3])
            out["v_r"].append(yy[nc + 7 : nc + 10])
        phases.extend([phase] * len(ts))
        times.extend(ts.tolist())
        y = sol.y[:, -1].copy()
        y[3:7] /= np.linalg.norm(y[3:7])
        y[nc + 3 : nc + 7] /= np.linalg.norm(y[nc + 3 : nc + 7])
    K = len(times)
    i_end_dec = len(grid[0]) - 1
    H = {k: np.asarray(v) for k, v in out.items()}
    t_all = np.asarray(times)
    phase_all = np.asarray(phases, dtype=np.int8)
    hist = PostCaptureHistory(t=t_f + t_all, phase=phase_all, **H)

    # the start state: mismatch of the end-effector against the fixture, and the terms of eq. 10 and eq. 14
    m_c, m_r = chaser.mass, target.mass
    mu = m_c * m_r / (m_c + m_r)
    D = chaser.dynamics(sys_.data, s_c)
    assert s_c.u is not None
    tw, mom = D.J_e @ s_c.u, D.A @ s_c.u
    h_r = target.angular_momentum(q_r, w_r)
    v_g = np.cross(w_r, R_r0 @ target.grapple_point_body)
    p_scale = float(np.linalg.norm(mom[:3]))  # the target's linear momentum is zero at capture (eq. 15)
    h_scale = float(np.linalg.norm(mom[3:]) + np.linalg.norm(h_r) + mu * np.linalg.norm(np.cross(D.r_c, mom[:3] / m_c)))
    err_p = float(np.max(np.linalg.norm(H["p_total"] - H["p_total"][0], axis=1))) / max(p_scale, _TINY)
    err_h = float(np.max(np.linalg.norm(H["h_total"] - H["h_total"][0], axis=1))) / max(h_scale, _TINY)

    fn = np.linalg.norm(H["force"], axis=1)
    tn = np.linalg.norm(H["torque"], axis=1)
    dec = phase_all == 0
    late = dec & (t_all >= 0.5 * T)
    ratio = np.abs(H["tau_m"]) / chaser.joint_torque_max
    tau_peak = np.abs(H["tau_m"])[dec].max(axis=0)
    i_tau = int(np.argmax(np.where(dec, ratio.max(axis=1), -1.0)))
    hold = np.abs(H["tau_m"])[~dec].max(axis=0) if np.any(~dec) else np.zeros(n)
    limited = ~chaser.continuous
    margin = None
    if np.any(limited):
        th = H["theta"][:, limited]
        margin = float(np.min(np.minimum(th - chaser.joint_min[limited], chaser.joint_max[limited] - th)))

    def rel_rate(i: int) -> float:
        return float(max(np.linalg.norm(H["w_r"][i] - H["w_comb"][i]), np.linalg.norm(H["w0"][i] - H["w_comb"][i])))

    w_comb = H["w_comb"][i_end_dec]
    return PostCaptureResult(
        model=model_description(cfg),
        start=start,
        deceleration_s=T,
        drift_s=drift,
        profile=cfg.profile,
        contact_linear_mismatch=float(np.linalg.norm(tw[:3] - v_g)),
        contact_angular_mismatch=float(np.linalg.norm(tw[3:] - np.asarray(w_r, float))),
        grasp_force_peak=float(fn.max()),
        grasp_force_peak_time=float(t_all[int(np.argmax(fn))]),
        grasp_torque_peak=float(tn.max()),
        grasp_torque_peak_time=float(t_all[int(np.argmax(tn))]),
        grasp_force_decel=float(fn[late].max()),
        grasp_torque_decel=float(tn[late].max()),
        joint_torque_peak=tau_peak,
        joint_torque_peak_time=float(t_all[i_tau]),
        joint_torque_limit_ratio=float(ratio[dec].max()),
        joint_torque_decel=np.abs(H["tau_m"])[late].max(axis=0),
        joint_torque_decel_ratio=float(ratio[late].max()),
        holding_torque_peak=hold,
        joint_angle_margin=margin,
        combined_angular_velocity=w_comb,
        combined_rate_deg_s=float(np.rad2deg(np.linalg.norm(w_comb))),
        target_angular_velocity=H["w_r"][i_end_dec],
        base_angular_velocity=H["w0"][i_end_dec],
        relative_rate=rel_rate(i_end_dec),
        relative_rate_end=rel_rate(K - 1),
        combined_velocity=H["p_total"][-1] / (m_c + m_r),
        momentum_error=max(err_p, err_h),
        contact_deflection_peak=float(np.linalg.norm(H["deflection"], axis=1).max()),
        contact_rotation_peak=float(np.arcsin(min(1.0, np.linalg.norm(H["rotation"], axis=1).max()))),
        transient_decay_s=modes.decay_time,
        contact_modes=modes,
        rhs_evaluations=sys_.nfev,
        sim_time=time.perf_counter() - tic,
        history=hist,
    )


def post_capture_for_plan(
    sc: Scenario, chaser: ChaserModel, target: TargetModel, plan: Plan, tracking_final: ChaserState | None = None
) -> PostCaptureResult:
    """The post-capture simulation of a feasible plan, as ``sc.post_capture`` asks. It starts from the closed-loop
    tracking simulation's final state when given (``start = "tracking"``), else from the plan's last row
    (``"plan"``); the target's state at capture is the plan's ``motion.state(t_start + t_f)``."""
    assert plan.rows is not None and plan.motion is not None and plan.t_start is not None
    t_f = sc.maneuver.t_f
    q_r, w_r = plan.motion.state(plan.t_start + t_f)
    if tracking_final is not None:
        return simulate_post_capture(chaser, target, sc.post_capture, tracking_final, q_r, w_r, t_f, "tracking")
    return simulate_post_capture(chaser, target, sc.post_capture, plan.rows.states[-1], q_r, w_r, t_f, "plan")
