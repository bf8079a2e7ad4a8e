"""Step 2, the internal re-configuration (Sec. 4.2, Problem 2).

References: central finite differences of the exact reduced (CoM-frame) dynamics for the analytic
linearisation, Pinocchio's articulated-body algorithm (through model.dynamics.forward_rhs) for the reduced
dynamics themselves, and the transcription's own rules (eq. 64, 67) and limits (eq. 76-78) and entry
conditions (eq. 79-82) re-checked on the initial guess and on a solved paper maneuver.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import STOWED, random_quat
from scipy.spatial.transform import Rotation

from capdet_mc.config import load_scenario, with_overrides
from capdet_mc.guidance import pipeline
from capdet_mc.guidance.reconfiguration import (
    ReconfigurationProblem,
    initial_guess,
    linearize_batch,
    linearized_dynamics,
    reduced_dynamics,
)
from capdet_mc.maneuver.solve import solve_maneuver
from capdet_mc.model import conventions as cv
from capdet_mc.model.chaser import ChaserState
from capdet_mc.model.dynamics import forward_rhs, state_vector


def random_reduced_state(chaser, rng):
    lo = np.where(chaser.continuous, -np.pi, chaser.joint_min)
    hi = np.where(chaser.continuous, np.pi, chaser.joint_max)
    theta = lo + (hi - lo) * rng.uniform(0.05, 0.95, chaser.n)
    ubar = 0.2 * rng.normal(size=3 + chaser.n)
    a = 0.05 * rng.normal(size=3 + chaser.n)
    f0 = 3.0 * rng.normal(size=3)
    return random_quat(rng), theta, ubar, a, f0


def tau_of(chaser, data, q0, theta, ubar, a, f0):
    Hb, bb = reduced_dynamics(chaser, data, q0, theta, ubar, f0)
    return Hb @ a + bb


# --------------------------------------------------------------------------- linearisation (eq. 75)
@pytest.mark.parametrize("trial", range(4))
def test_linearized_dynamics_against_central_differences(chaser, trial):
    rng = np.random.default_rng(300 + trial)
    data = chaser.new_data()
    q0, theta, ubar, a, f0 = random_reduced_state(chaser, rng)
    tau, Hbar, B_u, B_th, B_q = linearized_dynamics(chaser, data, q0, theta, ubar, a, f0)
    np.testing.assert_allclose(tau, tau_of(chaser, data, q0, theta, ubar, a, f0), rtol=1e-12, atol=1e-14)
    h = 1e-6

    def cd(fun, x):
        cols = []
        for j in range(len(x)):
            e = np.zeros(len(x))
            e[j] = h
            cols.append((fun(x + e) - fun(x - e)) / (2 * h))
        return np.array(cols).T

    fd_a = cd(lambda x: tau_of(chaser, data, q0, theta, ubar, x, f0), a)
    fd_u = cd(lambda x: tau_of(chaser, data, q0, theta, x, a, f0), ubar)
    fd_th = cd(lambda x: tau_of(chaser, data, q0, x, ubar, a, f0), theta)
    fd_q = cd(lambda x: tau_of(chaser, data, x, theta, ubar, a, f0), q0)

    def close(A, B, rtol):
        assert np.max(np.abs(A - B)) <= rtol * max(np.max(np.abs(B)), 1e-3), (A, B)

    close(Hbar, fd_a, 1e-8)
    close(B_u, fd_u, 1e-7)
    close(B_th, fd_th, 1e-7)
    close(B_q, fd_q, 1e-6)
    # the reduced inertia is symmetric positive definite (a kinetic energy)
    np.testing.assert_allclose(Hbar, Hbar.T, atol=1e-12)
    assert np.linalg.eigvalsh(Hbar).min() > 0


def test_batched_linearisation_as_the_solver_uses_it(chaser):
    """linearize_batch (what the SCP calls, all nodes at once) equals per-state central differences of the
    single-state reduced dynamics, state by state."""
    rng = np.random.default_rng(350)
    data = chaser.new_data()
    states = [random_reduced_state(chaser, rng) for _ in range(5)]
    q0, theta, ubar, a, f0 = (np.array([s[i] for s in states]) for i in range(5))
    tau, Hbar, B_u, B_th, B_q = linearize_batch(chaser, data, q0, theta, ubar, a, f0)
    h = 1e-6
    for k in range(len(states)):
        args = [q0[k], theta[k], ubar[k], a[k], f0[k]]
        np.testing.assert_allclose(tau[k], tau_of(chaser, data, *args), rtol=1e-10, atol=1e-13)
        for which, got, rtol in ((3, Hbar[k], 1e-8), (2, B_u[k], 1e-7), (1, B_th[k], 1e-7), (0, B_q[k], 1e-6)):
            x = args[which]
            cols = []
            for j in range(len(x)):
                e = np.zeros(len(x))
                e[j] = h
                plus, minus = list(args), list(args)
                plus[which], minus[which] = x + e, x - e
                cols.append((tau_of(chaser, data, *plus) - tau_of(chaser, data, *minus)) / (2 * h))
            fd = np.array(cols).T
            assert np.max(np.abs(got - fd)) <= rtol * max(np.max(np.abs(fd)), 1e-3), (k, which)


# --------------------------------------------------------------------------- reduced vs full dynamics
@pytest.mark.parametrize("trial", range(6))
def test_reduced_dynamics_equal_the_full_multibody_accelerations(chaser, trial):
    """Eq. 59 reduced to [w0; u_m]: a = H_bar^-1 (tau_bar - b_bar) equals Pinocchio's ABA on the full
    free-flyer under a force f0 at the base CoM, a base torque n0 and joint torques (any r0, r0_dot)."""
    rng = np.random.default_rng(400 + trial)
    data = chaser.new_data()
    q0, theta, ubar, _, f0 = random_reduced_state(chaser, rng)
    n0 = rng.normal(size=3)
    tau_m = rng.normal(size=chaser.n)
    r0 = rng.uniform(-5, 5, 3)
    r0_dot = rng.normal(size=3)  # translation of the whole chaser must not matter (Galilean invariance)
    s = ChaserState(r0, q0, theta, np.concatenate([r0_dot, ubar]))
    dx = forward_rhs(chaser, data, state_vector(s), f0, n0, tau_m)
    a_pin = dx[7 + chaser.n :]
    R0 = Rotation.from_quat(q0).as_matrix()
    # paper coordinates: d/dt (R0 w_b) = R0 dw_b/dt (w_b x w_b = 0); joint accelerations unchanged
    a_full = np.concatenate([R0 @ a_pin[3:6], a_pin[6:]])
    Hb, bb = reduced_dynamics(chaser, data, q0, theta, ubar, f0)
    a_red = np.linalg.solve(Hb, np.concatenate([n0, tau_m]) - bb)
    np.testing.assert_allclose(a_red, a_full, rtol=1e-9, atol=1e-12)
    # and the CoM accelerates as f0 / m_c (the base translation eliminated in eq. 59 is the CoM's)
    import pinocchio as pin

    q = cv.pin_configuration(r0, q0, theta)
    v = cv.pin_velocity(R0, s.u)
    pin.centerOfMass(chaser.pin_model, data, q, v, a_pin)
    np.testing.assert_allclose(data.acom[0], f0 / chaser.mass, rtol=1e-9, atol=1e-12)


# --------------------------------------------------------------------------- initial guess
def synthetic_problem(chaser, rng, N=41, t_ps=80.0):
    theta_ps = np.array([np.pi - 0.3, 0.4, -1.2])
    return ReconfigurationProblem(
        t=np.linspace(0.0, t_ps, N), f0=np.zeros((N, 3)), q_init=random_quat(rng), theta_init=STOWED.copy(),
        q_ps=random_quat(rng), w_ps=np.deg2rad(3.0) * rng.normal(size=3), theta_ps=theta_ps,
        a_ps=0.01 * rng.normal(size=3 + chaser.n), joint_min=chaser.joint_min, joint_max=chaser.joint_max,
        continuous=chaser.continuous, tau_max=chaser.joint_torque_max, n0_max=1.0)


def same_attitude(qa, qb, atol):
    qa = qa / np.linalg.norm(qa)
    qb = qb / np.linalg.norm(qb)
    assert min(np.max(np.abs(qa - qb)), np.max(np.abs(qa + qb))) <= atol, (qa, qb)


def check_guess(prob, g):
    dt = np.diff(prob.t)
    # every boundary condition: at rest at q_init / theta_init, pre-set entry at t_ps (eq. 79-82)
    np.testing.assert_allclose(g.theta[0], prob.theta_init, atol=1e-12)
    np.testing.assert_allclose(g.u_m[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(g.w0[0], 0.0, atol=1e-12)
    same_attitude(g.q0[0], prob.q_init, 1e-12)
    np.testing.assert_allclose(g.theta[-1], prob.theta_ps, atol=1e-10)
    np.testing.assert_allclose(g.u_m[-1], 0.0, atol=1e-12)
    np.testing.assert_allclose(g.w0[-1], prob.w_ps, atol=1e-12)
    same_attitude(g.q0[-1], prob.q_ps, 1e-9)
    np.testing.assert_allclose(g.a[-1], prob.a_ps, atol=1e-15)
    # eq. 64 and 67 exactly
    ubar = np.hstack([g.w0, g.u_m])
    np.testing.assert_allclose(ubar[1:], ubar[:-1] + dt[:, None] * g.a[:-1], atol=1e-12)
    np.testing.assert_allclose(g.theta[1:], g.theta[:-1] + dt[:, None] * g.u_m[:-1]
                               + 0.5 * dt[:, None] ** 2 * g.a[:-1, 3:], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(g.q0, axis=1), 1.0, atol=1e-12)
    # a straight joint-space path (Sec. 4.2): every node on the segment theta_init -> theta_ps
    d = prob.theta_ps - prob.theta_init
    s = (g.theta - prob.theta_init) @ d / (d @ d)
    np.testing.assert_allclose(g.theta, prob.theta_init + s[:, None] * d[None, :], atol=1e-12)
    assert np.all(np.diff(s) >= -1e-12)


def attitude_step_error(t, w0, q0):
    """max_k |q[k+1] - exp(w_mid dt / 2) (x) q[k]| (up to sign): how far the attitudes are from the
    integral of the rates (eq. 70-73 without linearisation)."""
    dt = np.diff(t)
    qn = q0 / np.linalg.norm(q0, axis=1, keepdims=True)
    pred = cv.quat_mul(cv.quat_exp(0.25 * (w0[1:] + w0[:-1]) * dt[:, None]), qn[:-1])
    return float(np.max(np.minimum(np.linalg.norm(pred - qn[1:], axis=1), np.linalg.norm(pred + qn[1:], axis=1))))


@pytest.mark.parametrize("trial", range(3))
def test_initial_guess_meets_every_boundary_condition(chaser, trial):
    rng = np.random.default_rng(500 + trial)
    prob = synthetic_problem(chaser, rng)
    check_guess(prob, initial_guess(prob, spin_inertia=40.0))


def test_initial_guess_attitude_is_the_integral_of_its_rate(chaser):
    """The guessed attitude path and rate are consistent: the one-step midpoint-rotation error is a local
    truncation error, third order in dt (41 -> 101 nodes: at least ~(101/41)^3 / 2 smaller), and small."""
    errs = []
    for N in (41, 101):
        prob = synthetic_problem(chaser, np.random.default_rng(510), N=N)
        g = initial_guess(prob, spin_inertia=40.0)
        errs.append(attitude_step_error(prob.t, g.w0, g.q0))
    assert errs[0] <= 1e-3
    assert errs[0] / errs[1] >= 0.5 * (100 / 40) ** 3


# --------------------------------------------------------------------------- a solved paper maneuver
@pytest.fixture(scope="module")
def solved():
    """solve_maneuver on the paper scenario (3 deg/s, seed 0, N1 = N2 = 41), capturing Step 2's own
    problem and result on the way (a wrapper around the solver entry point, nothing changed)."""
    sc = with_overrides(load_scenario(), {"target.rate_deg_s": 3.0, "maneuver.seed": 0, "guidance.step1.nodes": 41,
                                          "guidance.step2.nodes": 41, "verify.forward_simulation": False})
    result, seen = solve_capturing(sc)
    return sc, result, seen


def test_solved_maneuver_is_feasible(solved):
    sc, result, seen = solved
    assert result.summary.status == "feasible", result.summary.message
    assert seen["res"].status == "optimal"
    assert seen["res"].iterations >= 2


def test_initial_guess_of_the_paper_problem(solved):
    _, _, seen = solved
    check_guess(seen["prob"], initial_guess(seen["prob"], seen["spin_inertia"]))


def check_problem2(prob, res, q_norm_tol=2e-3):
    """Every constraint of Problem 2 on a returned Step 2 solution (q_norm_tol: |q| - 1 of the linearised chain)."""
    tr = res.trajectory
    dt = np.diff(prob.t)
    ubar = np.hstack([tr.w0, tr.u_m])
    # eq. 64 and 67
    np.testing.assert_allclose(ubar[1:], ubar[:-1] + dt[:, None] * tr.a[:-1], atol=1e-8)
    np.testing.assert_allclose(tr.theta[1:], tr.theta[:-1] + dt[:, None] * tr.u_m[:-1]
                               + 0.5 * dt[:, None] ** 2 * tr.a[:-1, 3:], atol=1e-8)
    # joint limits (eq. 76) on the joints that have them (Joint_1 is continuous)
    lim = ~prob.continuous
    assert not lim[0] and lim[1:].all()
    assert np.all(tr.theta[:, lim] <= prob.joint_max[lim] + 1e-7)
    assert np.all(tr.theta[:, lim] >= prob.joint_min[lim] - 1e-7)
    # torque limits (eq. 77-78) on the returned (exact-dynamics) torques and on the held control rows
    assert np.all(np.abs(tr.tau[:, 3:]) <= prob.tau_max * (1 + 1e-6))
    assert np.all(np.linalg.norm(tr.tau[:, :3], axis=1) <= prob.n0_max * (1 + 1e-6))
    _, _, rows = res.controls
    assert np.all(np.abs(rows[:, 3:]) <= prob.tau_max * (1 + 1e-6))
    assert np.all(np.linalg.norm(rows[:, :3], axis=1) <= prob.n0_max * (1 + 1e-6))
    assert prob.tau_max.tolist() == [1.0, 1.0, 1.0] and prob.n0_max == 1.0  # Table 1
    # initial state: at rest, stowed, the scenario's initial attitude
    np.testing.assert_allclose(ubar[0], 0.0, atol=1e-9)
    np.testing.assert_allclose(tr.theta[0], prob.theta_init, atol=1e-9)
    same_attitude(tr.q0[0], prob.q_init, 1e-9)
    # entry conditions of the pre-set period (eq. 79-82)
    np.testing.assert_allclose(tr.theta[-1], prob.theta_ps, atol=1e-8)
    np.testing.assert_allclose(tr.u_m[-1], 0.0, atol=1e-8)
    np.testing.assert_allclose(tr.w0[-1], prob.w_ps, atol=1e-8)
    same_attitude(tr.q0[-1], prob.q_ps, 1e-6)
    # the attitude follows the rates (eq. 70-74 without the linearisation): the SCP stops at a 2 % cost
    # change, so the linearised quaternion step leaves a residual, but a small one (< 1e-3 rad per step)
    assert attitude_step_error(prob.t, tr.w0, tr.q0) <= 5e-4
    assert res.quaternion_norm_error <= q_norm_tol  # linearised unit-norm (eq. 74): |q| within 0.2 % of 1


def test_step2_trajectory_satisfies_problem_2(solved):
    _, _, seen = solved
    check_problem2(seen["prob"], seen["res"])


def solve_capturing(sc):
    seen = {}
    real = pipeline.solve_reconfiguration

    def spy(model, prob, cfg, backend, facets=32, spin_inertia=None):
        res = real(model, prob, cfg, backend, facets, spin_inertia)
        seen.update(model=model, prob=prob, cfg=cfg, res=res, spin_inertia=spin_inertia)
        return res

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(pipeline, "solve_reconfiguration", spy)
        result = solve_maneuver(sc)
    return result, seen


def test_infeasible_first_subproblem_is_resolved_by_widening_the_base_rate_trust_region():
    """6 deg/s, t_f = 80 s: around the initial guess the paper's 0.5 deg/s w0 trust region admits no torque-feasible
    motion, so with it fixed Step 2 is declared infeasible at iteration 1. Widened on infeasibility (Table 1 only
    bounds rho_w0 from below) the same maneuver converges, and the solution meets every constraint of Problem 2."""
    base = {"target.rate_deg_s": 6.0, "maneuver.sample": 6, "maneuver.t_f": 80.0, "guidance.step1.nodes": 41,
            "guidance.step2.nodes": 41, "verify.forward_simulation": False,
            "guidance.step1.keepout": "nodes"}  # the case was found with Step 1's keep-out at the nodes only
    fixed = solve_maneuver(with_overrides(load_scenario(), {**base, "guidance.step2.rho_omega_max_deg_s": 0.5}))
    assert fixed.summary.status == "infeasible" and fixed.summary.failed_step == "step2"
    assert "iteration 1" in fixed.summary.message
    assert fixed.summary.steps.step2.trust_region_widenings == 0
    result, seen = solve_capturing(with_overrides(load_scenario(), base))
    assert result.summary.status == "feasible", result.summary.message
    res = seen["res"]
    assert res.trust_region_widenings >= 1 and res.rho_omega_final > 0.5
    assert res.rho_omega_final <= seen["cfg"].rho_omega_max_deg_s
    # a 4x wider w0 ball allows longer linearisation steps: the unit norm of eq. 74 drifts to ~0.2 %
    check_problem2(seen["prob"], res, q_norm_tol=5e-3)


def test_step2_torques_produce_the_planned_accelerations(solved):
    """The returned torques are the exact-dynamics ones: applied to the full multibody model (ABA) at each
    interval's midpoint state with Step 1's interval-mean force they give the planned accelerations."""
    sc, result, seen = solved
    prob, res, model = seen["prob"], seen["res"], seen["model"]
    tr = res.trajectory
    data = model.new_data()
    qn = tr.q0 / np.linalg.norm(tr.q0, axis=1, keepdims=True)
    for k in range(len(prob.t) - 1):
        qm = qn[k] + qn[k + 1]
        qm /= np.linalg.norm(qm)
        th = 0.5 * (tr.theta[k] + tr.theta[k + 1])
        ub = 0.5 * (np.concatenate([tr.w0[k], tr.u_m[k]]) + np.concatenate([tr.w0[k + 1], tr.u_m[k + 1]]))
        s = ChaserState(np.zeros(3), qm, th, np.concatenate([np.zeros(3), ub]))
        dx = forward_rhs(model, data, state_vector(s), prob.f0[k], tr.tau[k, :3], tr.tau[k, 3:])
        a_pin = dx[7 + model.n :]
        a_full = np.concatenate([cv.quat_to_matrix(qm) @ a_pin[3:6], a_pin[6:]])
        np.testing.assert_allclose(a_full, tr.a[k], atol=1e-9 * max(1.0, np.abs(tr.a).max()))
