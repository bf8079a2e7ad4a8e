"""The tracking check's lean pieces against the general formulations they replace for speed.

* the fixed-step integrator's right-hand side (``_HeldRk4.rhs``, hand-unrolled around Pinocchio's ABA) against
  :func:`capdet_mc.model.dynamics.forward_rhs`, with and without the orbital field, on and off the unit quaternion;
* the computed-torque law (``_law_torque``: RNEA at the commanded accelerations + CRBA's coupling rows) against the
  explicit CoM-frame reduction of eq. 59, ``tau_bar = H_bar a_cmd + c_bar + K f0``
  (:func:`capdet_mc.model.comframe.reduced_terms`), with ``a_cmd = a_ref + kd (u_ref - u) + kp e``.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import random_quat

from capdet_mc.model import conventions as cv
from capdet_mc.model.comframe import reduced_terms
from capdet_mc.model.dynamics import forward_rhs, state_vector
from capdet_mc.verification.orbit import OrbitField
from capdet_mc.verification.simulate import _HeldRk4, _law_torque


@pytest.mark.parametrize("with_orbit", [False, True])
def test_lean_rhs_is_forward_rhs(chaser, random_state, rng, with_orbit):
    orbit = OrbitField(0.05, np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]), 0.01) if with_orbit else None
    rk = _HeldRk4(chaser, orbit)
    data = chaser.new_data()
    for _ in range(5):
        x = state_vector(random_state(speed=0.5))
        f0, n0, tm = rng.normal(size=3), rng.normal(size=3), rng.normal(size=chaser.n)
        t = float(rng.uniform(0.0, 90.0))
        field = orbit.field(t) if orbit is not None else None
        np.testing.assert_allclose(
            rk.rhs(t, x, tuple(f0), tuple(n0), tm), forward_rhs(chaser, data, x, f0, n0, tm, field), rtol=1e-10, atol=1e-10
        )
        # off the unit sphere (RK4's stages): the same dynamics of the normalised attitude; the quaternion rate is
        # 1/2 [w; 0] (x) q of the quaternion as given (linear in q), forward_rhs's of its normalisation
        x[3:7] *= 1.3
        lean, ref = rk.rhs(t, x, tuple(f0), tuple(n0), tm), forward_rhs(chaser, data, x, f0, n0, tm, field)
        rows = np.r_[0:3, 7 : len(x)]
        np.testing.assert_allclose(lean[rows], ref[rows], rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(lean[3:7], 1.3 * ref[3:7], rtol=1e-10, atol=1e-10)


def test_law_torque_is_the_com_frame_reduction(chaser, random_state, rng):
    data = chaser.new_data()
    n = chaser.n
    kp, kd = 1.0, 2.0
    for _ in range(5):
        s = random_state(speed=0.5)
        x = state_vector(s)
        q_r, w_r = random_quat(rng), rng.normal(size=3)
        th_r, um_r, a_r = rng.normal(size=n), rng.normal(size=n), rng.normal(size=3 + n)
        f0 = rng.normal(size=3)
        dq = cv.quat_mul(q_r, cv.quat_conj(s.q0))
        dq = -dq if dq[3] < 0 else dq
        e = np.concatenate([2.0 * dq[:3], th_r - s.theta])
        de = np.concatenate([w_r, um_r]) - s.u[3:]
        Hb, cb, K = reduced_terms(chaser, data, s.q0, s.theta, s.u[3:])
        ref = Hb @ (a_r + kd * de + kp * e) + cb + K @ f0
        lean = _law_torque(chaser, data, x, q_r, w_r, th_r, um_r, a_r, f0, kp, kd)
        np.testing.assert_allclose(lean, ref, rtol=1e-9, atol=1e-9)
