"""capdet_mc.model.target: torque-free rigid body (Euler's equations) and its random initial state.

References: conservation of inertial angular momentum and kinetic energy (torque-free motion),
the principal-axis spin solution, eq. 5 / eq. 9 / eq. 28 checked by finite differences, and the
statistics of Haar-uniform rotations.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import central_diff, random_quat
from scipy.spatial.transform import Rotation

from capdet_mc.config import TargetConfig
from capdet_mc.model import conventions as cv
from capdet_mc.model.target import TargetModel, TargetMotion, initial_state, random_initial_state

RATE = np.deg2rad(10.0)  # Table 1's largest tumbling rate


def test_table1_target(target):
    assert target.mass == 130.0
    assert np.allclose(target.inertia_body, np.diag([98.54, 54.84, 72.55]))
    assert np.allclose(target.grapple_point_body, [0, 0, 1.0]) and np.allclose(target.grapple_axis_body, [0, 0, 1.0])
    assert len(target.boxes) == 3


def test_momentum_and_energy_formulas(target, rng):
    """eq. 9 with the inertial inertia R I_body R^T, and E = 1/2 w . h (independent of frames)."""
    for _ in range(10):
        q, w = random_quat(rng), rng.normal(size=3)
        R = Rotation.from_quat(q).as_matrix()
        h = target.angular_momentum(q, w)
        assert np.allclose(h, (R @ target.inertia_body @ R.T) @ w, rtol=1e-13)
        assert target.kinetic_energy(q, w) == pytest.approx(0.5 * w @ h, rel=1e-13)


@pytest.fixture(scope="module")
def tumbling(target):
    q0 = Rotation.from_euler("zyx", [0.4, -1.1, 2.0]).as_quat()
    w0 = RATE * np.array([0.5, 0.6, -0.62]) / np.linalg.norm([0.5, 0.6, -0.62])  # far from any principal axis
    return TargetMotion.propagate(target, q0, w0, 300.0)


def test_torque_free_conservation(target, tumbling):
    t = np.linspace(0.0, 300.0, 301)
    q, w = tumbling.state(t)
    h0 = target.angular_momentum(tumbling.q_init, tumbling.w_init)
    e0 = target.kinetic_energy(tumbling.q_init, tumbling.w_init)
    assert np.allclose(q[0], tumbling.q_init / np.linalg.norm(tumbling.q_init)) and np.allclose(w[0], tumbling.w_init)
    for qk, wk in zip(q, w, strict=True):
        assert np.linalg.norm(target.angular_momentum(qk, wk) - h0) < 1e-9 * np.linalg.norm(h0)
        assert abs(target.kinetic_energy(qk, wk) - e0) < 1e-9 * e0
        assert abs(np.linalg.norm(qk) - 1.0) < 1e-12


def test_angular_velocity_not_constant(tumbling):
    """Asymmetric inertia (Table 1), not a principal axis: the inertial w vector wanders (polhode)."""
    t = np.linspace(0.0, 300.0, 301)
    _, w = tumbling.state(t)
    dev = np.max(np.linalg.norm(w - w[0], axis=1))
    assert dev > 0.2 * RATE
    assert np.ptp(np.linalg.norm(w, axis=1)) > 0.02 * RATE  # even |w| is not conserved


@pytest.mark.parametrize(("axis", "t_end"), [(0, 300.0), (1, 300.0), (2, 100.0)])
def test_principal_axis_spin_is_steady(target, rng, axis, t_end):
    """Spin about a principal axis: w constant, attitude a uniform rotation about it.

    z (72.55) is the intermediate axis: the steady spin is unstable (round-off grows like
    exp(0.05 t) at 10 deg/s), so it is checked over a shorter horizon.
    """
    q0 = random_quat(rng)
    R0 = Rotation.from_quat(q0).as_matrix()
    w0 = RATE * R0[:, axis]
    mot = TargetMotion.propagate(target, q0, w0, t_end)
    t = np.linspace(0.0, t_end, 31)
    q, w = mot.state(t)
    assert np.max(np.linalg.norm(w - w0, axis=1)) < 1e-9 * RATE
    for tk, qk in zip(t, q, strict=True):
        R_ref = Rotation.from_rotvec(w0 * tk).as_matrix() @ R0
        assert np.allclose(cv.quat_to_matrix(qk), R_ref, atol=1e-8)


def test_attitude_kinematics_eq5(tumbling):
    """dq/dt = 1/2 w (x) q with the *inertial* w returned by state() (eq. 5)."""
    for t0 in (1.0, 77.7, 250.0):
        dq = central_diff(lambda h, t0=t0: tumbling.state(t0 + h)[0], 1e-5)
        q, w = tumbling.state(t0)
        assert np.allclose(dq, 0.5 * cv.quat_mul(np.concatenate([w, [0.0]]), q), atol=1e-9)


def test_euler_equations(target, tumbling):
    """Inertial form of Euler's equations: d/dt(R I R^T w) = 0 and body form I wb_dot = -wb x I wb."""
    Ib = target.inertia_body
    for t0 in (3.0, 150.0):
        q, w = tumbling.state(t0)
        R = cv.quat_to_matrix(q)
        wb_dot = central_diff(lambda h, t0=t0: cv.quat_to_matrix(tumbling.state(t0 + h)[0]).T @ tumbling.state(t0 + h)[1], 1e-4)
        wb = R.T @ w
        assert np.allclose(Ib @ wb_dot, -np.cross(wb, Ib @ wb), atol=1e-9)


def test_state_vectorised_and_clipped(tumbling):
    t = np.array([0.0, 10.0, 20.5])
    q, w = tumbling.state(t)
    assert q.shape == (3, 4) and w.shape == (3, 3)
    for k, tk in enumerate(t):
        qk, wk = tumbling.state(float(tk))
        assert np.allclose(q[k], qk, atol=1e-15) and np.allclose(w[k], wk, atol=1e-15)


def test_grapple_velocity(target, tumbling):
    """eq. 28: r_g_dot = w x (r_g - r_r) with r_r = 0; equal to the finite difference of r_g(t)."""
    for t0 in (0.0 + 1e-3, 42.0, 299.0):
        r_g, v_g, axis = tumbling.grapple(t0)
        q, w = tumbling.state(t0)
        R = Rotation.from_quat(q).as_matrix()
        assert np.allclose(r_g, R @ target.grapple_point_body, atol=1e-14)
        assert np.allclose(v_g, np.cross(w, r_g), atol=1e-15)
        assert np.allclose(axis, R @ target.grapple_axis_body) and abs(np.linalg.norm(axis) - 1) < 1e-12
        fd = central_diff(lambda h, t0=t0: tumbling.grapple(t0 + h)[0], 1e-4)
        assert np.allclose(v_g, fd, atol=1e-9)


def test_grapple_axis_normalised():
    m = TargetModel.from_config(TargetConfig(grapple_axis=(0.0, 0.0, 3.0)))
    assert np.allclose(m.grapple_axis_body, [0.0, 0.0, 1.0])


# --------------------------------------------------------------------------- random initial state
def test_random_initial_state_deterministic():
    a = random_initial_state(7, 3, RATE)
    b = random_initial_state(7, 3, RATE)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    c = random_initial_state(7, 4, RATE)
    d = random_initial_state(8, 3, RATE)
    for other in (c, d):
        assert not np.allclose(a[0], other[0]) and not np.allclose(a[1], other[1])
    # |w| = rate and the direction does not depend on the rate (paired Monte Carlo cells)
    for rate in (0.0, 1e-3, RATE):
        q, w = random_initial_state(7, 3, rate)
        assert np.linalg.norm(w) == pytest.approx(rate, abs=1e-15)
        assert np.array_equal(q, a[0])
    assert np.allclose(random_initial_state(7, 3, 2 * RATE)[1], 2 * a[1], rtol=1e-15)


def test_random_initial_state_uniform():
    n = 2000
    Rs = np.empty((n, 3, 3))
    ds = np.empty((n, 3))
    for i in range(n):
        q, w = random_initial_state(0, i, 1.0)
        assert abs(np.linalg.norm(q) - 1.0) < 1e-12
        Rs[i] = cv.quat_to_matrix(q)
        ds[i] = w
    # Haar measure on SO(3): E[R] = 0, E[R_ij^2] = 1/3; uniform sphere: E[d] = 0, E[d d^T] = I/3.
    assert np.max(np.abs(Rs.mean(axis=0))) < 0.05
    assert np.allclose((Rs**2).mean(axis=0), 1.0 / 3.0, atol=0.04)
    assert np.max(np.abs(ds.mean(axis=0))) < 0.06
    assert np.allclose(ds.T @ ds / n, np.eye(3) / 3.0, atol=0.04)
    # trace of a Haar rotation: E[tr R] = 0, E[tr R ^ 2] = 1
    tr = np.trace(Rs, axis1=1, axis2=2)
    assert abs(tr.mean()) < 0.07 and abs((tr**2).mean() - 1.0) < 0.1
    # samples are not correlated with each other
    assert abs(np.mean(np.einsum("kij,kij->k", Rs[:-1], Rs[1:]))) < 0.1


def test_initial_state_from_config():
    q, w = initial_state(TargetConfig(rate_deg_s=10.0), 0, 5)
    q_ref, w_ref = random_initial_state(0, 5, RATE)
    assert np.allclose(q, q_ref) and np.allclose(w, w_ref)
    assert np.linalg.norm(w) == pytest.approx(RATE, rel=1e-14)
    cfg = TargetConfig(rate_deg_s=3.0, attitude=(0.0, 0.0, 2.0, 0.0), spin_axis=(0.0, 2.0, 0.0))
    q, w = initial_state(cfg, 0, 5)
    assert np.allclose(q, [0.0, 0.0, 1.0, 0.0]) and np.allclose(w, [0.0, np.deg2rad(3.0), 0.0])
