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
import pinocchio as pin
from numpy.typing import NDArray
from scipy.integrate import solve_ivp
from scipy.linalg.lapack import dposv

from ..config import PostCaptureConfig, Scenario
from ..guidance.pipeline import Plan
from ..model import conventions as cv
from ..model.chaser import ChaserModel, ChaserState, symmetric
from ..model.dynamics import state_vector
from ..model.target import TargetModel

Array = NDArray[np.float64]
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
METHOD = "RK45"  # see the module docstring
ATOL = 0.1  # absolute tolerance = rtol * ATOL (SI units: 1e-8 m, m/s, rad/s at the default rtol)
_TINY = float(np.finfo(float).tiny)


@dataclass(frozen=True)
class ContactModes:
    """Modes of the grasp contact at closure: the relative motion of E and G linearised with the chaser's joints
    locked. frequencies_hz [k] (undamped natural frequencies |lambda| / 2 pi of the oscillatory modes, ascending)
    and damping_ratios [k]; overdamped_rates [j] (1/s) of the non-oscillatory ones."""

    frequencies_hz: Array
    damping_ratios: Array
    overdamped_rates: Array

    @property
    def decay_time(self) -> float:
        """1 / (zeta w_n) of the slowest-decaying mode (s; inf when a mode is undamped)."""
        rates = np.concatenate([2 * np.pi * self.frequencies_hz * self.damping_ratios, self.overdamped_rates])
        return float(1.0 / rates.min()) if len(rates) and rates.min() > 0 else float("inf")

    @property
    def fastest_hz(self) -> float:
        allf = np.concatenate([self.frequencies_hz, self.overdamped_rates / (2 * np.pi)])
        return float(allf.max()) if len(allf) else 0.0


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


def model_description(cfg: PostCaptureConfig) -> str:
    """The ``model`` string of a result: how the grasp and the deceleration were modelled, with the numbers."""
    return (
        f"6-DoF spring-damper between the end-effector and grapple fixture frames, unstretched at closure "
        f"(k = {cfg.stiffness:g} N/m, c = {cfg.damping:g} N s/m, k_r = {cfg.rotational_stiffness:g} N m/rad, "
        f"c_r = {cfg.rotational_damping:g} N m s/rad); prescribed joint deceleration ({cfg.profile}), then joints "
        f"held; base free"
    )


class GraspContact:
    """The grasp's 6-DoF spring-damper (module docstring), frozen at closure: gains, the anchor ``s_e`` on E (E's
    frame, the point of E at the fixture point then) and ``R_off = R_e^T R_g`` (the fixture frame's attitude
    relative to E then). Shared by every simulation of a grasp (also the planar testbed's, capdet_mc.experiment)."""

    def __init__(self, cfg: PostCaptureConfig, s_e: Array, R_off: Array) -> None:
        self.k, self.c = cfg.stiffness, cfg.damping
        self.k_r, self.c_r = cfg.rotational_stiffness, cfg.rotational_damping
        self.s_e = np.asarray(s_e, float)
        self.R_off = np.asarray(R_off, float)

    @classmethod
    def at_closure(cls, cfg: PostCaptureConfig, R_e: Array, p_e: Array, g: Array, R_g: Array) -> GraspContact:
        """Unstretched at closure: E at (R_e, p_e), the fixture point g with the target's (or fixture's) attitude R_g."""
        return cls(cfg, R_e.T @ (np.asarray(g, float) - p_e), R_e.T @ R_g)

    def wrench(
        self, R_e: Array, p_e: Array, v_e: Array, w_e: Array, g: Array, R_g: Array, v_g: Array, w_g: Array
    ) -> tuple[Array, Array, Array, Array]:
        """(F, T, deflection, rotation) [3] each: the contact wrench on the target (F at the fixture point g, T), from
        E's pose (R_e, p_e) and twist (v_e of its origin, w_e) and the fixture point's position g, velocity v_g, the
        target's attitude R_g and rate w_g; all in one frame. The chaser gets minus it at g."""
        arm = R_e @ self.s_e
        defl = p_e + arm - g
        dv = v_e + cv.cross(w_e, arm) - v_g
        F = self.k * defl + self.c * dv
        E = R_e @ self.R_off @ R_g.T
        rot = 0.5 * np.array([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]])
        return F, self.k_r * rot + self.c_r * (w_e - w_g), defl, rot


class JointDeceleration:
    """The prescribed post-capture joint motion: ``u_m`` from ``u_f`` [n] at closure to rest over ``T`` s, then held.

    constant: acceleration ``-u_f / T`` (Sec. 3.3); smooth: ``u_m = u_f (1 + cos(pi tau / T)) / 2``. Both stop the
    joints at ``tau = T`` after the same travel ``u_f T / 2``."""

    def __init__(self, u_f: Array, T: float, profile: str) -> None:
        self.T = float(T)
        self._a_const = -np.asarray(u_f, float) / self.T
        self._zero = np.zeros(len(self._a_const))
        self._constant = profile == "constant"

    def accel(self, tau: float, phase: int) -> Array:
        """Joint accelerations [n] at time tau after closure (phase 1: drift, joints held)."""
        if phase == 1:
            return self._zero
        if self._constant:
            return self._a_const
        return self._a_const * (0.5 * np.pi) * np.sin(np.pi * min(max(tau, 0.0), self.T) / self.T)


class _Coupled:
    """The chaser + target system joined by the grasp contact: right-hand side and derived quantities.

    State ``y = [x_c; r_r, q_r (xyzw), v_r, w_r_body]``: ``x_c`` the chaser's integration state of
    :mod:`capdet_mc.model.dynamics` ([r0, q0, theta, v_pin]), then the target's CoM position and velocity
    (inertial), attitude and body-frame rate. Time ``tau`` is time since closure.
    """

    def __init__(self, chaser: ChaserModel, target: TargetModel, cfg: PostCaptureConfig, y0: Array) -> None:
        self.ch, self.tg, self.cfg = chaser, target, cfg
        self.n = chaser.n
        self.nc = 13 + 2 * self.n
        self.pm = chaser.pin_model
        self.data = chaser.new_data()
        self.fid = chaser.ee_frame
        self.I_b = target.inertia_body
        self.I_b_inv = np.linalg.inv(target.inertia_body)
        self.g_b = target.grapple_point_body
        self.T = cfg.deceleration_s
        # the anchor on E and the relative rotation, frozen at closure (the gripper locks where it closes)
        q, _ = self._configuration(y0)
        pin.framesForwardKinematics(self.pm, self.data, q)
        oMf = self.data.oMf[self.fid]
        r_r, R_r = y0[self.nc : self.nc + 3], cv.quat_to_matrix(y0[self.nc + 3 : self.nc + 7])
        self.contact = GraspContact.at_closure(cfg, oMf.rotation, oMf.translation, r_r + R_r @ self.g_b, R_r)
        self.u_f = y0[self.nc - self.n : self.nc].copy()  # joint rates at closure (last n entries of v_pin)
        self.decel = JointDeceleration(self.u_f, self.T, cfg.profile)
        self.nfev = 0

    def _configuration(self, y: Array) -> tuple[Array, Array]:
        n = self.n
        q = y[: 7 + n].copy()
        q[3:7] /= np.linalg.norm(q[3:7])
        return q, q[3:7]

    def accel(self, tau: float, phase: int) -> Array:
        """Prescribed joint accelerations [n] at time tau after closure (:class:`JointDeceleration`)."""
        return self.decel.accel(tau, phase)

    def terms(self, tau: float, y: Array, phase: int, full: bool = False) -> tuple[Array, dict[str, Array]]:
        """(dy/dt, extras). With ``full`` the extras hold the contact wrench, deflections, joint torques and the
        momenta (see :meth:`_momenta`). Written for speed: it is the integrator's right-hand side."""
        n, nc = self.n, self.nc
        pm, d = self.pm, self.data
        q = y[: 7 + n].copy()
        q[3:7] /= np.sqrt(q[3:7] @ q[3:7])
        v = y[7 + n : nc]
        pin.computeAllTerms(pm, d, q, v)  # M, nle, joint Jacobians, centroidal momentum and locked inertia
        oMf = pin.updateFramePlacement(pm, d, self.fid)
        J = pin.getFrameJacobian(pm, d, self.fid, _LWA)
        M = d.M
        R_e, p_e = oMf.rotation, oMf.translation
        tw = J @ v
        w_e = tw[3:]
        # target
        yt = y[nc:]
        q_r = yt[3:7] / np.sqrt(yt[3:7] @ yt[3:7])
        R_r = cv.quat_to_matrix(q_r)
        w_b = yt[10:13]
        w_r = R_r @ w_b
        rho = R_r @ self.g_b
        # contact wrench on the target at g; minus it on the chaser at the same point
        F, Tq, defl, rot = self.contact.wrench(R_e, p_e, tw[:3], w_e, yt[:3] + rho, R_r, yt[7:10] + cv.cross(w_r, rho), w_r)
        W = np.empty(6)
        W[:3] = -F
        W[3:] = -Tq - cv.cross(yt[:3] + rho - p_e, F)  # the chaser's wrench about E's origin (F acts at g)
        tau_ext = W @ J  # J^T W: generalised force (Pinocchio's coordinates)
        a_m = self.accel(tau, phase)
        M_bm = M[:6, 6:]
        _, a_b, info = dposv(M[:6, :6], tau_ext[:6] - d.nle[:6] - M_bm @ a_m, lower=0)
        if info != 0:
            raise np.linalg.LinAlgError("base inertia not positive definite")
        dy = np.empty_like(y)
        dy[:3] = d.oMi[1].rotation @ v[:3]
        dy[3:7] = 0.5 * cv.quat_mul(q[3:7], np.array([v[3], v[4], v[5], 0.0]))
        dy[7 : 7 + n] = v[6:]
        dy[7 + n : 13 + n] = a_b
        dy[13 + n : nc] = a_m
        dy[nc : nc + 3] = yt[7:10]
        dy[nc + 3 : nc + 7] = 0.5 * cv.quat_mul(q_r, np.array([w_b[0], w_b[1], w_b[2], 0.0]))
        dy[nc + 7 : nc + 10] = F / self.tg.mass
        dy[nc + 10 :] = self.I_b_inv @ ((Tq + cv.cross(rho, F)) @ R_r - cv.cross(w_b, self.I_b @ w_b))
        if not full:
            return dy, {}
        tau_m = a_b @ M_bm + symmetric(M[6:, 6:]) @ a_m + d.nle[6:] - tau_ext[6:]
        P, h, w_comb, r_c, v_c = self._momenta(yt, R_r, w_r)
        return dy, {
            "force": F,
            "torque": Tq,
            "deflection": defl,
            "rotation": rot,
            "tau_m": tau_m,
            "w_r": w_r,
            "q_r": q_r,
            "p_total": P,
            "h_total": h,
            "w_comb": w_comb,
            "r_c": r_c,
            "v_c": v_c,
        }

    def rhs(self, phase: int):  # noqa: ANN201 - a scipy callback
        def f(tau: float, y: Array) -> Array:
            self.nfev += 1
            return self.terms(tau, y, phase)[0]

        return f

    def _momenta(self, yt: Array, R_r: Array, w_r: Array) -> tuple[Array, Array, Array, Array, Array]:
        """(P total [3], h total about the combined CoM [3], rigid combined rate [3], chaser CoM [3] and its velocity
        [3]) from the chaser's centroidal momentum and locked inertia (Pinocchio's CCRBA, computed by the last
        :meth:`terms`) and the target's state ``yt``: eq. 10-12, eq. 9, and the parallel-axis theorem."""
        d = self.data
        m_c, m_r = self.ch.mass, self.tg.mass
        r_c = np.array(d.com[0])
        p_c, h_c = np.array(d.hg.linear), np.array(d.hg.angular)
        I_c = np.array(d.Ig.inertia)  # locked inertia about the chaser CoM, inertial axes
        r_r, v_r = yt[:3], yt[7:10]
        I_r = R_r @ self.I_b @ R_r.T
        r_g = (m_c * r_c + m_r * r_r) / (m_c + m_r)  # eq. 11
        dc, dr = r_c - r_g, r_r - r_g
        h = h_c + cv.cross(dc, p_c) + I_r @ w_r + m_r * cv.cross(dr, v_r)  # eq. 12
        I_tot = I_c + m_c * (dc @ dc * np.eye(3) - np.outer(dc, dc)) + I_r + m_r * (dr @ dr * np.eye(3) - np.outer(dr, dr))
        w = np.asarray(np.linalg.solve(I_tot, h), dtype=np.float64)
        return p_c + m_r * v_r, h, w, r_c, p_c / m_c


def contact_modes(
    chaser: ChaserModel, target: TargetModel, cfg: PostCaptureConfig, s: ChaserState, q_r: Array, r_r: Array | None = None
) -> ContactModes:
    """Modes of the grasp contact at closure (see :class:`ContactModes`).

    The chaser with locked joints reacts to a wrench at E as one rigid body (mobility ``J_b M_bb^-1 J_b^T`` at E,
    Pinocchio's coordinates, LOCAL_WORLD_ALIGNED); the target's mobility at the fixture follows from its mass and
    inertia; ``x'' = -(Phi_c + Phi_t) (K x + C x')`` for the relative displacement x = [deflection; rotation]."""
    data = chaser.new_data()
    pm = chaser.pin_model
    q = s.q_pin()
    pin.computeJointJacobians(pm, data, q)
    pin.updateFramePlacement(pm, data, chaser.ee_frame)
    J_b = pin.getFrameJacobian(pm, data, chaser.ee_frame, _LWA)[:, :6]
    M = symmetric(pin.crba(pm, data, q))
    phi_c = J_b @ np.linalg.solve(M[:6, :6], J_b.T)
    R = cv.quat_to_matrix(q_r)
    I_inv = np.linalg.inv(R @ target.inertia_body @ R.T)
    S = cv.skew(R @ target.grapple_point_body)
    phi_t = np.block([[np.eye(3) / target.mass - S @ I_inv @ S, -S @ I_inv], [I_inv @ S, I_inv]])
    phi = phi_c + phi_t
    K = np.diag([cfg.stiffness] * 3 + [cfg.rotational_stiffness] * 3)
    C = np.diag([cfg.damping] * 3 + [cfg.rotational_damping] * 3)
    A = np.block([[np.zeros((6, 6)), np.eye(6)], [-phi @ K, -phi @ C]])
    ev = np.linalg.eigvals(A)
    osc = ev[ev.imag > 1e-9 * np.abs(ev).max()]
    real = ev[np.abs(ev.imag) <= 1e-9 * np.abs(ev).max()]
    order = np.argsort(np.abs(osc))
    wn = np.abs(osc[order])
    return ContactModes(wn / (2 * np.pi), -osc[order].real / wn, np.sort(-real.real))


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
    sys_ = _Coupled(chaser, target, cfg, y0)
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
