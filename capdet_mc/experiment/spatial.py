"""The experiment's closed loop on a 3-D capdet-mc scenario (``testbed: spatial``; default the paper's, Table 1).

The same loop as the planar testbed (:mod:`.loop`), on the 3-D models of :mod:`capdet_mc.model` with the verification
simulation's machinery (:func:`capdet_mc.model.dynamics.forward_rhs`, Pinocchio's ABA on the free-flyer chaser; the
target a free rigid body, Euler's equations), at ``tracking.rate_hz`` (50 Hz):

* **Truth**: the scenario's chaser with every body's mass and inertia dispersed (``dispersions.mass``,
  ``dispersions.inertia``), the target with its principal moments dispersed per axis (``dispersions.target_inertia``) and
  its attitude at the start rotated by up to ``dispersions.target_attitude_deg`` about a random axis from the
  scenario's draw (``maneuver.seed`` = the experiment's seed, ``maneuver.sample`` = the run); the chaser starts at
  the scenario's initial state plus position, attitude (``chaser_yaw_deg`` about a random axis) and joint errors.
  The target's CoM is at rest at the origin (an RSO; eq. 15), nothing acts on it until the grasp.
* **Navigation** (noise of ``navigation``): a pose sensor on each vehicle (position, attitude: white Gaussian) and a
  gyro on the chaser (white noise, random-walk bias); the chaser's base-link position by a linear Kalman filter per
  axis with the applied thrust over the nominal mass as a known input, its attitude and gyro bias by a
  multiplicative extended Kalman filter (:class:`AttitudeGyroFilter`), its joints by the encoder filters of
  :mod:`.navigation`; the target's attitude and rate by an extended Kalman filter on its torque-free motion with the
  guidance's model inertia, whose principal moments it estimates as well (:class:`TumblingBodyFilter`, prior
  ``spatial.target_inertia_sigma``, process noise ``spatial.target_rate_walk_deg_s2``).
* **Guidance** every ``guidance.replan_period`` from the estimate (``maneuver.elapsed``, ``chaser.initial_*``, the
  target's state propagated back to the maneuver's start, and its inertia, as the filter estimates them), warm-started,
  as on the table.
* **Tracking**: Step 1's force plus a CoM PD (``spatial.position_bandwidth``, zeta = 1) by six body-fixed on/off
  thrusters (one per body axis and sense, ``spatial.actuator_margin x force_max`` each, +- ``dispersions.thruster_force``)
  under Delta-Sigma modulation; attitude and joints by the verification's computed-torque law (the exact CoM-frame
  dynamics, ``spatial.attitude_bandwidth``) on the estimate, the base torque by an ideal torque actuator saturated
  at ``actuator_margin x base_torque_max`` (the paper's model: the base torque is external to the chaser, as eq. 14
  counts it; equivalent to reaction wheels that keep their speed after capture), joint torques clipped at the limits.
* **Capture**: the same rule (:class:`~capdet_mc.experiment.config.CaptureConfig`: trigger on the estimated
  end-effector-to-fixture distance, engagement at t_f or after a closing time), then
  :func:`capdet_mc.verification.postcapture.simulate_post_capture` on the true models from the true states (the
  scenario's contact gains, ``capture.deceleration_s`` and ``capture.drift_s``).
"""

from __future__ import annotations

import dataclasses
import time
import traceback
from typing import Any

import numpy as np
import pandas as pd
import pinocchio as pin
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from ..config import ConfigError, Scenario, load_scenario, with_overrides
from ..guidance.pipeline import build_chaser, com_at, initial_chaser_state
from ..maneuver.solve import ManeuverResult
from ..model import conventions as cv
from ..model.chaser import ChaserModel, ChaserState
from ..model.comframe import reduced_terms
from ..model.dynamics import chaser_state, forward_rhs, state_vector
from ..model.keepout import union_signed_distance
from ..model.target import TargetModel, TargetMotion, initial_state
from ..verification.postcapture import simulate_post_capture
from ..verification.simulate import Controls, Reference
from .capture import deceleration_within_range
from .config import ExperimentConfig
from .loop import Planner, RunResult, _guidance_row, default_planner, keepout_split
from .navigation import ARCSEC, KalmanFilter, _wiener, encoder_model, start_filter
from .planar import rk4
from .thrusters import DeltaSigma

Array = NDArray[np.float64]
#: s of navigation before the maneuver starts (the filters converge on the vehicles at their start states)
PRE_S = 20.0


# --------------------------------------------------------------------------- scenario and models
def spatial_scenario(cfg: ExperimentConfig, maneuver: str, seed: int, run: int) -> Scenario:
    """Run ``run``'s scenario: ``spatial.scenario`` with its overrides, the maneuver kind, the target's draw
    ``(seed, run)``, verification and the solve's own post-capture simulation off (the loop does both)."""
    sp = cfg.spatial
    src = sp.scenario or "<paper scenario>"
    sc = load_scenario(sp.scenario)
    over: dict[str, Any] = dict(sp.overrides)
    if sp.rate_deg_s is not None:
        over["target.rate_deg_s"] = sp.rate_deg_s
    if sp.t_f is not None:
        over["maneuver.t_f"] = sp.t_f
    if sp.nodes is not None:
        over["guidance.step1.nodes"] = over["guidance.step2.nodes"] = sp.nodes
    over.update(
        {
            "maneuver.kind": maneuver,
            "maneuver.strategy": "nowait",
            "maneuver.seed": int(seed),
            "maneuver.sample": int(run),
            "verify.forward_simulation": False,
            "post_capture.enabled": False,
            "post_capture.deceleration_s": cfg.capture.deceleration_s,
            "post_capture.drift_s": cfg.capture.drift_s,
            "post_capture.profile": cfg.capture.profile,
        }
    )
    sc = with_overrides(sc, over, f"{src}: field 'spatial'")
    sc = with_overrides(sc, {"chaser.keep_out_radius": build_chaser(sc)[1] + cfg.guidance.keepout_margin}, f"{src}: field 'spatial'")
    if len(cfg.navigation.encoder_resolution_arcsec) != build_chaser(sc)[0].n:
        raise ConfigError(f"field 'navigation.encoder_resolution_arcsec': expected {build_chaser(sc)[0].n} values (one per joint)")
    return sc


def dispersed_chaser(model: ChaserModel, mass: Array, inertia: Array) -> ChaserModel:
    """A copy of ``model`` with body i's mass and rotational inertia (about its CoM) scaled by mass[i], inertia[i]."""
    pm = pin.Model(model.pin_model)
    for i in range(1, pm.njoints):
        I = pm.inertias[i]
        pm.inertias[i] = pin.Inertia(I.mass * float(mass[i - 1]), I.lever.copy(), I.inertia * float(inertia[i - 1]))
    masses = np.array([pm.inertias[i].mass for i in range(1, pm.njoints)])
    return dataclasses.replace(model, pin_model=pm, mass=float(masses.sum()), base_mass=float(masses[0]), link_masses=masses)


def _rotation_within(rng: np.random.Generator, angle_max: float) -> Rotation:
    """A rotation by a uniform angle in [0, angle_max] about a uniform random axis."""
    a = rng.normal(size=3)
    return Rotation.from_rotvec(a / np.linalg.norm(a) * rng.uniform(0.0, angle_max))


def _rotvec(q: Array) -> Array:
    return Rotation.from_quat(q).as_rotvec()


def _qmul_rotvec(phi: Array, q: Array) -> Array:
    """exp(phi) (x) q: an inertial rotation vector phi applied to q (xyzw)."""
    out = cv.quat_mul(cv.quat_exp(0.5 * np.asarray(phi, float)), q)
    return out / np.linalg.norm(out)


# --------------------------------------------------------------------------- navigation
class AttitudeGyroFilter:
    """Multiplicative EKF of a body's attitude and its gyro's bias. Error state ``[dphi (inertial), db (body)]``;
    prediction with the gyro's rate minus the bias, update with a measured attitude (``log(q_m (x) q^*)``)."""

    def __init__(self, q: Array, bias: Array, P: Array, gyro_sigma: float, bias_walk: float, att_sigma: float, dt: float) -> None:
        self.q, self.b, self.P = np.asarray(q, float).copy(), np.asarray(bias, float).copy(), np.asarray(P, float).copy()
        self.dt = dt
        self.Qg = (gyro_sigma * dt) ** 2 * np.eye(3)  # a white rate error of sigma per sample, over one sample
        self.Qb = (bias_walk**2 * dt) * np.eye(3)
        self.R = att_sigma**2 * np.eye(3)
        self.w_body = np.zeros(3)

    def predict(self, gyro: Array) -> None:
        self.w_body = np.asarray(gyro, float) - self.b
        R = cv.quat_to_matrix(self.q)
        self.q = cv.quat_mul(self.q, cv.quat_exp(0.5 * self.w_body * self.dt))
        self.q /= np.linalg.norm(self.q)
        F = np.eye(6)
        F[:3, 3:] = -R * self.dt
        Q = np.zeros((6, 6))
        Q[:3, :3] = R @ self.Qg @ R.T
        Q[3:, 3:] = self.Qb
        self.P = F @ self.P @ F.T + Q

    def update(self, q_meas: Array) -> None:
        y = _rotvec(cv.quat_mul(q_meas, cv.quat_conj(self.q)))
        H = np.zeros((3, 6))
        H[:, :3] = np.eye(3)
        S = H @ self.P @ H.T + self.R
        K = np.linalg.solve(S, H @ self.P).T
        dx = K @ y
        self.q = _qmul_rotvec(dx[:3], self.q)
        self.b = self.b + dx[3:]
        A = np.eye(6) - K @ H
        self.P = A @ self.P @ A.T + K @ self.R @ K.T

    @property
    def rate(self) -> Array:
        """Inertial angular velocity estimate [3]."""
        return cv.quat_to_matrix(self.q) @ self.w_body


class TumblingBodyFilter:
    """EKF of a torque-free body's attitude and inertial rate from attitude measurements, with a model inertia, and
    optionally of the body's principal moments.

    Error state ``[dphi, dw]`` (inertial) or, with ``inertia_sigma`` > 0, ``[dphi, dw, dp]``: ``p`` [3] the log-scales
    of the principal moments of the model inertia (its eigenvalues ``ev`` along its eigenvectors ``V``; the body's
    inertia ``V diag(ev exp(p)) V^T``), a constant with prior sigma ``inertia_sigma`` (relative). Euler's equations
    see only the moments' ratios: the common scale is unobservable and stays at its prior (the estimate moves only
    along the ratios). The nominal state propagates by Euler's equations (RK4 over dt), the error by their
    finite-difference Jacobian; a random walk of the rate takes up what model error remains."""

    def __init__(
        self, inertia_body: Array, q: Array, w: Array, P: Array, att_sigma: float, rate_walk: float, dt: float, inertia_sigma: float = 0.0
    ) -> None:
        self.I0 = np.asarray(inertia_body, float)
        self.ev, self.V = np.linalg.eigh(self.I0)
        self.n_p = 3 if inertia_sigma > 0 else 0
        self.p = np.zeros(3)
        self._set_inertia()
        self.q, self.w = np.asarray(q, float).copy(), np.asarray(w, float).copy()
        nx = 6 + self.n_p
        self.P = np.zeros((nx, nx))
        self.P[:6, :6] = np.asarray(P, float)
        if self.n_p:
            self.P[6:, 6:] = inertia_sigma**2 * np.eye(3)
        self.dt = dt
        self.R = att_sigma**2 * np.eye(3)
        self.Qw = rate_walk**2 * dt * np.eye(3)

    def _set_inertia(self) -> None:
        self.I = self.V @ np.diag(self.ev * np.exp(self.p)) @ self.V.T
        self.I_inv = self.V @ np.diag(1.0 / (self.ev * np.exp(self.p))) @ self.V.T

    @property
    def inertia(self) -> Array:
        """The estimated inertia, body frame [3 x 3] (the model's while the moments are not estimated)."""
        return self.I.copy()

    def _f(self, x: Array, I_inv: Array | None = None, I: Array | None = None) -> Array:
        I_inv = self.I_inv if I_inv is None else I_inv
        I = self.I if I is None else I
        q, w = x[:4] / np.linalg.norm(x[:4]), x[4:]
        R = cv.quat_to_matrix(q)
        wb = R.T @ w
        wb_dot = I_inv @ (-np.cross(wb, I @ wb))
        return np.concatenate([0.5 * cv.quat_mul(np.array([*w, 0.0]), q), R @ wb_dot])  # q_dot = 1/2 [w; 0] (x) q, inertial w

    def _wdot(self, q: Array, w: Array, p: Array | None = None) -> Array:
        if p is None:
            return self._f(np.concatenate([q, w]))[4:]
        d = self.ev * np.exp(p)
        return self._f(np.concatenate([q, w]), self.V @ np.diag(1.0 / d) @ self.V.T, self.V @ np.diag(d) @ self.V.T)[4:]

    def predict(self) -> None:
        nx = 6 + self.n_p
        J = np.zeros((3, 3))
        h = 1e-6
        for i in range(3):
            e = np.zeros(3)
            e[i] = h
            J[:, i] = (self._wdot(self.q, self.w + e) - self._wdot(self.q, self.w - e)) / (2 * h)
        F = np.eye(nx)
        F[:3, 3:6] = np.eye(3) * self.dt
        F[3:6, 3:6] += J * self.dt
        if self.n_p:
            hp = 1e-5
            for i in range(3):
                e = np.zeros(3)
                e[i] = hp
                F[3:6, 6 + i] = (self._wdot(self.q, self.w, self.p + e) - self._wdot(self.q, self.w, self.p - e)) / (2 * hp) * self.dt
        x = rk4(self._f, np.concatenate([self.q, self.w]), self.dt)
        self.q, self.w = x[:4] / np.linalg.norm(x[:4]), x[4:]
        Q = np.zeros((nx, nx))
        Q[3:6, 3:6] = self.Qw
        Q[:3, :3] = self.Qw * self.dt**2 / 3.0
        self.P = F @ self.P @ F.T + Q

    def update(self, q_meas: Array) -> None:
        nx = 6 + self.n_p
        y = _rotvec(cv.quat_mul(q_meas, cv.quat_conj(self.q)))
        H = np.zeros((3, nx))
        H[:, :3] = np.eye(3)
        S = H @ self.P @ H.T + self.R
        K = np.linalg.solve(S, H @ self.P).T
        dx = K @ y
        self.q = _qmul_rotvec(dx[:3], self.q)
        self.w = self.w + dx[3:6]
        if self.n_p:
            self.p = self.p + dx[6:]
            self._set_inertia()
        A = np.eye(nx) - K @ H
        self.P = A @ self.P @ A.T + K @ self.R @ K.T


class PositionFilter:
    """Kalman filter of a point's position and velocity per axis (white-acceleration model of PSD s^2 on top of a
    known acceleration input), from position measurements of variance r^2."""

    def __init__(self, p: Array, v: Array, P: Array, s: float, r: float, dt: float) -> None:
        F1, Q1 = _wiener(dt, s)
        self.F, self.Q = np.kron(F1, np.eye(3)), np.kron(Q1, np.eye(3))  # state [p (3); v (3)]
        self.G = np.concatenate([0.5 * dt * dt * np.eye(3), dt * np.eye(3)])
        self.H = np.hstack([np.eye(3), np.zeros((3, 3))])
        self.R = r * r * np.eye(3)
        self.x = np.concatenate([p, v]).astype(float)
        self.P = np.asarray(P, float).copy()

    def step(self, z: Array, a_known: Array) -> None:
        self.x = self.F @ self.x + self.G @ a_known
        self.P = self.F @ self.P @ self.F.T + self.Q
        S = self.H @ self.P @ self.H.T + self.R
        K = np.linalg.solve(S, self.H @ self.P).T
        self.x = self.x + K @ (z - self.H @ self.x)
        A = np.eye(6) - K @ self.H
        self.P = A @ self.P @ A.T + K @ self.R @ K.T


# --------------------------------------------------------------------------- the run
def run_spatial(
    cfg: ExperimentConfig, maneuver: str, run: int, seed: int, *, planner: Planner = default_planner, t_end: float | None = None
) -> RunResult:
    """One closed-loop run on the 3-D scenario (module docstring); never raises for an ordinary outcome."""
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
    rows: list[dict[str, Any]] = []
    tel: list[dict[str, float]] = []
    post: list[pd.DataFrame] = []
    try:
        _run(cfg, maneuver, run, seed, planner, t_end, summary, rows, tel, post)
    except ConfigError:
        raise
    except Exception as e:  # a bug in one run is a visible 'error' run, the experiment goes on
        summary["status"] = "error"
        summary["message"] = f"{type(e).__name__}: {e} | " + traceback.format_exc(limit=4).replace("\n", " ")[-800:]
    times = [r["compute_time"] for r in rows if not (r["status"] == "infeasible" and r["failed_step"] == "preset")]
    summary["replans"] = len(times)
    summary["replans_used"] = int(sum(bool(r["used"]) for r in rows))
    summary["replan_time_median"] = float(np.median(times)) if times else None
    summary["replan_time_max"] = float(np.max(times)) if times else None
    df = pd.DataFrame(tel)
    if post:
        df = pd.concat([df, *post], ignore_index=True)
    return RunResult(summary, df, pd.DataFrame(rows))


def _run(
    cfg: ExperimentConfig,
    maneuver: str,
    run: int,
    seed: int,
    planner: Planner,
    t_end: float | None,
    summary: dict[str, Any],
    rows: list[dict[str, Any]],
    tel: list[dict[str, float]],
    post: list[pd.DataFrame],
) -> None:
    sp, nav, d = cfg.spatial, cfg.navigation, cfg.dispersions
    dt = 1.0 / cfg.tracking.rate_hz
    sc0 = spatial_scenario(cfg, maneuver, seed, run)
    model, _ = build_chaser(sc0)
    r_ko = model.max_reach()  # the truth is checked against R_KO itself (the guidance had guidance.keepout_margin more)
    n = model.n
    tmodel = TargetModel.from_config(sc0.target)
    ss = np.random.SeedSequence(int(seed), spawn_key=(int(run), 3))  # 3: the spatial testbed's stream
    rng_d, rng_c, rng_t = (np.random.default_rng(s) for s in ss.spawn(3))

    # ---------------- truth: dispersed models and start
    nb = model.pin_model.njoints - 1
    m_sc = 1.0 + rng_d.uniform(-d.mass, d.mass, nb)
    i_sc = 1.0 + rng_d.uniform(-d.inertia, d.inertia, nb)
    truth = dispersed_chaser(model, m_sc, i_sc)
    ev, V = np.linalg.eigh(tmodel.inertia_body)
    ev_true = ev * (1.0 + rng_d.uniform(-d.target_inertia, d.target_inertia, 3))
    if ev_true.max() > ev_true.sum() - ev_true.max():
        raise ConfigError("field 'dispersions.target_inertia': the dispersed target inertia is not a rigid body's (triangle inequality)")
    m_t = tmodel.mass * float(1.0 + rng_d.uniform(-d.mass, d.mass))
    t_true = dataclasses.replace(tmodel, inertia_body=V @ np.diag(ev_true) @ V.T, mass=m_t)
    thr_scale = 1.0 + rng_d.uniform(-d.thruster_force, d.thruster_force, 6)
    q_draw, w_draw = initial_state(sc0.target, seed, run)
    q_r = (_rotation_within(rng_d, np.deg2rad(d.target_attitude_deg)) * Rotation.from_quat(q_draw)).as_quat()
    w_r = np.asarray(w_draw, float)
    data = model.new_data()
    tdata = truth.new_data()
    s_nom = initial_chaser_state(sc0, model, data)
    q0_true = (_rotation_within(rng_d, np.deg2rad(d.chaser_yaw_deg)) * Rotation.from_quat(s_nom.q0)).as_quat()
    th_true = s_nom.theta + np.deg2rad(rng_d.uniform(-d.chaser_joints_deg, d.chaser_joints_deg, n))
    lim = ~model.continuous  # a joint cannot start past its stop (the paper's stowed joint 2 is at its +90 deg limit)
    th_true[lim] = np.clip(th_true[lim], model.joint_min[lim], model.joint_max[lim])
    r0_true = s_nom.r0 + rng_d.uniform(-d.chaser_position, d.chaser_position, 3)
    x = state_vector(ChaserState(r0_true, q0_true, th_true, np.zeros(6 + n)))
    xr = np.concatenate([q_r, w_r])  # target: attitude, inertial rate
    summary["target_initial_rate_deg_s"] = float(np.rad2deg(np.linalg.norm(w_r)))
    summary["dispersions"] = {
        "chaser_mass_scales": m_sc.tolist(),
        "chaser_inertia_scales": i_sc.tolist(),
        "target_principal_moments": ev_true.tolist(),
        "thruster_scales": thr_scale.tolist(),
        "target_attitude_error_deg": float(np.rad2deg(np.linalg.norm(_rotvec(cv.quat_mul(q_r, cv.quat_conj(q_draw)))))),
        "sample": run,
    }

    def target_rhs(y: Array) -> Array:
        q, w = y[:4] / np.linalg.norm(y[:4]), y[4:]
        R = cv.quat_to_matrix(q)
        wb = R.T @ w
        Ib = t_true.inertia_body
        wbd = np.linalg.solve(Ib, -np.cross(wb, Ib @ wb))
        return np.concatenate([0.5 * cv.quat_mul(np.array([*w, 0.0]), q), R @ wbd])

    # ---------------- navigation: the filters run PRE_S s before the start (the chaser at rest at its start state, the
    # target tumbling into its start state), from initial errors drawn from their initial covariances
    pos_s, att_s = nav.mocap_position_sigma, np.deg2rad(nav.mocap_yaw_sigma_deg)
    g_s, b_walk = np.deg2rad(nav.gyro_noise_deg_s), np.deg2rad(nav.gyro_bias_walk_deg_s)
    b_s = np.deg2rad(nav.gyro_bias_deg_s)
    bias = rng_c.normal(0.0, b_s, 3)
    s0 = chaser_state(x, n)
    Ppos = np.diag([pos_s**2] * 3 + [1e-6] * 3)
    pf = PositionFilter(s0.r0 + rng_c.normal(0, pos_s, 3), np.zeros(3), Ppos, nav.accel_sigma, pos_s, dt)
    Pa = np.diag([att_s**2] * 3 + [b_s**2] * 3)
    af = AttitudeGyroFilter(_qmul_rotvec(rng_c.normal(0, att_s, 3), s0.q0), np.zeros(3), Pa, g_s, b_walk, att_s, dt)
    res = np.asarray(nav.encoder_resolution_arcsec, float) * ARCSEC
    jf: list[KalmanFilter] = [
        start_filter(encoder_model(dt, r, np.deg2rad(nav.joint_accel_sigma_deg_s2)), np.array([th, 0.0]), rng_c)
        for r, th in zip(res, s0.theta, strict=True)
    ]
    ta_s = np.deg2rad(sp.target_attitude_sigma_deg)
    rw = np.deg2rad(sp.target_rate_walk_deg_s2)
    w_s0 = np.deg2rad(0.5)  # the target's rate known to 0.5 deg/s per axis before the filter runs
    k_pre = int(round(PRE_S / dt))
    back = TargetMotion.propagate(t_true, q_r, -w_r, PRE_S)
    qb, wb = back.state(PRE_S)
    tf_ = TumblingBodyFilter(
        tmodel.inertia_body,
        _qmul_rotvec(rng_t.normal(0, ta_s, 3), qb),
        -wb + rng_t.normal(0, w_s0, 3),
        np.diag([ta_s**2] * 3 + [w_s0**2] * 3),
        ta_s,
        rw,
        dt,
        sp.target_inertia_sigma,
    )
    for k in range(k_pre):
        af.predict(s0.R0.T @ np.zeros(3) + bias + rng_c.normal(0, g_s, 3))
        bias = bias + rng_c.normal(0, b_walk * np.sqrt(dt), 3)
        af.update(_qmul_rotvec(rng_c.normal(0, att_s, 3), s0.q0))
        pf.step(s0.r0 + rng_c.normal(0, pos_s, 3), np.zeros(3))
        for f, r, th in zip(jf, res, s0.theta, strict=True):
            f.predict()
            f.update(np.array([np.round(th / r) * r]))
        tf_.predict()
        qk, _ = back.state(PRE_S - (k + 1) * dt)
        tf_.update(_qmul_rotvec(rng_t.normal(0, ta_s, 3), qk))

    def estimate() -> ChaserState:
        th = np.array([f.x[0] for f in jf])
        thd = np.array([f.x[1] for f in jf])
        return ChaserState(pf.x[:3].copy(), af.q.copy(), th, np.concatenate([pf.x[3:], af.rate, thd]))

    # ---------------- guidance
    g = cfg.guidance

    def solve_at(t: float, s_est: ChaserState, previous: ManeuverResult | None) -> ManeuverResult:
        assert s_est.u is not None
        # the guidance gets joint estimates within the limits, and no rate out of a joint at its stop (the estimate's
        # noise can cross a limit; the paper's stowed joint 2 sits on its +90 deg stop)
        th, u = s_est.theta.copy(), s_est.u.copy()
        th[lim] = np.clip(th[lim], model.joint_min[lim], model.joint_max[lim])
        at_max, at_min = lim & (th >= model.joint_max - 1e-9), lim & (th <= model.joint_min + 1e-9)
        u[6:][at_max] = np.minimum(u[6:][at_max], 0.0)
        u[6:][at_min] = np.maximum(u[6:][at_min], 0.0)
        s_est = ChaserState(s_est.r0, s_est.q0, th, u)
        u_est = u
        t_est = dataclasses.replace(tmodel, inertia_body=tf_.inertia)  # the target as the filter knows it now
        back = TargetMotion.propagate(t_est, tf_.q, -tf_.w, max(t, 1e-9)).state(t) if t > 0 else (tf_.q, -tf_.w)
        q_start, w_start = back[0], -back[1]
        r_c, v_c = model.com_motion(data, s_est)
        dist = float(np.linalg.norm(r_c))
        rate = float(np.linalg.norm(w_start))
        sc = with_overrides(
            sc0,
            {
                "maneuver.elapsed": float(t),
                "chaser.initial_distance": dist,
                "chaser.initial_direction": (r_c / dist).tolist(),
                "chaser.initial_attitude": (s_est.q0 / np.linalg.norm(s_est.q0)).tolist(),
                "chaser.initial_joints": s_est.theta.tolist(),
                "chaser.initial_com_velocity": v_c.tolist(),
                "chaser.initial_base_rate": u_est[3:6].tolist(),
                "chaser.initial_joint_rates": u_est[6:].tolist(),
                "target.attitude": np.asarray(q_start).tolist(),
                "target.rate_deg_s": float(np.rad2deg(rate)),
                "target.spin_axis": (w_start / max(rate, 1e-12)).tolist(),
                "target.inertia": t_est.inertia_body.tolist(),
            },
            f"<{sc0.name} re-plan at {t:g} s>",
        )
        tic, cpu = time.perf_counter(), time.process_time()
        r = planner(sc, previous.plan if previous is not None else None)
        ct = (time.process_time() - cpu, time.perf_counter() - tic)
        used = r.summary.status == "feasible" and r.plan is not None and r.plan.rows is not None
        rows.append(_guidance_row(run, len(rows), t, "initial" if previous is None else "replan", r, ct, None, used))
        return r

    plan = solve_at(0.0, estimate(), None)
    sm0 = plan.summary
    summary["guidance"] = {
        "status": sm0.status,
        "failed_step": sm0.failed_step,
        "message": sm0.message,
        "t_ps": sm0.t_ps,
        "capture": sm0.capture.model_dump() if sm0.capture is not None else None,
    }
    if not rows[-1]["used"]:
        summary["status"] = f"guidance_{sm0.status}"
        summary["message"] = sm0.message
        return
    plan_id, plan_t = 0, 0.0

    class Ref:
        def __init__(self, r: ManeuverResult) -> None:
            p = r.plan
            assert p is not None and p.rows is not None and p.step1 is not None and p.t_ps is not None
            assert p.step1.t is not None and p.step1.f0 is not None
            rw_ = p.rows
            self.plan, self.t_ps = p, float(p.t_ps)
            self.t_f = float(r.summary.t_f)
            st = rw_.states
            self.ref = Reference(
                rw_.t,
                np.array([s.q0 for s in st]),
                np.array([s.u[3:6] for s in st]),  # type: ignore[index]
                np.array([s.theta for s in st]),
                np.array([s.u[6:] for s in st]),  # type: ignore[index]
            )
            self.ctrl = Controls(p.step1.t, p.step1.f0, rw_.t, rw_.n0, rw_.tau_m, t_hold_end=p.t_ps)
            self.rows = rw_

        def at(self, t: float) -> tuple[Array, Array, Array, Array, Array, Array, Array]:
            tt = min(max(t, float(self.rows.t[0])), self.t_f)
            q, w, th, um, a = (
                self.ref.at(tt)
                if tt < self.t_f
                else (
                    self.rows.states[-1].q0,
                    self.rows.states[-1].u[3:6],  # type: ignore[index]
                    self.rows.states[-1].theta,
                    self.rows.states[-1].u[6:],  # type: ignore[index]
                    np.zeros(3 + n),
                )
            )
            rc, vc = com_at(self.plan.step1, model.mass, np.array([tt]))  # type: ignore[arg-type]
            return q, w, th, um, a, rc[0], vc[0]

        def ko(self, t: float) -> float:
            return r_ko if t < self.t_ps else float(np.interp(t, self.rows.t, self.rows.ko))

    ref = Ref(plan)
    t_f = ref.t_f
    t_ps = ref.t_ps
    cc = cfg.capture
    t_stop = t_f + (cc.closing_time_s if cc.engage == "closing_time" else 0.0)
    if t_end is not None:
        t_stop = min(t_stop, float(t_end))

    # ---------------- actuators
    f_thr = sp.actuator_margin * sc0.limits.force_max
    n0_lim = sp.actuator_margin * sc0.limits.base_torque_max
    tau_lim = model.joint_torque_max
    ds = DeltaSigma(6, f_thr)
    dirs = np.vstack([np.eye(3), -np.eye(3)])  # thrusters along +x, +y, +z, -x, -y, -z of the base
    kp_a, kd_a = sp.attitude_bandwidth**2, 2.0 * sp.attitude_bandwidth
    wp = sp.position_bandwidth
    kp_p, kd_p, ki_p = 3.0 * wp**2, 3.0 * wp, wp**3  # CoM PID: a triple pole at wp
    e_int = np.zeros(3)
    limited = ~model.continuous
    stats = {
        "joint_margin": np.inf,
        "force_sat": 0,
        "n0_sat": 0,
        "tau_sat": 0,
        "samples": 0,
        "force_peak": 0.0,
        "n0_peak": 0.0,
        "tau_peak": 0.0,
    }
    next_replan = g.replan_period
    t_trigger = t_engage = None
    k_max = int(round(t_stop / dt))
    f_app = np.zeros(3)
    for k in range(k_max + 1):
        t = k * dt
        s = chaser_state(x, n)
        assert s.u is not None
        # 1. sensors and filters
        af.predict(s.R0.T @ s.u[3:6] + bias + rng_c.normal(0, g_s, 3))
        bias = bias + rng_c.normal(0, b_walk * np.sqrt(dt), 3)
        af.update(_qmul_rotvec(rng_c.normal(0, att_s, 3), s.q0))
        pf.step(s.r0 + rng_c.normal(0, pos_s, 3), f_app / model.mass)
        for f, r, th in zip(jf, res, s.theta, strict=True):
            f.predict()
            f.update(np.array([np.round(th / r) * r]))
        tf_.predict()
        tf_.update(_qmul_rotvec(rng_t.normal(0, ta_s, 3), xr[:4]))
        se = estimate()
        # 2. guidance
        if g.replan and t >= next_replan - 1e-9 and t < t_ps - 1e-9:
            next_replan += g.replan_period
            new = solve_at(t, se, plan)
            if rows[-1]["used"]:
                plan, ref, plan_id, plan_t = new, Ref(new), len(rows) - 1, t
        # 3. capture rule
        De = model.dynamics(data, se)
        R_te = cv.quat_to_matrix(tf_.q)
        d_est = float(np.linalg.norm(De.r_e - R_te @ tmodel.grapple_point_body))
        Dt = truth.dynamics(tdata, s)
        R_t = cv.quat_to_matrix(xr[:4])
        fix = R_t @ tmodel.grapple_point_body
        d_true = float(np.linalg.norm(Dt.r_e - fix))
        if t_trigger is None and t <= t_f + 1e-9 and d_est <= cc.gripper_threshold:
            t_trigger = t
            summary.update(trigger_time=t, ee_error_at_trigger=d_true, ee_error_at_trigger_est=d_est)
            t_engage = t_f if cc.engage == "planned_time" else t + cc.closing_time_s
        if t_engage is not None and t >= t_engage - 1e-9:
            summary.update(captured=True, capture_time=t, ee_error_at_capture=d_true, ee_error_at_capture_est=d_est)
            pcc = sc0.post_capture
            if cc.within_joint_range:
                t_dec = deceleration_within_range(
                    pcc.deceleration_s,
                    s.theta,
                    s.u[6:],
                    truth.joint_min,
                    truth.joint_max,
                    float(np.deg2rad(cc.joint_range_margin_deg)),
                    ~truth.continuous,
                )
                pcc = pcc.model_copy(update={"deceleration_s": t_dec})
            pc = simulate_post_capture(truth, t_true, pcc, s, xr[:4], xr[4:], t, "tracking")
            rate0 = float(summary["target_initial_rate_deg_s"])
            summary.update(
                grasp_force_peak=pc.grasp_force_peak,
                grasp_torque_peak=pc.grasp_torque_peak,
                combined_rate_deg_s=pc.combined_rate_deg_s,
                combined_rate_rel=pc.combined_rate_deg_s / rate0 if rate0 > 0 else None,
                post_capture={
                    k_: (v.tolist() if isinstance(v, np.ndarray) else v)
                    for k_, v in dataclasses.asdict(pc).items()
                    if k_ not in ("history", "contact_modes")
                },
            )
            h = pc.history.to_frame()
            h.insert(0, "phase", np.where(h.pop("phase").to_numpy() == 0, "deceleration", "drift"))
            h.insert(0, "plan_id", plan_id)
            h.insert(0, "run", run)
            post.append(h)
            break
        # 4. commands
        q_ref, w_ref, th_ref, um_ref, a_ref, rc_ref, vc_ref = ref.at(t)
        r_c_e, v_c_e = model.com_motion(data, se)
        e_int += (rc_ref - r_c_e) * dt
        f_cmd = ref.ctrl.force(t) + model.mass * (kp_p * (rc_ref - r_c_e) + kd_p * (vc_ref - v_c_e) + ki_p * e_int)
        dq = cv.quat_mul(q_ref, cv.quat_conj(se.q0))
        if dq[3] < 0:
            dq = -dq
        e = np.concatenate([2.0 * dq[:3], th_ref - se.theta])
        de = np.concatenate([w_ref, um_ref]) - se.u[3:]  # type: ignore[index]
        Hb, cb, K = reduced_terms(model, data, se.q0, se.theta, se.u[3:])  # type: ignore[index]
        tau = Hb @ (a_ref + kd_a * de + kp_a * e) + cb + K @ f_cmd
        n0, tm = tau[:3], tau[3:]
        nn = float(np.linalg.norm(n0))
        stats["n0_peak"] = max(stats["n0_peak"], nn / n0_lim)
        stats["n0_sat"] += nn > n0_lim
        if nn > n0_lim:
            n0 = n0 * (n0_lim / nn)
        stats["tau_peak"] = max(stats["tau_peak"], float(np.max(np.abs(tm) / tau_lim)))
        stats["tau_sat"] += bool(np.any(np.abs(tm) > tau_lim))
        tm = np.clip(tm, -tau_lim, tau_lim)
        fb = cv.quat_to_matrix(se.q0).T @ f_cmd  # body frame, by the estimated attitude
        stats["force_peak"] = max(stats["force_peak"], float(np.max(np.abs(fb))) / f_thr)
        stats["force_sat"] += bool(np.any(np.abs(fb) > f_thr))
        cmd6 = np.concatenate([np.clip(fb, 0, f_thr), np.clip(-fb, 0, f_thr)])
        on = ds.step(cmd6)
        f_body = dirs.T @ (on * f_thr * thr_scale)
        f_app = s.R0 @ f_body
        # bookkeeping on the truth
        if np.any(limited):
            thl = s.theta[limited]
            stats["joint_margin"] = min(
                stats["joint_margin"], float(np.min(np.minimum(thl - model.joint_min[limited], model.joint_max[limited] - thl)))
            )
        ko = float(union_signed_distance(tmodel, Dt.r_c[None, :], R_t[None])[0]) - ref.ko(t)
        stats["samples"] += 1
        _, vc_t = truth.com_motion(tdata, s)
        row: dict[str, Any] = {"run": run, "plan_id": plan_id, "phase": "approach", "t": t, "plan_t": plan_t}
        for pre, arr, ax in (
            ("r0", s.r0, "xyz"),
            ("q0", s.q0, "xyzw"),
            ("w0", s.u[3:6], "xyz"),
            ("rc", Dt.r_c, "xyz"),
            ("vc", vc_t, "xyz"),
            ("ee", Dt.r_e, "xyz"),
            ("fix", fix, "xyz"),
            ("qr", xr[:4], "xyzw"),
            ("wr", xr[4:], "xyz"),
            ("vr", np.zeros(3), "xyz"),
            ("est_rc", r_c_e, "xyz"),
            ("est_vc", v_c_e, "xyz"),
            ("est_q0", se.q0, "xyzw"),
            ("est_w0", se.u[3:6], "xyz"),  # type: ignore[index]
            ("est_qr", tf_.q, "xyzw"),
            ("est_wr", tf_.w, "xyz"),
            ("ref_rc", rc_ref, "xyz"),
            ("ref_q0", q_ref, "xyzw"),
            ("ref_w0", w_ref, "xyz"),
            ("ff_f0", ref.ctrl.force(t), "xyz"),
            ("cmd_f0", f_cmd, "xyz"),
            ("app_f0", f_app, "xyz"),
            ("app_n0", n0, "xyz"),
            ("f", np.zeros(3), "xyz"),
            ("n", np.zeros(3), "xyz"),
        ):
            for i, a_ in enumerate(ax):
                row[f"{pre}_{a_}"] = float(arr[i])
        for j in range(n):
            row[f"theta_{j + 1}"], row[f"dtheta_{j + 1}"] = float(s.theta[j]), float(s.u[6 + j])
            row[f"est_theta_{j + 1}"], row[f"ref_theta_{j + 1}"] = float(se.theta[j]), float(th_ref[j])
            row[f"tau_{j + 1}"] = float(tm[j])
        row.update(
            thrusters_on=float(np.dot(on.astype(int), 1 << np.arange(6))),
            ee_fixture_distance=d_true,
            ee_fixture_distance_est=d_est,
            keepout_margin=ko,
        )
        tel.append(row)
        if k == k_max:
            break

        # 5. truth over [t, t + dt] (RK4, two sub-steps; the body-fixed thrust turns with the base)
        def rhs(y: Array, fb: Array = f_body, n0: Array = n0, tm: Array = tm) -> Array:
            R0 = cv.quat_to_matrix(y[3:7] / np.linalg.norm(y[3:7]))
            return forward_rhs(truth, tdata, y, R0 @ fb, n0, tm)

        for _ in range(2):
            x = rk4(rhs, x, 0.5 * dt)
            xr = rk4(target_rhs, xr, 0.5 * dt)
        x[3:7] /= np.linalg.norm(x[3:7])
        xr[:4] /= np.linalg.norm(xr[:4])
    summary["t_ps"], summary["t_f"] = t_ps, t_f
    # the target filter's principal moments (kg m^2, along the model's principal axes) at the end, against the truth's
    summary["target_moments_estimate"] = (tf_.ev * np.exp(tf_.p)).tolist()
    summary["t_end"] = tel[-1]["t"] if tel else None
    summary["ee_error_at_end"] = tel[-1]["ee_fixture_distance"] if tel else None
    ns = max(stats["samples"], 1)
    kos = keepout_split(np.array([r["t"] for r in tel]), np.array([r["keepout_margin"] for r in tel]), t_ps, float(ref.plan.step1.t[-2]))  # type: ignore[union-attr,index]
    summary["margins"] = {
        **kos,
        "joint_limit_min": stats["joint_margin"] if np.isfinite(stats["joint_margin"]) else None,
        "thruster_saturated_fraction": stats["force_sat"] / ns,
        "base_torque_saturated_fraction": stats["n0_sat"] / ns,
        "joint_torque_clipped_fraction": stats["tau_sat"] / ns,
        "force_command_peak_fraction": stats["force_peak"],
        "base_torque_command_peak_fraction": stats["n0_peak"],
        "joint_torque_command_peak_fraction": stats["tau_peak"],
    }
    if summary["captured"]:
        summary["status"] = "captured"
    elif t_end is not None and t_end < t_f:
        summary["status"] = "stopped"
    else:
        summary["status"] = "missed"
        closest = min(r["ee_fixture_distance"] for r in tel)
        summary["message"] = (
            f"the end-effector did not come within {cc.gripper_threshold:g} m of the fixture by t_f "
            f"(estimate; closest {closest:.3g} m, truth)"
        )


__all__ = ["AttitudeGyroFilter", "PositionFilter", "TumblingBodyFilter", "dispersed_chaser", "run_spatial", "spatial_scenario"]
