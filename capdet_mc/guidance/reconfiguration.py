"""Step 2: internal re-configuration (Sec. 4.2, Problem 2).

N2 uniform nodes over [0, t_ps]. Per node the variables are ``u_bar = [w0; u_m]`` (eq. 60),
``theta_m``, ``q0`` (xyzw) and the controls ``tau_bar = [n0; tau_m]``.

* Propagation (eq. 64-69): ``u_bar[n+1] = u_bar[n] + dt a[n]`` is solved for the generalised
  accelerations, ``a[n] = (u_bar[n+1] - u_bar[n]) / dt`` (the last node's is the pre-set's), which
  are substituted everywhere; eq. 67 then reads ``theta[n+1] = theta[n] + dt (u_m[n] + u_m[n+1]) / 2``.
  This is the paper's transcription with the acceleration variables eliminated (same solutions,
  a smaller convex problem: about 20 % faster here).
* Quaternion step (eq. 70-74): ``q[n+1] = exp(w_mid dt/2) (x) q[n]`` linearised about the
  reference, ``w_mid = (w[n] + w[n+1]) / 2``.
* Dynamics (eq. 59, 75), imposed at each interval's midpoint state (second-order accurate for the
  held torque; the last node carries the pre-set's entry torque), in the exact CoM-frame form
  ``tau_bar = H_bar a + c_bar + K f0`` of :mod:`capdet_mc.model.comframe`. Eq. 75 linearises about the
  reference (previous iterate) in accelerations and velocities; we also linearise in joint angles
  (analytic, RNEA derivatives) and attitude (analytic), since the attitude is free to move far between
  iterations and frozen inertial-frame inertias make the SCP cycle. The exact-dynamics residual of
  the returned trajectory is reported.
* Limits: joint angles (eq. 76, continuous joints have none), joint torques (eq. 77),
  ``|n0| <= n0_max`` as a second-order cone (eq. 78).
* Entry conditions of the pre-set period (eq. 79-82). Eq. 81 is imposed as
  ``vec(q_ps^* (x) q[N2]) = 0``: three equations, linear in ``q``, equivalent to eq. 81 for unit
  quaternions but well-posed for the linearised chain (four equations on a 3-D tangent space are
  inconsistent whenever the linearised quaternion leaves the unit sphere). The acceleration at the
  last node is the pre-set's initial acceleration, so the cost's last torque is the physical one.
* Trust regions (eq. 61-62): L1 balls per node on theta_m and w0 around the reference, written exactly
  as their 2^d facets (no auxiliary variables). Table 1 fixes rho_theta = 0.5 deg and bounds
  rho_w0 >= 0.5 deg/s: a subproblem that is infeasible is solved again with the w0 ball widened
  (x ``rho_growth`` up to ``rho_omega_max_deg_s``) before Step 2 is declared infeasible, since at
  iteration 1 the ball sits around the initial guess, which may need more base torque than exists.
* Cost (eq. 63): the integral of ``tau^T W2 tau``. The torque of node n is *held* on
  [t_n, t_n+1) (the transcription holds the acceleration constant there), so the integral is exactly
  ``sum_n tau[n]^T W2 tau[n] dt`` (eq. 63 is the trapezoidal rule of the same integral for torques
  that vary linearly between nodes, which the constant-acceleration transcription does not produce).

Initial guess (Sec. 4.2): an eigenaxis rotation of the base (blended to the entry rate) and a
straight joint-space path, both with smooth time scaling and discretely consistent with the
propagation, so the first convex problem is built around a trajectory that meets every boundary
condition.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from ..config import Step2Config
from ..model import conventions as cv
from ..model.chaser import ChaserModel
from ..model.comframe import reduced_dynamics, reduced_terms, reduced_terms_batch  # noqa: F401 (re-exported)
from .conic import Builder, SCPResult, Structure, make_subproblem

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ReconfigurationProblem:
    """Data of Problem 2. t [N2] nodes; f0 [N2 x 3]: Step 1's force averaged over each interval (last row:
    the force at t_ps), inertial; f_knots [K+1], f_values [K x 3]: Step 1's zero-order-hold force itself.

    Boundary values: q_init [4], theta_init [n] (at rest); q_ps [4], w_ps [3], theta_ps [n],
    a_ps [3+n] (pre-set entry, eq. 79-82). Limits: joint_min/max [n], continuous [n] mask,
    tau_max [n], n0_max.
    """

    t: Array
    f0: Array
    q_init: Array
    theta_init: Array
    q_ps: Array
    w_ps: Array
    theta_ps: Array
    a_ps: Array
    joint_min: Array
    joint_max: Array
    continuous: NDArray[np.bool_]
    tau_max: Array
    n0_max: float
    f_knots: Array | None = None
    f_values: Array | None = None


@dataclass
class Trajectory2:
    """Step 2 trajectory at the nodes: w0 [N x 3], u_m [N x n], theta [N x n], q0 [N x 4],
    a [N x (3+n)], tau_bar [N x (3+n)] = [n0; tau_m]. Inertial, q0 xyzw."""

    w0: Array
    u_m: Array
    theta: Array
    q0: Array
    a: Array
    tau: Array


@dataclass
class ReconfigurationResult(SCPResult):
    """Step 2's SCP outcome (see SCPResult) with the trajectory, the exact-dynamics residual (N m), the
    held controls (t_rows, interval index, tau_rows; see exact_controls) and the quaternion norm error."""

    trajectory: Trajectory2 | None = None
    dynamics_residual: float | None = None
    controls: tuple[Array, Array, Array] | None = None
    quaternion_norm_error: float | None = None
    trust_region_widenings: int = 0
    rho_omega_final: float | None = None


def linearize_batch(model: ChaserModel, data: object, q0: Array, theta: Array, ubar: Array, a: Array,
                    f0: Array) -> tuple[Array, Array, Array, Array, Array]:
    """Batched :func:`linearized_dynamics` over N reference states ([N x ...] arrays)."""
    N, m = ubar.shape
    Hbar, cbar, K, derivs = reduced_terms_batch(model, data, q0, theta, ubar, accel_force=(a, f0))
    assert derivs is not None
    B_u, B_th = derivs
    tau = np.einsum("nij,nj->ni", Hbar, a) + cbar + np.einsum("nij,nj->ni", K, f0)
    B_phi = np.empty((N, m, 3))
    for j in range(3):
        e = np.zeros(3)
        e[j] = 1.0
        Ej = np.zeros((N, m))
        Eu = np.zeros((N, m))
        Ea = np.zeros((N, m))
        Ej[:, :3] = np.cross(e, tau[:, :3])
        Eu[:, :3] = np.cross(e, ubar[:, :3])
        Ea[:, :3] = np.cross(e, a[:, :3])
        B_phi[:, :, j] = (Ej - np.einsum("nij,nj->ni", B_u, Eu) - np.einsum("nij,nj->ni", Hbar, Ea)
                          - np.einsum("nij,nj->ni", K, np.cross(e, f0)))
    qn = q0 / np.linalg.norm(q0, axis=1, keepdims=True)
    B_q = B_phi @ (2.0 * cv.quat_right_matrix(cv.quat_conj(qn))[:, :3, :])
    return tau, Hbar, B_u, B_th, B_q


def linearized_dynamics(model: ChaserModel, data: object, q0: Array, theta: Array, ubar: Array, a: Array,
                        f0: Array) -> tuple[Array, Array, Array, Array, Array]:
    """tau_bar at the reference and its derivatives: (tau, H_bar, B_u, B_theta, B_q).

    ``tau ~ tau_ref + H_bar (a - a_ref) + B_u (u - u_ref) + B_theta (theta - theta_ref) + B_q (q - q_ref)``.

    * B_u, B_theta: analytic, from Pinocchio's RNEA derivatives at the CoM acceleration that the reduction
      implies (see :func:`capdet_mc.model.comframe.reduced_terms_batch`).
    * B_q: analytic, by equivariance: rotating the whole chaser by a small inertial ``dphi`` with inertial
      u_bar, a, f0 held gives ``tau(dphi) = P tau_0(P^T u, P^T a, dR^T f0)``, ``P = blkdiag(dR, I)``, so
      ``d tau / d phi_j = E_j tau - B_u E_j u - H_bar E_j a - K (e_j x f0)``; and
      ``dphi = 2 vec(dq (x) q^*)`` maps it to the quaternion components.
    """
    out = linearize_batch(model, data, np.asarray(q0, float)[None], np.asarray(theta, float)[None],
                          np.asarray(ubar, float)[None], np.asarray(a, float)[None], np.asarray(f0, float)[None])
    return tuple(x[0] for x in out)  # type: ignore[return-value]


def _smoothstep(tau: Array) -> tuple[Array, Array]:
    """Cubic 0 -> 1 with zero end slopes, and its derivative (per unit tau); tau clipped to [0, 1]."""
    tau = np.clip(tau, 0.0, 1.0)
    return 3 * tau**2 - 2 * tau**3, 6 * tau * (1 - tau)


def initial_guess(prob: ReconfigurationProblem, spin_inertia: float | None = None) -> Trajectory2:
    """Initial guess of Sec. 4.2: straight joint-space path and an eigenaxis base rotation.

    Joints: ``theta_init -> theta_ps`` along a straight line with a smooth (cubic) time scaling,
    integrated with the transcription's own rule so eq. 67 holds exactly. Base: the eigenaxis
    rotation that brings ``q_init`` to the attitude needed at t_ps is done first, in the body frame;
    the base is then spun up to the entry rate ``w_ps`` about a fixed axis over the last ``T_b``
    seconds, ``T_b`` sized so the guess needs at most about half the base torque
    (``spin_inertia`` * |w_ps| / n0_max). The attitude path is the exact composition
    ``q(t) = q_spin(t) (x) q_eig(t)``-like closed form ``q_a(t) (x) delta(t)``; its rate is analytic,
    so every boundary condition (eq. 79-82) holds at the guess.
    """
    t = prob.t
    dt = np.diff(t)
    T = t[-1] - t[0]
    tau = (t - t[0]) / T
    s, ds = _smoothstep(tau)
    ds = ds / T

    def integrate_rates(rate: Array) -> Array:
        return np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * dt)])

    unit = integrate_rates(ds)[-1]
    u_m = np.outer(ds / unit, prob.theta_ps - prob.theta_init)
    theta = prob.theta_init + np.vstack([integrate_rates(u_m[:, i]) for i in range(u_m.shape[1])]).T
    # spin-up about the fixed axis of w_ps over the last T_b seconds
    w_ps_norm = float(np.linalg.norm(prob.w_ps))
    inertia = spin_inertia if spin_inertia is not None else 50.0
    T_b = float(np.clip(3.0 * inertia * w_ps_norm / prob.n0_max, 0.3 * T, 0.7 * T))
    tb = (t - (t[-1] - T_b)) / T_b
    beta, _ = _smoothstep(tb)
    # B(t) = int beta dt over the ramp (closed form of the cubic): T_b (tb^3 - tb^4 / 2) for tb in [0, 1]
    tbc = np.clip(tb, 0.0, 1.0)
    B = T_b * (tbc**3 - 0.5 * tbc**4)
    q_a = cv.quat_mul(cv.quat_exp(0.5 * B[:, None] * prob.w_ps[None, :]), prob.q_init[None, :])
    # body-frame eigenaxis correction over the first T - T_b seconds
    q_a_end = q_a[-1]
    delta_end = cv.quat_mul(cv.quat_conj(q_a_end), prob.q_ps)
    if delta_end[3] < 0:
        delta_end = -delta_end
    psi = Rotation.from_quat(delta_end).as_rotvec()
    sc, dsc = _smoothstep((t - t[0]) / (T - T_b))
    dsc = dsc / (T - T_b)
    delta = cv.quat_exp(0.5 * sc[:, None] * psi[None, :])
    q = cv.quat_mul(q_a, delta)
    R_a = cv.quat_to_matrix(q_a)
    w = beta[:, None] * prob.w_ps[None, :] + np.einsum("kij,j->ki", R_a, psi) * dsc[:, None]
    w[0] = 0.0
    w[-1] = prob.w_ps
    ubar = np.hstack([w, u_m])
    a = np.zeros_like(ubar)
    a[:-1] = np.diff(ubar, axis=0) / dt[:, None]
    a[-1] = prob.a_ps
    return Trajectory2(w, u_m, theta, q, a, np.zeros_like(ubar))


class _Layout:
    """Variable indices of Problem 2 for N nodes and n joints."""

    def __init__(self, N: int, n: int) -> None:
        m = 3 + n
        self.N, self.n, self.m = N, n, m
        off = 0

        def take(width: int) -> Array:
            nonlocal off
            idx = off + np.arange(N * width).reshape(N, width)
            off += N * width
            return idx

        self.U = take(m)
        self.TH = take(n)
        self.Q = take(4)
        self.TAU = take(m)
        self.size = off


class _Problem2:
    """Structure of Problem 2, built once per maneuver; numbers updated per SCP iteration."""

    def __init__(self, prob: ReconfigurationProblem, cfg: Step2Config, backend: str, facets: int) -> None:
        N = len(prob.t)
        n = len(prob.theta_init)
        L = _Layout(N, n)
        self.L = L
        self.prob = prob
        self.f_dyn = prob.f0
        m = L.m
        dt = np.diff(prob.t)
        self.dt = dt
        B = Builder(L.size)
        vals: list[Array] = []
        K = N - 1
        rhs: list[tuple[Array, Array | float]] = []  # (rows, values) of b, filled once the row count is known

        def rows_of(count: int, width: int) -> Array:
            return B.add_rows(count * width) + np.arange(count * width).reshape(count, width)

        def eye(rows: Array, cols: Array, value: float | Array, rhs_value: Array | float) -> None:
            B.block(rows, cols)
            vals.append(np.broadcast_to(np.asarray(value, float), np.shape(rows)).ravel().copy())
            rhs.append((rows, rhs_value))

        def dense(rows: Array, cols: Array, value: Array | float = 0.0) -> Array:
            idx = B.dense(rows, cols)
            vals.append(np.broadcast_to(np.asarray(value, float), idx.shape).ravel().copy())
            return idx

        # ---------------- zero cone
        eye(rows_of(1, m)[0], L.U[0], 1.0, 0.0)
        eye(rows_of(1, n)[0], L.TH[0], 1.0, prob.theta_init)
        eye(rows_of(1, 4)[0], L.Q[0], 1.0, prob.q_init)
        # eq. 64 is solved for the accelerations, a[k] = (u[k+1] - u[k]) / dt, which are substituted
        # (the last node's is the pre-set's entry acceleration); eq. 67 then reads
        # theta[k+1] = theta[k] + dt (u_m[k] + u_m[k+1]) / 2
        r = rows_of(K, n)
        half_dt = -0.5 * dt[:, None] * np.ones(n)
        eye(r, L.TH[1:], 1.0, 0.0)
        eye(r, L.TH[:-1], -1.0, 0.0)
        eye(r, L.U[:-1, 3:], half_dt, 0.0)
        eye(r, L.U[1:, 3:], half_dt, 0.0)
        # eq. 74 (values per iteration)
        self.q_rows_arr = rows_of(K, 4)
        eye(self.q_rows_arr, L.Q[1:], 1.0, 0.0)
        self.iq = [dense(self.q_rows_arr, L.Q[:-1]), dense(self.q_rows_arr, L.U[:-1, :3]),
                   dense(self.q_rows_arr, L.U[1:, :3])]
        # eq. 75 (values per iteration), at interval midpoints: tau[k] is held on [t_k, t_k+1) and
        # produces the interval's constant acceleration a[k] at the midpoint state (second order);
        # the last node carries the pre-set's entry torque.
        self.d_rows_arr = rows_of(N, m)
        eye(self.d_rows_arr, L.TAU, 1.0, 0.0)
        mid = self.d_rows_arr[:-1]
        self.id_mid = [dense(mid, X[:-1]) for X in (L.U, L.TH, L.Q)] + [dense(mid, X[1:]) for X in (L.U, L.TH, L.Q)]
        self.id_last = [dense(self.d_rows_arr[-1], X[-1]) for X in (L.U, L.TH, L.Q)]
        # eq. 79-82 and the entry acceleration
        eye(rows_of(1, n)[0], L.TH[N - 1], 1.0, prob.theta_ps)
        eye(rows_of(1, n)[0], L.U[N - 1, 3:], 1.0, 0.0)
        eye(rows_of(1, 3)[0], L.U[N - 1, :3], 1.0, prob.w_ps)
        dense(rows_of(1, 3)[0], L.Q[N - 1], cv.quat_left_matrix(cv.quat_conj(prob.q_ps))[:3].ravel())
        n_zero = B.n_rows

        # ---------------- non-negative cone
        lim = np.where(~prob.continuous)[0]
        if len(lim):  # eq. 76, per node: upper then lower limits
            r = rows_of(N, 2 * len(lim))
            eye(r[:, : len(lim)], L.TH[:, lim], 1.0, prob.joint_max[lim])
            eye(r[:, len(lim) :], L.TH[:, lim], -1.0, -prob.joint_min[lim])
        r = rows_of(N, 2 * n)  # eq. 77
        eye(r[:, :n], L.TAU[:, 3:], 1.0, prob.tau_max)
        eye(r[:, n:], L.TAU[:, 3:], -1.0, prob.tau_max)
        rho_th = np.deg2rad(cfg.rho_theta_deg)
        rho_w = np.deg2rad(cfg.rho_omega_deg_s)
        # eq. 61-62: the L1 ball |x - x_ref|_1 <= rho as its 2^d facets sigma . (x - x_ref) <= rho,
        # sigma in {-1, 1}^d (exact, no auxiliary variables); per node the joint facets, then the base's
        self.signs_th = np.array(np.meshgrid(*[[-1.0, 1.0]] * n)).reshape(n, -1).T
        self.signs_w = np.array(np.meshgrid(*[[-1.0, 1.0]] * 3)).reshape(3, -1).T
        r = rows_of(N, len(self.signs_th) + len(self.signs_w))
        self.tr_th_arr, self.tr_w_arr = r[:, : len(self.signs_th)], r[:, len(self.signs_th) :]
        dense(self.tr_th_arr, L.TH, np.tile(self.signs_th.ravel(), (N, 1)))
        dense(self.tr_w_arr, L.U[:, :3], np.tile(self.signs_w.ravel(), (N, 1)))
        rhs += [(self.tr_th_arr, rho_th), (self.tr_w_arr, rho_w)]
        self.rho_th, self.rho_w = rho_th, rho_w
        n_nonneg = B.n_rows - n_zero
        # ---------------- second-order cones: |n0| <= n0_max (eq. 78)
        r = rows_of(N, 4)
        eye(r[:, 1:], L.TAU[:, :3], -1.0, 0.0)
        rhs.append((r[:, 0], prob.n0_max))
        A_pat, perm = B.pattern()
        b = np.zeros(B.n_rows)
        for rows, value in rhs:
            b[rows] = value
        # ---------------- cost (eq. 63)
        wts = np.concatenate([dt, [0.0]])  # held torque on each interval: exact integral of tau^T W2 tau
        pdiag = np.zeros(L.size)
        pdiag[L.TAU] = 2.0 * cfg.weight * wts[:, None]
        P = sp.triu(sp.diags(pdiag)).tocsc()
        self.values = np.concatenate(vals)
        self.b = b
        self.q = np.zeros(L.size)
        self.sub = make_subproblem(Structure(L.size, P, A_pat, perm, n_zero, n_nonneg, [4] * N), backend, facets)

    def update(self, model: ChaserModel, data: object, ref: Trajectory2) -> None:
        """Re-linearise about the reference trajectory (eq. 74, 75) and move the trust regions."""
        L, dt = self.L, self.dt
        qn = ref.q0 / np.linalg.norm(ref.q0, axis=1, keepdims=True)
        wm = 0.5 * (ref.w0[1:] + ref.w0[:-1])
        half = wm * dt[:, None] / 2
        E = cv.quat_exp(half)
        Lm = cv.quat_left_matrix(E)  # d(E (x) q)/dq
        G = np.einsum("kij,kjl->kil", cv.quat_right_matrix(qn[:-1]), cv.quat_exp_jacobian(half)) * (dt[:, None, None] / 2)
        K = L.N - 1
        self.values[self.iq[0]] = -Lm.reshape(K, -1)
        self.values[self.iq[1]] = -0.5 * G.reshape(K, -1)
        self.values[self.iq[2]] = -0.5 * G.reshape(K, -1)
        # q[k+1] - Lm q[k] - G w_mid = E (x) q_ref - Lm q_ref - G w_mid_ref = -G w_mid_ref
        self.b[self.q_rows_arr] = -np.einsum("kij,kj->ki", G, wm)
        q_ref, th_ref, u_ref = midpoint_states(ref)
        tau, Hbar, B_u, B_th, B_q = linearize_batch(model, data, q_ref, th_ref, u_ref, ref.a, self.f_dyn)
        rhs = (tau - np.einsum("nij,nj->ni", Hbar, ref.a) - np.einsum("nij,nj->ni", B_u, u_ref)
               - np.einsum("nij,nj->ni", B_th, th_ref) - np.einsum("nij,nj->ni", B_q, q_ref))
        rhs[-1] += Hbar[-1] @ self.prob.a_ps  # the last node's acceleration is a constant
        # intervals: a = (u[k+1] - u[k]) / dt, midpoint state = mean of the two nodes
        Hd = Hbar[:-1] / dt[:, None, None]
        blocks = (Hd - 0.5 * B_u[:-1], -0.5 * B_th[:-1], -0.5 * B_q[:-1], -Hd - 0.5 * B_u[:-1], -0.5 * B_th[:-1], -0.5 * B_q[:-1])
        for idx, blk in zip(self.id_mid, blocks, strict=True):
            self.values[idx] = blk.reshape(K, -1)
        for idx, blk in zip(self.id_last, (-B_u[-1], -B_th[-1], -B_q[-1]), strict=True):
            self.values[idx] = blk.ravel()
        # tau - H a - B (x - x_ref) = tau_ref - H a_ref, with x the (midpoint) state
        self.b[self.d_rows_arr] = rhs
        self.b[self.tr_th_arr] = self.rho_th + ref.theta @ self.signs_th.T
        self.b[self.tr_w_arr] = self.rho_w + ref.w0 @ self.signs_w.T

    def widen_omega(self, factor: float, cap: float) -> bool:
        """Widen the w0 trust region (eq. 62) by ``factor`` up to ``cap`` (rad/s); False when already at the cap."""
        if self.rho_w >= cap * (1 - 1e-12):
            return False
        new = min(self.rho_w * factor, cap)
        self.b[self.tr_w_arr] += new - self.rho_w  # b = rho + sigma . w_ref
        self.rho_w = new
        return True

    def unpack(self, z: Array) -> Trajectory2:
        L = self.L
        U = z[L.U]
        a = np.empty_like(U)
        a[:-1] = np.diff(U, axis=0) / self.dt[:, None]
        a[-1] = self.prob.a_ps
        return Trajectory2(U[:, :3].copy(), U[:, 3:].copy(), z[L.TH].copy(), z[L.Q].copy(), a, z[L.TAU].copy())


def midpoint_states(tr: Trajectory2) -> tuple[Array, Array, Array]:
    """(q0 [N x 4], theta [N x n], u_bar [N x (3+n)]) where the transcription imposes the dynamics: the
    midpoint of each interval (unit quaternion of the mean), then the last node itself."""
    qn = tr.q0 / np.linalg.norm(tr.q0, axis=1, keepdims=True)
    ubar = np.hstack([tr.w0, tr.u_m])
    q = np.vstack([qn[:-1] + qn[1:], qn[-1:]])
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    th = np.vstack([0.5 * (tr.theta[:-1] + tr.theta[1:]), tr.theta[-1:]])
    u = np.vstack([0.5 * (ubar[:-1] + ubar[1:]), ubar[-1:]])
    return q, th, u


def exact_controls(model: ChaserModel, data: object, prob: ReconfigurationProblem,
                   tr: Trajectory2) -> tuple[Array, tuple[Array, Array, Array]]:
    """Exact-dynamics torques for the planned motion.

    Returns (tau [N x (3+n)], (t_rows [R], k_rows [R], tau_rows [R x (3+n)])). ``tau[k]`` is what the
    exact dynamics need for a[k] at interval k's midpoint state with the interval-mean force (the
    transcription's own convention; last node at the node). The rows are the torques as *held*: the
    interval's torque changes only where Step 1's held force changes (at Step 1's knots), so there is a
    row at every Step 2 node before t_ps and at every Step 1 knot inside (0, t_ps); the last row is t_ps
    with the pre-set's entry torque. Each row's torque is held until the next row.
    """
    Hb, cb, K, _ = reduced_terms_batch(model, data, *midpoint_states(tr))
    base = np.einsum("nij,nj->ni", Hb, tr.a) + cb
    tau = base + np.einsum("nij,nj->ni", K, prob.f0)
    t = prob.t
    N = len(t)
    knots = prob.f_knots if prob.f_knots is not None else np.zeros(0)
    t_rows = np.unique(np.concatenate([t, knots[(knots > t[0]) & (knots < t[-1])]]))
    k_rows = np.clip(np.searchsorted(t, t_rows, side="right") - 1, 0, N - 1)
    f_rows = prob.f0[k_rows].copy()
    if prob.f_values is not None:
        held = k_rows < N - 1
        kk = np.clip(np.searchsorted(knots, t_rows, side="right") - 1, 0, len(prob.f_values) - 1)
        f_rows[held] = prob.f_values[kk[held]]
    tau_rows = base[k_rows] + np.einsum("rij,rj->ri", K[k_rows], f_rows)
    return tau, (t_rows, k_rows, tau_rows)


def _within_limits(prob: ReconfigurationProblem, tau: Array, rtol: float = 1e-6) -> bool:
    ok_joint = np.all(np.abs(tau[:, 3:]) <= prob.tau_max * (1 + rtol))
    ok_base = np.all(np.linalg.norm(tau[:, :3], axis=1) <= prob.n0_max * (1 + rtol))
    return bool(ok_joint and ok_base)


def solve_reconfiguration(model: ChaserModel, prob: ReconfigurationProblem, cfg: Step2Config, backend: str,
                          facets: int = 32, spin_inertia: float | None = None) -> ReconfigurationResult:
    """Solve Problem 2 by SCP; stop when |J_k - J_k-1| <= eps |J_k-1| (eq. 44)."""
    t0 = time.perf_counter()
    data = model.new_data()
    res = ReconfigurationResult(status="error", iterations=0)
    ref = initial_guess(prob, spin_inertia)
    p2 = _Problem2(prob, cfg, backend, facets)
    prev = None
    for k in range(1, cfg.max_iter + 1):
        p2.update(model, data, ref)
        out = p2.sub.solve(p2.values, p2.b, p2.q)
        # an infeasible subproblem may only be too tight a w0 trust region around a poor reference (the
        # first one is the initial guess): the same linearisation again with it widened (Table 1 gives
        # rho_w0 >= 0.5 deg/s), until feasible or at the cap; the widening is kept from then on
        while out.status == "infeasible" and p2.widen_omega(cfg.rho_growth, np.deg2rad(cfg.rho_omega_max_deg_s)):
            res.solver_time += out.solver_time
            res.trust_region_widenings += 1
            out = p2.sub.solve(p2.values, p2.b, p2.q)
        res.rho_omega_final = float(np.rad2deg(p2.rho_w))
        if not res.record(out, k, f"step 2 iteration {k}"):
            break
        ref = p2.unpack(out.z)
        res.trajectory = ref
        if prev is not None and abs(out.cost - prev) <= cfg.eps_rel * abs(prev):
            # converged (eq. 44). The returned torques are the exact-dynamics ones for the planned
            # motion; keep iterating while they would break a torque limit.
            tau_exact, rows = exact_controls(model, data, prob, ref)
            if _within_limits(prob, rows[2]):
                res.dynamics_residual = float(np.abs(tau_exact - ref.tau).max())
                ref.tau = tau_exact
                res.controls = rows
                res.status = "optimal"
                break
        prev = out.cost
    else:
        res.status = "not_converged"
        res.message = f"step 2: no convergence in {cfg.max_iter} iterations"
    if res.trajectory is not None:
        res.quaternion_norm_error = float(np.max(np.abs(np.linalg.norm(res.trajectory.q0, axis=1) - 1.0)))
    res.solve_time = time.perf_counter() - t0
    return res
