"""Step 1, the system-wide translation (Sec. 4.1, Problem 1), on the paper scenario.

The returned solution must satisfy every constraint of Problem 1, checked here independently:
the double integrator is re-propagated from the forces with the closed-form constant-force motion
(eq. 45-47), the force norm bound (eq. 50), the boundary conditions (initial rest, eq. 21 and 23),
the exact keep-out of the chaser sphere against the union of boxes at the rotating target's attitude
(eq. 51), and the cost (eq. 49). Optimality is checked against the closed-form minimum-energy
transfer of a double integrator (least-norm solution of the linear boundary conditions).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from capdet_mc.config import load_scenario, with_overrides
from capdet_mc.guidance.pipeline import build_chaser, choose_start, initial_chaser_state, step1_problem
from capdet_mc.guidance.preset import PresetProfile, preset_duration
from capdet_mc.guidance.terminal import TerminalGeometry
from capdet_mc.guidance.translation import solve_translation
from capdet_mc.model.chaser import wrap_to_range
from capdet_mc.model.keepout import union_signed_distance
from capdet_mc.model.target import Box, TargetModel, initial_state


def build_problem(rate_deg: float, nodes: int, seed: int = 0, sample: int = 0):
    """Problem 1 as the pipeline builds it (pipeline.step1_problem). Returns (scenario, problem, chaser, terminal)."""
    sc = with_overrides(load_scenario(), {"target.rate_deg_s": rate_deg, "guidance.step1.nodes": nodes,
                                          "maneuver.seed": seed, "maneuver.sample": sample})
    chaser, r_ko = build_chaser(sc)
    target = TargetModel.from_config(sc.target)
    q_init, w_init = initial_state(sc.target, seed, sample)
    data = chaser.new_data()
    s_init = initial_chaser_state(sc, chaser, data)
    theta_f = wrap_to_range(np.asarray(sc.chaser.grasp_joints, float), chaser, s_init.theta)
    geom = TerminalGeometry.build(chaser, data, theta_f)
    t_start, motion, term = choose_start(sc, chaser, data, target, geom, q_init, w_init, s_init.q0)
    m = sc.maneuver
    dt_ps = preset_duration(chaser, theta_f, term.u_m, m.max_preset)
    profile = PresetProfile(m.t_f - dt_ps, m.t_f, theta_f, term.u_m)
    prob = step1_problem(sc, chaser, data, r_ko, target, motion, t_start, s_init, term, profile)
    return sc, prob, chaser, term


@pytest.fixture(scope="module")
def paper41():
    sc, prob, chaser, term = build_problem(2.0, 41)
    res = solve_translation(prob, sc.guidance.step1, "clarabel", sc.guidance.polyhedron_facets)
    return sc, prob, chaser, term, res


def propagate(x0, f, t, mass):
    """Exact motion under a piecewise-constant force: r += v dt + f dt^2 / 2m, v += f dt / m."""
    r, v = [x0[:3]], [x0[3:]]
    for k in range(len(t) - 1):
        dt = t[k + 1] - t[k]
        a = f[k] / mass
        r.append(r[-1] + v[-1] * dt + 0.5 * a * dt * dt)
        v.append(v[-1] + a * dt)
    return np.array(r), np.array(v)


def min_energy_forces(x0, xf, t, mass):
    """Least-norm forces (uniform dt) that take x0 to xf in the double integrator: closed form via lstsq."""
    N = len(t)
    dt = t[1] - t[0]
    T = t[-1]
    # x_N = x_0 + [v0 T; 0] + sum_k M_k f_k with M_k = [dt (T - t_{k+1}) + dt^2/2; dt] / m (per axis)
    M = np.array([[(dt * (T - t[k + 1]) + 0.5 * dt * dt) / mass for k in range(N - 1)],
                  [dt / mass for _ in range(N - 1)]])
    rhs_r = xf[:3] - x0[:3] - x0[3:] * T
    rhs_v = xf[3:] - x0[3:]
    f = np.zeros((N - 1, 3))
    for ax in range(3):
        f[:, ax] = np.linalg.lstsq(M, np.array([rhs_r[ax], rhs_v[ax]]), rcond=None)[0]
    return f


# --------------------------------------------------------------------------- every constraint
def test_solution_satisfies_every_constraint(paper41):
    sc, prob, chaser, term, res = paper41
    assert res.status == "optimal"
    assert res.iterations >= 3  # the keep-out was needed: seed, hull, then the boxes
    mass = pin.computeTotalMass(chaser.pin_model)
    assert mass == pytest.approx(prob.mass, rel=1e-12)
    N = len(prob.t)
    assert res.r_c.shape == (N, 3) and res.f0.shape == (N - 1, 3)
    # dynamics (eq. 45-47) re-propagated from the forces alone
    r, v = propagate(prob.x_init, res.f0, prob.t, mass)
    np.testing.assert_allclose(res.r_c, r, atol=1e-8)
    np.testing.assert_allclose(res.v_c, v, atol=1e-10)
    # force bound (eq. 50)
    assert np.all(np.linalg.norm(res.f0, axis=1) <= sc.limits.force_max * (1 + 1e-6))
    # boundary conditions: initial rest at the initial CoM; eq. 21 and 23 at capture
    np.testing.assert_allclose(r[0], prob.x_init[:3], atol=1e-12)
    np.testing.assert_allclose(r[-1], term.r_c, atol=1e-8)
    np.testing.assert_allclose(v[-1], term.v_c, atol=1e-10)
    assert np.linalg.norm(r[0]) == pytest.approx(sc.chaser.initial_distance, abs=1e-9)  # Table 1: 10 m
    # exact keep-out (eq. 51) at nodes 2..N-1 against the union of boxes at the target's attitude
    margin = union_signed_distance(prob.target, r[1:-1], prob.R_r[1:-1]) - prob.radius[1:-1]
    assert margin.min() >= -1e-6
    assert res.min_keepout_margin == pytest.approx(margin.min(), abs=1e-6)
    # cost (eq. 49, W1 = I)
    dt = np.diff(prob.t)
    assert res.cost == pytest.approx(float(np.sum(np.sum(res.f0**2, axis=1) * dt)), rel=1e-9)
    assert res.cost_history[-1] == res.cost


def test_keepout_is_active_and_costs_energy(paper41):
    """The keep-out binds (a node sits on the sphere) and the cost is above the obstacle-free optimum."""
    sc, prob, chaser, term, res = paper41
    margin = union_signed_distance(prob.target, res.r_c[1:-1], prob.R_r[1:-1]) - prob.radius[1:-1]
    assert margin.min() <= 1e-3
    f_free = min_energy_forces(prob.x_init, prob.x_final, prob.t, prob.mass)
    free_cost = float(np.sum(np.sum(f_free**2, axis=1) * np.diff(prob.t)))
    assert res.cost >= free_cost * (1 + 1e-3)
    # the free transfer would have crossed the keep-out zone
    r_free, _ = propagate(prob.x_init, f_free, prob.t, prob.mass)
    assert np.min(union_signed_distance(prob.target, r_free[1:-1], prob.R_r[1:-1]) - prob.radius[1:-1]) < -0.1


def test_without_obstacle_the_solution_is_the_minimum_energy_transfer(paper41):
    """A target far away (a tiny box 1 km off): the seed clears the keep-out and must be the global
    least-energy transfer of the double integrator, which has a closed form."""
    sc, prob, chaser, term, _ = paper41
    far = TargetModel(prob.target.mass, prob.target.inertia_body, prob.target.grapple_point_body,
                      prob.target.grapple_axis_body, (Box(np.array([1000.0, 0, 0]), np.full(3, 0.1), np.eye(3)),))
    p = dataclasses.replace(prob, target=far)
    res = solve_translation(p, sc.guidance.step1, "clarabel")
    assert res.status == "optimal" and res.iterations == 1
    f_free = min_energy_forces(p.x_init, p.x_final, p.t, p.mass)
    np.testing.assert_allclose(res.f0, f_free, atol=1e-7)
    r, v = propagate(p.x_init, res.f0, p.t, p.mass)
    np.testing.assert_allclose(r[-1], p.x_final[:3], atol=1e-8)
    np.testing.assert_allclose(v[-1], p.x_final[3:], atol=1e-10)


def test_tiny_force_limit_is_infeasible(paper41):
    """0.05 N cannot move 105+25 kg by ~8 m in 90 s (at most a t^2 / 4 = 0.78 m): infeasible, not an error."""
    sc, prob, _, _, _ = paper41
    for backend in ("clarabel", "osqp", "ipopt"):
        res = solve_translation(dataclasses.replace(prob, force_max=0.05), sc.guidance.step1, backend)
        assert res.status == "infeasible", (backend, res.message)
        assert res.iterations == 1 and res.cost is None
        assert "iteration 1" in res.message


@pytest.mark.parametrize("nodes,rate", [(41, 2.0), (101, 5.0)])
def test_backends_agree(nodes, rate):
    """clarabel, osqp and ipopt: same status, costs within 1 %, each solution feasible (the default
    scenario is 101 nodes at 5 deg/s)."""
    sc, prob, chaser, term = build_problem(rate, nodes)
    out = {}
    for backend in ("clarabel", "osqp", "ipopt"):
        res = solve_translation(prob, sc.guidance.step1, backend, sc.guidance.polyhedron_facets)
        assert res.status == "optimal", (backend, res.message)
        r, v = propagate(prob.x_init, res.f0, prob.t, prob.mass)
        # osqp meets each equality row to ~1e-8 (tolerance 1e-4, polished); over 100 steps that adds up
        # to a few 1e-5 m in position. The interior-point backends are far tighter.
        tol = 1e-4 if backend == "osqp" else 1e-6
        np.testing.assert_allclose(res.r_c, r, atol=tol)
        np.testing.assert_allclose(r[-1], term.r_c, atol=tol)
        np.testing.assert_allclose(v[-1], term.v_c, atol=tol / 10)
        assert np.all(np.linalg.norm(res.f0, axis=1) <= sc.limits.force_max * (1 + 1e-6))
        margin = union_signed_distance(prob.target, r[1:-1], prob.R_r[1:-1]) - prob.radius[1:-1]
        assert margin.min() >= -tol, backend
        out[backend] = res.cost
    ref = out["clarabel"]
    for backend, cost in out.items():
        assert cost == pytest.approx(ref, rel=0.01), (backend, out)
