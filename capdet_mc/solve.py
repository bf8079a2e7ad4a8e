"""One maneuver end to end: scenario -> terminal state -> Step 1 -> pre-set -> Step 2 -> check.

:func:`solve_maneuver` never raises for an ordinary outcome: the summary's ``status`` is
``feasible``, ``infeasible`` (``failed_step`` says where, ``message`` carries the solver's
certificate status), ``not_converged`` (an iteration cap) or ``error`` (the exception text).

Times: the capture window starts at window time 0 (where the target's initial state is given);
the maneuver starts at ``t_start`` (0 for ``nowait``) and ``t`` in the trajectory is maneuver
time, 0 at the start, ``t_f`` at capture.
"""

from __future__ import annotations

import json
import platform
import time
import traceback
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from . import __version__
from .config import Scenario
from .files import atomic_write, atomic_write_bytes
from .guidance.conic import SCPResult
from .guidance.preset import PresetProfile, integrate_preset, preset_duration
from .guidance.reconfiguration import ReconfigurationProblem, solve_reconfiguration
from .guidance.terminal import TerminalGeometry, TerminalState, combined_angular_momentum, grid_joint_rate, select_terminal
from .guidance.translation import TranslationProblem, TranslationResult, solve_translation
from .model import conventions as cv
from .model.chaser import ChaserModel, ChaserState, wrap_to_range
from .model.dynamics import chaser_state, prescribed_rhs, zoh, zoh_index
from .model.target import TargetModel, TargetMotion, initial_state
from .verification.simulate import Controls, Reference, simulate, simulate_tracking

Array = NDArray[np.float64]
SCHEMA_VERSION = 1


@dataclass
class ManeuverResult:
    """summary: JSON-serialisable dict (see README, 'summary.json'); trajectory: one row per node."""

    summary: dict[str, Any]
    trajectory: pd.DataFrame | None
    chaser_urdf: Path


@lru_cache(maxsize=8)
def _chaser_cached(urdf: str | None, ee: str, limits_json: str, chaser_json: str) -> tuple[ChaserModel, float]:
    from .config import ChaserConfig, LimitsConfig

    ch = ChaserModel.from_config(ChaserConfig.model_validate_json(chaser_json), LimitsConfig.model_validate_json(limits_json))
    return ch, ch.max_reach()


def build_chaser(sc: Scenario) -> tuple[ChaserModel, float]:
    """(chaser model, R_KO) for a scenario, cached per process (models are immutable)."""
    ch, rko = _chaser_cached(sc.chaser.urdf, sc.chaser.end_effector_link, sc.limits.model_dump_json(),
                             sc.chaser.model_dump_json())
    return ch, (sc.chaser.keep_out_radius or rko)


def initial_chaser_state(sc: Scenario, chaser: ChaserModel, data: object) -> ChaserState:
    """At rest, CoM at initial_distance along initial_direction, base +z pointing at the target (Table 1)."""
    d = np.asarray(sc.chaser.initial_direction, float)
    r_c = sc.chaser.initial_distance * d
    align, _ = Rotation.align_vectors((-d)[None, :], np.array([[0.0, 0.0, 1.0]]))
    q0 = align.as_quat()
    theta = np.asarray(sc.chaser.initial_joints, float)
    c_b = chaser.com_from_base_body(data, theta)
    return ChaserState(r_c - align.as_matrix() @ c_b, q0, theta, np.zeros(6 + chaser.n))


def _zoh_means(knots: Array, values: Array, edges: Array) -> Array:
    """Time averages over [edges[i], edges[i+1]] of a zero-order-hold signal (values[k] on [knots[k], knots[k+1])),
    [len(edges)-1 x d]: differences of its exact running integral (piecewise linear)."""
    k = zoh_index(knots, edges, len(values))
    cum = np.vstack([np.zeros((1, values.shape[1])), np.cumsum(values[:-1] * np.diff(knots)[: len(values) - 1, None], axis=0)])
    integral = cum[k] + values[k] * (edges - knots[k])[:, None]
    return np.diff(integral, axis=0) / np.diff(edges)[:, None]


def _com_at(step1: TranslationResult, mass: float, t: Array) -> tuple[Array, Array]:
    """Exact Step-1 CoM position and velocity between nodes (zero-order-hold force), [k x 3] each."""
    k = zoh_index(step1.t, t, len(step1.f0))
    tau = (t - step1.t[k])[:, None]
    acc = step1.f0[k] / mass
    return step1.r_c[k] + step1.v_c[k] * tau + 0.5 * acc * tau**2, step1.v_c[k] + acc * tau


def _choose_start(sc: Scenario, chaser: ChaserModel, data: object, target: TargetModel, geom: TerminalGeometry,
                  q_init: Array, w_init: Array, q0_chaser: Array) -> tuple[float, TargetMotion, TerminalState]:
    """Sec. 4.4: nowait starts at once; wait scans one tumbling period (capped) for the smallest |u_m^f|."""
    m = sc.maneuver
    rate = float(np.linalg.norm(w_init))
    window = 0.0
    if m.strategy == "wait" and rate > 0:
        window = min(2 * np.pi / rate, m.capture_window_max)
    motion = TargetMotion.propagate(target, q_init, w_init, window + m.t_f)
    t_start = 0.0
    if window > 0:  # rank start times by |u_m^f| on the phi grid (the earliest of near-ties), refine at the best
        best = np.inf
        for ts in np.linspace(0.0, window, sc.guidance.wait_samples):
            q_r, w_r = motion.state(ts + m.t_f)
            score = grid_joint_rate(chaser, target, geom, q_r, w_r, m.kind, m.terminal_velocity,
                                    sc.guidance.phi_samples, q0_chaser)
            if score < best - 1e-12:
                best, t_start = score, float(ts)
    q_r, w_r = motion.state(t_start + m.t_f)
    term = select_terminal(chaser, data, target, geom, q_r, w_r, m.kind, m.terminal_velocity,
                           sc.guidance.phi_samples, q0_chaser)
    return t_start, motion, term


def step1_problem(sc: Scenario, chaser: ChaserModel, data: object, r_ko: float, target: TargetModel, motion: TargetMotion,
                  t_start: float, s_init: ChaserState, term: TerminalState, profile: PresetProfile) -> TranslationProblem:
    """Problem 1's data: N1 uniform nodes over [0, t_f], keep-out radius R_KO before t_ps and the reach of the
    pre-set configuration after (eq. 51), the target's attitude at each node, rest start and eq. 21/23 end."""
    t1 = np.linspace(0.0, sc.maneuver.t_f, sc.guidance.step1.nodes)
    radius = np.full(len(t1), r_ko)
    after = t1 >= profile.t_ps
    radius[after] = [chaser.reach(data, th) for th in profile.theta(t1[after])]
    q_r1, _ = motion.state(t_start + t1)
    r_c0 = chaser.positions(data, s_init)[0]
    return TranslationProblem(chaser.mass, t1, np.concatenate([r_c0, np.zeros(3)]), np.concatenate([term.r_c, term.v_c]),
                              sc.limits.force_max, radius, cv.quat_to_matrix(q_r1), target)


def _step_summary(res: SCPResult | None, **extra: Any) -> dict[str, Any]:
    """summary.json entry of one SCP step (all keys present, None when the step was not reached)."""
    if res is None:
        return {"status": None, "iterations": 0, "cost": None, "cost_history": [], "solve_time": 0.0, "solver_time": 0.0}
    return {"status": res.status, "iterations": res.iterations, "cost": res.cost,
            "cost_history": [float(c) for c in res.cost_history], "solve_time": res.solve_time,
            "solver_time": res.solver_time, "message": res.message, **extra}


def _base_summary(sc: Scenario, chaser: ChaserModel, target: TargetModel, q_init: Array, w_init: Array) -> dict[str, Any]:
    m = sc.maneuver
    return {
        "schema_version": SCHEMA_VERSION,
        "status": "error",
        "failed_step": None,
        "message": "",
        "scenario": sc.name,
        "maneuver": m.kind,
        "strategy": m.strategy,
        "terminal_velocity": m.terminal_velocity,
        "backend": sc.guidance.backend,
        "seed": m.seed,
        "sample": m.sample,
        "rate_deg_s": sc.target.rate_deg_s,
        "t_start": None,
        "t_f": m.t_f,
        "t_ps": None,
        "n1": sc.guidance.step1.nodes,
        "n2": sc.guidance.step2.nodes,
        "end_effector_link": chaser.ee_link,
        "joint_names": list(chaser.joint_names),
        "continuous_joints": [bool(c) for c in chaser.continuous],
        "chaser_mass": chaser.mass,
        "target": {
            "mass": target.mass,
            "inertia_body": target.inertia_body.tolist(),
            "position": [0.0, 0.0, 0.0],
            "grapple_point_body": target.grapple_point_body.tolist(),
            "grapple_axis_body": target.grapple_axis_body.tolist(),
            "shape": {"boxes": [{"center": b.center.tolist(), "half_extents": b.half_extents.tolist(),
                                 "orientation": Rotation.from_matrix(b.rotation).as_quat().tolist()} for b in target.boxes]},
            "initial_attitude": np.asarray(q_init).tolist(),
            "initial_angular_velocity": np.asarray(w_init).tolist(),
        },
        "limits": {
            "force_max": sc.limits.force_max,
            "base_torque_max": sc.limits.base_torque_max,
            "joint_torque_max": chaser.joint_torque_max.tolist(),
            "joint_min": chaser.joint_min.tolist(),
            "joint_max": chaser.joint_max.tolist(),
        },
        "steps": {"step1": _step_summary(None), "step2": _step_summary(None)},
        "capture": None,
        "verification": None,
        "timing": {},
        "host": platform.node(),
        "code_version": __version__,
    }


def solve_maneuver(sc: Scenario) -> ManeuverResult:
    """Solve one maneuver; never raises for ordinary outcomes (status in the summary)."""
    t_all = time.perf_counter()
    chaser, r_ko = build_chaser(sc)
    target = TargetModel.from_config(sc.target)
    q_init, w_init = initial_state(sc.target, sc.maneuver.seed, sc.maneuver.sample)
    summary = _base_summary(sc, chaser, target, q_init, w_init)
    traj = None
    try:
        traj = _solve(sc, chaser, r_ko, target, q_init, w_init, summary)
    except Exception as e:  # an unexpected failure is a visible 'error' row, never a crash
        summary["status"] = "error"
        summary["message"] = f"{type(e).__name__}: {e} | " + traceback.format_exc(limit=3).replace("\n", " ")[-600:]
    summary["timing"]["total"] = time.perf_counter() - t_all
    return ManeuverResult(summary, traj, chaser.urdf_path)


def _solve(sc: Scenario, chaser: ChaserModel, r_ko: float, target: TargetModel, q_init: Array, w_init: Array,
           summary: dict[str, Any]) -> pd.DataFrame | None:
    m, g = sc.maneuver, sc.guidance
    data = chaser.new_data()
    timing = summary["timing"]
    tic = time.perf_counter()
    s_init = initial_chaser_state(sc, chaser, data)
    theta_f = wrap_to_range(np.asarray(sc.chaser.grasp_joints, float), chaser, s_init.theta)
    geom = TerminalGeometry.build(chaser, data, theta_f)
    t_start, motion, term = _choose_start(sc, chaser, data, target, geom, q_init, w_init, s_init.q0)
    summary["t_start"] = t_start
    mu_axis = np.linalg.eigvalsh(geom.A_b[3:, 3:6]).max()  # largest locked moment of inertia at capture
    summary["capture"] = {
        "h_comb": term.h_comb.tolist(), "h_comb_norm": float(np.linalg.norm(term.h_comb)),
        "h_r": term.h_r.tolist(), "h_r_norm": float(np.linalg.norm(term.h_r)),
        "h_r_normalized": float(np.linalg.norm(term.h_r) / mu_axis),
        "u_m_f": term.u_m.tolist(), "u_m_f_norm": float(np.linalg.norm(term.u_m)),
        "contact_linear_mismatch": term.contact_linear_mismatch,
        "contact_angular_mismatch": term.contact_angular_mismatch,
        "phi": term.phi, "r_c_f": term.r_c.tolist(), "v_c_f": term.v_c.tolist(),
        "w0_f": term.u[3:6].tolist(), "q0_f": term.q0.tolist(), "grasp_reach": term.reach,
        "keep_out_radius": r_ko,
    }
    dt_ps = preset_duration(chaser, theta_f, term.u_m, m.max_preset)
    timing["terminal"] = time.perf_counter() - tic
    if dt_ps <= 1e-9 or dt_ps >= m.t_f:
        summary.update(status="infeasible", failed_step="terminal",
                       message="grasp configuration outside the joint limits" if dt_ps <= 1e-9 else "t_f too short")
        return None
    t_ps = m.t_f - dt_ps
    summary["t_ps"] = t_ps
    profile = PresetProfile(t_ps, m.t_f, theta_f, term.u_m)

    # ---------------- Step 1
    tic = time.perf_counter()
    prob1 = step1_problem(sc, chaser, data, r_ko, target, motion, t_start, s_init, term, profile)
    t1 = prob1.t
    step1 = solve_translation(prob1, g.step1, g.backend, g.polyhedron_facets)
    summary["steps"]["step1"] = _step_summary(step1, min_keepout_margin=step1.min_keepout_margin)
    timing["step1"] = time.perf_counter() - tic
    if step1.status != "optimal":
        summary.update(status="infeasible" if step1.status == "infeasible" else step1.status, failed_step="step1",
                       message=step1.message)
        return None

    # ---------------- pre-set period (backwards from capture under Step 1's force)
    tic = time.perf_counter()
    dt2 = t_ps / (g.step2.nodes - 1)
    n_ps = max(2, int(np.ceil(dt_ps / dt2)) + 1)
    t_ps_samples = np.linspace(t_ps, m.t_f, n_ps)

    def force(t: float) -> Array:
        return zoh(t1, step1.f0, t)

    pre = integrate_preset(chaser, term, profile, force, t1, t_ps_samples)
    x_ps = pre.x[0]
    s_ps = chaser_state(x_ps, chaser.n)
    dx, _ = prescribed_rhs(chaser, data, x_ps, force(t_ps + 1e-9), np.zeros(3), profile.accel(t_ps))
    wdot_ps = s_ps.R0 @ dx[7 + chaser.n + 3 : 7 + chaser.n + 6]
    a_ps = np.concatenate([wdot_ps, profile.accel(t_ps)])
    timing["preset"] = time.perf_counter() - tic

    # ---------------- Step 2
    tic = time.perf_counter()
    t2 = np.linspace(0.0, t_ps, g.step2.nodes)
    f2 = np.vstack([_zoh_means(t1, step1.f0, t2), zoh(t1, step1.f0, np.array([t_ps]))])
    prob2 = ReconfigurationProblem(
        t=t2, f0=f2, q_init=s_init.q0, theta_init=s_init.theta, q_ps=s_ps.q0, w_ps=s_ps.u[3:6],
        theta_ps=profile.theta(t_ps), a_ps=a_ps, joint_min=chaser.joint_min, joint_max=chaser.joint_max,
        continuous=chaser.continuous, tau_max=chaser.joint_torque_max, n0_max=sc.limits.base_torque_max,
        f_knots=t1, f_values=step1.f0)
    D_ps = chaser.dynamics(data, ChaserState(np.zeros(3), s_ps.q0, s_ps.theta))
    w_hat = s_ps.u[3:6] / max(np.linalg.norm(s_ps.u[3:6]), 1e-12)
    spin_inertia = float(w_hat @ D_ps.A[3:, 3:6] @ w_hat)  # locked inertia about the entry spin axis
    step2 = solve_reconfiguration(chaser, prob2, g.step2, g.backend, g.polyhedron_facets, spin_inertia)
    summary["steps"]["step2"] = _step_summary(step2, dynamics_residual=step2.dynamics_residual,
                                              quaternion_norm_error=step2.quaternion_norm_error,
                                              trust_region_widenings=step2.trust_region_widenings,
                                              rho_omega_final_deg_s=step2.rho_omega_final)
    timing["step2"] = time.perf_counter() - tic
    if step2.status != "optimal":
        summary.update(status="infeasible" if step2.status == "infeasible" else step2.status, failed_step="step2",
                       message=step2.message)
        return None
    summary.update(status="feasible", failed_step=None, message="")

    # ---------------- trajectory table: Step 2 rows (nodes + Step 1 knots, controls held to the next row),
    # then the pre-set samples (continuous controls)
    tr = step2.trajectory
    assert tr is not None and step2.controls is not None
    t_rows2, k_rows2, tau_rows2 = step2.controls
    rows_t = np.concatenate([t_rows2, t_ps_samples[1:]])
    rc_all, vc_all = _com_at(step1, chaser.mass, rows_t)
    states: list[ChaserState] = []
    for i, (tt, k) in enumerate(zip(t_rows2, k_rows2, strict=True)):
        tau = tt - t2[k]
        a_k = tr.a[k]
        w_k = tr.w0[k] + a_k[:3] * tau
        um = tr.u_m[k] + a_k[3:] * tau
        th = tr.theta[k] + tr.u_m[k] * tau + 0.5 * a_k[3:] * tau**2
        q0 = cv.quat_mul(cv.quat_exp(0.25 * (tr.w0[k] + w_k) * tau), tr.q0[k] / np.linalg.norm(tr.q0[k]))
        ubar = np.concatenate([w_k, um])
        # base-origin velocity relative to the CoM from p = 0 in C: minus the CoM velocity of u = [0; u_bar]
        c_rel, v_c_of_ubar = chaser.com_motion(data, ChaserState(np.zeros(3), q0, th, np.concatenate([np.zeros(3), ubar])))
        states.append(ChaserState(rc_all[i] - c_rel, q0, th, np.concatenate([vc_all[i] - v_c_of_ubar, ubar])))
    n_rows2 = len(t_rows2)
    pre_states = [pre.state(i, chaser.n) for i in range(1, len(pre.t))]
    states.extend(pre_states)
    n0 = np.vstack([tau_rows2[:, :3], np.zeros((len(pre_states), 3))])
    tau_m = np.vstack([tau_rows2[:, 3:], pre.tau_m[1:]])
    f_rows = zoh(t1, step1.f0, rows_t)
    q_r_rows, w_r_rows = motion.state(t_start + rows_t)
    ko = np.full(len(rows_t), r_ko)
    ko[n_rows2:] = [chaser.reach(data, s.theta) for s in pre_states]
    traj = _table(chaser, data, rows_t, states, f_rows, n0, tau_m, q_r_rows, w_r_rows, ko)
    # consistency of the pre-set integration (its states' CoM, as tabulated) with Step 1's CoM path
    rc_pre = traj[["rc_x", "rc_y", "rc_z"]].to_numpy()[n_rows2:]
    summary["steps"]["preset"] = {
        "duration": dt_ps,
        "com_drift_from_step1": float(np.max(np.linalg.norm(rc_pre - rc_all[n_rows2:], axis=1))) if len(rc_pre) else 0.0,
    }

    # ---------------- verification: open-loop forward simulation of eq. 1 under the planned controls
    if sc.verify.forward_simulation:
        tic = time.perf_counter()
        summary["verification"] = _verify(sc, chaser, data, target, term, s_init, step1, rows_t, n0, tau_m,
                                          motion, t_start, t_ps, states)
        timing["verify"] = time.perf_counter() - tic
    return traj


def _table(chaser: ChaserModel, data: object, t: Array, states: list[ChaserState], f0: Array, n0: Array, tau_m: Array,
           q_r: Array, w_r: Array, ko: Array) -> pd.DataFrame:
    n = chaser.n
    cols: dict[str, Any] = {"t": t}
    r0 = np.array([s.r0 for s in states])
    q0 = np.array([s.q0 for s in states])
    u = np.array([s.u for s in states])
    th = np.array([s.theta for s in states])
    cm = [chaser.com_motion(data, s) for s in states]  # type: ignore[arg-type]
    rc_a, vc_a = np.array([c[0] for c in cm]), np.array([c[1] for c in cm])
    for i, ax in enumerate("xyz"):
        cols[f"r0_{ax}"] = r0[:, i]
    for i, ax in enumerate("xyzw"):
        cols[f"q0_{ax}"] = q0[:, i]
    for i, ax in enumerate("xyz"):
        cols[f"v0_{ax}"] = u[:, i]
    for i, ax in enumerate("xyz"):
        cols[f"w0_{ax}"] = u[:, 3 + i]
    for j in range(n):
        cols[f"theta_{j + 1}"] = th[:, j]
    for j in range(n):
        cols[f"dtheta_{j + 1}"] = u[:, 6 + j]
    for name, arr in (("rc", rc_a), ("vc", vc_a), ("f0", f0), ("n0", n0)):
        for i, ax in enumerate("xyz"):
            cols[f"{name}_{ax}"] = arr[:, i]
    for j in range(n):
        cols[f"tau_{j + 1}"] = tau_m[:, j]
    for i, ax in enumerate("xyzw"):
        cols[f"qr_{ax}"] = q_r[:, i]
    for i, ax in enumerate("xyz"):
        cols[f"wr_{ax}"] = w_r[:, i]
    cols["ko_radius"] = ko
    return pd.DataFrame(cols)


def _verify(sc: Scenario, chaser: ChaserModel, data: object, target: TargetModel, term: TerminalState,
            s_init: ChaserState, step1: TranslationResult, t_rows: Array, n0: Array, tau_m: Array,
            motion: TargetMotion, t_start: float, summary_t_ps: float, states: list[ChaserState]) -> dict[str, Any]:
    ctrl = Controls(step1.t, step1.f0, t_rows, n0, tau_m, t_hold_end=float(summary_t_ps))
    out: dict[str, Any] = {}
    if sc.verify.open_loop:
        _, xs = simulate(chaser, s_init, ctrl, sc.maneuver.t_f, rtol=sc.verify.rtol)
        out = _terminal_errors(chaser, data, target, term, chaser_state(xs[-1], chaser.n), motion, t_start + sc.maneuver.t_f)
    if sc.verify.closed_loop:
        ref = Reference(t_rows, np.array([s.q0 for s in states]), np.array([s.u[3:6] for s in states]),  # type: ignore[index]
                        np.array([s.theta for s in states]), np.array([s.u[6:] for s in states]))  # type: ignore[index]
        _, xs_cl, peak = simulate_tracking(chaser, s_init, ctrl, ref, sc.maneuver.t_f, sc.limits.base_torque_max,
                                           chaser.joint_torque_max, sc.verify.tracking_bandwidth, sc.verify.control_rate_hz,
                                           rtol=sc.verify.rtol)
        cl = _terminal_errors(chaser, data, target, term, chaser_state(xs_cl[-1], chaser.n), motion,
                              t_start + sc.maneuver.t_f)
        cl["peak_control_fraction"] = peak
        out["closed_loop"] = cl
    return out


def _terminal_errors(chaser: ChaserModel, data: object, target: TargetModel, term: TerminalState, s_f: ChaserState,
                     motion: TargetMotion, t_capture: float) -> dict[str, Any]:
    """Errors of a simulated state at capture against the grapple fixture and the planned capture."""
    D = chaser.dynamics(data, s_f)
    assert s_f.u is not None
    twist = D.J_e @ s_f.u
    mom = D.A @ s_f.u
    q_r, w_r = motion.state(t_capture)
    R_r = cv.quat_to_matrix(q_r)
    r_g = R_r @ target.grapple_point_body
    v_g = np.cross(w_r, r_g)
    h_r = target.angular_momentum(q_r, w_r)
    h_comb = combined_angular_momentum(mom[3:], h_r, chaser.mass, target.mass, D.r_c, mom[:3] / chaser.mass)
    return {
        "ee_position_error": float(np.linalg.norm(D.r_e - r_g)),
        "ee_velocity_error": float(np.linalg.norm(twist[:3] - v_g)),
        "ee_angular_velocity_error": float(np.linalg.norm(twist[3:] - w_r)),
        "com_position_error": float(np.linalg.norm(D.r_c - term.r_c)),
        "com_velocity_error": float(np.linalg.norm(mom[:3] / chaser.mass - term.v_c)),
        "base_attitude_error": float(2 * np.arccos(min(1.0, abs(float(np.dot(s_f.q0, term.q0)))))),
        "joint_error": float(np.max(np.abs(s_f.theta - term.theta))),
        "h_comb_norm_sim": float(np.linalg.norm(h_comb)),
        "h_comb_norm_planned": float(np.linalg.norm(term.h_comb)),
        "h_r_norm": float(np.linalg.norm(h_r)),
    }


# --------------------------------------------------------------------------- files
def write_outputs(result: ManeuverResult, out_dir: str | Path) -> Path:
    """Write chaser.urdf, trajectory.parquet (if any) and summary.json, each atomically."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out / "chaser.urdf", Path(result.chaser_urdf).read_bytes())
    if result.trajectory is not None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        table = pa.Table.from_pandas(result.trajectory, preserve_index=False)
        atomic_write(out / "trajectory.parquet", lambda fh: pq.write_table(table, fh))
    else:
        (out / "trajectory.parquet").unlink(missing_ok=True)
    atomic_write_bytes(out / "summary.json", (json.dumps(result.summary, indent=2, default=_json_default) + "\n").encode())
    return out


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


__all__ = ["ManeuverResult", "solve_maneuver", "write_outputs", "build_chaser", "initial_chaser_state"]
