"""One conic formulation, three backends (capdet_mc.guidance.conic) against scipy and analytic answers.

Test problems are stated twice: once in the module's standard form (``A z + s = b``, ``s`` in
zero x non-negative x second-order cones) and once directly for scipy's SLSQP or by hand.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.optimize import minimize

from capdet_mc.guidance.conic import Builder, Structure, inscribed_directions, make_subproblem

BACKENDS = ["clarabel", "osqp", "ipopt"]


def projection_problem(c, a, beta, x3, radius=1.0):
    """min 1/2 |x - c|^2  s.t.  x_3 = x3 (zero cone), a.x <= beta (non-negative), |x| <= radius (SOC).

    Returns (Structure, A_values, b, q, const) with cost = module cost + const.
    """
    B = Builder(3)
    vals, b = [], []
    r = B.add_rows(1)  # zero: x_3 + s = x3
    B.block([r], [2])
    vals.append([1.0])
    b.append([x3])
    n_zero = B.n_rows
    r = B.add_rows(1)  # non-negative: a.x + s = beta, s >= 0
    B.block([r] * 3, [0, 1, 2])
    vals.append(list(a))
    b.append([beta])
    n_nonneg = B.n_rows - n_zero
    r = B.add_rows(4)  # SOC: s = (radius, x) = b - A x  with A = [0; -I]
    B.block(r + 1 + np.arange(3), np.arange(3))
    vals.append([-1.0, -1.0, -1.0])
    b.append([radius, 0.0, 0.0, 0.0])
    A_pat, perm = B.pattern()
    P = sp.triu(sp.eye(3)).tocsc()
    st = Structure(3, P, A_pat, perm, n_zero, n_nonneg, [4])
    return st, np.concatenate([np.asarray(v, float) for v in vals]), np.concatenate(b), -np.asarray(c, float), 0.5 * c @ c


def slsqp_projection(c, a, beta, x3, radius=1.0):
    cons = [{"type": "eq", "fun": lambda x: x[2] - x3, "jac": lambda x: np.array([0.0, 0.0, 1.0])},
            {"type": "ineq", "fun": lambda x: beta - a @ x, "jac": lambda x: -a},
            {"type": "ineq", "fun": lambda x: radius**2 - x @ x, "jac": lambda x: -2 * x}]
    res = minimize(lambda x: 0.5 * np.sum((x - c) ** 2), np.array([0.0, 0.0, x3]), jac=lambda x: x - c,
                   constraints=cons, method="SLSQP", options={"ftol": 1e-12, "maxiter": 500})
    assert res.success, res.message
    return res.x


CASES = [  # (c, a, beta, x3): ball and half-space both active, only the ball, only the plane, neither
    (np.array([2.0, 1.0, 0.5]), np.array([1.0, 1.0, 0.0]), 0.5, 0.2),
    (np.array([3.0, -1.0, 0.0]), np.array([-1.0, 0.0, 0.0]), 0.5, 0.2),
    (np.array([0.3, 0.1, -0.4]), np.array([1.0, 0.0, 0.0]), 0.1, -0.3),
    (np.array([0.1, -0.2, 0.0]), np.array([0.0, 1.0, 0.0]), 0.5, 0.3),
]


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("case", range(len(CASES)))
def test_socp_agrees_with_slsqp(backend, case):
    c, a, beta, x3 = CASES[case]
    st, vals, b, q, const = projection_problem(c, a, beta, x3)
    sub = make_subproblem(st, backend)
    out = sub.solve(vals, b, q)
    ref = slsqp_projection(c, a, beta, x3)
    assert out.status == "optimal"
    ref_cost = 0.5 * np.sum((ref - c) ** 2)
    x = out.z
    assert out.cost + const == pytest.approx(0.5 * np.sum((x - c) ** 2), abs=1e-9)  # cost = 1/2 z'Pz + q'z
    # every backend is feasible for the TRUE cone (osqp's polyhedron is inscribed)
    assert np.linalg.norm(x) <= 1.0 + 1e-6
    assert a @ x <= beta + 1e-6
    assert x[2] == pytest.approx(x3, abs=1e-6)
    if backend == "osqp":
        # conservative inner approximation: never better than the exact optimum, within 1 - cos(gamma) of it
        _, cosg = inscribed_directions(sub.facets)
        assert out.cost + const >= ref_cost - 1e-7
        np.testing.assert_allclose(x, ref, atol=2.5 * (1 - cosg))
    else:
        # interior-point tolerances (gap 1e-8) bound the cost error at ~1e-8; the point error of a
        # strictly convex projection scales like its square root
        np.testing.assert_allclose(x, ref, atol=2e-5)
        assert out.cost + const == pytest.approx(ref_cost, abs=1e-7)


@pytest.mark.parametrize("backend", BACKENDS)
def test_qp_with_analytic_answer(backend):
    """min 1/2 |x|^2 - c.x s.t. sum(x) = 1, x >= 0: the Euclidean projection of c on the simplex.

    c = (0.9, 0.4, -0.6): the projection is (0.75, 0.25, 0) (shift by (0.9 + 0.4 - 1) / 2 = 0.15).
    """
    c = np.array([0.9, 0.4, -0.6])
    B = Builder(3)
    r = B.add_rows(1)
    B.block([r] * 3, [0, 1, 2])
    r = B.add_rows(3)
    B.block(r + np.arange(3), np.arange(3))
    A_pat, perm = B.pattern()
    st = Structure(3, sp.triu(sp.eye(3)).tocsc(), A_pat, perm, 1, 3, [])
    vals = np.array([1.0, 1.0, 1.0, -1.0, -1.0, -1.0])
    out = make_subproblem(st, backend).solve(vals, np.array([1.0, 0.0, 0.0, 0.0]), -c)
    assert out.status == "optimal"
    np.testing.assert_allclose(out.z, [0.75, 0.25, 0.0], atol=1e-6)


@pytest.mark.parametrize("backend", BACKENDS)
def test_linear_objective_on_the_ball(backend):
    """min e.x s.t. |x| <= 1: exact answer -1 at x = -e. osqp's inscribed polyhedron contains the ball of
    radius cos(gamma) and lies inside the unit ball, so its value is in [-1, -cos(gamma)] (the stated
    conservatism)."""
    rng = np.random.default_rng(3)
    for _ in range(5):
        e = rng.normal(size=3)
        e /= np.linalg.norm(e)
        B = Builder(3)
        r = B.add_rows(4)
        B.block(r + 1 + np.arange(3), np.arange(3))
        A_pat, perm = B.pattern()
        # a tiny quadratic term keeps every backend's problem strictly convex (OSQP needs P or bounds)
        st = Structure(3, sp.triu(1e-9 * sp.eye(3)).tocsc(), A_pat, perm, 0, 0, [4])
        sub = make_subproblem(st, backend)
        out = sub.solve(-np.ones(3), np.array([1.0, 0, 0, 0]), e)
        assert out.status == "optimal"
        val = e @ out.z
        assert np.linalg.norm(out.z) <= 1 + 1e-6
        if backend == "osqp":
            d, cosg = inscribed_directions(sub.facets)
            assert np.max(d @ out.z) <= cosg + 1e-6  # on the polyhedron it was given
            assert -1 - 1e-6 <= val <= -cosg + 1e-6
        else:
            assert val == pytest.approx(-1.0, abs=1e-6)


def test_infeasible_problem_is_detected_by_clarabel():
    """x_3 = 2 and |x| <= 1 cannot both hold."""
    st, vals, b, q, _ = projection_problem(np.zeros(3), np.array([1.0, 0, 0]), 5.0, 2.0)
    out = make_subproblem(st, "clarabel").solve(vals, b, q)
    assert out.status == "infeasible"
    assert out.z is None and out.cost == np.inf
    assert "Infeasible" in out.detail
    for backend in ("osqp", "ipopt"):  # the others must at least not claim a solution
        assert make_subproblem(st, backend).solve(vals, b, q).status != "optimal"


@pytest.mark.parametrize("backend", BACKENDS)
def test_update_equals_a_fresh_subproblem(backend):
    """Solve, then change b, A values and q on the same object: the same answer as a fresh build."""
    c1, a1, beta1, x31 = CASES[0]
    c2, a2, beta2, x32 = np.array([-1.5, 2.0, 0.3]), np.array([0.5, -1.0, 0.2]), 0.3, -0.1
    st, vals1, b1, q1, _ = projection_problem(c1, a1, beta1, x31)
    _, vals2, b2, q2, _ = projection_problem(c2, a2, beta2, x32)
    sub = make_subproblem(st, backend)
    first = sub.solve(vals1, b1, q1)
    second_b = sub.solve(vals1, b2, q1)  # b only
    second = sub.solve(vals2, b2, q2)  # everything
    tol = 1e-6 if backend == "osqp" else 1e-8
    fresh_b = make_subproblem(st, backend).solve(vals1, b2, q1)
    fresh = make_subproblem(st, backend).solve(vals2, b2, q2)
    assert first.status == second.status == second_b.status == fresh.status == fresh_b.status == "optimal"
    np.testing.assert_allclose(second_b.z, fresh_b.z, atol=tol)
    np.testing.assert_allclose(second.z, fresh.z, atol=tol)
    assert second.cost == pytest.approx(fresh.cost, abs=tol)
    # and the updated answer is the right one
    if backend != "osqp":
        np.testing.assert_allclose(second.z, slsqp_projection(c2, a2, beta2, x32), atol=2e-5)
        np.testing.assert_allclose(second_b.z, slsqp_projection(c1, a1, beta2, x32), atol=2e-5)


# --------------------------------------------------------------------------- osqp's inscribed polyhedron
@pytest.mark.parametrize("count", [16, 32, 64, 128])
def test_inscribed_directions_cover_the_sphere(count):
    """max_i d_i.x >= cos(gamma) for every unit x (dense random directions), and the bound is tight."""
    d, cosg = inscribed_directions(count)
    assert d.shape == (count, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-12)
    rng = np.random.default_rng(count)
    worst = np.inf
    for _ in range(10):
        x = rng.normal(size=(40000, 3))
        x /= np.linalg.norm(x, axis=1, keepdims=True)
        worst = min(worst, float(np.min(np.max(x @ d.T, axis=1))))
    assert worst >= cosg - 1e-12
    assert worst - cosg <= 0.05 * (1 - cosg)  # not a loose bound: random directions nearly reach it
    # the give-away stated in capdet_mc.guidance.conic: 22 % (16 facets), 5.8 % (64)
    assert 1 - cosg == pytest.approx({16: 0.22, 32: 0.114, 64: 0.058, 128: 1 - cosg}[count], abs=0.006)


def test_inscribed_polyhedron_implies_the_true_cone():
    """Any (t, y) with d_i.y <= t cos(gamma) for all i has |y| <= t: random points on the polyhedron's boundary."""
    d, cosg = inscribed_directions(32)
    rng = np.random.default_rng(4)
    y = rng.normal(size=(20000, 3))
    t = np.max(y @ d.T, axis=1) / cosg  # the smallest t the polyhedron allows
    assert np.all(np.linalg.norm(y, axis=1) <= t * (1 + 1e-12))


def test_osqp_solutions_never_violate_the_true_cone():
    """Random cone-constrained problems pushed against the boundary: osqp's answers satisfy |y| <= t."""
    rng = np.random.default_rng(5)
    for _ in range(20):
        c = rng.normal(size=3) * 3
        radius = rng.uniform(0.5, 2.0)
        st, vals, b, q, _ = projection_problem(c, np.array([1.0, 0, 0]), 10.0, rng.uniform(-0.3, 0.3) * radius, radius)
        out = make_subproblem(st, "osqp").solve(vals, b, q)
        assert out.status == "optimal"
        assert np.linalg.norm(out.z) <= radius + 1e-6


def test_clarabel_fast_path_that_falls_short_is_repeated_with_clarabels_defaults(monkeypatch):
    """A fast-path solve that ends short of 'Solved' (here: an iteration cap of 2) is solved again with
    Clarabel's own defaults, giving the same answer as SLSQP; the fast path is restored afterwards."""
    import capdet_mc.guidance.conic as conic

    c, a, beta, x3 = CASES[0]
    st, vals, b, q, const = projection_problem(c, a, beta, x3)
    monkeypatch.setitem(conic.CLARABEL_SETTINGS, "max_iter", 2)
    sub = make_subproblem(st, "clarabel")
    out = sub.solve(vals, b, q)
    assert out.status == "optimal" and out.detail == "Solved"
    np.testing.assert_allclose(out.z, slsqp_projection(c, a, beta, x3), atol=1e-6)
    assert sub._solver.get_settings().max_iter == 2  # back on the fast path for the next solve
