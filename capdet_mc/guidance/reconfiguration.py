"""Step 2: internal re-configuration (Sec. 4.2, Problem 2), by multiple shooting on the true flow.

N2 nodes over [t_0, t_ps]. Per node the state is ``u_bar = [w0; u_m]`` (eq. 60), ``theta_m`` and the base
attitude as a multiplicative error about the reference (the previous iterate), ``q0 = exp(dphi / 2) (x) q_ref``
(xyzw, inertial dphi), so every returned quaternion is unit to rounding. Per interval the controls
``tau_bar = [n0; tau_m]`` are **held** (the rows' semantics: a control holds until the next row) while Step 1's
zero-order-hold force acts at the base CoM.

* Dynamics (eq. 59, in place of eq. 64-75): the node after an interval is the exact CoM-frame multibody flow
  (:func:`capdet_mc.model.comframe.held_flow`: Pinocchio's ABA, classical RK4 with a step boundary at every Step 1
  knot so the force is constant on each step, at least ``rk4_steps`` steps, none longer than ``rk4_max_step``
  nor turning the base by more than ``rk4_max_rotation_deg``) from the node before under the held torque.
  Each iteration evaluates that flow exactly from the reference and linearises it,
  ``x[k+1] = Phi~ + Phi (x[k] - x~[k]) + Gamma (tau[k] - tau~[k])`` in ``x = [dphi; theta; u_bar]``, by
  fourth-order Magnus on the variational equations at the interval's two Gauss points (analytic ABA
  derivatives, :func:`capdet_mc.model.comframe.forward_batch`). A fixed point of the SCP therefore meets the
  *true* flow whatever the linearisation's accuracy: the base rows carry the exact angular-momentum balance
  ``h_c[k+1] - h_c[k] = n0 dt + (int (c_base - r_c) dt) x f0``, the joint rows their generalised-momentum
  balance and the attitude its exact kinematics. The sparsity is built once; iterations update numbers only
  (step counts included: they change the flow, not the convex problem).
* Limits: joint torques (eq. 77) and ``|n0| <= n0_max`` as a second-order cone (eq. 78) on the held torques, so
  they hold at every instant; optionally ``|w0| <= base_rate_max`` at every node (second-order cone).
* Joint limits (eq. 76; continuous joints have none) at and between the nodes, on the true path: with
  ``a_bar = (u[k+1] - u[k]) / dt`` the interval's mean joint acceleration and ``nu`` a bound on the true
  acceleration's deviation from it (the spread over the reference's RK stages, times ``joint_path_safety``),
  ``theta(t) <= theta[k] + u[k] t + (a_bar + nu) t^2 / 2`` on the interval, a quadratic in the hull of its
  Bernstein points ``theta[k]``, ``theta[k] + u[k] dt / 2`` and ``theta[k] + (u[k] + u[k+1]) dt / 2 + nu dt^2 / 2``
  (the last also bounds node k+1; the first and last nodes are fixed): two linear rows per limit and interval.
* Entry conditions of the pre-set period (eq. 79-82); eq. 81 is ``dphi[N2] = log(q_ps (x) q_ref[N2]^*)``.
* Start: ``theta_init``, ``q_init`` and ``u_bar_init`` (zero by default; a re-plan starts moving).
* Trust regions (eq. 61-62): L1 balls per node on theta_m and w0 around the reference, as their 2^d facets.
  Table 1 fixes rho_theta = 0.5 deg and bounds rho_w0 >= 0.5 deg/s: a subproblem that is infeasible (or that the
  solver fails on) is solved again with the w0 ball widened (x ``rho_growth`` up to ``rho_omega_max_deg_s``);
  every following iteration shrinks it back by the same factor, and no plan is accepted on a widened ball.
* Cost (eq. 63): the integral of ``tau^T W2 tau``, exact for held torques: ``sum_k tau[k]^T W2 tau[k] dt[k]``.
* Convergence (:func:`solve_reconfiguration`): eq. 44 (``eps_rel``) with the last subproblem at the nominal
  trust region; then "polishing": both trust regions shrink by ``polish_factor`` per iteration (the
  linearisation error falls with the square of the step; usually one subproblem) until the true flow from every
  node under its torque lands on the next node within ``defect_tol`` (max norm over rad and rad/s), RK4's own
  error (estimated with halved steps) included. A plan whose own linearisation has not converged is not a
  plan: otherwise ``not_converged`` with the reason.

Initial guess (Sec. 4.2): an eigenaxis rotation of the base (blended to the entry rate) and a straight
joint-space path, both with smooth time scaling (plus the decay of a non-zero initial rate), meeting every
boundary condition; its torques are the inverse dynamics at each interval's midpoint.

The result reports the accumulated angular-momentum residual of its rows, ``sum_j |h_j+1 - h_j - (n0_j dt_j +
(int (c_base - r_c) dt) x f0_j)|`` (N m s, and relative to max |h_c|), the lever integrated along the true flow;
the files alone reproduce it (tests).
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
from ..model.comframe import HeldFlow, held_flow, momentum_batch, reduced_terms_batch
from ..model.dynamics import zoh
from .conic import Builder, SCPResult, Structure, make_subproblem

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ReconfigurationProblem:
    """Data of Problem 2. t [N2] node times (s, increasing), inertial throughout.

    Start (node 0): q_init [4], theta_init [n], and the generalised velocity w_init [3] / u_init [n] (None: at
    rest). Pre-set entry (node N2, eq. 79-82): q_ps [4], w_ps [3], theta_ps [n] (and u_m = 0). Limits:
    joint_min/max [n], continuous [n] mask, tau_max [n], n0_max, base_rate_max (rad/s, None: none).
    Force: Step 1's zero-order hold, f_values[i] on [f_knots[i], f_knots[i+1]) (None: no force).
    """

    t: Array
    q_init: Array
    theta_init: Array
    q_ps: Array
    w_ps: Array
    theta_ps: Array
    joint_min: Array
    joint_max: Array
    continuous: NDArray[np.bool_]
    tau_max: Array
    n0_max: float
    f_knots: Array | None = None
    f_values: Array | None = None
    w_init: Array | None = None
    u_init: Array | None = None
    base_rate_max: float | None = None

    @property
    def ubar_init(self) -> Array:
        n = len(self.theta_init)
        w = np.zeros(3) if self.w_init is None else np.asarray(self.w_init, float)
        u = np.zeros(n) if self.u_init is None else np.asarray(self.u_init, float)
        return np.concatenate([w, u])

    def force(self, t: Array) -> Array:
        """Step 1's force at times t [k], inertial [k x 3]."""
        if self.f_knots is None or self.f_values is None:
            return np.zeros((len(t), 3))
        return zoh(self.f_knots, self.f_values, t)


@dataclass
class Trajectory2:
    """Step 2 trajectory at the nodes: w0 [N x 3], u_m [N x n], theta [N x n], q0 [N x 4] (unit, xyzw), and the
    held torques tau [(N-1) x (3+n)] = [n0; tau_m] of each interval. Inertial."""

    w0: Array
    u_m: Array
    theta: Array
    q0: Array
    tau: Array

    @property
    def ubar(self) -> Array:
        return np.hstack([self.w0, self.u_m])


@dataclass
class Rows2:
    """Step 2's rows: every node and every Step 1 knot inside an interval. t [R]; q0 [R x 4], theta [R x n],
    ubar [R x (3+n)] the state (a knot's from the flow of its interval's node); tau [R x (3+n)] the torque held
    from the row to the next (the last row, t_ps, has none: NaN); node [R] the interval of each row."""

    t: Array
    q0: Array
    theta: Array
    ubar: Array
    tau: Array
    node: Array


@dataclass
class ReconfigurationResult(SCPResult):
    """Step 2's SCP outcome (see SCPResult) with the trajectory and its rows.

    dynamics_residual: the largest defect of the returned nodes against the true flow of the interval before
    (max norm over attitude rad, joint angles rad, rates rad/s); momentum_residual (N m s) and
    momentum_residual_rel (of max |h_c|): the accumulated angular-momentum residual over the rows
    (:func:`plan_rows`); quaternion_norm_error: largest | |q0| - 1 |; trust_region_widenings and rho_omega_final
    (deg/s, of the last subproblem)."""

    trajectory: Trajectory2 | None = None
    rows: Rows2 | None = None
    dynamics_residual: float | None = None
    momentum_residual: float | None = None
    momentum_residual_rel: float | None = None
    quaternion_norm_error: float | None = None
    trust_region_widenings: int = 0
    rho_omega_final: float | None = None


# --------------------------------------------------------------------------- time grid of the flow
@dataclass(frozen=True)
class StepGrid:
    """RK4 steps of every interval: h [K x M] (s), f [K x M x 3] (the held force of each step), start [K x M] step
    start times, knot [K x M] whether a step starts at a Step 1 knot (a row)."""

    h: Array
    f: Array
    start: Array
    knot: NDArray[np.bool_]


class StepLayout:
    """The fixed pieces of every interval between which RK4 steps are laid (:func:`step_grid`): boundaries at every
    Step 1 knot inside an interval, so the force is constant on each step. Built once per problem; :meth:`grid`
    lays a given number of steps (numbers only)."""

    def __init__(self, prob: ReconfigurationProblem, max_step: float = np.inf) -> None:
        t = prob.t
        knots = prob.f_knots if prob.f_knots is not None else np.zeros(0)
        K = len(t) - 1
        rows = []
        for a, b in zip(t[:-1], t[1:], strict=True):
            inner = knots[(knots > a + 1e-9) & (knots < b - 1e-9)]
            rows.append([(float(a), False)] + [(float(x), True) for x in inner] + [(float(b), False)])
        P = max(len(r) for r in rows) - 1
        edges = np.repeat(t[1:, None], P + 1, axis=1).astype(float)
        self.knot = np.zeros((K, P), dtype=bool)
        for k, r in enumerate(rows):
            edges[k, : len(r)] = [x[0] for x in r]
            self.knot[k, : len(r) - 1] = [x[1] for x in r[:-1]]
        self.prob, self.K, self.P = prob, K, P
        self.start = edges[:, :-1]
        self.length = np.diff(edges, axis=1)
        self.valid = self.length > 0
        self.base = np.where(self.valid, np.maximum(1, np.ceil(self.length / max_step - 1e-9)), 0).astype(int)

    def grid(self, steps: int | Array) -> StepGrid:
        """At least ``steps[k]`` (or ``steps``) steps in interval k: the extra steps go one at a time to the piece whose
        steps are longest (equal steps within a piece); intervals of fewer steps than the most are padded with
        zero-length steps at their end."""
        K, P = self.K, self.P
        want = np.broadcast_to(np.asarray(steps, dtype=int), (K,))
        c = self.base.copy()
        need = want - c.sum(axis=1)
        while np.any(need > 0):
            r = np.nonzero(need > 0)[0]
            per = np.where(self.valid[r], self.length[r] / np.maximum(c[r], 1), -np.inf)
            c[r, np.argmax(per, axis=1)] += 1
            need[r] -= 1
        total = c.sum(axis=1)
        M = int(total.max())
        flat = c.ravel()
        interval = np.repeat(np.repeat(np.arange(K), P), flat)
        piece_first = np.concatenate([[0], np.cumsum(flat)[:-1]])  # index of each piece's first step (global)
        within = np.arange(flat.sum()) - np.repeat(piece_first, flat)  # step index inside its piece
        step_h = np.repeat(np.where(flat > 0, self.length.ravel() / np.maximum(flat, 1), 0.0), flat)
        step_start = np.repeat(self.start.ravel(), flat) + within * step_h
        first_of_interval = np.concatenate([[0], np.cumsum(total)[:-1]])
        col = np.arange(flat.sum()) - first_of_interval[interval]
        h = np.zeros((K, M))
        start = np.repeat(self.prob.t[1:, None], M, axis=1).astype(float)
        knot = np.zeros((K, M), dtype=bool)
        h[interval, col] = step_h
        start[interval, col] = step_start
        knot[interval, col] = np.repeat(self.knot.ravel(), flat) & (within == 0)
        f = self.prob.force((start + 0.5 * h).ravel()).reshape(K, M, 3)
        return StepGrid(h, f, start, knot)


def step_grid(prob: ReconfigurationProblem, steps: int | Array, max_step: float = np.inf) -> StepGrid:
    """RK4 steps of every interval (:class:`StepLayout`): step boundaries at every Step 1 knot inside it, at least
    ``steps[k]`` steps and none longer than ``max_step`` (s)."""
    return StepLayout(prob, max_step).grid(steps)


def steps_needed(prob: ReconfigurationProblem, tr: Trajectory2, cfg: Step2Config) -> Array:
    """RK4 steps per interval for a trajectory [K]: at least ``rk4_steps``, and enough that the base turns by at most
    ``rk4_max_rotation_deg`` per step at the larger node rate of the interval."""
    w = np.linalg.norm(tr.w0, axis=1)
    turn = np.maximum(w[:-1], w[1:]) * np.diff(prob.t)
    return np.maximum(cfg.rk4_steps, np.ceil(turn / np.deg2rad(cfg.rk4_max_rotation_deg) - 1e-9).astype(int))


# --------------------------------------------------------------------------- initial guess
def _smoothstep(tau: Array) -> tuple[Array, Array]:
    """Cubic 0 -> 1 with zero end slopes, and its derivative (per unit tau); tau clipped to [0, 1]."""
    tau = np.clip(tau, 0.0, 1.0)
    return 3 * tau**2 - 2 * tau**3, 6 * tau * (1 - tau)


def _decay(t: Array, T_d: float) -> tuple[Array, Array]:
    """(1 - smoothstep(t / T_d), its integral from 0): a rate factor decaying from 1 to 0 over [0, T_d]."""
    x = np.clip(t / T_d, 0.0, 1.0)
    s, _ = _smoothstep(x)
    return 1.0 - s, np.minimum(t, T_d) - T_d * (x**3 - 0.5 * x**4)


def initial_guess(prob: ReconfigurationProblem, spin_inertia: float | None = None) -> Trajectory2:
    """Initial guess of Sec. 4.2: straight joint-space path and an eigenaxis base rotation (tau left zero).

    Joints: ``theta_init -> theta_ps`` along a straight line with a smooth (cubic) time scaling; a non-zero
    initial rate ``u_init`` decays smoothly over the first ``T_d`` seconds, its displacement taken out of the
    line. Base: ``q(t) = q_b(t) (x) q_a(t) (x) delta(t)``: ``q_b`` the decay of the initial rate ``w_init`` about its
    fixed axis over ``[0, T_d]``, ``q_a`` a spin-up about the fixed axis ``R_b(T)^T w_ps`` over the last ``T_b``
    seconds (``T_b`` sized so the guess needs at most about half the base torque, ``spin_inertia`` |w_ps| / n0_max),
    and ``delta`` the body-frame eigenaxis rotation that brings the composition to ``q_ps`` over ``[0, T - T_b]``
    (``T_d = T - T_b``). Rates are analytic, so every boundary condition (start, eq. 79-82) holds.
    """
    t = prob.t
    T = t[-1] - t[0]
    tt = t - t[0]
    s, ds = _smoothstep(tt / T)
    ds = ds / T
    w_ps_norm = float(np.linalg.norm(prob.w_ps))
    inertia = spin_inertia if spin_inertia is not None else 50.0
    T_b = float(np.clip(3.0 * inertia * w_ps_norm / prob.n0_max, 0.3 * T, 0.7 * T))
    T_d = T - T_b
    g, G = _decay(tt, T_d)
    ub0 = prob.ubar_init
    w_i, u_i = ub0[:3], ub0[3:]
    chord = prob.theta_ps - prob.theta_init - u_i * G[-1]
    theta = prob.theta_init + np.outer(G, u_i) + np.outer(s, chord)
    u_m = np.outer(g, u_i) + np.outer(ds, chord)
    q_b = cv.quat_exp(0.5 * G[:, None] * w_i[None, :])
    Rb_T = cv.quat_to_matrix(q_b[-1])
    w_a = Rb_T.T @ prob.w_ps
    tb = (tt - (T - T_b)) / T_b
    beta, _ = _smoothstep(tb)
    tbc = np.clip(tb, 0.0, 1.0)
    B = T_b * (tbc**3 - 0.5 * tbc**4)  # int beta dt (closed form of the cubic)
    q_a = cv.quat_mul(cv.quat_exp(0.5 * B[:, None] * w_a[None, :]), prob.q_init[None, :])
    qba = cv.quat_mul(q_b, q_a)
    delta_end = cv.quat_mul(cv.quat_conj(qba[-1]), prob.q_ps)
    if delta_end[3] < 0:
        delta_end = -delta_end
    psi = Rotation.from_quat(delta_end).as_rotvec()
    sc, dsc = _smoothstep(tt / T_d)
    dsc = dsc / T_d
    q = cv.quat_mul(qba, cv.quat_exp(0.5 * sc[:, None] * psi[None, :]))
    R_b = cv.quat_to_matrix(q_b)
    R_ba = cv.quat_to_matrix(qba)
    w = (g[:, None] * w_i[None, :] + beta[:, None] * np.einsum("kij,j->ki", R_b, w_a)
         + np.einsum("kij,j->ki", R_ba, psi) * dsc[:, None])
    w[0] = w_i
    w[-1] = prob.w_ps
    return Trajectory2(w, u_m, theta, q, np.zeros((len(t) - 1, 3 + len(prob.theta_init))))


def guess_torques(model: ChaserModel, data: object, prob: ReconfigurationProblem, tr: Trajectory2) -> Array:
    """Held torques [(N-1) x (3+n)] for a guessed trajectory: the inverse dynamics (eq. 59) at each interval's
    midpoint state with its mean acceleration and mean force (what the old midpoint transcription imposed)."""
    qn = tr.q0 / np.linalg.norm(tr.q0, axis=1, keepdims=True)
    qm = qn[:-1] + qn[1:]
    ub = tr.ubar
    dt = np.diff(prob.t)
    a = np.diff(ub, axis=0) / dt[:, None]
    Hb, cb, K = reduced_terms_batch(model, data, qm, 0.5 * (tr.theta[:-1] + tr.theta[1:]), 0.5 * (ub[:-1] + ub[1:]))
    fm = prob.force(0.5 * (prob.t[:-1] + prob.t[1:]))
    return np.einsum("nij,nj->ni", Hb, a) + cb + np.einsum("nij,nj->ni", K, fm)


# --------------------------------------------------------------------------- the convex subproblem
def _log(q: Array) -> Array:
    """Rotation vector of unit quaternions [..., 4] -> [..., 3] (shortest rotation)."""
    return Rotation.from_quat(np.asarray(q).reshape(-1, 4)).as_rotvec().reshape(np.shape(q)[:-1] + (3,))


class _Layout:
    """Variable indices of Problem 2 for N nodes and n joints: per node u_bar, theta, dphi; per interval tau."""

    def __init__(self, N: int, n: int) -> None:
        m = 3 + n
        self.N, self.n, self.m = N, n, m
        self.D = 3 + n + m
        off = 0

        def take(rows: int, width: int) -> Array:
            nonlocal off
            idx = off + np.arange(rows * width).reshape(rows, width)
            off += rows * width
            return idx

        self.U = take(N, m)
        self.TH = take(N, n)
        self.PHI = take(N, 3)
        self.TAU = take(N - 1, m)
        self.X = np.hstack([self.PHI, self.TH, self.U])  # the flow's tangent state order [dphi; theta; u_bar]
        self.size = off


class _Problem2:
    """Structure of Problem 2, built once per maneuver; numbers updated per SCP iteration."""

    def __init__(self, prob: ReconfigurationProblem, cfg: Step2Config, backend: str, facets: int) -> None:
        N = len(prob.t)
        n = len(prob.theta_init)
        L = _Layout(N, n)
        self.L, self.prob, self.cfg = L, prob, cfg
        m, D = L.m, L.D
        dt = np.diff(prob.t)
        self.dt = dt
        self.layout = StepLayout(prob, cfg.rk4_max_step)
        self.grid = self.layout.grid(cfg.rk4_steps)
        self.min_steps = np.full(N - 1, cfg.rk4_steps)  # per interval; raised where RK4's error estimate asks for it
        B = Builder(L.size)
        vals: list[Array] = []
        K = N - 1
        rhs: list[tuple[Array, Array | float]] = []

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

        # ---------------- zero cone: start, flow defects, pre-set entry (eq. 79-82)
        eye(rows_of(1, m)[0], L.U[0], 1.0, prob.ubar_init)
        eye(rows_of(1, n)[0], L.TH[0], 1.0, prob.theta_init)
        self.r_phi0 = rows_of(1, 3)[0]
        eye(self.r_phi0, L.PHI[0], 1.0, 0.0)
        self.r_def = rows_of(K, D)
        eye(self.r_def, L.X[1:], 1.0, 0.0)
        self.i_phi = dense(self.r_def, L.X[:-1])
        self.i_gam = dense(self.r_def, L.TAU)
        eye(rows_of(1, n)[0], L.TH[N - 1], 1.0, prob.theta_ps)
        eye(rows_of(1, m)[0], L.U[N - 1], 1.0, np.concatenate([prob.w_ps, np.zeros(n)]))
        self.r_phiN = rows_of(1, 3)[0]
        eye(self.r_phiN, L.PHI[N - 1], 1.0, 0.0)
        n_zero = B.n_rows

        # ---------------- non-negative cone
        lim = np.where(~prob.continuous)[0]
        self.lim = lim
        if len(lim):
            # eq. 76 at and between the nodes, on the true path: the Bernstein points theta + u dt / 2 and
            # theta + (u + u') dt / 2 +- nu dt^2 / 2 of each interval (the latter bounds the next node too; the first
            # and last nodes are fixed)
            nl = len(lim)
            hd = 0.5 * dt[:, None] * np.ones(nl)
            r1 = rows_of(K, 2 * nl)
            for sign, rr, bound in ((1.0, r1[:, :nl], prob.joint_max[lim]), (-1.0, r1[:, nl:], -prob.joint_min[lim])):
                eye(rr, L.TH[:-1][:, lim], sign, bound)
                B.block(rr, L.U[:-1][:, 3 + lim])
                vals.append((sign * hd).ravel())
            r2 = rows_of(K, 2 * nl)
            for sign, rr, bound in ((1.0, r2[:, :nl], prob.joint_max[lim]), (-1.0, r2[:, nl:], -prob.joint_min[lim])):
                eye(rr, L.TH[:-1][:, lim], sign, bound)
                B.block(rr, L.U[:-1][:, 3 + lim])
                vals.append((sign * hd).ravel())
                B.block(rr, L.U[1:][:, 3 + lim])
                vals.append((sign * hd).ravel())
            self.r_mid = r2
            self.mid_bound = np.concatenate([prob.joint_max[lim], -prob.joint_min[lim]])
        r = rows_of(K, 2 * n)  # eq. 77 on the held joint torques
        eye(r[:, :n], L.TAU[:, 3:], 1.0, prob.tau_max)
        eye(r[:, n:], L.TAU[:, 3:], -1.0, prob.tau_max)
        self.rho_th = self.rho_th_nominal = np.deg2rad(cfg.rho_theta_deg)
        self.rho_w = self.rho_nominal = np.deg2rad(cfg.rho_omega_deg_s)
        # eq. 61-62: the L1 ball |x - x_ref|_1 <= rho as its 2^d facets sigma . (x - x_ref) <= rho
        self.signs_th = np.array(np.meshgrid(*[[-1.0, 1.0]] * n)).reshape(n, -1).T
        self.signs_w = np.array(np.meshgrid(*[[-1.0, 1.0]] * 3)).reshape(3, -1).T
        r = rows_of(N, len(self.signs_th) + len(self.signs_w))
        self.tr_th, self.tr_w = r[:, : len(self.signs_th)], r[:, len(self.signs_th) :]
        dense(self.tr_th, L.TH, np.tile(self.signs_th.ravel(), (N, 1)))
        dense(self.tr_w, L.U[:, :3], np.tile(self.signs_w.ravel(), (N, 1)))
        n_nonneg = B.n_rows - n_zero
        # ---------------- second-order cones: |n0| <= n0_max per interval (eq. 78), |w0| <= max per node
        r = rows_of(K, 4)
        eye(r[:, 1:], L.TAU[:, :3], -1.0, 0.0)
        rhs.append((r[:, 0], prob.n0_max))
        soc = [4] * K
        if prob.base_rate_max is not None:
            r = rows_of(N, 4)
            eye(r[:, 1:], L.U[:, :3], -1.0, 0.0)
            rhs.append((r[:, 0], prob.base_rate_max))
            soc += [4] * N
        A_pat, perm = B.pattern()
        b = np.zeros(B.n_rows)
        for rows, value in rhs:
            b[rows] = value
        # ---------------- cost (eq. 63): held torques, exact integral
        pdiag = np.zeros(L.size)
        pdiag[L.TAU] = 2.0 * cfg.weight * dt[:, None]
        self.values = np.concatenate(vals)
        self.b = b
        self.q = np.zeros(L.size)
        self.sub = make_subproblem(Structure(L.size, sp.diags(pdiag).tocsc(), A_pat, perm, n_zero, n_nonneg, soc), backend,
                                   facets)
        self.flow: HeldFlow | None = None
        self.counts = np.full(N - 1, -1)

    def update(self, model: ChaserModel, data: object, ref: Trajectory2) -> float:
        """Re-linearise about the reference (its true flow and derivatives), move the trust regions; returns the
        reference's largest flow defect (max norm: attitude rad, joint angles rad, rates rad/s)."""
        L, prob = self.L, self.prob
        counts = np.maximum(self.min_steps, steps_needed(prob, ref, self.cfg))
        if not np.array_equal(counts, self.counts):
            self.grid = self.layout.grid(counts)
            self.counts = counts
        g = self.grid
        ub = ref.ubar
        fl = held_flow(model, data, ref.q0[:-1], ref.theta[:-1], ub[:-1], ref.tau, g.h, g.f, jacobians=True)
        self.flow = fl
        assert fl.Phi is not None and fl.Gamma is not None
        K = L.N - 1
        self.values[self.i_phi] = -fl.Phi.reshape(K, -1)
        self.values[self.i_gam] = -fl.Gamma.reshape(K, -1)
        d_att = _log(cv.quat_mul(fl.q[:, -1], cv.quat_conj(ref.q0[1:])))
        end = np.hstack([d_att, fl.theta[:, -1], fl.ubar[:, -1]])
        x_ref = np.hstack([np.zeros((K, 3)), ref.theta[:-1], ub[:-1]])
        self.b[self.r_def] = (end - np.einsum("kij,kj->ki", fl.Phi, x_ref) - np.einsum("kij,kj->ki", fl.Gamma, ref.tau))
        self.b[self.r_phi0] = _log(cv.quat_mul(prob.q_init, cv.quat_conj(ref.q0[0])))
        self.b[self.r_phiN] = _log(cv.quat_mul(prob.q_ps, cv.quat_conj(ref.q0[-1])))
        if len(self.lim):
            # nu: the joint acceleration's largest deviation from the interval mean, over the reference's RK stages
            a_bar = (fl.ubar[:, -1, 3:] - ub[:-1, 3:]) / self.dt[:, None]
            nu = np.maximum(fl.a_max[:, 3:] - a_bar, a_bar - fl.a_min[:, 3:])[:, self.lim]
            margin = self.cfg.joint_path_safety * nu * 0.5 * self.dt[:, None] ** 2
            self.b[self.r_mid] = self.mid_bound[None, :] - np.hstack([margin, margin])
        self.b[self.tr_th] = self.rho_th + ref.theta @ self.signs_th.T
        self.b[self.tr_w] = self.rho_w + ref.w0 @ self.signs_w.T
        defect = np.hstack([d_att, fl.theta[:, -1] - ref.theta[1:], fl.ubar[:, -1] - ub[1:]])
        return float(np.abs(defect).max())

    def set_rho_omega(self, rho: float) -> None:
        """Set the w0 trust region (eq. 62) radius, rad/s."""
        self.b[self.tr_w] += rho - self.rho_w  # b = rho + sigma . w_ref
        self.rho_w = rho

    def set_rho_theta(self, rho: float) -> None:
        """Set the theta_m trust region (eq. 61) radius, rad."""
        self.b[self.tr_th] += rho - self.rho_th
        self.rho_th = rho

    def integration_error(self, model: ChaserModel, data: object, ref: Trajectory2) -> Array:
        """RK4's error estimate per interval [K] (max norm, as the defect): how far the flow with every step halved
        ends from the current one (the flow of :meth:`update` must be the reference's)."""
        assert self.flow is not None
        g = self.grid
        K, M = g.h.shape
        h = np.repeat(g.h / 2, 2, axis=1)
        start = np.stack([g.start, g.start + g.h / 2], axis=2).reshape(K, 2 * M)
        f = self.prob.force((start + 0.5 * h).ravel()).reshape(K, 2 * M, 3)
        fl = held_flow(model, data, ref.q0[:-1], ref.theta[:-1], ref.ubar[:-1], ref.tau, h, f)
        c = self.flow
        d_att = _log(cv.quat_mul(fl.q[:, -1], cv.quat_conj(c.q[:, -1])))
        return np.abs(np.hstack([d_att, fl.theta[:, -1] - c.theta[:, -1], fl.ubar[:, -1] - c.ubar[:, -1]])).max(axis=1)

    def refine(self, err: Array, target: float) -> bool:
        """Raise the step counts of the intervals whose RK4 error estimate exceeds the target (RK4's error falls as
        the fourth power of the step); False when none does."""
        bad = err > target
        if not np.any(bad):
            return False
        grow = np.ceil((err[bad] / target) ** 0.25 * 1.2).astype(int)
        have = (self.grid.h > 0).sum(axis=1)
        self.min_steps[bad] = np.maximum(have[bad] * np.maximum(grow, 2), self.min_steps[bad])
        return True

    def unpack(self, z: Array, ref: Trajectory2) -> Trajectory2:
        L = self.L
        U = z[L.U]
        q = cv.quat_mul(cv.quat_exp(0.5 * z[L.PHI]), ref.q0 / np.linalg.norm(ref.q0, axis=1, keepdims=True))
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        return Trajectory2(U[:, :3].copy(), U[:, 3:].copy(), z[L.TH].copy(), q, z[L.TAU].copy())


# --------------------------------------------------------------------------- rows and their momentum balance
def plan_rows(model: ChaserModel, data: object, prob: ReconfigurationProblem, tr: Trajectory2,
              grid: StepGrid) -> tuple[Rows2, float, float]:
    """Rows of a Step 2 trajectory (see :class:`Rows2`) and their accumulated angular-momentum residual
    ``sum_j |h_j+1 - h_j - impulse_j|`` over the row intervals (N m s, and relative to max_k |h_k|; errors of
    opposite sign may not cancel): h_c from each row's state, impulse ``n0 dt + (int (c_base - r_c) dt) x f0`` with
    the lever integrated along the true flow (RK4 stages)."""
    ub = tr.ubar
    fl = held_flow(model, data, tr.q0[:-1], tr.theta[:-1], ub[:-1], tr.tau, grid.h, grid.f, lever=True)
    K, M = grid.h.shape
    # impulse of every step, then of every row interval (a row starts at each node and at each knot)
    step_imp = tr.tau[:, None, :3] * grid.h[..., None] + np.cross(fl.lever_integral, grid.f)
    is_row = grid.knot.copy()
    is_row[:, 0] = True
    row_id = np.cumsum(is_row.ravel()) - 1
    R = int(row_id[-1]) + 2  # the rows that start a step, and the last node
    imp = np.zeros((R - 1, 3))
    np.add.at(imp, row_id, step_imp.reshape(-1, 3))
    kk, jj = np.nonzero(is_row)
    t_rows = np.concatenate([grid.start[kk, jj], prob.t[-1:]])
    q = np.vstack([fl.q[kk, jj], tr.q0[-1:]])
    th = np.vstack([fl.theta[kk, jj], tr.theta[-1:]])
    u = np.vstack([fl.ubar[kk, jj], ub[-1:]])
    tau = np.vstack([tr.tau[kk], np.full((1, 3 + len(prob.theta_init)), np.nan)])
    rows = Rows2(t_rows, q, th, u, tau, np.concatenate([kk, [K]]))
    h = momentum_batch(model, data, q, th, u)
    total = float(np.linalg.norm(np.diff(h, axis=0) - imp, axis=1).sum())
    return rows, total, total / max(float(np.linalg.norm(h, axis=1).max()), 1e-12)


# --------------------------------------------------------------------------- SCP
def solve_reconfiguration(model: ChaserModel, prob: ReconfigurationProblem, cfg: Step2Config, backend: str,
                          facets: int = 32, spin_inertia: float | None = None,
                          guess: Trajectory2 | None = None) -> ReconfigurationResult:
    """Solve Problem 2 by SCP, from the initial guess of Sec. 4.2 or from ``guess`` (at this problem's nodes, with
    its torques: a re-plan's previous plan).

    The SCP proper (at most ``max_iter`` subproblems) runs until the cost changes by at most ``eps_rel`` (eq. 44)
    and the last subproblem had no widened w0 trust region (after a widening every iteration shrinks it back by
    ``rho_growth``). Then, in at most ``polish_iterations`` more, the iterate settles onto the true flow: both trust
    regions shrink by ``polish_factor`` per iteration (the linearisation error falls with the square of the step)
    until every node is met within ``defect_tol``; before accepting, RK4's own error is estimated with twice the
    steps and must leave the defect within the tolerance (where it does not, those intervals get more steps and
    the polishing goes on). Otherwise the outcome is ``not_converged`` with the reason.
    """
    t0 = time.perf_counter()
    data = model.new_data()
    res = ReconfigurationResult(status="error", iterations=0)
    p2 = _Problem2(prob, cfg, backend, facets)
    if guess is None:
        ref = initial_guess(prob, spin_inertia)
        ref.tau = guess_torques(model, data, prob, ref)
    else:
        ref = Trajectory2(guess.w0.copy(), guess.u_m.copy(), guess.theta.copy(), guess.q0.copy(), guess.tau.copy())
    p2.update(model, data, ref)
    rho_max = np.deg2rad(cfg.rho_omega_max_deg_s)
    prev = None
    why = ""
    polish = 0  # polishing iterations so far
    err: Array | None = None  # RK4's error estimate per interval, for the step counts err_counts
    err_counts = p2.counts.copy()
    k = 0
    while True:
        k += 1
        if polish == 0 and k > cfg.max_iter or polish > cfg.polish_iterations:
            res.status = "not_converged"
            res.message = f"step 2: no convergence in {k - 1} iterations: {why}"
            break
        if polish == 0 and p2.rho_w > p2.rho_nominal * (1 + 1e-12):  # after a widening: back towards nominal
            p2.set_rho_omega(max(p2.rho_w / cfg.rho_growth, p2.rho_nominal))
        out = p2.sub.solve(p2.values, p2.b, p2.q)
        # polishing: trust regions too small to take up the defect are grown back towards nominal
        while out.status == "infeasible" and p2.rho_th < p2.rho_th_nominal * (1 - 1e-12):
            res.solver_time += out.solver_time
            p2.set_rho_theta(min(p2.rho_th / cfg.polish_factor, p2.rho_th_nominal))
            p2.set_rho_omega(min(p2.rho_w / cfg.polish_factor, p2.rho_nominal))
            out = p2.sub.solve(p2.values, p2.b, p2.q)
        # an infeasible subproblem may only be too tight a w0 trust region around a poor reference (the first
        # one is the initial guess): the same linearisation again with it widened (Table 1: rho_w0 >= 0.5 deg/s).
        # A solver failure without a certificate (Clarabel's NumericalError on such a problem) is retried so too.
        while out.status in ("infeasible", "failed") and p2.rho_w < rho_max * (1 - 1e-12):
            res.solver_time += out.solver_time
            res.trust_region_widenings += 1
            p2.set_rho_omega(min(p2.rho_w * cfg.rho_growth, rho_max))
            out = p2.sub.solve(p2.values, p2.b, p2.q)
        res.rho_omega_final = float(np.rad2deg(p2.rho_w))
        if not res.record(out, k, f"step 2 iteration {k}"):
            break
        widened = p2.rho_w > p2.rho_nominal * (1 + 1e-12)
        ref = p2.unpack(out.z, ref)
        defect = p2.update(model, data, ref)
        res.trajectory = ref
        res.dynamics_residual = defect
        cost_ok = prev is not None and abs(out.cost - prev) <= cfg.eps_rel * abs(prev)
        prev = out.cost
        if polish == 0 and (not cost_ok or widened):
            why = (f"the w0 trust region is still widened ({np.rad2deg(p2.rho_w):.3g} deg/s)" if widened else
                   "the cost still changes by more than eps_rel")
            continue
        polish += 1
        why = f"the true flow misses the nodes by {defect:.2g} (defect_tol {cfg.defect_tol:g})"
        # RK4's own error counts against the tolerance: estimated on entering the polishing (where it refines the
        # steps early) and again before accepting unless no interval has fewer steps since (the polishing moves
        # the iterate by a few hundredths of the trust region, which leaves the estimate valid)
        if polish == 1 or defect <= cfg.defect_tol:
            if err is None or np.any(p2.counts < err_counts):
                err, err_counts = p2.integration_error(model, data, ref), p2.counts.copy()
            if defect + err.max() <= cfg.defect_tol:
                res.status = "optimal"
                break
            if p2.refine(err, 0.3 * cfg.defect_tol):  # finer steps where needed, same iterate
                why = f"RK4's error estimate {err.max():.2g} (up to {p2.grid.h.shape[1]} steps per interval)"
                defect = res.dynamics_residual = p2.update(model, data, ref)
                err = None
        if defect > 0.5 * cfg.defect_tol:
            p2.set_rho_theta(p2.rho_th * cfg.polish_factor)
            p2.set_rho_omega(p2.rho_w * cfg.polish_factor)
    if res.trajectory is not None:
        res.quaternion_norm_error = float(np.max(np.abs(np.linalg.norm(res.trajectory.q0, axis=1) - 1.0)))
    if res.status == "optimal" and res.trajectory is not None:
        res.rows, res.momentum_residual, res.momentum_residual_rel = plan_rows(model, data, prob, res.trajectory, p2.grid)
    res.solve_time = time.perf_counter() - t0
    return res
