"""The chaser's dynamics in the CoM frame C (Sec. 4.2, eq. 54-59), shared by the guidance and its checks.

In C (origin at the chaser CoM, axes inertial) the chaser's linear momentum is zero, so the base
translation can be eliminated from eq. 59 exactly: with ``u_bar = [w0; u_m]`` (eq. 60),

    tau_bar = H_bar a + c_bar + K f0,   H_bar = H_uu - H_ur H_rr^-1 H_ru,
    c_bar = c_u - H_ur H_rr^-1 c_r,    K = H_ur H_rr^-1 - [[l x]; 0],

where ``a = du_bar/dt``, ``H_ur H_rr^-1 f0 = J_c^T f0`` is the inertial force of eq. 57-58 and ``l`` the
base CoM lever (``f0`` acts at the base CoM). The convective terms do not depend on ``r0_dot``
(Galilean invariance), so they are evaluated at ``r0_dot = 0``.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from . import conventions as cv
from .chaser import ChaserModel, lower_triangle

Array = NDArray[np.float64]


def _transforms(R: Array, n: int) -> Array:
    """Batched velocity transforms T = blkdiag(R^T, R^T, I) [N x (6+n) x (6+n)] (see conventions)."""
    N = R.shape[0]
    T = np.zeros((N, 6 + n, 6 + n))
    Rt = np.swapaxes(R, 1, 2)
    T[:, :3, :3] = Rt
    T[:, 3:6, 3:6] = Rt
    T[:, 6:, 6:] = np.eye(n)
    return T


def reduced_terms_batch(model: ChaserModel, data: object, q0: Array, theta: Array, ubar: Array,
                        accel_force: tuple[Array, Array] | None = None
                        ) -> tuple[Array, Array, Array, tuple[Array, Array] | None]:
    """Batched :func:`reduced_terms` over N states: (H_bar [N x m x m], c_bar [N x m], K [N x m x 3], derivs).

    Pinocchio (CRBA, nonLinearEffects, RNEA derivatives) per state; every conversion to the paper's
    coordinates (:mod:`capdet_mc.model.conventions`: ``H = T^T M T``, ``C u = T^T nle`` at r0_dot = 0,
    ``d(C u)/du = T^T dnle/dv T``) and the CoM-frame reduction are vectorised.

    With ``accel_force = (a [N x m], f0 [N x 3])`` (inertial), derivs = (B_u, B_theta): the analytic
    derivatives of ``tau_bar = H_bar a + c_bar + K f0`` in u_bar [N x m x m] and theta [N x m x n] at fixed
    attitude, a and f0. The reduction is the full inverse dynamics ``tau = RNEA(q, u, [a_r; a])`` with the
    CoM acceleration ``a_r`` that the linear rows fix (``H_rr a_r + H_ru a + c_r = f0``), so
    ``d tau_bar / dx = D_u - H_ur H_rr^-1 D_r`` with ``D = d RNEA / dx`` at that ``a_r`` (the lever of f0
    about the base origin is attitude-only). At r0_dot = 0 the paper's accelerations map to Pinocchio's
    by the same T as the velocities (the frame-rate terms vanish).
    """
    pm = model.pin_model
    n = model.n
    N = len(q0)
    qn = q0 / np.linalg.norm(q0, axis=1, keepdims=True)
    R = cv.quat_to_matrix(qn)
    T = _transforms(R, n)
    u = np.concatenate([np.zeros((N, 3)), ubar], axis=1)
    v = np.einsum("nij,nj->ni", T, u)
    cfg = np.concatenate([np.zeros((N, 3)), qn, theta], axis=1)
    M = np.empty((N, 6 + n, 6 + n))
    nle = np.empty((N, 6 + n))
    for k in range(N):
        M[k] = pin.crba(pm, data, cfg[k])
        nle[k] = pin.nonLinearEffects(pm, data, cfg[k], v[k])
    il = lower_triangle(6 + n)
    M[:, il[0], il[1]] = M[:, il[1], il[0]]
    Tt = np.swapaxes(T, 1, 2)
    H = Tt @ M @ T
    c = np.einsum("nij,nj->ni", Tt, nle)
    G = H[:, 3:, :3] / H[:, :1, :1]  # H_rr = m_c I3 in the paper's coordinates
    Hbar = H[:, 3:, 3:] - G @ H[:, :3, 3:]
    cbar = c[:, 3:] - np.einsum("nij,nj->ni", G, c[:, :3])
    lever = np.einsum("nij,j->ni", R, model.base_lever_body)
    K = G.copy()
    K[:, :3, :] -= _skew_batch(lever)
    if accel_force is None:
        return Hbar, cbar, K, None
    a, f0 = accel_force
    a_r = (f0 - np.einsum("nij,nj->ni", H[:, :3, 3:], a) - c[:, :3]) / H[:, :1, 0]
    acc = np.einsum("nij,nj->ni", T, np.concatenate([a_r, a], axis=1))
    dq = np.empty((N, 6 + n, n))
    dv = np.empty((N, 6 + n, 6 + n))
    for k in range(N):
        d_q, d_v, _ = pin.computeRNEADerivatives(pm, data, cfg[k], v[k], acc[k])
        dq[k] = d_q[:, 6:]
        dv[k] = d_v
    Cu = Tt @ dv @ T
    Dq = Tt @ dq
    B_u = Cu[:, 3:, 3:] - G @ Cu[:, :3, 3:]
    B_th = Dq[:, 3:, :] - G @ Dq[:, :3, :]
    return Hbar, cbar, K, (B_u, B_th)


def _skew_batch(a: Array) -> Array:
    S = np.zeros(a.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -a[..., 2], a[..., 1]
    S[..., 1, 0], S[..., 1, 2] = a[..., 2], -a[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -a[..., 1], a[..., 0]
    return S


def reduced_terms(model: ChaserModel, data: object, q0: Array, theta: Array, ubar: Array) -> tuple[Array, Array, Array]:
    """(H_bar, c_bar, K) with ``tau_bar = H_bar a + c_bar + K f0``: the CoM-frame dynamics of eq. 59.

    H_bar [(3+n) x (3+n)], c_bar [3+n], K [(3+n) x 3] (``K f0`` is the inertial force ``J_c^T f0`` of
    eq. 57-58, plus the moment of f0 about the base CoM). Inertial, u_bar = [w0; u_m].
    """
    Hbar, cbar, K, _ = reduced_terms_batch(model, data, np.asarray(q0, float)[None], np.asarray(theta, float)[None],
                                           np.asarray(ubar, float)[None])
    return Hbar[0], cbar[0], K[0]


def reduced_dynamics(model: ChaserModel, data: object, q0: Array, theta: Array, ubar: Array,
                     f0: Array) -> tuple[Array, Array]:
    """(H_bar, b_bar) with tau_bar = H_bar a + b_bar for the force f0 (see :func:`reduced_terms`)."""
    Hbar, cbar, K = reduced_terms(model, data, q0, theta, ubar)
    return Hbar, cbar + K @ f0
